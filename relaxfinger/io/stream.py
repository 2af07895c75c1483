"""Writers of the result document and the tidy CSV that take the answers chunk by
chunk (:func:`relaxfinger.pipeline.solve`'s ``on_chunk``), so a long trial reaches the
disk as it is solved and never sits whole in memory as text or as dicts.

The bytes are those of ``json.dumps(result.to_json(), indent=2)`` and of
:meth:`~relaxfinger.results.SolveResult.to_csv`. A regular file is written beside its
destination (beside a symlink's target) and moved there when complete: a run that stops
half-way leaves no half-written document under the name given. Standard output (``-``),
devices, pipes and file descriptors' paths (``/dev/fd/N``) are written in place as the
run goes, never replaced (:func:`destination`; docs/contract.md, "Where relaxfinger
writes").

:func:`in_background` moves the writers of a run of several chunks into a process of
their own (:class:`WriterProcess`), so a chunk is formatted and written on the other
core while the next one is solved."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import signal
import stat
import sys
from pathlib import Path

from ..results import CSV_HEADER, json_text
from .stops import Stopped, stops_raised, unbroken

#: What stands for the posture list while the document around it is laid out.
_SLOT = "\x00postures"


class _Output:
    """A text destination (:func:`destination`): a regular file written under a
    temporary name beside it (beside a symlink's target) and moved into place by
    :meth:`commit`; a device, a pipe or a file descriptor's path written in place; or
    standard output (``-``). An error names the destination as given, never the
    temporary name."""

    def __init__(self, dest: str):
        self.dest = dest
        self.tmp: Path | None = None
        if dest == "-":
            self.fh, self.target = _stdout(), dest
            return
        self.target, in_place = destination(dest)
        if not in_place:
            self.tmp = Path(partial_name(self.target))
        try:
            self.fh = open(self.tmp or dest, "w", encoding="utf-8")
        except OSError as exc:
            raise _named(exc, dest) from None

    def write(self, text: str) -> None:
        """Write ``text`` after what was written."""
        try:
            self.fh.write(text)
        except OSError as exc:
            raise _named(exc, self.dest) from None

    def commit(self) -> None:
        """Complete the output: flush it, and move a file written under its temporary
        name into place."""
        try:
            if self.tmp is None:
                self.fh.flush()
                if self.fh is not sys.stdout:
                    self.fh.close()
                return
            self.fh.close()
            os.replace(self.tmp, self.target)
        except OSError as exc:
            raise _named(exc, self.dest) from None

    def discard(self) -> None:
        """Drop what was written (a file is left as it was; what went to a device or a
        pipe is gone)."""
        with contextlib.suppress(OSError):  # a full disk or a closed pipe: nothing more to keep
            if self.tmp is not None:
                self.fh.close()
                self.tmp.unlink(missing_ok=True)
            elif self.fh is not sys.stdout:
                self.fh.close()

    @property
    def forkable(self) -> bool:
        """Whether a forked process can write here (not a standard output captured in
        this process, which has no file descriptor)."""
        return self.fh is not sys.stdout


def write_file(dest: str, text: str) -> None:
    """Write ``text`` whole to the file output ``dest`` as :class:`_Output` does (``-``:
    standard output)."""
    out = _Output(dest)
    try:
        out.write(text)
        out.commit()
    except BaseException:
        out.discard()
        raise


def destination(given: str) -> tuple[str, bool]:
    """Where the file output ``given`` is written, and whether in place. In place: what
    exists and is not a regular file (``/dev/null``, a FIFO, a terminal) and what is
    reached through ``/proc`` (``/dev/fd/N`` of a process substitution, ``/dev/stdout``):
    they are never replaced. Else a regular file (or a new one) written beside itself
    and renamed onto itself; for a symlink, onto its target, so the link stays."""
    if _through_proc(given):
        return given, True
    try:
        mode = os.stat(given).st_mode
    except OSError:  # not there yet (or not reachable: opening it says why)
        mode = None
    if mode is not None and not stat.S_ISREG(mode):
        return given, True
    return (os.path.realpath(given) if os.path.islink(given) else given), False


def _through_proc(given: str) -> bool:
    """Whether ``given`` or a symlink it leads through lies in ``/proc`` (a file
    descriptor's link or a file of the kernel's)."""
    path = os.path.abspath(given)
    for _ in range(40):  # the kernel's limit of links followed
        try:
            folder = os.path.realpath(os.path.dirname(path))
            if folder == "/proc" or folder.startswith("/proc/"):
                return True
            path = os.path.join(folder, os.path.basename(path))
            if not os.path.islink(path):
                return False
            path = os.path.join(folder, os.readlink(path))
        except OSError:
            return False
    return False


#: What ends the temporary name of a file written beside its destination.
PARTIAL = ".relaxfinger-partial"


def partial_name(target: str) -> str:
    """The temporary name beside ``target``: ``.NAME.relaxfinger-partial``, or, where
    that would be longer than the file system allows, a digest of the name instead."""
    folder, name = os.path.split(target)
    tmp = f".{name}{PARTIAL}"
    try:
        limit = os.pathconf(folder or ".", "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    if len(os.fsencode(tmp)) > limit:
        tmp = f".{hashlib.sha256(os.fsencode(name)).hexdigest()[:16]}{PARTIAL}"
    return os.path.join(folder, tmp)


def _named(exc: OSError, dest: str) -> OSError:
    """``exc`` naming the destination as the user gave it (not a temporary name)."""
    return OSError(exc.errno, exc.strerror or str(exc), dest)


def _stdout():
    """Standard output as it is now, kept while the numerical libraries' own output is
    sent to standard error (the CLI moves file descriptor 1 during the solve)."""
    sys.stdout.flush()
    try:
        fd = os.dup(sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):  # no real file descriptor (captured in-process)
        return sys.stdout
    return os.fdopen(fd, "w", encoding="utf-8")


class JsonWriter:
    """The result document (docs/contract.md): ``head`` (the keys before ``postures``),
    then each chunk's posture records as they come, then the rest from the result at
    :meth:`finish`. Nothing is written before the first chunk (a run refused at once
    leaves standard output empty)."""

    def __init__(self, dest: str, head: dict):
        self.out = _Output(dest)
        text = _dumps({**head, "postures": _SLOT})
        self.pending = text[:text.index(json.dumps(_SLOT))] + "[\n"

    def write(self, columns) -> None:
        """Write one chunk's answers (a :class:`~relaxfinger.results.PostureColumns`)."""
        records = columns.json_records()
        if records:
            self.out.write(self.pending + ",\n".join(records))
            self.pending = ",\n"

    def finish(self, result) -> None:
        """Write the end of the output and put the file in place."""
        self.end(result)
        self.out.commit()

    def end(self, result) -> None:
        """Write the rest of the document (the keys after ``postures``)."""
        text = _dumps({"postures": _SLOT, **result.json_tail()})
        self.out.write("\n  ]" + text[text.index(json.dumps(_SLOT)) + len(json.dumps(_SLOT)):] + "\n")

    def discard(self) -> None:
        """Drop what was written (the destination is left as it was)."""
        self.out.discard()


class CsvWriter:
    """The tidy CSV: the header at once, each chunk's rows as they come."""

    def __init__(self, dest: str):
        self.out = _Output(dest)
        self.pending = CSV_HEADER

    def write(self, columns) -> None:
        """Write one chunk's answers (a :class:`~relaxfinger.results.PostureColumns`)."""
        self.out.write(self.pending + columns.csv_text())
        self.pending = ""

    def finish(self, result=None) -> None:
        """Write the end of the output and put the file in place."""
        self.out.commit()

    def end(self, result=None) -> None:
        """Write the rest of the output (nothing for the CSV)."""
        pass

    def discard(self) -> None:
        """Drop what was written (the destination is left as it was)."""
        self.out.discard()


def _dumps(doc) -> str:
    return json_text(doc)


class WriterError(RuntimeError):
    """The writer process could not write the run's output (one line, for the user)."""


#: How long a writer process may take to stop once told to, before it is killed.
_GRACE_S = 10.0


class _Finish:
    """The end of the run, as the writer process receives it: the document's tail."""

    def __init__(self, result):
        self.tail = result.json_tail()

    def json_tail(self) -> dict:
        return self.tail


class WriterProcess:
    """``writers`` run in a forked process, fed each chunk's columns through a pipe as
    the pipeline makes them: chunk k is formatted and written while chunk k + 1 is
    solved. The pipe takes a chunk only once the one before it is written, so at most
    two chunks are in flight and a slow disk holds the solve back rather than filling
    memory. The files stay the writers' own (written under their temporary names, moved
    into place at :meth:`finish`); a writer process that fails or dies makes
    :meth:`write` or :meth:`finish` raise :class:`WriterError` with the files discarded,
    and a run that stops (or dies) makes the writer process discard them."""

    def __init__(self, writers: list):
        import multiprocessing  # 7 ms: only for a run of several chunks

        ctx = multiprocessing.get_context("fork")
        self.names = ", ".join(w.out.dest if w.out.dest != "-" else "standard output" for w in writers)
        self._tmp = [w.out.tmp for w in writers if w.out.tmp is not None]
        in_place = [w.out.dest if w.out.dest != "-" else "standard output" for w in writers if w.out.tmp is None]
        self._left = ", ".join(([f"{' and '.join(in_place)} hold{'s' if len(in_place) == 1 else ''} an incomplete "
                                 "document"] if in_place else []) + (["no file was written"] if self._tmp else []))
        chunks_in, self._chunks = ctx.Pipe(duplex=False)
        self._replies, replies_out = ctx.Pipe(duplex=False)
        self.process = ctx.Process(target=_serve, name="relaxfinger-writer", daemon=True,
                                   args=(writers, chunks_in, replies_out, (self._chunks, self._replies)))
        self.process.start()
        for end in (chunks_in, replies_out):  # the child's: its death is then seen here as end of file
            end.close()
        for w in writers:  # nothing was written to them: the child's copies hold the files
            w.out.fh.close()
        self._open = True

    def write(self, columns) -> None:
        """Write one chunk's answers (a :class:`~relaxfinger.results.PostureColumns`)."""
        if self._replies.poll():  # the writer process stopped with a message
            raise self._failure()
        self._send(columns)

    def finish(self, result) -> None:
        """Write the end of the output and put the file in place."""
        self._send(_Finish(result))
        while not self._replies.poll(1.0):
            if not self.process.is_alive():
                break
        reply = self._reply()
        if reply != "done":
            raise self._failure(reply)
        self.process.join(_GRACE_S)
        self._close()

    def discard(self) -> None:
        """Stop the writer process (it discards its files) and make sure the files are gone."""
        if not self._open:
            return
        self._chunks.close()  # end of file: the writer process discards and exits
        self.process.join(_GRACE_S)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(_GRACE_S)
        for tmp in self._tmp:
            tmp.unlink(missing_ok=True)
        self._close()

    def _send(self, message) -> None:
        try:
            self._chunks.send(message)
        except OSError:  # the writer process has gone
            raise self._failure() from None

    def _reply(self):
        try:
            return self._replies.recv()
        except (EOFError, OSError):  # the writer process died without a word
            return None

    def _failure(self, reply=None) -> WriterError:
        if reply is None and self._replies.poll(_GRACE_S):
            reply = self._reply()
        self.discard()
        if reply is None:
            code = self.process.exitcode
            how = (f"killed by {signal.Signals(-code).name}" if code is not None and code < 0 and
                   -code in signal.valid_signals() else f"exit status {code}")
            reply = f"the process writing {self.names} stopped ({how})"
        return WriterError(f"{reply}; {self._left}")

    def _close(self) -> None:
        self._chunks.close()
        self._replies.close()
        self._open = False


def _serve(writers, chunks, replies, parent_ends) -> None:
    """The writer process (:func:`_write_all`). SIGINT is left to the run; SIGTERM and
    SIGHUP, which the whole process group gets from ``timeout`` or a closed terminal,
    make it discard its files and stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # an interrupt is the run's to handle
    for end in parent_ends:  # else the run's death would not end this pipe
        end.close()
    with stops_raised((signal.SIGTERM, signal.SIGHUP)):  # this process's files go with it
        _write_all(writers, chunks, replies)


def _write_all(writers, chunks, replies) -> None:
    """Write each chunk as it comes; at the end commit every file, or on the run's end
    of file (it stopped or died), an error or a signal discard them, and say which."""
    writer = None
    try:
        while (message := _receive(chunks)) is not None:
            if isinstance(message, _Finish):
                with unbroken():  # a signal now would leave one file new and one old
                    for writer in writers:  # every document complete before any is moved into place
                        writer.end(message)
                    for writer in writers:
                        writer.out.commit()
                    replies.send("done")
                return
            for writer in writers:
                writer.write(message)
            del message  # the chunk's columns and text, before the next arrives
        for w in writers:
            w.discard()
    except BaseException as exc:
        for w in writers:
            w.discard()
        try:
            replies.send(_describe(exc, writer))
        except OSError:  # the run has gone too
            pass


def _receive(chunks):
    """The next message from the run, or None at its end of file (it stopped or died)."""
    try:
        return chunks.recv()
    except (EOFError, OSError):
        return None


def _describe(exc: BaseException, writer) -> str:
    dest = "the output" if writer is None else \
        "standard output" if writer.out.dest == "-" else writer.out.dest
    if isinstance(exc, Stopped):
        return f"cannot write {dest}: the process writing it was stopped by {exc}"
    if isinstance(exc, OSError):
        return f"cannot write {dest}: {exc.strerror or exc}"
    return f"cannot write {dest}: {type(exc).__name__}: {exc}"


def in_background(writers: list, n_chunks: int) -> list:
    """``writers`` as one :class:`WriterProcess` where that helps and works: a run of
    several chunks (one chunk has nothing to overlap), on a system that forks, to
    destinations a forked process can write. Else ``writers`` as they are (in process)."""
    if n_chunks < 2 or not writers or not all(w.out.forkable for w in writers):
        return writers
    import multiprocessing

    if "fork" in multiprocessing.get_all_start_methods():
        try:
            return [WriterProcess(writers)]
        except OSError:  # no process to be had: write here, as a run of one chunk does
            pass
        except BaseException:  # e.g. a signal while it starts: its files go (a started process drops its own)
            for w in writers:
                w.discard()
            raise
    return writers
