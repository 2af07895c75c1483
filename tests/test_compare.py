"""`relaxfinger compare`: configurations, metrics against hand-worked values, the report
folder, reproducible CSVs, skipped and unknown solvers."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import pytest

from relaxfinger.cli import main
from relaxfinger.io.problem import load_problem
from relaxfinger.pipeline import solve
from relaxfinger.render.compare_report import rows_csv
from relaxfinger.studies.compare import COLUMNS, configurations, run_comparison, shifted_geometric_mean

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "problems" / "bench"
SMALL = [str(BENCH / "table2.toml"), str(BENCH / "degenerate.toml")]


def test_shifted_geometric_mean_by_hand():
    t = [0.001, 0.010, 0.100]
    by_hand = math.exp((math.log(0.011) + math.log(0.020) + math.log(0.110)) / 3) - 0.010
    assert shifted_geometric_mean(t) == pytest.approx(by_hand, rel=1e-14)
    assert shifted_geometric_mean([0.5, 0.5]) == pytest.approx(0.5, rel=1e-14)


def test_rows_judged_by_validation_against_the_certified_optimum():
    configs, _ = configurations(["alternating", "slsqp"], ["CLARABEL"], [1e-8], ["warm", "cold"])
    rows, refs = run_comparison(SMALL, configs)
    ref = solve(load_problem(SMALL[1]))
    assert refs["degenerate"]["cost"] == pytest.approx([p.cost for p in ref.postures], rel=1e-12)
    for r in rows:
        assert r["success"] == (r["status"] == "optimal")
        if r["success"]:
            assert r["gap"] == pytest.approx((r["cost"] - r["reference_cost"]) / r["reference_cost"], abs=1e-300) \
                if r["reference_cost"] > 0 else True
            assert r["at_optimum"] == (r["gap"] <= 1e-6)
            # No validated point lies below the certified optimum by more than rounding.
            assert r["gap"] >= -1e-9
    assert len(rows) == len(configs) * 13


@pytest.mark.slow
def test_two_runs_give_the_same_csv_apart_from_timing():
    configs, _ = configurations(["alternating", "lifted", "slsqp"], ["CLARABEL", "OSQP"], [1e-10], ["warm", "cold"])
    a = rows_csv(run_comparison(SMALL, configs)[0])
    b = rows_csv(run_comparison(SMALL, configs)[0])

    def untimed(text):
        rows = list(csv.reader(io.StringIO(text)))
        assert rows[0] == list(COLUMNS)
        return [r[:-1] for r in rows]

    assert untimed(a) == untimed(b)
    assert a != "" and len(untimed(a)) == 1 + len(configs) * 13


@pytest.mark.slow
def test_compare_writes_the_report_and_lists_skipped_solvers(tmp_path, capsys):
    out = tmp_path / "cmp"
    code = main(["compare", *SMALL, "--methods", "alternating,lifted", "--qp-solvers", "CLARABEL,GUROBI",
                 "--out", str(out), "--quiet"])
    assert code == 0
    for name in ("report.md", "report.html", "runs.csv", "summary.json", "manifest.json", "fig_profile.png",
                 "fig_gaps.png"):
        assert (out / name).exists(), name
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "alternating GUROBI: not installed" in md
    summary = json.loads((out / "summary.json").read_text())["summary"]
    assert summary["lifted"]["success_rate"] == 1.0 and summary["lifted"]["at_optimum_rate"] == 1.0
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.count('src="data:image/png;base64,') == 2
    assert "<h1>relaxfinger comparison</h1>" in html and html.count("<h1>") == 1


@pytest.mark.parametrize("args, names", [
    (["--methods", "alternating,newton"], ["newton", "alternating", "slsqp"]),
    (["--qp-solvers", "CLARABEL,FOO"], ["FOO", "OSQP", "SCS"]),
    (["--starts", "hot"], ["hot", "warm", "cold"]),
])
def test_unknown_names_are_usage_errors(tmp_path, capsys, args, names):
    out = tmp_path / "cmp"
    assert main(["compare", SMALL[0], "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("relaxfinger: error:")
    for n in names:
        assert n in err
    assert not out.exists()
