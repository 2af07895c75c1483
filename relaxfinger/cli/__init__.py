"""The ``relaxfinger`` command line (docs/contract.md, "Command line").

Structure, for whoever adds a command: each subcommand is a :class:`Command` in
:data:`COMMANDS` — a help line, a description with examples, a function adding its
arguments to its sub-parser, a handler ``run(args) -> int``, and the folders and files
it writes, which :func:`check_outputs` checks before the handler runs. :func:`_build_parser`
builds the parser from :data:`COMMANDS`; :func:`main` dispatches and turns
:class:`~relaxfinger.io.problem.ProblemError`, :class:`CLIError` and :class:`OSError` into
exit status 2 with one ``relaxfinger: error: ...`` line on stderr, never a traceback
(any other exception is a bug: one ``internal error`` line, exit status 1).

Exit status: 0 success; 1 the run completed but some posture is infeasible or failed,
or it could not be carried out (:class:`RunError`); 2 bad input or usage.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, TextIO


from .. import __version__
from ..model.params import JOINTS, MOMENT_ARMS, MOMENT_ARM_JOINT
from ..io.problem import Problem, ProblemError, load_problem

PROG = "relaxfinger"
EXIT_OK, EXIT_INCOMPLETE, EXIT_BAD_INPUT = 0, 1, 2

#: With more postures than this, ``validate`` prints the first and last few only.
_SHOW_ALL_UP_TO = 10
_SHOW_HEAD = _SHOW_TAIL = 3
_MEXT_HEADER = "M_ext/N\u00b7mm"


class CLIError(Exception):
    """Bad input or usage found by a command handler: exit 2 with this message."""


class RunError(Exception):
    """The run could not be carried out (e.g. an unreachable Dask scheduler): exit 1
    with this message."""


@dataclass(frozen=True)
class Command:
    """One subcommand: ``add_arguments(parser)`` declares its options; ``run(args)``
    does the work and returns the exit status."""

    help: str
    description: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    #: What the command writes, checked before any work: (argument, option, "folder" or "file").
    outputs: tuple[tuple[str, str, str], ...] = ()


# --------------------------------------------------------------------------- output helpers


def write_json(doc: Any, dest: str) -> None:
    """Write ``doc`` as JSON to the file ``dest``, or to stdout when ``dest`` is ``-``.
    An OSError (e.g. a missing directory) propagates and becomes exit status 2."""
    write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", dest)


def write_text(text: str, dest: str) -> None:
    """Write ``text`` to the file ``dest``, or to stdout when ``dest`` is ``-``."""
    if dest == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        with open(dest, "w", encoding="utf-8") as fh:
            fh.write(text)


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (the folder a new path is made in)."""
    path = Path(os.path.abspath(path))
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _probe_writable(folder: Path, option: str, given) -> None:
    """Make and remove an empty folder in ``folder``: the only test of writability that
    holds for root too (permission bits do not stop root; a read-only file system does)."""
    import tempfile

    try:
        os.rmdir(tempfile.mkdtemp(dir=folder, prefix=".relaxfinger-probe-"))
    except OSError as exc:
        raise CLIError(f"{option} {given}: cannot write in {folder} ({exc.strerror or exc})") from None


def check_output_folder(given: str, option: str = "--out") -> None:
    """Before any work: the folder ``given`` can be created (or exists) and written into,
    and so can its parent (the files are staged beside it and moved in at the end).
    Raises :class:`CLIError` naming the user's path."""
    out = Path(given)
    if out.exists() and not out.is_dir():
        raise CLIError(f"{option} {given}: exists and is not a directory")
    base = _nearest_existing(out.parent)
    if not base.is_dir():
        raise CLIError(f"{option} {given}: {base} is not a directory")
    _probe_writable(base, option, given)
    if out.is_dir():
        _probe_writable(out, option, given)


def check_output_file(given: str | None, option: str) -> None:
    """Before any work: the file ``given`` (``-`` is standard output) can be written:
    its folder exists and is writable, and it is not itself a folder."""
    if given is None or given == "-":
        return
    path = Path(given)
    if path.is_dir():
        raise CLIError(f"{option} {given}: is a directory, expected a file name")
    parent = path.parent
    if not parent.exists():
        base = _nearest_existing(parent)
        if not base.is_dir():
            raise CLIError(f"{option} {given}: {base} is not a directory")
        raise CLIError(f"{option} {given}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise CLIError(f"{option} {given}: {parent} is not a directory")
    if path.exists():
        if not os.access(path, os.W_OK):
            raise CLIError(f"{option} {given}: cannot write the file (permission denied or read-only)")
    else:
        _probe_writable(parent, option, given)


def check_outputs(args: argparse.Namespace, outputs) -> None:
    """The one check of every command's outputs, before any work: each folder or file
    it will write can be written (a mistake found at the end would lose the run)."""
    for dest, option, kind in outputs:
        given = getattr(args, dest, None)
        if given is None:
            continue
        (check_output_folder if kind == "folder" else check_output_file)(given, option)


def human_stream(args: argparse.Namespace) -> TextIO:
    """Where human-readable text goes: stderr when a JSON document goes to stdout
    (``--json -``), so stdout holds only the JSON; otherwise stdout."""
    return sys.stderr if getattr(args, "json", None) == "-" else sys.stdout


def why_incomplete(result) -> str:
    """One line saying why a run exits 1: how many postures have no optimal answer, of
    which kinds, and the first one with its message."""
    import numpy as np

    c = result.counts
    n = len(result.postures)
    first = result.postures[int(np.flatnonzero(result.statuses() != 0)[0])]
    of = f"of {n} posture{'s' if n != 1 else ''}"
    if c["infeasible"] and c["failed"]:
        what = f"{c['infeasible'] + c['failed']} {of} without an answer ({c['infeasible']} infeasible, {c['failed']} failed)"
    else:
        what = f"{c['infeasible'] or c['failed']} {of} {'infeasible' if c['infeasible'] else 'failed'}"
    return f"{PROG}: {what} (first: posture {first.index}: {first.message})"


def _say(line: str) -> None:
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


def _problem_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("problem", metavar="PROBLEM.toml", help="problem file (format: problems/README.md)")


def _json_arg(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--json", metavar="OUT", default=None,
                   help=f"also write {what} as JSON to OUT; '-' writes it to standard output "
                        "(nothing else then goes there; the readable text goes to standard error)")


# --------------------------------------------------------------------------- validate


def _validate_arguments(p: argparse.ArgumentParser) -> None:
    _problem_arg(p)
    _json_arg(p, "the validated postures")


def _fmt_num(v: float, width: int, prec: int) -> str:
    return f"{v:{width}.{prec}f}"


def format_problem(problem: Problem) -> str:
    """The readable summary ``validate`` prints: one small table per posture."""
    lines = []
    title = f"problem {problem.name}"
    if problem.description:
        title += f" \u2014 {problem.description}"
    lines.append(title)
    lines.append(f"  file: {problem.path}  (sha256 {problem.sha256[:12]}\u2026)")
    load = {"moments": "external moments as given",
            "gravity": "segment weights (palm down, metacarpal horizontal)",
            "fingertip": "segment weights + fingertip force"}[problem.load_kind]
    lines.append(f"  postures: {problem.n}   load: {problem.load_kind} ({load})")
    if problem.solver:
        lines.append("  solver: " + ", ".join(f"{k} = {v}" for k, v in problem.solver.items()))
    lines.append("")

    arms = problem.moment_arms_m * 1e3  # mm
    if problem.n <= _SHOW_ALL_UP_TO:
        shown = list(range(problem.n))
        elided_after = None
    else:
        shown = list(range(_SHOW_HEAD)) + list(range(problem.n - _SHOW_TAIL, problem.n))
        elided_after = _SHOW_HEAD - 1
    header = f"    {'joint':<5} {'angle/deg':>9} {'angle/rad':>9} {_MEXT_HEADER:>11}   moment arms/mm"
    for k in shown:
        extra = ""
        if problem.fingertip_force is not None:
            fx, fy = problem.fingertip_force[k]
            extra = f"   fingertip force fx = {fx:g} N, fy = {fy:g} N"
        lines.append(f"  posture {k}{extra}")
        lines.append(header)
        for j, joint in enumerate(JOINTS):
            deg = math.degrees(problem.theta[k, j])
            cells = [f"{MOMENT_ARMS[a].split('/')[0]} {arms[k, a]:.2f}"
                     for a in range(len(MOMENT_ARMS)) if MOMENT_ARM_JOINT[a] == j]
            lines.append(f"    {joint:<5} {_fmt_num(deg, 9, 2)} {_fmt_num(problem.theta[k, j], 9, 4)} "
                         f"{_fmt_num(problem.mext[k, j] * 1e3, 11, 3)}   " + "  ".join(cells))
        if k == elided_after:
            hidden = problem.n - _SHOW_HEAD - _SHOW_TAIL
            lines.append(f"  \u2026 {hidden} postures elided ({_SHOW_HEAD}\u2013{problem.n - _SHOW_TAIL - 1}; "
                         "--json OUT lists them all) \u2026")
    lines.append("")
    if problem.warnings:
        lines.append(f"warnings ({len(problem.warnings)}):")
        lines.extend(f"  - {w}" for w in problem.warnings)
    else:
        lines.append("warnings: none")
    lines.append(f"ok: {problem.path} is a valid problem with {problem.n} posture{'s' if problem.n != 1 else ''}")
    return "\n".join(lines) + "\n"


def _run_validate(args: argparse.Namespace) -> int:
    problem = load_problem(args.problem)
    if args.json is not None:
        write_json(problem.to_validate_json(), args.json)
    out = human_stream(args)
    out.write(format_problem(problem))
    out.flush()
    return EXIT_OK


_VALIDATE_DESCRIPTION = """\
Parse and check a problem file without solving it. Prints, for each posture, the joint
angles (deg and rad), the external moments M_ext (N*mm; flexing positive) and the 13
moment arms (mm) at that posture, then any warnings (angles outside the usual range of
motion; bowstring moment arms past their peak, where the law is an extrapolation). A
number outside its physical range is an error naming the likely unit slip
(docs/model.md §10). Exit status 0 if the file is valid, 2 otherwise (with a one-line
message naming the file and the offending key).

examples:
  relaxfinger validate problems/table2.toml
  relaxfinger validate problems/closing_opening.toml --json closing.json
  relaxfinger validate problems/table2.toml --json - | python -m json.tool
"""


# --------------------------------------------------------------------------- solve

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
    _problem_arg(p)
    p.add_argument("--method", default=None, metavar="M",
                   help="alternating (default), lifted, slsqp, ipopt; [solver] method of the file otherwise")
    p.add_argument("--qp-solver", default=None, metavar="S",
                   help="CVXPY QP solver of the alternating method: CLARABEL (default), OSQP, or any installed one")
    p.add_argument("--tolerance", type=float, default=None, metavar="TOL", help="SLSQP's ftol (default 1e-12)")
    p.add_argument("--max-iterations", type=int, default=None, metavar="N",
                   help="alternation sweeps (default 200) or SLSQP iterations (at least 200)")
    p.add_argument("--starts", type=int, default=None, metavar="N",
                   help="slsqp, ipopt: N seeded random starts per posture (default 1: warm-started trajectory)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="seed of the random starts (default 0)")
    _json_arg(p, "the result document (docs/contract.md)")
    p.add_argument("--csv", metavar="OUT", default=None, help="write a tidy CSV (posture, muscle, quantity, value); '-' = stdout")
    p.add_argument("--trace", metavar="FILE", default=None, help="write the alternating iteration trace as JSON")
    p.add_argument("--no-certify", action="store_true",
                   help="skip the proven lower bound of each posture's optimum (lower_bound is then null)")
    p.add_argument("--quiet", action="store_true", help="no summary table and no progress bar")
    p.add_argument("--chunk-size", type=int, default=None, metavar="N",
                   help="postures solved, certified and written at a time (default 10000; a chunk's answer "
                        "depends on the chunk only)")
    _dask_arguments(p, "the chunks of the trial", default="this process")


def _dask_arguments(p: argparse.ArgumentParser, what: str, default: str) -> None:
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help=f"address of a running Dask scheduler to run {what} on, e.g. tcp://10.0.0.5:8786 "
                        f"(default: {default})")
    p.add_argument("--workers", type=int, default=None, metavar="K",
                   help="worker processes of a local Dask cluster started for the run"
                        + (" (default: one per CPU)" if default != "this process" else "")
                        + "; 0: in this process, no Dask")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="SECONDS",
                   help="how long to wait for the scheduler and a first worker (default 10)")


def _check_dask_options(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 0:
        raise CLIError(f"--workers must be 0 or more, got {args.workers}")
    if args.scheduler is not None and args.workers is not None:
        raise CLIError("--workers sets up the local cluster; with --scheduler the cluster's own workers run")
    if not (math.isfinite(args.connect_timeout) and args.connect_timeout > 0):
        raise CLIError(f"--connect-timeout must be a positive number of seconds, got {args.connect_timeout}")


def _method_and_options(problem, args: argparse.Namespace, overrides: dict[str, Any]):
    """The method (``--method``, else the file's ``[solver] method``, else alternating) and
    its SolverOptions (the file's ``[solver]`` table, then ``overrides``), names checked."""
    from ..pipeline import UsageError, check_names, solver_options_from

    method = args.method or problem.solver.get("method") or "alternating"
    try:
        options = solver_options_from(problem, overrides)
        options.progress = not args.quiet and problem.n > 1
        check_names(method, options.qp_solver)
    except UsageError as exc:
        raise CLIError(str(exc)) from None
    return method, options


def _run_solve(args: argparse.Namespace) -> int:
    from ..results import document_head
    from ..pipeline import CHUNK_SIZE, chunk_bounds, solve
    from ..io.stream import CsvWriter, JsonWriter, WriterError, in_background

    problem = load_problem(args.problem)
    for name, value in (("--tolerance", args.tolerance), ("--max-iterations", args.max_iterations),
                        ("--starts", args.starts), ("--chunk-size", args.chunk_size)):
        if value is not None and not value > 0:
            raise CLIError(f"{name} must be positive, got {value}")
    if args.seed is not None and args.seed < 0:
        raise CLIError(f"--seed must be non-negative, got {args.seed}")
    if sum(dest == "-" for dest in (args.json, args.csv) if dest) > 1:
        raise CLIError("only one of --json and --csv can write to stdout")
    _check_dask_options(args)
    method, options = _method_and_options(problem, args, {
        "qp_solver": args.qp_solver, "tolerance": args.tolerance, "max_iterations": args.max_iterations,
        "starts": args.starts, "seed": args.seed})
    options.trace = bool(args.trace)
    out = human_stream(args) if not (args.csv == "-") else sys.stderr
    qp = options.qp_solver.upper() if method == "alternating" else None
    # The document and the CSV are written chunk by chunk as the answers come (opened
    # before standard output is lent to the numerical libraries' chatter), by a process
    # of their own while the next chunk solves where the run has several.
    chunk_size = args.chunk_size or CHUNK_SIZE
    writers = []
    if args.json:
        writers.append(JsonWriter(args.json, document_head(problem.name, method, qp)))
    if args.csv:
        writers.append(CsvWriter(args.csv))
    writers = in_background(writers, len(chunk_bounds(problem.n, chunk_size)))
    with _solver_output_to_stderr(), contextlib.ExitStack() as stack:
        try:
            client = None
            if args.scheduler is not None or args.workers:
                client, _, _ = _dask_client(args, stack)
            result = solve(problem, method, options, certify=not args.no_certify, chunk_size=chunk_size,
                           client=client,
                           on_chunk=(lambda columns: [w.write(columns) for w in writers]) if writers else None)
            for w in writers:
                w.finish(result)
        except WriterError as exc:
            raise RunError(str(exc)) from None
        except BaseException:
            for w in writers:
                w.discard()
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
        _say(why_incomplete(result))
    return EXIT_OK if result.all_optimal else EXIT_INCOMPLETE


@contextlib.contextmanager
def _solver_output_to_stderr():
    """Send whatever the numerical libraries print to standard output (HiGHS prints a
    banner from C) to standard error instead, so that standard output holds only what
    relaxfinger writes there (``--json -``)."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no real file descriptor (e.g. captured in-process)
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _print_solution(result, out: TextIO) -> None:
    import numpy as np

    from ..model.params import BETA_MUSCLES, MUSCLES

    n = len(result.postures)
    show = list(range(n)) if n <= _SHOW_ALL_UP_TO else list(range(_SHOW_HEAD)) + list(range(n - _SHOW_TAIL, n))
    head = "posture  status      cost       " + "".join(f"{m:>9}" for m in MUSCLES) + "   beta " + " ".join(f"{b:>5}" for b in BETA_MUSCLES)
    out.write(f"{result.problem}: {n} posture(s), method {result.method}"
              + (f" ({result.qp_solver})" if result.qp_solver else "") + "\n")
    out.write("forces in N; beta '-' where the muscle has no force (unidentified)\n")
    out.write(head + "\n")
    for k in show:
        if n > _SHOW_ALL_UP_TO and k == n - _SHOW_TAIL:
            out.write(f"   ... {n - _SHOW_HEAD - _SHOW_TAIL} postures not shown (see --json / --csv)\n")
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


# --------------------------------------------------------------------------- report

_REPORT_DESCRIPTION = """\
Solve a problem and write a self-contained report into a folder: index.html (figures
embedded; opens offline), report.md with the figures beside it as PNG, results.json (the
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
marked by a red cross in every figure and NaN (CSV: empty) in the wide exports. With --emg and --mvc, also the sEMG
comparison of the paper's Fig. 11: the recording's neural activations (processing chain
and Eq. 10 filter, averaged per posture) beside the model's, each normalised to its
maximum, with Pearson r and RMSE per muscle (input format: docs/emg.md). Files are
written to a temporary folder and moved into DIR at the end: a failed run leaves DIR as
it was.

exit status: 0 every posture optimal; 1 report written but some posture infeasible or
failed; 2 bad input.

examples:
  relaxfinger report problems/closing_opening.toml --out reports/closing_opening
  relaxfinger report problems/table2.toml --out reports/table2 --method lifted
"""


def _report_arguments(p: argparse.ArgumentParser) -> None:
    _problem_arg(p)
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write the report into (created)")
    p.add_argument("--method", default=None, metavar="M",
                   help="alternating (default), lifted, slsqp, ipopt; [solver] method of the file otherwise")
    p.add_argument("--qp-solver", default=None, metavar="S", help="QP solver of the alternating method")
    p.add_argument("--emg", default=None, metavar="CSV",
                   help="raw sEMG recording to compare with (columns time, posture, and muscles such as FDP, FDS, EDC)")
    p.add_argument("--mvc", default=None, metavar="CSV", help="MVC recording for --emg (columns time and the same muscles)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary line")


def _run_report(args: argparse.Namespace) -> int:
    from ..render.report import write_report
    from ..pipeline import solve

    problem = load_problem(args.problem)
    out = Path(args.out)
    method, options = _method_and_options(problem, args, {"qp_solver": args.qp_solver})
    if (args.emg is None) != (args.mvc is None):
        raise CLIError("--emg and --mvc go together: the recording and its MVC recording")
    with _solver_output_to_stderr():
        result = solve(problem, method, options)
        emg = None
        if args.emg:
            from ..studies.emg import EmgError, compare
            try:
                emg = compare(result, args.emg, args.mvc, problem.params)
            except EmgError as exc:
                raise CLIError(str(exc)) from None
        names = write_report(problem, result, out, input_path=args.problem,
                             command_line=args.command_line, emg=emg,
                             emg_files=(args.emg, args.mvc) if args.emg else ())
    if not args.quiet:
        c = result.counts
        sys.stderr.write(f"{problem.name}: report in {out} ({len(names)} files); {c['optimal']} optimal, "
                         f"{c['infeasible']} infeasible, {c['failed']} failed\n")
    elif not result.all_optimal:
        _say(why_incomplete(result))
    return EXIT_OK if result.all_optimal else EXIT_INCOMPLETE


# --------------------------------------------------------------------------- compare

_COMPARE_DESCRIPTION = """\
Run every method x QP solver x tolerance x start on every posture of the problems and
compare them against the certified optimum (the default pipeline with its certificate,
run once per problem). Success is judged by relaxfinger's own checks, not by a solver's
status. DIR gets report.md and report.html (a table per configuration: success rate,
share at the certified optimum, gaps, largest residuals, shifted geometric mean time with
a 10 ms shift and failures at the time limit, iterations; a Dolan-More performance
profile; gap histograms), runs.csv (every run and posture), summary.json and
manifest.json. Two runs give the same runs.csv apart from the time_s column.

QP solvers apply to the alternating method, tolerances to slsqp and ipopt (ftol / tol);
starts: warm (each posture from the previous one) and cold. A known QP solver that is not
installed, or ipopt without CasADi, is listed as skipped.

examples:
  relaxfinger compare problems/bench/*.toml --out reports/compare
  relaxfinger compare problems/table2.toml --methods alternating,slsqp --qp-solvers CLARABEL,OSQP --out cmp
"""


def _csv_list(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _compare_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("problems", nargs="+", metavar="PROBLEM", help="problem files (TOML)")
    p.add_argument("--methods", default="alternating,lifted,slsqp,ipopt", metavar="M,...",
                   help="methods to compare (default: alternating,lifted,slsqp,ipopt)")
    p.add_argument("--qp-solvers", default="CLARABEL,OSQP,SCS", metavar="S,...",
                   help="QP solvers of the alternating method (default: CLARABEL,OSQP,SCS)")
    p.add_argument("--tolerances", default="1e-8,1e-12", metavar="T,...",
                   help="tolerances of slsqp and ipopt (default: 1e-8,1e-12)")
    p.add_argument("--starts", default="warm,cold", metavar="S,...", help="warm, cold (default: both)")
    p.add_argument("--time-limit", type=float, default=10.0, metavar="SECONDS",
                   help="time a failure counts for, per posture (default 10)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write the comparison into (created)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _run_compare(args: argparse.Namespace) -> int:
    from ..studies.compare import configurations, write_comparison
    from ..pipeline import UsageError

    for path in args.problems:
        load_problem(path)  # bad input is reported before anything runs
    try:
        tolerances = [float(t) for t in _csv_list(args.tolerances)]
    except ValueError:
        raise CLIError(f"--tolerances must be numbers, got {args.tolerances!r}") from None
    if not all(t > 0 for t in tolerances):
        raise CLIError("--tolerances must be positive")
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
    with _solver_output_to_stderr():
        summary = write_comparison(args.problems, configs, skipped, out, args.time_limit,
                                   command_line=args.command_line, progress=progress)
    if not args.quiet:
        for name, why in skipped:
            sys.stderr.write(f"skipped: {name}: {why}\n")
        sys.stderr.write(f"comparison of {len(summary)} configurations in {out}\n")
    return EXIT_OK


# --------------------------------------------------------------------------- explain

_EXPLAIN_DESCRIPTION = """\
For one posture, the alternating pipeline made visible: why the lifted formulation is
exact (A_F, A_w), each convex subproblem as last solved written out with its numbers
(variables, objective, constraints, sizes, DPP status, parameter values and CVXPY's
canonical QP data P, q, A, b and cones), the iteration trace (merit, cost, coupling
residual, beta per sweep), the multipliers of the equilibrium as joint-moment prices,
the active constraints and the certificate. --html FILE writes a page with the same text
and plots: phi_i(r) with its convex under-estimator, the merit falling, and the local
optima of 20-start SLSQP.

examples:
  relaxfinger explain problems/table2.toml
  relaxfinger explain problems/closing_opening.toml --posture 150 --html explain.html
"""


def _explain_arguments(p: argparse.ArgumentParser) -> None:
    _problem_arg(p)
    p.add_argument("--posture", type=int, default=0, metavar="K", help="posture index (default 0)")
    p.add_argument("--qp-solver", default="CLARABEL", metavar="S", help="QP solver (default CLARABEL)")
    p.add_argument("--html", default=None, metavar="FILE", help="also write an HTML page with plots")


def _run_explain(args: argparse.Namespace) -> int:
    from ..studies.explain import explain, explain_html
    from ..pipeline import UsageError, check_names

    problem = load_problem(args.problem)
    if not 0 <= args.posture < problem.n:
        raise CLIError(f"--posture {args.posture}: the problem has postures 0 … {problem.n - 1}")
    try:
        check_names("alternating", args.qp_solver)
    except UsageError as exc:
        raise CLIError(str(exc)) from None
    with _solver_output_to_stderr():
        text, facts = explain(problem, args.posture, args.qp_solver.upper())
        if args.html:
            explain_html(problem, args.posture, text, facts, args.html)
    sys.stdout.write(text)
    return EXIT_OK if facts["result"].all_optimal else EXIT_INCOMPLETE


# --------------------------------------------------------------------------- sweep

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

    _problem_arg(p)
    p.add_argument("--samples", type=int, required=True, metavar="N", help="number of Monte Carlo samples (at least 1)")
    p.add_argument("--vary", default=DEFAULT_VARY, metavar="NAME=SPREAD,...",
                   help=f"what to vary and by how much (default {DEFAULT_VARY.replace('%', '%%')}); names listed above")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the samples (default 0)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write the sweep into (created)")
    _dask_arguments(p, "the samples", default="a local cluster")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary line")


def _dask_client(args: argparse.Namespace, stack: contextlib.ExitStack):
    """The client the sweep or the solve runs on (None: in this process), a description
    of where, and the number of workers (0: in this process)."""
    if args.workers == 0:
        return None, "this process (no Dask)", 0
    try:
        import distributed
    except ImportError:
        what = "sweep runs" if args.command == "sweep" else "--workers and --scheduler run"
        raise CLIError(f"{what} on Dask, which is not installed: pip install 'relaxfinger[dist]' "
                       "(or --workers 0 to run in this process)") from None
    from ..studies.sweep import check_workers, local_cluster

    if args.scheduler is None:
        workers = args.workers or os.cpu_count() or 1
        cluster = stack.enter_context(local_cluster(workers))
        client = stack.enter_context(distributed.Client(cluster))
        return client, f"a local Dask cluster of {workers} worker process(es)", workers
    wait = args.connect_timeout
    try:
        client = distributed.Client(args.scheduler, timeout=wait)
    except ValueError as exc:  # not an address at all
        raise CLIError(f"--scheduler {args.scheduler!r}: {exc}") from None
    except OSError as exc:  # refused or timed out
        raise RunError(f"cannot connect to the Dask scheduler at {args.scheduler} within {wait:g} s: {exc}") from None
    except Exception as exc:  # something answers there, but not a Dask scheduler
        raise RunError(f"cannot connect to the Dask scheduler at {args.scheduler}: what answers there does not "
                       f"speak Dask's protocol ({type(exc).__name__})") from None
    stack.enter_context(client)
    try:
        client.wait_for_workers(1, timeout=wait)
    except Exception:
        raise RunError(f"the Dask scheduler at {args.scheduler} has no workers (waited {wait:g} s)") from None
    try:
        workers = check_workers(client)
    except RuntimeError as exc:
        raise RunError(f"the Dask scheduler at {args.scheduler}: {exc}") from None
    return client, f"the Dask scheduler at {args.scheduler} ({workers} workers at the start)", workers


def _run_sweep(args: argparse.Namespace) -> int:
    import time

    from ..pipeline import UsageError, check_names, solve, solver_options_from
    from ..methods.base import progress
    from ..studies.sweep import check_vary, iter_sweep, parse_vary, sensitivity, tabulate
    from ..render.sweep_report import write_sweep

    problem = load_problem(args.problem)
    try:
        vary = parse_vary(args.vary)
        check_vary(vary, problem)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    options = solver_options_from(problem, {})  # the file's [solver] table, but always alternating
    try:
        check_names("alternating", options.qp_solver)
    except UsageError as exc:
        raise CLIError(str(exc)) from None
    if args.samples < 1:
        raise CLIError(f"--samples must be at least 1, got {args.samples}")
    if args.seed < 0:
        raise CLIError(f"--seed must be non-negative, got {args.seed}")
    _check_dask_options(args)
    out = Path(args.out)
    results = []
    with _solver_output_to_stderr(), contextlib.ExitStack() as stack:
        client, where, workers = _dask_client(args, stack)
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
    with _solver_output_to_stderr():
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
        _say(f"{PROG}: {infeasible_summary(table)}")
    return EXIT_OK if ok else EXIT_INCOMPLETE


# --------------------------------------------------------------------------- registry

#: The subcommands, in the order ``--help`` lists them. Add a command by adding an entry.
COMMANDS: dict[str, Command] = {
    "validate": Command(
        help="check a problem file and show its postures, loads and moment arms",
        description=_VALIDATE_DESCRIPTION,
        add_arguments=_validate_arguments,
        run=_run_validate,
        outputs=(("json", "--json", "file"),),
    ),
    "solve": Command(
        help="solve every posture: muscle forces, activations, strains, neural activations, beta",
        description=_SOLVE_DESCRIPTION,
        add_arguments=_solve_arguments,
        run=_run_solve,
        outputs=(("json", "--json", "file"), ("csv", "--csv", "file"), ("trace", "--trace", "file")),
    ),
    "report": Command(
        help="solve and write a report folder: HTML, Markdown, figures, CSV, OpenSim .sto, manifest",
        description=_REPORT_DESCRIPTION,
        add_arguments=_report_arguments,
        run=_run_report,
        outputs=(("out", "--out", "folder"),),
    ),
    "compare": Command(
        help="compare methods, QP solvers, tolerances and starts against the certified optimum",
        description=_COMPARE_DESCRIPTION,
        add_arguments=_compare_arguments,
        run=_run_compare,
        outputs=(("out", "--out", "folder"),),
    ),
    "explain": Command(
        help="one posture step by step: the subproblems with their numbers, the trace, prices, certificate",
        description=_EXPLAIN_DESCRIPTION,
        add_arguments=_explain_arguments,
        run=_run_explain,
        outputs=(("html", "--html", "file"),),
    ),
    "sweep": Command(
        help="Monte Carlo over uncertain parameters on Dask: percentile bands and sensitivities",
        description=_SWEEP_DESCRIPTION,
        add_arguments=_sweep_arguments,
        run=_run_sweep,
        outputs=(("out", "--out", "folder"),),
    ),
}

_DESCRIPTION = """\
Muscle forces of the human middle finger (FDP, FDS, LU, RI, UI, EDC) for given postures
and external loads, by the inverse chain of Allouch et al. 2014. A problem is described
by a TOML file (format: problems/README.md).
"""

_EPILOG = """\
examples:
  relaxfinger validate problems/table2.toml
  relaxfinger solve problems/table2.toml
  relaxfinger solve problems/closing_opening.toml --json result.json --csv result.csv
  relaxfinger report problems/closing_opening.toml --out reports/closing_opening
  relaxfinger sweep problems/closing_opening.toml --samples 200 --out sweep
  relaxfinger COMMAND --help        (options of one command)

exit status: 0 success; 1 the run completed but some posture is infeasible or failed;
2 bad input or usage.
"""


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line usage error the command line promises:
    ``relaxfinger: error: MESSAGE (see 'relaxfinger COMMAND --help')``, exit status 2."""

    def error(self, message: str):  # noqa: D401 - argparse's hook
        sys.stderr.write(f"{PROG}: error: {message} (see '{self.prog} --help')\n")
        sys.stderr.flush()
        raise SystemExit(EXIT_BAD_INPUT)


def _build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or with ``only`` of that command's arguments alone
    (the others are listed, not built: what a command imports to describe its options
    is then imported only when it runs)."""
    parser = _Parser(
        prog=PROG, description=_DESCRIPTION, epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    sub.required = True
    for name, cmd in COMMANDS.items():
        p = sub.add_parser(name, help=cmd.help, description=cmd.description,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        if only is None or only == name:
            cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run, _parser=p, _outputs=cmd.outputs)
    return parser


def _error(message: str) -> int:
    sys.stderr.write(f"{PROG}: error: {message}\n")
    sys.stderr.flush()
    return EXIT_BAD_INPUT


def main(argv: list[str] | None = None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    given = sys.argv[1:] if argv is None else [str(a) for a in argv]
    command = next((a for a in given if not a.startswith("-")), None)
    parser = _build_parser(command if command in COMMANDS else "")
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:  # named by the command's parser, whose --help lists what it takes
            args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as exc:  # --help, --version, usage errors (argparse exits 2)
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else EXIT_BAD_INPUT)
    # What reproduces the run, for the manifests: the arguments given, not the host's.
    args.command_line = [PROG, *given]
    try:
        check_outputs(args, args._outputs)
        return int(args._run(args))
    except ProblemError as exc:
        return _error(str(exc))
    except CLIError as exc:
        return _error(str(exc))
    except RunError as exc:
        _error(str(exc))
        return EXIT_INCOMPLETE
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        return _error(f"{where}{exc.strerror or exc}")
    except KeyboardInterrupt:
        return _error("interrupted")
    except Exception as exc:  # a bug: one line, not a traceback (RELAXFINGER_TRACEBACK=1 shows it)
        if os.environ.get("RELAXFINGER_TRACEBACK"):
            raise
        _error(f"internal error: {type(exc).__name__}: {exc} (please report it; "
               "RELAXFINGER_TRACEBACK=1 shows where it happened)")
        return EXIT_INCOMPLETE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
