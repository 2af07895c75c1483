"""Tests of relaxfinger.model.extensor: the equilibrium matrix of paper Table 1 re-derived from
the band equations of docs/model.md §2 (joint moments computed from band tensions directly),
and the lifted form M(β)F = A_F F + A_w w with w = β ∘ F[BETA_INDEX]."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from relaxfinger.model.extensor import band_tensions, extensor_matrix, lifted_matrices, muscle_moments
from relaxfinger.model.geometry import moment_arms
from relaxfinger.model.params import BETA_INDEX, BETA_MUSCLES, DEFAULT, MOMENT_ARMS, MUSCLES

IDX = {name: k for k, name in enumerate(MOMENT_ARMS)}
COL = {name: k for k, name in enumerate(MUSCLES)}
BCOL = {name: k for k, name in enumerate(BETA_MUSCLES)}


def _bands_by_hand(F, beta, c_rb=0.992, c_ub=0.995):
    """docs/model.md §2, written out with named muscles."""
    fdp, fds, lu, ri, ui, edc = F
    b_edc, b_lu, b_ri, b_ui = beta
    rb = b_edc * edc + b_lu * lu + b_ri * ri
    ub = b_edc * edc + b_ui * ui
    te = c_rb * rb + c_ub * ub
    es = (1 - b_ui) * ui + (1 - b_lu) * lu + (1 - 2 * b_edc) * edc
    return rb, ub, te, es


def _moments_by_hand(F, beta, r, c_rb=0.992, c_ub=0.995):
    """Joint moments (flexing positive) from the band tensions directly:
    DIP = FDP·r − TE·r_TE; PIP = FDP·r + FDS·r − RB·r_RB − UB·r_UB − ES·r_ES;
    MCP = flexors + intrinsics (the whole RI force, including its remainder (1 − β_RI)
    F_RI on the proximal phalanx) − EDC·r_EDC."""
    fdp, fds, lu, ri, ui, edc = F
    rb, ub, te, es = _bands_by_hand(F, beta, c_rb, c_ub)
    dip = fdp * r[IDX["FDP/DIP"]] - te * r[IDX["TE/DIP"]]
    pip = (fdp * r[IDX["FDP/PIP"]] + fds * r[IDX["FDS/PIP"]]
           - rb * r[IDX["RB/PIP"]] - ub * r[IDX["UB/PIP"]] - es * r[IDX["ES/PIP"]])
    mcp = (fdp * r[IDX["FDP/MCP"]] + fds * r[IDX["FDS/MCP"]]
           + lu * r[IDX["LU/MCP"]] + ri * r[IDX["RI/MCP"]] + ui * r[IDX["UI/MCP"]]
           - edc * r[IDX["EDC/MCP"]])
    return np.array([dip, pip, mcp])


def _table1(beta, r):
    """Paper Table 1 as docs/model.md §3 prints it, entry by entry."""
    b_edc, b_lu, b_ri, b_ui = beta
    te, es, rb, ub = r[IDX["TE/DIP"]], r[IDX["ES/PIP"]], r[IDX["RB/PIP"]], r[IDX["UB/PIP"]]
    return np.array([
        [r[IDX["FDP/DIP"]], 0.0, -0.992 * te * b_lu, -0.992 * te * b_ri, -0.995 * te * b_ui, -1.987 * te * b_edc],
        [r[IDX["FDP/PIP"]], r[IDX["FDS/PIP"]],
         -rb * b_lu - es * (1 - b_lu),
         -rb * b_ri,
         -ub * b_ui - es * (1 - b_ui),
         -(ub + rb) * b_edc - es * (1 - 2 * b_edc)],
        [r[IDX["FDP/MCP"]], r[IDX["FDS/MCP"]], r[IDX["LU/MCP"]], r[IDX["RI/MCP"]], r[IDX["UI/MCP"]],
         -r[IDX["EDC/MCP"]]],
    ])


def _random_case(rng):
    theta = rng.uniform(-0.3, 2.0, size=3)
    beta = rng.uniform(0, 1, size=4) * np.array([0.5, 1, 1, 1])
    F = rng.uniform(0, 200, size=6)
    return theta, beta, F


def test_beta_index_points_at_the_beta_muscles():
    assert [MUSCLES[k] for k in BETA_INDEX] == ["EDC", "LU", "RI", "UI"]


@pytest.mark.parametrize("seed", range(20))
def test_band_tensions_by_hand(seed):
    rng = np.random.default_rng(seed)
    _, beta, F = _random_case(rng)
    np.testing.assert_allclose(band_tensions(F, beta), _bands_by_hand(F, beta), rtol=1e-14, atol=1e-12)


@pytest.mark.parametrize("seed", range(30))
def test_matrix_times_force_equals_band_moments(seed):
    rng = np.random.default_rng(100 + seed)
    theta, beta, F = _random_case(rng)
    r = moment_arms(theta)
    M = extensor_matrix(r, beta)
    expected = _moments_by_hand(F, beta, r)
    np.testing.assert_allclose(M @ F, expected, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(muscle_moments(F, beta, r), expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("seed", range(30))
def test_every_table1_entry_rederived_from_bands(seed):
    rng = np.random.default_rng(200 + seed)
    theta, beta, _ = _random_case(rng)
    r = moment_arms(theta)
    M = extensor_matrix(r, beta)
    # Column j of M is the moment of a unit force in muscle j alone (the band moments are
    # linear in F), computed from the band equations.
    from_bands = np.column_stack([_moments_by_hand(np.eye(6)[j], beta, r) for j in range(6)])
    np.testing.assert_allclose(M, from_bands, rtol=1e-13, atol=1e-16)
    # ... and the printed Table 1 (docs/model.md §3) is the same matrix.
    np.testing.assert_allclose(M, _table1(beta, r), rtol=1e-13, atol=1e-16)


def test_table1_at_default_extension_literal():
    """Hand-computed entries (mm) at θ = 0 with β = (0.5, 1, 0, 1): the paper's Table-2 β."""
    beta = np.array([0.5, 1.0, 0.0, 1.0])
    M = extensor_matrix(moment_arms(np.zeros(3)), beta) * 1e3
    expected = np.array([
        # FDP   FDS   LU              RI     UI              EDC
        [4.6, 0.0, -0.992 * 4.0, 0.0, -0.995 * 4.0, -1.987 * 4.0 * 0.5],
        [6.4, 5.1, -2.7, 0.0, -2.2, -(2.2 + 2.7) * 0.5],  # ES drops out: β_LU = β_UI = 1, β_EDC = 0.5
        [10.0, 12.0, 9.9, 8.2, 3.7, -9.2],
    ])
    np.testing.assert_allclose(M, expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("b_edc", [0.0, 0.13, 0.5])
def test_1987_is_0992_plus_0995(b_edc):
    r = moment_arms(np.array([0.3, 0.8, 0.5]))
    M = extensor_matrix(r, np.array([b_edc, 0.2, 0.4, 0.7]))
    te = r[IDX["TE/DIP"]]
    assert M[0, COL["EDC"]] == pytest.approx(-1.987 * te * b_edc, rel=1e-14, abs=1e-18)
    assert M[0, COL["EDC"]] == pytest.approx(M[0, COL["LU"]] / 0.2 * b_edc + M[0, COL["UI"]] / 0.7 * b_edc,
                                             rel=1e-13, abs=1e-18)


@pytest.mark.parametrize("b_ri", [0.0, 0.3, 1.0])
def test_ri_remainder_acts_at_mcp_only(b_ri):
    theta = np.array([0.7, 1.1, 0.4])
    r = moment_arms(theta)
    F = np.zeros(6)
    F[COL["RI"]] = 10.0
    beta = np.array([0.3, 0.5, b_ri, 0.8])
    m = muscle_moments(F, beta, r)
    # Only β_RI F_RI enters the radial band (hence TE and the PIP); the remainder
    # (1 − β_RI) F_RI is not in the extensor slip.
    assert m[0] == pytest.approx(-0.992 * b_ri * 10.0 * r[IDX["TE/DIP"]], abs=1e-15)
    assert m[1] == pytest.approx(-b_ri * 10.0 * r[IDX["RB/PIP"]], abs=1e-15)
    # The MCP sees the whole RI force, whatever β_RI.
    assert m[2] == pytest.approx(10.0 * r[IDX["RI/MCP"]], rel=1e-14)
    rb, ub, te, es = band_tensions(F, beta)
    assert es == 0.0 and ub == 0.0


def test_intrinsics_flex_and_edc_extends_the_mcp():
    M = extensor_matrix(moment_arms(np.full(3, 0.5)), np.array([0.25, 0.5, 0.5, 0.5]))
    for name in ("FDP", "FDS", "LU", "RI", "UI"):
        assert M[2, COL[name]] > 0
    assert M[2, COL["EDC"]] < 0
    # The extensor mechanism extends the DIP and PIP for every β muscle.
    for name in ("LU", "RI", "UI", "EDC"):
        assert M[0, COL[name]] < 0 and M[1, COL[name]] < 0


def test_band_fractions_parameter_is_used():
    p = dataclasses.replace(DEFAULT, band_fractions=(0.9, 0.8))
    rng = np.random.default_rng(7)
    theta, beta, F = _random_case(rng)
    r = moment_arms(theta, p)
    np.testing.assert_allclose(extensor_matrix(r, beta, p) @ F, _moments_by_hand(F, beta, r, 0.9, 0.8), rtol=1e-13)


@pytest.mark.parametrize("seed", range(20))
def test_lifted_form_reproduces_bilinear(seed):
    rng = np.random.default_rng(300 + seed)
    theta, beta, F = _random_case(rng)
    r = moment_arms(theta)
    AF, Aw = lifted_matrices(r)
    assert AF.shape == (3, 6) and Aw.shape == (3, 4)
    w = beta * F[list(BETA_INDEX)]
    np.testing.assert_allclose(AF @ F + Aw @ w, _moments_by_hand(F, beta, r), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(AF @ F + Aw @ w, extensor_matrix(r, beta) @ F, rtol=1e-13, atol=1e-13)


def test_lifted_matrices_are_beta_independent_parts():
    """A_F is M at β = 0; A_w[:, j] is ∂M/∂β_j on muscle j's column (M is affine in β)."""
    r = moment_arms(np.array([0.2, 0.9, 1.3]))
    AF, Aw = lifted_matrices(r)
    np.testing.assert_allclose(AF, _table1(np.zeros(4), r), rtol=1e-14, atol=1e-18)
    for j, name in enumerate(BETA_MUSCLES):
        e = np.zeros(4)
        e[j] = 1.0
        dM = _table1(e, r) - _table1(np.zeros(4), r)
        np.testing.assert_allclose(Aw[:, j], dM[:, COL[name]], rtol=1e-13, atol=1e-18)
        others = [k for k in range(6) if k != COL[name]]
        assert np.all(dM[:, others] == 0)


def test_broadcast_over_postures():
    rng = np.random.default_rng(11)
    theta = rng.uniform(0, 1.5, size=(5, 3))
    beta = rng.uniform(0, 0.5, size=(5, 4))
    F = rng.uniform(0, 50, size=(5, 6))
    r = moment_arms(theta)
    batch = muscle_moments(F, beta, r)
    for i in range(5):
        np.testing.assert_allclose(batch[i], _moments_by_hand(F[i], beta[i], r[i]), rtol=1e-13, atol=1e-13)


@settings(deadline=None, max_examples=100)
@given(
    st.lists(st.floats(-0.5, 2.5), min_size=3, max_size=3),
    st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4),
    st.lists(st.floats(0.0, 500.0), min_size=6, max_size=6),
)
def test_property_bilinear_equals_lifted_equals_bands(theta, beta, F):
    beta = np.array(beta) * np.array([0.5, 1, 1, 1])
    F = np.array(F)
    r = moment_arms(np.array(theta))
    expected = _moments_by_hand(F, beta, r)
    AF, Aw = lifted_matrices(r)
    scale = 1e-13 * (1 + np.abs(F).sum() * 0.02)
    np.testing.assert_allclose(extensor_matrix(r, beta) @ F, expected, rtol=1e-12, atol=scale)
    np.testing.assert_allclose(AF @ F + Aw @ (beta * F[list(BETA_INDEX)]), expected, rtol=1e-12, atol=scale)
