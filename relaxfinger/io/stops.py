"""The signals that stop a run: SIGINT (Ctrl-C), and SIGTERM and SIGHUP (what ``timeout``,
a batch scheduler and a closed terminal send, often to the whole process group).

Python turns SIGINT into :class:`KeyboardInterrupt` and lets the other two end the
process at once, skipping every clean-up: a file written under its temporary name and a
staging folder would stay behind. :func:`stops_raised` makes the three alike: each raises
in the main thread (:class:`KeyboardInterrupt` for SIGINT, :class:`Stopped` for the
others, a subclass of it), so the clean-up of an interrupted run runs for all of them,
and the signals that follow the first are ignored while it runs (one whose exception
Python drops, in a finaliser, is sent again). The block is given the handler, whose
:attr:`~_FirstStop.raised` says whether a stop came: a library may turn the stop's
exception into its own error (pybind11 raises ``ImportError('initialization failed')``
from one raised while its module initialises), and the stop still wins over that error;
:func:`stop_behind` finds one among an error's causes. :func:`unbroken` holds
a signal back during a step that must not be cut in two (moving finished files into
place) and delivers it when the step is done.

A signal the process was started ignoring (``nohup``, a background job's SIGINT) stays
ignored.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import ContextManager, TypeVar

_T = TypeVar("_T")

#: The signals that stop a run, as this system has them.
STOP_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


class Stopped(KeyboardInterrupt):
    """A SIGTERM or SIGHUP, raised where the run is (as SIGINT raises KeyboardInterrupt)."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(signal.Signals(signum).name)


class _FirstStop:
    """The handler of the stop signals: the first one raises, the ones after it are
    ignored, so that the clean-up the first started runs to its end.

    Python drops an exception raised in a finaliser or a weak reference's callback (as
    during an import): it only prints it. :meth:`dropped`, the ``sys.unraisablehook``
    of the block, sees its own exception dropped and sends the signal again, from a
    thread a moment later, so that it stops the run where the run is."""

    def __init__(self) -> None:
        self.stopping = False
        #: The exception the first stop raised (None: no stop has come).
        self.raised: KeyboardInterrupt | None = None

    def __call__(self, signum: int, frame) -> None:
        if self.stopping:
            return
        self.stopping = True
        self.raised = KeyboardInterrupt() if signum == signal.SIGINT else Stopped(signum)
        raise self.raised

    def dropped(self, unraisable, previous) -> None:
        exc = unraisable.exc_value
        if self.raised is None or exc is not self.raised:
            previous(unraisable)
            return
        signum = exc.signum if isinstance(exc, Stopped) else signal.SIGINT
        self.raised = None
        self.stopping = False
        # Not from here: a handler run inside this hook would be dropped too.
        threading.Thread(target=_send_later, args=(signum,), daemon=True).start()


def _send_later(signum: int) -> None:
    time.sleep(0.01)
    os.kill(os.getpid(), signum)


def _handled(signals) -> list[signal.Signals]:
    """Of ``signals``, those this process may handle: not ignored since its start, and
    only in the main thread (the one Python runs handlers in)."""
    if threading.current_thread() is not threading.main_thread():
        return []
    return [s for s in signals if signal.getsignal(s) not in (signal.SIG_IGN, None)]


@contextlib.contextmanager
def _handlers(signals, handler) -> Iterator[dict]:
    """``handler`` for ``signals`` during the block; the previous handlers, by signal,
    are given to the block and put back after it."""
    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield previous
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@contextlib.contextmanager
def stops_raised(signals=STOP_SIGNALS) -> Iterator[_FirstStop]:
    """During the block, the first of ``signals`` raises in the main thread (see the
    module's description) and later ones are ignored; the handlers before it are put
    back after it. The block is given the handler (its ``raised``: the stop that came)."""
    first = _FirstStop()
    handled = _handled(signals)
    previous_hook = sys.unraisablehook
    if handled:
        sys.unraisablehook = lambda unraisable: first.dropped(unraisable, previous_hook)
    try:
        with _handlers(handled, first):
            try:
                yield first
            finally:
                first.stopping = True  # one that comes now has nothing left to stop
    finally:
        if handled:
            sys.unraisablehook = previous_hook


def stop_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The stop (a :class:`KeyboardInterrupt`, :class:`Stopped` among them) that ``exc``
    is or that caused it, through its ``__cause__`` and ``__context__``; None if none did."""
    seen: set[int] = set()
    at: BaseException | None = exc
    while at is not None and id(at) not in seen:
        if isinstance(at, KeyboardInterrupt):
            return at
        seen.add(id(at))
        at = at.__cause__ or at.__context__
    return None


@contextlib.contextmanager
def unbroken() -> Iterator[None]:
    """A step no stop signal cuts in two: a signal that comes during the block is
    handled as it would have been, once the block is done."""
    came: list[int] = []
    try:
        with _handlers(_handled(STOP_SIGNALS), lambda signum, frame: came.append(signum)) as previous:
            yield
    finally:
        if came:  # also when the step failed: the signal is not lost
            handler = previous[signal.Signals(came[0])]
            if callable(handler):
                handler(came[0], None)
            else:  # SIG_DFL: what the system does with it
                signal.raise_signal(came[0])


def entered(stack: contextlib.ExitStack, make: Callable[[], ContextManager[_T]]) -> _T:
    """``stack.enter_context(make())`` with the stop signals held until ``stack`` owns
    what ``make`` made: a stop that came between making a temporary folder and owning it
    would leave the folder behind. A stop held here is delivered once it is owned, so
    the stack's clean-up removes it."""
    with unbroken():
        return stack.enter_context(make())
