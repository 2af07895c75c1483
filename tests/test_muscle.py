"""Tests of relaxfinger.model.muscle against independent derivations: the Maurel table of
docs/model.md §5.2 (Maurel 1999 evaluated by hand), the passive values of §5.2, the ia → 1 limit, central finite
differences for every derivative, hand-derived small-force asymptotics (docs/model.md §8), and
the exact Hill inversion against an independent brute-force minimisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq, minimize_scalar

import relaxfinger.model.muscle as muscle_module
from relaxfinger.model.muscle import (
    active_force_length,
    force_ratio,
    hill_force,
    hill_force_derivatives,
    invert_force,
    local_inversion,
    max_force_ratio,
    muscle_cost,
    passive_force_length,
    reduced_cost,
    strain_for_activation,
)
from relaxfinger.model.params import DEFAULT, MUSCLES

EPS_MAX = 0.5


def params_with_ia(ia, **scalars):
    """DEFAULT with the same (or per-muscle) ia for all six muscles, plus scalar overrides."""
    ia = np.broadcast_to(np.asarray(ia, dtype=float), (6,))
    return DEFAULT.with_overrides({"ia": dict(zip(MUSCLES, map(float, ia), strict=True)), **scalars})


UNIT = params_with_ia(1.0)

# ------------------------------------------------------------------ independent model
# Written from docs/model.md §5 for the brute-force references below (not the package code).
_K, _P, _W = 2.727277, 0.96343, 0.35327


def _f(e, ia):
    e = np.asarray(e, dtype=float)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        if ia >= 1.0 - 1e-12:  # the limit branch; (1 - 1/ia) cancels below this
            z = _K * np.log1p(e)
        else:
            z = np.expm1(_P * (1.0 - 1.0 / ia) * np.log1p(e)) / (_W * (1.0 - ia))  # accurate as ia -> 1
        return np.exp(-z * z)


def _fp(e, b1=0.03, b2=7.0):
    return b1 * np.expm1(b2 * np.asarray(e, dtype=float))


def brute_phi(r, ia, b1=0.03, b2=7.0, em=EPS_MAX, n=20001):
    """φ(r) = r² + min a² + (ε/em)² s.t. a f(ε) + fp(ε) = r, 0 ≤ a ≤ 1, |ε| ≤ em, by a
    dense grid over ε of h(ε) = a(ε)² + (ε/em)², a(ε) = (r − fp)/f, every grid-local
    minimum refined by bounded Brent, plus the exact boundary points a = 0 and a = 1
    (every root on the grid, by Brent's method) and the grid end points ε = ±em.
    Returns (φ, ε*) or (inf, nan) if infeasible."""
    g = np.linspace(-em, em, n)

    def a_of(e):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return (r - _fp(e, b1, b2)) / _f(e, ia)

    def h(e):
        a = a_of(e)
        return a * a + (e / em) ** 2

    A = a_of(g)
    feas = (A >= 0) & (A <= 1)
    H = np.where(feas, A * A + (g / em) ** 2, np.inf)
    best, best_e = np.inf, np.nan
    if feas.any():
        k = int(np.argmin(H))
        best, best_e = H[k], g[k]
    idx = np.nonzero(feas[1:-1] & (H[1:-1] <= H[:-2]) & (H[1:-1] <= H[2:]))[0] + 1
    for j in idx:
        res = minimize_scalar(h, bounds=(g[j - 1], g[j + 1]), method="bounded", options={"xatol": 1e-13})
        if 0.0 <= a_of(res.x) <= 1.0 and res.fun < best:
            best, best_e = float(res.fun), float(res.x)
    for target, a_val in ((lambda e: _fp(e, b1, b2) - r, 0.0), (lambda e: _f(e, ia) + _fp(e, b1, b2) - r, 1.0)):
        v = target(g)
        roots = list(g[v == 0])
        for j in np.nonzero((v[:-1] * v[1:]) < 0)[0]:
            roots.append(brentq(target, g[j], g[j + 1], xtol=1e-16, rtol=1e-15))
        for e in roots:
            if a_val**2 + (e / em) ** 2 < best:
                best, best_e = a_val**2 + (e / em) ** 2, e
    return r * r + best, best_e


def brute_roots(r, a, ia, b1=0.03, b2=7.0, em=EPS_MAX, n=40001):
    """All roots ε ∈ [−em, em] of a f(ε) + fp(ε) = r that a dense grid resolves."""
    g = np.linspace(-em, em, n)

    def resid(e):
        return a * _f(e, ia) + _fp(e, b1, b2) - r

    v = resid(g)
    roots = [float(g[k]) for k in np.nonzero(v == 0)[0]]
    for k in np.nonzero((v[:-1] * v[1:]) < 0)[0]:
        roots.append(brentq(resid, g[k], g[k + 1], xtol=1e-16, rtol=1e-15))
    return roots


# ------------------------------------------------------------------ active force-length

# docs/model.md §5.2 (Maurel's law evaluated by hand): f(ε) at ε = −0.5, −0.3, −0.1, 0, 0.1,
# 0.3, 0.5, to three decimals.
EPS_TABLE = np.array([-0.5, -0.3, -0.1, 0.0, 0.1, 0.3, 0.5])
MAUREL_TABLE = {
    1.0: (0.028, 0.388, 0.921, 1.0, 0.935, 0.599, 0.294),
    0.9: (0.009, 0.297, 0.902, 1.0, 0.921, 0.541, 0.236),
    0.6: (0.000, 0.036, 0.782, 1.0, 0.838, 0.300, 0.072),
    0.3: (0.000, 0.000, 0.311, 1.0, 0.544, 0.039, 0.003),
}


@pytest.mark.parametrize("ia", sorted(MAUREL_TABLE))
def test_maurel_table(ia):
    got = active_force_length(EPS_TABLE, ia)
    assert np.all(np.abs(got - np.array(MAUREL_TABLE[ia])) <= 5e-4 + 1e-12), got


# docs/model.md §5.2: half-maximum strains (f = 0.5 by bisection of the formula), to three decimals.
@pytest.mark.parametrize("ia, lo, hi", [(1.0, -0.263, 0.357), (0.6, -0.159, 0.215), (0.3, -0.080, 0.108)])
def test_maurel_half_maximum(ia, lo, hi):
    for x in (lo, hi):
        inner = x - math.copysign(5e-4, x)
        outer = x + math.copysign(5e-4, x)
        assert active_force_length(inner, ia) > 0.5 > active_force_length(outer, ia)


@pytest.mark.parametrize("ia", [1.0, 0.999, 0.9, 0.5, 0.33, 0.1])
def test_maurel_peak_is_one_at_zero(ia):
    assert active_force_length(0.0, ia) == 1.0
    g = np.linspace(-0.5, 0.5, 2001)
    assert np.all(active_force_length(g, ia) <= 1.0)


def test_maurel_ia_to_one_limit():
    """The ia < 1 branch at ia = 1 − 1e-7 against the ia = 1 branch. As ia → 1,
    z → −(0.96343/0.35327) ln(1+ε)/ia = −2.727178 ln(1+ε), while the ia = 1 branch uses the
    paper's 2.727277: the two agree to the rounding of the paper's constants, so
    ln f differs by the factor (2.727178/2.727277)² exactly, and f by ≲ 3e-5."""
    e = np.linspace(-0.5, 0.5, 101)
    f_lim = active_force_length(e, 1.0 - 1e-7)
    f_one = active_force_length(e, 1.0)
    assert np.max(np.abs(f_lim - f_one)) <= 4e-5
    nz = np.abs(e) > 1e-3
    ratio = np.log(f_lim[nz]) / np.log(f_one[nz])
    expected = (0.96343 / 0.35327 / 2.727277) ** 2 / (1 - 1e-7) ** 2
    np.testing.assert_allclose(ratio, expected, rtol=2e-7)
    # Derivatives follow the same limit.
    _, d_lim, dd_lim = active_force_length(e, 1.0 - 1e-7, derivatives=2)
    _, d_one, dd_one = active_force_length(e, 1.0, derivatives=2)
    assert np.max(np.abs(d_lim - d_one)) <= 2e-4
    assert np.max(np.abs(dd_lim - dd_one)) <= 2e-3


@pytest.mark.parametrize("ia", [1 - 1e-11, 1 - 1e-7, 1 - 1e-5, 0.999, 0.9, 0.5, 0.33])
def test_maurel_precision_near_unit_ia(ia):
    """Second evaluation of the ia < 1 law in a cancellation-free form:
    (1+ε)^p − 1 = expm1(p log1p(ε)). The two must agree to rounding (1e-13 relative); as
    ia → 1, p → 0 and the direct form (1+ε)^p − 1 loses digits (≈ 1e-16/|p ln(1+ε)|)."""
    e = np.linspace(-0.49, 0.49, 99)
    e = e[np.abs(e) > 1e-3]
    p, w = 0.96343 * (1 - 1 / ia), 0.35327 * (1 - ia)
    z = np.expm1(p * np.log1p(e)) / w
    # Compare z² = −ln f (f itself amplifies z's rounding by 2z² where f ≈ 1e-58).
    np.testing.assert_allclose(-np.log(active_force_length(e, ia)), z * z, rtol=1e-13, atol=0)


def test_maurel_small_strain_width():
    """docs/model.md §5: for small ε, f ≈ exp(−(2.727 ε / ia)²). By Taylor expansion of
    (1+ε)^p: z = (p ε + p(p−1) ε²/2 + …)/ω, and p/ω = −(0.96343/0.35327)/ia, so
    −ln f = (2.72718 ε/ia)² (1 + (p − 1) ε + O(ε²))."""
    for ia in (0.9, 0.6, 0.3):
        p = 0.96343 * (1 - 1 / ia)
        for e in (1e-3, -1e-3, 1e-4):
            expected = (0.96343 / 0.35327 * e / ia) ** 2 * (1 + (p - 1) * e)
            assert -math.log(active_force_length(e, ia)) == pytest.approx(expected, rel=2e-5)
    # ia = 1: z = 2.727277 ln(1+ε) = 2.727277 (ε − ε²/2 + …).
    for e in (1e-3, -1e-3):
        assert -math.log(active_force_length(e, 1.0)) == pytest.approx((2.727277 * e) ** 2 * (1 - e), rel=2e-6)


# ------------------------------------------------------------------ passive


@pytest.mark.parametrize("eps, value", [(0.1, 0.030), (0.2, 0.092), (0.3, 0.215), (0.5, 0.963)])
def test_passive_table(eps, value):
    assert abs(passive_force_length(eps) - value) <= 5e-4 + 1e-12


def test_passive_zero_and_negative_floor():
    assert passive_force_length(0.0) == 0.0
    assert passive_force_length(-0.5) == pytest.approx(-0.03 * (1 - math.exp(-3.5)), rel=1e-14)
    assert passive_force_length(0.1, b1=0.05, b2=3.0) == pytest.approx(0.05 * (math.exp(0.3) - 1), rel=1e-14)


# ------------------------------------------------------------------ derivatives


def _central(fun, x, h):
    return (fun(x + h) - fun(x - h)) / (2 * h)


def _second(fun, x, h):
    """Second central difference, Richardson-extrapolated (truncation O(h⁴))."""
    def d(hh):
        return (fun(x + hh) - 2 * fun(x) + fun(x - hh)) / (hh * hh)
    return (4 * d(h / 2) - d(h)) / 3


@pytest.mark.parametrize("ia", [1.0, 0.9, 0.6, 0.38, 0.33])
def test_active_derivatives_by_finite_differences(ia):
    e = np.linspace(-0.45, 0.45, 37)
    f, f1, f2 = active_force_length(e, ia, derivatives=2)
    f_only, f1_only = active_force_length(e, ia, derivatives=1)
    np.testing.assert_array_equal(f, f_only)
    np.testing.assert_array_equal(f1, f1_only)
    scale = (2.73 / ia)  # |f'| ≲ scale, |f''| ≲ 2 scale², |f''''| ≲ 12 scale⁴
    fd1 = _central(lambda x: active_force_length(x, ia), e, 1e-6)
    np.testing.assert_allclose(f1, fd1, rtol=0, atol=1e-8 * scale**3)
    fd2 = _second(lambda x: active_force_length(x, ia), e, 1e-3)
    np.testing.assert_allclose(f2, fd2, rtol=1e-7, atol=1e-9 * scale**2)


def test_passive_derivatives_by_finite_differences():
    e = np.linspace(-0.5, 0.5, 41)
    fp, fp1, fp2 = passive_force_length(e, 0.03, 7.0, derivatives=2)
    np.testing.assert_allclose(fp1, _central(lambda x: passive_force_length(x), e, 1e-6), rtol=1e-8)
    np.testing.assert_allclose(fp2, _second(lambda x: passive_force_length(x), e, 1e-3), rtol=1e-8)
    np.testing.assert_array_equal(passive_force_length(e, derivatives=1)[1], fp1)


@settings(deadline=None, max_examples=40)
@given(
    st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6),
    st.lists(st.floats(-0.48, 0.48), min_size=6, max_size=6),
    st.lists(st.floats(0.25, 1.0), min_size=6, max_size=6),
)
def test_hill_force_derivatives_by_finite_differences(a, eps, ia):
    p = params_with_ia(ia)
    a, eps = np.array(a), np.array(eps)
    dFa, dFe = hill_force_derivatives(a, eps, p)
    # Linear in a: the difference quotient is exact up to rounding.
    np.testing.assert_allclose(dFa, (hill_force(a + 0.5, eps, p) - hill_force(a - 0.5, eps, p)), rtol=1e-12, atol=1e-10)
    h = 1e-5
    fd = _central(lambda x: hill_force(a, x, p), eps, h)
    # Central-difference truncation h² F'''/6 with |F'''| ≲ Fmax (12 (2.73/ia)³ + b1 b2³),
    # plus rounding δF/h with δF ≲ 2e-12 Fmax (f loses digits as ia → 1; see
    # test_maurel_precision_near_unit_ia).
    tol = p.fmax * (h**2 / 6 * (12 * (2.73 / p.ia) ** 3 + 10.3) + 2e-12 / h)
    assert np.all(np.abs(dFe - fd) <= tol), np.abs(dFe - fd) / tol


def test_hill_force_by_hand():
    a = np.array([0.2, 0.0, 1.0, 0.5, 0.7, 0.1])
    eps = np.array([0.1, 0.3, 0.0, -0.1, 0.5, 0.0])
    ia = DEFAULT.ia
    # Written out from docs/model.md §5 (Maurel with ia < 1 for every default muscle).
    f = np.exp(-(((1 + eps) ** (0.96343 * (1 - 1 / ia)) - 1) / (0.35327 * (1 - ia))) ** 2)
    fp = 0.03 * (np.exp(7 * eps) - 1)
    np.testing.assert_allclose(hill_force(a, eps), DEFAULT.fmax * (a * f + fp), rtol=1e-13)
    np.testing.assert_allclose(force_ratio(a, eps), a * f + fp, rtol=1e-13)
    F = hill_force(a, eps)
    cost = np.sum((F / DEFAULT.fmax) ** 2 + a**2 + (eps / 0.5) ** 2)
    assert muscle_cost(F, a, eps) == pytest.approx(cost, rel=1e-14)


# ------------------------------------------------------------------ maximum force


def test_max_force_ratio_unit_ia():
    """docs/model.md §5: ≈ 1.25 for ia = 1, reached by passive stretch at ε = 0.5; from the
    tables of docs/model.md §5.2: f(0.5) + fp(0.5) = 0.294 + 0.963 = 1.257."""
    rmax = max_force_ratio(UNIT)
    np.testing.assert_allclose(rmax, 1.25, atol=0.01)
    np.testing.assert_allclose(rmax, 0.294 + 0.963, atol=1e-3)
    # By hand: exp(−(2.727277 ln 1.5)²) + 0.03 (e^3.5 − 1).
    np.testing.assert_allclose(rmax, math.exp(-(2.727277 * math.log(1.5)) ** 2) + 0.03 * math.expm1(3.5), rtol=1e-13)


def test_max_force_ratio_kept_with_its_parameter_set():
    """Computed once per parameter set and read-only; a changed set gets its own value
    (here the passive stretch at ε_max for ia = 1: e^{-(k ln 1.6)^2} + b1 (e^{0.6 b2} − 1))."""
    p = UNIT.with_overrides({"strain_max": 0.6})
    first = max_force_ratio(p)
    assert max_force_ratio(p) is first and not first.flags.writeable
    np.testing.assert_allclose(first, math.exp(-(2.727277 * math.log(1.6)) ** 2) + 0.03 * math.expm1(4.2),
                               rtol=1e-13)
    np.testing.assert_allclose(max_force_ratio(UNIT), math.exp(-(2.727277 * math.log(1.5)) ** 2)
                               + 0.03 * math.expm1(3.5), rtol=1e-13)
    # A copy that leaves the Hill constants as they are (a sweep's sample) keeps the value;
    # one that changes them computes its own.
    assert max_force_ratio(p.replace(fmax=p.fmax * 1.2)) is first
    other = max_force_ratio(p.replace(strain_max=0.5))
    assert other is not first
    np.testing.assert_allclose(other, math.exp(-(2.727277 * math.log(1.5)) ** 2) + 0.03 * math.expm1(3.5), rtol=1e-13)


def test_max_force_ratio_is_an_upper_bound_and_attained():
    rng = np.random.default_rng(5)
    rmax = max_force_ratio(DEFAULT)
    e = rng.uniform(-0.5, 0.5, size=(20000, 6))
    vals = force_ratio(1.0, e)
    # Grid maximum: within the grid's resolution (4001 points) of the true maximum.
    assert np.all(vals <= rmax + 1e-6)
    for j, ia in enumerate(DEFAULT.ia):
        res = minimize_scalar(lambda x, ia=ia: -(_f(x, ia) + _fp(x)), bounds=(0.0, 0.1), method="bounded",
                              options={"xatol": 1e-12})
        true_max = max(-res.fun, _f(0.5, ia) + _fp(0.5))
        assert true_max - 1e-6 <= rmax[j] <= true_max + 1e-14


# ------------------------------------------------------------------ Hill inversion


def _check_round_trip(inv, p):
    r = inv.r
    ok = inv.feasible
    a, e = inv.activation[ok], inv.strain[ok]
    assert np.all((a >= 0) & (a <= 1))
    assert np.all(np.abs(e) <= p.strain_max)
    rr = np.broadcast_to(r, inv.feasible.shape)[ok]
    fmax = np.broadcast_to(p.fmax, inv.feasible.shape)[ok]
    ia = np.broadcast_to(p.ia, inv.feasible.shape)[ok]
    F_back = fmax * (a * _f_vec(e, ia) + _fp(e, p.passive_b1, p.passive_b2))
    # F back to 1e-12 relative (of F, or of Fmax for F ≈ 0).
    assert np.all(np.abs(F_back - fmax * rr) <= 1e-12 * fmax * np.maximum(rr, 1e-3)), np.max(np.abs(F_back / fmax - rr))
    # And the package's own Hill force reproduces F (what the polish relies on).
    hf = np.broadcast_to(hill_force(inv.activation, inv.strain, p), ok.shape)[ok]
    assert np.all(np.abs(hf - fmax * rr) <= 1e-12 * fmax * np.maximum(rr, 1e-3)), np.max(np.abs(hf / fmax - rr))
    np.testing.assert_allclose(inv.phi[ok], rr**2 + a**2 + (e / p.strain_max) ** 2, rtol=1e-14, atol=1e-15)


def _f_vec(e, ia):
    return np.array([_f(ei, float(ii)) for ei, ii in zip(np.ravel(e), np.ravel(ia), strict=True)]).reshape(np.shape(e))


@pytest.mark.parametrize("ia", [1.0, 0.9, 0.5, 0.33])
def test_invert_force_round_trip_and_global_optimality(ia):
    p = params_with_ia(ia)
    rmax = max_force_ratio(p)[0]
    rs = np.concatenate([np.linspace(0.0, rmax * (1 - 1e-3), 41), [1e-6, 0.5, 0.999, 1.0]])
    rs = rs[rs < rmax * (1 - 1e-4)]
    inv = invert_force(np.repeat(rs[:, None], 6, axis=1), p)
    assert np.all(inv.feasible)
    _check_round_trip(inv, p)
    for i, r in enumerate(rs):
        ref, _ = brute_phi(r, ia)
        phi = inv.phi[i, 0]
        assert phi <= ref + 1e-10, (r, phi, ref)
        assert abs(phi - ref) <= 1e-8, (r, phi, ref)


def test_invert_force_default_muscles_against_brute_force():
    rng = np.random.default_rng(42)
    rmax = max_force_ratio(DEFAULT)
    R = rng.uniform(0, 1, size=(12, 6)) * rmax * (1 - 1e-3)
    inv = invert_force(R)
    assert np.all(inv.feasible)
    _check_round_trip(inv, DEFAULT)
    for i in range(R.shape[0]):
        for j in range(6):
            ref, _ = brute_phi(R[i, j], float(DEFAULT.ia[j]))
            assert inv.phi[i, j] <= ref + 1e-10
            assert abs(inv.phi[i, j] - ref) <= 1e-8


def test_invert_force_zero_force_is_rest():
    inv = invert_force(np.zeros(6))
    np.testing.assert_array_equal(inv.activation, 0.0)
    np.testing.assert_array_equal(inv.strain, 0.0)
    np.testing.assert_array_equal(inv.phi, 0.0)


def test_invert_force_beyond_capacity_is_infeasible():
    inv = invert_force(np.full(6, 1.3))  # above 1.258 = max over ε of f + fp for any ia ≤ 1
    assert not np.any(inv.feasible)
    assert np.all(np.isnan(inv.phi)) and np.all(inv.branch == -1)


def test_invert_force_feasible_up_to_max_force_ratio():
    """Every r ≤ max_force_ratio is attainable (a = 1 at the maximising strain), so the
    inversion must find a point. For the five default muscles whose maximum is the interior
    peak of f + fp near ε ≈ 0.002-0.01 (all but LU), the feasible set just below the peak is
    an interval narrower than invert_force's 401-point grid spacing (0.0025)."""
    rmax = max_force_ratio(DEFAULT)
    for d in (1e-4, 1e-5, 1e-6, 0.0):
        inv = invert_force(rmax - d)
        assert np.all(inv.feasible), (d, inv.feasible)


def test_invert_force_global_near_the_active_peak_unit_ia():
    """Ia = 1: f + fp has a local maximum r* ≈ 1.0016834 at ε* ≈ 0.01623. Just below r*,
    the cheapest point is a = 1 at ε ≈ ε* (φ ≈ r² + 1 + (ε*/0.5)² ≈ 2.0044), but the
    feasible interval around ε* is narrower than the inversion grid, and the passive point
    at ε = 0.5 (φ ≈ 2.0202) is returned instead."""
    res = minimize_scalar(lambda x: -(_f(x, 1.0) + _fp(x)), bounds=(0.0, 0.1), method="bounded",
                          options={"xatol": 1e-13})
    r_star, e_star = -res.fun, res.x
    assert r_star == pytest.approx(1.0016834, abs=1e-7) and e_star == pytest.approx(0.016234, abs=1e-5)
    r = r_star - 1e-6
    ref, e_ref = brute_phi(r, 1.0)
    assert abs(e_ref - e_star) < 1e-3
    # a = 1 at the left root ε* − δ, δ = √(1e-6/7.4) ≈ 4e-4: φ ≈ r² + 1 + ((ε* − δ)/0.5)².
    assert ref == pytest.approx(r * r + 1 + (e_star / 0.5) ** 2, abs=1e-4)
    inv = invert_force(np.full(6, r), UNIT)
    assert inv.phi[0] <= ref + 1e-10, (inv.phi[0], ref, inv.strain[0])


def test_invert_force_broadcasts_scalar():
    """The docstring promises r of shape (..., 6) 'or broadcastable to the muscles'."""
    inv = invert_force(0.3)
    assert np.shape(inv.phi) == (6,)
    np.testing.assert_allclose(inv.phi, invert_force(np.full(6, 0.3)).phi, rtol=0, atol=0)


def test_reduced_cost_small_force_asymptote():
    """docs/model.md §8: φ ≈ 1.989 r² for small r with ia = 1. By hand: for r → 0, ε = O(r),
    f = 1 − O(ε²) and fp = b1 b2 ε + O(ε²), so a ≈ r − b1 b2 ε and
    min_ε (r − b ε)² + (ε/em)² = r² / (1 + (b em)²); φ/r² → 1 + 1/(1 + (b1 b2 em)²)
    = 1 + 1/1.011025 = 1.98909522..."""
    c = 1 + 1 / (1 + (0.03 * 7 * 0.5) ** 2)
    assert round(c, 3) == 1.989
    for r in (1e-4, 1e-5):
        phi = reduced_cost(np.full(6, r), UNIT)
        # The next term is O(r³): relative correction ≈ 2e-3 · r measured.
        np.testing.assert_allclose(phi / r**2, c, rtol=5e-3 * r + 1e-9)
        # The same limit holds for every ia (f is flat at ε = 0).
        np.testing.assert_allclose(reduced_cost(np.full(6, r)) / r**2, c, rtol=5e-3 * r + 1e-9)


def _phi(r, p, j):
    return invert_force(np.full(6, r), p).phi[j]


@pytest.mark.parametrize(
    "ia, r, branch, h",
    [(1.0, 0.05, 0, 1e-4), (1.0, 0.4, 0, 1e-4), (1.0, 0.9, 0, 1e-4), (0.33, 0.7, 0, 1e-4),
     (0.9, 1.1, 3, 1e-4), (0.9, 1.19, 3, 1e-4),
     # a = 1 branch, 5e-5 below the active peak: φ'' ≈ 3.3e4 varies fast, small steps.
     (1.0, 1.00163, 2, 1e-6)],
)
def test_phi_derivatives_by_finite_differences(ia, r, branch, h):
    p = params_with_ia(ia)
    inv = invert_force(np.full(6, r), p)
    assert inv.branch[0] == branch
    for rr in (r - h, r + h):
        assert invert_force(np.full(6, rr), p).branch[0] == branch  # stay on the branch

    def phi(x):
        return _phi(x, p, 0)

    h1 = h * 1e-2
    fd1 = (phi(r + h1) - phi(r - h1)) / (2 * h1)
    assert inv.dphi[0] == pytest.approx(fd1, rel=1e-6, abs=1e-8)
    assert inv.d2phi[0] == pytest.approx(_second(phi, r, h), rel=1e-5)


def test_phi_is_convex_for_submaximal_force():
    """docs/model.md §8: φ convex for submaximal r; check d2phi > 0 and the chord inequality
    of the (independently computed) φ values."""
    rs = np.linspace(0.0, 0.95, 96)
    inv = invert_force(np.repeat(rs[:, None], 6, axis=1))
    assert np.all(inv.d2phi[1:] > 0)
    phi = inv.phi
    assert np.all(phi[1:-1] <= 0.5 * (phi[:-2] + phi[2:]) + 1e-12)


def test_local_inversion_agrees_on_interior_branch():
    rs = np.array([0.1, 0.3, 0.5, 0.7, 0.2, 0.6])
    inv = invert_force(rs)
    e, a, phi, dphi, d2phi = local_inversion(rs, inv.strain + 1e-3)
    np.testing.assert_allclose(e, inv.strain, rtol=0, atol=1e-12)
    np.testing.assert_allclose(phi, inv.phi, rtol=1e-13)
    np.testing.assert_allclose(dphi, inv.dphi, rtol=1e-10)
    np.testing.assert_allclose(d2phi, inv.d2phi, rtol=1e-8)


# ------------------------------------------------------------------ strain for activation


def _least_abs_root(r, a, ia, **kw):
    roots = brute_roots(r, a, ia, **kw)
    return min(roots, key=abs) if roots else math.nan


@pytest.mark.parametrize("ia", [1.0, 0.9, 0.5, 0.33])
@pytest.mark.parametrize("a", [0.0, 0.3, 0.8, 1.0])
def test_strain_for_activation_least_abs_root(ia, a):
    p = params_with_ia(ia)
    rs = np.array([0.0, 0.05, 0.2, 0.5, 0.75, 0.95])
    for r in rs:
        got = strain_for_activation(np.full(6, r) * p.fmax, a, p)[0]
        ref = _least_abs_root(r, a, ia)
        if math.isnan(ref):
            assert math.isnan(got), (r, got)
        else:
            assert got == pytest.approx(ref, abs=1e-11), (r, got, ref)
            assert abs(a * _f(got, ia) + _fp(got) - r) <= 1e-13


def test_strain_for_activation_hand_cases():
    # a = 0: the passive root ε = ln(1 + r/b1)/b2, the only one.
    got = strain_for_activation(0.5 * DEFAULT.fmax, 0.0)
    np.testing.assert_allclose(got, math.log(1 + 0.5 / 0.03) / 7, rtol=0, atol=1e-14)
    # a = 1, r = 1: ε = 0 is a root (f(0) = 1, fp(0) = 0), and the least |ε| one.
    np.testing.assert_allclose(strain_for_activation(DEFAULT.fmax, 1.0), 0.0, atol=1e-15)


def test_strain_for_activation_nan_without_root():
    """Docstring: 'Returns NaN where no |ε| ≤ ε_max satisfies the relation.' r = 2 exceeds
    every muscle's capacity (max f + fp ≈ 1.26)."""
    got = strain_for_activation(2.0 * DEFAULT.fmax, 1.0)
    assert np.all(np.isnan(got)), got
    got = strain_for_activation(0.5 * DEFAULT.fmax, 1.0, DEFAULT.with_overrides({"strain_max": 0.01}))
    # a f + fp ∈ [0.997, 1.002] for |ε| ≤ 0.01: no root at r = 0.5.
    assert np.all(np.isnan(got)), got


def test_strain_for_activation_close_roots_unit_ia():
    """Ia = 1, a = 1, r just below the local peak r* of f + fp: the two roots ε* ± 1e-5
    (ε* ≈ 0.01623) are the least |ε| ones; a third root lies near ε ≈ 0.44."""
    res = minimize_scalar(lambda x: -(_f(x, 1.0) + _fp(x)), bounds=(0.0, 0.1), method="bounded",
                          options={"xatol": 1e-13})
    r = -res.fun - 1e-9
    ref = _least_abs_root(r, 1.0, 1.0, n=400001)
    assert abs(ref - res.x) < 1e-4
    got = strain_for_activation(np.full(6, r) * UNIT.fmax, 1.0, UNIT)[0]
    assert got == pytest.approx(ref, abs=1e-6), (got, ref)


def test_strain_for_activation_recovers_inversion_strain():
    """Ia = 0.25, r = 0.999 × max: invert_force gives (a, ε) = (0.998998…, 0.000878…) with
    a f(ε) + fp(ε) = r to rounding, so a root with |ε| ≤ 0.000879 exists; at this a the
    curve a f + fp peaks right there and its two roots about the peak are closer than the
    801-point grid spacing (0.00125)."""
    p = params_with_ia(0.25)
    r = np.full(6, max_force_ratio(p)[0] * (1 - 1e-3))
    inv = invert_force(r, p)
    e, a = inv.strain[0], inv.activation[0]
    assert abs(a * _f(e, 0.25) + _fp(e) - r[0]) <= 1e-14
    got = strain_for_activation(r * p.fmax, inv.activation, p)
    assert np.all(np.abs(got) <= abs(e) + 1e-12), got


# ------------------------------------------------------------------ property-based

param_strategy = st.fixed_dictionaries({
    "ia": st.floats(0.25, 1.0),
    "b1": st.floats(0.01, 0.1),
    "b2": st.floats(3.0, 10.0),
    "em": st.floats(0.2, 0.6),
})


@settings(deadline=None, max_examples=25)
@given(param_strategy, st.floats(0.0, 1.0 - 1e-6))
# Found by hypothesis: a strong passive curve; the optimum (a ≈ 0.002, ε ≈ 0.424661) lies in a
# feasible strip (r − f ≤ fp ≤ r) about 0.0018 wide, narrower than the inversion grid.
@example({"ia": 0.5, "b1": 0.09375, "b2": 9.0, "em": 0.5}, 0.5)
# Found by hypothesis: 1e-6 below capacity the feasible strip around the peak of f + fp is
# a few 1e-4 wide, and rounding put the computed a = 1 edge just outside it.
@example({"ia": 0.25, "b1": 0.01, "b2": 8.3125, "em": 0.5}, 0.9999989999999999)
def test_property_invert_force_optimal(pp, u):
    ia, b1, b2, em = pp["ia"], pp["b1"], pp["b2"], pp["em"]
    p = params_with_ia(ia, passive_b1=b1, passive_b2=b2, strain_max=em)
    rmax = float(max_force_ratio(p)[0])
    r = u * rmax
    inv = invert_force(np.full(6, r), p)
    ref, _ = brute_phi(r, ia, b1, b2, em)
    # r ≤ (1 − 1e-6) × max over the grid of f + fp: attainable, and the two a = 1 roots
    # about the peak are ≳ 1e-4 apart, which the brute-force grid (5e-5) resolves.
    assert math.isfinite(ref)
    assert inv.feasible[0], (r, rmax)
    _check_round_trip(inv, p)
    assert inv.phi[0] <= ref + 1e-10
    # The brute force can miss a minimum in a feasible strip narrower than its grid
    # (seen: 6e-7 higher near a peak of f + fp); it is never lower than the inversion
    # by more than rounding, and never higher by more than its grid resolution.
    assert ref - inv.phi[0] <= 1e-6
    if r > 1e-12:
        # KKT: at the purely passive point (a = 0, fp(ε) = r > 0, so ε > 0) raising a and
        # lowering ε along the Hill curve lowers the cost to first order: never optimal.
        assert inv.branch[0] != 1


@settings(deadline=None, max_examples=25)
@given(param_strategy, st.floats(0.0, 1.0), st.floats(0.0, 1.4))
def test_property_strain_for_activation(pp, a, r):
    ia, b1, b2, em = pp["ia"], pp["b1"], pp["b2"], pp["em"]
    p = params_with_ia(ia, passive_b1=b1, passive_b2=b2, strain_max=em)
    got = strain_for_activation(np.full(6, r) * p.fmax, a, p)[0]
    ref = _least_abs_root(r, a, ia, b1=b1, b2=b2, em=em)
    if math.isnan(ref):
        # No root by the brute force; a returned strain must then still satisfy the
        # relation to rounding (e.g. r = 5e-324, whose root underflows).
        assert math.isnan(got) or abs(a * _f(got, ia) + _fp(got, b1, b2) - r) <= 1e-15, (r, a, got)
    else:
        assert abs(got) <= abs(ref) + 1e-11, (got, ref)
        assert abs(a * _f(got, ia) + _fp(got, b1, b2) - r) <= 1e-12


@settings(deadline=None, max_examples=25)
@given(st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6), st.lists(st.floats(0.25, 1.0), min_size=6, max_size=6))
def test_property_round_trip_random_muscles(u, ia):
    p = params_with_ia(ia)
    r = np.array(u) * max_force_ratio(p) * (1 - 1e-3)
    inv = invert_force(r, p)
    assert np.all(inv.feasible)
    _check_round_trip(inv, p)
    # φ is r² plus a non-negative part ...
    assert np.all(inv.phi >= r**2 - 1e-15)
    # ... and the reported a, ε reproduce F through strain_for_activation's root set.
    F = r * p.fmax
    e_back = strain_for_activation(F, inv.activation, p)
    assert np.all(np.abs(e_back) <= np.abs(inv.strain) + 1e-9)


@pytest.mark.parametrize("k", [3, 5, 7, 9])
def test_local_inversion_near_capacity_stays_on_the_model(k):
    """At r = cap (1 − 10⁻ᵏ) the interior branch runs past a = 1 (at k = 9: a = 1.000002,
    φ' ≈ 4 where the model's is 26–89). local_inversion must give the model's point:
    0 ≤ a ≤ 1 on the Hill curve, with φ and φ' of the exact (global) inversion. φ' to
    1e-6: on the a = 1 branch dε/dr = 1/(f' + fp') is ill-conditioned this close to the
    peak of f + fp, and the two roots agree only to rounding over that slope."""
    cap = max_force_ratio(DEFAULT)
    r = cap * (1 - 10.0**-k)
    inv = invert_force(r)
    for eps0 in (np.zeros(6), inv.strain, np.full(6, 0.01), np.full(6, -0.05)):
        e, a, phi, dphi, d2phi = local_inversion(r, eps0)
        assert np.all((a >= 0.0) & (a <= 1.0)), a
        assert np.all(np.abs(e) <= EPS_MAX)
        hill = [a[i] * _f(e[i], DEFAULT.ia[i]) + _fp(e[i]) for i in range(6)]
        np.testing.assert_allclose(hill, r, rtol=0, atol=1e-13)
        np.testing.assert_allclose(phi, inv.phi, rtol=1e-13)
        np.testing.assert_allclose(dphi, inv.dphi, rtol=1e-6)
        assert np.all(d2phi > 0)


def test_local_inversion_lu_beyond_its_active_peak():
    """LU (ia = 0.9) can exceed its active peak 1.0013 by passive stretch up to 1.199; from
    ε = 0 the interior branch there gives a up to 1.198. local_inversion must return the
    model's point (a ≤ 1, φ of the exact inversion and of a brute-force minimisation)."""
    lu = MUSCLES.index("LU")
    rs = np.linspace(1.002, 1.19, 20)
    r = np.full((rs.size, 6), 0.3)
    r[:, lu] = rs
    inv = invert_force(r)
    e, a, phi, dphi, _ = local_inversion(r, np.zeros_like(r))
    assert np.all((a >= 0.0) & (a <= 1.0))
    np.testing.assert_allclose(phi, inv.phi, rtol=1e-13)
    np.testing.assert_allclose(dphi, inv.dphi, rtol=1e-9)
    for k in (0, 9, 19):
        ref, _ = brute_phi(rs[k], DEFAULT.ia[lu])
        assert phi[k, lu] == pytest.approx(ref, rel=1e-9)


def test_invert_force_each_element_on_its_own(monkeypatch):
    """invert_force inverts each distinct (muscle, r) once, in blocks: a large array with
    repeated values (silent muscles, a force shared by postures), cut into blocks of 7,
    gives the same bits as every row inverted alone."""
    rng = np.random.default_rng(7)
    cap = max_force_ratio(DEFAULT)
    R = rng.uniform(0, 1, (40, 6)) * cap
    R[rng.uniform(size=R.shape) < 0.4] = 0.0
    R[5] = R[3]
    R[6] = cap * (1 - 1e-10)
    R[7, 2] = 1.3  # beyond capacity
    whole = invert_force(R)
    monkeypatch.setattr(muscle_module, "INVERT_BLOCK", 7)
    blocked = invert_force(R)
    for i in range(R.shape[0]):
        alone = invert_force(R[i])
        for field in ("activation", "strain", "phi", "dphi", "d2phi", "branch", "feasible"):
            for got in (whole, blocked):
                np.testing.assert_array_equal(getattr(got, field)[i], getattr(alone, field), err_msg=field)
    assert not whole.feasible[7, 2] and np.all(whole.phi[R == 0.0] == 0.0)
    assert invert_force(np.zeros((0, 6))).phi.shape == (0, 6)
