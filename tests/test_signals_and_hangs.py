"""What stops a run from outside: SIGINT, SIGTERM and SIGHUP sent to a command's whole
process group (as Ctrl-C, ``timeout`` and a closed terminal do) leave no half-written
file or staging folder and the outputs that existed as they were, and exit with one
line; and a Dask scheduler address where something accepts connections but never
answers (or answers another protocol) ends the run within about --connect-timeout, as a
refused port does."""

from __future__ import annotations

import asyncio
import contextlib
import http.server
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from cli_cases import run

from relaxfinger.cli import main
from relaxfinger.io.stops import Stopped, entered, stop_behind, stops_raised, unbroken

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = str(ROOT / "problems" / "table2.toml")
POSIX = pytest.mark.skipif(not hasattr(signal, "SIGHUP") or not Path("/proc/self").exists(),
                           reason="POSIX signals and /proc")


def _trajectory(folder: Path, n: int) -> Path:
    path = folder / f"traj{n}.toml"
    path.write_text(f'name = "traj{n}"\n[postures]\ntrajectory = {{ kind = "closing_opening", n = {n}, '
                    'max_flexion_deg = [70, 100, 80] }\n[load]\nkind = "fingertip"\nforce = [0.0, 5.0]\n')
    return path


def _start(*argv: str, cwd: Path, env: dict | None = None) -> subprocess.Popen:
    """``relaxfinger ARGV`` in a process group of its own (the group is what gets the signal)."""
    return subprocess.Popen([sys.executable, "-m", "relaxfinger", *argv], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, **(env or {})})


def _wait_for(proc: subprocess.Popen, seen, what: str, timeout_s: float = 240.0) -> None:
    """Poll until ``seen()`` while ``proc`` runs."""
    deadline = time.monotonic() + timeout_s
    while not seen():
        assert proc.poll() is None, f"ended before {what}: {proc.communicate()}"
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.01)


def _listing(folder: Path) -> dict[str, bytes]:
    """Every file and folder under ``folder`` with its bytes (folders: b"/")."""
    return {str(p.relative_to(folder)): (b"/" if p.is_dir() else p.read_bytes()) for p in sorted(folder.rglob("*"))}


def _stopped(proc: subprocess.Popen, sig: int, group: bool = True) -> tuple[int, list[str], float]:
    """Send ``sig`` (to the whole group); (exit status, the lines on stderr, seconds to exit)."""
    t0 = time.monotonic()
    (os.killpg if group else os.kill)(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err.splitlines(), time.monotonic() - t0


def _expected(sig: int) -> tuple[int, str]:
    """The exit status and the line of a run stopped by ``sig``."""
    if sig == signal.SIGINT:
        return 2, "relaxfinger: error: interrupted"
    return 128 + sig, f"relaxfinger: error: stopped by {signal.Signals(sig).name}"


# --------------------------------------------------------------------------- in process


@POSIX
def test_main_puts_the_signal_handlers_back():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    assert main(["validate", TABLE2]) == 0
    assert {s: signal.getsignal(s) for s in before} == before


@POSIX
def test_a_stop_raises_once_and_waits_for_an_unbroken_step():
    """The first SIGTERM raises Stopped; inside unbroken() it waits for the step's end;
    one that comes while stopping is ignored."""
    done = []
    with pytest.raises(Stopped) as caught, stops_raised():
        with unbroken():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # the handler has run: the signal is held
            done.append("step")
        time.sleep(1)
    assert done == ["step"] and caught.value.signum == signal.SIGTERM and str(caught.value) == "SIGTERM"
    with stops_raised():
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
        os.kill(os.getpid(), signal.SIGHUP)  # the run is stopping: ignored
        time.sleep(0.05)
    assert signal.getsignal(signal.SIGHUP) is signal.SIG_DFL


class _SignalledWhenDropped:
    """An object whose finaliser gets a signal and runs on: its handler runs inside the
    finaliser, where Python prints an exception and drops it (as in a module lock's
    callback during an import)."""

    def __init__(self, sig: int):
        self.sig = sig

    def __del__(self):
        signal.raise_signal(self.sig)
        sum(range(1000))  # the handler runs here


@POSIX
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_stop_that_lands_in_a_finaliser_still_stops_the_run(capfd, sig):
    """Python drops an exception raised in a finaliser or a weak reference's callback
    (it prints "Exception ignored in ..." and a traceback): a stop signal handled there
    is delivered again after it, and nothing is printed."""
    expected = KeyboardInterrupt if sig == signal.SIGINT else Stopped
    reached = []
    with pytest.raises(expected), stops_raised():
        _SignalledWhenDropped(sig)  # dropped at once: the finaliser runs here
        reached.append("after the finaliser")
        time.sleep(1)
        reached.append("not stopped")
    assert reached == ["after the finaliser"]
    assert capfd.readouterr().err == ""


def _initialises_like_pybind11(sig: int):
    """A module initialiser that a signal interrupts, as pybind11's: it raises
    ``ImportError('initialization failed')`` from the exception that stopped it."""
    def initialise(*args, **kwargs):
        try:
            signal.raise_signal(sig)
            sum(range(1000))  # the handler runs here
        except BaseException as exc:
            raise ImportError("initialization failed") from exc
    return initialise


def _initialises_and_says_another_thing(sig: int):
    """One that reports the stop as an error of its own, with no cause to follow."""
    def initialise(*args, **kwargs):
        try:
            signal.raise_signal(sig)
            sum(range(1000))
        except BaseException:
            pass
        raise RuntimeError("the figures could not be drawn")
    return initialise


@POSIX
@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
@pytest.mark.parametrize("library", [_initialises_like_pybind11, _initialises_and_says_another_thing],
                         ids=["pybind11", "uncaused"])
def test_a_stop_a_library_turns_into_its_own_error_still_stops_the_run(tmp_path, monkeypatch, capsys, sig, library):
    """A stop that lands while a library initialises, which turns it into an error of its
    own (matplotlib's pybind11 modules raise ImportError), ends the run as stopped, with
    the stop's line and status, not as an internal error; the report folder is not made."""
    import relaxfinger.render.report as report

    monkeypatch.setattr(report, "write_report", library(sig))
    out = tmp_path / "rep"
    code = main(["report", TABLE2, "--out", str(out), "--quiet"])
    expected = (2, "interrupted") if sig == signal.SIGINT else (128 + sig, f"stopped by {signal.Signals(sig).name}")
    assert (code, capsys.readouterr().err) == (expected[0], f"relaxfinger: error: {expected[1]}\n")
    assert list(tmp_path.iterdir()) == []


def test_the_stop_behind_an_error_is_found_through_its_causes():
    """stop_behind follows ``raise ... from`` and the exception being handled, and finds
    no stop behind an error that no stop caused, nor loops on a cycle."""
    stop = Stopped(signal.SIGTERM)
    try:
        try:
            raise stop
        except Stopped as exc:
            raise ImportError("initialization failed") from exc
    except ImportError as exc:
        wrapped = exc
        try:
            raise ValueError("while reporting it")  # its context: the error being handled
        except ValueError as outer:
            handled = outer
    assert stop_behind(wrapped) is stop and stop_behind(handled) is stop
    looped = RuntimeError("a")
    looped.__context__ = ValueError("b")
    looped.__context__.__context__ = looped
    assert stop_behind(looped) is None and stop_behind(ValueError()) is None
    interrupt = KeyboardInterrupt()
    assert stop_behind(interrupt) is interrupt


@POSIX
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_stop_while_a_temporary_folder_is_made_leaves_no_folder(tmp_path, sig):
    """A stop that lands when a temporary folder exists but nothing owns it yet (as
    between tempfile.mkdtemp's mkdir and its return) is held until the stack owns it,
    then delivered: the stack's clean-up removes the folder."""
    expected = KeyboardInterrupt if sig == signal.SIGINT else Stopped

    def make():
        made = tempfile.TemporaryDirectory(dir=tmp_path, prefix="staging-")
        os.kill(os.getpid(), sig)
        time.sleep(0.05)  # the handler has run: the stop came with the folder made
        return made

    reached = []
    with pytest.raises(expected), stops_raised(), contextlib.ExitStack() as stack:
        entered(stack, make)
        reached.append("not stopped")
    assert reached == [] and list(tmp_path.iterdir()) == []


@POSIX
def test_a_signal_ignored_at_the_start_stays_ignored():
    """``nohup`` starts a process with SIGHUP ignored: the run keeps it so."""
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with stops_raised():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.05)
    finally:
        signal.signal(signal.SIGHUP, previous)


# --------------------------------------------------------------------------- solve


@pytest.mark.slow
@POSIX
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT], ids=lambda s: s.name)
def test_solve_stopped_mid_run_leaves_the_outputs_as_they_were(tmp_path, sig):
    """A solve of 150 one-posture chunks, its writer process writing: the signal to the
    whole group (the writer process gets it too) leaves the old outputs and no partial
    file; one line, the conventional status."""
    path = _trajectory(tmp_path, 150)
    out = tmp_path / "out"
    out.mkdir()
    (out / "r.json").write_text("old json\n")
    (out / "r.csv").write_text("old csv\n")
    before = _listing(out)
    proc = _start("solve", str(path), "--json", str(out / "r.json"), "--csv", str(out / "r.csv"),
                  "--chunk-size", "1", "--quiet", cwd=tmp_path)
    partial = out / ".r.csv.relaxfinger-partial"
    _wait_for(proc, lambda: partial.exists() and partial.stat().st_size > 0, "first chunks written")
    code, lines, elapsed = _stopped(proc, sig)
    assert (code, lines) == (*_expected(sig)[:1], [_expected(sig)[1]])
    assert _listing(out) == before
    assert elapsed < 15


@pytest.mark.slow
@POSIX
def test_solve_whose_writer_process_alone_is_stopped_fails_in_one_line(tmp_path):
    """SIGTERM to the writer process only: it drops its files; the run ends with exit
    status 1 saying so, the old output untouched."""
    import psutil

    path = _trajectory(tmp_path, 150)
    out = tmp_path / "out"
    out.mkdir()
    (out / "r.json").write_text("old json\n")
    before = _listing(out)
    proc = _start("solve", str(path), "--json", str(out / "r.json"), "--chunk-size", "1", "--quiet", cwd=tmp_path)
    partial = out / ".r.json.relaxfinger-partial"
    _wait_for(proc, lambda: partial.exists() and partial.stat().st_size > 0, "first chunks written")
    writer = psutil.Process(proc.pid).children()[0].pid
    os.kill(writer, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1
    assert err.splitlines() == [f"relaxfinger: error: cannot write {out / 'r.json'}: the process writing it was "
                                "stopped by SIGTERM; no file was written"]
    assert _listing(out) == before


# --------------------------------------------------------------------------- folders


def _staging(parent: Path, prefix: str):
    return lambda: any(p.name.startswith(prefix) for p in parent.iterdir())


@pytest.mark.slow
@POSIX
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_report_stopped_while_staging_leaves_the_folder_as_it_was(tmp_path, sig):
    """The report's files are made in a staging folder beside --out: the signal while it
    exists leaves --out (and its parent) as they were."""
    out = tmp_path / "rep"
    out.mkdir()
    (out / "report.md").write_text("old report\n")
    before = _listing(tmp_path)
    proc = _start("report", TABLE2, "--out", str(out), cwd=tmp_path)
    _wait_for(proc, _staging(tmp_path, ".relaxfinger-report-"), "staging folder")
    code, lines, elapsed = _stopped(proc, sig)
    assert (code, lines) == (_expected(sig)[0], [_expected(sig)[1]])
    assert _listing(tmp_path) == before
    assert elapsed < 15


@pytest.mark.slow
@POSIX
def test_compare_stopped_while_staging_leaves_no_folder(tmp_path):
    before = _listing(tmp_path)
    proc = _start("compare", TABLE2, "--methods", "alternating", "--qp-solvers", "CLARABEL", "--starts", "warm",
                  "--out", str(tmp_path / "cmp"), "--quiet", cwd=tmp_path)
    _wait_for(proc, _staging(tmp_path, ".relaxfinger-compare-"), "staging folder")
    code, lines, _ = _stopped(proc, signal.SIGTERM)
    assert (code, lines) == (143, ["relaxfinger: error: stopped by SIGTERM"])
    assert _listing(tmp_path) == before


@pytest.mark.slow
@POSIX
@pytest.mark.parametrize("when", ["samples", "staging"])
def test_sweep_on_a_local_cluster_stopped_leaves_nothing(tmp_path, when):
    """A sweep on a local Dask cluster of 2 workers (who get the group's signal too),
    stopped while the samples run or while its folder is staged: nothing is left in the
    folder, nor in the temporary folder the workers use, and one line is printed."""
    work = tmp_path / "work"
    tmp = tmp_path / "tmp"
    work.mkdir()
    tmp.mkdir()
    before = _listing(work)
    samples = "400" if when == "samples" else "4"
    proc = _start("sweep", TABLE2, "--samples", samples, "--workers", "2", "--out", str(work / "s"), "--quiet",
                  cwd=work, env={"TMPDIR": str(tmp)})
    if when == "samples":
        _wait_for(proc, lambda: any(tmp.rglob("worker-*")), "workers started")
        time.sleep(3)  # the samples are running
    else:
        _wait_for(proc, _staging(work, ".relaxfinger-sweep-"), "staging folder")
    code, lines, elapsed = _stopped(proc, signal.SIGTERM)
    assert (code, lines) == (143, ["relaxfinger: error: stopped by SIGTERM"]), f"exit {code}:\n" + "\n".join(lines)
    assert _listing(work) == before
    assert not [p for p in tmp.rglob("*") if p.is_file()], list(tmp.rglob("*"))
    assert elapsed < 20


# --------------------------------------------------------------------------- a scheduler that does not answer


@contextlib.contextmanager
def _serve(handle):
    """A port whose every accepted connection goes to ``handle(conn, held)`` (in a
    thread); the connections ``handle`` puts in ``held`` are kept open until the block
    ends, then closed with the port."""
    held: list[socket.socket] = []
    server = socket.create_server(("127.0.0.1", 0))

    def accept() -> None:
        with contextlib.suppress(OSError):
            while True:
                handle(server.accept()[0], held)

    threading.Thread(target=accept, daemon=True).start()
    try:
        yield server.getsockname()[1]
    finally:
        server.close()
        for conn in held:
            conn.close()


def _silent_port():
    """A port that accepts connections and holds them, never sending a byte."""
    return _serve(lambda conn, held: held.append(conn))


def _banner_port():
    """A port that answers at once, in another protocol (as an SSH server greets)."""
    def greet(conn: socket.socket, held: list[socket.socket]) -> None:
        conn.sendall(b"SSH-2.0-OpenSSH_9.6\r\n")
        held.append(conn)

    return _serve(greet)


@contextlib.contextmanager
def _http_port():
    """An HTTP server: it waits for a request line, which Dask's greeting does not end."""
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield server.server_address[1]
    finally:
        server.shutdown()
        server.server_close()


@contextlib.contextmanager
def _greeting_address():
    """A port that greets as a Dask scheduler does (Dask's own listener), then never
    answers a request."""
    from distributed.comm import listen

    ready: list = []
    stop = threading.Event()

    async def serve() -> None:
        async def hold(comm) -> None:
            while not stop.is_set():
                await asyncio.sleep(0.05)
        listener = listen("tcp://127.0.0.1:0", hold)
        await listener.start()
        ready.append(listener.contact_address)
        while not stop.is_set():
            await asyncio.sleep(0.05)
        listener.stop()

    thread = threading.Thread(target=asyncio.run, args=(serve(),), daemon=True)
    thread.start()
    while not ready:
        time.sleep(0.01)
    try:
        yield ready[0]
    finally:
        stop.set()
        thread.join(10)


@contextlib.contextmanager
def _greets_once_port():
    """A port whose first connection reaches a greeting Dask listener and whose later
    ones are held in silence: a scheduler that stops answering just after the greeting."""
    def pipe(a: socket.socket, b: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := a.recv(65536):
                b.sendall(data)

    with _greeting_address() as target:
        host, port = target.removeprefix("tcp://").rsplit(":", 1)

        def handle(conn: socket.socket, held: list[socket.socket]) -> None:
            if held:
                held.append(conn)
                return
            upstream = socket.create_connection((host, int(port)))
            held.extend([conn, upstream])
            for a, b in ((conn, upstream), (upstream, conn)):
                threading.Thread(target=pipe, args=(a, b), daemon=True).start()

        with _serve(handle) as port_:
            yield port_


@pytest.fixture(scope="module")
def warm():
    """What a run imports before it connects, imported once (the times measured are the
    connection's)."""
    pytest.importorskip("distributed")
    import relaxfinger.pipeline  # noqa: F401
    import relaxfinger.studies.sweep  # noqa: F401


def _against(capsys, address: str, command: str, tmp_path: Path, timeout_s: float = 3.0):
    """``relaxfinger COMMAND`` (in this process) against the scheduler at ``address``;
    (exit status, stderr lines, seconds)."""
    extra = ["--samples", "2", "--out", tmp_path / "s"] if command == "sweep" else []
    t0 = time.monotonic()
    code, _, err = run(capsys, command, TABLE2, *extra, "--scheduler", address, "--connect-timeout", f"{timeout_s:g}")
    return code, err.splitlines(), time.monotonic() - t0


def _quiet(address: str, timeout_s: float = 3.0) -> str:
    return (f"relaxfinger: error: cannot connect to the Dask scheduler at {address} within {timeout_s:g} s: "
            "it accepts connections but does not answer")


#: How much longer than the deadline the runs below may take on a busy machine (s).
_SLACK_S = 4.0


@pytest.mark.slow
@pytest.mark.parametrize("command", ["solve", "sweep"])
def test_a_port_that_accepts_and_never_answers_ends_the_run_in_time(capsys, tmp_path, warm, command):
    with _silent_port() as port:
        address = f"tcp://127.0.0.1:{port}"
        code, lines, elapsed = _against(capsys, address, command, tmp_path)
    assert (code, lines) == (1, [_quiet(address)])
    assert 3.0 <= elapsed < 3.0 + _SLACK_S
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_an_http_server_ends_the_run_in_time(capsys, tmp_path, warm):
    with _http_port() as port:
        address = f"tcp://127.0.0.1:{port}"
        code, lines, elapsed = _against(capsys, address, "solve", tmp_path)
    assert (code, lines) == (1, [_quiet(address)])
    assert elapsed < 3.0 + _SLACK_S


@pytest.mark.parametrize("command", ["solve", "sweep"])
def test_a_port_that_answers_another_protocol_is_named_at_once(capsys, tmp_path, warm, command):
    with _banner_port() as port:
        address = f"tcp://127.0.0.1:{port}"
        code, lines, elapsed = _against(capsys, address, command, tmp_path)
    assert (code, lines) == (1, [f"relaxfinger: error: cannot connect to the Dask scheduler at {address}: what "
                                 "answers there does not speak Dask's protocol (MemoryError)"])
    assert elapsed < _SLACK_S


@pytest.mark.slow
def test_a_scheduler_that_greets_and_then_never_answers_ends_the_run_in_time(capsys, tmp_path, warm):
    """The greeting comes, the first request is never answered (the client's own deadline)."""
    with _greeting_address() as address:
        code, lines, elapsed = _against(capsys, address, "solve", tmp_path, timeout_s=2.0)
    assert (code, lines) == (1, [_quiet(address, 2.0)])
    assert 2.0 <= elapsed < 2.0 + _SLACK_S


@pytest.mark.slow
def test_a_scheduler_that_stops_answering_after_the_greeting_ends_the_run_in_time(capsys, tmp_path, warm):
    """The first connection is greeted; the client's, which Dask waits on without a
    deadline, is not: the run ends after twice the timeout."""
    with _greets_once_port() as port:
        address = f"tcp://127.0.0.1:{port}"
        code, lines, elapsed = _against(capsys, address, "solve", tmp_path, timeout_s=2.0)
    assert (code, lines) == (1, [_quiet(address, 2.0)])
    assert 4.0 <= elapsed < 4.0 + _SLACK_S


@pytest.mark.slow
def test_a_run_against_a_silent_port_exits(tmp_path):
    """The whole process (what it leaves running at exit too): one line, exit status 1."""
    with _silent_port() as port:
        address = f"tcp://127.0.0.1:{port}"
        proc = subprocess.run([sys.executable, "-m", "relaxfinger", "sweep", TABLE2, "--samples", "2", "--out",
                               str(tmp_path / "s"), "--scheduler", address, "--connect-timeout", "3"],
                              capture_output=True, text=True, timeout=180)
    assert (proc.returncode, proc.stderr.splitlines()) == (1, [_quiet(address)])
    assert not (tmp_path / "s").exists()
