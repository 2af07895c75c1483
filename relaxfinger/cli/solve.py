"""``relaxfinger solve``: solve every posture of a problem, print a table, write the
result document, a tidy CSV and the alternation's trace."""

from __future__ import annotations

import argparse
import contextlib
import math
from collections.abc import Callable
from typing import Any, TextIO

from ..io.problem import load_problem
from .common import (
    EXIT_INCOMPLETE,
    EXIT_OK,
    PROBLEM_INPUT,
    SHOW_ALL_UP_TO,
    SHOW_HEAD,
    SHOW_TAIL,
    CLIError,
    Command,
    RunError,
    check_dask_options,
    dask_arguments,
    dask_client,
    human_stream,
    json_argument,
    method_and_options,
    method_argument,
    problem_argument,
    quiet_argument,
    say,
    solver_output_to_stderr,
    why_incomplete,
    write_json,
)

_SOLVE_DESCRIPTION = """\
Solve every posture of a problem: the six muscle forces, their activations, strains and
length changes, the neural activations and the extensor-mechanism coefficients beta.
Every answer is checked by relaxfinger itself (equilibrium, Hill relation, bounds); a
posture is 'optimal' only if the checks pass, 'infeasible' if the muscles cannot
balance the load (the message names the joint and the moment range they can make),
'failed' otherwise.

certificate: every optimal posture gets a proven lower bound on its global optimum
(lower_bound and gap in the JSON; the target gap is 1e-6 relative). Where the bound at
the answer's multipliers leaves a larger gap (muscles near their capacity), a local
refinement and a branch and bound over the force ratios follow; a gap that remains is
reported with its reason. A cheaper point they find replaces the answer of alternating
and lifted; slsqp and ipopt keep their own answer and show its gap. --no-certify skips it.

methods:
  alternating  alternating convex QPs (beta fixed: forces; forces fixed: beta) with an
               active-set polish and exact Hill inversion; certifies a KKT point of the
               lifted problem (the default)
  lifted       the lifted problem's convex relaxation (one LP over sampled muscle
               costs, HiGHS) polished by the same active-set Newton method: no start
  slsqp        the paper's direct NLP in (strains, activations, beta) with SciPy SLSQP
               and analytic gradients; --starts N for a seeded multistart
  ipopt        the same NLP with IPOPT through CasADi (exact derivatives and Hessian);
               needs the extra: pip install 'relaxfinger[ipopt]'; --starts N as slsqp

long trials: the postures are solved, checked, certified and written to --json and
--csv in chunks of --chunk-size (default 10000; a chunk's answer depends on its postures
only), so memory stays bounded; --workers K (a local Dask cluster) or --scheduler ADDRESS
(a running one) solve the chunks on Dask workers with the same numbers, bit for bit, and a
chunk whose worker dies runs again on another.

exit status: 0 every posture optimal; 1 some posture infeasible or failed; 2 bad input.

examples:
  relaxfinger solve problems/table2.toml
  relaxfinger solve problems/closing_opening.toml --json result.json --csv result.csv
  relaxfinger solve problems/table2.toml --method slsqp --starts 20 --seed 1
  relaxfinger solve problems/closing_opening.toml --qp-solver OSQP --trace trace.json
  relaxfinger solve problems/table2.toml --json - | python -m json.tool
  relaxfinger solve trial.toml --json trial.json --workers 2
  relaxfinger solve trial.toml --json trial.json --scheduler tcp://10.0.0.5:8786
"""


def _solve_arguments(p: argparse.ArgumentParser) -> None:
    problem_argument(p)
    method_argument(p)
    p.add_argument("--qp-solver", default=None, metavar="S",
                   help="CVXPY QP solver of the alternating method: CLARABEL (default), OSQP, or any installed one")
    p.add_argument("--tolerance", type=float, default=None, metavar="TOL", help="SLSQP's ftol (default 1e-12)")
    p.add_argument("--max-iterations", type=int, default=None, metavar="N",
                   help="alternation sweeps (default 200) or SLSQP and IPOPT iterations (at least 200); "
                        "at most 1000000")
    p.add_argument("--starts", type=int, default=None, metavar="N",
                   help="slsqp, ipopt: N seeded random starts per posture (default 1: warm-started trajectory)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="seed of the random starts (default 0)")
    json_argument(p, "the result document (docs/contract.md)")
    p.add_argument("--csv", metavar="OUT", default=None,
                   help="write a tidy CSV (posture, muscle, quantity, value); '-' = stdout")
    p.add_argument("--trace", metavar="FILE", default=None,
                   help="write the alternating iteration trace as JSON; '-' = stdout")
    p.add_argument("--no-certify", action="store_true",
                   help="skip the proven lower bound of each posture's optimum (lower_bound is then null)")
    quiet_argument(p, "no summary table and no progress bar")
    p.add_argument("--chunk-size", type=int, default=None, metavar="N",
                   help="postures solved, certified and written at a time (default 10000; a chunk's answer "
                        "depends on the chunk only)")
    dask_arguments(p, "the chunks of the trial", default="this process")


def _run_solve(args: argparse.Namespace) -> int:
    from ..io.stops import unbroken
    from ..io.stream import CsvWriter, JsonWriter, WriterError, in_background
    from ..methods import METHODS
    from ..pipeline import CHUNK_SIZE, chunk_bounds, solve
    from ..results import document_head

    problem = load_problem(args.problem)
    for name, value in (("--tolerance", args.tolerance), ("--max-iterations", args.max_iterations),
                        ("--starts", args.starts), ("--chunk-size", args.chunk_size)):
        if value is not None and not value > 0:
            raise CLIError(f"{name} must be positive, got {value}")
    if args.seed is not None and args.seed < 0:
        raise CLIError(f"--seed must be non-negative, got {args.seed}")
    check_dask_options(args)
    method, options = method_and_options(problem, args, {
        "qp_solver": args.qp_solver, "tolerance": args.tolerance, "max_iterations": args.max_iterations,
        "starts": args.starts, "seed": args.seed})
    options.trace = bool(args.trace)
    out = human_stream(args)
    qp = METHODS[method].result_qp_solver(options.qp_solver)  # as the result will record it
    # The document and the CSV are written chunk by chunk as the answers come (opened
    # before standard output is lent to the numerical libraries' chatter), by a process
    # of their own while the next chunk solves where the run has several.
    chunk_size = args.chunk_size or CHUNK_SIZE
    writers: list[Any] = []
    try:
        with unbroken():  # a writer opened is in the list before a signal can stop the run
            if args.json:
                writers.append(JsonWriter(args.json, document_head(problem.name, method, qp,
                                                                   problem.geometry.to_json())))
            if args.csv:
                writers.append(CsvWriter(args.csv))
            writers = in_background(writers, len(chunk_bounds(problem.n, chunk_size)))
        with solver_output_to_stderr(), contextlib.ExitStack() as stack:
            client = None
            if args.scheduler is not None or args.workers:
                client, _, _ = dask_client(args, stack)
            result = solve(problem, method, options, certify=not args.no_certify, chunk_size=chunk_size,
                           client=client,
                           on_chunk=_write_to(writers) if writers else None)
            with unbroken():  # all outputs new, or all as they were
                for w in writers:
                    w.finish(result)
    except BaseException as exc:  # whatever was opened leaves nothing behind
        for w in writers:
            w.discard()
        if isinstance(exc, WriterError):
            raise RunError(str(exc)) from None
        raise
    if args.trace:
        from ..studies.explain import trace_record
        trace = {"problem": problem.name, "method": method,
                 "postures": [{"index": k, "iterations": [trace_record(i) for i in it]}
                              for k, it in enumerate(result.trace or [])]}
        write_json(trace, args.trace)
    if not args.quiet:
        _print_solution(result, out)
    elif not result.all_optimal:
        say(why_incomplete(result))
    return EXIT_OK if result.all_optimal else EXIT_INCOMPLETE



def _write_to(writers: list[Any]) -> Callable[[Any], None]:
    """What the solve calls with each chunk's answers: hand them to every writer."""
    def write(columns) -> None:
        for w in writers:
            w.write(columns)
    return write


def _print_solution(result, out: TextIO) -> None:
    import numpy as np

    from ..model.params import BETA_MUSCLES, MUSCLES

    n = len(result.postures)
    show = list(range(n)) if n <= SHOW_ALL_UP_TO else list(range(SHOW_HEAD)) + list(range(n - SHOW_TAIL, n))
    head = ("posture  status      cost       " + "".join(f"{m:>9}" for m in MUSCLES)
            + "   beta " + " ".join(f"{b:>5}" for b in BETA_MUSCLES))
    out.write(f"{result.problem}: {n} posture(s), method {result.method}"
              + (f" ({result.qp_solver})" if result.qp_solver else "") + "\n")
    out.write("forces in N; beta '-' where the muscle has no force (unidentified)\n")
    out.write(head + "\n")
    for k in show:
        if n > SHOW_ALL_UP_TO and k == n - SHOW_TAIL:
            out.write(f"   ... {n - SHOW_HEAD - SHOW_TAIL} postures not shown (see --json / --csv)\n")
        p = result.postures[k]
        if p.status != "optimal":  # no answer: no numbers (the message follows the table)
            out.write(f"{k:7d}  {p.status:<10} {'-':>10} " + "".join(f"{'-':>9}" for _ in p.force_N)
                      + "   " + " ".join(f"{'-':>5}" for _ in p.beta) + "\n")
            continue
        forces = "".join(f"{v:9.4f}" for v in p.force_N)
        betas = " ".join("    -" if not math.isfinite(b) else f"{b:5.3f}" for b in p.beta)
        out.write(f"{k:7d}  {p.status:<10} {p.cost:10.4e} {forces}   {betas}\n")
    c = result.counts
    status = result.statuses()
    answers = status == 0  # a non-answer's residual is no accuracy
    eq = float(np.max(result.residual("equilibrium_Nm")[answers], initial=0.0))
    hill = float(np.max(result.residual("hill_N")[answers], initial=0.0))
    out.write(f"summary: {c['optimal']} optimal, {c['infeasible']} infeasible, {c['failed']} failed; "
              + (f"largest residuals{'' if result.all_optimal else ' of the answers'}: equilibrium {eq:.2e} N·m, "
                 f"Hill {hill:.2e} N; " if answers.any() else "")
              + f"solve time {result.time_s:.3f} s\n")
    for k in np.flatnonzero(~answers).tolist():
        p = result.postures[k]
        out.write(f"posture {p.index}: {p.status}: {p.message}\n")
    for w in result.warnings:
        out.write(f"warning: {w}\n")


COMMAND = Command(
    help="solve every posture: muscle forces, activations, strains, neural activations, beta",
    description=_SOLVE_DESCRIPTION,
    add_arguments=_solve_arguments,
    run=_run_solve,
    outputs=(("json", "--json", "file"), ("csv", "--csv", "file"), ("trace", "--trace", "file")),
    inputs=(PROBLEM_INPUT,),
)
