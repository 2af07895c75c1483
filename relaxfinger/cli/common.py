"""What the commands of the command line share: the errors that become exit statuses,
:class:`Command`, the checks of the outputs made before any work, the writers of JSON and
text, the arguments several commands take, the Dask client, and the parser.

Only the standard library and light parts of relaxfinger are imported here: every
command's heavy imports are inside its handler, so ``--help``, ``--version`` and
``validate`` start fast.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn, TextIO

from .. import __version__

PROG = "relaxfinger"
EXIT_OK, EXIT_INCOMPLETE, EXIT_BAD_INPUT = 0, 1, 2

#: With more postures than this, ``validate`` and ``solve`` print the first and last few only.
SHOW_ALL_UP_TO = 10
SHOW_HEAD = SHOW_TAIL = 3


class CLIError(Exception):
    """Bad input or usage found by a command handler: exit 2 with this message."""


class RunError(Exception):
    """The run could not be carried out (e.g. an unreachable Dask scheduler): exit 1
    with this message."""


#: What a command writes, checked before any work: (argument, option, "folder" or "file").
Output = tuple[str, str, str]


@dataclass(frozen=True)
class Command:
    """One subcommand: ``add_arguments(parser)`` declares its options; ``run(args)``
    does the work and returns the exit status."""

    help: str
    description: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    #: What the command writes, checked before any work.
    outputs: tuple[Output, ...] = ()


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


def _existing_base(folder: Path, option: str, given: str) -> Path:
    """The nearest existing ancestor of ``folder`` (or itself), which must be a directory."""
    base = _nearest_existing(folder)
    if not base.is_dir():
        raise CLIError(f"{option} {given}: {base} is not a directory")
    return base


def _probe_writable(folder: Path, option: str, given: str) -> None:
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
    _probe_writable(_existing_base(out.parent, option, given), option, given)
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
        _existing_base(parent, option, given)
        raise CLIError(f"{option} {given}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise CLIError(f"{option} {given}: {parent} is not a directory")
    if path.exists():
        if not os.access(path, os.W_OK):
            raise CLIError(f"{option} {given}: cannot write the file (permission denied or read-only)")
    else:
        _probe_writable(parent, option, given)


def check_outputs(args: argparse.Namespace, outputs: tuple[Output, ...]) -> None:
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
        what = (f"{c['infeasible'] + c['failed']} {of} without an answer "
                f"({c['infeasible']} infeasible, {c['failed']} failed)")
    else:
        what = f"{c['infeasible'] or c['failed']} {of} {'infeasible' if c['infeasible'] else 'failed'}"
    return f"{PROG}: {what} (first: posture {first.index}: {first.message})"


def say(line: str) -> None:
    """Write one line to standard error at once."""
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


@contextlib.contextmanager
def solver_output_to_stderr() -> Iterator[None]:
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


# --------------------------------------------------------------------------- arguments


def problem_argument(p: argparse.ArgumentParser) -> None:
    """The problem file, the first argument of every command but compare."""
    p.add_argument("problem", metavar="PROBLEM.toml", help="problem file (format: problems/README.md)")


def json_argument(p: argparse.ArgumentParser, what: str) -> None:
    """``--json OUT``: ``what`` as JSON to a file or standard output."""
    p.add_argument("--json", metavar="OUT", default=None,
                   help=f"also write {what} as JSON to OUT; '-' writes it to standard output "
                        "(nothing else then goes there; the readable text goes to standard error)")


#: The output of a command that writes a folder (``--out DIR``), checked before any work.
OUT_FOLDER: Output = ("out", "--out", "folder")


def out_folder_argument(p: argparse.ArgumentParser, what: str) -> None:
    """``--out DIR``, the folder a command writes ``what`` into (its check: :data:`OUT_FOLDER`)."""
    p.add_argument("--out", required=True, metavar="DIR", help=f"folder to write {what} into (created)")


def method_argument(p: argparse.ArgumentParser) -> None:
    """``--method M`` of solve and report."""
    p.add_argument("--method", default=None, metavar="M",
                   help="alternating (default), lifted, slsqp, ipopt; [solver] method of the file otherwise")


def quiet_argument(p: argparse.ArgumentParser, what: str = "no progress bar and no summary line") -> None:
    """``--quiet``: ``what`` the command then leaves out."""
    p.add_argument("--quiet", action="store_true", help=what)


def method_and_options(problem, args: argparse.Namespace, overrides: dict[str, Any]):
    """The method (``--method``, else the file's ``[solver] method``, else alternating) and
    its Options (the file's ``[solver]`` table, then ``overrides``), names checked."""
    from ..pipeline import UsageError, check_names, solver_options_from

    method = args.method or problem.solver.get("method") or "alternating"
    try:
        options = solver_options_from(problem, overrides)
        options.progress = not args.quiet and problem.n > 1
        check_names(method, options.qp_solver)
    except UsageError as exc:
        raise CLIError(str(exc)) from None
    return method, options


def check_qp_solver(qp_solver: str) -> None:
    """Raise :class:`CLIError` unless ``qp_solver`` is a QP solver the alternating method can use."""
    from ..pipeline import UsageError, check_names

    try:
        check_names("alternating", qp_solver)
    except UsageError as exc:
        raise CLIError(str(exc)) from None


# --------------------------------------------------------------------------- Dask


def dask_arguments(p: argparse.ArgumentParser, what: str, default: str) -> None:
    """``--scheduler``, ``--workers`` and ``--connect-timeout`` of a command that runs ``what`` on Dask."""
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help=f"address of a running Dask scheduler to run {what} on, e.g. tcp://10.0.0.5:8786 "
                        f"(default: {default})")
    p.add_argument("--workers", type=int, default=None, metavar="K",
                   help="worker processes of a local Dask cluster started for the run"
                        + (" (default: one per CPU)" if default != "this process" else "")
                        + "; 0: in this process, no Dask")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="SECONDS",
                   help="how long to wait for the scheduler and a first worker (default 10)")


def check_dask_options(args: argparse.Namespace) -> None:
    """Raise :class:`CLIError` for Dask options that contradict each other or are out of range."""
    if args.workers is not None and args.workers < 0:
        raise CLIError(f"--workers must be 0 or more, got {args.workers}")
    if args.scheduler is not None and args.workers is not None:
        raise CLIError("--workers sets up the local cluster; with --scheduler the cluster's own workers run")
    if not (math.isfinite(args.connect_timeout) and args.connect_timeout > 0):
        raise CLIError(f"--connect-timeout must be a positive number of seconds, got {args.connect_timeout}")


def dask_client(args: argparse.Namespace, stack: contextlib.ExitStack):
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
    from ..io.stops import unbroken
    from ..studies.sweep import local_cluster

    if args.scheduler is None:
        import tempfile

        import dask

        workers = args.workers or os.cpu_count() or 1
        # The cluster's scratch files (Dask's lock files, spilled data) go with the run,
        # also with one stopped by a signal.
        scratch = stack.enter_context(tempfile.TemporaryDirectory(prefix="relaxfinger-dask-",
                                                                  ignore_cleanup_errors=True))
        stack.enter_context(dask.config.set({"temporary-directory": scratch}))
        with unbroken():  # a signal now takes effect once the cluster is there to be closed
            cluster = stack.enter_context(local_cluster(workers))
            client = stack.enter_context(distributed.Client(cluster))
        return client, f"a local Dask cluster of {workers} worker process(es)", workers
    client, workers = _scheduler_client(distributed, args.scheduler, args.connect_timeout, stack)
    return client, f"the Dask scheduler at {args.scheduler} ({workers} workers at the start)", workers


def _scheduler_client(distributed, address: str, wait: float, stack: contextlib.ExitStack):
    """A client of the running scheduler at ``address`` with at least one worker, all of
    this relaxfinger version, and their number. :class:`RunError` unless each step is
    done within about ``wait`` seconds (twice that for a scheduler that stops answering
    half-way), or if what answers is no Dask scheduler."""
    from ..studies.sweep import check_workers

    at = f"the Dask scheduler at {address}"
    quiet = f"cannot connect to {at} within {wait:g} s: it accepts connections but does not answer"
    try:
        _greet(distributed, address, wait)
        client = _within(2 * wait, lambda: distributed.Client(address, timeout=wait), quiet)
    except ValueError as exc:  # not an address at all
        raise CLIError(f"--scheduler {address!r}: {exc}") from None
    except RunError:
        raise
    except TimeoutError:  # before OSError, of which it is one
        raise RunError(quiet) from None
    except OSError as exc:  # refused or timed out
        raise RunError(f"cannot connect to {at} within {wait:g} s: {exc}") from None
    except Exception as exc:  # something answers there, but not a Dask scheduler
        raise RunError(f"cannot connect to {at}: what answers there does not speak Dask's protocol "
                       f"({type(exc).__name__})") from None
    stack.enter_context(client)
    try:
        _within(2 * wait, lambda: client.wait_for_workers(1, timeout=wait),
                f"{at} stopped answering (waited {2 * wait:g} s for a first worker)")
    except RunError:
        raise
    except Exception:
        raise RunError(f"{at} has no workers (waited {wait:g} s)") from None
    try:
        return client, _within(2 * wait, lambda: check_workers(client),
                               f"{at}: its workers did not say which relaxfinger they run within {2 * wait:g} s")
    except RuntimeError as exc:
        raise RunError(f"{at}: {exc}") from None


def _greet(distributed, address: str, wait: float) -> None:
    """Open one connection to the scheduler at ``address`` and exchange Dask's greeting,
    within ``wait`` seconds (TimeoutError if it does not answer). Dask bounds the TCP
    connection by its timeout but then waits for the greeting with no deadline: a port
    that accepts and never answers (a dead remote behind ``ssh -L``) would hold the run."""
    import asyncio

    async def greet() -> None:
        args = distributed.Security().get_connection_args("client")
        comm = await asyncio.wait_for(distributed.comm.connect(address, timeout=wait, **args), wait + 0.5)
        await comm.close()

    asyncio.run(greet())


def _within(seconds: float, call: Callable[[], Any], silent: str) -> Any:
    """``call()``'s result (or its exception) if it comes within ``seconds``, else
    :class:`RunError` with the message ``silent``. The call runs in a thread of its own,
    left to the end of the process if it never returns: distributed's blocking calls have
    steps without a deadline, and cannot be cancelled from outside."""
    import concurrent.futures
    import threading

    done: concurrent.futures.Future = concurrent.futures.Future()

    def run() -> None:
        try:
            done.set_result(call())
        except BaseException as exc:
            done.set_exception(exc)

    threading.Thread(target=run, name="relaxfinger-dask-connect", daemon=True).start()
    try:
        return done.result(seconds)
    except concurrent.futures.TimeoutError:
        if done.done():  # the call's own TimeoutError, which is the same class
            raise
        raise RunError(silent) from None


# --------------------------------------------------------------------------- the parser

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


class Parser(argparse.ArgumentParser):
    """argparse with the one-line usage error the command line promises:
    ``relaxfinger: error: MESSAGE (see 'relaxfinger COMMAND --help')``, exit status 2."""

    def error(self, message: str) -> NoReturn:
        """Write the one-line usage error and exit with status 2."""
        sys.stderr.write(f"{PROG}: error: {message} (see '{self.prog} --help')\n")
        sys.stderr.flush()
        raise SystemExit(EXIT_BAD_INPUT)


def build_parser(commands: Mapping[str, Command], only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command of ``commands``, or with ``only`` of that command's
    arguments alone (the others are listed, not built: what a command imports to
    describe its options is then imported only when it runs)."""
    parser = Parser(
        prog=PROG, description=_DESCRIPTION, epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    sub.required = True
    for name, cmd in commands.items():
        p = sub.add_parser(name, help=cmd.help, description=cmd.description,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        if only is None or only == name:
            cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run, _parser=p, _outputs=cmd.outputs)
    return parser


def error_line(message: str) -> int:
    """Write ``relaxfinger: error: MESSAGE`` to standard error; returns exit status 2."""
    sys.stderr.write(f"{PROG}: error: {message}\n")
    sys.stderr.flush()
    return EXIT_BAD_INPUT
