"""Long trials in chunks: the streamed JSON and CSV are the document's bytes, the lazy
postures are the assembled ones, the writer process writes the same bytes and fails a
run whose output it cannot write (leaving no file, never hanging), chunks solved over
Dask equal chunks solved here bit for bit (also when a worker is killed mid-run), the
progress counts never go back, and the command line starts without the heavy imports."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_cases import run

from relaxfinger.io.problem import load_problem
from relaxfinger.io.stream import CsvWriter, JsonWriter, WriterError, WriterProcess
from relaxfinger.methods.base import NlpOptions, Options, progress
from relaxfinger.pipeline import chunk_bounds, iter_chunks, solve, solve_chunk
from relaxfinger.results import Diagnosis, PostureColumns, Postures, SolveResult, document_head

ROOT = Path(__file__).resolve().parents[1]
CLOSING = ROOT / "problems" / "closing_opening.toml"


def _trajectory(tmp_path, n, force="[0.0, 5.0]", name="traj"):
    path = tmp_path / f"{name}{n}.toml"
    path.write_text(f'name = "{name}{n}"\n[postures]\ntrajectory = {{ kind = "closing_opening", n = {n}, '
                    f'max_flexion_deg = [70, 100, 80] }}\n[load]\nkind = "fingertip"\nforce = {force}\n')
    return path


def _writers(problem, where: Path):
    return [JsonWriter(str(where / "out.json"), document_head(problem.name, "alternating", "CLARABEL",
                                                                   problem.geometry.to_json())),
            CsvWriter(str(where / "out.csv"))]


def _streamed(problem, tmp_path, background=False, **kw):
    """Solve with the JSON and CSV writers attached (in a writer process with
    ``background``); returns (result, JSON text, CSV text)."""
    writers = _writers(problem, tmp_path)
    if background:
        writers = [WriterProcess(writers)]
    result = solve(problem, on_chunk=lambda cols: [w.write(cols) for w in writers], **kw)
    for w in writers:
        w.finish(result)
    if background:
        assert writers[0].process.pid != os.getpid() and writers[0].process.exitcode == 0
    return result, (tmp_path / "out.json").read_text(), (tmp_path / "out.csv").read_text()


def _as_list(result: SolveResult) -> SolveResult:
    """The same result with its postures as a plain list: the dict-by-dict path."""
    import dataclasses
    return dataclasses.replace(result, postures=list(result.postures))


# --------------------------------------------------------------------------- chunks


def test_chunk_bounds_are_balanced_and_cover_every_posture():
    assert chunk_bounds(300, 10_000) == [(0, 300)]
    assert chunk_bounds(30_001, 10_000) == [(0, 7500), (7500, 15000), (15000, 22500), (22500, 30001)]
    b = chunk_bounds(97, 10)
    assert b[0][0] == 0 and b[-1][1] == 97 and all(s1 == e0 for (_, e0), (s1, _) in zip(b[:-1], b[1:], strict=True))
    assert {e - s for s, e in b} == {9, 10}


@pytest.mark.parametrize("chunk_size, background", [(10_000, False), pytest.param(70, False, marks=pytest.mark.slow),
                                                     (70, True), pytest.param(25, True, marks=pytest.mark.slow)])
def test_streamed_json_and_csv_are_the_documents_bytes(tmp_path, chunk_size, background):
    """Infeasible postures too (10 N at the fingertip: diagnosis records); several
    chunks or one; written here or by the writer process."""
    problem = load_problem(_trajectory(tmp_path, 200, "[0.0, 10.0]"))

    result, text, csv_text = _streamed(problem, tmp_path, background, chunk_size=chunk_size)
    assert len(result.chunks) == len(chunk_bounds(200, chunk_size))
    assert 0 < result.counts["infeasible"] < 200
    doc = {**result.json_head(), "postures": [p.to_json() for p in result.postures], **result.json_tail()}
    assert text == json.dumps(doc, indent=2, allow_nan=False) + "\n"
    assert csv_text == _as_list(result).to_csv()
    assert json.loads(text)["summary"]["infeasible"] == result.counts["infeasible"]


def test_posture_records_with_every_optional_key_are_jsons_bytes():
    """A hand-made chunk: a certificate with reason, method_cost and improved, a failed
    posture's diagnosis, a posture without a bound, per-posture times, a message with
    characters JSON escapes."""
    n = 3
    rng = np.random.default_rng(4)
    f = lambda *shape: rng.uniform(0.1, 2.0, shape)  # noqa: E731
    beta = f(n, 4)
    beta[1, 2] = np.nan
    cols = PostureColumns(
        start=5, angles_rad=f(n, 3), mext_Nm=f(n, 3), moment_arms_m=f(n, 13), force_N=f(n, 6), activation=f(n, 6),
        strain=f(n, 6), length_change_m=f(n, 6), neural_activation=f(n, 6), beta=beta,
        cost=np.array([1.5, 2.5, np.inf]),
        residuals={"equilibrium_Nm": f(n), "hill_N": np.array([0.0, 1e-300, np.nan]), "bounds": f(n)},
        iterations=np.array([3, 0, 7]), time_s=np.array([0.25, 1e-5, 3.0]), status=np.array([0, 0, 2], np.int8),
        kkt_point=np.array([True, False, False]), lower_bound=np.array([1.25, np.nan, np.nan]),
        beta_interval=np.stack([f(4, 2), np.full((4, 2), np.nan), f(4, 2)]),
        message=["", 'said "no" \\ twice\u00b5', "failed"],
        diagnosis={2: Diagnosis("failed", "the returned point fails", checks_failed=["bounds"])},
        tolerance=1e-6, closed_by=[None, "dual", None], nodes=np.array([400, 0, 0]),
        reason=["node limit (400 nodes)", None, None], method_cost={0: 1.75})
    records = cols.json_records()
    for k in range(n):
        expected = json.dumps(cols.posture(k).to_json(), indent=2, allow_nan=False)
        assert records[k] == "\n".join("    " + line for line in expected.split("\n"))
    p0 = cols.posture(0).to_json()
    assert p0["certificate"] == {"tolerance": 1e-6, "closed_by": None, "nodes": 400, "reason": "node limit (400 nodes)",
                                 "method_cost": 1.75, "improved": True}
    assert p0["gap"] == (1.5 - 1.25) / 1.5 and p0["index"] == 5
    assert cols.posture(1).beta_interval is None and np.isnan(cols.posture(2).cost)  # failed: no answer
    assert cols.posture(2).diagnosis.last_iterate["cost"] is None  # what the method returned: inf


def _dies_writing_after_the_first_chunk(monkeypatch, action):
    """Let the run's chunks after the first be solved only after ``action()``."""
    import relaxfinger.pipeline as pipeline

    plain = pipeline.solve_chunk

    def chunk(problem, start, *args):
        if start > 0:
            action()
        return plain(problem, start, *args)

    monkeypatch.setattr(pipeline, "solve_chunk", chunk)


def test_a_destination_gone_mid_run_fails_the_run_in_one_line_and_leaves_no_file(tmp_path, capsys, monkeypatch):
    """The output folder is removed and made again while the second chunk solves: the
    written files are gone with it, so the document cannot be moved into place."""
    path = _trajectory(tmp_path, 60)
    out = tmp_path / "out"
    out.mkdir()

    def replace_folder():
        if out.exists() and not (out / "again").exists():
            shutil.rmtree(out)
            out.mkdir()
            (out / "again").touch()

    _dies_writing_after_the_first_chunk(monkeypatch, replace_folder)
    code, stdout, err = run(capsys, "solve", path, "--json", out / "r.json", "--csv", out / "r.csv",
                            "--chunk-size", "20", "--quiet")
    assert code == 1 and stdout == "" and len(err.splitlines()) == 1, err
    assert f"cannot write {out / 'r.json'}: No such file or directory; no file was written" in err
    assert sorted(p.name for p in out.iterdir()) == ["again"]


def _writer_process(tmp_path):
    """A 60-frame trajectory, an empty folder ``out`` and a writer process for both files there."""
    problem = load_problem(_trajectory(tmp_path, 60))
    out = tmp_path / "out"
    out.mkdir()
    return problem, out, WriterProcess(_writers(problem, out))


def test_a_killed_writer_process_fails_the_run_in_one_line_and_leaves_no_file(tmp_path):
    """The writer process is killed (SIGKILL) after it was handed the first chunk: the
    next hand-over finds it gone."""
    problem, out, writer = _writer_process(tmp_path)

    def on_chunk(cols):
        writer.write(cols)
        if cols.start == 0:
            os.kill(writer.process.pid, signal.SIGKILL)
            writer.process.join(30)

    with pytest.raises(WriterError) as exc:
        solve(problem, chunk_size=20, on_chunk=on_chunk)
    assert str(exc.value) == "the process writing %s, %s stopped (killed by SIGKILL); no file was written" % (
        out / "out.json", out / "out.csv")
    assert list(out.iterdir()) == []
    writer.discard()  # a second time: nothing left to do


def test_a_run_that_fails_mid_way_stops_its_writer_process_and_leaves_no_file(tmp_path):
    problem, out, writer = _writer_process(tmp_path)

    def on_chunk(cols):
        writer.write(cols)
        if cols.start > 0:
            raise RuntimeError("stopped")

    with pytest.raises(RuntimeError, match="stopped"):
        solve(problem, chunk_size=20, on_chunk=on_chunk)
    writer.discard()
    assert writer.process.exitcode == 0  # it discarded and left, not killed
    assert list(out.iterdir()) == []


def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _writer_of(proc, timeout_s=60.0) -> int:
    """The pid of the writer process of the command line run ``proc``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        children = _children(proc.pid)
        if children:
            return children[0]
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    raise AssertionError("no writer process")


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds processes in /proc")
@pytest.mark.parametrize("victim", ["writer", "run"])
def test_cli_run_or_writer_killed_mid_run_leaves_no_file(tmp_path, victim):
    """A command-line run of 6 chunks: its writer process killed, the run fails in one
    line (exit 1); the run itself killed, its writer process discards the files and
    exits."""
    path = _trajectory(tmp_path, 120)
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "relaxfinger", "solve", str(path), "--json", str(out / "r.json"),
                             "--csv", str(out / "r.csv"), "--chunk-size", "20", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    writer = _writer_of(proc)
    assert sorted(p.name for p in out.iterdir()) == [".r.csv.relaxfinger-partial", ".r.json.relaxfinger-partial"]
    os.kill(writer if victim == "writer" else proc.pid, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=300)
    if victim == "writer":
        assert proc.returncode == 1 and stdout == "" and len(stderr.splitlines()) == 1, stderr
        assert "stopped (killed by SIGKILL); no file was written" in stderr
    else:
        assert proc.returncode == -signal.SIGKILL
        deadline = time.monotonic() + 60
        while Path(f"/proc/{writer}").exists() and time.monotonic() < deadline:
            time.sleep(0.05)  # an orphan: reaped by init once it exits
    assert list(out.iterdir()) == []


@pytest.mark.slow
def test_cli_json_to_stdout_from_the_writer_process(tmp_path):
    """--json - in a real process (its standard output a pipe): the document of the
    chunks, from the writer process."""
    path = _trajectory(tmp_path, 30)
    proc = subprocess.run([sys.executable, "-m", "relaxfinger", "solve", str(path), "--json", "-", "--csv",
                           str(tmp_path / "r.csv"), "--chunk-size", "10", "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert [p["index"] for p in doc["postures"]] == list(range(30)) and doc["summary"]["optimal"] == 30
    csv_rows = (tmp_path / "r.csv").read_text().splitlines()
    assert len(csv_rows) == 1 + 30 * (5 * 6 + 4 + 1 + 3 + 1)
    assert csv_rows[-1] == "29,,status,optimal"


def test_lazy_postures_index_like_a_list(tmp_path):
    result = solve(load_problem(_trajectory(tmp_path, 60)), chunk_size=25)
    postures = result.postures
    assert isinstance(postures, Postures) and len(postures) == 60 and len(result.chunks) == 3
    listed = list(postures)
    assert [p.index for p in listed] == list(range(60))
    assert postures[-1].index == 59 and [p.index for p in postures[18:23]] == [18, 19, 20, 21, 22]
    assert postures[40].to_json() == listed[40].to_json()
    with pytest.raises(IndexError):
        postures[60]
    np.testing.assert_array_equal(result.array("force_N"), np.array([p.force_N for p in listed]))
    assert result.counts == _as_list(result).counts


@pytest.mark.machine
def test_committed_problem_is_one_chunk_and_its_answer_unchanged_by_the_columns():
    """closing_opening (300 postures) is one chunk; assembling it and listing its
    postures gives what the one-chunk document says."""
    result = solve(load_problem(CLOSING))
    assert len(result.chunks) == 1
    doc = result.to_json()
    assert doc["summary"]["n"] == 300 and doc["summary"]["optimal"] == 300
    assert [p["cost"] for p in doc["postures"]] == result.array("cost").tolist()


# --------------------------------------------------------------------------- Dask

_MARKER = "RELAXFINGER_TEST_KILL_MARKER"


def chunk_that_kills_its_worker_once(problem, start, method, options, certify, workspace=None):
    """The chunk from posture 24: the first time, its worker process dies (no goodbye,
    as a killed machine) before it answers; afterwards the plain chunk task."""
    marker = Path(os.environ[_MARKER])
    if start == 24 and not marker.exists():
        marker.write_text(str(os.getpid()))
        os._exit(1)
    return solve_chunk(problem, start, method, options, certify, workspace)


@pytest.fixture(scope="module")
def trajectory_96(tmp_path_factory):
    return load_problem(_trajectory(tmp_path_factory.mktemp("traj"), 96))


@pytest.fixture(scope="module")
def in_process(trajectory_96):
    return list(iter_chunks(trajectory_96, "alternating", Options(), True, chunk_size=24))


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    distributed = pytest.importorskip("distributed")
    import cloudpickle

    from relaxfinger.studies.sweep import local_cluster

    # The killing task travels by value: the workers need not import this test module.
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    marker = tmp_path_factory.mktemp("kill") / "killed"
    os.environ[_MARKER] = str(marker)  # the workers inherit it
    with local_cluster(2) as c, distributed.Client(c) as client:
        yield client, marker


def _same_chunks(a, b):
    assert [c.columns.start for c in a] == [c.columns.start for c in b]
    for x, y in zip(a, b, strict=True):
        assert x.columns.json_records() == y.columns.json_records()  # every number's repr
        for name in ("force_N", "activation", "strain", "beta", "cost", "lower_bound", "beta_interval"):
            np.testing.assert_array_equal(getattr(x.columns, name), getattr(y.columns, name))


@pytest.mark.slow
def test_chunks_on_dask_equal_chunks_in_process_bit_for_bit(trajectory_96, in_process, cluster):
    client, _ = cluster
    on_dask = list(iter_chunks(trajectory_96, "alternating", Options(), True, chunk_size=24, client=client))
    assert len(on_dask) == 4 and sum(len(c.columns) for c in on_dask) == 96
    _same_chunks(in_process, on_dask)
    assert all(c.columns.counts()["optimal"] == 24 for c in on_dask)


@pytest.mark.slow
def test_a_worker_killed_mid_run_loses_no_posture(trajectory_96, in_process, cluster, monkeypatch):
    import relaxfinger.pipeline as pipeline

    client, marker = cluster
    monkeypatch.setattr(pipeline, "solve_chunk", chunk_that_kills_its_worker_once)
    got = list(iter_chunks(trajectory_96, "alternating", Options(), True, chunk_size=24, client=client))
    assert marker.exists()  # a worker did die with the chunk from posture 24
    assert int(marker.read_text()) not in client.run(os.getpid).values()
    _same_chunks(in_process, got)
    result_postures = Postures([c.columns for c in got])
    assert [p.index for p in result_postures] == list(range(96))


@pytest.mark.slow
def test_cli_solve_on_a_local_cluster_writes_the_in_process_document(tmp_path):
    """--workers 2 and --chunk-size: the document equals the in-process one but for times
    and environment."""
    path = _trajectory(tmp_path, 96)
    docs = []
    for extra in ([], ["--workers", "2"]):
        out = tmp_path / f"out{len(docs)}.json"
        proc = subprocess.run([sys.executable, "-m", "relaxfinger", "solve", str(path), "--json", str(out),
                               "--chunk-size", "24", "--quiet", *extra], capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
        doc = json.loads(out.read_text())
        for key in ("environment", "certificate_time_s", "validation_time_s"):
            doc.pop(key)
        doc["summary"].pop("time_s")
        docs.append(doc)
    assert docs[0] == docs[1]
    assert len(docs[0]["postures"]) == 96


# --------------------------------------------------------------------------- progress

_COUNTS = re.compile(r"solved (\d+)/(\d+)(?:, certified (\d+)/\d+)?(?:, written (\d+)/\d+)?(?:, step (\d+))?")


def _progress_states(stderr: str):
    return [tuple(int(v) if v else -1 for v in m.groups()) for m in _COUNTS.finditer(stderr)]


@pytest.mark.slow
def test_progress_counts_every_stage_and_never_goes_back(tmp_path):
    path = _trajectory(tmp_path, 90)
    env = {**os.environ, "RELAXFINGER_PROGRESS": "1"}
    proc = subprocess.run([sys.executable, "-m", "relaxfinger", "solve", str(path), "--json", str(tmp_path / "o.json"),
                           "--chunk-size", "30"], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    states = _progress_states(proc.stderr)
    assert len(states) >= 3, proc.stderr
    for column in range(5):
        seq = [s[column] for s in states if s[column] >= 0]
        assert seq == sorted(seq), (column, seq)
    solved, total, certified, written, step = states[-1]
    assert (solved, total, certified, written) == (90, 90, 90, 90)
    assert step > 0
    # Written never runs ahead of certified, nor certified ahead of solved.
    assert all(s[0] >= s[2] >= s[3] for s in states)


def test_plain_lines_where_stderr_is_no_terminal(monkeypatch, capsys, tmp_path):
    """Not a terminal: a plain line at most every LINE_EVERY_S, the counts never going
    back; a run shorter than that prints nothing (the default: a test's runs)."""
    problem = load_problem(_trajectory(tmp_path, 40))
    monkeypatch.delenv("RELAXFINGER_PROGRESS", raising=False)
    solve(problem, options=Options(progress=True), chunk_size=20)
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(progress, "LINE_EVERY_S", 0.0)
    solve(problem, options=Options(progress=True), chunk_size=20)
    err = capsys.readouterr().err
    assert "\r" not in err and err.endswith("\n")
    states = _progress_states(err)
    assert states and states[-1][:3] == (40, 40, 40)
    assert [s[0] for s in states] == sorted(s[0] for s in states)


def test_a_methods_steps_never_go_back_when_its_sweeps_start_again(monkeypatch, capsys):
    monkeypatch.setenv("RELAXFINGER_PROGRESS", "1")
    bar = progress(200, "alternating", True)
    for i, done in ((0, 1), (3, 2), (7, 5), (0, 6), (2, 8), (1, 9)):
        bar.update(i, done, 10, final=True)
    bar.close()
    steps = [int(s) for s in re.findall(r"step (\d+)", capsys.readouterr().err)]
    assert steps == [0, 3, 7, 7, 9, 10]


# --------------------------------------------------------------------------- start-up


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["validate", str(ROOT / "problems" / "table2.toml")]])
def test_quick_commands_do_not_import_the_solvers(argv):
    code = ("import sys\nfrom relaxfinger.cli import main\ntry:\n    main(%r)\nexcept SystemExit:\n    pass\n"
            "heavy = ('cvxpy', 'scipy', 'dask', 'distributed', 'relaxfinger.studies.sweep', 'relaxfinger.methods.', "
            "'relaxfinger.pipeline', 'importlib.metadata')\n"
            "print(sorted(m for m in sys.modules if m.startswith(heavy)))" % argv)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"


def test_solve_to_stdout_streams_the_document(capsys, tmp_path):
    code, out, _ = run(capsys, "solve", _trajectory(tmp_path, 30), "--json", "-", "--chunk-size", "10", "--quiet")
    assert code == 0
    doc = json.loads(out)
    assert [p["index"] for p in doc["postures"]] == list(range(30)) and doc["summary"]["optimal"] == 30


@pytest.mark.parametrize("argv, code, words", [
    (["--chunk-size", "0"], 2, "--chunk-size must be positive"),
    (["--workers", "-1"], 2, "--workers must be 0 or more"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:9"], 2, "with --scheduler"),
    (["--connect-timeout", "0"], 2, "--connect-timeout must be a positive"),
    (["--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0.5"], 1, "cannot connect to the Dask scheduler"),
])
def test_solve_refuses_bad_chunk_and_dask_options_in_one_line(capsys, tmp_path, argv, code, words):
    out_file = tmp_path / "never.json"
    got, out, err = run(capsys, "solve", ROOT / "problems" / "table2.toml", "--json", out_file, *argv)
    assert got == code and out == "" and len(err.splitlines()) == 1 and words in err, err
    assert list(tmp_path.iterdir()) == []  # neither the document nor a partial one


def test_multistart_document_keeps_its_key_order_and_streams_the_same(tmp_path):
    """Slsqp with starts: the per-posture times and the multistart keys, which follow the
    certificate's time, with the validation time last."""
    problem = load_problem(ROOT / "problems" / "table2.toml")
    head = document_head(problem.name, "slsqp", None, problem.geometry.to_json())
    writer = JsonWriter(str(tmp_path / "ms.json"), head)
    result = solve(problem, "slsqp", Options(nlp=NlpOptions(starts=2)), on_chunk=writer.write)
    writer.finish(result)
    text = (tmp_path / "ms.json").read_text()
    doc = json.loads(text)
    assert list(doc)[-4:] == ["certificate_time_s", "multistart", "multistart_summary", "validation_time_s"]
    assert doc["postures"][0]["time_s"] > 0 and len(doc["multistart"][0]) == 2
    assert text == json.dumps({**result.json_head(), "postures": [p.to_json() for p in result.postures],
                               **result.json_tail()}, indent=2) + "\n"
