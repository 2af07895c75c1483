"""`relaxfinger explain` and `solve --trace`: the text and its numbers, the prices against
finite differences of the optimal cost, the trace format."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from relaxfinger.cli import main
from relaxfinger.io.problem import load_problem, problem_from_arrays
from relaxfinger.model.params import BETA_MUSCLES
from relaxfinger.pipeline import solve
from relaxfinger.studies.explain import explain

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = str(ROOT / "problems" / "table2.toml")
CLOSING = str(ROOT / "problems" / "closing_opening.toml")


@pytest.fixture(scope="module")
def table2():
    problem = load_problem(TABLE2)
    return problem, explain(problem, 0)


def test_explain_has_every_part(table2):
    _, (text, facts) = table2
    for head in ("1. The posture", "2. Why the lifted formulation is exact", "3. Step 1", "4. Step 2",
                 "5. The alternation", "6. Duals as joint-moment prices", "7. Active constraints",
                 "8. The certificate"):
        assert head in text, head
    qp = facts["forces_qp"]
    assert qp["dpp"] and facts["beta_qp"]["dpp"]
    # The forces QP of one posture: d (6), z (6), c (3) — 15 variables; P is the
    # identity on z and c (½‖z‖² + ½‖c‖²) and zero on d.
    assert qp["P"].shape == (15, 15) and qp["A"].shape[1] == 15
    assert sorted(np.round(qp["P"].diagonal(), 12)) == [0.0] * 6 + [1.0] * 9
    assert "silent muscles (F = 0): FDP, FDS" in text


def test_prices_are_the_derivative_of_the_optimal_cost(table2):
    """λ_j = ∂(optimal cost)/∂M_ext,j: central differences of certified solves."""
    problem, (_, facts) = table2
    lam = facts["lambda"]
    base = problem.mext[0]
    for j in range(3):
        h = 1e-3 * abs(base[j])
        costs = []
        for s in (+1, -1):
            m = base.copy()
            m[j] += s * h
            costs.append(solve(problem_from_arrays("fd", problem.theta[0], m)).postures[0].cost)
        assert (costs[0] - costs[1]) / (2 * h) == pytest.approx(lam[j], rel=1e-4)


def test_trace_json_has_beta_by_name(tmp_path, capsys):
    trace = tmp_path / "trace.json"
    assert main(["solve", TABLE2, "--trace", str(trace), "--quiet"]) == 0
    doc = json.loads(trace.read_text())
    its = doc["postures"][0]["iterations"]
    assert doc["postures"][0]["index"] == 0 and its
    for it in its:
        assert set(it["beta"]) == set(BETA_MUSCLES)
        assert {"merit", "cost", "residual"} <= set(it)


@pytest.mark.slow
def test_explain_command_and_html(tmp_path, capsys):
    page = tmp_path / "explain.html"
    assert main(["explain", CLOSING, "--posture", "150", "--html", str(page)]) == 0
    out = capsys.readouterr().out
    assert "posture 150" in out and "canonical QP" in out
    html = page.read_text(encoding="utf-8")
    assert html.count('src="data:image/png;base64,') == 3


def test_explain_bad_posture_exits_2(capsys):
    assert main(["explain", TABLE2, "--posture", "3"]) == 2
    assert "postures 0 … 0" in capsys.readouterr().err


#: CVXPY's own words that must not reach a reader of explain: atoms, classes, its str().
CVXPY_WORDS = ("quad_over_lin", "sum_squares", "power(", "Parameter(", "Variable(", "multiply(", "Minimize",
               "minimize ", "@ ", "None, False", "Expression", "SOC constraints", "PSD constraints")


def test_explain_prints_the_subproblems_as_mathematics(table2):
    _, (text, _) = table2
    for word in CVXPY_WORDS:
        assert word not in text, word
    assert "minimise   ½ ‖z‖² + gᵀd + ½ ‖c‖²" in text
    for line in ("subject to z = √h ∘ d", "lower ≤ d", "d ≤ upper", "c = J d + c0"):
        assert line in text, line
    assert "minimise   ½ ‖r‖²" in text and "subject to r = B β + b0" in text and "β ≤ β_max" in text
    assert "g (gradient of Σ φ_i at the current point, in the scaled units) =" in text


def test_math_form_of_hand_written_expressions():
    import cvxpy as cp

    from relaxfinger.studies.explain import math_form

    x = cp.Variable(3, name="x")
    A = cp.Parameter((2, 3), name="A")
    b = cp.Parameter(2, name="b")
    g = cp.Parameter(3, name="gradient")
    assert math_form(cp.sum_squares(x)) == "‖x‖²"
    assert math_form(0.5 * cp.sum_squares(A @ x + b)) == "½ ‖A x + b‖²"
    assert math_form(g @ x) == "gᵀx"
    assert math_form(A @ x == b) == "A x = b"
    assert math_form(x >= 0) == "0 ≤ x"
    assert math_form(-x <= 2) == "−x ≤ 2"
