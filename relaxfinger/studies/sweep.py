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
import warnings
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Iterator

import numpy as np

from ..model.params import MOMENT_ARMS, MUSCLES, SEGMENTS, Parameters, nearest
from ..results import STATUSES

#: The quantities a sweep can vary, and what one factor applies to.
VARIABLE = MappingProxyType({
    "fmax": MUSCLES, "l0": MUSCLES, "moment_arms": tuple(MOMENT_ARMS),
    "segment_length": SEGMENTS, "segment_mass": SEGMENTS,
})


#: What ``relaxfinger sweep`` varies when not told: the 10–30 % uncertainty of PCSA-based
#: Fmax, moment arms and fibre lengths in the literature (docs/sweep.md).
DEFAULT_VARY = "fmax=20%,moment_arms=15%,l0=10%"

#: The per-muscle outputs of a sweep, with their units.
QUANTITIES = MappingProxyType({"force_N": "N", "activation": "", "neural_activation": ""})

#: The largest spread --vary takes (1000 %: factors mostly within ×1/11 … ×11).
MAX_SPREAD = 10.0

#: The percentiles of the bands.
PERCENTILES = (5, 25, 50, 75, 95)


def parse_vary(text: str) -> dict[str, float]:
    """``"fmax=20%,moment_arms=15%"`` → {"fmax": 0.2, "moment_arms": 0.15}; a spread is a
    percentage or a fraction ("0.2"). Raises ValueError saying what is wrong."""
    out: dict[str, float] = {}
    given: dict[str, str] = {}
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        if "=" not in part:
            raise ValueError(f"--vary: expected name=spread, got {part!r}")
        name, spread = (s.strip() for s in part.split("=", 1))
        if name not in VARIABLE:
            raise ValueError(f"--vary: unknown parameter {name!r}; valid: {', '.join(VARIABLE)}"
                             + nearest(name, tuple(VARIABLE)))
        try:
            value = float(spread[:-1]) / 100.0 if spread.endswith("%") else float(spread)
        except ValueError:
            raise ValueError(f"--vary: the spread of {name} must be a number or a percentage, got {spread!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"--vary: the spread of {name} must be positive, got {spread!r}")
        if value > MAX_SPREAD:  # beyond, exp(σ z) leaves the range of floating point
            raise ValueError(f"--vary: the spread of {name} must be at most {100 * MAX_SPREAD:g}%, got {spread!r}")
        if name in given:  # one spread would silently win over the other
            raise ValueError(f"--vary: {name} is given twice ({given[name]} and {part}); give each parameter once")
        out[name], given[name] = value, part
    if not out:
        raise ValueError("--vary: name at least one parameter, e.g. fmax=20%")
    return out


def sample_factors(vary: dict[str, float], seed: int, index: int) -> dict[str, np.ndarray]:
    """The multiplicative factors of sample ``index``: {quantity: array, one per name}."""
    rng = np.random.default_rng([int(seed), int(index)])
    return {name: np.exp(math.log1p(spread) * rng.standard_normal(len(VARIABLE[name])))
            for name, spread in sorted(vary.items())}


#: The quantities that act only through the load's weight and lever arms.
LOAD_ONLY = ("segment_length", "segment_mass")


def check_vary(vary: dict[str, float], problem) -> None:
    """Raise ValueError for a quantity that cannot change ``problem``'s answer: the
    segments' lengths and masses with a load given as moments."""
    idle = [name for name in LOAD_ONLY if name in vary and problem.load_kind == "moments"]
    if idle:
        raise ValueError(f"--vary {', '.join(idle)}: the load of {problem.name} is given as joint moments, which "
                         "the segments' lengths and masses do not change "
                         "(they act through gravity and fingertip loads)")


def parameter_names(vary: dict[str, float]) -> list[str]:
    """The names of the factors of a sample, in the order of its factor vector:
    ``fmax.FDP`` … ``moment_arms.FDP/DIP`` …, quantities in alphabetical order."""
    return [f"{name}.{item}" for name in sorted(vary) for item in VARIABLE[name]]


def sample_parameters(base: Parameters, factors: dict[str, np.ndarray]) -> Parameters:
    """``base`` with every varied quantity multiplied by its factors."""
    changes: dict[str, Any] = {}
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
    return base.replace(**changes)


def solve_sample(problem, vary: dict[str, float], seed: int, index: int, workspace=None) -> dict:
    """Solve every posture of ``problem`` with sample ``index``'s parameters (the
    alternating method and its certificate, with the options of the problem's ``[solver]``
    table but its method), in ``workspace`` (a
    :class:`~relaxfinger.methods.workspace.Workspace`; a new one if None). Returns the
    sample's index, its factors (in :func:`parameter_names` order), forces (N),
    activations, neural activations (n × 6), costs, proven gaps (NaN without a bound) and
    statuses (n)."""
    from ..pipeline import solve, solver_options_from

    # (A sample's result does not depend on the workspace, nor on what was solved in it
    # before: the alternation's stacks follow from the postures and its QP solvers start afresh.)
    factors = sample_factors(vary, seed, index)
    sample = problem.with_params(sample_parameters(problem.params, factors))
    if problem.arms is not None and "moment_arms" in factors:
        # A tabulated geometry's moment arms are scaled as the law's h and d would be.
        sample = sample.with_arms(problem.arms * factors["moment_arms"])
    res = solve(sample, "alternating", solver_options_from(problem, {}), workspace=workspace)
    # float64 arrays: 8 bytes a number on the wire and in the client's memory.
    out = {"index": int(index), "factors": np.concatenate([factors[k] for k in sorted(factors)])}
    out.update({q: res.array(q) for q in QUANTITIES})
    out.update(cost=np.array([p.cost for p in res.postures], dtype=float),
               gap=np.array([np.nan if p.gap is None else p.gap for p in res.postures], dtype=float),
               status=[p.status for p in res.postures])
    return out


def iter_sweep(problem, vary: dict[str, float], samples: int, seed: int, client=None) -> Iterator[dict]:
    """The samples of the sweep as they finish. With a ``dask.distributed`` client they
    run as tasks on its workers (a task whose worker dies is run again elsewhere, so no
    sample is lost); without one, here, one after the other. Every worker (and this
    process) solves its samples in one workspace: the stacks are built once, not per
    sample."""
    if samples < 1:
        raise ValueError(f"--samples must be at least 1, got {samples}")
    if client is None:
        from ..methods.workspace import Workspace

        workspace = Workspace()
        for i in range(samples):
            yield solve_sample(problem, vary, seed, i, workspace)
        return
    from distributed import as_completed

    from ..certificate.certify import derive_once

    # Each task unpickles its own copy of the problem: what its parameters derive from
    # the Hill constants is computed here once and travels with every copy.
    derive_once(problem.params)

    from .sweep_worker import register, solve_sample_on_worker

    register(client)
    # The problem (tens of kB) travels inside each task rather than scattered once:
    # scattered data dies with the last worker holding it, a task's arguments do not.
    futures = client.map(solve_sample_on_worker, [problem] * samples, [vary] * samples, [seed] * samples,
                         range(samples), pure=False, retries=3)
    as_completed_futures = as_completed(futures)
    del futures  # as_completed holds them until they finish
    for future in as_completed_futures:
        record = future.result()
        future.release()  # the cluster need not keep a sample the client has
        yield record


def worker_version() -> str:
    """The relaxfinger version where this runs (on a Dask worker: the worker's)."""
    from .. import __version__

    return __version__


def check_workers(client) -> int:
    """Raise RuntimeError unless every worker of ``client`` runs this relaxfinger version
    (another version may give other numbers; a worker without relaxfinger cannot run a
    sample). Returns the number of workers."""
    from .. import __version__

    try:
        versions = client.run(worker_version)
    except Exception as exc:  # e.g. ModuleNotFoundError on a worker without relaxfinger
        raise RuntimeError(f"its workers cannot run relaxfinger ({type(exc).__name__}: {exc}); install "
                           f"relaxfinger {__version__} where they run") from None
    other = {w: v for w, v in versions.items() if v != __version__}
    if other:
        shown = ", ".join(f"{w}: {v}" for w, v in sorted(other.items())[:3])
        raise RuntimeError(f"{len(other)} of its {len(versions)} workers run another relaxfinger version "
                           f"({shown}; this is {__version__}): install the same version everywhere")
    return len(versions)


def local_cluster(workers: int, **kwargs):
    """A ``dask.distributed.LocalCluster`` of ``workers`` single-threaded worker processes
    for a sweep (no dashboard, quiet); ``kwargs`` go to LocalCluster.

    Dask starts its workers with MALLOC_TRIM_THRESHOLD_=65536; a fixed threshold turns off
    glibc's adaptive one, and a sweep's solves (many mid-sized arrays) then run about 1.6×
    slower (benchmarks/bench_sweep.py). The cluster's workers keep Dask's other settings
    (one BLAS thread each). Each worker runs :func:`dask_setup` as it starts."""
    import logging

    import dask
    import distributed

    env = {k: v for k, v in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items()
           if k != "MALLOC_TRIM_THRESHOLD_"}
    options = dict(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                   silence_logs=logging.CRITICAL, preload=[__name__])
    options.update(kwargs)
    with dask.config.set({"distributed.nanny.pre-spawn-environ": env}), warnings.catch_warnings():
        # The scheduler serves HTTP on Dask's default port even without a dashboard; when
        # another cluster holds it, Dask takes a free port and says so as a warning.
        warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
        return distributed.LocalCluster(**options)


def dask_setup(worker) -> None:
    """Run by each worker process of :func:`local_cluster` as it starts (Dask's preload of
    this module): the worker leaves the run's process group. SIGINT, SIGTERM and SIGHUP
    sent to the group (Ctrl-C, ``timeout``, a closed terminal) then reach the run alone,
    which closes the cluster and so stops its workers in order; a worker killed beside
    it would lose its task half-way. A signal sent to the worker itself still acts, and
    a worker whose run has died stops itself (Dask's nanny)."""
    import os

    os.setpgid(0, 0)


def run_sweep(problem, vary: dict[str, float], samples: int, seed: int, client=None) -> list[dict]:
    """Every sample of the sweep (:func:`iter_sweep`), in index order."""
    return sorted(iter_sweep(problem, vary, samples, seed, client), key=lambda r: r["index"])


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class SweepTable:
    """A sweep's samples as arrays: S samples, P factors, n postures."""

    index: np.ndarray                 # (S,)
    parameters: list[str]             # (P,) names, as parameter_names
    factors: np.ndarray               # (S, P)
    values: dict[str, np.ndarray]     # quantity → (S, n, 6)
    cost: np.ndarray                  # (S, n)
    gap: np.ndarray                   # (S, n), NaN without a bound
    status: np.ndarray                # (S, n) str

    @property
    def optimal(self) -> np.ndarray:
        """(S, n): whether each sample's answer at each posture is optimal."""
        return self.status == "optimal"

    @property
    def counts(self) -> dict[str, int]:
        """Posture solves by status, over all samples."""
        return {s: int((self.status == s).sum()) for s in STATUSES}


def tabulate(results: list[dict], vary: dict[str, float]) -> SweepTable:
    """The samples of :func:`run_sweep` as a :class:`SweepTable`, in index order."""
    results = sorted(results, key=lambda r: r["index"])
    return SweepTable(
        index=np.array([r["index"] for r in results]),
        parameters=parameter_names(vary),
        factors=np.array([r["factors"] for r in results], dtype=float),
        values={q: np.array([r[q] for r in results], dtype=float) for q in QUANTITIES},
        cost=np.array([r["cost"] for r in results], dtype=float),
        gap=np.array([r["gap"] for r in results], dtype=float),
        status=np.array([r["status"] for r in results]),
    )


def percentile_bands(table: SweepTable, quantity: str, q=PERCENTILES) -> np.ndarray:
    """(len(q), n, 6): the percentiles of ``quantity`` at each posture over the samples
    whose answer there is optimal (NaN at a posture with none)."""
    x = np.where(table.optimal[:, :, None], table.values[quantity], np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a posture optimal in no sample
        return np.nanpercentile(x, q, axis=0)


def rank_correlation(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Spearman's rank correlation of every column of ``x`` (S, P) with every column of
    ``y`` (S, K): (P, K); ties get their average rank, and a constant column NaN."""
    from scipy.stats import rankdata  # here: scipy.stats takes a second to import, and --help needs none of it

    rx = rankdata(x, axis=0)
    ry = rankdata(y, axis=0)
    rx -= rx.mean(axis=0)
    ry -= ry.mean(axis=0)
    norm = np.sqrt((rx ** 2).sum(axis=0))[:, None] * np.sqrt((ry ** 2).sum(axis=0))[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 0, (rx.T @ ry) / norm, np.nan)


def output_names() -> list[str]:
    """The outputs of :func:`sensitivity`: ``force_N.FDP`` … ``neural_activation.EDC``, ``cost``."""
    return [f"{q}.{m}" for q in QUANTITIES for m in MUSCLES] + ["cost"]


def _outputs(table: SweepTable) -> np.ndarray:
    """(S, n, K): the outputs of output_names at every posture."""
    return np.concatenate([table.values[q] for q in QUANTITIES] + [table.cost[:, :, None]], axis=2)


def sensitivity(table: SweepTable) -> dict[str, Any]:
    """Rank correlations of each parameter with each output (:func:`output_names`).

    ``mean``: (P, K), with the output averaged over the postures, over the samples optimal
    at every posture. ``by_posture``: (P, K, n), at each posture over the samples optimal
    there (NaN with fewer than 3). ``count``: the samples behind ``mean``."""
    y = _outputs(table)
    ok = table.optimal
    every = ok.all(axis=1)
    n = y.shape[1]
    by_posture = np.full((table.factors.shape[1], y.shape[2], n), np.nan)
    for k in range(n):
        if ok[:, k].sum() >= 3:
            by_posture[:, :, k] = rank_correlation(table.factors[ok[:, k]], y[ok[:, k], k])
    mean = (rank_correlation(table.factors[every], y[every].mean(axis=1)) if every.sum() >= 3
            else np.full(by_posture.shape[:2], np.nan))
    return {"mean": mean, "by_posture": by_posture, "count": int(every.sum())}
