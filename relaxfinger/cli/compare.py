"""``relaxfinger compare``: methods, QP solvers, tolerances and starts against the
certified optimum."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..io.problem import load_problem
from ..methods import METHODS, methods_with
from .common import (
    EXIT_OK,
    FIGURE_FILES,
    OUT_FOLDER,
    CLIError,
    Command,
    out_folder_argument,
    quiet_argument,
    solver_output_to_stderr,
)

_COMPARE_DESCRIPTION = """\
Run every method x QP solver x tolerance x start on every posture of the problems and
compare them against the certified optimum (the default pipeline with its certificate,
run once per problem). Success is judged by relaxfinger's own checks, not by a solver's
status. DIR gets report.md and report.html (a table per configuration: success rate,
share at the certified optimum, gaps, largest residuals, shifted geometric mean time with
a 10 ms shift and failures at the time limit, iterations; a Dolan-More performance
profile; the gaps per method; each figure also as SVG and PDF), runs.csv (every run and
posture), summary.json and manifest.json. Two runs give the same runs.csv apart from the
time_s column.

QP solvers apply to the {qp} method, tolerances to {tol} (ftol / tol);
starts: warm (each posture from the previous one) and cold. A known QP solver that is not
installed, or {needy}, is listed as skipped. Each method, QP solver,
tolerance, start and problem file is given once (a repeat is an error: it would count
its postures twice); problems that share a name are told apart by their paths. time_s is
the time measured, of a failed run too; the summary counts a failure at --time-limit.

examples:
  relaxfinger compare problems/bench/*.toml --out reports/compare
  relaxfinger compare problems/table2.toml --methods alternating,slsqp --qp-solvers CLARABEL,OSQP --out cmp
"""


def _names(what: str) -> str:
    """The methods that take ``what``, as a sentence names them: "slsqp and ipopt"."""
    names = methods_with(what)
    return " and ".join([", ".join(names[:-1]), names[-1]] if len(names) > 1 else names)


def _csv_list(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _compare_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("problems", nargs="+", metavar="PROBLEM", help="problem files (TOML)")
    every = ",".join(METHODS)
    p.add_argument("--methods", default=every, metavar="M,...", help=f"methods to compare (default: {every})")
    p.add_argument("--qp-solvers", default="CLARABEL,OSQP,SCS", metavar="S,...",
                   help=f"QP solvers of the {_names('qp_solver')} method (default: CLARABEL,OSQP,SCS)")
    p.add_argument("--tolerances", default="1e-8,1e-12", metavar="T,...",
                   help=f"tolerances of {_names('tolerance')} (default: 1e-8,1e-12)")
    p.add_argument("--starts", default="warm,cold", metavar="S,...", help="warm, cold (default: both)")
    p.add_argument("--time-limit", type=float, default=10.0, metavar="SECONDS",
                   help="time a failure counts for, per posture (default 10)")
    out_folder_argument(p, "the comparison")
    quiet_argument(p, "no progress lines")


def _run_compare(args: argparse.Namespace) -> int:
    from ..pipeline import UsageError
    from ..render.compare_report import write_comparison
    from ..studies.compare import compare, configurations, problem_labels

    names = [load_problem(path).name for path in args.problems]  # bad input is reported before anything runs
    try:
        problem_labels(args.problems, names)
    except UsageError as exc:
        raise CLIError(str(exc)) from None
    try:
        tolerances = [float(t) for t in _csv_list(args.tolerances)]
    except ValueError:
        raise CLIError(f"--tolerances must be numbers, got {args.tolerances!r}") from None
    if not all(0 < t < float("inf") for t in tolerances):
        raise CLIError("--tolerances must be positive finite numbers")
    if not args.time_limit > 0:
        raise CLIError(f"--time-limit must be positive, got {args.time_limit}")
    out = Path(args.out)
    try:
        configs, skipped = configurations(_csv_list(args.methods), _csv_list(args.qp_solvers), tolerances,
                                          _csv_list(args.starts))
    except UsageError as exc:
        raise CLIError(str(exc)) from None
    if not configs:
        raise CLIError("nothing to compare: --methods, --qp-solvers, --tolerances and --starts leave no "
                       "configuration to run" + (f" (skipped: {'; '.join(f'{n}: {w}' for n, w in skipped)})"
                                                 if skipped else ""))
    progress = None if args.quiet else (lambda msg: (sys.stderr.write(f"compare: {msg}\n"), sys.stderr.flush()))
    with solver_output_to_stderr():
        comparison = compare(args.problems, configs, skipped, args.time_limit, progress)
        write_comparison(comparison, out, command_line=args.command_line)
    if not args.quiet:
        for name, why in skipped:
            sys.stderr.write(f"skipped: {name}: {why}\n")
        sys.stderr.write(f"comparison of {len(comparison.summary)} configurations in {out}\n")
    return EXIT_OK


COMMAND = Command(
    help="compare methods, QP solvers, tolerances and starts against the certified optimum",
    description=_COMPARE_DESCRIPTION.format(
        qp=_names("qp_solver"), tol=_names("tolerance"),
        needy=" or ".join(f"{m} without {spec.needs}" for m, spec in METHODS.items() if spec.requires)),
    add_arguments=_compare_arguments,
    run=_run_compare,
    outputs=(OUT_FOLDER,),
    inputs=(("problems", "a problem file compared", "problem"),),
    writes=("runs.csv", "report.md", "report.html", "summary.json", "manifest.json", *FIGURE_FILES),
)
