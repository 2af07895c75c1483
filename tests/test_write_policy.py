"""Where relaxfinger writes (docs/contract.md, "Where relaxfinger writes"): regular files
whole under a temporary name, devices, FIFOs and file descriptors in place, symlinks to
their target; the same file twice, an output onto an input, standard output for two
outputs and outputs that could only fail at the end are refused before any work."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from cli_cases import run

import relaxfinger.pipeline

PROBLEM = """\
name = "three"
[postures]
units = "rad"
angles = [[0.3, 0.5, 0.4], [0.6, 0.8, 0.5], [0.9, 1.0, 0.6]]
[load]
kind = "moments"
units = "N*mm"
moments = [[30, 60, 80], [40, 70, 90], [20, 50, 70]]
"""

as_root = pytest.mark.skipif(os.geteuid() != 0, reason="makes a device node (root only)")


@pytest.fixture
def problem(tmp_path) -> Path:
    path = tmp_path / "three.toml"
    path.write_text(PROBLEM, encoding="utf-8")
    return path


@pytest.fixture
def no_solve(monkeypatch):
    """A refusal must come before any solve: a solve here is a failure of the test."""
    def refused(*args, **kwargs):
        raise AssertionError("solved although the command line was to be refused")
    monkeypatch.setattr(relaxfinger.pipeline, "solve", refused)


def assert_document(text: str, n: int = 3) -> None:
    doc = json.loads(text)
    assert [p["status"] for p in doc["postures"]] == ["optimal"] * n


def left_over(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if "relaxfinger" in p.name)


# --------------------------------------------------------------------------- written in place


@as_root
def test_a_character_device_is_written_through_and_stays_a_device(tmp_path, capsys, problem):
    """A private /dev/null (the same device, 1:3): before, it became a regular file."""
    null = tmp_path / "null"
    os.mknod(null, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    code, _, err = run(capsys, "solve", problem, "--json", null, "--csv", null, "--trace", null, "--quiet")
    assert code == 0, err
    assert stat.S_ISCHR(os.lstat(null).st_mode)
    assert left_over(tmp_path) == []


def _read_in_thread(path_or_fd) -> tuple[threading.Thread, list[bytes]]:
    got: list[bytes] = []

    def read() -> None:
        with open(path_or_fd, "rb") as fh:
            got.append(fh.read())

    thread = threading.Thread(target=read, daemon=True)
    thread.start()
    return thread, got


@pytest.mark.parametrize("chunks", [[], ["--chunk-size", "1"]], ids=["in process", "writer process"])
def test_a_fifo_gets_the_whole_document_and_stays_a_fifo(tmp_path, capsys, problem, chunks):
    fifo = tmp_path / "result.fifo"
    os.mkfifo(fifo)
    thread, got = _read_in_thread(fifo)
    code, _, err = run(capsys, "solve", problem, "--json", fifo, "--quiet", *chunks)
    thread.join(30)
    assert code == 0, err
    assert_document(got[0].decode())
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert left_over(tmp_path) == []


def test_a_process_substitution_is_written_through(tmp_path, capsys, problem):
    """``--json >(jq .)`` is a pipe's /dev/fd/N: written directly (before, the run failed
    at the end naming /dev/fd/.N.relaxfinger-partial)."""
    read_end, write_end = os.pipe()
    thread, got = _read_in_thread(read_end)
    try:
        code, _, err = run(capsys, "solve", problem, "--csv", f"/dev/fd/{write_end}", "--quiet")
    finally:
        os.close(write_end)
    thread.join(30)
    assert code == 0, err
    lines = got[0].decode().splitlines()
    assert lines[0] == "posture,muscle,quantity,value" and len(lines) > 3 * 6


def test_a_symlink_stays_a_link_and_its_target_gets_the_document(tmp_path, capsys, problem):
    target = tmp_path / "data" / "r.json"
    target.parent.mkdir()
    target.write_text("old", encoding="utf-8")
    link = tmp_path / "r.json"
    link.symlink_to(target)
    dangling = tmp_path / "new.csv"
    dangling.symlink_to(tmp_path / "data" / "new.csv")
    code, _, err = run(capsys, "solve", problem, "--json", link, "--csv", dangling, "--quiet")
    assert code == 0, err
    assert link.is_symlink() and dangling.is_symlink()
    assert_document(target.read_text(encoding="utf-8"))
    assert (tmp_path / "data" / "new.csv").read_text(encoding="utf-8").startswith("posture,muscle")
    assert left_over(tmp_path) == left_over(target.parent) == []


def test_a_long_name_that_fits_is_written_under_a_short_temporary_name(tmp_path, capsys, problem):
    """A 250-byte name fits; '.NAME.relaxfinger-partial' would not."""
    out = tmp_path / ("r" * 245 + ".json")
    code, _, err = run(capsys, "solve", problem, "--json", out, "--quiet")
    assert code == 0, err
    assert_document(out.read_text(encoding="utf-8"))
    assert left_over(tmp_path) == []


def test_the_trace_to_standard_output_is_all_that_goes_there(capsys, problem):
    code, out, err = run(capsys, "solve", problem, "--trace", "-")
    assert code == 0, err
    assert json.loads(out)["problem"] == "three"
    assert "summary:" in err


def test_an_error_while_writing_names_the_path_as_given(tmp_path):
    """Not the temporary name beside it."""
    from relaxfinger.io.stream import JsonWriter

    (tmp_path / "file").write_text("", encoding="utf-8")
    given = str(tmp_path / "file" / "r.json")
    with pytest.raises(OSError) as exc:
        JsonWriter(given, {"problem": "p"})
    assert exc.value.filename == given


# --------------------------------------------------------------------------- refused before any work


def refused(capsys, *argv) -> str:
    code, out, err = run(capsys, *argv)
    assert code == 2, err
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("relaxfinger: error: "), err
    assert "relaxfinger-partial" not in err
    return lines[0]


@pytest.mark.parametrize("spelling", ["same", "dot", "symlink", "hardlink"])
@pytest.mark.parametrize("second", ["--csv", "--trace"])
def test_the_same_file_twice_is_refused(tmp_path, capsys, problem, no_solve, monkeypatch, spelling, second):
    monkeypatch.chdir(tmp_path)
    Path("x.json").write_text("kept", encoding="utf-8")
    other = {"same": "x.json", "dot": "./x.json", "symlink": "link.json", "hardlink": "hard.json"}[spelling]
    if spelling == "symlink":
        Path("link.json").symlink_to("x.json")
    if spelling == "hardlink":
        os.link("x.json", "hard.json")
    line = refused(capsys, "solve", problem, "--json", "x.json", second, other)
    assert f"--json x.json and {second} {other} are the same file" in line
    assert Path("x.json").read_text(encoding="utf-8") == "kept"


def test_a_new_file_twice_is_refused(tmp_path, capsys, problem, no_solve):
    line = refused(capsys, "solve", problem, "--json", tmp_path / "new.json", "--csv", f"{tmp_path}/./new.json")
    assert "are the same file" in line and not (tmp_path / "new.json").exists()


@pytest.mark.parametrize("outputs", [("--json", "--trace"), ("--csv", "--trace"), ("--json", "--csv"),
                                     ("--json", "--csv", "--trace")])
def test_standard_output_for_two_outputs_is_refused(capsys, problem, no_solve, outputs):
    argv = [a for option in outputs for a in (option, "-")]
    line = refused(capsys, "solve", problem, *argv)
    assert "write to stdout ('-')" in line and all(o in line for o in outputs)


def test_standard_output_under_another_name_counts_as_standard_output(tmp_path, problem):
    """A link of its own to /proc/self/fd/1 stands for /dev/stdout (which a failure of
    this test would replace)."""
    link = tmp_path / "stdout"
    link.symlink_to("/proc/self/fd/1")
    with open(tmp_path / "out.txt", "w") as stdout:
        r = subprocess.run([sys.executable, "-m", "relaxfinger", "solve", str(problem), "--json", "-",
                            "--csv", str(link)], stdout=stdout, stderr=subprocess.PIPE, text=True, timeout=60)
    assert r.returncode == 2
    assert f"--json - and --csv {link} are the same file" in r.stderr
    assert link.is_symlink()
    assert (tmp_path / "out.txt").read_text() == ""


def test_an_output_onto_the_problem_file_is_refused(tmp_path, capsys, problem, no_solve, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for argv in (["solve", "three.toml", "--json", "./three.toml"], ["validate", "three.toml", "--json", "three.toml"],
                 ["explain", "three.toml", "--html", "three.toml"]):
        line = refused(capsys, *argv)
        assert f"{argv[2]} {argv[3]}: is the problem file, an input of the command" in line
    assert Path("three.toml").read_text(encoding="utf-8") == PROBLEM


@pytest.mark.parametrize("extra, option, name, key", [
    ('[model.moment_arms]\ntable = "arms.csv"\n', "--csv", "arms.csv", "model.moment_arms.table"),
    ("", "--json", "motion.mot", "postures.mot.file"),
])
def test_an_output_onto_a_file_the_problem_reads_is_refused(tmp_path, capsys, no_solve, monkeypatch,
                                                            extra, option, name, key):
    monkeypatch.chdir(tmp_path)
    text = PROBLEM + extra
    if name.endswith(".mot"):
        text = text.replace('units = "rad"\nangles = [[0.3, 0.5, 0.4], [0.6, 0.8, 0.5], [0.9, 1.0, 0.6]]\n',
                            '[postures.mot]\nfile = "motion.mot"\ncolumns = ["d", "p", "m"]\n')
    Path("p.toml").write_text(text, encoding="utf-8")
    Path(name).write_text("kept", encoding="utf-8")
    line = refused(capsys, "solve", "p.toml", option, name)
    assert f"{option} {name}: is {key} of p.toml, an input of the command" in line
    assert Path(name).read_text(encoding="utf-8") == "kept"


def test_a_report_folder_that_would_overwrite_an_input_is_refused(tmp_path, capsys, problem, no_solve):
    (tmp_path / "results.csv").write_text("kept", encoding="utf-8")
    (tmp_path / "mvc.csv").write_text("kept", encoding="utf-8")
    line = refused(capsys, "report", problem, "--out", tmp_path, "--emg", tmp_path / "results.csv",
                   "--mvc", tmp_path / "mvc.csv")
    assert f"--out {tmp_path}: it would write results.csv over {tmp_path / 'results.csv'}, the --emg recording" in line
    assert (tmp_path / "results.csv").read_text(encoding="utf-8") == "kept"


def test_a_special_file_inside_the_output_folder_is_refused(tmp_path, capsys, problem, no_solve):
    out = tmp_path / "rep"
    out.mkdir()
    os.mkfifo(out / "results.json")
    line = refused(capsys, "report", problem, "--out", out)
    assert f"{out / 'results.json'} exists and is not a regular file" in line


def test_a_name_too_long_for_the_report_is_refused_before_the_solve(tmp_path, capsys, no_solve):
    """A 300-character name: before, 5.7 s of solving and rendering, then 'File name too long'."""
    path = tmp_path / "long.toml"
    path.write_text(PROBLEM.replace('"three"', '"' + "a" * 300 + '"'), encoding="utf-8")
    line = refused(capsys, "report", path, "--out", tmp_path / "rep")
    assert f"--out {tmp_path / 'rep'}: the name aaaa" in line and "StaticOptimization_force.sto is 329 bytes" in line
    assert "more than the 255 the file system allows" in line
    assert left_over(tmp_path) == [] and not (tmp_path / "rep").exists()


@pytest.mark.parametrize("given", ["x" * 300 + ".json", "d" * 300 + "/r.json"])
def test_a_file_name_too_long_is_refused(tmp_path, capsys, problem, no_solve, monkeypatch, given):
    monkeypatch.chdir(tmp_path)
    line = refused(capsys, "solve", problem, "--json", given)
    assert line.startswith(f"relaxfinger: error: --json {given}: ")


def test_a_folder_name_too_long_is_refused(tmp_path, capsys, problem, no_solve):
    line = refused(capsys, "report", problem, "--out", tmp_path / ("d" * 300) / "rep")
    assert "bytes long, more than the 255 the file system allows" in line


@pytest.mark.parametrize("given", ["/proc/version", "/dev/fd/987"])
def test_a_path_that_takes_no_writing_is_refused(capsys, problem, no_solve, given):
    """/proc/version opens for writing (as root) but takes no bytes; /dev/fd/987 is closed."""
    line = refused(capsys, "solve", problem, "--json", given)
    assert line.startswith(f"relaxfinger: error: --json {given}: cannot write it (")


@pytest.mark.slow
@pytest.mark.parametrize("command, argv", [
    ("report", []),
    ("sweep", ["--samples", "2", "--workers", "0"]),
    ("compare", ["--methods", "alternating", "--qp-solvers", "CLARABEL", "--starts", "warm"]),
])
def test_the_declared_file_names_cover_what_a_folder_command_writes(tmp_path, capsys, problem, command, argv):
    """The names an output folder is checked for are those the command writes; the
    folder may be the problem file's own; a file there that is a symlink stays one, its
    target written."""
    import fnmatch

    from relaxfinger.cli import COMMANDS

    (tmp_path / "kept").mkdir()
    (tmp_path / "manifest.json").symlink_to(tmp_path / "kept" / "manifest.json")
    code, _, err = run(capsys, command, problem, "--out", tmp_path, "--quiet", *argv)
    assert code == 0, err
    assert (tmp_path / "manifest.json").is_symlink()
    assert "command_line" in json.loads((tmp_path / "kept" / "manifest.json").read_text(encoding="utf-8"))
    written = sorted(set(os.listdir(tmp_path)) - {"three.toml", "kept"})
    patterns = COMMANDS[command].writes
    assert all(any(fnmatch.fnmatchcase(n, p) for p in patterns) for n in written), written
    assert (tmp_path / "three.toml").read_text(encoding="utf-8") == PROBLEM


@pytest.mark.slow
def test_the_explain_page_to_standard_output_sends_the_text_to_standard_error(capsys, problem):
    code, out, err = run(capsys, "explain", problem, "--html", "-")
    assert code == 0, err
    assert out.startswith("<!DOCTYPE html>") and out.rstrip().endswith("</html>")
    assert "certificate" in err.lower() and not Path("-").exists()


# --------------------------------------------------------------------------- empty values


@pytest.mark.parametrize("argv, named", [
    (["solve", "{p}", "--json", ""], "--json"),
    (["solve", "{p}", "--csv", " "], "--csv"),
    (["report", "{p}", "--out", ""], "--out"),
    (["report", "{p}", "--out", "{d}", "--emg", "", "--mvc", ""], "--emg"),
    (["report", "{p}", "--out", "{d}", "--beside", ""], "--beside"),
    (["solve", ""], "PROBLEM.toml"),
    (["compare", "{p}", "", "--out", "{d}"], "PROBLEM"),
])
def test_an_empty_value_is_refused_not_taken_as_not_given(capsys, tmp_path, problem, no_solve, argv, named):
    """``--json ''`` would otherwise be read as no --json at all: the run would write nothing."""
    argv = [a.format(p=problem, d=tmp_path / "out") for a in argv]
    code, out, err = run(capsys, *argv)
    assert (code, out) == (2, "")
    assert err.startswith(f"relaxfinger: error: {named}: expected a value, got ") and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()
