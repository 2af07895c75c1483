"""The proven lower bound (relaxfinger.certificate.bounds): the quadratic floor, weak duality for any
multipliers, validity against every feasible point the direct methods find. The gap
target and the exact dual bound are tested in test_certificate.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from relaxfinger.certificate.bounds import dual_lower_bound, quadratic_floor, stationarity_multipliers
from relaxfinger.io.problem import load_problem, problem_from_arrays
from relaxfinger.methods.base import NlpOptions, Options
from relaxfinger.model.extensor import lifted_matrices, muscle_moments
from relaxfinger.model.geometry import moment_arms
from relaxfinger.model.muscle import active_force_length, invert_force, passive_force_length
from relaxfinger.model.params import DEFAULT, MUSCLES
from relaxfinger.pipeline import solve

# Numbers that could depend on the CPU, BLAS or thread count: CI runs these again as another machine.
pytestmark = pytest.mark.machine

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
            def h(e, r=r, ia=ia):
                a = (r - 0.03 * np.expm1(7.0 * e)) / active_force_length(e, ia)
                return a * a + (e / 0.5) ** 2 if 0.0 <= a <= 1.0 else np.inf
            res = minimize_scalar(h, bounds=(-0.05, 0.2), method="bounded", options={"xatol": 1e-12})
            assert kappa[i] <= res.fun / r**2 + 1e-12, (m, r)
    # And tight: within 1e-5 of the least ψ(r)/r² on a fine grid of r.
    rs = np.linspace(1e-6, 0.9, 3000)[:, None] * np.ones(6)
    inv = invert_force(rs)
    ratio = (inv.phi - rs**2) / rs**2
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
    assert mine.lower_bound is not None
    assert mine.lower_bound <= ref.cost and mine.lower_bound <= mine.cost
    assert mine.lower_bound == pytest.approx(ref.lower_bound, rel=1e-6)


def test_multistart_summary_against_the_bound():
    problem = load_problem(ROOT / "problems" / "table2.toml")
    doc = solve(problem, "slsqp", Options(nlp=NlpOptions(starts=20, seed=0))).to_json()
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


def _valley(e, c, ia):
    """h(ε) = min over every real a of X² + cX + a² + (ε/0.5)², X = a f(ε) + fp(ε), with
    Maurel's f and the passive law written out here: (ε/0.5)² − c²/4 + u²/(4(1 + f²)),
    u = 2fp + c (G is a convex quadratic in a)."""
    if ia >= 1.0:
        f = np.exp(-(2.727277 * np.log1p(e)) ** 2)
    else:
        p = 0.96343 * (1 - 1 / ia)
        f = np.exp(-(((1 + e) ** p - 1) / (0.35327 * (1 - ia))) ** 2)
    u = 2.0 * 0.03 * (np.exp(7.0 * e) - 1) + c
    return (e / 0.5) ** 2 - c * c / 4 + u * u / (4 * (1 + f * f))


def test_valley_curvature_bounds_and_tangent_bound_against_samples():
    """On random cells (widths 1e-4 … 0.5): every second difference of the valley h over
    the cell lies between the cell's lower and upper curvature bounds times the step²;
    the cell's first bound (secant and tangent) is below every sampled h and below a
    brute-force least G over the feasible (a, ε); and on a cell of width 0.02 that starts
    or ends at h's minimiser (found by scipy's bounded Brent search) the bound is within
    1e-9 of the minimum — the tangent bound from that end, which lets one round of wide
    cells settle a minimum (the secant bound alone is μ w²/8 ≈ 5e-4 below there)."""
    from relaxfinger.certificate.bounds import _cell_enclosures, _Cells, _end_values, _reduced_bound, _reduced_curvature
    from relaxfinger.model.muscle import max_force_ratio

    rng = np.random.default_rng(11)
    n = 400
    muscle = rng.integers(0, 6, n)
    c = rng.uniform(-5.0, 0.5, n)
    e0 = rng.uniform(-0.5, 0.45, n)
    e1 = np.minimum(e0 + 10.0 ** rng.uniform(-4, np.log10(0.5), n), 0.5)
    ia = DEFAULT.ia[muscle]
    V0 = _end_values(e0, ia, DEFAULT.passive_b1, DEFAULT.passive_b2)
    V1 = _end_values(e1, ia, DEFAULT.passive_b1, DEFAULT.passive_b2)
    enc = _cell_enclosures(V0, V1)
    mu_h, mu_l = _reduced_curvature(c, enc, DEFAULT.strain_max, lower=True)
    cap = max_force_ratio(DEFAULT)[muscle]
    raw, proven, _, _ = _reduced_bound(_Cells(e0, e1, V0, V1, enc, c, np.zeros(n), cap), DEFAULT.strain_max)
    assert np.all(proven <= raw)
    a = np.linspace(0.0, 1.0, 201)[None, :]
    for k in range(n):
        t = np.linspace(e0[k], e1[k], 801)
        h = _valley(t, c[k], ia[k])
        for step in (200, 100, 25):
            d2 = h[:-2 * step] + h[2 * step:] - 2 * h[step:-step]
            dt2 = (t[step] - t[0]) ** 2
            slack = 1e-12 * (1 + np.abs(h).max())
            assert np.all(d2 >= mu_l[k] * dt2 - slack), k
            assert np.all(d2 <= mu_h[k] * dt2 + slack), k
        assert proven[k] <= h.min() + 1e-15, k
        fine = np.linspace(e0[k], e1[k], 401)[:, None]
        if ia[k] >= 1.0:
            f = np.exp(-(2.727277 * np.log1p(fine)) ** 2)
        else:
            p = 0.96343 * (1 - 1 / ia[k])
            f = np.exp(-(((1 + fine) ** p - 1) / (0.35327 * (1 - ia[k]))) ** 2)
        X = a * f + 0.03 * (np.exp(7.0 * fine) - 1)
        G = X * X + c[k] * X + a * a + (fine / 0.5) ** 2
        feas = (X >= 0) & (X <= cap[k])
        if feas.any():
            assert proven[k] <= G[feas].min() + 1e-15, k
    # Cells that start or end at the minimiser of h (the hint is a cell edge).
    for k in range(60):
        i, ck = k % 6, -0.5 - 4.0 * (k / 60)
        r = minimize_scalar(lambda x, ck=ck, i=i: _valley(x, ck, DEFAULT.ia[i]), bounds=(-0.45, 0.45), method="bounded",
                            options={"xatol": 1e-10})
        ends = (np.array([r.x, r.x - 0.02]), np.array([r.x + 0.02, r.x]))
        ia2 = np.full(2, DEFAULT.ia[i])
        W0, W1 = (_end_values(x, ia2, DEFAULT.passive_b1, DEFAULT.passive_b2) for x in ends)
        enc2 = _cell_enclosures(W0, W1)
        _, pr, _, _ = _reduced_bound(_Cells(*ends, W0, W1, enc2, np.full(2, ck), np.zeros(2), np.full(2, 10.0)),
                                     DEFAULT.strain_max)
        assert np.all(pr <= r.fun + 1e-15)
        assert np.all(r.fun - pr <= 1e-9 * (1 + abs(r.fun))), (i, ck, r.fun - pr)
