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
import errno
import math
import os
import stat
import sys
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn, TextIO

from .. import __version__
from ..methods import DEFAULT_METHOD, method_list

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

#: What a command reads, which none of its outputs may be: (argument, what it is in a
#: message, "problem" — a problem file, with the files it names — or "file").
Input = tuple[str, str, str]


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
    #: What the command reads: no output may be one of them.
    inputs: tuple[Input, ...] = ()
    #: The names (shell patterns) of the files the command writes into its output folder.
    writes: tuple[str, ...] = ()


# --------------------------------------------------------------------------- output helpers


def write_json(doc: Any, dest: str) -> None:
    """Write ``doc`` as JSON to the file ``dest``, or to stdout when ``dest`` is ``-``.
    An OSError (e.g. a missing directory) propagates and becomes exit status 2."""
    from ..results import json_text  # numpy: not at start-up

    write_text(json_text(doc) + "\n", dest)


def write_text(text: str, dest: str) -> None:
    """Write ``text`` to the file ``dest`` as every output is written (regular files
    whole under a temporary name, the rest in place: :func:`relaxfinger.io.stream.destination`),
    or to stdout when ``dest`` is ``-``."""
    if dest == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        from ..io.stream import write_file

        write_file(dest, text)


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest ancestor that exists (the folder a new path is made in)."""
    path = Path(os.path.abspath(path))
    while not _exists(path) and path != path.parent:
        path = path.parent
    return path


def _exists(path) -> bool:
    """Whether ``path`` exists (a name too long for the file system does not)."""
    try:
        os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return False
    except OSError as exc:
        if exc.errno == errno.ENAMETOOLONG:
            return False
        raise
    return True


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

    from ..io.stops import unbroken

    try:
        with unbroken():  # a stop between making the probe and removing it would leave it behind
            os.rmdir(tempfile.mkdtemp(dir=folder, prefix=".relaxfinger-probe-"))
    except OSError as exc:
        raise CLIError(f"{option} {given}: cannot write in {folder} ({exc.strerror or exc})") from None


def name_max(folder) -> int:
    """The longest file name (bytes) the file system of ``folder`` takes."""
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def check_names_fit(given: str, option: str, names, why: str = "", folder: str | None = None) -> None:
    """Before any work: each of ``names``, to be made in ``folder`` (default: the folder
    ``given``, the path in messages) or in its nearest existing ancestor, is no longer
    than the file system allows."""
    limit = name_max(_nearest_existing(Path(given if folder is None else folder)))
    for name in names:
        size = len(os.fsencode(name))
        if size > limit:
            shown = name if len(name) <= 60 else f"{name[:28]}…{name[-28:]}"
            raise CLIError(f"{option} {given}: the name {shown} is {size} bytes long, more than the {limit} "
                           f"the file system allows{why}")


def check_output_folder(given: str, option: str = "--out") -> None:
    """Before any work: the folder ``given`` can be created (or exists) and written into,
    and so can its parent (the files are staged beside it and moved in at the end).
    Raises :class:`CLIError` naming the user's path."""
    out = Path(given)
    if _exists(out) and not out.is_dir():
        raise CLIError(f"{option} {given}: exists and is not a directory")
    base = _existing_base(out.parent, option, given)
    new = Path(os.path.abspath(out)).relative_to(_nearest_existing(out)).parts
    check_names_fit(given, option, new)
    _probe_writable(base, option, given)
    if out.is_dir():
        _probe_writable(out, option, given)


def check_output_file(given: str | None, option: str) -> None:
    """Before any work: the file ``given`` (``-`` is standard output) can be written:
    in place (a device, a pipe, a file descriptor's path) it opens for writing without
    being truncated; else (a file, new or regular, or a symlink's target) its folder
    exists and is writable, its name fits, and it is not itself a folder."""
    if given is None or given == "-":
        return
    from ..io.stream import destination

    target, in_place = destination(given)
    try:
        mode = os.stat(target).st_mode if _exists(target) else None
    except OSError as exc:  # e.g. a loop of symlinks
        raise CLIError(f"{option} {given}: {exc.strerror or exc}") from None
    if mode is not None and stat.S_ISDIR(mode):
        raise CLIError(f"{option} {given}: is a directory, expected a file name")
    if in_place:
        _probe_in_place(given, option, mode)
        return
    path = Path(target)
    parent = path.parent
    if not _exists(parent):
        _existing_base(parent, option, given)
        raise CLIError(f"{option} {given}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise CLIError(f"{option} {given}: {parent} is not a directory")
    check_names_fit(given, option, [path.name], folder=str(parent))
    if mode is not None:
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND))
        except OSError as exc:
            raise CLIError(f"{option} {given}: cannot write the file ({exc.strerror or exc})") from None
    _probe_writable(parent, option, given)


def _probe_in_place(given: str, option: str, mode: int | None) -> None:
    """Before any work: what is written in place (a device, a pipe, a path through
    /proc) takes writing. A FIFO is not opened (that would wait for a reader, or end the
    input of the one there); the rest is opened without truncation and written nothing,
    which fails where it would fail (``/proc/version``)."""
    what = {stat.S_ISSOCK: "a socket", stat.S_ISBLK: "a block device (a disk)"}
    for test, name in what.items():
        if mode is not None and test(mode):
            raise CLIError(f"{option} {given}: is {name}; relaxfinger writes files, character devices and pipes")
    if mode is not None and stat.S_ISFIFO(mode):
        if not os.access(given, os.W_OK):
            raise CLIError(f"{option} {given}: cannot write the pipe (permission denied)")
        return
    try:
        fd = os.open(given, os.O_WRONLY | os.O_APPEND | os.O_NONBLOCK | os.O_NOCTTY)
        try:
            os.write(fd, b"")
        finally:
            os.close(fd)
    except OSError as exc:
        raise CLIError(f"{option} {given}: cannot write it ({exc.strerror or exc})") from None


def check_no_empty_values(args: argparse.Namespace) -> None:
    """Before any work: no argument is an empty (or blank) string, which a command would
    take as "not given" and silently leave out (``--json ''`` writing nothing)."""
    for action in args._parser._actions:
        given = getattr(args, action.dest, None)
        for value in given if isinstance(given, list) else [given]:
            if isinstance(value, str) and not value.strip():
                name = action.option_strings[0] if action.option_strings else action.metavar or action.dest
                raise CLIError(f"{name}: expected a value, got {value!r}")


def check_outputs(args: argparse.Namespace, outputs: tuple[Output, ...]) -> None:
    """The one check of every command's outputs, before any work: each folder or file
    it will write can be written (a mistake found at the end would lose the run),
    standard output takes one of them at most, no two are the same file, and none is
    one of the command's inputs (``args._inputs``; for a folder: none of the files it
    writes there, ``args._writes``)."""
    given: list[tuple[str, str, str]] = [(getattr(args, dest), option, kind) for dest, option, kind in outputs
                                         if getattr(args, dest, None) is not None]
    stdout = [option for value, option, kind in given if value == "-" and kind == "file"]
    if len(stdout) > 1:
        raise CLIError(f"{_and(stdout)} {'both' if len(stdout) == 2 else 'all'} write to stdout ('-'): "
                       "it takes one output at most")
    for value, option, kind in given:
        (check_output_folder if kind == "folder" else check_output_file)(value, option)
    _check_distinct(given)
    inputs = list(_inputs(args))
    for value, option, kind in given:
        if kind == "folder":
            _check_folder_inputs(value, option, inputs, getattr(args, "_writes", ()))
            continue
        for path, what in inputs:
            if _same_file(value, path):
                raise CLIError(f"{option} {value}: is {what}, an input of the command; relaxfinger never writes "
                               "over its inputs")


def _and(names: list[str]) -> str:
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} and {names[-1]}"


def _identity(path: str):
    """What tells two spellings of one file apart from two files: the device and inode
    of what exists (``-``: standard output's), else the resolved path; None for
    ``/dev/null``, which takes any number of outputs."""
    try:
        st = os.fstat(1) if path == "-" else os.stat(path)
    except OSError:
        return ("new", os.path.realpath(path)) if path != "-" else ("stdout",)
    null = os.stat(os.devnull)
    if stat.S_ISCHR(st.st_mode) and st.st_rdev == null.st_rdev:  # /dev/null or a node of it
        return None
    return ("file", st.st_dev, st.st_ino)


def _same_file(a: str, b: str) -> bool:
    key = _identity(a)
    return key is not None and key == _identity(b)


def _check_distinct(given: list[tuple[str, str, str]]) -> None:
    """No two outputs are the same file, however spelled (``./X``, a symlink, a hard link)."""
    seen: dict[Any, tuple[str, str]] = {}
    for value, option, _ in given:
        key = _identity(value)
        if key is None:
            continue
        if key in seen:
            first, where = seen[key]
            raise CLIError(f"{first} {where} and {option} {value} are the same file: each output needs its own")
        seen[key] = (option, value)


def _inputs(args: argparse.Namespace) -> Iterator[tuple[str, str]]:
    """The files the command reads (path, what it is): its arguments, and the files a
    problem file names (a .mot motion, a moment-arm table, OpenSim's files)."""
    for dest, option, kind in getattr(args, "_inputs", ()):
        value = getattr(args, dest, None)
        for path in [] if value is None else value if isinstance(value, list) else [value]:
            yield path, option
            if kind == "problem":
                for named, key in problem_files(path):
                    yield named, f"{key} of {path}"


def problem_files(path: str) -> list[tuple[str, str]]:
    """The files the problem file ``path`` names, with their keys (none where it cannot
    be read: loading it says why)."""
    import tomllib

    from ..io.geometry import GeometryError, split_geometry

    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    base = Path(path).parent
    files = []
    mot = data.get("postures", {}).get("mot") if isinstance(data.get("postures"), dict) else None
    if isinstance(mot, dict) and isinstance(mot.get("file"), str):
        files.append((str(base / mot["file"]), "postures.mot.file"))
    try:
        _, spec = split_geometry(path, data.get("model"))
    except GeometryError:
        spec = None
    if spec is not None and spec.kind == "table":
        files.append((str(spec.base / spec.table), "model.moment_arms.table"))
    if spec is not None and spec.kind == "opensim" and spec.files:
        files += [(str(spec.base / f), f"model.moment_arms.opensim.{j}") for j, f in spec.files.items()]
    return files


def _check_folder_inputs(given: str, option: str, inputs: list[tuple[str, str]], writes) -> None:
    """The files of the folder ``given`` that the command will write (by the names
    ``writes``) are none of its inputs, and regular files or new (a symlink to one is
    followed)."""
    import fnmatch

    if not os.path.isdir(given):
        return
    for name in sorted(os.listdir(given)):
        if not any(fnmatch.fnmatchcase(name, pattern) for pattern in writes):
            continue
        there = os.path.join(given, name)
        for path, what in inputs:
            if _same_file(there, path):
                raise CLIError(f"{option} {given}: it would write {name} over {path}, {what}, an input of the "
                               "command; relaxfinger never writes over its inputs")
        if os.path.exists(there) and not os.path.isfile(there):
            raise CLIError(f"{option} {given}: {there} exists and is not a regular file (relaxfinger would "
                           "write its own there)")


def human_stream(args: argparse.Namespace) -> TextIO:
    """Where human-readable text goes: stderr when one of the command's outputs goes to
    stdout (``--json -``, ``--csv -``, ``--json /dev/stdout``, …), so stdout holds only
    that; otherwise stdout."""
    given = [getattr(args, dest, None) for dest, _, kind in getattr(args, "_outputs", ()) if kind == "file"]
    to_stdout = any(value == "-" or _same_file(value, "-") for value in given if value is not None)
    return sys.stderr if to_stdout else sys.stdout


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


#: The problem file as an input of a command (with the files it names): no output may be one.
PROBLEM_INPUT: Input = ("problem", "the problem file", "problem")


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


#: The figures a command writes into its folder (each as PNG, SVG and PDF).
FIGURE_FILES = ("fig_*.png", "fig_*.svg", "fig_*.pdf")


def out_folder_argument(p: argparse.ArgumentParser, what: str) -> None:
    """``--out DIR``, the folder a command writes ``what`` into (its check: :data:`OUT_FOLDER`)."""
    p.add_argument("--out", required=True, metavar="DIR", help=f"folder to write {what} into (created)")


def method_argument(p: argparse.ArgumentParser) -> None:
    """``--method M`` of solve and report."""
    p.add_argument("--method", default=None, metavar="M",
                   help=f"{method_list()}; [solver] method of the file otherwise")


def quiet_argument(p: argparse.ArgumentParser, what: str = "no progress bar and no summary line") -> None:
    """``--quiet``: ``what`` the command then leaves out."""
    p.add_argument("--quiet", action="store_true", help=what)


def method_and_options(problem, args: argparse.Namespace, overrides: dict[str, Any]):
    """The method (``--method``, else the file's ``[solver] method``, else alternating) and
    its Options (the file's ``[solver]`` table, then ``overrides``), names checked."""
    from ..pipeline import UsageError, check_names, solver_options_from

    method = args.method or problem.solver.get("method") or DEFAULT_METHOD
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
    from ..io.stops import entered, unbroken
    from ..studies.sweep import local_cluster

    if args.scheduler is None:
        import tempfile

        import dask

        workers = args.workers or os.cpu_count() or 1
        # The cluster's scratch files (Dask's lock files, spilled data) go with the run,
        # also with one stopped by a signal.
        scratch = entered(stack, lambda: tempfile.TemporaryDirectory(prefix="relaxfinger-dask-",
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
        p.set_defaults(_run=cmd.run, _parser=p, _outputs=cmd.outputs, _inputs=cmd.inputs, _writes=cmd.writes)
    return parser


def error_line(message: str) -> int:
    """Write ``relaxfinger: error: MESSAGE`` to standard error; returns exit status 2."""
    sys.stderr.write(f"{PROG}: error: {message}\n")
    sys.stderr.flush()
    return EXIT_BAD_INPUT
