"""``relaxfinger report``: solve a problem and write its report folder."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..io.exports import WIDE, storage_names
from ..io.problem import load_problem
from .common import (
    EXIT_INCOMPLETE,
    EXIT_OK,
    FIGURE_FILES,
    OUT_FOLDER,
    PROBLEM_INPUT,
    CLIError,
    Command,
    check_names_fit,
    method_and_options,
    method_argument,
    out_folder_argument,
    problem_argument,
    quiet_argument,
    say,
    solver_output_to_stderr,
    why_incomplete,
)

_REPORT_DESCRIPTION = """\
Solve a problem and write a self-contained report into a folder: index.html (figures
embedded; opens offline), report.md with the figures beside it as PNG (and as SVG and
PDF at print size, fig_*.svg, fig_*.pdf), each with its caption, results.json (the
result document of 'solve --json'), results.csv (tidy) and one wide CSV per quantity,
the OpenSim Storage files <name>_StaticOptimization_force.sto and
<name>_StaticOptimization_activation.sto (time: the motion's time for a .mot input, else
the posture index), and manifest.json (package and solver versions, options, seeds, CPU,
SHA-256 of the input, the command line). The report has the inputs and parameters with
their sources, forces, activations, strains, length changes and neural activations
against the posture index (0-based) or the motion's time (the paper's Fig. 9), beta
with the bands of beta over all optimal solutions, cost, proven lower bound and gap,
residuals and solver statistics, the paper's Table 2 beside ours for a one-posture
problem, and the warnings. A posture without an answer (infeasible or failed) is a gap
marked by a cross in every figure and NaN (CSV: empty) in the wide exports. With --emg and --mvc, also the sEMG
comparison of the paper's Fig. 11: the recording's neural activations (processing chain
and Eq. 10 filter, averaged per posture) beside the model's, each normalised to its
maximum, with Pearson r and RMSE per muscle (input format: docs/emg.md). Files are
written to a temporary folder and moved into DIR at the end: a failed run leaves DIR as
it was.

exit status: 0 every posture optimal; 1 report written but some posture infeasible or
failed; 2 bad input.

With --beside OTHER.toml, a second problem of the same postures (MyoHand's geometry
beside the default, docs/models.md, or another parameter set) is solved with the same
method and options and shown beside: moment arms, forces, activations, beta, cost and
certificate of both, and where they differ most; results_beside.json is its document.

examples:
  relaxfinger report problems/closing_opening.toml --out reports/closing_opening
  relaxfinger report problems/table2.toml --out reports/table2 --method lifted
  relaxfinger report problems/myohand_closing_opening.toml --beside problems/closing_opening_myorange.toml \
      --out reports/myohand
"""


def _report_arguments(p: argparse.ArgumentParser) -> None:
    problem_argument(p)
    out_folder_argument(p, "the report")
    method_argument(p)
    p.add_argument("--qp-solver", default=None, metavar="S", help="QP solver of the alternating method")
    p.add_argument("--emg", default=None, metavar="CSV",
                   help="raw sEMG recording to compare with (columns time, posture, and muscles such as FDP, FDS, EDC)")
    p.add_argument("--mvc", default=None, metavar="CSV",
                   help="MVC recording for --emg (columns time and the same muscles)")
    p.add_argument("--beside", default=None, metavar="OTHER.toml",
                   help="a second problem of the same postures (another geometry or parameter set) to solve with "
                        "the same method and show beside this one")
    quiet_argument(p)


def _run_report(args: argparse.Namespace) -> int:
    problem = load_problem(args.problem)
    check_names_fit(args.out, "--out", storage_names(problem.name),
                    " (an OpenSim Storage file of the report, named after the problem: shorten its name)")
    from ..pipeline import solve  # after the checks: the report's imports take a while
    from ..render.report import write_report

    out = Path(args.out)
    method, options = method_and_options(problem, args, {"qp_solver": args.qp_solver})
    if (args.emg is None) != (args.mvc is None):
        raise CLIError("--emg and --mvc go together: the recording and its MVC recording")
    beside = None
    if args.beside:
        from ..render.beside import same_postures
        other = load_problem(args.beside)
        why = same_postures(problem, other)
        if why:
            raise CLIError(f"--beside: {why}")
    with solver_output_to_stderr():
        result = solve(problem, method, options)
        if args.beside:
            from ..render.beside import Beside
            beside = Beside(other, solve(other, method, options))
        emg = None
        if args.emg:
            from ..studies.emg import EmgError, compare
            try:
                emg = compare(result, args.emg, args.mvc, problem.params)
            except EmgError as exc:
                raise CLIError(str(exc)) from None
        names = write_report(problem, result, out, input_path=args.problem,
                             command_line=args.command_line, emg=emg,
                             emg_files=(args.emg, args.mvc) if args.emg else (), beside=beside)
    results = [result] + ([beside.result] if beside is not None else [])
    if not args.quiet:
        for res in results:
            c = res.counts
            sys.stderr.write(f"{res.problem}: {c['optimal']} optimal, {c['infeasible']} infeasible, "
                             f"{c['failed']} failed\n")
        sys.stderr.write(f"report in {out} ({len(names)} files)\n")
    else:
        for res in results:
            if not res.all_optimal:
                say(why_incomplete(res))
    return EXIT_OK if all(res.all_optimal for res in results) else EXIT_INCOMPLETE


COMMAND = Command(
    help="solve and write a report folder: HTML, Markdown, figures, CSV, OpenSim .sto, manifest",
    description=_REPORT_DESCRIPTION,
    add_arguments=_report_arguments,
    run=_run_report,
    outputs=(OUT_FOLDER,),
    inputs=(PROBLEM_INPUT, ("beside", "the --beside problem file", "problem"), ("emg", "the --emg recording", "file"),
            ("mvc", "the --mvc recording", "file")),
    writes=("index.html", "report.md", "manifest.json", "results.json", "results_beside.json", "emg_comparison.json",
            "results.csv", *(f"{stem}.csv" for stem, _, _ in WIDE), *storage_names("*"), *FIGURE_FILES),
)
