"""Postures and checks shared by the tests of the direct-NLP methods (slsqp, ipopt)."""

from __future__ import annotations

import numpy as np

from relaxfinger.extensor import muscle_moments
from relaxfinger.geometry import moment_arms
from relaxfinger.muscle import muscle_cost
from relaxfinger.params import DEFAULT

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
