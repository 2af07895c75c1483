"""The ``lifted`` method's word on a posture whose LP it could not solve: only a proof of
infeasibility from HiGHS says the muscles cannot balance the load (docs/method.md §6.6)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from relaxfinger.formulation.block import PostureBlock
from relaxfinger.formulation.feasibility import diagnose
from relaxfinger.io.problem import load_problem, problem_from_arrays
from relaxfinger.methods.base import Options
from relaxfinger.methods.lifted import solve_lifted
from relaxfinger.methods.workspace import Workspace
from relaxfinger.pipeline import assemble, solve

ROOT = Path(__file__).resolve().parents[1]


def _lifted(problem, lp_options=None):
    raw = solve_lifted(PostureBlock.of(problem), problem.params, Options(), Workspace(), lp_options=lp_options)
    return assemble(problem, "lifted", Options(), raw, certify=False)


def test_lp_stopped_early_is_a_failure_with_highs_message_not_infeasibility():
    """Table 2 with HiGHS stopped after one simplex iteration (scipy's ``maxiter``, a real
    run): the LP proves nothing, so the posture is ``failed`` with HiGHS's reason, not
    "infeasible: the muscles cannot balance the load". Unhindered, the same LP and polish
    give the optimum that alternating finds, so the iteration limit was the only cause."""
    problem = load_problem(ROOT / "problems" / "table2.toml")
    stopped = _lifted(problem, {"maxiter": 1}).postures[0]
    assert stopped.status == "failed"
    assert "the LP relaxation stopped:" in stopped.message
    assert "iteration limit" in stopped.message.lower()
    assert "cannot balance" not in stopped.message
    # The load can be balanced (relaxfinger's own feasibility LP finds no obstruction).
    assert diagnose(PostureBlock.of(problem).rows(0), problem.params) is None
    full = _lifted(problem).postures[0]
    assert full.status == "optimal"
    alternating = solve(problem, certify=False).postures[0]
    assert abs(full.cost - alternating.cost) <= 1e-10 * alternating.cost


def test_lp_proven_infeasible_still_says_the_load_cannot_be_balanced():
    """Table 2's moments read in N·m instead of N·mm (a thousand times the load) are beyond
    what the muscles can make: HiGHS proves the LP infeasible, and the message says so; the
    independent feasibility LP of relaxfinger.formulation.feasibility agrees (status infeasible). The
    posture solved beside it in the same stacked LP is unaffected."""
    table2 = load_problem(ROOT / "problems" / "table2.toml")
    theta = np.repeat(table2.theta, 2, axis=0)
    mext = np.stack([table2.mext[0] * 1000.0, table2.mext[0]])
    raw = solve_lifted(PostureBlock.law(theta, mext, table2.params), table2.params, Options(), Workspace())
    assert raw.messages[0] == "the lifted relaxation is infeasible: the muscles cannot balance the load"
    assert "stopped" not in raw.messages[1] and "infeasible" not in raw.messages[1]
    result = assemble(problem_from_arrays("table2_in_nm", theta, mext), "lifted", Options(), raw,
                      certify=False)
    assert [p.status for p in result.postures] == ["infeasible", "optimal"]


def test_timings_are_the_stages_of_the_solve():
    """``timings`` holds the seconds of the LPs and the polishes, and the total, which
    includes both."""
    problem = load_problem(ROOT / "problems" / "table2.toml")
    raw = solve_lifted(PostureBlock.of(problem), problem.params, Options(), Workspace())
    assert set(raw.timings) == {"lp", "polish", "total"}
    assert raw.timings["total"] == raw.time_s
    assert 0 < raw.timings["lp"] + raw.timings["polish"] <= raw.timings["total"]
