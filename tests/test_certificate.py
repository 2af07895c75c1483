"""The certificate of global optimality (relaxfinger.bounds exact dual, relaxfinger.branch,
relaxfinger.certify) and the lifted method: bounds checked against brute force and
against every feasible point the direct-NLP methods find, the gap target measured on the
trajectory, a seeded random set and near-capacity loads."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog

from relaxfinger.bounds import exact_dual_bound, inner_minimum
from relaxfinger.extensor import lifted_matrices
from relaxfinger.geometry import moment_arms
from relaxfinger.muscle import max_force_ratio
from relaxfinger.params import DEFAULT
from relaxfinger.problem import load_problem, problem_from_arrays
from relaxfinger.relaxation import relax
from relaxfinger.solve import solve
from relaxfinger.solvers.base import SolverOptions
from test_bounds import random_problem

ROOT = Path(__file__).resolve().parents[1]
GAP = 1e-6


def near_capacity_problem(seed: int, n: int, lo: float = 0.90, hi: float = 0.99):
    """Loads at ``lo``–``hi`` of the largest the muscles can balance in a random direction:
    for each posture a unit direction d, then s_max = max s such that A_F F + A_w w = s d
    with 0 ≤ F ≤ Fmax·cap and 0 ≤ w ≤ β_max F (an LP by HiGHS, independent of the
    solvers), and M_ext = −t s_max d with t uniform in [lo, hi]."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform([0, 0, 0], np.radians([90, 110, 90]), (n, 3))
    AF, Aw = lifted_matrices(moment_arms(theta, DEFAULT), DEFAULT)
    cap = max_force_ratio(DEFAULT) * DEFAULT.fmax
    mext = np.zeros((n, 3))
    sel = [5, 2, 3, 4]  # EDC, LU, RI, UI: the muscles of β
    A_ub = np.zeros((4, 11))
    for j, m in enumerate(sel):
        A_ub[j, 6 + j], A_ub[j, m] = 1.0, -DEFAULT.beta_max[j]
    for k in range(n):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        res = linprog(np.r_[np.zeros(10), -1.0], A_ub=A_ub, b_ub=np.zeros(4),
                      A_eq=np.hstack([AF[k], Aw[k], -d[:, None]]), b_eq=np.zeros(3),
                      bounds=[(0, c) for c in cap] + [(0, None)] * 5, method="highs")
        assert res.status == 0
        mext[k] = -rng.uniform(lo, hi) * (-res.fun) * d
    return problem_from_arrays(f"near_capacity_{seed}", theta, mext)


def _G(a, e, c, ia):
    """X² + cX + a² + (ε/0.5)² with X = a f(ε) + fp(ε), Maurel f and the passive law
    written out here (docs/model.md §5)."""
    if ia >= 1.0:
        f = np.exp(-(2.727277 * np.log1p(e)) ** 2)
    else:
        p = 0.96343 * (1 - 1 / ia)
        f = np.exp(-(((1 + e) ** p - 1) / (0.35327 * (1 - ia))) ** 2)
    X = a * f + 0.03 * (np.exp(7.0 * e) - 1)
    return X, X * X + c * X + a * a + (e / 0.5) ** 2


@pytest.mark.parametrize("c", [-4.0, -2.0, -0.7, -0.05, 0.0, 0.3, 5.0])
def test_inner_minimum_brackets_a_brute_force_minimum(c):
    """lower ≤ the least G on a dense (a, ε) grid (a feasible value) ≤ ... and the grid's
    least value is within its resolution of upper; also restricted to a force window."""
    e = np.linspace(-0.5, 0.5, 4001)[:, None]
    a = np.linspace(0.0, 1.0, 1001)[None, :]
    for i, ia in enumerate(DEFAULT.ia):
        X, G = _G(a, e, c, ia)
        for lo, hi in ((0.0, None), (0.3, 0.6), (0.95, None)):
            top = max_force_ratio(DEFAULT)[i] if hi is None else hi
            feas = (X >= lo) & (X <= top)
            brute = G[feas].min()
            low, up, x = inner_minimum(np.array([c]), np.array([i]), DEFAULT, lo=np.array([lo]),
                                       hi=np.array([top]), tol=1e-13)
            assert low[0] <= brute + 1e-15, (i, lo, hi)
            assert low[0] <= up[0] <= brute + 1e-15
            assert up[0] - low[0] <= 1e-11
            assert lo - 1e-12 <= x[0] <= top + 1e-12
            # The grid resolves the minimum to about 1e-4 here.
            assert brute - low[0] <= 2e-3


def test_relaxation_point_balances_and_its_multipliers_bound():
    problem = random_problem(4, 30)
    AF, Aw = lifted_matrices(problem.moment_arms_m, DEFAULT)
    rl = relax(AF, Aw, problem.mext, DEFAULT)
    assert rl.feasible.all()
    fmax = DEFAULT.fmax
    sel = [5, 2, 3, 4]
    moment = np.einsum("pjm,pm->pj", AF * fmax, rl.x) + np.einsum("pjb,pb->pj", Aw * fmax[sel], rl.omega)
    assert np.abs(moment + problem.mext).max() <= 1e-9
    assert np.all(rl.omega >= -1e-12) and np.all(rl.omega <= DEFAULT.beta_max * rl.x[:, sel] + 1e-9)
    # Its λ is an approximate dual solution: the exact dual function there is a bound.
    cost = np.array([p.cost for p in solve(problem).postures])
    lb = exact_dual_bound(AF, Aw, problem.mext, DEFAULT, rl.lam)[0]
    assert np.all(lb <= cost * (1 + 1e-12))
    assert np.all(lb >= 0.5 * cost)


@pytest.mark.parametrize("name", ["closing_opening", "table2"])
def test_gap_within_target_on_the_problem_files(name):
    doc = solve(load_problem(ROOT / "problems" / f"{name}.toml")).to_json()
    gaps = np.array([p["gap"] for p in doc["postures"]])
    assert all(p["status"] == "optimal" for p in doc["postures"])
    assert np.all(gaps >= 0.0) and gaps.max() <= GAP, gaps.max()


def test_gap_within_target_on_a_seeded_random_set():
    doc = solve(random_problem(1, 200)).to_json()
    gaps = np.array([p["gap"] for p in doc["postures"]])
    assert np.all(gaps >= 0.0) and gaps.max() <= GAP, gaps.max()


@pytest.fixture(scope="module")
def near_capacity():
    problem = near_capacity_problem(3, 60)
    return problem, solve(problem)


def test_near_capacity_loads_are_certified_or_reported(near_capacity):
    """Loads at 90–99 % of what the muscles can balance: every posture optimal, and each
    either within the gap target or listed with its gap and the reason."""
    problem, result = near_capacity
    doc = result.to_json()
    for p in doc["postures"]:
        assert p["status"] == "optimal", p["message"]
        cert = p["certificate"]
        if p["gap"] > GAP:
            assert cert["reason"] and cert["closed_by"] is None
        else:
            assert cert["closed_by"] in ("dual", "refinement", "branch and bound")
    closed = sum(p["gap"] <= GAP for p in doc["postures"])
    assert closed >= 0.95 * len(doc["postures"])


def test_certificates_are_valid_against_slsqp_and_ipopt_multistart(near_capacity):
    """No feasible point that 8-start SLSQP or IPOPT finds on 40 random and 60
    near-capacity postures lies below the reported lower bound."""
    methods = ["slsqp"]
    try:
        import casadi  # noqa: F401
        methods.append("ipopt")
    except ImportError:
        pass
    random = random_problem(21, 40)
    cases = [(random, solve(random)), near_capacity]
    checked = 0
    for problem, result in cases:
        lbs = np.array([p.lower_bound for p in result.postures])
        assert np.all(np.isfinite(lbs))
        for method in methods:
            runs = solve(problem, method, SolverOptions(starts=8, seed=3), certify=False).extra["multistart"]
            for k, posture_runs in enumerate(runs):
                for run in posture_runs:
                    if run["feasible"] and np.isfinite(run["cost"]):
                        checked += 1
                        assert run["cost"] >= lbs[k] * (1 - 1e-12), (problem.name, method, k, run["cost"], lbs[k])
    assert checked >= 400


def test_refinement_and_branch_and_bound_beyond_the_dual_bound():
    """Five postures at 99–99.9 % of capacity where the bound at the answer's
    multipliers leaves a gap: a muscle sits a hair below its capacity, where φ' grows
    without bound. The refinement or the branch and bound then runs; each posture ends
    within the target or with its gap and reason, and no bound lies above a feasible
    point of 8-start SLSQP."""
    whole = near_capacity_problem(5, 100, 0.99, 0.999)
    sel = [9, 50, 64, 70, 74]
    problem = problem_from_arrays("beyond_dual", whole.theta[sel], whole.mext[sel])
    doc = solve(problem).to_json()
    stages = [p["certificate"]["closed_by"] for p in doc["postures"]]
    assert "dual" not in stages
    for p in doc["postures"]:
        assert p["status"] == "optimal"
        assert p["gap"] <= GAP or (p["certificate"]["reason"] and p["certificate"]["nodes"] > 0)
    assert sum(p["gap"] <= GAP for p in doc["postures"]) >= 4
    multistart = solve(problem, "slsqp", SolverOptions(starts=8, seed=0), certify=False).extra["multistart"]
    for p, runs in zip(doc["postures"], multistart):
        for run in runs:
            if run["feasible"]:
                assert run["cost"] >= p["lower_bound"] * (1 - 1e-12)
        # Where the certificate found a cheaper point, it replaced the answer.
        if p["certificate"].get("improved"):
            assert p["cost"] < p["certificate"]["method_cost"]


def test_branch_and_bound_finds_the_global_optimum_from_a_poor_local_one():
    """Table 2 from SLSQP's worst local optimum of 20 random starts: the search over
    force ratios finds the certified optimum and closes the gap."""
    from relaxfinger.bounds import stationarity_multipliers
    from relaxfinger.branch import branch_and_bound
    from relaxfinger.muscle import invert_force

    from relaxfinger.muscle import hill_force
    from relaxfinger.solvers.slsqp import PostureNLP

    problem = load_problem(ROOT / "problems" / "table2.toml")
    ref = solve(problem).postures[0]
    AF, Aw = lifted_matrices(problem.moment_arms_m, DEFAULT)
    nlp = PostureNLP(AF[0], Aw[0], problem.mext[0], DEFAULT)
    rng = np.random.default_rng(0)
    ends = [nlp.solve(nlp.random_start(rng), 1e-12, 200) for _ in range(20)]
    z = max((z for z, rec in ends if rec["success"]), key=nlp.cost)
    assert nlp.cost(z) > ref.cost * 1.01
    eps, act, beta = z[:6], z[6:12], z[12:]
    F = hill_force(act, eps)
    x = F / DEFAULT.fmax
    lam = stationarity_multipliers(AF, Aw, DEFAULT, F[None], beta[None], invert_force(x[None]).dphi)[0]
    bb = branch_and_bound(AF[0], Aw[0], problem.mext[0], DEFAULT, x, beta, eps, lam)
    assert bb.improved and bb.closed
    assert bb.cost == pytest.approx(ref.cost, rel=1e-9)
    assert bb.lower <= ref.cost and (bb.cost - bb.lower) / bb.cost <= GAP


def test_lifted_method_agrees_with_alternating_and_certifies():
    for problem in (load_problem(ROOT / "problems" / "closing_opening.toml"), random_problem(2, 60)):
        alt = solve(problem)
        lif = solve(problem, "lifted")
        assert all(p.status == "optimal" and p.certified for p in lif.postures)
        ca = np.array([p.cost for p in alt.postures])
        cl = np.array([p.cost for p in lif.postures])
        assert np.max(np.abs(cl - ca) / ca) <= 1e-9
        assert max(p.to_json()["gap"] for p in lif.postures) <= GAP


def test_branch_and_bound_closes_a_gap_the_answer_left():
    """A posture at 90–99 % of capacity (seed 6, posture 152 of 300) where the
    alternating answer is a local optimum 0.24 % above the global one and the refinement
    from it does not get out: the branch and bound's relaxed points lead the direct NLP
    to the global optimum, whose multipliers close the gap."""
    whole = near_capacity_problem(6, 300)
    problem = problem_from_arrays("bb_closes", whole.theta[[152]], whole.mext[[152]])
    p = solve(problem).to_json()["postures"][0]
    cert = p["certificate"]
    assert cert["closed_by"] == "branch and bound" and cert["nodes"] > 0
    assert p["gap"] <= GAP
    assert cert["improved"] and p["cost"] < cert["method_cost"] * (1 - 1e-3)
