"""`relaxfinger solve`: exit status, JSON/CSV/trace outputs, error reporting.

Through ``main([...])`` (capsys) with the real solvers, plus one real subprocess. No
run may ever print a traceback on stderr.
"""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_cases import run

from relaxfinger.cli import main
from relaxfinger.model.params import BETA_MUSCLES, JOINTS, MUSCLES

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = str(ROOT / "problems" / "table2.toml")

# Table 2's load written out (N·mm → N·m), for checks on the JSON.
TABLE2_MEXT = (0.50e-3, 0.35e-3, 0.15e-3)


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


IMPOSSIBLE = """\
name = "impossible"
description = "a load far beyond the muscles' capacity at the second posture"

[postures]
units = "deg"
angles = [[30.0, 45.0, 20.0], [30.0, 45.0, 20.0]]

[load]
kind = "moments"
units = "N*m"
moments = [[0.0005, 0.00035, 0.00015], [5.0, 5.0, 5.0]]
"""

SHORT_TRAJECTORY = """\
name = "short_closing"

[postures]
trajectory = { kind = "closing_opening", n = 7, max_flexion_deg = [70, 100, 80] }

[load]
kind = "gravity"
"""


@pytest.fixture(scope="module")
def table2_doc():
    """The in-process JSON of Table 2 (one solve shared by several tests)."""
    import contextlib

    buf_out, buf_err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf_out), contextlib.redirect_stderr(buf_err):
        code = main(["solve", TABLE2, "--json", "-"])
    assert "Traceback" not in buf_err.getvalue(), buf_err.getvalue()
    return code, buf_out.getvalue(), buf_err.getvalue()


# --------------------------------------------------------------------------- exit 0 and --json -


def test_solve_table2_exit_0_and_json_only_on_stdout(table2_doc):
    code, out, err = table2_doc
    assert code == 0, err
    doc = json.loads(out)  # stdout is exactly one JSON document, nothing else
    assert json.dumps(doc, allow_nan=False)  # and standard JSON (no NaN/Infinity)
    assert doc["problem"] == "table2" and doc["method"] == "alternating" and doc["qp_solver"] == "CLARABEL"
    assert doc["summary"]["n"] == 1 and doc["summary"]["optimal"] == 1
    p = doc["postures"][0]
    assert p["status"] == "optimal" and p["index"] == 0
    assert [p["mext_Nm"][j] for j in JOINTS] == pytest.approx(TABLE2_MEXT, rel=1e-12)
    assert [p["angles_rad"][j] for j in JOINTS] == pytest.approx([2.0735] * 3, rel=1e-15)
    # the readable summary went to stderr instead
    assert "summary:" in err and "optimal" in err


def test_solve_table2_human_output(capsys):
    code, out, err = run(capsys, "solve", TABLE2)
    assert code == 0, err
    assert "table2" in out and "alternating" in out and "summary: 1 optimal" in out
    for m in MUSCLES:
        assert m in out


def test_solve_slsqp_from_the_command_line(capsys):
    code, out, err = run(capsys, "solve", TABLE2, "--method", "slsqp", "--starts", "3", "--seed", "2", "--json", "-")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["method"] == "slsqp" and doc["postures"][0]["status"] == "optimal"


# --------------------------------------------------------------------------- exit 1


def test_infeasible_posture_exits_1_with_diagnosis(capsys, tmp_path):
    path = write(tmp_path, "impossible.toml", IMPOSSIBLE)
    code, out, err = run(capsys, "solve", path, "--json", "-")
    assert code == 1, err
    doc = json.loads(out)
    assert [p["status"] for p in doc["postures"]] == ["optimal", "infeasible"]
    assert doc["summary"]["infeasible"] == 1 and doc["summary"]["optimal"] == 1
    d = doc["postures"][1]["diagnosis"]
    assert d["kind"] == "infeasible"
    for joint in JOINTS:  # (5, 5, 5) N·m: every joint is out of reach
        assert joint in d["message"]
    for j in d["joints"]:
        lo, hi = j["range_Nm"]
        assert lo < 0 < hi and not (lo <= j["required_Nm"] <= hi)
    assert doc["postures"][0]["diagnosis"] is None
    assert "infeasible" in err  # the summary on stderr says which posture and why


def test_infeasible_posture_exits_1_in_text_mode(capsys, tmp_path):
    path = write(tmp_path, "impossible.toml", IMPOSSIBLE)
    code, out, err = run(capsys, "solve", path)
    assert code == 1
    assert "posture 1: infeasible" in out and "cannot balance" in out


# --------------------------------------------------------------------------- exit 2


def test_unknown_method_exits_2_listing_valid_names(capsys):
    code, out, err = run(capsys, "solve", TABLE2, "--method", "newton")
    assert code == 2
    assert out == ""
    assert err.startswith("relaxfinger: error:")
    assert "newton" in err and "alternating" in err and "slsqp" in err


def test_lifted_method_solves_table2(capsys):
    code, out, err = run(capsys, "solve", TABLE2, "--method", "lifted", "--json", "-")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["method"] == "lifted"
    p = doc["postures"][0]
    assert p["status"] == "optimal" and p["certified_kkt"]
    assert 0.0 <= p["gap"] <= 1e-6


def test_method_from_the_problem_file(capsys, tmp_path):
    text = Path(TABLE2).read_text(encoding="utf-8") + '\n[solver]\nmethod = "ipopt"\n'
    code, out, err = run(capsys, "solve", write(tmp_path, "ipopt.toml", text), "--json", "-")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["method"] == "ipopt" and doc["postures"][0]["status"] == "optimal"


def test_unknown_qp_solver_exits_2(capsys):
    code, out, err = run(capsys, "solve", TABLE2, "--qp-solver", "NO_SUCH_SOLVER")
    assert code == 2 and out == ""
    assert err.startswith("relaxfinger: error:")
    assert "NO_SUCH_SOLVER" in err and "CLARABEL" in err


@pytest.mark.parametrize("text, key", [
    (None, "file not found"),
    ('name = "x"\n[postures]\nangles = [[0.1, 0.2]]\n', "postures.angles[0]"),
    ('name = "x"\n[postures]\nangles = [[0.1, 0.2, 0.3]]\n[load]\nkind = "moments"\nmoments = [1, 2, 3]\ncolour = 1\n',
     "load.colour"),
    ("this is [not toml\n", "not valid TOML"),
])
def test_bad_problem_file_exits_2_naming_the_problem(capsys, tmp_path, text, key):
    path = str(tmp_path / "missing.toml") if text is None else write(tmp_path, "bad.toml", text)
    code, out, err = run(capsys, "solve", path, "--json", "-")
    assert code == 2
    assert out == ""
    assert err.startswith("relaxfinger: error:") and err.count("\n") == 1
    assert path in err and key in err


@pytest.mark.parametrize("argv, word", [
    (["--starts", "0"], "--starts"),
    (["--starts", "-3"], "--starts"),
    (["--max-iterations", "0"], "--max-iterations"),
    (["--tolerance", "0"], "--tolerance"),
    (["--seed", "-1"], "--seed"),
    (["--json", "-", "--csv", "-"], "stdout"),
])
def test_bad_options_exit_2(capsys, argv, word):
    code, out, err = run(capsys, "solve", TABLE2, *argv)
    assert code == 2
    assert out == ""
    assert err.startswith("relaxfinger: error:") and word in err


def test_usage_error_exits_2(capsys):
    code, out, err = run(capsys, "solve", TABLE2, "--starts", "many")
    assert code == 2 and "--starts" in err
    code, out, err = run(capsys, "solve")
    assert code == 2


# --------------------------------------------------------------------------- --csv, --trace


def test_csv_is_tidy_and_matches_the_json(capsys, tmp_path):
    problem = write(tmp_path, "short.toml", SHORT_TRAJECTORY)
    jpath, cpath = tmp_path / "out.json", tmp_path / "out.csv"
    code, out, err = run(capsys, "solve", problem, "--json", jpath, "--csv", cpath, "--quiet")
    assert code == 0, err
    assert out == ""  # --quiet, and both documents went to files
    doc = json.loads(jpath.read_text(encoding="utf-8"))
    rows = list(csv.reader(io.StringIO(cpath.read_text(encoding="utf-8"))))
    assert rows[0] == ["posture", "muscle", "quantity", "value"]
    body = rows[1:]
    assert all(len(r) == 4 for r in body)
    table = {(int(r[0]), r[1], r[2]): r[3] for r in body}
    assert len(table) == len(body)  # one row per (posture, muscle, quantity)
    n = doc["summary"]["n"]
    assert n == 7 and {k for k, _, _ in table} == set(range(n))
    for k, p in enumerate(doc["postures"]):
        for q in ("force_N", "activation", "strain", "length_change_m", "neural_activation"):
            for m in MUSCLES:
                assert float(table[(k, m, q)]) == p[q][m], (k, m, q)  # bit for bit
        for m in BETA_MUSCLES:
            v = table[(k, m, "beta")]
            assert (v == "") == (p["beta"][m] is None), (k, m)
            if v:
                assert float(v) == p["beta"][m]
        assert float(table[(k, "", "cost")]) == p["cost"]
        assert table[(k, "", "status")] == p["status"] == "optimal"
        assert float(table[(k, "", "residual_equilibrium_Nm")]) == p["residuals"]["equilibrium_Nm"]
    # the forces are not all zero: the fingers' weight must be carried
    forces = np.array([[float(table[(k, m, "force_N")]) for m in MUSCLES] for k in range(n)])
    assert np.all(forces.max(axis=1) > 1e-3)


def test_csv_to_stdout(capsys):
    code, out, err = run(capsys, "solve", TABLE2, "--csv", "-")
    assert code == 0, err
    rows = list(csv.reader(io.StringIO(out)))
    assert rows[0] == ["posture", "muscle", "quantity", "value"]
    assert all(len(r) == 4 for r in rows)  # nothing but the CSV on stdout


def test_trace_file(capsys, tmp_path):
    tpath, jpath = tmp_path / "trace.json", tmp_path / "out.json"
    code, out, err = run(capsys, "solve", TABLE2, "--trace", tpath, "--json", jpath, "--quiet")
    assert code == 0, err
    trace = json.loads(tpath.read_text(encoding="utf-8"))
    doc = json.loads(jpath.read_text(encoding="utf-8"))
    assert [p["index"] for p in trace["postures"]] == [0]
    its = trace["postures"][0]["iterations"]
    assert isinstance(its, list) and len(its) >= 1
    assert len(its) == doc["postures"][0]["iterations"]
    bmax = (0.5, 1.0, 1.0, 1.0)
    for rec in its:
        for key in ("merit", "cost", "residual"):
            assert isinstance(rec[key], float) and math.isfinite(rec[key]), key
        assert rec["cost"] >= 0 and rec["residual"] >= 0
        assert list(rec["beta"]) == ["EDC", "LU", "RI", "UI"]  # by muscle name
        assert all(-1e-12 <= b <= bm + 1e-12 for b, bm in zip(rec["beta"].values(), bmax, strict=False))
    # the coupling residual (N·m) ends below where it starts
    assert its[-1]["residual"] <= its[0]["residual"]


def test_trace_file_of_a_trajectory(capsys, tmp_path):
    problem = write(tmp_path, "short.toml", SHORT_TRAJECTORY)
    tpath = tmp_path / "trace.json"
    code, out, err = run(capsys, "solve", problem, "--trace", tpath, "--quiet")
    assert code == 0, err
    trace = json.loads(tpath.read_text(encoding="utf-8"))
    assert [p["index"] for p in trace["postures"]] == list(range(7))
    assert sum(len(p["iterations"]) for p in trace["postures"]) >= 1


# --------------------------------------------------------------------------- --help


def test_help_mentions_both_methods(capsys):
    code, out, err = run(capsys, "solve", "--help")
    assert code == 0
    assert "alternating" in out and "slsqp" in out
    assert "--method" in out and "--qp-solver" in out and "--csv" in out and "--trace" in out


# --------------------------------------------------------------------------- a real process


@pytest.mark.slow
def test_subprocess_json_to_stdout(table2_doc):
    proc = subprocess.run([sys.executable, "-m", "relaxfinger", "solve", "problems/table2.toml", "--json", "-"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["postures"][0]["status"] == "optimal"
    # the same answer as in-process
    _, out, _ = table2_doc
    mine = json.loads(out)["postures"][0]
    theirs = doc["postures"][0]
    for m in MUSCLES:
        assert theirs["force_N"][m] == pytest.approx(mine["force_N"][m], rel=1e-9, abs=1e-15)
    assert theirs["cost"] == pytest.approx(mine["cost"], rel=1e-12)


@pytest.mark.slow
def test_solver_banners_stay_off_stdout():
    """HiGHS prints a banner from C to standard output whenever it starts; with
    ``--json -`` standard output must still hold the JSON document and nothing else."""
    import cvxpy as cp

    if "HIGHS" not in cp.installed_solvers():
        pytest.skip("HiGHS is not installed")
    proc = subprocess.run([sys.executable, "-m", "relaxfinger", "solve", "problems/table2.toml",
                           "--qp-solver", "HIGHS", "--json", "-"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)  # fails if anything else reached stdout
    assert doc["qp_solver"] == "HIGHS"
    assert doc["postures"][0]["status"] == "optimal"


def test_no_certify_skips_the_lower_bound(capsys):
    code, out, err = run(capsys, "solve", TABLE2, "--json", "-")
    assert code == 0
    bound = json.loads(out)["postures"][0]["lower_bound"]
    assert bound is not None and bound <= json.loads(out)["postures"][0]["cost"]
    code, out, err = run(capsys, "solve", TABLE2, "--no-certify", "--json", "-")
    assert code == 0
    p = json.loads(out)["postures"][0]
    assert p["lower_bound"] is None and p["gap"] is None and p["status"] == "optimal"


@pytest.mark.parametrize("method", ["alternating", "lifted", "slsqp", "ipopt"])
def test_the_documents_qp_solver_is_the_results(capsys, method):
    """The JSON that solve streams names the QP solver the result records, by the same
    rule: the alternation's solver in capitals, given in any case; none for a method that
    takes none."""
    from relaxfinger.io.problem import load_problem
    from relaxfinger.methods import METHODS
    from relaxfinger.methods.base import AlternatingOptions, Options
    from relaxfinger.pipeline import solve

    if METHODS[method].requires:
        pytest.importorskip(METHODS[method].requires[0])
    code, out, err = run(capsys, "solve", TABLE2, "--method", method, "--qp-solver", "osqp", "--json", "-")
    assert code == 0, err
    result = solve(load_problem(TABLE2), method, Options(alternating=AlternatingOptions(qp_solver="osqp")))
    assert json.loads(out)["qp_solver"] == result.qp_solver == ("OSQP" if method == "alternating" else None)
