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
    # Every start ends at the optimum there (costs 1e-18 apart): said so, not drawn as an offset axis.
    assert "All 20 end at c*" in html


@pytest.fixture(scope="module")
def table2_figures(table2):
    from relaxfinger.render.explain_page import figures
    from relaxfinger.studies.explain import figure_data

    problem, (_, facts) = table2
    data = figure_data(problem, 0, facts)
    return data, figures(data)


def _drawn_without_offset_text(fig):
    fig.canvas.draw()
    for ax in fig.axes:
        assert ax.xaxis.get_offset_text().get_text() == "" and ax.yaxis.get_offset_text().get_text() == ""


def test_explain_figures_show_one_sweep_as_its_value(table2, table2_figures):
    data, figs = table2_figures
    assert set(figs) == {"phi", "merit", "multistart"}
    for fig in figs.values():
        _drawn_without_offset_text(fig)
    # Table 2 takes one sweep: each panel is a point with its number, not a line.
    assert len(data["trace"]) == 1
    _, (_, facts) = table2
    merit, residual = facts["trace"][0]["merit"], facts["trace"][0]["residual"]
    for ax, value in zip(figs["merit"].axes, (merit, residual), strict=True):
        (line,) = ax.get_lines()
        assert list(line.get_ydata()) == [value] and list(ax.get_xticks()) == [1]
        assert [t.get_text() for t in ax.texts] == [f"{value:.6g}"]
        lo, hi = ax.get_ylim()
        assert lo < value < hi and hi - lo > 0.1 * value  # not a spread of rounding
    # φ_i lies on or above its under-estimator (1 + κ_i) r² for every muscle.
    for m, d in data["phi"].items():
        assert np.all(d["phi"] >= d["floor"] * (1 - 1e-12)), m


def test_multistart_is_drawn_relative_to_the_certified_optimum(table2, table2_figures):
    from relaxfinger.render.explain_page import captions, end_points

    data, figs = table2_figures
    _, (_, facts) = table2
    answer = facts["result"].postures[0]
    ax = figs["multistart"].axes[0]
    lo, hi = ax.get_ylim()
    assert ax.get_yscale() == "log" and lo <= 1e-16 and hi >= 1.0  # decades, not 1e-17 around a cost
    shown = np.sort(np.concatenate([ln.get_ydata() for ln in ax.get_lines()]))
    want = np.sort(np.maximum(np.abs(data["multistart"] / answer.cost - 1), 1e-16))
    assert shown == pytest.approx(want, rel=1e-12)
    # No local optimum lies below the proven lower bound; those within 1e-6 are counted as at it.
    assert np.all(data["multistart"] >= answer.lower_bound * (1 - 1e-9))
    ends = end_points(data)
    at = int(np.sum(np.abs(data["multistart"] / answer.cost - 1) <= 1e-6))
    assert ends["at"] == at and sum(c for _, c in ends["others"]) == data["multistart"].size - at
    assert f"{at} of {data['multistart'].size} end at c*" in captions(data)["multistart"]


@pytest.mark.slow
def test_explain_page_is_one_self_contained_file_with_captions(table2, tmp_path):
    import base64
    import re
    import xml.etree.ElementTree as ET
    from html import escape

    from relaxfinger.render.explain_page import write_explain_html

    problem, (text, facts) = table2
    page = tmp_path / "explain.html"
    write_explain_html(problem, 0, text, facts, page)
    html = page.read_text(encoding="utf-8")
    links = re.findall(r'(?:src|href)="([^"]*)"', html)
    assert links and all(link.startswith("data:") for link in links)  # nothing outside the file
    assert html.count('src="data:image/png;base64,') == 3
    for n in (1, 2, 3):
        assert f"<figcaption><em>Figure {n}. " in html
    assert "merit L = 12.5469" in html  # the one sweep's merit as a number
    svgs = re.findall(r'download="fig_(\w+)\.svg" href="data:image/svg\+xml;base64,([^"]+)"', html)
    pdfs = re.findall(r'download="fig_(\w+)\.pdf" href="data:application/pdf;base64,([^"]+)"', html)
    assert [k for k, _ in svgs] == [k for k, _ in pdfs] == ["phi", "merit", "multistart"]
    for _, data in svgs:
        assert ET.fromstring(base64.b64decode(data)).tag.endswith("svg")
    for _, data in pdfs:
        assert base64.b64decode(data)[:5] == b"%PDF-"
    assert f"<pre>{escape(text)}</pre>" in html  # the text, whole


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
