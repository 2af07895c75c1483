"""Parameter-uncertainty sweeps: Monte Carlo over the model's parameters.

Distributions: each varied quantity is multiplied by an independent log-normal factor
with median 1, exp(σ z) with z standard normal and σ = ln(1 + s) for a spread s (so
"20%" puts two thirds of the factors within ×1/1.2 … ×1.2), one factor per muscle, per
moment arm (its depth h and pulley distance d together) or per segment. Sample i draws
from ``numpy.random.default_rng([seed, i])``: a sample's parameters depend on the seed and
its index only, not on how many samples there are or on where it runs.
"""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType

import numpy as np

from .params import MOMENT_ARMS, MUSCLES, SEGMENTS, Parameters

#: The quantities a sweep can vary, and what one factor applies to.
VARIABLE = MappingProxyType({
    "fmax": MUSCLES, "l0": MUSCLES, "moment_arms": tuple(MOMENT_ARMS),
    "segment_length": SEGMENTS, "segment_mass": SEGMENTS,
})


def parse_vary(text: str) -> dict[str, float]:
    """``"fmax=20%,moment_arms=15%"`` → {"fmax": 0.2, "moment_arms": 0.15}; a spread is a
    percentage or a fraction ("0.2"). Raises ValueError saying what is wrong."""
    out: dict[str, float] = {}
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        if "=" not in part:
            raise ValueError(f"--vary: expected name=spread, got {part!r}")
        name, spread = (s.strip() for s in part.split("=", 1))
        if name not in VARIABLE:
            raise ValueError(f"--vary: unknown parameter {name!r}; valid: {', '.join(VARIABLE)}")
        try:
            value = float(spread[:-1]) / 100.0 if spread.endswith("%") else float(spread)
        except ValueError:
            raise ValueError(f"--vary: the spread of {name} must be a number or a percentage, got {spread!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"--vary: the spread of {name} must be positive, got {spread!r}")
        out[name] = value
    if not out:
        raise ValueError("--vary: name at least one parameter, e.g. fmax=20%")
    return out


def sample_factors(vary: dict[str, float], seed: int, index: int) -> dict[str, np.ndarray]:
    """The multiplicative factors of sample ``index``: {quantity: array, one per name}."""
    rng = np.random.default_rng([int(seed), int(index)])
    return {name: np.exp(math.log1p(spread) * rng.standard_normal(len(VARIABLE[name])))
            for name, spread in sorted(vary.items())}


def sample_parameters(base: Parameters, factors: dict[str, np.ndarray]) -> Parameters:
    """``base`` with every varied quantity multiplied by its factors."""
    changes = {}
    for name, f in factors.items():
        if name == "moment_arms":
            arms = dict(base.moment_arms)
            for i, k in enumerate(MOMENT_ARMS):
                a = arms[k]
                arms[k] = dataclasses.replace(a, h=a.h * f[i], d=a.d * f[i])
            changes[name] = MappingProxyType(arms)
        else:
            arr = np.array(getattr(base, name), dtype=float) * f
            arr.setflags(write=False)
            changes[name] = arr
    return dataclasses.replace(base, **changes)


def solve_sample(problem, vary: dict[str, float], seed: int, index: int) -> dict:
    """Solve every posture of ``problem`` with sample ``index``'s parameters (the
    alternating method and its certificate). Returns plain arrays: the sample's factors,
    forces (N), activations, neural activations (n, 6), costs, gaps and statuses (n,)."""
    from .problem import problem_from_arrays
    from .solve import solve

    from .solvers import alternating

    # Each sample from a clean state, so that its result does not depend on which
    # worker ran what before it.
    alternating.forget_stacks()
    factors = sample_factors(vary, seed, index)
    params = sample_parameters(problem.params, factors)
    sampled = problem_from_arrays(problem.name, problem.theta, problem.mext, params)
    res = solve(sampled)
    doc = res.to_json()
    return {"index": int(index), "factors": {k: v.tolist() for k, v in factors.items()},
            "force_N": res.array("force_N").tolist(), "activation": res.array("activation").tolist(),
            "neural_activation": res.array("neural_activation").tolist(),
            "cost": [p.cost for p in res.postures],
            "gap": [p["gap"] for p in doc["postures"]],
            "status": [p.status for p in res.postures]}


def run_sweep(problem, vary: dict[str, float], samples: int, seed: int, client=None) -> list[dict]:
    """Every sample of the sweep, in index order. With a ``dask.distributed`` client the
    samples run as tasks on its workers (a task whose worker dies is run again
    elsewhere, so no sample is lost); without one, here, one after the other."""
    if samples < 1:
        raise ValueError(f"--samples must be at least 1, got {samples}")
    if client is None:
        return [solve_sample(problem, vary, seed, i) for i in range(samples)]
    futures = client.map(solve_sample, [problem] * samples, [vary] * samples, [seed] * samples, range(samples),
                         pure=False, retries=3)
    return sorted(client.gather(futures), key=lambda r: r["index"])
