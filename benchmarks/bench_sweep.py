"""Throughput of parameter sweeps: posture solves per second in this process (no Dask) and
on a local Dask cluster of 1 and 2 worker processes.

    python benchmarks/bench_sweep.py [--samples 24] [--repeats 3] [--markdown]

Each sample solves every posture of problems/closing_opening.toml (300 postures) with
the alternating method and its certificate, under the default --vary of
``relaxfinger sweep``. The clusters are made as ``relaxfinger sweep`` makes them
(``relaxfinger.studies.sweep.local_cluster``), plus one with Dask's default worker environment
for comparison. The cluster is started and every worker has solved one sample
before the clock starts (start-up is printed separately); the time is that of
``run_sweep`` for all samples, best of the repeats. Prints the solves per second and the
speed-up against one worker, and checks that every configuration gave the same numbers.
"""

from __future__ import annotations

import argparse
import logging
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from relaxfinger.io.problem import load_problem  # noqa: E402
from relaxfinger.studies.sweep import DEFAULT_VARY, local_cluster, parse_vary, run_sweep, solve_sample  # noqa: E402


def dask_default(workers: int):
    """A LocalCluster as local_cluster makes it, but with Dask's own worker environment."""
    import distributed

    return distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                    silence_logs=logging.CRITICAL)


def timed(problem, vary, samples, seed, repeats, client=None) -> tuple[float, list]:
    best, results = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        results = run_sweep(problem, vary, samples, seed, client)
        best = min(best, time.perf_counter() - t0)
    return best, results


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=24)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args()
    import distributed

    problem = load_problem(ROOT / "problems" / "closing_opening.toml")
    vary = parse_vary(DEFAULT_VARY)
    seed = 0
    solves = args.samples * problem.n
    rows, reference = [], None

    solve_sample(problem, vary, seed, 0)  # imports and first compilation, as a worker's warm-up
    t, reference = timed(problem, vary, args.samples, seed, args.repeats)
    rows.append(("this process, no Dask", None, t))
    configs = [(1, local_cluster, ""), (2, local_cluster, ""),
               (1, dask_default, ", Dask's default worker environment (MALLOC_TRIM_THRESHOLD_=65536)")]
    for workers, make, note in configs:
        t0 = time.perf_counter()
        with make(workers) as cluster, distributed.Client(cluster) as client:
            client.run(solve_sample, problem, vary, seed, 0)
            start = time.perf_counter() - t0
            t, results = timed(problem, vary, args.samples, seed, args.repeats, client)
        same = all(np.array_equal(a["force_N"], b["force_N"]) for a, b in zip(reference, results, strict=True))
        assert same, f"{workers} worker(s): results differ from the in-process sweep"
        rows.append((f"local Dask cluster, {workers} worker process{'es' if workers > 1 else ''}{note}", start, t))
    one = rows[1][2]
    print(f"{args.samples} samples x {problem.n} postures = {solves} posture solves; best of {args.repeats}; "
          f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    if args.markdown:
        print("\n| where | cluster start-up (s) | time (s) | posture solves / s | speed-up against 1 worker |")
        print("|---|---|---|---|---|")
    for name, start, t in rows:
        s = "–" if start is None else f"{start:.1f}"
        if args.markdown:
            print(f"| {name} | {s} | {t:.2f} | {solves / t:.0f} | {one / t:.2f} |")
        else:
            print(f"{name:44s} start-up {s:>5s} s  {t:7.2f} s  {solves / t:7.0f} solves/s  x{one / t:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
