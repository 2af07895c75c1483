"""Exports of a result: wide CSVs per quantity and OpenSim Storage (.sto) files.

OpenSim's Static Optimization writes ``<name>_StaticOptimization_force.sto`` and
``<name>_StaticOptimization_activation.sto``; the files here have the same names and the
Storage header OpenSim reads (the name line, ``version=1``, ``nRows``, ``nColumns`` —
the time column included — ``inDegrees``, ``endheader``), then a tab-separated column
line and one row per posture. ``time`` is the motion's time (s) when the postures come
from a ``.mot`` file, else the posture index 0 … n−1.

Only an answer is exported as numbers, the same way in every output: a posture that is
infeasible or failed has NaN in every column of the .sto files, empty cells (CSV's
missing value) in the wide CSVs, whose ``status`` column says why, and empty values in
the tidy ``results.csv`` beside its ``status`` row, as its numbers are null in the result
document (relaxfinger.results.ANSWER). What the method returned there is only in the
document, as its diagnosis's ``last_iterate``.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ..results import OUTPUT_ORDER

#: The quantities written as wide CSVs, as relaxfinger.results.FIELDS declares them:
#: (file stem, PostureResult field, names).
WIDE = tuple((f.wide, f.name, f.of) for f in OUTPUT_ORDER if f.wide)
#: The quantities written as OpenSim Storage files, as FIELDS declares them: (the file's
#: kind, PostureResult field, names).
STORAGE = tuple((f.sto, f.name, f.of) for f in OUTPUT_ORDER if f.sto)


def storage_text(name: str, columns, values, in_degrees: bool = False, times=None) -> str:
    """An OpenSim Storage document: ``values`` (nRows, len(columns)) after the ``time``
    column, which holds ``times`` (s), or the row index without them. Non-finite values
    are written as NaN."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    n = values.shape[0]
    times = np.arange(n, dtype=float) if times is None else np.asarray(times, dtype=float)
    if times.shape != (n,):
        raise ValueError(f"{n} rows but {times.size} times")
    lines = [name, "version=1", f"nRows={n}", f"nColumns={len(columns) + 1}",
             f"inDegrees={'yes' if in_degrees else 'no'}", "endheader", "\t".join(["time", *columns])]
    for k in range(n):
        lines.append("\t".join([_time(times[k])] + [_num(v) for v in values[k]]))
    return "\n".join(lines) + "\n"


def _time(t: float) -> str:
    """An index as 0.0, 1.0, …; a time in full precision."""
    return f"{t:.1f}" if float(t).is_integer() else repr(float(t))


def _num(v: float) -> str:
    return "NaN" if not np.isfinite(v) else repr(float(v))


def no_answer(result) -> np.ndarray:
    """(n,) True where the posture has no answer (infeasible or failed)."""
    return result.statuses() != 0


def answers(result, field: str) -> np.ndarray:
    """``result.array(field)`` with NaN in the rows of postures without an answer
    (infeasible or failed): what the method returned there is not an answer."""
    values = np.array(result.array(field), dtype=float)
    values[no_answer(result)] = np.nan
    return values


def wide_csv(result, field: str, names) -> str:
    """One row per posture: ``posture``, ``status``, then one column per name (empty
    where there is no number: no answer at the posture, or an unidentified β)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["posture", "status", *names])
    for p, row in zip(result.postures, answers(result, field), strict=True):
        w.writerow([p.index, p.status, *("" if not np.isfinite(v) else repr(float(v)) for v in row)])
    return buf.getvalue()


def storage_names(name: str) -> list[str]:
    """The names of the two OpenSim Storage files of the problem ``name``."""
    return [f"{name}_StaticOptimization_{kind}.sto" for kind, _, _ in STORAGE]


def write_exports(result, out_dir: Path, name: str, times=None) -> list[str]:
    """Write results.csv (tidy), the wide CSVs and the two .sto files into ``out_dir``
    (``times``: the motion's time of each posture, or None); returns the file names
    written."""
    out_dir = Path(out_dir)
    written = []
    (out_dir / "results.csv").write_text(result.to_csv(), encoding="utf-8")
    written.append("results.csv")
    for stem, field, names in WIDE:
        (out_dir / f"{stem}.csv").write_text(wide_csv(result, field, names), encoding="utf-8")
        written.append(f"{stem}.csv")
    for fname, (_, field, names) in zip(storage_names(name), STORAGE, strict=True):
        text = storage_text(fname.removesuffix(".sto"), names, answers(result, field), times=times)
        (out_dir / fname).write_text(text, encoding="utf-8")
        written.append(fname)
    return written
