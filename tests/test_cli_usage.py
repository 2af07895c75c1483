"""Usage errors in one line, a quiet run that exits 1 still saying why, and odd inputs to
every command ending in a message, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest
from cli_cases import run

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = ROOT / "problems" / "table2.toml"

ONE_LINE_USAGE = [
    ([], "the following arguments are required: COMMAND", "relaxfinger --help"),
    (["frobnicate"], "invalid choice: 'frobnicate'", "relaxfinger --help"),
    (["validate"], "the following arguments are required: PROBLEM.toml", "relaxfinger validate --help"),
    (["solve"], "the following arguments are required: PROBLEM.toml", "relaxfinger solve --help"),
    (["solve", TABLE2, "--method"], "argument --method: expected one argument", "relaxfinger solve --help"),
    (["solve", TABLE2, "--starts", "many"], "argument --starts: invalid int value: 'many'", "relaxfinger solve --help"),
    (["solve", TABLE2, "extra.toml"], "unrecognized arguments: extra.toml", "relaxfinger solve --help"),
    (["report", TABLE2], "the following arguments are required: --out", "relaxfinger report --help"),
    (["report", TABLE2, "--out", "x", "--bogus"], "unrecognized arguments: --bogus", "relaxfinger report --help"),
    (["compare", "--out", "x"], "the following arguments are required: PROBLEM", "relaxfinger compare --help"),
    (["compare", TABLE2, "--out", "x", "--time-limit", "soon"], "invalid float value: 'soon'",
     "relaxfinger compare --help"),
    (["explain", TABLE2, "--posture", "first"], "argument --posture: invalid int value: 'first'",
     "relaxfinger explain --help"),
    (["sweep", TABLE2], "the following arguments are required: --samples, --out", "relaxfinger sweep --help"),
    (["sweep", TABLE2, "--samples", "1", "--out", "x", "--workers"], "argument --workers: expected one argument",
     "relaxfinger sweep --help"),
]


@pytest.mark.parametrize("argv, words, hint", ONE_LINE_USAGE)
def test_usage_errors_are_one_line(capsys, argv, words, hint):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1, err
    assert err.startswith("relaxfinger: error: ") and words in err and f"(see '{hint}')" in err, err
    assert "usage:" not in err


def infeasible_table2(tmp_path: Path) -> Path:
    """The README's Table 2 read in N·m: no forces balance it (docs/model.md §9)."""
    path = tmp_path / "t2_nm.toml"
    path.write_text(TABLE2.read_text(encoding="utf-8").replace('units = "N*mm"', 'units = "N*m"'), encoding="utf-8")
    return path


@pytest.mark.parametrize("method", ["alternating", "lifted", "slsqp"])
def test_quiet_solve_that_exits_1_says_why_in_one_line(tmp_path, capsys, method):
    code, out, err = run(capsys, "solve", infeasible_table2(tmp_path), "--method", method, "--quiet")
    assert code == 1 and out == ""
    assert err.startswith("relaxfinger: 1 of 1 posture infeasible (first: posture 0: the muscles cannot balance")
    assert len(err.splitlines()) == 1


@pytest.mark.slow
def test_quiet_report_that_exits_1_says_why_in_one_line(tmp_path, capsys):
    code, out, err = run(capsys, "report", infeasible_table2(tmp_path), "--out", tmp_path / "r", "--quiet")
    assert code == 1 and out == "" and len(err.splitlines()) == 1
    assert err.startswith("relaxfinger: 1 of 1 posture infeasible (first: posture 0: ")


@pytest.mark.slow
def test_quiet_sweep_that_exits_1_says_why_in_one_line(tmp_path, capsys):
    code, out, err = run(capsys, "sweep", infeasible_table2(tmp_path), "--samples", "2", "--vary", "fmax=1%",
                         "--workers", "0", "--out", tmp_path / "s", "--quiet")
    assert code == 1 and out == "" and len(err.splitlines()) == 1
    assert err.startswith("relaxfinger: 2 of 2 samples have no optimal answer at some posture "
                          "(2 of 2 posture solves: 2 infeasible)"), err


def test_quiet_runs_that_succeed_say_nothing(tmp_path, capsys):
    assert run(capsys, "solve", TABLE2, "--quiet") == (0, "", "")


# --------------------------------------------------------------------------- odd inputs


def test_explain_of_an_infeasible_posture_shows_the_diagnosis_and_exits_1(tmp_path, capsys):
    code, out, _ = run(capsys, "explain", infeasible_table2(tmp_path))
    assert code == 1
    assert "6. Why there is no answer (infeasible)" in out
    assert "the muscles cannot balance the three moments together" in out
    # The per-joint ranges of the diagnosis: Table 2 needs −500 N·mm of the muscles at the DIP.
    assert "DIP: needs -500, range [" in out
    assert "8. The certificate" not in out and "proven lower bound" not in out


@pytest.mark.slow
def test_explain_page_of_an_infeasible_posture_is_written_and_exits_1(tmp_path, capsys):
    page = tmp_path / "page.html"
    code, _, _ = run(capsys, "explain", infeasible_table2(tmp_path), "--html", page)
    assert code == 1
    html = page.read_text(encoding="utf-8")
    assert "Why there is no answer" in html and html.count('src="data:image/png;base64,') == 3


@pytest.mark.parametrize("qp_solver", ["OSQP", "SCS", "HIGHS"])
def test_explain_with_every_installed_qp_solver(capsys, qp_solver):
    """OSQP and HiGHS take CVXPY's QP form (A x = b, F x ≤ g), CLARABEL and SCS the conic
    form (A x + s = b): explain prints the one its solver gets."""
    from relaxfinger.methods import installed_qp_solvers
    if qp_solver not in installed_qp_solvers():
        pytest.skip(f"{qp_solver} not installed")
    code, out, _ = run(capsys, "explain", TABLE2, "--qp-solver", qp_solver)
    assert code == 0 and f"canonical QP for {qp_solver}" in out
    assert ("F x ≤ g" in out) == (qp_solver in ("OSQP", "HIGHS"))


def test_explain_of_a_zero_load_needs_no_qp(tmp_path, capsys):
    path = tmp_path / "zero.toml"
    path.write_text('name = "zero"\n[postures]\nangles = [[0.1, 0.2, 0.3]]\n[load]\nkind = "moments"\n'
                    'moments = [0.0, 0.0, 0.0]\n', encoding="utf-8")
    code, out, _ = run(capsys, "explain", path)
    assert code == 0 and "cost 0, proven lower bound 0" in out


@pytest.mark.parametrize("extra, words", [
    (["--methods", ""], "--methods: expected a value, got ''"),
    (["--methods", "alternating", "--qp-solvers", ""], "--qp-solvers: expected a value, got ''"),
    (["--methods", "slsqp", "--tolerances", ""], "--tolerances: expected a value, got ''"),
    (["--methods", ","], "nothing to compare"),
])
def test_compare_with_nothing_to_compare_is_bad_input(tmp_path, capsys, extra, words):
    code, _, err = run(capsys, "compare", TABLE2, "--out", tmp_path / "c", "--quiet", *extra)
    assert code == 2 and words in err and len(err.splitlines()) == 1
    assert not (tmp_path / "c").exists()


def test_a_spread_beyond_floating_point_is_bad_input(tmp_path, capsys):
    code, _, err = run(capsys, "sweep", TABLE2, "--samples", "2", "--workers", "0", "--vary", "fmax=1e300",
                       "--out", tmp_path / "s")
    assert code == 2 and "--vary: the spread of fmax must be at most 1000%" in err
    assert not (tmp_path / "s").exists()


def test_a_bug_is_one_line_not_a_traceback(capsys, monkeypatch):
    """Whatever goes wrong inside a command ends in one line and exit status 1."""
    import relaxfinger.cli as cli

    def broken(args):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setitem(cli.COMMANDS, "validate", cli.COMMANDS["validate"].__class__(
        **{**cli.COMMANDS["validate"].__dict__, "run": broken}))
    code = cli.main(["validate", str(TABLE2)])
    err = capsys.readouterr().err
    assert code == 1 and err.startswith("relaxfinger: error: internal error: ZeroDivisionError: division by zero")
    assert "Traceback" not in err and len(err.splitlines()) == 1
