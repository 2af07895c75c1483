"""`relaxfinger compare` counts each posture once and times it as measured: a method,
QP solver, tolerance, start or problem file given twice is refused before anything runs;
problems that share a name are told apart; a posture without an answer keeps its
measured time in `runs.csv` and only the summary counts it at the time limit."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

import pytest

from relaxfinger.cli import main
from relaxfinger.render.compare_report import rows_csv
from relaxfinger.studies.compare import configurations, run_comparison, shifted_geometric_mean, summary

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = ROOT / "problems" / "bench" / "table2.toml"


def _refused(tmp_path, capsys, *args) -> str:
    out = tmp_path / "cmp"
    assert main(["compare", *map(str, args), "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.startswith("relaxfinger: error: ") and captured.err.count("\n") == 1
    assert "compare:" not in captured.err  # no progress line: nothing ran
    assert not out.exists()
    return captured.err


@pytest.mark.parametrize("option, value, words", [
    ("--methods", "alternatin", "unknown method 'alternatin'; valid methods: alternating, lifted, slsqp, ipopt "
                                "(did you mean alternating?)"),
    ("--qp-solvers", "CLARABL", "unknown QP solver 'CLARABL'; known: CLARABEL, OSQP, SCS, ECOS, PIQP, PROXQP, "
                                "HIGHS, CVXOPT, GUROBI, MOSEK, CPLEX, DAQP, QOCO (did you mean CLARABEL?)"),
    ("--starts", "wram", "unknown start 'wram'; valid: warm, cold (did you mean warm?)"),
    ("--starts", "hot", "unknown start 'hot'; valid: warm, cold\n"),  # nothing close: no suggestion
])
def test_a_mistyped_name_is_refused_with_the_nearest_valid_one(tmp_path, capsys, option, value, words):
    assert words in _refused(tmp_path, capsys, TABLE2, option, value)


@pytest.mark.parametrize("option, value, words", [
    ("--methods", "slsqp,slsqp", "method slsqp is given twice; each configuration runs once"),
    ("--qp-solvers", "CLARABEL,clarabel", "QP solver CLARABEL is given twice ('CLARABEL' and 'clarabel' are both"),
    ("--tolerances", "1e-8,1e-08", "tolerance 1e-08 is given twice"),
    ("--tolerances", "1e-8,1.0000001e-8", "tolerance 1e-08 is given twice (1e-08 and 1.0000001e-08 are both 1e-08)"),
    ("--starts", "warm,cold,warm", "start warm is given twice"),
])
def test_a_configuration_given_twice_is_refused_before_any_work(tmp_path, capsys, option, value, words):
    assert words in _refused(tmp_path, capsys, TABLE2, option, value)


def test_one_problem_file_given_twice_is_refused(tmp_path, capsys):
    err = _refused(tmp_path, capsys, TABLE2, TABLE2, "--methods", "lifted")
    assert f"problem {TABLE2} is given twice; each problem runs once" in err
    link = tmp_path / "same.toml"
    os.symlink(TABLE2, link)
    err = _refused(tmp_path, capsys, TABLE2, link, "--methods", "lifted")
    assert f"problem {link} and {TABLE2} are the same file" in err


def _problem(path: Path, moments: str) -> Path:
    path.write_text(f'name = "twin"\n[postures]\nangles = [[0.1, 0.2, 0.3], [0.2, 0.3, 0.4]]\n'
                    f'[load]\nkind = "moments"\nunits = "N*mm"\nmoments = {moments}\n', encoding="utf-8")
    return path


@pytest.mark.slow
def test_problems_that_share_a_name_are_told_apart_by_their_paths(tmp_path):
    a = _problem(tmp_path / "a.toml", "[1, 2, 3]")
    b = _problem(tmp_path / "b.toml", "[2, 3, 4]")
    configs, _ = configurations(["lifted"], [], [], [])
    rows, refs = run_comparison([str(a), str(b)], configs)
    assert [r["problem"] for r in rows] == [str(a), str(a), str(b), str(b)]
    assert list(refs) == [str(a), str(b)]
    # the heavier load costs more: the rows are each file's own
    assert refs[str(b)]["cost"][0] > refs[str(a)]["cost"][0] > 0


@pytest.mark.slow
def test_a_posture_without_an_answer_keeps_its_measured_time(tmp_path):
    """Posture 1 needs 100 N·m, far beyond the muscles: proven infeasible, in well under
    a second. runs.csv says how long it took; the summary counts it at the limit."""
    path = _problem(tmp_path / "p.toml", "[[1, 2, 3], [100000, 0, 0]]")
    configs, _ = configurations(["lifted", "slsqp"], [], [1e-10], ["warm"])
    rows, _ = run_comparison([str(path)], configs, time_limit=10.0)
    statuses = {(r["label"], r["posture"]): r["status"] for r in rows}
    assert statuses == {("lifted", 0): "optimal", ("lifted", 1): "infeasible",
                        ("slsqp tol 1e-10 warm", 0): "optimal", ("slsqp tol 1e-10 warm", 1): "infeasible"}
    for r in rows:
        assert 0 < r["time_s"] < 5.0, r  # measured, not the 10 s of the time limit
    table = list(csv.DictReader(io.StringIO(rows_csv(rows))))
    assert [float(t["time_s"]) for t in table] == pytest.approx([r["time_s"] for r in rows], rel=1e-3)
    s = summary(rows, 10.0)
    for label in ("lifted", "slsqp tol 1e-10 warm"):
        ok = [r["time_s"] for r in rows if r["label"] == label and r["success"]]
        assert s[label]["sgm_time_ms"] == pytest.approx(1e3 * shifted_geometric_mean([*ok, 10.0]), rel=1e-12)
