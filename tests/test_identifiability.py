"""Tests of relaxfinger.certificate.identifiability: the β intervals by vertex enumeration checked
against scipy's linprog (min and max of each β_j subject to the DIP, PIP equalities and
the box, built here from M(θ, β) directly), a case worked by hand, zero-force muscles
and unbalanced forces (projection onto the least-residual set, checked with lsq_linear)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.optimize import linprog, lsq_linear

from relaxfinger.certificate.identifiability import beta_identified, beta_intervals
from relaxfinger.formulation.block import PostureBlock
from relaxfinger.model.extensor import extensor_matrix, muscle_moments
from relaxfinger.model.geometry import moment_arms
from relaxfinger.model.params import BETA_INDEX, BETA_MUSCLES, DEFAULT, MUSCLES

COL = {name: k for k, name in enumerate(MUSCLES)}
BCOL = {name: k for k, name in enumerate(BETA_MUSCLES)}
UMAX = np.asarray(DEFAULT.beta_max)


def _beta_system(theta, F, mext, params=DEFAULT):
    """B β = b (DIP, PIP rows) from M(θ, β) alone: M is affine in β, so B's column j is
    M(e_j)F − M(0)F; scaled to O(1)."""
    arms = moment_arms(theta, params)
    m0 = extensor_matrix(arms, np.zeros(4), params) @ F
    B = np.stack([extensor_matrix(arms, np.eye(4)[j], params) @ F - m0 for j in range(4)], axis=1)[:2]
    b = -(m0 + mext)[:2]
    s = max(np.abs(B).max(), np.abs(b).max(), 1e-300)
    return B / s, b / s


def _lp_intervals(B, b, u=UMAX):
    out = np.empty((4, 2))
    for j in range(4):
        for k, sign in enumerate((1.0, -1.0)):
            c = np.zeros(4)
            c[j] = sign
            r = linprog(c, A_eq=B, b_eq=b, bounds=list(zip(np.zeros(4), u, strict=True)), method="highs")
            assert r.status == 0, r.message
            out[j, k] = r.x[j]
    return out


def _random_case(rng, n):
    theta = rng.uniform(0, np.radians([80, 110, 90]), size=(n, 3))
    F = rng.uniform(0, 40, size=(n, 6))
    F[rng.random((n, 6)) < 0.3] = 0.0  # some muscles silent
    beta = rng.uniform(0, UMAX, size=(n, 4))
    mext = -muscle_moments(F, beta, moment_arms(theta))
    return theta, F, beta, mext


@pytest.mark.slow
def test_matches_linprog_on_random_balanced_postures():
    rng = np.random.default_rng(20140101)
    theta, F, beta, mext = _random_case(rng, 60)
    iv, info = beta_intervals(PostureBlock.law(theta, mext, DEFAULT), F, return_info=True)
    assert iv.shape == (60, 4, 2)
    assert info.balanced.all()
    np.testing.assert_allclose(info.residual, 0.0)
    # β_true lies in every interval
    assert np.all(iv[..., 0] <= beta + 1e-9) and np.all(beta <= iv[..., 1] + 1e-9)
    width_list = []
    for i in range(60):
        B, b = _beta_system(theta[i], F[i], mext[i])
        ref = _lp_intervals(B, b)
        np.testing.assert_allclose(iv[i], ref, atol=1e-6, err_msg=f"posture {i}")
        width_list.append(ref[:, 1] - ref[:, 0])
    widths = np.array(width_list)
    # the sample exercises both pinned and wide β
    assert np.any(widths < 1e-6) and np.any(widths > 0.3)


def test_all_beta_muscles_active_matches_linprog():
    """No zero forces among the β muscles: B has rank 2 everywhere."""
    rng = np.random.default_rng(7)
    n = 30
    theta = rng.uniform(0, np.radians([80, 110, 90]), size=(n, 3))
    F = rng.uniform(0.5, 40, size=(n, 6))
    beta = rng.uniform(0, UMAX, size=(n, 4))
    mext = -muscle_moments(F, beta, moment_arms(theta))
    iv = beta_intervals(PostureBlock.law(theta, mext, DEFAULT), F)
    for i in range(n):
        np.testing.assert_allclose(iv[i], _lp_intervals(*_beta_system(theta[i], F[i], mext[i])), atol=1e-6)


def _hand_params():
    """c_RB = c_UB = 1, r_TE = 4 mm, r_RB = r_UB = 2.5 mm, r_ES = 5 mm. With w = β ∘ F:
    DIP: −r_TE (2 w_EDC + w_LU + w_RI + w_UI), PIP: r_RB (2 w_EDC + w_LU − w_RI + w_UI)
    (2 r_ES − r_RB − r_UB = 2 r_RB, r_ES − r_RB = r_ES − r_UB = r_RB). The two equations
    fix w_RI alone and S = 2 w_EDC + w_LU + w_UI."""
    p = DEFAULT.with_overrides({"moment_arms": {"TE/DIP": 4e-3, "RB/PIP": 2.5e-3, "UB/PIP": 2.5e-3, "ES/PIP": 5e-3}})
    return dataclasses.replace(p, band_fractions=(1.0, 1.0))


def test_hand_worked_point_and_wide():
    """All four β muscles at 1 N, β_true = (0.4, 0.9, 0.3, 0.9): w_RI = 0.3 is pinned and
    S = 0.8 + 0.9 + 0.9 = 2.6. From 2β_EDC + β_LU + β_UI = 2.6 with β_EDC ≤ 0.5,
    β_LU, β_UI ≤ 1: β_LU = 2.6 − (2β_EDC + β_UI) ∈ [0.6, 1], likewise β_UI ∈ [0.6, 1],
    2β_EDC = 2.6 − (β_LU + β_UI) ∈ [0.6, 2.6] ∩ [0, 1], i.e. β_EDC ∈ [0.3, 0.5]."""
    p = _hand_params()
    theta = np.radians([30.0, 40.0, 20.0])
    F = np.array([5.0, 3.0, 1.0, 1.0, 1.0, 1.0])  # FDP, FDS, LU, RI, UI, EDC
    beta = np.array([0.4, 0.9, 0.3, 0.9])
    mext = -muscle_moments(F, beta, moment_arms(theta, p), p)
    iv = beta_intervals(PostureBlock.law(theta[None], mext[None], p), F[None], p)[0]
    expect = np.array([[0.3, 0.5], [0.6, 1.0], [0.3, 0.3], [0.6, 1.0]])
    np.testing.assert_allclose(iv, expect, atol=1e-12)
    np.testing.assert_array_equal(beta_identified(iv, 1e-9), [False, False, True, False])


def test_hand_worked_all_at_upper_bound_is_a_point():
    """Default model, all β at β_max and all β muscles active: every DIP term
    −c r_TE F_j β_j is at its most negative only when β_j = β_max,j, so the DIP
    equation alone admits only β = β_max: every interval is a point."""
    theta = np.radians([[10.0, 20.0, 30.0]])
    F = np.array([[2.0, 4.0, 3.0, 1.5, 6.0, 8.0]])
    mext = -muscle_moments(F, UMAX[None], moment_arms(theta))
    iv = beta_intervals(PostureBlock.law(theta, mext, DEFAULT), F)
    np.testing.assert_allclose(iv[0], np.stack([UMAX, UMAX], axis=-1), atol=1e-9)
    assert beta_identified(iv, 1e-6).all()
    # zero β everywhere is pinned too (every DIP term then vanishes, none can be negative)
    mext0 = -muscle_moments(F, np.zeros((1, 4)), moment_arms(theta))
    np.testing.assert_allclose(beta_intervals(PostureBlock.law(theta, mext0, DEFAULT), F)[0], 0.0, atol=1e-9)


def test_zero_force_muscles_are_unconstrained():
    theta = np.radians([[20.0, 50.0, 40.0]] * 3)
    F = np.array([[3.0, 2.0, 1.0, 0.0, 4.0, 5.0],   # RI silent
                  [3.0, 2.0, 0.0, 0.0, 0.0, 5.0],   # only EDC: rank 1
                  [3.0, 2.0, 0.0, 0.0, 0.0, 0.0]])  # no β muscle
    beta = np.array([0.2, 0.7, 0.5, 0.4])
    mext = -muscle_moments(F, np.broadcast_to(beta, (3, 4)), moment_arms(theta))
    iv, info = beta_intervals(PostureBlock.law(theta, mext, DEFAULT), F, return_info=True)
    assert info.balanced.all()
    full = np.stack([np.zeros(4), UMAX], axis=-1)
    np.testing.assert_array_equal(iv[0, BCOL["RI"]], full[BCOL["RI"]])
    for name in ("LU", "RI", "UI"):
        np.testing.assert_array_equal(iv[1, BCOL[name]], full[BCOL[name]])
    np.testing.assert_array_equal(iv[2], full)
    # with only EDC active, its β is fixed by the equations
    np.testing.assert_allclose(iv[1, BCOL["EDC"]], [0.2, 0.2], atol=1e-12)
    for i in range(2):
        np.testing.assert_allclose(iv[i], _lp_intervals(*_beta_system(theta[i], F[i], mext[i])), atol=1e-6)


def test_unbalanced_projects_to_least_residual_and_flags():
    rng = np.random.default_rng(3)
    theta, F, beta, mext = _random_case(rng, 12)
    F[:, list(BETA_INDEX)] = rng.uniform(1, 30, size=(12, 4))
    mext = -muscle_moments(F, beta, moment_arms(theta))
    mext[:6, :2] += rng.choice([-1, 1], size=(6, 2)) * 2.0  # 2 N·m: far outside reach
    with pytest.warns(RuntimeWarning, match="not balanced"):
        beta_intervals(PostureBlock.law(theta, mext, DEFAULT), F)
    iv, info = beta_intervals(PostureBlock.law(theta, mext, DEFAULT), F, return_info=True)
    np.testing.assert_array_equal(info.balanced, [False] * 6 + [True] * 6)
    nan = beta_intervals(PostureBlock.law(theta, mext, DEFAULT), F, unbalanced="nan", return_info=True)[0]
    assert np.isnan(nan[:6]).all() and np.allclose(nan[6:], iv[6:])
    for i in range(12):
        B, b = _beta_system(theta[i], F[i], mext[i])
        ls = lsq_linear(B, b, bounds=(np.zeros(4), UMAX), tol=1e-14, method="bvls")
        p = B @ ls.x
        if i < 6:
            assert np.linalg.norm(b - p) > 1e-3
            raw = np.linalg.norm(b - p) * np.abs(_raw_scale(theta[i], F[i], mext[i]))
            np.testing.assert_allclose(info.residual[i], raw, rtol=1e-6)
        np.testing.assert_allclose(iv[i], _lp_intervals(B, p), atol=1e-6)


def _raw_scale(theta, F, mext):
    arms = moment_arms(theta)
    m0 = extensor_matrix(arms, np.zeros(4)) @ F
    B = np.stack([extensor_matrix(arms, np.eye(4)[j]) @ F - m0 for j in range(4)], axis=1)[:2]
    return max(np.abs(B).max(), np.abs(-(m0 + mext)[:2]).max())


def test_broadcast_shapes_and_identified_nan():
    theta = np.zeros(3)
    F = np.ones((2, 5, 6))
    mext = -muscle_moments(F, np.full(4, 0.3), moment_arms(theta))
    iv = beta_intervals(PostureBlock.law(theta, mext, DEFAULT), F)
    assert iv.shape == (2, 5, 4, 2)
    assert not beta_identified(np.full((1, 4, 2), np.nan), 1.0).any()
    with pytest.raises(ValueError):
        beta_intervals(PostureBlock.law(theta, mext, DEFAULT), F, unbalanced="ignore")


def test_both_equations_are_enforced():
    """A load that the β = 0 candidate balances at the DIP but not at the PIP: the DIP
    equation forces β = 0 (all DIP terms are ≤ 0 and must sum to zero), which leaves the
    PIP unbalanced, so the set is empty and the posture must be flagged."""
    theta = np.radians([[15.0, 35.0, 25.0]])
    F = np.array([[2.0, 4.0, 3.0, 1.5, 6.0, 8.0]])
    mext = -muscle_moments(F, np.zeros((1, 4)), moment_arms(theta))
    mext[0, 1] += 0.01  # 10 N·mm at the PIP only
    iv, info = beta_intervals(PostureBlock.law(theta, mext, DEFAULT), F, return_info=True)
    assert not info.balanced[0]
    assert info.residual[0] > 1e-3
    B, b = _beta_system(theta[0], F[0], mext[0])
    ls = lsq_linear(B, b, bounds=(np.zeros(4), UMAX), tol=1e-14, method="bvls")
    np.testing.assert_allclose(iv[0], _lp_intervals(B, B @ ls.x), atol=1e-6)


def test_round_off_imbalance_counts_as_balanced():
    rng = np.random.default_rng(11)
    theta, F, beta, mext = _random_case(rng, 20)
    mext = mext + rng.normal(scale=1e-14, size=mext.shape)  # N·m, ~1e-12 relative
    iv, info = beta_intervals(PostureBlock.law(theta, mext, DEFAULT), F, return_info=True)
    assert info.balanced.all()
    assert np.all(iv[..., 0] <= beta + 1e-6) and np.all(beta <= iv[..., 1] + 1e-6)


def test_solve_reports_intervals_that_contain_the_answer():
    """The result of a solve carries, per optimal posture, the interval of each β over
    all optimal solutions: it contains the reported β, is the whole box for a muscle
    without force, and is what beta_intervals gives at the reported forces."""
    from pathlib import Path

    from relaxfinger.io.problem import load_problem
    from relaxfinger.pipeline import solve

    root = Path(__file__).resolve().parents[1]
    for name in ("table2", "closing_opening"):
        problem = load_problem(root / "problems" / f"{name}.toml")
        result = solve(problem)
        doc = result.to_json()
        for p, pj in zip(result.postures, doc["postures"], strict=True):
            assert p.status == "optimal"
            assert set(pj["beta_interval"]) == {"EDC", "LU", "RI", "UI"}
            for j, m in enumerate(BETA_MUSCLES):
                lo, hi = pj["beta_interval"][m]
                assert 0.0 <= lo <= hi <= DEFAULT.beta_max[j] + 1e-12
                if pj["beta"][m] is None:  # no force: β free in its box
                    assert (lo, hi) == (0.0, float(DEFAULT.beta_max[j]))
                else:
                    assert lo - 1e-9 <= pj["beta"][m] <= hi + 1e-9
        # Table 2: every β is pinned at the optimum (a single point).
        if name == "table2":
            widths = [hi - lo for lo, hi in doc["postures"][0]["beta_interval"].values()]
            assert max(widths) < 1e-9


def test_small_pseudo_inverses_match_numpy():
    """The closed-form pseudo-inverses of (2, k) matrices (k ≤ 2) — a column, a
    well-conditioned 2×2, a rank-one 2×2 (a silent β muscle's zero column, or two
    proportional columns), zero — equal numpy's SVD-based pinv (rcond 1e-12)."""
    from relaxfinger.certificate.identifiability import _pinv_small

    rng = np.random.default_rng(5)
    full = rng.normal(size=(40, 2, 2))
    u, v = rng.normal(size=(40, 2)), rng.normal(size=(40, 2))
    rank_one = u[:, :, None] * v[:, None, :]
    zero_col = full.copy()
    zero_col[:, :, 1] = 0.0
    M = np.concatenate([full, rank_one, zero_col, np.zeros((3, 2, 2))])
    np.testing.assert_allclose(_pinv_small(M), np.linalg.pinv(M, rcond=1e-12), rtol=0, atol=1e-12 * np.abs(M).max())
    cols = np.concatenate([rng.normal(size=(10, 2, 1)), np.zeros((2, 2, 1))])
    np.testing.assert_allclose(_pinv_small(cols), np.linalg.pinv(cols, rcond=1e-12), atol=1e-14)


@pytest.mark.slow
def test_chunked_enumeration_matches_linprog_and_is_chunk_free():
    """β intervals of 300 random postures (a third of the β muscles silent, so B is often
    rank one or has a unique solution) are the same whatever the chunk of postures, and
    equal linprog's on a sample."""
    from relaxfinger.certificate.identifiability import _extremes

    rng = np.random.default_rng(17)
    theta, F, beta, mext = _random_case(rng, 300)
    F[rng.random((300, 6)) < 0.35] = 0.0
    mext = -muscle_moments(F, beta, moment_arms(theta))
    B = np.stack([_beta_system(theta[i], F[i], mext[i])[0] for i in range(300)])
    b = np.stack([_beta_system(theta[i], F[i], mext[i])[1] for i in range(300)])
    whole = _extremes(B, b, UMAX, 1e-9, chunk=1000)
    for chunk in (1, 7, 128):
        for x, y in zip(_extremes(B, b, UMAX, 1e-9, chunk=chunk), whole, strict=True):
            np.testing.assert_array_equal(x, y)
    assert whole[2].all()
    widths = whole[1] - whole[0]
    assert np.any(widths < 1e-9) and np.any(widths > 0.3)
    for i in rng.choice(300, 40, replace=False):
        np.testing.assert_allclose(np.stack([whole[0][i], whole[1][i]], axis=-1), _lp_intervals(B[i], b[i]),
                                   atol=1e-6, err_msg=f"posture {i}")
