"""The certificate of global optimality (relaxfinger.certificate.bounds exact dual, relaxfinger.certificate.branch,
relaxfinger.certificate.certify) and the lifted method: bounds checked against brute force and
against every feasible point the direct-NLP methods find, the gap target measured on the
trajectory, a seeded random set and near-capacity loads."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog
from test_bounds import random_problem

from relaxfinger.certificate.bounds import Box, exact_dual_bound, inner_minimum
from relaxfinger.formulation.block import PostureBlock
from relaxfinger.formulation.relaxation import relax
from relaxfinger.io.problem import load_problem, problem_from_arrays
from relaxfinger.methods.base import NlpOptions, Options
from relaxfinger.model.extensor import lifted_matrices
from relaxfinger.model.geometry import moment_arms
from relaxfinger.model.muscle import max_force_ratio
from relaxfinger.model.params import DEFAULT
from relaxfinger.model.point import MusclePoint
from relaxfinger.pipeline import solve

# Numbers that could depend on the CPU, BLAS or thread count: CI runs these again as another machine.
pytestmark = pytest.mark.machine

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


@pytest.mark.parametrize("c", [*(pytest.param(c, marks=pytest.mark.slow) for c in (-4.0, -2.0, -0.7, 0.0, 0.3)),
                               -0.05, pytest.param(5.0, marks=pytest.mark.slow)])
def test_inner_minimum_brackets_a_brute_force_minimum(c):
    """Lower ≤ the least G on a dense (a, ε) grid (a feasible value) ≤ ... and the grid's
    least value is within its resolution of upper; also restricted to a force window."""
    e = np.linspace(-0.5, 0.5, 4001)[:, None]
    a = np.linspace(0.0, 1.0, 1001)[None, :]
    for i, ia in enumerate(DEFAULT.ia):
        X, G = _G(a, e, c, ia)
        for lo, hi in ((0.0, None), (0.3, 0.6), (0.95, None)):
            top = max_force_ratio(DEFAULT)[i] if hi is None else hi
            feas = (X >= lo) & (X <= top)
            brute = G[feas].min()
            box = Box(lo=np.array([lo]), hi=np.array([top]))
            low, up, x = inner_minimum(np.array([c]), np.array([i]), DEFAULT, box, tol=1e-13)
            assert low[0] <= brute + 1e-15, (i, lo, hi)
            assert low[0] <= up[0] <= brute + 1e-15
            assert up[0] - low[0] <= 1e-11
            assert lo - 1e-12 <= x[0] <= top + 1e-12
            # The grid resolves the minimum to about 1e-4 here.
            assert brute - low[0] <= 2e-3


def test_relaxation_point_balances_and_its_multipliers_bound():
    problem = random_problem(4, 30)
    block = PostureBlock.of(problem)
    AF, Aw = block.AF, block.Aw
    rl = relax(block, DEFAULT)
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


@pytest.mark.parametrize("name", ["table2", "closing_opening"])
def test_an_accepted_point_that_spends_the_tolerances_stays_above_the_bound(name):
    """The cheapest use of the checks' slack, built by hand from the certified answer: every
    force lowered by (1 − δ), so that the joint moments miss the load by 0.999 of the
    equilibrium tolerance, and every activation lowered further until the Hill residual is
    0.999 of its tolerance. The checks accept the point, it costs less than the answer (by
    more than a bound of exactly feasible points left: ~1e-12), and not less than the
    reported lower bound."""
    from relaxfinger.certificate.check import equilibrium_tolerance, hill_tolerance, paper_cost, residuals
    from relaxfinger.model.muscle import active_force_length, passive_force_length

    problem = load_problem(ROOT / "problems" / f"{name}.toml")
    params = problem.params
    ps = solve(problem).postures
    F, a, e, beta = (np.array([getattr(p, k) for p in ps]) for k in ("force_N", "activation", "strain", "beta"))
    lower = np.array([p.lower_bound for p in ps])
    delta = 0.999 * equilibrium_tolerance(problem.mext) / np.max(np.abs(problem.mext), axis=1)
    F2 = F * (1.0 - delta)[:, None]
    f, fp = active_force_length(e, params.ia), passive_force_length(e, params.passive_b1, params.passive_b2)
    a2 = (F2 / params.fmax - fp - 0.999 * hill_tolerance(params) / params.fmax) / f
    a2 = np.where(F2 > 0, np.clip(a2, 0.0, 1.0), a)  # a silent muscle keeps its activation
    res = residuals(problem.theta, problem.mext, MusclePoint(F2, a2, e, beta), params)
    assert res.passed().all()
    cost, spent = np.array([p.cost for p in ps]), paper_cost(F2, a2, e, params)
    assert np.all((cost - spent) / cost > 1e-9)           # cheaper than the answer by far more than rounding
    assert np.all(spent >= lower * (1 - 8 * np.finfo(float).eps)), np.max((lower - spent) / cost)


@pytest.mark.slow
def test_certificates_are_valid_against_slsqp_and_ipopt_multistart(near_capacity):
    """No point that relaxfinger's checks accept, of those SLSQP and IPOPT reach from the
    neutral start and 8 random ones on 40 random and 60 near-capacity postures, costs less
    than the reported lower bound: the bound holds for every point within the checks'
    tolerances, not only for exactly feasible ones, so the comparison allows nothing but
    the rounding of the cost's sum."""
    random = random_problem(21, 40)
    cases = [(random, solve(random)), near_capacity]
    checked = 0
    for problem, result in cases:
        lbs = np.array([p.lower_bound for p in result.postures])
        assert np.all(np.isfinite(lbs))
        for k in range(problem.n):
            costs = _multistart_points(problem, k, starts=8, seed=3 + k)
            checked += len(costs)
            for cost in costs:
                assert cost >= lbs[k] * (1 - 32 * np.finfo(float).eps), (problem.name, k, cost, lbs[k])
    assert checked >= 900


@pytest.mark.slow
def test_near_capacity_postures_close_at_the_dual_stage():
    """Five postures at 99–99.9 % of capacity, a muscle a hair below its capacity.

    There φ' grows without bound. With φ' of the model (a ≤ 1) the polish
    reaches the optimum itself — within 1e-9 of the capacity for some muscles — so the
    dual bound at its multipliers closes the gap: every posture is certified at the
    dual stage (to within 1e-9 plus the share of the checks' tolerances), and no bound
    lies above a feasible point of 8-start SLSQP. (With the
    interior branch's φ' beyond a = 1 these needed the refinement or the branch and
    bound.)"""
    whole = near_capacity_problem(5, 100, 0.99, 0.999)
    sel = [9, 50, 64, 70, 74]
    problem = problem_from_arrays("beyond_dual", whole.theta[sel], whole.mext[sel])
    doc = solve(problem).to_json()
    for p in doc["postures"]:
        assert p["status"] == "optimal"
        assert p["certificate"]["closed_by"] == "dual" and p["certified_kkt"]
        # The bound meets the cost but for the share of the checks' tolerances.
        share = _tolerance_share(problem, p)
        assert p["gap"] <= share + 1e-9 and share <= 1e-6, (p["index"], p["gap"], share)
    multistart = solve(problem, "slsqp", Options(nlp=NlpOptions(starts=8, seed=0)), certify=False).multistart
    for p, runs in zip(doc["postures"], multistart, strict=True):
        for run in runs:
            if run["feasible"]:
                assert run["cost"] >= p["lower_bound"] * (1 - 1e-12)


def _tolerance_share(problem, p) -> float:
    """The share of a posture's cost by which points the checks accept may lie below the
    exact optimum, as the bound allows for it (docs/model.md §8): τ Σ|λ_j| + Σ η_i w_i at
    the answer's least-squares multipliers, over the cost."""
    from relaxfinger.certificate.bounds import _costs, acceptance_slack, stationarity_multipliers
    from relaxfinger.model.muscle import invert_force
    from relaxfinger.model.params import BETA_MUSCLES, MUSCLES

    k = p["index"]
    F = np.array([[p["force_N"][m] for m in MUSCLES]])
    beta = np.array([[np.nan if p["beta"][m] is None else p["beta"][m] for m in BETA_MUSCLES]])
    AF, Aw = lifted_matrices(problem.moment_arms_m[k:k + 1], DEFAULT)
    lam = stationarity_multipliers(AF, Aw, DEFAULT, F, beta, invert_force(F / DEFAULT.fmax).dphi)
    slack = acceptance_slack(AF, Aw, problem.mext[k:k + 1], DEFAULT, lam, _costs(AF, Aw, DEFAULT, lam))
    return float(slack[0]) / p["cost"]


def test_branch_and_bound_finds_the_global_optimum_from_a_poor_local_one():
    """Table 2 from SLSQP's worst local optimum of 20 random starts: the search over
    force ratios finds the certified optimum and closes the gap."""
    from relaxfinger.certificate.branch import KKTPoint, branch_and_bound

    problem, AF, Aw, optimum, F, _, eps, beta, lam = _table2_poor_local_optimum()
    bb = branch_and_bound(PostureBlock.of(problem).rows(0), DEFAULT, KKTPoint(F / DEFAULT.fmax, beta, eps, lam))
    assert bb.improved and bb.closed
    assert bb.cost == pytest.approx(optimum, rel=1e-9)
    assert bb.lower <= optimum and (bb.cost - bb.lower) / bb.cost <= GAP


@pytest.mark.slow
def test_lifted_method_agrees_with_alternating_and_certifies():
    for problem in (load_problem(ROOT / "problems" / "closing_opening.toml"), random_problem(2, 60)):
        alt = solve(problem)
        lif = solve(problem, "lifted")
        assert all(p.status == "optimal" and p.kkt_point for p in lif.postures)
        ca = np.array([p.cost for p in alt.postures])
        cl = np.array([p.cost for p in lif.postures])
        assert np.max(np.abs(cl - ca) / ca) <= 1e-9
        assert max(p.to_json()["gap"] for p in lif.postures) <= GAP


@pytest.mark.slow
def test_root_nodes_close_a_gap_the_answer_left():
    """A posture at 90–99 % of capacity (seed 6, posture 152 of 300) where the
    alternating answer is a local optimum 0.24 % above the global one (the lumbrical on
    its passive branch, stretched to ε = 0.5) and the refinement from it does not get
    out: the relaxed point of the root node that keeps that muscle on its active branch
    leads the direct NLP to the global optimum (the lumbrical at full activation just
    below its peak force), whose multipliers close the gap without a search."""
    whole = near_capacity_problem(6, 300)
    problem = problem_from_arrays("bb_closes", whole.theta[[152]], whole.mext[[152]])
    p = solve(problem).to_json()["postures"][0]
    cert = p["certificate"]
    assert cert["closed_by"] == "refinement" and cert["nodes"] == 0
    assert p["gap"] <= GAP
    assert cert["improved"] and p["cost"] < cert["method_cost"] * (1 - 1e-3)
    assert p["strain"]["LU"] < 0.05 and p["activation"]["LU"] == pytest.approx(1.0, abs=1e-6)


def _multistart_points(problem, k, starts: int, seed: int):
    """Costs of the points that relaxfinger's direct NLP (SLSQP, and IPOPT where CasADi is
    installed) reaches at posture k from the neutral start and ``starts`` random ones,
    kept where relaxfinger's independent checks (relaxfinger.certificate.check) pass them."""
    from relaxfinger.certificate.check import onto_bounds, paper_cost, residuals
    from relaxfinger.formulation.direct_nlp import MIN_ITERATIONS, PostureNLP
    from relaxfinger.model.muscle import hill_force

    AF, Aw = lifted_matrices(problem.moment_arms_m[k:k + 1], DEFAULT)
    nlp = PostureNLP(AF[0], Aw[0], problem.mext[k], DEFAULT)
    # SLSQP as the slsqp method runs it (its 200 iterations), to a tighter ftol.
    solvers = [lambda z0: nlp.solve(z0, 1e-14, MIN_ITERATIONS)]
    try:
        from relaxfinger.methods.ipopt import ipopt_nlp
        from relaxfinger.methods.workspace import Workspace
        ip = ipopt_nlp(Workspace(), DEFAULT, 1e-12, 3000)
        solvers.append(lambda z0: ip.solve(nlp, z0))
    except ImportError:
        pass
    rng = np.random.default_rng(seed)
    z0s = [nlp.neutral_start()] + [nlp.random_start(rng) for _ in range(starts)]
    costs = []
    for run in solvers:
        for z0 in z0s:
            z, _ = run(z0)
            if not np.all(np.isfinite(z)):
                continue
            # As the pipeline does: a coordinate a hair outside its bound is moved onto it.
            p = onto_bounds(MusclePoint(hill_force(z[None, 6:12], z[None, :6]), z[None, 6:12], z[None, :6],
                                        z[None, 12:]), DEFAULT)
            if residuals(problem.theta[k:k + 1], problem.mext[k:k + 1], p, DEFAULT).passed()[0]:
                costs.append(float(paper_cost(p.force, p.activation, p.strain, DEFAULT)[0]))
    return costs


@pytest.mark.slow
def test_certified_kkt_only_where_no_cheaper_feasible_point_exists():
    """problems/bench/near_capacity.toml: where a muscle is a hair below its capacity the
    KKT certificate must use the model's φ' (a ≤ 1; 10–89 there, not the interior
    branch's ≈ 4). No posture reported ``certified_kkt`` may have a feasible point
    cheaper by more than 1e-9 relative: points of multistart SLSQP and IPOPT that pass
    relaxfinger's independent checks, and the certificate's own (a point it found, or
    its proven bound, which here must meet the cost). Postures 2, 9, 12 and 14 were
    certified 1.6e-8 to 2.8e-7 above cheaper points (12: 3.5082877 against 3.5082867)."""
    whole = load_problem(ROOT / "problems" / "bench" / "near_capacity.toml")
    sel = [0, 2, 5, 9, 12, 14, 16]
    problem = problem_from_arrays("near_capacity_subset", whole.theta[sel], whole.mext[sel])
    doc = solve(problem).to_json()
    certified = [p for p in doc["postures"] if p["certified_kkt"]]
    assert len(certified) >= 5
    found = 0
    for p in certified:
        k, cost = p["index"], p["cost"]
        cert = p["certificate"]
        # The certificate's own search: a cheaper point it found, and its bound.
        if cert.get("improved"):
            assert cert["method_cost"] <= cost * (1 + 1e-9), (sel[k], cert["method_cost"], cost)
        share = _tolerance_share(problem, p)
        assert p["gap"] <= share + 1e-9 and share <= 1e-6, (sel[k], p["gap"], share)
        others = _multistart_points(problem, k, starts=3, seed=k)
        found += len(others)
        assert cost <= min(others, default=np.inf) * (1 + 1e-9), (sel[k], cost, min(others))
    assert found >= 4 * len(certified)


@functools.lru_cache(maxsize=1)
def _table2_poor_local_optimum():
    """Table 2 and SLSQP's worst local optimum of 20 random starts (more than 1 % above
    the certified optimum): (problem, AF, Aw, optimum cost, F, a, ε, β, λ at the point)."""
    from relaxfinger.certificate.bounds import stationarity_multipliers
    from relaxfinger.formulation.direct_nlp import PostureNLP
    from relaxfinger.model.muscle import hill_force, invert_force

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
    lam = stationarity_multipliers(AF, Aw, DEFAULT, F[None], beta[None], invert_force(F[None] / DEFAULT.fmax).dphi)[0]
    return problem, AF, Aw, ref.cost, F, act, eps, beta, lam


@pytest.mark.slow
def test_branch_and_bound_keeps_nodes_open_when_highs_stops_early():
    """An LP that HiGHS stops at its iteration limit (scipy's ``maxiter``: a real run
    stopped after one simplex iteration) proves nothing about its node. From Table 2's
    poor local optimum the search must then neither drop the nodes as empty (which
    made the poor point's cost its 'bound', above the optimum, and the gap 'closed')
    nor claim a bound above the optimum; the nodes stay open and are counted."""
    from relaxfinger.certificate.branch import KKTPoint, SearchLimits, branch_and_bound

    problem, AF, Aw, optimum, F, act, eps, beta, lam = _table2_poor_local_optimum()
    start = KKTPoint(F / DEFAULT.fmax, beta, eps, lam)
    bb = branch_and_bound(PostureBlock.of(problem).rows(0), DEFAULT, start,
                          SearchLimits(max_nodes=20, lp_options={"maxiter": 1}))
    assert bb.unresolved == bb.nodes > 0
    assert bb.lp_message is not None and "iteration limit" in bb.lp_message.lower()
    assert not bb.closed
    assert bb.lower <= optimum * (1 + 1e-12)
    # With HiGHS unhindered the same search closes the gap (the LPs are solvable).
    full = branch_and_bound(PostureBlock.of(problem).rows(0), DEFAULT, start)
    assert full.closed and full.unresolved == 0


def test_certificate_reports_the_lp_failure_as_the_reason_for_its_gap():
    """The same through the certificate: the gap is reported with HiGHS's reason, and the
    bound stays a bound (at most the optimum)."""
    from relaxfinger.certificate.certify import CheckedAnswer, SearchLimits, certify

    problem, AF, Aw, optimum, F, act, eps, beta, lam = _table2_poor_local_optimum()
    cert = certify(PostureBlock.of(problem), DEFAULT,
                   CheckedAnswer(MusclePoint(F[None], act[None], eps[None], beta[None]), np.array([True])),
                   SearchLimits(max_nodes=8, lp_options={"maxiter": 1}))
    assert cert.lower[0] <= optimum * (1 + 1e-12)
    if cert.stage[0] is None:
        assert "HiGHS" in cert.reason[0] and "iteration limit" in cert.reason[0].lower()
    else:
        # The refinement alone found the optimum and closed the gap, before any LP.
        assert cert.stage[0] == "refinement" and cert.nodes is not None and cert.nodes[0] == 0


def test_branch_and_bound_root_box_covers_the_capacity():
    """The root box must hold every feasible point, a force at capacity included (there
    a = 1 at the peak of f + fp; the inversion finds it). Weak duality at such a point:
    the exact inner minimum over the root box of φ(r) + c r is at most its value at
    r = cap. With a price c = −1000 that rewards force, a box ending at cap (1 − 1e-9)
    gave a 'bound' 9e-10 relative (about 1e-6) above it."""
    from relaxfinger.certificate.branch import root_box
    from relaxfinger.model.muscle import invert_force

    lo, hi = root_box(DEFAULT)
    cap = max_force_ratio(DEFAULT)
    assert np.all(lo == 0.0) and np.all(hi >= cap)
    at_cap = invert_force(cap)
    assert np.all(at_cap.feasible) and np.all((at_cap.activation == 1.0) | (at_cap.branch == 3))
    c = np.full(6, -1000.0)
    lower, _, _ = inner_minimum(c, np.arange(6), DEFAULT, Box(lo=lo, hi=hi), tol=1e-12 * 1000.0)
    value = at_cap.phi + c * cap
    assert np.all(lower <= value + 1e-12 * np.abs(value)), (lower - value) / np.abs(value)


def test_graded_partition_agrees_with_the_uniform_one_for_any_hint():
    """The inner minima from a partition graded around a hint equal those from the
    uniform partition to 1e-10 of the cost scale, for the answer's strains as hints, for
    wrong hints (random strains) and for none; and no lower bound exceeds the value G
    at a feasible point (the upper end, and a brute-force grid of (a, ε))."""
    from relaxfinger.certificate.bounds import _costs, stationarity_multipliers
    from relaxfinger.model.muscle import invert_force

    problem = random_problem(5, 20)
    res = solve(problem)
    AF, Aw = lifted_matrices(problem.moment_arms_m, DEFAULT)
    F = res.array("force_N")
    lam = stationarity_multipliers(AF, Aw, DEFAULT, F, res.array("beta"), invert_force(F / DEFAULT.fmax).dphi)
    rng = np.random.default_rng(4)
    muscle = np.broadcast_to(np.arange(6), (20, 6))
    e = np.linspace(-0.5, 0.5, 2001)[:, None]
    a = np.linspace(0.0, 1.0, 401)[None, :]
    for scale in (1.0, 0.3, 3.0):
        c = _costs(AF, Aw, DEFAULT, lam * scale + (scale != 1.0) * rng.normal(size=lam.shape) * 20.0)
        ref_lo, ref_up, _ = inner_minimum(c, muscle, DEFAULT, tol=1e-13)
        for hint in (res.array("strain"), rng.uniform(-0.5, 0.5, (20, 6)), np.full((20, 6), 0.5)):
            lo, up, x = inner_minimum(c, muscle, DEFAULT, tol=1e-13, eps_hint=hint)
            size = np.maximum(np.abs(ref_up), 1e-3)
            assert np.all(np.abs(lo - ref_lo) <= 1e-10 * size)
            assert np.all(lo <= up) and np.all(up - lo <= 1e-10 * size)
        for k in rng.choice(120, 12, replace=False):
            p, i = divmod(int(k), 6)
            X, G = _G(a, e, c[p, i], DEFAULT.ia[i])
            brute = G[(X >= 0) & (X <= max_force_ratio(DEFAULT)[i])].min()
            assert lo[p, i] <= brute + 1e-15


def test_strain_range_restricts_the_inner_minimum():
    """Restricted to ε ≥ ε_t (the trough of f + fp of the lumbrical, its passive branch)
    with a price that makes a large force pay, the bounds bracket a brute-force minimum
    over that range, and lie above the unrestricted minimum (which the active branch at
    the peak attains)."""
    from relaxfinger.certificate.branch import root_boxes

    lo, hi, elo, ehi = root_boxes(DEFAULT)
    assert lo.shape[0] == 2 and np.flatnonzero(elo[1] > -0.5).tolist() == [2]
    et = elo[1, 2]
    assert ehi[0, 2] == et and 0.2 < et < 0.45
    c = np.array([-4.74])
    e = np.linspace(et, 0.5, 4001)[:, None]
    a = np.linspace(0.0, 1.0, 2001)[None, :]
    X, G = _G(a, e, c[0], DEFAULT.ia[2])
    brute = G[(X >= 0) & (X <= hi[1, 2])].min()
    low, up, _ = inner_minimum(c, np.array([2]), DEFAULT, Box(eps_lo=np.array([et]), eps_hi=np.array([0.5])), tol=1e-13)
    assert low[0] <= brute + 1e-15 and brute - low[0] <= 1e-4
    assert up[0] - low[0] <= 1e-11
    free, _, _ = inner_minimum(c, np.array([2]), DEFAULT, tol=1e-13)
    assert free[0] < low[0] - 1e-5


@pytest.mark.slow
@pytest.mark.parametrize("seed, k, lo, hi", [(7, 78, 0.99, 0.999), (6, 152, 0.90, 0.99)])
def test_near_capacity_postures_left_open_before_are_certified(seed, k, lo, hi):
    """Two near-capacity postures where the certificate stopped with a gap (seed 7 posture
    78: 6.5e-5 at the node limit; its lumbrical on the passive branch above its peak
    force) or needed 231 nodes (seed 6 posture 152): both certified to 1e-6, with few
    nodes, and no bound above a feasible point of 6-start SLSQP."""
    whole = near_capacity_problem(seed, {7: 200, 6: 300}[seed], lo, hi)
    problem = problem_from_arrays("near_capacity_open", whole.theta[[k]], whole.mext[[k]])
    p = solve(problem).to_json()["postures"][0]
    assert p["status"] == "optimal" and p["gap"] <= GAP
    assert p["certificate"]["nodes"] <= 8
    for run in solve(problem, "slsqp", Options(nlp=NlpOptions(starts=6, seed=1)), certify=False).multistart[0]:
        if run["feasible"]:
            assert run["cost"] >= p["lower_bound"] * (1 - 1e-12)
