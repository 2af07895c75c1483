"""``relaxfinger sweep``: Monte Carlo over the model's uncertain parameters on Dask."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from ..io.problem import load_problem
from .common import (
    EXIT_INCOMPLETE,
    EXIT_OK,
    FIGURE_FILES,
    OUT_FOLDER,
    PROBLEM_INPUT,
    PROG,
    CLIError,
    Command,
    RunError,
    check_dask_options,
    check_qp_solver,
    dask_arguments,
    dask_client,
    out_folder_argument,
    problem_argument,
    quiet_argument,
    say,
    solver_output_to_stderr,
)

_SWEEP_DESCRIPTION = """\
Monte Carlo over the model's parameters: each sample multiplies every varied quantity by
independent log-normal factors exp(sigma z) with sigma = ln(1 + spread) (one per muscle,
moment arm or segment; median 1) and solves every posture with the alternating method
and its certificate (with the options of the file's [solver] table, whatever its
method). Sample i depends on --seed and i only, so a sweep gives the same numbers
wherever and however it runs.

It runs on Dask: by default on a local cluster of worker processes started for the run
(--workers, default one per CPU); --scheduler ADDRESS uses a running Dask cluster, whose
workers need the same relaxfinger version installed (checked before the first sample);
--workers 0 runs in this process without Dask. A sample whose worker dies is run again on another.

Quantities for --vary (spread as a percentage or a fraction):
  fmax            maximal isometric force, one factor per muscle
  l0              optimal fibre length, one per muscle
  moment_arms     moment arms, one per tendon and joint (13; depth h and pulley distance d)
  segment_length  phalanx lengths, one per segment (gravity and fingertip loads)
  segment_mass    phalanx masses, one per segment (gravity loads)

DIR gets samples.csv (one row per sample and posture: factors, status, cost, proven gap,
forces, activations, neural activations), bands.csv (5/25/50/75/95th percentiles per
posture and muscle), sensitivity.csv (Spearman rank correlation of each parameter with
each output), summary.json, manifest.json, report.md and index.html (docs/sweep.md).

exit status: 0 every posture of every sample optimal; 1 some posture infeasible or failed,
or the scheduler unreachable (after --connect-timeout); 2 bad input.

examples:
  relaxfinger sweep problems/closing_opening.toml --samples 200 --out sweep
  relaxfinger sweep problems/table2.toml --samples 1000 --vary fmax=20%,moment_arms=15% --seed 7 --out t2
  relaxfinger sweep problems/closing_opening.toml --samples 5000 --scheduler tcp://10.0.0.5:8786 --out big
"""


def _sweep_arguments(p: argparse.ArgumentParser) -> None:
    from ..studies.sweep import DEFAULT_VARY

    problem_argument(p)
    p.add_argument("--samples", type=int, required=True, metavar="N", help="number of Monte Carlo samples (at least 1)")
    p.add_argument("--vary", default=DEFAULT_VARY, metavar="NAME=SPREAD,...",
                   help=f"what to vary and by how much (default {DEFAULT_VARY.replace('%', '%%')}); names listed above")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the samples (default 0)")
    out_folder_argument(p, "the sweep")
    dask_arguments(p, "the samples", default="a local cluster")
    quiet_argument(p)



def _run_sweep(args: argparse.Namespace) -> int:
    import time

    from ..methods.base import progress
    from ..pipeline import solve, solver_options_from
    from ..render.sweep_report import write_sweep
    from ..studies.sweep import check_vary, iter_sweep, parse_vary, sensitivity, tabulate

    problem = load_problem(args.problem)
    try:
        vary = parse_vary(args.vary)
        check_vary(vary, problem)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    options = solver_options_from(problem, {})  # the file's [solver] table, but always alternating
    check_qp_solver(options.qp_solver)
    if args.samples < 1:
        raise CLIError(f"--samples must be at least 1, got {args.samples}")
    if args.seed < 0:
        raise CLIError(f"--seed must be non-negative, got {args.seed}")
    check_dask_options(args)
    out = Path(args.out)
    results = []
    with solver_output_to_stderr(), contextlib.ExitStack() as stack:
        client, where, workers = dask_client(args, stack)
        bar = progress(args.samples, "sweep", not args.quiet, unit="samples")
        t0 = time.perf_counter()
        try:
            for record in iter_sweep(problem, vary, args.samples, args.seed, client):
                results.append(record)
                bar.update(None, len(results), args.samples)
        except Exception as exc:  # a sample that failed on every try
            raise RunError(f"sample failed on {where}: {type(exc).__name__}: {exc}") from None
        finally:
            bar.close()
        elapsed = time.perf_counter() - t0
    with solver_output_to_stderr():
        table = tabulate(results, vary)
        nominal = solve(problem, "alternating", options)
        run = {"vary": vary, "seed": args.seed, "where": where, "workers": workers, "time_s": elapsed,
               "posture_solves_per_s": args.samples * problem.n / elapsed}
        names = write_sweep(problem, table, sensitivity(table), out, run, nominal=nominal, input_path=args.problem,
                            command_line=args.command_line)
    ok = bool(table.optimal.all())
    if not args.quiet:
        bad = int((~table.optimal).sum())
        sys.stderr.write(f"{problem.name}: sweep of {args.samples} samples in {out} ({len(names)} files); "
                         f"{args.samples * problem.n} posture solves in {elapsed:.1f} s on {where}"
                         + ("" if ok else f"; {bad} without an optimal answer") + "\n")
    if not ok:  # also with --quiet: why the status is 1
        from ..render.sweep_report import infeasible_summary
        say(f"{PROG}: {infeasible_summary(table)}")
    return EXIT_OK if ok else EXIT_INCOMPLETE


COMMAND = Command(
    help="Monte Carlo over uncertain parameters on Dask: percentile bands and sensitivities",
    description=_SWEEP_DESCRIPTION,
    add_arguments=_sweep_arguments,
    run=_run_sweep,
    outputs=(OUT_FOLDER,),
    inputs=(PROBLEM_INPUT,),
    writes=("samples.csv", "bands.csv", "sensitivity.csv", "summary.json", "manifest.json", "report.md", "index.html",
            *FIGURE_FILES),
)
