"""One reader of OpenSim's Storage format for every OpenSim file a problem names: the
postures of `[postures] mot` go through `relaxfinger.io.storage.read_storage`, as the
moment arms' MuscleAnalysis files do, with OpenSim's rules (blank lines after
`endheader`, tab-separated labels that may hold spaces, `inDegrees=y`, its unit where
the file states none) and one line naming the problem file, the key, the .mot file as
given and what is wrong for what it refuses (labels twice, counts that disagree, a unit
that contradicts itself, time that does not increase)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cli_cases import run

from relaxfinger.io.arms import read_opensim_arms
from relaxfinger.io.geometry import GeometryError
from relaxfinger.io.problem import ProblemError, load_problem
from relaxfinger.io.storage import read_storage

FINGER = Path(__file__).resolve().parent / "data" / "opensim" / "finger3"
FINGER_FILES = {j: FINGER / f"finger3_MuscleAnalysis_MomentArm_{c}_flexion.sto"
                for j, c in (("DIP", "dip"), ("PIP", "pip"), ("MCP", "mcp"))}
FINGER_MUSCLES = {"FDP/DIP": "FDP", "FDP/PIP": "FDP", "FDS/PIP": "FDS", "FDP/MCP": "FDP", "FDS/MCP": "FDS",
                  "LU/MCP": "LU", "RI/MCP": "RI", "UI/MCP": "UI",
                  "TE/DIP": "-EDC", "ES/PIP": "-EDC", "RB/PIP": "-RI", "UB/PIP": "-UI", "EDC/MCP": "-EDC"}

COLUMNS = '["dip flexion", "pip flexion", "mcp flexion"]'
LABELS = "time\tdip flexion\tpip flexion\tmcp flexion"
ROWS = "0.0\t10\t20\t30\n0.1\t11\t21\t31\n"


def write(tmp_path, header: str, body: str = ROWS, labels: str = LABELS, name: str = "motion.mot",
          columns: str = COLUMNS):
    """A hand-written motion (OpenSim's Storage layout) and a problem naming it from a
    sub-folder, as a user would."""
    (tmp_path / "data").mkdir(exist_ok=True)
    (tmp_path / "data" / name).write_text(f"finger_motion\n{header}endheader\n{labels}\n{body}", encoding="utf-8")
    problem = tmp_path / "p.toml"
    problem.write_text(f'name = "mot"\n[postures]\nmot = {{ file = "data/{name}", columns = {columns} }}\n',
                       encoding="utf-8")
    return problem


V1 = "version=1\nnRows=2\nnColumns=4\ninDegrees=yes\n"


def test_a_blank_line_after_endheader_and_labels_with_spaces_are_read(tmp_path):
    """OpenSim skips blank lines after endheader and splits the labels at tabs only
    (its TimeSeriesTable keeps "pip flexion" whole)."""
    problem = load_problem(write(tmp_path, V1 + "\n", labels="\n\n" + LABELS))
    np.testing.assert_allclose(np.degrees(problem.theta), [[10, 20, 30], [11, 21, 31]], rtol=1e-14)
    assert problem.times.tolist() == [0.0, 0.1]


@pytest.mark.parametrize("header, name, degrees", [
    ("version=1\ninDegrees=y\n", "motion.mot", True),        # OpenSim reads the first letter
    ("version=1\ninDegrees=YES\n", "motion.mot", True),
    ("version=1\ninDegrees=n\n", "motion.mot", False),
    ("", "motion.mot", True),                                # a .mot without a version: SIMM's, in degrees
    ("Angles are in degrees.\n", "motion.sto", True),       # a version-0 file says it in its text
    ("", "motion.sto", False),                               # OpenSim's default: radians
    ("version=1\n", "motion.mot", False),
])
def test_the_unit_is_the_files_as_opensim_reads_it(tmp_path, header, name, degrees):
    body = ROWS if degrees else "0.0\t0.1\t0.2\t0.3\n0.1\t0.11\t0.21\t0.31\n"
    theta = load_problem(write(tmp_path, header + "nRows=2\nnColumns=4\n", body, name=name)).theta
    given = [[10, 20, 30], [11, 21, 31]] if degrees else [[0.1, 0.2, 0.3], [0.11, 0.21, 0.31]]
    np.testing.assert_allclose(theta, np.radians(given) if degrees else given, rtol=1e-14)
    path = tmp_path / "data" / name
    assert read_storage(path).in_degrees is degrees
    try:
        import opensim as osim
    except ImportError:
        return
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("warn")
    assert osim.Storage(str(path)).isInDegrees() is degrees


def test_degrees_read_as_radians_by_opensims_default_get_the_hint(tmp_path):
    """A versioned file without inDegrees is radians for OpenSim; degree values then
    leave the allowed range, and the message says how to declare degrees."""
    with pytest.raises(ProblemError, match=r"given in degrees\? say inDegrees=yes in the file's header"):
        load_problem(write(tmp_path, "version=1\nnRows=2\n"))


@pytest.mark.parametrize("header, name, words", [
    ("version=1\ninDegrees=maybe\n", "motion.mot",
     "data/motion.mot: inDegrees=maybe in the header: expected inDegrees=yes (degrees) or inDegrees=no (radians)"),
    ("inDegrees=no\n", "motion.mot", "data/motion.mot: inDegrees=no in the header, but OpenSim reads a .mot file "
                                     "without a version line in degrees; add version=1"),
    ("version=one\ninDegrees=yes\n", "motion.mot", "data/motion.mot: version=one in the header is not a whole number"),
])
def test_a_unit_that_contradicts_itself_is_refused_not_guessed(tmp_path, capsys, header, name, words):
    """OpenSim would read these as radians (maybe) or degrees (no): relaxfinger asks instead."""
    problem = write(tmp_path, header, name=name)
    with pytest.raises(ProblemError) as err:
        load_problem(problem)
    assert err.value.key == "postures.mot.file" and words in str(err.value), str(err.value)
    code, out, msg = run(capsys, "validate", problem)
    assert code == 2 and out == "" and msg.count("\n") == 1 and words in msg and "Traceback" not in msg


N3 = "version=1\nnRows=3\nnColumns=4\ninDegrees=yes\n"
C5 = "version=1\nnRows=2\nnColumns=5\ninDegrees=yes\n"


@pytest.mark.parametrize("header, labels, body, words", [
    (V1, "time\tdip flexion\tpip flexion\tdip flexion", ROWS,
     "column dip flexion: twice in the column line (columns 2 and 4)"),
    (N3, LABELS, ROWS, "nRows=3 in the header, but the file has 2 data rows"),
    (C5, LABELS, ROWS, "nColumns=5 in the header, but the file has 4 columns"),
    (V1, LABELS, "0.2\t10\t20\t30\n0.1\t11\t21\t31\n",
     "column time, row 1 (line 9): 0.1 s is not after the row before (0.2 s); the times must increase"),
    (V1, LABELS, "0.1\t10\t20\t30\n0.1\t11\t21\t31\n",
     "column time, row 1 (line 9): 0.1 s is not after the row before"),
    (V1, LABELS, "nan\t10\t20\t30\n0.1\t11\t21\t31\n", "column time, row 0 (line 8): nan is not a time"),
    (V1, LABELS, "0.0\t10\t20\t30\n0.1\t11\tnan\t31\n", "column pip flexion, row 1: nan is not an angle"),
    (V1, LABELS, "0.0\t10\t20\n0.1\t11\t21\t31\n", "row 0 (line 8): 3 values, the column line names 4 columns"),
    ("version=1\ninDegrees=yes\n", LABELS, "\n", "no rows after the column line; expected one row per posture"),
    (V1, "time dip pip mcp", ROWS,
     "no column 'dip flexion', 'pip flexion', 'mcp flexion' (columns: time, dip, pip, mcp)"),
])
def test_what_the_reader_refuses_is_one_line_naming_the_file_as_given(tmp_path, capsys, header, labels, body, words):
    problem = write(tmp_path, header, body, labels)
    with pytest.raises(ProblemError) as err:
        load_problem(problem)
    text = str(err.value)
    assert text.startswith(f"{problem}: postures.mot.") and "data/motion.mot: " in text and words in text, text
    code, out, msg = run(capsys, "validate", problem)
    assert code == 2 and out == "" and msg.count("\n") == 1 and words in msg


def test_a_missing_file_names_the_path_as_given(tmp_path):
    problem = write(tmp_path, V1)
    (tmp_path / "data" / "motion.mot").unlink()
    with pytest.raises(ProblemError) as err:
        load_problem(problem)
    assert err.value.key == "postures.mot.file"
    assert "data/motion.mot: cannot read (No such file or directory)" in str(err.value)


def test_the_moment_arms_reader_refuses_time_going_backwards_too(tmp_path):
    """The same reader under the MuscleAnalysis files (OpenSim's, one time edited)."""
    text = FINGER_FILES["MCP"].read_text(encoding="utf-8")
    assert "0.30000000\t" in text
    (tmp_path / FINGER_FILES["MCP"].name).write_text(text.replace("0.30000000\t", "0.15000000\t", 1), encoding="utf-8")
    files = dict(FINGER_FILES, MCP=tmp_path / FINGER_FILES["MCP"].name)
    with pytest.raises(GeometryError) as err:
        read_opensim_arms(files, FINGER_MUSCLES, 11, None)
    assert err.value.key == "model.moment_arms.opensim"
    assert str(err.value).startswith("finger3_MuscleAnalysis_MomentArm_mcp_flexion.sto: column time, row 3 (line 16):"
                                     " 0.15 s is not after the row before (0.2 s)")


def test_the_committed_motion_reads_as_before():
    table = read_storage(FINGER / "finger_motion.mot")
    assert table.in_degrees and table.column("time")[10] == 1.0


def test_opensims_table_reader_splits_the_labels_as_we_do(tmp_path):
    """Where OpenSim is installed: its TimeSeriesTable keeps a label with spaces whole and
    its Storage takes the unit as read_storage does."""
    osim = pytest.importorskip("opensim")
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("warn")
    write(tmp_path, "version=1\nnRows=2\nnColumns=4\ninDegrees=y\n\n", labels="\n" + LABELS)
    path = tmp_path / "data" / "motion.mot"
    ours = read_storage(path)
    table = osim.TimeSeriesTable(str(path))
    assert tuple(table.getColumnLabels()) == ours.labels[1:] == ("dip flexion", "pip flexion", "mcp flexion")
    assert osim.Storage(str(path)).isInDegrees() is ours.in_degrees is True
    assert np.array_equal(table.getMatrix().to_numpy(), ours.data[:, 1:])
