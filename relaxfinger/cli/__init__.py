"""The ``relaxfinger`` command line (docs/contract.md, "Command line").

Structure, for whoever adds a command: each subcommand is a module of this package
(:mod:`.validate`, :mod:`.solve`, :mod:`.report`, :mod:`.compare`, :mod:`.explain`,
:mod:`.sweep`) with a :class:`~relaxfinger.cli.common.Command` named ``COMMAND`` — a help
line, a description with examples, a function adding its arguments to its sub-parser, a
handler ``run(args) -> int``, and the folders and files it writes, which
:func:`~relaxfinger.cli.common.check_outputs` checks before the handler runs — listed in
:data:`COMMANDS`. :mod:`.common` holds what they share (errors, output checks, argument
helpers, the parser). :func:`main` dispatches and turns
:class:`~relaxfinger.io.problem.ProblemError`, :class:`CLIError` and :class:`OSError` into
exit status 2 with one ``relaxfinger: error: ...`` line on stderr, never a traceback
(any other exception is a bug: one ``internal error`` line, exit status 1).

Exit status: 0 success; 1 the run completed but some posture is infeasible or failed,
or it could not be carried out (:class:`RunError`); 2 bad input or usage, or an
interrupt (SIGINT); 128 + the signal's number for SIGTERM (143) and SIGHUP (129). Each
signal stops the run through the same clean-up (:mod:`relaxfinger.io.stops`): no file
is left half-written and the outputs that existed are left as they were.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys

from ..io.problem import ProblemError
from ..io.stops import Stopped, stop_behind, stops_raised
from . import compare, explain, report, solve, sweep, validate
from .common import (
    EXIT_BAD_INPUT,
    EXIT_INCOMPLETE,
    EXIT_OK,
    PROG,
    CLIError,
    Command,
    RunError,
    build_parser,
    check_no_empty_values,
    check_outputs,
    error_line,
)

__all__ = ["COMMANDS", "EXIT_BAD_INPUT", "EXIT_INCOMPLETE", "EXIT_OK", "PROG", "CLIError", "Command", "RunError",
           "main"]

#: The subcommands, in the order ``--help`` lists them. Add a command by adding an entry.
COMMANDS: dict[str, Command] = {
    "validate": validate.COMMAND,
    "solve": solve.COMMAND,
    "report": report.COMMAND,
    "compare": compare.COMMAND,
    "explain": explain.COMMAND,
    "sweep": sweep.COMMAND,
}


def _build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of :data:`COMMANDS` (:func:`~relaxfinger.cli.common.build_parser`)."""
    return build_parser(COMMANDS, only)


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
    with stops_raised() as stop:  # SIGTERM and SIGHUP clean up as SIGINT does (io.stops)
        try:
            return _dispatch(args, stop)
        except KeyboardInterrupt as exc:  # also one that came while an error was reported
            return _stopped(exc)


def _stopped(exc: KeyboardInterrupt) -> int:
    """The line and the exit status of a run stopped by a signal (its clean-up has run):
    2 for SIGINT, as before; 128 + the number for SIGTERM and SIGHUP, as shells give it."""
    with contextlib.suppress(OSError):  # a closed terminal (SIGHUP) takes no message
        error_line(f"stopped by {exc}" if isinstance(exc, Stopped) else "interrupted")
    return 128 + exc.signum if isinstance(exc, Stopped) else EXIT_BAD_INPUT


def _dispatch(args: argparse.Namespace, stop) -> int:
    """Check the outputs and run the command; every error becomes an exit status, unless
    a stop came first: then the error is what a library made of the stop (``stop``, the
    handler :func:`~relaxfinger.io.stops.stops_raised` gave), and the run was stopped."""
    try:
        check_no_empty_values(args)
        check_outputs(args, args._outputs)
        return int(args._run(args))
    except Exception as exc:
        came = stop.raised or stop_behind(exc)
        if came is not None:
            raise came from None
        return _failed(exc)


def _failed(exc: Exception) -> int:
    """The line and the exit status of a run that raised ``exc``."""
    if isinstance(exc, (ProblemError, CLIError)):
        return error_line(str(exc))
    if isinstance(exc, RunError):
        error_line(str(exc))
        return EXIT_INCOMPLETE
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        return error_line(f"{where}{exc.strerror or exc}")
    if os.environ.get("RELAXFINGER_TRACEBACK"):  # a bug: one line, not a traceback, unless asked
        raise exc
    error_line(f"internal error: {type(exc).__name__}: {exc} (please report it; "
               "RELAXFINGER_TRACEBACK=1 shows where it happened)")
    return EXIT_INCOMPLETE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
