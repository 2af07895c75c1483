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
import threading
import time
from pathlib import Path

import pytest

from relaxfinger.cli import main
from relaxfinger.io.stops import Stopped, stops_raised, unbroken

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
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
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
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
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
    assert (code, lines) == (143, ["relaxfinger: error: stopped by SIGTERM"])
    assert _listing(work) == before
    assert not [p for p in tmp.rglob("*") if p.is_file()], list(tmp.rglob("*"))
    assert elapsed < 20


# --------------------------------------------------------------------------- a scheduler that does not answer


@contextlib.contextmanager
def _silent_port():
    """A port that accepts connections and holds them, never sending a byte."""
    held: list[socket.socket] = []
    server = socket.create_server(("127.0.0.1", 0))

    def accept() -> None:
        with contextlib.suppress(OSError):
            while True:
                held.append(server.accept()[0])

    threading.Thread(target=accept, daemon=True).start()
    try:
        yield server.getsockname()[1]
    finally:
        server.close()
        for conn in held:
            conn.close()


@contextlib.contextmanager
def _http_port():
    """An HTTP server: it answers, but not in Dask's protocol."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield server.server_address[1]
    finally:
        server.shutdown()
        server.server_close()


@contextlib.contextmanager
def _greeting_port():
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


def _run_against(address: str, command: str, tmp_path: Path, timeout_s: float = 3.0):
    """``relaxfinger COMMAND`` against the scheduler ``address``; (exit status, stderr lines, seconds)."""
    extra = ["--samples", "2", "--out", str(tmp_path / "s")] if command == "sweep" else []
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "relaxfinger", command, TABLE2, *extra, "--scheduler", address,
                           "--connect-timeout", f"{timeout_s:g}"], capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stderr.splitlines(), time.monotonic() - t0


#: What starting Python and importing relaxfinger may take on a busy machine (s).
_STARTUP_S = 8.0


@pytest.mark.slow
@pytest.mark.parametrize("command", ["solve", "sweep"])
def test_a_port_that_accepts_and_never_answers_ends_the_run_in_time(tmp_path, command):
    with _silent_port() as port:
        address = f"tcp://127.0.0.1:{port}"
        code, lines, elapsed = _run_against(address, command, tmp_path)
    assert code == 1
    assert lines == [f"relaxfinger: error: cannot connect to the Dask scheduler at {address} within 3 s: "
                     "it accepts connections but does not answer"]
    assert 3.0 <= elapsed < 3.0 + _STARTUP_S
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
@pytest.mark.parametrize("command", ["solve", "sweep"])
def test_a_port_that_speaks_http_is_named_at_once(tmp_path, command):
    with _http_port() as port:
        address = f"tcp://127.0.0.1:{port}"
        code, lines, elapsed = _run_against(address, command, tmp_path)
    assert code == 1
    assert lines == [f"relaxfinger: error: cannot connect to the Dask scheduler at {address}: what answers "
                     "there does not speak Dask's protocol (MemoryError)"]
    assert elapsed < _STARTUP_S


@pytest.mark.slow
def test_a_scheduler_that_greets_and_then_never_answers_ends_the_run_in_time(tmp_path):
    with _greeting_port() as address:
        code, lines, elapsed = _run_against(address, "solve", tmp_path, timeout_s=2.0)
    assert code == 1
    assert lines == [f"relaxfinger: error: cannot connect to the Dask scheduler at {address} within 2 s: "
                     "it accepts connections but does not answer"]
    assert 2.0 <= elapsed < 2 * 2.0 + _STARTUP_S
