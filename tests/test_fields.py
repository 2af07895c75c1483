"""The fields of a posture are declared once, in relaxfinger.results.FIELDS: what the
result JSON, the tidy CSV, the wide CSVs and the .sto files carry is what the table
declares, and a new row is all a new quantity takes."""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from relaxfinger.io.exports import STORAGE, WIDE, storage_names, write_exports
from relaxfinger.io.problem import load_problem
from relaxfinger.pipeline import solve
from relaxfinger.results import COLUMNS, CSV_FIELDS, FIELDS, OUTPUT_ORDER, RESIDUALS, PostureResiduals

ROOT = Path(__file__).resolve().parents[1]
CLOSING = ROOT / "problems" / "closing_opening_coarse.toml"


@pytest.fixture(scope="module")
def result():
    return solve(load_problem(CLOSING))


def _suffix(unit: str) -> str:
    return "_" + unit.replace("·", "") if unit else ""


def test_the_table_is_well_formed():
    """Names are unique, a name ends in its unit, a residual is one of
    PostureResiduals', the residuals stand together (the JSON nests them), and a field
    with a wide CSV or a .sto file has elements (their columns)."""
    names = [f.name for f in FIELDS]
    assert len(set(names)) == len(names) and len({f.json_key for f in FIELDS}) == len(FIELDS)
    assert all(f.name.endswith(_suffix(f.unit)) for f in FIELDS)
    assert RESIDUALS == tuple(PostureResiduals.__dataclass_fields__)
    at = [k for k, f in enumerate(FIELDS) if f.residual]
    assert at == list(range(at[0], at[0] + len(at)))
    assert all(f.of for f in FIELDS if f.wide or f.sto)  # a column per element


def test_every_declared_field_is_in_a_postures_json_in_its_order(result):
    """Each field is its key of a posture's record (``residuals``' own under it), with its
    unit's suffix and its elements, in the table's order: from the posture and from the
    columns alike."""
    (cols,) = result.chunks
    from_columns = json.loads("[" + ",".join(cols.json_records()) + "]")
    doc = result.to_json()
    assert doc["postures"] == from_columns
    for p in from_columns:
        order = [f.json_key for f in FIELDS if not f.residual]
        order.insert([f.residual for f in FIELDS].index(True), "residuals")
        assert list(p) == order and list(p["residuals"]) == list(RESIDUALS)
        for f in FIELDS:
            value = (p["residuals"] if f.residual else p)[f.json_key]
            assert f.json_key.endswith(_suffix(f.unit)), f
            if f.of and value is not None:
                assert list(value) == list(f.of), f
    optimal = from_columns[0]
    assert optimal["status"] == "optimal" and optimal["certified_kkt"] is result.postures[0].kkt_point is True


def test_every_csv_field_is_in_the_tidy_csv_and_the_exports(result, tmp_path):
    """The tidy CSV's rows of a posture are the CSV fields' (a row per element, one for a
    posture's own number), in the table's output order; each ``wide`` field has its CSV
    and each ``sto`` field its Storage file, with its elements as columns."""
    rows = list(csv.reader(io.StringIO(result.to_csv())))
    assert rows[0] == ["posture", "muscle", "quantity", "value"]
    first = [(m, q) for posture, m, q, _ in rows[1:] if posture == "0"]
    assert first == [(m, f.csv_name) for f in CSV_FIELDS for m in (f.of or ("",))]
    assert [f for f in OUTPUT_ORDER if f.csv] == list(CSV_FIELDS)
    written = write_exports(result, tmp_path, "closing")
    assert WIDE == tuple((f.wide, f.name, f.of) for f in OUTPUT_ORDER if f.wide) and len(WIDE) == 6
    for stem, _, names in WIDE:
        header = (tmp_path / f"{stem}.csv").read_text(encoding="utf-8").splitlines()[0]
        assert header.split(",") == ["posture", "status", *names]
    assert [kind for kind, _, _ in STORAGE] == ["force", "activation"]
    for name, (_, _, names) in zip(storage_names("closing"), STORAGE, strict=True):
        lines = (tmp_path / name).read_text(encoding="utf-8").splitlines()
        assert name in written and lines[lines.index("endheader") + 1].split("\t") == ["time", *names]


def test_the_columns_take_the_tables_arrays_by_keyword(result):
    """PostureColumns is made of the table's arrays (its keywords), and a posture has
    each of them, with each derived field, as an attribute."""
    (cols,) = result.chunks
    p = result.postures[0]
    for f in FIELDS:
        if f.kind != "own" and not f.residual:
            assert hasattr(cols, f.name) and hasattr(p, f.name), f
    assert set(COLUMNS) == {f.name for f in FIELDS if f.given and not f.residual}
    assert p.gap == result.to_json()["postures"][0]["gap"] and np.isfinite(cols.gap[0])


#: A quantity of one row: the sum of the muscle forces at each posture, in the tidy CSV.
FORCE_SUM = ('    Field("force_sum_N", (), "N", "the sum of the muscle forces", csv=True,\n'
             '          derive=lambda v: np.sum(v["force_N"], axis=-1)),\n')


@pytest.mark.slow
def test_a_new_row_is_all_a_new_quantity_takes(tmp_path):
    """With one row more in FIELDS (of a copy of the package), ``solve --json --csv``
    writes it in every posture's record, after ``cost``, and in the tidy CSV."""
    shutil.copytree(ROOT / "relaxfinger", tmp_path / "relaxfinger", ignore=shutil.ignore_patterns("__pycache__"))
    source = tmp_path / "relaxfinger" / "results.py"
    text = source.read_text(encoding="utf-8")
    anchor = '    Field("lower_bound",'
    assert text.count(anchor) == 1
    source.write_text(text.replace(anchor, FORCE_SUM + anchor), encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    out_json, out_csv = tmp_path / "t.json", tmp_path / "t.csv"
    proc = subprocess.run([sys.executable, "-m", "relaxfinger", "solve", str(CLOSING), "--json", str(out_json),
                           "--csv", str(out_csv), "--quiet"], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out_json.read_text(encoding="utf-8"))
    for p in doc["postures"]:
        keys = list(p)
        assert keys[keys.index("cost") + 1] == "force_sum_N"
        assert p["force_sum_N"] == pytest.approx(sum(p["force_N"].values()), rel=1e-12)
    rows = [r for r in csv.reader(io.StringIO(out_csv.read_text(encoding="utf-8"))) if r[2] == "force_sum_N"]
    assert len(rows) == len(doc["postures"]) and all(r[1] == "" and float(r[3]) > 0 for r in rows)
