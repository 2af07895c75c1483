"""Tests of relaxfinger.model.activation against the reference values of docs/model.md §6.1
and §7.1: the published formulas (Manal & Buchanan 2003; Buchanan et al. 2004) evaluated
by hand, independently of this code."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from relaxfinger.model.activation import (
    ManalBuchanan,
    activation_from_neural,
    activation_slope,
    emg_filter_coefficients,
    manal_buchanan_coefficients,
    neural_activation_from_excitation,
    neural_from_activation,
    normalised_excitation,
    semg_envelope,
    synthetic_mvc,
    synthetic_semg,
)
from relaxfinger.model.params import DEFAULT, MUSCLES

# ------------------------------------------------------------------ Manal-Buchanan curve

# docs/model.md §6.1 (Manal & Buchanan 2003 evaluated by hand):
# A, u0, a0, x, alpha, beta, m, c, alpha*beta, u(a = 0.04)
TABLE = [
    (0.12, 0.2236, 0.3934, 1.92125, 0.20474, 26.0656, 0.78141, 0.21859, 5.337, 0.00828),
    (0.1, 0.2378, 0.3792, 1.53701, 0.24672, 15.3524, 0.81446, 0.18554, 3.788, 0.01146),
    (0.015, 0.2979, 0.3191, 0.20235, 1.57701, 0.75287, 0.96979, 0.03021, 1.187, 0.03412),
    (0.01, 0.3014, 0.3156, 0.13410, 2.35322, 0.47610, 0.97976, 0.02024, 1.120, 0.03601),
    (0.0058, 0.3044, 0.3126, 0.07740, 4.03864, 0.26438, 0.98821, 0.01179, 1.068, 0.03765),
    (0.004, 0.3057, 0.3113, 0.05327, 5.84413, 0.17900, 0.99185, 0.00815, 1.046, 0.03837),
    (0.002, 0.3071, 0.3099, 0.02658, 11.6614, 0.08770, 0.99592, 0.00408, 1.023, 0.03918),
]


@pytest.mark.parametrize("row", TABLE, ids=[f"A={r[0]}" for r in TABLE])
def test_table_row(row):
    A, u0, a0, x, alpha, beta, m, c, ab, u004 = row
    mb = manal_buchanan_coefficients(A)
    assert isinstance(mb, ManalBuchanan) and not mb.identity
    assert mb.u0 == pytest.approx(u0, abs=5e-5)
    assert mb.a0 == pytest.approx(a0, abs=5e-5)
    assert mb.a0 / mb.alpha == pytest.approx(x, abs=5e-6)
    # printed to 4-6 significant digits: half a unit in the last digit is < 6e-5 relative
    assert mb.alpha == pytest.approx(alpha, rel=6e-5)
    assert mb.beta == pytest.approx(beta, rel=6e-5)
    assert mb.m == pytest.approx(m, abs=5e-6)
    assert mb.c == pytest.approx(c, abs=5e-6)
    assert mb.alpha * mb.beta == pytest.approx(ab, abs=5e-4)
    assert mb.initial_slope == pytest.approx(ab, abs=5e-4)
    assert activation_slope(0.0, A) == pytest.approx(ab, abs=5e-4)
    assert neural_from_activation(0.04, A) == pytest.approx(u004, abs=5e-6)


def test_model_md_reference_numbers():
    mb = manal_buchanan_coefficients(0.1)
    assert mb.alpha == pytest.approx(0.24672, abs=5e-6)
    assert mb.beta == pytest.approx(15.352, abs=5e-4)
    assert mb.m == pytest.approx(0.81446, abs=5e-6)
    mb = manal_buchanan_coefficients(0.015)
    assert mb.alpha == pytest.approx(1.57701, abs=5e-6)
    assert mb.beta == pytest.approx(0.75287, abs=5e-6)


def test_node_is_plus_sign_and_c_is_one_minus_m():
    mb = manal_buchanan_coefficients(0.1)
    assert mb.u0 == pytest.approx(0.3085 - 0.1 / math.sqrt(2), abs=1e-15)
    assert mb.a0 == pytest.approx(0.3085 + 0.1 / math.sqrt(2), abs=1e-15)
    assert mb.m + mb.c == pytest.approx(1.0, abs=1e-15)
    assert mb.m == pytest.approx((1 - mb.a0) / (1 - mb.u0), rel=1e-15)


@pytest.mark.parametrize("A, expected", [
    (0.1, [0.0352, 0.1405, 0.2295, 0.3463, 0.5928]),
    (0.015, [0.0118, 0.0583, 0.1145, 0.2212, 0.5151]),
])
def test_forward_spot_values(A, expected):
    a = activation_from_neural(np.array([0.01, 0.05, 0.1, 0.2, 0.5]), A)
    np.testing.assert_allclose(a, expected, atol=5.001e-5)


@pytest.mark.parametrize("A", [0.12, 0.1, 0.015, 0.002, 1e-5])
def test_root_to_machine_precision(A):
    mb = manal_buchanan_coefficients(A)
    x = mb.a0 / mb.alpha
    k = mb.m * mb.u0 / mb.a0
    # Residual of (1 - e^-x)/x = k at a few ulps.
    assert abs(-math.expm1(-x) / x - k) < 4 * np.finfo(float).eps
    if A >= 1e-3:  # brentq is well conditioned here
        xb = brentq(lambda t: -math.expm1(-t) / t - k, 1e-9, 50.0, xtol=1e-300, rtol=4 * np.finfo(float).eps)
        assert x == pytest.approx(xb, rel=1e-12)


@pytest.mark.parametrize("A", [0.12, 0.1, 0.015, 0.01, 0.0058, 0.004, 0.002, 2e-5])
def test_value_and_slope_continuity_at_node(A):
    mb = manal_buchanan_coefficients(A)
    # value: the log branch evaluated at u0 lands on a0
    assert mb.alpha * math.log1p(mb.beta * mb.u0) == pytest.approx(mb.a0, abs=2e-16 * 4)
    a_node = activation_from_neural(mb.u0, A)
    assert a_node == pytest.approx(mb.a0, abs=1e-15)
    h = 1e-6
    left = (a_node - activation_from_neural(mb.u0 - h, A)) / h
    right = (activation_from_neural(mb.u0 + h, A) - a_node) / h
    # curvature alone gives |left - right| <= h |a''| / 2 < 2e-6 here; a slope jump of the
    # size a 1e-4 Newton tolerance leaves (1.5e-4 at A = 0.1) would fail.
    assert abs(left - right) < 1e-5
    assert right == pytest.approx(mb.m, abs=1e-8)
    assert activation_slope(mb.u0 - 1e-12, A) == pytest.approx(mb.m, abs=1e-10)


@pytest.mark.parametrize("A", list(DEFAULT.shape_A) + [0.12])
def test_endpoints(A):
    assert activation_from_neural(0.0, A) == 0.0
    assert activation_from_neural(1.0, A) == pytest.approx(1.0, abs=1e-15)
    assert neural_from_activation(0.0, A) == 0.0
    assert neural_from_activation(1.0, A) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("A", list(DEFAULT.shape_A) + [0.12, 1e-6, 3e-5])
def test_inverse_round_trip_grid(A):
    u = np.linspace(0.0, 1.0, 100_001)
    assert np.max(np.abs(neural_from_activation(activation_from_neural(u, A), A) - u)) <= 1e-15
    a = np.linspace(0.0, 1.0, 100_001)
    assert np.max(np.abs(activation_from_neural(neural_from_activation(a, A), A) - a)) <= 1e-15


@pytest.mark.parametrize("A", [0.0, 5e-7])
def test_identity_for_tiny_A(A):
    mb = manal_buchanan_coefficients(A)
    assert mb.identity and mb.m == 1.0 and mb.c == 0.0
    u = np.linspace(0, 1, 11)
    np.testing.assert_array_equal(activation_from_neural(u, A), u)
    np.testing.assert_array_equal(neural_from_activation(u, A), u)
    np.testing.assert_array_equal(activation_slope(u, A), np.ones_like(u))


def test_just_above_identity_threshold_is_close_to_identity():
    u = np.linspace(0, 1, 101)
    assert np.max(np.abs(activation_from_neural(u, 2e-6) - u)) < 1e-5
    assert np.max(np.abs(activation_from_neural(u, 2e-6) - u)) > 0


def test_clipping():
    assert activation_from_neural(-0.3, 0.1) == 0.0
    assert activation_from_neural(1.7, 0.1) == pytest.approx(1.0, abs=1e-15)
    assert neural_from_activation(2.0, 0.1) == pytest.approx(1.0, abs=1e-15)


def test_vectorised_per_muscle_A():
    rng = np.random.default_rng(1)
    u = rng.uniform(0, 1, size=(50, len(MUSCLES)))
    a = activation_from_neural(u, DEFAULT.shape_A)
    assert a.shape == u.shape
    for j, A in enumerate(DEFAULT.shape_A):
        np.testing.assert_array_equal(a[:, j], activation_from_neural(u[:, j], float(A)))
    back = neural_from_activation(a, DEFAULT.shape_A)
    np.testing.assert_allclose(back, u, atol=1e-15, rtol=0)
    s = activation_slope(u, DEFAULT.shape_A)
    assert s.shape == u.shape
    # FDP (A = 0.1) is strongly curved: at small u, a is ~3.5x u (docs/model.md §6)
    assert activation_from_neural(0.01, DEFAULT.shape_A[0]) / 0.01 == pytest.approx(3.52, abs=0.01)


def test_mixed_identity_and_curved_A():
    A = np.array([0.0, 0.1])
    a = activation_from_neural(np.array([[0.01, 0.01]]), A)
    assert a[0, 0] == 0.01
    assert a[0, 1] == pytest.approx(0.0352, abs=5e-5)


def test_slope_matches_central_differences():
    u = np.linspace(0.02, 0.98, 97)
    u = u[np.abs(u - manal_buchanan_coefficients(0.1).u0) > 1e-3]
    h = 1e-6
    fd = (activation_from_neural(u + h, 0.1) - activation_from_neural(u - h, 0.1)) / (2 * h)
    np.testing.assert_allclose(activation_slope(u, 0.1), fd, rtol=1e-7)


@pytest.mark.parametrize("A", [-0.01, 0.1201, 0.13, float("nan"), float("inf")])
def test_bad_A_raises(A):
    with pytest.raises(ValueError):
        manal_buchanan_coefficients(A)
    with pytest.raises(ValueError):
        activation_from_neural(0.5, A)
    with pytest.raises(ValueError):
        neural_from_activation(0.5, A)


def test_bad_A_in_array_raises():
    with pytest.raises(ValueError):
        activation_from_neural(np.zeros((3, 2)), np.array([0.1, 0.2]))


A_STRATEGY = st.floats(min_value=0.0, max_value=0.12, exclude_min=True, allow_nan=False)
UNIT = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(A=A_STRATEGY, u=UNIT)
def test_property_round_trip(A, u):
    a = activation_from_neural(u, A)
    assert 0.0 <= a <= 1.0
    assert abs(neural_from_activation(a, A) - u) <= 2e-15
    assert abs(activation_from_neural(neural_from_activation(u, A), A) - u) <= 2e-15


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(A=A_STRATEGY, u1=UNIT, u2=UNIT)
def test_property_monotone_and_concave(A, u1, u2):
    lo, hi = min(u1, u2), max(u1, u2)
    a_lo, a_hi = activation_from_neural(lo, A), activation_from_neural(hi, A)
    assert a_lo <= a_hi
    assert neural_from_activation(a_lo, A) <= neural_from_activation(a_hi, A)
    # concave through (0,0) and (1,1): the curve lies on or above a = u
    assert a_lo >= lo - 1e-15
    assert activation_slope(lo, A) >= activation_slope(hi, A) - 1e-12


# ---------------------------------------------------------------------- EMG -> u filter

# docs/model.md §7.1: gamma = -1/(1 + 1/(fs T)) for (fs, T), evaluated by hand
GAMMA_TABLE = [
    (100, 0.020, -0.667), (100, 0.040, -0.800), (100, 0.060, -0.857),
    (1000, 0.020, -0.952), (1000, 0.040, -0.976), (1000, 0.060, -0.984),
    (2000, 0.020, -0.976), (2000, 0.040, -0.988), (2000, 0.060, -0.992),
]


@pytest.mark.parametrize("fs, T, gamma", GAMMA_TABLE)
def test_gamma_table(fs, T, gamma):
    alpha, beta1, beta2, nd = emg_filter_coefficients(fs, T, 0.0)
    g = beta1 / 2
    assert g == pytest.approx(gamma, abs=5e-4)
    assert beta2 == pytest.approx(g * g, rel=1e-15)
    assert alpha == pytest.approx((1 + g) ** 2, rel=1e-12)
    assert alpha / (1 + beta1 + beta2) == pytest.approx(1.0, rel=1e-12)  # unit DC gain
    assert nd == 0


def test_default_filter_and_delay_samples():
    alpha, beta1, beta2, nd = emg_filter_coefficients(1000.0)
    assert beta1 == pytest.approx(-2 * 40 / 41, rel=1e-15)
    assert nd == 40
    assert emg_filter_coefficients(1000.0, 0.04, 0.0126)[3] == 13
    assert emg_filter_coefficients(2000.0, 0.04, 0.0124)[3] == 25


@pytest.mark.parametrize("args", [(0.0,), (-5.0,), (1000.0, 0.0), (1000.0, 0.04, -0.01), (float("nan"),)])
def test_filter_bad_args(args):
    with pytest.raises(ValueError):
        emg_filter_coefficients(*args)


def test_constant_input_gives_constant_output():
    e = np.full(500, 0.3)
    u = neural_activation_from_excitation(e, 1000.0)
    # poles at 0.976 amplify rounding by ~1/(1 - p)^2 = 1.7e3, hence 1e-12 not eps
    np.testing.assert_allclose(u, 0.3, rtol=0, atol=1e-12)
    E = np.tile([0.1, 0.0, 0.7, 1.0, 0.25, 0.5], (300, 1))
    U = neural_activation_from_excitation(E, 1000.0)
    assert U.shape == E.shape
    np.testing.assert_allclose(U, E, rtol=0, atol=1e-12)


def test_impulse_response_closed_form_and_peak():
    fs, T = 1000.0, 0.040
    e = np.zeros(2000)
    e[10] = 1.0
    h = neural_activation_from_excitation(e, fs, T, 0.0)
    assert np.all(h >= 0)
    assert np.all(h[:10] == 0)
    peak = int(np.argmax(h)) - 10
    assert peak in (39, 40)  # ~T fs samples
    # critically damped: h[n] = alpha (n + 1) p^n with the double pole p = -gamma = 40/41
    p = 40 / 41
    n = np.arange(200)
    np.testing.assert_allclose(h[10:210], (1 - p) ** 2 * (n + 1) * p**n, rtol=1e-12)
    assert h.sum() == pytest.approx(1.0, abs=1e-9)  # unit DC gain


def test_impulse_peak_at_low_rate():
    e = np.zeros(200)
    e[5] = 1.0
    h = neural_activation_from_excitation(e, 100.0, 0.040, 0.0)
    assert int(np.argmax(h)) - 5 in (3, 4)


def test_delay_shifts_by_whole_samples():
    fs = 1000.0
    rng = np.random.default_rng(3)
    e = np.clip(np.cumsum(rng.normal(0, 0.02, 800)) + 0.3, 0, 1)
    u0 = neural_activation_from_excitation(e, fs, 0.04, 0.0)
    u40 = neural_activation_from_excitation(e, fs, 0.04, 0.040)
    np.testing.assert_allclose(u40[40:], u0[:-40], rtol=0, atol=1e-12)
    np.testing.assert_allclose(u40[:40], e[0], rtol=0, atol=1e-12)  # held at e[0]
    u13 = neural_activation_from_excitation(e, fs, 0.04, 0.0126)
    np.testing.assert_allclose(u13[13:], u0[:-13], rtol=0, atol=1e-12)
    assert not np.allclose(u13[12:-1], u0[:-13])


def test_delay_longer_than_signal_and_clamping():
    e = np.linspace(0.2, 0.9, 10)
    u = neural_activation_from_excitation(e, 1000.0, 0.04, 0.040)
    np.testing.assert_allclose(u, 0.2, atol=1e-12)
    u = neural_activation_from_excitation(np.full(50, 1.5), 1000.0)
    np.testing.assert_allclose(u, 1.0, atol=1e-13)
    u = neural_activation_from_excitation(np.full(50, -0.5), 1000.0)
    np.testing.assert_allclose(u, 0.0, atol=1e-13)


def test_step_response_is_monotone_and_reaches_one():
    e = np.r_[np.zeros(50), np.ones(950)]
    u = neural_activation_from_excitation(e, 1000.0, 0.04, 0.0)
    assert np.all(np.diff(u) >= -1e-15)
    assert u[-1] == pytest.approx(1.0, abs=1e-6)
    # 2nd-order critically damped step: 1 - (1 + t/T) e^{-t/T} at t = T gives 0.264
    assert u[50 + 40] == pytest.approx(1 - 2 * math.exp(-1), abs=0.02)


@pytest.mark.parametrize("e", [np.array([]), np.array([0.1, np.nan]), np.zeros((3, 2, 2))])
def test_excitation_bad_inputs(e):
    with pytest.raises(ValueError):
        neural_activation_from_excitation(e, 1000.0)


# ------------------------------------------------------------------------ sEMG envelope


def test_envelope_of_sine_is_mean_rectified_value():
    fs = 2000.0
    t = np.arange(int(4 * fs)) / fs
    x = 2.0 * np.sin(2 * np.pi * 100 * t) + 0.5  # DC offset removed by the chain
    env = semg_envelope(x, fs)
    mid = env[int(fs):-int(fs)]
    # mean of |2 sin| is 4/pi
    np.testing.assert_allclose(mid, 4 / np.pi, rtol=0.01)


def test_envelope_rejects_low_frequency_content():
    fs = 2000.0
    t = np.arange(int(4 * fs)) / fs
    env = semg_envelope(np.sin(2 * np.pi * 1.0 * t), fs)  # 1 Hz motion artefact
    assert np.max(np.abs(env[int(fs):-int(fs)])) < 0.05


PROFILE_LEVELS = np.array([0.1, 0.5, 0.2, 0.8, 0.3, 1.0, 0.05])


def _profile(fs, seconds_per_level=1.0):
    n = int(seconds_per_level * fs)
    return np.repeat(PROFILE_LEVELS, n), n


def test_envelope_recovers_profile_levels():
    fs = 2000.0
    prof, n = _profile(fs)
    raw = synthetic_semg(prof, fs, seed=7)
    env = semg_envelope(raw, fs)
    trim = int(0.25 * fs)
    means = np.array([env[i * n + trim:(i + 1) * n - trim].mean() for i in range(len(PROFILE_LEVELS))])
    assert np.corrcoef(means, PROFILE_LEVELS)[0, 1] > 0.95
    # Gaussian carrier of RMS 1 mV: rectified mean sqrt(2/pi) mV per unit excitation
    np.testing.assert_allclose(means / PROFILE_LEVELS, 1e-3 * math.sqrt(2 / math.pi), rtol=0.15)


def test_normalised_excitation_per_column():
    fs = 1000.0
    prof, n = _profile(fs)
    P = np.column_stack([prof, prof[::-1]])
    raw = synthetic_semg(P, fs, seed=11)
    mvc = synthetic_mvc(3.0, fs, seed=12, n_channels=2, amplitude=np.array([1e-3, 2e-3]))
    e = normalised_excitation(raw, fs, mvc)
    assert e.shape == P.shape
    assert e.min() >= 0.0 and e.max() <= 1.0
    trim = int(0.25 * fs)
    m0 = np.array([e[i * n + trim:(i + 1) * n - trim, 0].mean() for i in range(len(PROFILE_LEVELS))])
    assert np.corrcoef(m0, PROFILE_LEVELS)[0, 1] > 0.95
    # column 1's MVC is twice as strong, so its normalised excitation is about half
    m1 = np.array([e[i * n + trim:(i + 1) * n - trim, 1].mean() for i in range(len(PROFILE_LEVELS))])
    assert np.corrcoef(m1, PROFILE_LEVELS[::-1])[0, 1] > 0.95
    ratio = m1[::-1].sum() / m0.sum()
    assert 0.4 < ratio < 0.6
    # at excitation 1 the envelope mean sits below its MVC peak, but not far
    assert 0.6 < m0[5] < 1.0


def test_normalised_excitation_clips_above_mvc():
    fs = 1000.0
    raw = synthetic_semg(np.ones(3000), fs, seed=1, amplitude=3e-3)
    mvc = synthetic_mvc(3.0, fs, seed=2, amplitude=1e-3)
    e = normalised_excitation(raw, fs, mvc)
    assert e.max() == 1.0
    assert np.mean(e == 1.0) > 0.9


def test_synthetic_semg_is_deterministic_and_seeded():
    prof = np.linspace(0, 1, 1000)
    a = synthetic_semg(prof, 1000.0, seed=5)
    b = synthetic_semg(prof, 1000.0, seed=5)
    c = synthetic_semg(prof, 1000.0, seed=6)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert a.shape == prof.shape
    # amplitude-modulated: the second half carries far more power than the first tenth
    assert np.std(a[500:]) > 5 * np.std(a[:100])


@pytest.mark.parametrize("kwargs, fs, n", [
    ({}, 800.0, 4000),                           # 450 Hz >= fs/2
    ({}, 900.0, 4000),                           # 450 Hz == fs/2
    ({"band": (450.0, 10.0)}, 2000.0, 4000),     # reversed band
    ({"band": (0.0, 450.0)}, 2000.0, 4000),
    ({"lowpass": 1000.0}, 2000.0, 4000),         # low-pass at Nyquist
    ({"order": 0}, 2000.0, 4000),
    ({}, 2000.0, 10),                            # too short
    ({}, 0.0, 4000),
])
def test_envelope_bad_inputs(kwargs, fs, n):
    x = np.random.default_rng(0).standard_normal(n)
    with pytest.raises(ValueError):
        semg_envelope(x, fs, **kwargs)


def test_envelope_nan_raises_with_message():
    x = np.random.default_rng(0).standard_normal(4000)
    x[100] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        semg_envelope(x, 2000.0)
    with pytest.raises(ValueError, match="fs/2"):
        semg_envelope(np.ones(4000), 800.0)
    with pytest.raises(ValueError, match="too short"):
        semg_envelope(np.ones(10), 2000.0)


def test_normalised_excitation_bad_inputs():
    fs = 1000.0
    raw = synthetic_semg(np.ones((2000, 2)), fs, seed=1)
    with pytest.raises(ValueError):
        normalised_excitation(raw, fs, synthetic_mvc(2.0, fs, seed=2, n_channels=3))
    with pytest.raises(ValueError):
        normalised_excitation(raw, fs, np.zeros((2000, 2)))
