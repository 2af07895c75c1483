"""Moment arms and planar finger kinematics (docs/model.md §4).

Angles are in rad, [DIP, PIP, MCP] along the last axis, 0 = full extension and
positive = flexion. Lengths in m, forces in N, moments in N·m, positive = flexing.
All functions broadcast over leading posture axes.
"""

from __future__ import annotations

import numpy as np

from .params import DEFAULT, MOMENT_ARM_JOINT, MOMENT_ARMS, MomentArm, Parameters


def moment_arms(theta, params: Parameters = DEFAULT) -> np.ndarray:
    """The 13 moment arms (m) at posture(s) ``theta`` (rad, shape (..., 3)).

    Returns shape (..., 13) in :data:`~relaxfinger.model.params.MOMENT_ARMS` order.
    Bowstring arms follow r(θ) = h cos(θ/2) + d sin(θ/2) of the angle of the joint they
    cross; constant arms are h.
    """
    theta = np.asarray(theta, dtype=float)
    if theta.shape[-1:] != (3,):
        raise ValueError("theta must have shape (..., 3): [DIP, PIP, MCP] in rad")
    out = np.empty(theta.shape[:-1] + (len(MOMENT_ARMS),))
    for k, name in enumerate(MOMENT_ARMS):
        out[..., k] = params.moment_arms[name].at(theta[..., MOMENT_ARM_JOINT[k]])
    return out


def posture_arms(theta, params: Parameters = DEFAULT, arms=None) -> np.ndarray:
    """The 13 moment arms (m) the postures ``theta`` (rad, (..., 3)) are solved with:
    ``arms`` where given (a problem's tabulated geometry, shape (..., 13) — MyoHand's, a
    table's, OpenSim's), else the law of :func:`moment_arms`. A problem takes its arms
    through here once, when it is made (``Problem.moment_arms_m``), and every stage then
    reads them from it, so that a geometry given as data is used everywhere the law would
    be; the independent checks take a caller's ``arms`` through here too."""
    if arms is None:
        return moment_arms(theta, params)
    arms = np.asarray(arms, dtype=float)
    theta = np.asarray(theta, dtype=float)
    if arms.shape != theta.shape[:-1] + (len(MOMENT_ARMS),):
        raise ValueError(f"arms must have shape {theta.shape[:-1] + (len(MOMENT_ARMS),)} for theta of shape "
                         f"{theta.shape}, got {arms.shape}")
    return arms


def bowstring_peak(arm: MomentArm) -> float | None:
    """The joint angle (rad) where a bowstring arm r(θ) = h cos(θ/2) + d sin(θ/2) is
    largest, θ* = 2 atan(d/h) (where dr/dθ = 0; r(θ*) = √(h² + d²)); None for a constant
    arm. Past θ* the law's r falls with flexion, a property of the straight-line
    geometry beyond the range over which it was fitted to An et al.'s (1979) tendon
    paths: there it is an extrapolation (docs/model.md §4)."""
    return arm.peak


def past_bowstring_peak(theta, params: Parameters = DEFAULT) -> np.ndarray:
    """Whether each of the 13 moment arms is past the peak of its bowstring law at
    posture(s) ``theta`` (rad, shape (..., 3)): shape (..., 13), False for constant arms."""
    theta = np.asarray(theta, dtype=float)
    out = np.zeros(theta.shape[:-1] + (len(MOMENT_ARMS),), dtype=bool)
    for k, name in enumerate(MOMENT_ARMS):
        peak = bowstring_peak(params.moment_arms[name])
        if peak is not None:
            out[..., k] = theta[..., MOMENT_ARM_JOINT[k]] > peak + 1e-12
    return out


def segment_angles(theta) -> np.ndarray:
    """Absolute angles (rad) of P1, P2, P3 below the metacarpal axis, shape (..., 3).

    P1 turns by the MCP angle, P2 by MCP + PIP, P3 by MCP + PIP + DIP."""
    theta = np.asarray(theta, dtype=float)
    return np.stack([theta[..., 2], theta[..., 2] + theta[..., 1], theta[..., 2] + theta[..., 1] + theta[..., 0]],
                    axis=-1)


def joint_positions(theta, params: Parameters = DEFAULT) -> np.ndarray:
    """Positions (m) of MCP, PIP, DIP and the fingertip, shape (..., 4, 2).

    The frame has its origin at the MCP, x along the metacarpal (distal), y dorsal; with
    the palm down, y points up and flexion turns the phalanges downwards."""
    phi = segment_angles(theta)
    L = params.segment_length
    steps = np.stack([L * np.cos(phi), -L * np.sin(phi)], axis=-1)  # (..., 3, 2)
    zero = np.zeros(steps.shape[:-2] + (1, 2))
    return np.concatenate([zero, np.cumsum(steps, axis=-2)], axis=-2)


def _flexing_moment(lever, force) -> np.ndarray:
    # Flexion turns the finger clockwise in the (x distal, y dorsal) frame, so the
    # flexing moment of a force is minus its z-moment.
    return -(lever[..., 0] * force[..., 1] - lever[..., 1] * force[..., 0])


def gravity_moments(theta, params: Parameters = DEFAULT) -> np.ndarray:
    """External moments (N·m, flexing positive) of the phalanges' weights, palm down and
    metacarpal horizontal, at the DIP, PIP and MCP: shape (..., 3)."""
    theta = np.asarray(theta, dtype=float)
    pos = joint_positions(theta, params)  # MCP, PIP, DIP, tip
    com = pos[..., :3, :] + params.com_fraction[:, None] * (pos[..., 1:, :] - pos[..., :3, :])
    weight = np.zeros(com.shape)
    weight[..., 1] = -params.segment_mass * params.gravity
    out = np.zeros(theta.shape[:-1] + (3,))
    # Joint j (0 = DIP at pos[2], 1 = PIP at pos[1], 2 = MCP at pos[0]) carries the
    # weights of the phalanges distal to it.
    for j, (joint_point, first_segment) in enumerate([(2, 2), (1, 1), (0, 0)]):
        for s in range(first_segment, 3):
            out[..., j] += _flexing_moment(com[..., s, :] - pos[..., joint_point, :], weight[..., s, :])
    return out


def fingertip_moments(theta, force, params: Parameters = DEFAULT) -> np.ndarray:
    """External moments (N·m, flexing positive) at DIP, PIP, MCP of a force applied at the
    fingertip. ``force = [fx, fy]`` in N, in the distal-phalanx frame: fx along P3
    (distal), fy perpendicular to it, dorsal. Shape (..., 3)."""
    theta = np.asarray(theta, dtype=float)
    force = np.asarray(force, dtype=float)
    phi3 = segment_angles(theta)[..., 2]
    ex = np.stack([np.cos(phi3), -np.sin(phi3)], axis=-1)
    ey = np.stack([np.sin(phi3), np.cos(phi3)], axis=-1)
    f_world = force[..., 0:1] * ex + force[..., 1:2] * ey
    pos = joint_positions(theta, params)
    tip = pos[..., 3, :]
    return np.stack([_flexing_moment(tip - pos[..., p, :], f_world) for p in (2, 1, 0)], axis=-1)
