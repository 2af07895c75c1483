"""Postures and checks shared by the tests of the direct-NLP methods (slsqp, ipopt)."""

from __future__ import annotations

import numpy as np

from relaxfinger.model.extensor import muscle_moments
from relaxfinger.model.geometry import moment_arms
from relaxfinger.model.muscle import muscle_cost
from relaxfinger.model.params import DEFAULT

THETA_MAX = np.radians([70.0, 100.0, 80.0])


def closing_opening(n: int) -> np.ndarray:
    k = np.arange(n)
    return THETA_MAX * np.sin(np.pi * k / (n - 1))[:, None] ** 2


def random_loads(n: int, seed: int):
    """Random postures in the usual range with feasible submaximal loads
    M_ext = −M(θ, β) F, F = 0.05–0.3 Fmax."""
    rng = np.random.default_rng(seed)
    theta = np.radians(rng.uniform([0, 0, 0], [90, 110, 90], size=(n, 3)))
    beta = rng.uniform(0, DEFAULT.beta_max, size=(n, 4))
    force = rng.uniform(0.05, 0.3, size=(n, 6)) * DEFAULT.fmax
    return theta, -muscle_moments(force, beta, moment_arms(theta))


def cost_of(raw) -> np.ndarray:
    return muscle_cost(raw.force, raw.activation, raw.strain)


def balance(raw, theta, mext) -> np.ndarray:
    """Largest |M(θ, β) F + M_ext| per posture (N·m), from the moment arms and band
    tensions, independently of the solver."""
    return np.abs(muscle_moments(raw.force, raw.beta, moment_arms(theta)) + mext).max(axis=1)


def check_raw_fields(s, n: int) -> None:
    """What every direct-NLP RawSolution of n postures must hold: shapes, F from the Hill
    relation of its own (a, ε), no KKT certificate and no trace, per-posture times within
    the total, bounds (forces non-negative to the feasibility tolerance), and on a
    trajectory the first posture from the neutral start, the others warm."""
    from relaxfinger.model.muscle import hill_force

    assert s.force.shape == s.activation.shape == s.strain.shape == (n, 6)
    assert s.beta.shape == (n, 4) and s.iterations.shape == (n,)
    np.testing.assert_array_equal(s.force, hill_force(s.activation, s.strain, DEFAULT))
    assert not s.kkt_point.any() and s.kkt_point.shape == (n,)
    assert s.trace is None
    assert s.posture_time_s.shape == (n,) and np.all(s.posture_time_s > 0)
    assert s.time_s >= s.posture_time_s.sum()
    assert np.all((s.activation >= 0) & (s.activation <= 1))
    assert np.all(np.abs(s.strain) <= DEFAULT.strain_max)
    assert np.all((s.beta >= 0) & (s.beta <= DEFAULT.beta_max))
    assert np.all(s.force >= -1e-9 * DEFAULT.fmax)
    assert s.multistart[0][0]["start"] == "neutral"
    assert all(runs[0]["start"] == "warm" for runs in s.multistart[1:])
