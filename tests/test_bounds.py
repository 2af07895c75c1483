"""The proven lower bound (relaxfinger.bounds): the quadratic floor, weak duality for any
multipliers, validity against every feasible point the direct methods find. The gap
target and the exact dual bound are tested in test_certificate.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from relaxfinger.bounds import dual_lower_bound, quadratic_floor, stationarity_multipliers
from relaxfinger.extensor import lifted_matrices, muscle_moments
from relaxfinger.geometry import moment_arms
from relaxfinger.muscle import active_force_length, invert_force, passive_force_length
from relaxfinger.params import DEFAULT, MUSCLES
from relaxfinger.problem import load_problem, problem_from_arrays
from relaxfinger.solve import solve
from relaxfinger.solvers.base import SolverOptions

ROOT = Path(__file__).resolve().parents[1]


def random_problem(seed, n, lo=0.02, hi=0.4):
    rng = np.random.default_rng(seed)
    theta = rng.uniform([0, 0, 0], np.radians([90, 110, 90]), (n, 3))
    F = rng.uniform(lo, hi, (n, 6)) * DEFAULT.fmax * (rng.uniform(size=(n, 6)) < 0.7)
    b = rng.uniform(0, 1, (n, 4)) * DEFAULT.beta_max
    return problem_from_arrays(f"random{seed}", theta, -muscle_moments(F, b, moment_arms(theta, DEFAULT), DEFAULT))


def test_quadratic_floor_against_the_small_force_limit_and_a_brute_force():
    kappa = quadratic_floor(DEFAULT)
    # r → 0: ψ(r)/r² → 1/(1 + (b1 b2 ε_max)²) (docs/model.md §8: φ ≈ 1.989 r²); κ is an
    # infimum, so at most that.
    limit = 1.0 / (1.0 + (0.03 * 7.0 * 0.5) ** 2)
    assert np.all(kappa <= limit)
    # Independent: for a few r, min over ε of a(ε)² + (ε/ε_max)² by bounded Brent on
    # the interior branch, divided by r²; κ must not exceed any of them.
    for i, m in enumerate(MUSCLES):
        ia = DEFAULT.ia[i]
        for r in (1e-4, 1e-2, 0.1, 0.3):
            def h(e):
                a = (r - 0.03 * np.expm1(7.0 * e)) / active_force_length(e, ia)
                return a * a + (e / 0.5) ** 2 if 0.0 <= a <= 1.0 else np.inf
            res = minimize_scalar(h, bounds=(-0.05, 0.2), method="bounded", options={"xatol": 1e-12})
            assert kappa[i] <= res.fun / r**2 + 1e-12, (m, r)
    # And tight: within 1e-5 of the least ψ(r)/r² on a fine grid of r.
    r = np.linspace(1e-6, 0.9, 3000)[:, None] * np.ones(6)
    inv = invert_force(r)
    ratio = (inv.phi - r**2) / r**2
    assert np.all(kappa <= ratio.min(axis=0) + 1e-12)
    assert np.all(kappa >= ratio.min(axis=0) - 1e-5)


def test_quadratic_floor_below_every_point_of_the_hill_curve():
    """φ(r) ≥ (1 + κ) r² means (a² + (ε/ε_max)²) ≥ κ (a f + fp)² at every (a, ε)."""
    kappa = quadratic_floor(DEFAULT)
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 1, (20000, 1))
    e = rng.uniform(-0.5, 0.5, (20000, 1))
    r = a * active_force_length(e, DEFAULT.ia) + passive_force_length(e)
    cost = a**2 + (e / 0.5) ** 2
    assert np.all(cost >= kappa * r**2 * (1 - 1e-12))


def test_lower_bound_is_below_every_feasible_point_slsqp_and_ipopt_find():
    problem = random_problem(7, 25)
    alt = solve(problem)
    lbs = np.array([p.lower_bound for p in alt.postures])
    assert np.all(np.isfinite(lbs))
    assert np.all(lbs <= np.array([p.cost for p in alt.postures]))
    methods = ["slsqp"]
    try:
        import casadi  # noqa: F401
        methods.append("ipopt")
    except ImportError:
        pass
    for method in methods:
        res = solve(problem, method, SolverOptions(starts=8, seed=2))
        runs = res.extra["multistart"]
        found = 0
        for k, posture_runs in enumerate(runs):
            for run in posture_runs:
                if run["feasible"] and np.isfinite(run["cost"]):
                    found += 1
                    assert run["cost"] >= lbs[k] * (1 - 1e-12), (method, k, run["cost"], lbs[k])
        assert found >= 2 * len(runs)  # at least a quarter of the runs end feasible


def test_weak_duality_holds_for_any_multipliers():
    """LB(λ) ≤ optimum for every λ, not only the optimal one."""
    problem = random_problem(11, 30)
    res = solve(problem)
    cost = np.array([p.cost for p in res.postures])
    AF, Aw = lifted_matrices(problem.moment_arms_m, DEFAULT)
    rng = np.random.default_rng(0)
    F = res.array("force_N")
    lam0 = stationarity_multipliers(AF, Aw, DEFAULT, F, res.array("beta"), invert_force(F / DEFAULT.fmax).dphi)
    for scale in (0.0, 0.5, 1.0, 2.0):
        lam = lam0 * scale + rng.normal(size=lam0.shape) * np.abs(lam0).max() * (scale != 1.0)
        assert np.all(dual_lower_bound(AF, Aw, problem.mext, DEFAULT, lam) <= cost * (1 + 1e-12))
    # At the optimal multipliers the bound is much tighter than at perturbed ones.
    best = dual_lower_bound(AF, Aw, problem.mext, DEFAULT, lam0)
    assert np.all(best >= dual_lower_bound(AF, Aw, problem.mext, DEFAULT, 0.5 * lam0))


@pytest.mark.parametrize("method", ["slsqp", "ipopt"])
def test_every_method_gets_a_tight_bound(method):
    """The bound certifies the posture, not the method: a direct NLP's answer gets the
    same bound as the alternating one (from the multipliers of the nearest KKT point)."""
    if method == "ipopt":
        pytest.importorskip("casadi")
    problem = load_problem(ROOT / "problems" / "table2.toml")
    mine = solve(problem, method).postures[0]
    ref = solve(problem).postures[0]
    assert mine.lower_bound <= ref.cost and mine.lower_bound <= mine.cost
    assert mine.lower_bound == pytest.approx(ref.lower_bound, rel=1e-6)


def test_multistart_summary_against_the_bound():
    problem = load_problem(ROOT / "problems" / "table2.toml")
    doc = solve(problem, "slsqp", SolverOptions(starts=20, seed=0)).to_json()
    s = doc["multistart_summary"][0]
    runs = doc["multistart"][0]
    ok_costs = sorted(r["cost"] for r in runs if r["success"])
    assert s["runs"] == 20 and s["succeeded"] == len(ok_costs)
    assert s["best_cost"] == ok_costs[0] and s["worst_cost"] == ok_costs[-1]
    assert 1 <= s["distinct_optima"] <= s["succeeded"]
    # Every local optimum lies above the proven bound: the worst one's gap says how far
    # from the global optimum a single random start can end.
    assert 0.0 <= s["best_gap_to_bound"] <= s["worst_gap_to_bound"]
    assert s["best_gap_to_bound"] <= 2e-5
