"""Tests of relaxfinger.model.geometry and Parameters.with_overrides against independent
derivations: the moment-arm tables of docs/model.md §4.2 (the bowstring law evaluated by
hand), the straight-tendon bowstring length by finite differences, gravity moments worked
by hand (docs/model.md §4.3), and fingertip moments by virtual work (J^T f)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from relaxfinger.model.geometry import (
    fingertip_moments,
    gravity_moments,
    joint_positions,
    moment_arms,
    segment_angles,
)
from relaxfinger.model.params import DEFAULT, MOMENT_ARM_JOINT, MOMENT_ARMS, MUSCLES, SEGMENTS, Parameters

DEG = math.pi / 180.0
IDX = {name: k for k, name in enumerate(MOMENT_ARMS)}
JOINT_OF = {"DIP": 0, "PIP": 1, "MCP": 2}
BOWSTRING = ("FDP/DIP", "FDP/PIP", "FDS/PIP", "FDP/MCP", "FDS/MCP", "LU/MCP", "RI/MCP", "UI/MCP")
CONSTANT = {"TE/DIP": 4.0, "ES/PIP": 5.6, "RB/PIP": 2.7, "UB/PIP": 2.2, "EDC/MCP": 9.2}


def posture(angle_deg: float) -> np.ndarray:
    return np.full(3, angle_deg * DEG)


# ------------------------------------------------------------------ moment arms

# docs/model.md §4.2 (r = h cos(θ/2) + d sin(θ/2) by hand): r(0°), r(45°), r(90°) in mm,
# rounded to 0.1 mm.
TABLE_MM = {
    "FDP/DIP": (4.6, 5.9, 6.3),
    "FDP/PIP": (6.4, 9.8, 11.7),
    "FDS/PIP": (5.1, 8.7, 10.9),
    "FDP/MCP": (10.0, 12.5, 13.2),
    "FDS/MCP": (12.0, 14.6, 15.1),
}


@pytest.mark.parametrize("name", sorted(TABLE_MM))
@pytest.mark.parametrize("col, angle", [(0, 0.0), (1, 45.0), (2, 90.0)])
def test_flexor_moment_arms_match_model_table(name, col, angle):
    r_mm = moment_arms(posture(angle))[IDX[name]] * 1e3
    assert abs(r_mm - TABLE_MM[name][col]) <= 0.05 + 1e-9


@pytest.mark.parametrize("name, h_mm", [("LU/MCP", 9.9), ("RI/MCP", 8.2), ("UI/MCP", 3.7)])
def test_intrinsic_moment_arms_at_extension_are_h(name, h_mm):
    # r(0) = h for the bowstring law (docs/model.md §4 table, column h).
    assert moment_arms(np.zeros(3))[IDX[name]] * 1e3 == pytest.approx(h_mm, abs=1e-9)


@pytest.mark.parametrize("name, value_mm", sorted(CONSTANT.items()))
@pytest.mark.parametrize("angle", [-20.0, 0.0, 45.0, 90.0, 118.8])
def test_extensor_moment_arms_are_constant(name, value_mm, angle):
    assert moment_arms(posture(angle))[IDX[name]] * 1e3 == pytest.approx(value_mm, abs=1e-9)


# docs/model.md §4.2, last column: the bowstring law at the paper's posture (2.0735 rad =
# 118.8° at every joint), rounded to 0.1 mm: FDP/DIP 6.0, FDP/PIP 12.0, FDS/PIP 11.5,
# FDP/MCP 12.5 and FDS/MCP 14.1 mm.
PAPER_POSTURE_MM = {"FDP/DIP": 6.0, "FDP/PIP": 12.0, "FDS/PIP": 11.5, "FDP/MCP": 12.5, "FDS/MCP": 14.1}


@pytest.mark.parametrize("name", sorted(PAPER_POSTURE_MM))
def test_moment_arms_at_paper_posture(name):
    r_mm = moment_arms(np.full(3, 2.0735))[IDX[name]] * 1e3
    assert abs(r_mm - PAPER_POSTURE_MM[name]) <= 0.05 + 1e-9


def _tendon_length_geometric(theta, h, d):
    """Straight tendon between pulley mouths P = (-d, -h) on the proximal bone and
    Q = R(-θ)(d, -h) on the distal bone (flexion turns the distal bone volarly, i.e.
    clockwise in a frame with y dorsal)."""
    px, py = -d, -h
    qx = d * math.cos(theta) - h * math.sin(theta)
    qy = -d * math.sin(theta) - h * math.cos(theta)
    return math.hypot(qx - px, qy - py)


def _tendon_length_closed(theta, h, d):
    return 2.0 * (d * math.cos(theta / 2) - h * math.sin(theta / 2))


@pytest.mark.parametrize("name", BOWSTRING)
@pytest.mark.parametrize("angle", [-20.0, 0.0, 10.0, 33.0, 45.0, 70.0, 90.0, 110.0])
def test_bowstring_law_is_minus_dL_dtheta(name, angle):
    arm = DEFAULT.moment_arms[name]
    h, d = arm.h, arm.d
    theta = angle * DEG
    step = 1e-5
    if d * math.cos(theta / 2) > h * math.sin(theta / 2):
        # The closed form of L is the geometric pulley-to-pulley distance (docs/model.md §4).
        assert _tendon_length_geometric(theta, h, d) == pytest.approx(_tendon_length_closed(theta, h, d), rel=1e-12)
        length = _tendon_length_geometric
    else:
        # Beyond the domain the straight line would cross the joint axis; the law is still
        # −dL/dθ of the closed form (which docs/model.md §4 and the code extend).
        length = _tendon_length_closed
    dL = (length(theta + step, h, d) - length(theta - step, h, d)) / (2 * step)
    th = np.zeros(3)
    th[JOINT_OF[name.split("/")[1]]] = theta
    # Central difference error ~ step² L''' / 6 ≈ 1e-10 * 1e-2 m; rounding ~ 1e-16/1e-5.
    assert moment_arms(th)[IDX[name]] == pytest.approx(-dL, abs=1e-10)


def test_moment_arm_uses_the_angle_of_its_own_joint():
    base = moment_arms(np.zeros(3))
    for j, joint in enumerate(("DIP", "PIP", "MCP")):
        th = np.zeros(3)
        th[j] = 60 * DEG
        r = moment_arms(th)
        for name in MOMENT_ARMS:
            changed = not math.isclose(r[IDX[name]], base[IDX[name]], rel_tol=0, abs_tol=1e-15)
            assert changed == (name.endswith("/" + joint) and name in BOWSTRING), name


def test_moment_arms_broadcast_over_postures():
    rng = np.random.default_rng(1)
    th = rng.uniform(-0.3, 2.0, size=(4, 5, 3))
    batch = moment_arms(th)
    assert batch.shape == (4, 5, 13)
    for i in range(4):
        for k in range(5):
            np.testing.assert_array_equal(batch[i, k], moment_arms(th[i, k]))


def test_moment_arms_reject_bad_shape():
    with pytest.raises(ValueError):
        moment_arms(np.zeros(2))


# ------------------------------------------------------------------ kinematics


def _tip_position(theta, L=(47.0e-3, 28.8e-3, 21.0e-3)):
    """Fingertip (x distal along the metacarpal, y dorsal; MCP at the origin), by hand:
    P1 at angle θ_MCP below the x axis, P2 at θ_MCP + θ_PIP, P3 at θ_MCP + θ_PIP + θ_DIP."""
    dip, pip, mcp = theta
    a1, a2, a3 = mcp, mcp + pip, mcp + pip + dip
    x = L[0] * math.cos(a1) + L[1] * math.cos(a2) + L[2] * math.cos(a3)
    y = -(L[0] * math.sin(a1) + L[1] * math.sin(a2) + L[2] * math.sin(a3))
    return np.array([x, y])


def test_joint_positions_by_hand():
    th = np.array([20.0, 35.0, 50.0]) * DEG  # DIP, PIP, MCP
    L1, L2, L3 = 47.0e-3, 28.8e-3, 21.0e-3
    a1, a2, a3 = 50 * DEG, 85 * DEG, 105 * DEG
    pip = np.array([L1 * math.cos(a1), -L1 * math.sin(a1)])
    dip = pip + np.array([L2 * math.cos(a2), -L2 * math.sin(a2)])
    tip = dip + np.array([L3 * math.cos(a3), -L3 * math.sin(a3)])
    pos = joint_positions(th)
    np.testing.assert_allclose(pos, np.stack([np.zeros(2), pip, dip, tip]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(segment_angles(th), [a1, a2, a3], rtol=0, atol=1e-15)
    # Extended finger: tip at L1 + L2 + L3 along x; flexed 90° at the MCP only: tip below.
    np.testing.assert_allclose(joint_positions(np.zeros(3))[3], [96.8e-3, 0.0], atol=1e-15)
    np.testing.assert_allclose(joint_positions(np.array([0, 0, math.pi / 2]))[3], [0.0, -96.8e-3], atol=1e-15)


# ------------------------------------------------------------------ gravity

G = 9.80665
M1, M2, M3 = 12e-3, 6e-3, 4e-3
L1, L2, L3 = 47.0e-3, 28.8e-3, 21.0e-3
C = 0.45


def _gravity_by_hand(dip_deg, pip_deg, mcp_deg):
    """Weights pull along −y (palm down). A weight m g at horizontal lever x distal of a
    joint flexes it by m g x. Each centre of mass written out explicitly."""
    a1 = mcp_deg * DEG
    a2 = (mcp_deg + pip_deg) * DEG
    a3 = (mcp_deg + pip_deg + dip_deg) * DEG
    # Centres of mass (x, y) with the MCP at the origin.
    com1 = (C * L1 * math.cos(a1), -C * L1 * math.sin(a1))
    com2 = (L1 * math.cos(a1) + C * L2 * math.cos(a2), -L1 * math.sin(a1) - C * L2 * math.sin(a2))
    com3 = (
        L1 * math.cos(a1) + L2 * math.cos(a2) + C * L3 * math.cos(a3),
        -L1 * math.sin(a1) - L2 * math.sin(a2) - C * L3 * math.sin(a3),
    )
    pip_x = L1 * math.cos(a1)
    dip_x = L1 * math.cos(a1) + L2 * math.cos(a2)
    # Horizontal lever arms about each joint (the y coordinates do not matter for a
    # vertical force; they are written out above for completeness).
    m_dip = M3 * G * (com3[0] - dip_x)  # = M3 g C L3 cos a3
    m_pip = M2 * G * (com2[0] - pip_x) + M3 * G * (com3[0] - pip_x)
    m_mcp = M1 * G * com1[0] + M2 * G * com2[0] + M3 * G * com3[0]
    # Same numbers from the explicit cosines:
    assert math.isclose(m_dip, M3 * G * C * L3 * math.cos(a3), abs_tol=1e-15)
    assert math.isclose(m_pip, G * (M2 * C * L2 * math.cos(a2) + M3 * (L2 * math.cos(a2) + C * L3 * math.cos(a3))),
                        abs_tol=1e-15)
    return np.array([m_dip, m_pip, m_mcp])


@pytest.mark.parametrize("angles", [(20.0, 35.0, 50.0), (0.0, 0.0, 0.0), (-10.0, 100.0, -25.0), (80.0, 5.0, 60.0)])
def test_gravity_moments_by_hand(angles):
    dip, pip, mcp = angles
    expected = _gravity_by_hand(dip, pip, mcp)
    got = gravity_moments(np.array([dip, pip, mcp]) * DEG)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-16)


def test_gravity_extended_finger_literal():
    # Worked by hand: MCP lever = 12·21.15 + 6·(47 + 12.96) + 4·(75.8 + 9.45) = 954.56 g·mm
    # → 954.56e-6 kg·m × 9.80665 = 9.3610 N·mm; PIP: 6·12.96 + 4·(28.8 + 9.45) = 230.76 g·mm
    # → 2.2630 N·mm; DIP: 4·9.45 = 37.8 g·mm → 0.37069 N·mm.
    np.testing.assert_allclose(gravity_moments(np.zeros(3)) * 1e3,
                               [37.8e-3 * G, 230.76e-3 * G, 954.56e-3 * G], rtol=1e-12)


# docs/model.md §4.3, last column: all joints at one angle; N·mm to two decimals, g = 9.81.
# Rows DIP, PIP, MCP.
GRAVITY_TABLE = {
    0.0: (0.37, 2.26, 9.36),
    30.0: (0.00, 0.95, 7.10),
    45.0: (-0.26, -0.26, 4.76),
    60.0: (-0.37, -1.32, 2.23),
    90.0: (0.00, -1.89, -1.89),
    118.8: (0.37, -0.64, -4.06),
}


@pytest.mark.parametrize("angle", sorted(GRAVITY_TABLE))
def test_gravity_moments_match_params_table(angle):
    # The table was evidently computed with g = 9.81: at 30° the MCP entry 7.10 is
    # 7.0957 N·mm with g = 9.81 but 7.0932 (→ 7.09) with standard gravity 9.80665. So
    # compare at the table's g to its 0.005 N·mm rounding, and at the default g allow the
    # extra 0.035 % of |M| that the g difference makes.
    expected = np.array(GRAVITY_TABLE[angle])
    got_981 = gravity_moments(posture(angle), DEFAULT.with_overrides({"gravity": 9.81})) * 1e3
    assert np.all(np.abs(got_981 - expected) <= 0.005 + 1e-9), got_981
    got = gravity_moments(posture(angle)) * 1e3
    assert np.all(np.abs(got - expected) <= 0.005 + (9.81 - G) / G * np.abs(expected) + 1e-9), got


def test_gravity_scales_with_overridden_mass_and_gravity():
    p = DEFAULT.with_overrides({"segment_mass": {"P3": 8e-3}, "gravity": 2 * G})
    # Only P3 doubled, g doubled: DIP moment ×4.
    th = posture(20.0)
    assert gravity_moments(th, p)[0] == pytest.approx(4 * gravity_moments(th)[0], rel=1e-12)


# ------------------------------------------------------------------ fingertip force


def _fingertip_by_virtual_work(theta, force):
    """Q = J^T f, J = ∂tip/∂θ by central differences of the hand-written tip position;
    f converted from the distal-phalanx frame (x along P3 distal, y dorsal normal)."""
    a3 = theta[0] + theta[1] + theta[2]
    along = np.array([math.cos(a3), -math.sin(a3)])
    dorsal = np.array([math.sin(a3), math.cos(a3)])  # along rotated +90°
    f = force[0] * along + force[1] * dorsal
    h = 1e-6
    J = np.empty((2, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        J[:, j] = (_tip_position(theta + e) - _tip_position(theta - e)) / (2 * h)
    return J.T @ f


@settings(deadline=None, max_examples=60)
@given(
    st.lists(st.floats(-0.5, 2.2), min_size=3, max_size=3),
    st.lists(st.floats(-20.0, 20.0), min_size=2, max_size=2),
)
def test_fingertip_moments_by_virtual_work(theta, force):
    theta = np.array(theta)
    force = np.array(force)
    got = fingertip_moments(theta, force)
    expected = _fingertip_by_virtual_work(theta, force)
    # FD truncation ~ h² |tip'''| ≈ 1e-12 m per rad; with |f| ≤ 30 N: ≲ 1e-10 N·m.
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)


def test_fingertip_moments_by_hand_extended():
    # Extended finger, 1 N dorsal push on the pad: extends every joint by its lever.
    got = fingertip_moments(np.zeros(3), np.array([0.0, 1.0]))
    np.testing.assert_allclose(got, [-21.0e-3, -(28.8e-3 + 21.0e-3), -96.8e-3], rtol=1e-12)
    # An axial force along P3 makes no moment at the DIP, at any posture.
    th = np.array([0.4, 0.9, 0.3])
    assert abs(fingertip_moments(th, np.array([5.0, 0.0]))[0]) <= 1e-15


def test_fingertip_moments_broadcast():
    rng = np.random.default_rng(3)
    th = rng.uniform(0, 1.5, size=(7, 3))
    f = rng.normal(size=(7, 2))
    batch = fingertip_moments(th, f)
    for i in range(7):
        np.testing.assert_allclose(batch[i], fingertip_moments(th[i], f[i]), rtol=0, atol=1e-15)


# ------------------------------------------------------------------ overrides


def test_override_per_muscle_changes_only_that_entry():
    p = DEFAULT.with_overrides({"fmax": {"LU": 12.0}, "ia": {"EDC": 1.0}})
    expected_fmax = np.array(DEFAULT.fmax)
    expected_fmax[MUSCLES.index("LU")] = 12.0
    np.testing.assert_array_equal(p.fmax, expected_fmax)
    expected_ia = np.array(DEFAULT.ia)
    expected_ia[MUSCLES.index("EDC")] = 1.0
    np.testing.assert_array_equal(p.ia, expected_ia)
    np.testing.assert_array_equal(p.l0, DEFAULT.l0)
    # DEFAULT is untouched.
    assert DEFAULT.fmax[MUSCLES.index("LU")] == 9.0


def test_override_segment_and_scalar():
    p = DEFAULT.with_overrides({"segment_length": {"P2": 30e-3}, "strain_max": 0.4})
    assert p.segment_length[SEGMENTS.index("P2")] == 30e-3
    assert p.segment_length[0] == DEFAULT.segment_length[0]
    assert p.strain_max == 0.4
    assert DEFAULT.strain_max == 0.5
    np.testing.assert_allclose(joint_positions(np.zeros(3), p)[3], [(47 + 30 + 21) * 1e-3, 0.0], atol=1e-15)


def test_override_moment_arm_constant_and_bowstring():
    p = DEFAULT.with_overrides({"moment_arms": {"RI/MCP": 3.0e-3, "FDP/DIP": {"h": 4.0e-3, "d": 1.0e-3}}})
    th = np.array([60.0, 0.0, 45.0]) * DEG
    r = moment_arms(th, p)
    r0 = moment_arms(th)
    assert r[IDX["RI/MCP"]] == pytest.approx(3.0e-3, abs=1e-15)  # constant at any angle
    assert r[IDX["FDP/DIP"]] == pytest.approx(4.0e-3 * math.cos(30 * DEG) + 1.0e-3 * math.sin(30 * DEG), rel=1e-14)
    others = [k for k in range(13) if MOMENT_ARMS[k] not in ("RI/MCP", "FDP/DIP")]
    np.testing.assert_array_equal(r[others], r0[others])


@pytest.mark.parametrize(
    "overrides",
    [
        {"fmax": {"XYZ": 1.0}},
        {"segment_mass": {"P4": 1e-3}},
        {"no_such_parameter": 1.0},
        {"moment_arms": {"FDP/XYZ": 1e-3}},
        {"moment_arms": {"FDP/DIP": {"h": 4e-3, "radius": 1e-3}}},
    ],
)
def test_override_rejects_unknown_names(overrides):
    with pytest.raises(KeyError):
        DEFAULT.with_overrides(overrides)


@pytest.mark.parametrize(
    "overrides",
    [
        {"fmax": {"FDP": -1.0}},
        {"fmax": {"FDP": "big"}},
        {"fmax": 100.0},
        {"ia": {"LU": 1.5}},
        {"strain_max": True},
        {"moment_arms": {"TE/DIP": 4.0}},  # mm given where m are expected
    ],
)
def test_override_rejects_bad_values(overrides):
    with pytest.raises(ValueError):
        DEFAULT.with_overrides(overrides)


def test_parameters_are_read_only():
    with pytest.raises(ValueError):
        DEFAULT.fmax[0] = 1.0
    assert isinstance(DEFAULT, Parameters)


# ------------------------------------------------------------------ property-based


@settings(deadline=None, max_examples=50)
@given(
    st.lists(st.floats(0.0, 2.1), min_size=3, max_size=3),
    st.floats(1e-3, 20e-3),
    st.floats(0.0, 20e-3),
)
def test_bowstring_override_matches_tendon_length_derivative(theta, h, d):
    # a law accepted over the PIP's usual range (-10°…110°): at least 0.1 mm at -10°
    assume(h * math.cos(math.radians(5)) - d * math.sin(math.radians(5)) >= 1.001e-4)
    p = DEFAULT.with_overrides({"moment_arms": {"FDS/PIP": {"h": h, "d": d}}})
    th = np.array(theta)
    step = 1e-6
    dL = (_tendon_length_closed(th[1] + step, h, d) - _tendon_length_closed(th[1] - step, h, d)) / (2 * step)
    assert moment_arms(th, p)[IDX["FDS/PIP"]] == pytest.approx(-dL, abs=1e-11)


@settings(deadline=None, max_examples=50)
@given(
    st.lists(st.floats(-0.5, 2.5), min_size=3, max_size=3),
    st.lists(st.floats(1e-3, 30e-3), min_size=3, max_size=3),
    st.lists(st.floats(10e-3, 60e-3), min_size=3, max_size=3),
    st.floats(0.1, 0.9),
)
def test_gravity_by_virtual_work_random(theta, masses, lengths, com):
    """Gravity moment = −∂V/∂θ with V = Σ m g y_com (a second method, by finite
    differences of the potential energy), for random postures and parameters."""
    p = DEFAULT.with_overrides({
        "segment_mass": dict(zip(SEGMENTS, masses, strict=True)),
        "segment_length": dict(zip(SEGMENTS, lengths, strict=True)),
        "com_fraction": dict(zip(SEGMENTS, [com] * 3, strict=True)),
    })
    th = np.array(theta)

    def potential(t):
        dip, pip, mcp = t
        a = (mcp, mcp + pip, mcp + pip + dip)
        y, V = 0.0, 0.0
        for s in range(3):
            V += masses[s] * G * (y - com * lengths[s] * math.sin(a[s]))
            y -= lengths[s] * math.sin(a[s])
        return V

    h = 1e-6
    expected = np.empty(3)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        expected[j] = -(potential(th + e) - potential(th - e)) / (2 * h)
    np.testing.assert_allclose(gravity_moments(th, p), expected, rtol=0, atol=1e-11)


# ------------------------------------------------------------------ the bowstring law's peak

# θ* = 2 atan(d/h) by hand from the defaults of docs/model.md §4 (h, d in mm), in degrees,
# as rounded in the docs: FDS/MCP 75.6°, FDP/MCP 81.4°, FDP/DIP 86.1°, LU 110.6°, FDP/PIP 115.8°.
PEAKS_DEG = {"FDS/MCP": (12.0, 9.3, 75.6), "FDP/MCP": (10.0, 8.6, 81.4), "FDP/DIP": (4.6, 4.3, 86.1),
             "LU/MCP": (9.9, 14.3, 110.6), "FDP/PIP": (6.4, 10.2, 115.8), "FDS/PIP": (5.1, 10.3, 127.3),
             "RI/MCP": (8.2, 14.3, 120.3), "UI/MCP": (3.7, 12.7, 147.5)}


def test_bowstring_peaks_are_two_atan_d_over_h():
    from relaxfinger.model.geometry import bowstring_peak

    for name, (h, d, deg) in PEAKS_DEG.items():
        peak = bowstring_peak(DEFAULT.moment_arms[name])
        assert peak is not None
        assert math.degrees(peak) == pytest.approx(deg, abs=0.05), name
        assert peak == pytest.approx(2 * math.atan(d / h), rel=1e-12), name
        # a second method: the largest r on a fine grid of the law, r* = √(h² + d²)
        grid = np.linspace(0.0, math.pi, 200001)
        theta = np.zeros((grid.size, 3))
        theta[:, MOMENT_ARM_JOINT[IDX[name]]] = grid
        r = moment_arms(theta)[:, IDX[name]]
        assert grid[np.argmax(r)] == pytest.approx(peak, abs=2e-5), name
        assert r.max() == pytest.approx(math.hypot(h, d) * 1e-3, rel=1e-9), name
    for name in ("TE/DIP", "ES/PIP", "RB/PIP", "UB/PIP", "EDC/MCP"):
        assert bowstring_peak(DEFAULT.moment_arms[name]) is None


def test_past_bowstring_peak_just_below_and_above():
    from relaxfinger.model.geometry import past_bowstring_peak

    fds = 2 * math.atan(9.3 / 12.0)  # FDS/MCP, the first MCP arm to peak
    below = past_bowstring_peak([0.0, 0.0, fds - 1e-6])
    above = past_bowstring_peak([0.0, 0.0, fds + 1e-6])
    assert not below.any()
    assert [MOMENT_ARMS[k] for k in np.flatnonzero(above)] == ["FDS/MCP"]
    # Table 2's 118.8° at every joint is past five peaks (all below 118.8° in PEAKS_DEG)
    t2 = past_bowstring_peak(np.full(3, 2.0735))
    assert sorted(MOMENT_ARMS[k] for k in np.flatnonzero(t2)) == sorted(
        n for n, (_, _, deg) in PEAKS_DEG.items() if deg < 118.8)
