"""Exports of a result: wide CSVs per quantity and OpenSim Storage (.sto) files.

OpenSim's Static Optimization writes ``<name>_StaticOptimization_force.sto`` and
``<name>_StaticOptimization_activation.sto``; the files here have the same names and the
Storage header OpenSim reads (the name line, ``version=1``, ``nRows``, ``nColumns`` —
the time column included — ``inDegrees``, ``endheader``), then a tab-separated column
line and one row per posture, with ``time`` carrying the posture index.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from .params import BETA_MUSCLES, MUSCLES

#: Per-muscle quantities written as wide CSVs: (file stem, PostureResult field, names).
WIDE = (("forces_N", "force_N", MUSCLES), ("activations", "activation", MUSCLES),
        ("strains", "strain", MUSCLES), ("length_changes_m", "length_change_m", MUSCLES),
        ("neural_activations", "neural_activation", MUSCLES), ("beta", "beta", BETA_MUSCLES))


def storage_text(name: str, columns, values, in_degrees: bool = False) -> str:
    """An OpenSim Storage document: ``values`` (nRows, len(columns)) after the ``time``
    column, which holds the row index. Non-finite values are written as NaN."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    n = values.shape[0]
    lines = [name, "version=1", f"nRows={n}", f"nColumns={len(columns) + 1}",
             f"inDegrees={'yes' if in_degrees else 'no'}", "endheader", "\t".join(["time", *columns])]
    for k in range(n):
        lines.append("\t".join([f"{float(k):.1f}"] + [_num(v) for v in values[k]]))
    return "\n".join(lines) + "\n"


def _num(v: float) -> str:
    return "NaN" if not np.isfinite(v) else repr(float(v))


def wide_csv(result, field: str, names) -> str:
    """One row per posture: ``posture``, ``status``, then one column per name."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["posture", "status", *names])
    for p in result.postures:
        w.writerow([p.index, p.status, *("" if not np.isfinite(v) else repr(float(v)) for v in getattr(p, field))])
    return buf.getvalue()


def write_exports(result, out_dir: Path, name: str) -> list[str]:
    """Write results.csv (tidy), the wide CSVs and the two .sto files into ``out_dir``;
    returns the file names written."""
    out_dir = Path(out_dir)
    written = []
    (out_dir / "results.csv").write_text(result.to_csv(), encoding="utf-8")
    written.append("results.csv")
    for stem, field, names in WIDE:
        (out_dir / f"{stem}.csv").write_text(wide_csv(result, field, names), encoding="utf-8")
        written.append(f"{stem}.csv")
    for kind, field in (("force", "force_N"), ("activation", "activation")):
        fname = f"{name}_StaticOptimization_{kind}.sto"
        values = result.array(field)
        (out_dir / fname).write_text(storage_text(f"{name}_StaticOptimization_{kind}", MUSCLES, values),
                                     encoding="utf-8")
        written.append(fname)
    return written
