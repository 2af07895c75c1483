"""The SLSQP baseline (the paper's direct NLP): analytic derivatives, equilibrium,
agreement with the alternating pipeline, multistart reproducibility, warm starts."""

from __future__ import annotations

import numpy as np
import pytest
from direct_nlp_cases import balance, check_raw_fields, closing_opening, cost_of, random_loads

from relaxfinger.formulation.block import PostureBlock
from relaxfinger.formulation.direct_nlp import MIN_ITERATIONS, posture_nlp
from relaxfinger.methods.alternating import solve_alternating
from relaxfinger.methods.base import AlternatingOptions, NlpOptions, RawSolution
from relaxfinger.methods.slsqp import solve_slsqp
from relaxfinger.methods.workspace import Workspace
from relaxfinger.model.geometry import gravity_moments
from relaxfinger.model.params import DEFAULT

# Numbers that could depend on the CPU, BLAS or thread count: CI runs these again as another machine.
pytestmark = pytest.mark.machine


def central_jacobian(fun, z, h=1e-7):
    cols = [(np.atleast_1d(fun(z + h * e)) - np.atleast_1d(fun(z - h * e))) / (2 * h) for e in np.eye(z.size)]
    return np.array(cols).T


@pytest.fixture(scope="module")
def gravity_case():
    theta = closing_opening(13)[:7]  # extension to full flexion
    mext = gravity_moments(theta)
    return (theta, mext, solve_slsqp(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(), Workspace()),
            solve_alternating(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, AlternatingOptions(), Workspace()))


# ---------------------------------------------------------------------- derivatives


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_analytic_derivatives_match_finite_differences(seed):
    rng = np.random.default_rng(seed)
    theta, mext = random_loads(1, 100 + seed)
    for load in (mext[0], gravity_moments(closing_opening(9)[seed + 2])):
        nlp = posture_nlp(PostureBlock.law(theta[0], load, DEFAULT), DEFAULT)
        for _ in range(4):
            # Random interior points (central differences must not cross a bound).
            z = rng.uniform(nlp.lower + 1e-3, nlp.upper - 1e-3)
            for fun, jac in ((nlp.objective, nlp.objective_grad), (nlp.equality, nlp.equality_jac),
                             (nlp.inequality, nlp.inequality_jac)):
                analytic = np.atleast_2d(jac(z))
                numeric = central_jacobian(fun, z)
                assert analytic.shape == numeric.shape
                np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-6 * np.abs(analytic).max())


def test_scaled_slsqp_functions_match_finite_differences():
    """The functions SLSQP actually sees, in the scaled variables u = z / D."""
    theta, mext = random_loads(1, 7)
    nlp = posture_nlp(PostureBlock.law(theta[0], mext[0], DEFAULT), DEFAULT)
    fun, jac, cons, _ = nlp.slsqp_functions()
    rng = np.random.default_rng(3)
    z = rng.uniform(nlp.lower + 1e-3, nlp.upper - 1e-3)
    u = z / nlp.var_scale
    h = 1e-7 * np.maximum(np.abs(u), 1.0)
    for f, g in [(fun, jac)] + [(c["fun"], c["jac"]) for c in cons]:
        numeric = np.array([(np.atleast_1d(f(u + hk * e)) - np.atleast_1d(f(u - hk * e))) / (2 * hk)
                            for hk, e in zip(h, np.eye(u.size), strict=True)]).T
        analytic = np.atleast_2d(g(u))
        np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-6 * np.abs(analytic).max())


# ---------------------------------------------------------------------- gravity postures


def test_gravity_postures_balance_and_match_alternating(gravity_case):
    theta, mext, s, a = gravity_case
    assert isinstance(s, RawSolution)
    assert s.messages == [""] * len(theta)
    assert np.all(balance(s, theta, mext) <= 1e-9)
    cs, ca = cost_of(s), cost_of(a)
    np.testing.assert_allclose(cs, ca, rtol=1e-6)
    assert np.all(ca <= cs * (1 + 1e-9))


def test_raw_solution_fields(gravity_case):
    theta, mext, s, _ = gravity_case
    check_raw_fields(s, len(theta))
    assert np.all(s.iterations > 0)


def test_warm_trajectory_matches_cold_starts(gravity_case):
    theta, mext, warm, _ = gravity_case
    cold_cost = []
    for p in range(len(theta)):
        cold = solve_slsqp(PostureBlock.law(theta[p:p + 1], mext[p:p + 1], DEFAULT), DEFAULT, NlpOptions(), Workspace())
        assert cold.messages == [""]
        assert cold.multistart[0][0]["start"] == "neutral"
        cold_cost.append(cost_of(cold)[0])
    np.testing.assert_allclose(cost_of(warm), cold_cost, rtol=1e-6)


def test_max_iterations_is_raised_to_the_slsqp_minimum(gravity_case):
    theta, mext, s, _ = gravity_case
    few = solve_slsqp(PostureBlock.law(theta[:2], mext[:2], DEFAULT), DEFAULT, NlpOptions(max_iterations=2),
                      Workspace())
    assert few.messages == ["", ""]
    assert MIN_ITERATIONS >= 200
    np.testing.assert_allclose(cost_of(few), cost_of(s)[:2], rtol=1e-9)


# ---------------------------------------------------------------------- multistart


def test_multistart_is_reproducible_and_keeps_the_best_success():
    theta, mext = random_loads(2, 11)
    opts = NlpOptions(starts=4, seed=5)
    r1 = solve_slsqp(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, opts, Workspace())
    r2 = solve_slsqp(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(starts=4, seed=5), Workspace())
    for name in ("force", "activation", "strain", "beta", "iterations"):
        np.testing.assert_array_equal(getattr(r1, name), getattr(r2, name))
    assert r1.messages == r2.messages
    assert r1.multistart == r2.multistart
    assert [len(runs) for runs in r1.multistart] == [4, 4]
    for p, runs in enumerate(r1.multistart):
        assert all({"cost", "success", "message"} <= set(run) for run in runs)
        good = [run["cost"] for run in runs if run["success"]]
        assert good, "no successful start"
        assert cost_of(r1)[p] == pytest.approx(min(good), rel=1e-12)
        assert all(run["message"] == "" for run in runs if run["success"])
    assert np.all(balance(r1, theta, mext) <= 1e-9 * np.abs(mext).max(axis=1))
    # Another seed draws other starts.
    r3 = solve_slsqp(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(starts=4, seed=6), Workspace())
    assert r3.multistart != r1.multistart


def test_multistart_per_posture_seeding_is_independent_of_the_batch():
    """Posture p uses default_rng(seed + p): solving posture 1 alone with seed + 1 gives
    the same runs as solving it second in a batch with seed."""
    theta, mext = random_loads(2, 12)
    batch = solve_slsqp(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(starts=3, seed=20), Workspace())
    alone = solve_slsqp(PostureBlock.law(theta[1:], mext[1:], DEFAULT), DEFAULT, NlpOptions(starts=3, seed=21),
                        Workspace())
    assert alone.multistart[0] == batch.multistart[1]
    np.testing.assert_array_equal(alone.force[0], batch.force[1])


# ---------------------------------------------------------------------- other loads


def test_random_submaximal_loads_balance():
    theta, mext = random_loads(4, 13)
    s = solve_slsqp(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(), Workspace())
    assert s.messages == [""] * 4
    assert np.all(balance(s, theta, mext) <= 1e-9 * np.abs(mext).max(axis=1))


def test_small_loads_are_solved_to_relative_accuracy():
    """The scaling makes the method invariant to the size of the load: a load 1e-4 of a
    gravity load is solved with the same relative accuracy."""
    theta = closing_opening(13)[2:3]
    mext = gravity_moments(theta)
    big = solve_slsqp(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(), Workspace())
    small = solve_slsqp(PostureBlock.law(theta, 1e-4 * mext, DEFAULT), DEFAULT, NlpOptions(), Workspace())
    assert small.messages == [""]
    assert balance(small, theta, 1e-4 * mext)[0] <= 1e-9 * 1e-4 * np.abs(mext).max()
    # φ is ≈ quadratic for small forces: cost(1e-4 M) ≈ 1e-8 cost(M).
    assert cost_of(small)[0] == pytest.approx(1e-8 * cost_of(big)[0], rel=2e-3)


def test_zero_load_is_the_zero_solution():
    theta = np.array([[0.3, 0.4, 0.5]])
    s = solve_slsqp(PostureBlock.law(theta, np.zeros((1, 3)), DEFAULT), DEFAULT, NlpOptions(), Workspace())
    assert s.messages == [""]
    np.testing.assert_array_equal(s.force, 0.0)
    np.testing.assert_array_equal(s.activation, 0.0)
    np.testing.assert_array_equal(s.strain, 0.0)
    assert s.multistart[0][0]["start"] == "zero load"
