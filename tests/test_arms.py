"""Moment arms from data: a CSV table (`[model.moment_arms] table`) and OpenSim
MuscleAnalysis files (`[model.moment_arms.opensim]`), and the Storage reader under them.

The OpenSim files in tests/data/opensim/ were written by OpenSim itself (README.md there
names their sources): OpenSim 3.3's MuscleAnalysis of the gait2392 model (mtuspline/) and
OpenSim 4.6's of a three-phalanx finger (finger3/, by make_finger3.py there). Files this
test writes by hand are derived from those by editing one line, and say so.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_cases import run

from relaxfinger.io.arms import POSTURE_COLUMN, Storage, StorageError, read_opensim_arms, read_storage
from relaxfinger.io.geometry import GeometryError
from relaxfinger.io.problem import ProblemError, load_problem, read_mot_time
from relaxfinger.model.geometry import moment_arms
from relaxfinger.model.params import DEFAULT, MOMENT_ARMS
from relaxfinger.pipeline import solve
from relaxfinger.results import Status

DATA = Path(__file__).resolve().parent / "data" / "opensim"
FINGER = DATA / "finger3"
MTU = DATA / "mtuspline"
FINGER_FILES = {j: FINGER / f"finger3_MuscleAnalysis_MomentArm_{c}_flexion.sto"
                for j, c in (("DIP", "dip"), ("PIP", "pip"), ("MCP", "mcp"))}
MTU_FILES = {j: MTU / f"3DGaitModel2392-scaled_MuscleAnalysis_MomentArm_{c}.sto"
             for j, c in (("DIP", "mtp_angle_l"), ("PIP", "ankle_angle_l"), ("MCP", "hip_flexion_l"))}
MTU_KNEE = MTU / "3DGaitModel2392-scaled_MuscleAnalysis_MomentArm_knee_angle_l.sto"
ALL_STORAGE = sorted(DATA.glob("*/*.sto")) + sorted(DATA.glob("*/*.mot"))
# The finger's own muscles: the flexors as they are, the extensor mechanism's bands
# (over the dorsal hoods, negative in OpenSim's flexion-positive coordinates) flipped.
FINGER_MUSCLES = {"FDP/DIP": "FDP", "FDP/PIP": "FDP", "FDS/PIP": "FDS", "FDP/MCP": "FDP", "FDS/MCP": "FDS",
                  "LU/MCP": "LU", "RI/MCP": "RI", "UI/MCP": "UI",
                  "TE/DIP": "-EDC", "ES/PIP": "-EDC", "RB/PIP": "-RI", "UB/PIP": "-UI", "EDC/MCP": "-EDC"}
# The gait model's muscles standing in for the finger's (real columns, values within the
# limits): toe flexor/extensor at the MTP, ankle muscles, hip flexors and an extensor.
# mtp_angle and ankle_angle are extension (dorsiflexion) positive, hip_flexion flexion positive.
MTU_MUSCLES = {"FDP/DIP": "-flex_dig_l", "TE/DIP": "ext_dig_l",
               "FDP/PIP": "-flex_dig_l", "FDS/PIP": "-flex_hal_l", "ES/PIP": "tib_ant_l", "RB/PIP": "per_tert_l",
               "UB/PIP": "-per_long_l",
               "FDP/MCP": "psoas_l", "FDS/MCP": "iliacus_l", "LU/MCP": "rect_fem_l", "RI/MCP": "add_long_l",
               "UI/MCP": "pect_l", "EDC/MCP": "-glut_max1_l"}


def by_hand(path: Path, row: int) -> dict[str, float]:
    """Row ``row`` of a Storage file, parsed here from the text: the line after
    ``endheader`` names the columns, the rows follow."""
    lines = path.read_text(encoding="utf-8").splitlines()
    end = lines.index("endheader")
    labels = lines[end + 1].split("\t")
    return dict(zip(labels, (float(v) for v in lines[end + 2 + row].split("\t")), strict=True))


def toml_table(d: dict[str, str]) -> str:
    return "{ " + ", ".join(f'"{k}" = "{v}"' for k, v in d.items()) + " }"


# --------------------------------------------------------------------------- CSV tables

N = 7
TRAJECTORY = f'[postures]\ntrajectory = {{ kind = "closing_opening", n = {N} }}\n'


def law_arms(folder: Path) -> np.ndarray:
    """The law's arms at the trajectory's postures."""
    return load_problem(write_problem(folder, "", name="law.toml")).moment_arms_m


def write_problem(folder: Path, model: str, postures: str = TRAJECTORY, name: str = "p.toml") -> Path:
    path = folder / name
    path.write_text(f'name = "arms_demo"\n{postures}{model}', encoding="utf-8")
    return path


def write_csv(path: Path, arms: np.ndarray, columns=MOMENT_ARMS, posture=True, preamble="", tail="\n\n",
              bom=False) -> Path:
    index = [MOMENT_ARMS.index(c) for c in columns]
    head = ([POSTURE_COLUMN] if posture else []) + list(columns)
    rows = [([str(i)] if posture else []) + [repr(float(a[j])) for j in index] for i, a in enumerate(arms)]
    text = preamble + ",".join(head) + "\n" + "".join(",".join(r) + "\n" for r in rows) + tail
    path.write_bytes(("\ufeff" if bom else "").encode() + text.encode("utf-8"))
    return path


TABLE = '[model.moment_arms]\ntable = "arms.csv"\n'


def test_a_csv_table_gives_its_numbers_exactly(tmp_path):
    """The law's arms written to a table (columns shuffled, a BOM, comments, a posture
    column, blank trailing lines) come back bit for bit: repr round-trips a float."""
    theta = load_problem(write_problem(tmp_path, "")).theta
    arms = moment_arms(theta, DEFAULT)
    shuffled = tuple(reversed(MOMENT_ARMS))
    write_csv(tmp_path / "arms.csv", arms, shuffled, preamble="# the law's arms, m\n#\n", bom=True)
    problem = load_problem(write_problem(tmp_path, TABLE))
    assert problem.geometry.kind == "table" and problem.geometry.source.endswith("arms.csv")
    assert np.array_equal(problem.arms, arms)
    assert np.array_equal(problem.moment_arms_m, arms)


def test_a_table_of_the_laws_arms_solves_the_same_problem_bit_for_bit(tmp_path):
    """An independent check that a table geometry is the same problem: every number of
    every posture's answer equals the law's, bit for bit."""
    law = load_problem(write_problem(tmp_path, ""))
    write_csv(tmp_path / "arms.csv", moment_arms(law.theta, DEFAULT), posture=False)
    table = load_problem(write_problem(tmp_path, TABLE, name="t.toml"))
    assert law.arms is None and table.arms is not None
    a, b = solve(law).postures, solve(table).postures
    assert len(a) == len(b) == N
    for p, q in zip(a, b, strict=True):
        assert p.status == q.status == Status.OPTIMAL
        for field in ("moment_arms_m", "force_N", "activation", "beta", "strain", "mext_Nm"):
            assert np.array_equal(getattr(p, field), getattr(q, field), equal_nan=True), field
        assert p.cost == q.cost and p.lower_bound == q.lower_bound


def _csv_case(tmp_path, kind):
    """Write the table of a bad case; returns the words its message must hold."""
    arms = law_arms(tmp_path)
    path = tmp_path / "arms.csv"
    if kind == "absent":
        return ["arms.csv", "cannot read"]
    if kind == "missing":
        write_csv(path, arms, tuple(c for c in MOMENT_ARMS if c != "FDS/MCP"))
        return ["arms.csv: column FDS/MCP: missing; the table needs all 13: FDP/DIP, FDP/PIP"]
    if kind == "twice":
        write_csv(path, arms, tail="")
        text = path.read_text(encoding="utf-8").splitlines()
        text = [ln + ("," + ln.split(",")[6]) for ln in text]  # LU/MCP again, after the posture column
        path.write_text("\n".join(text) + "\n", encoding="utf-8")
        return ["arms.csv: column LU/MCP: twice"]
    if kind == "typo":
        write_csv(path, arms)
        path.write_text(path.read_text(encoding="utf-8").replace("RI/MCP", "RI/MPC", 1), encoding="utf-8")
        return ["arms.csv: column RI/MPC: unknown", "FDP/DIP, FDP/PIP", "posture"]
    if kind == "tabs":
        text = "\t".join(MOMENT_ARMS) + "\n" + "".join("\t".join(map(repr, a)) + "\n" for a in arms)
        path.write_text(text, encoding="utf-8")
        return ["arms.csv: column ", "separated by commas"]
    if kind == "rows":
        write_csv(path, arms[:-1])
        return [f"arms.csv: {N - 1} rows, the problem has {N} postures"]
    if kind == "word":
        write_csv(path, arms)
        lines = path.read_text(encoding="utf-8").splitlines()
        fields = lines[3].split(",")
        fields[1 + MOMENT_ARMS.index("LU/MCP")] = "abc"
        lines[3] = ",".join(fields)
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        return ["arms.csv: column LU/MCP, row 2 (line 4): 'abc' is not a number"]
    if kind in ("negative", "mm", "nan"):
        bad = arms.copy()
        bad[4, MOMENT_ARMS.index("TE/DIP")] = {"negative": -0.004, "mm": 4.0, "nan": np.nan}[kind]
        write_csv(path, bad)
        what = {"negative": "-0.004 m is negative", "mm": "4 m is above 0.05 m", "nan": "nan m is not a finite"}[kind]
        return [f"arms.csv: column TE/DIP: posture 4: {what}"]
    if kind == "posture":
        write_csv(path, arms)
        path.write_text(path.read_text(encoding="utf-8").replace("\n3,", "\n4,", 1), encoding="utf-8")
        return ["arms.csv: column posture, row 3 (line 5): 4, expected 3"]
    if kind == "short":
        write_csv(path, arms)
        lines = path.read_text(encoding="utf-8").splitlines()
        lines[2] = lines[2].rsplit(",", 1)[0]
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        return ["arms.csv: row 1 (line 3): 13 values, the header names 14 columns"]
    assert kind == "empty"
    path.write_text("# nothing but a comment\n\n", encoding="utf-8")
    return ["arms.csv: no header row"]


CSV_CASES = ("absent", "missing", "twice", "typo", "tabs", "rows", "word", "negative", "mm", "nan", "posture",
             "short", "empty")


@pytest.mark.parametrize("kind", CSV_CASES)
def test_every_mistake_in_a_table_is_one_line_naming_file_and_column(tmp_path, kind):
    words = _csv_case(tmp_path, kind)
    src = write_problem(tmp_path, TABLE)
    with pytest.raises(ProblemError) as err:
        load_problem(src)
    msg = str(err.value)
    assert err.value.key == "model.moment_arms.table"
    assert msg.startswith(f"{src}: model.moment_arms.table: ") and "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_cli_validate_reports_a_bad_table_on_one_line_and_exits_2(tmp_path):
    _csv_case(tmp_path, "missing")
    src = write_problem(tmp_path, TABLE)
    proc = subprocess.run([sys.executable, "-m", "relaxfinger", "validate", str(src)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "p.toml: model.moment_arms.table: arms.csv: column FDS/MCP: missing" in lines[0]


def test_a_table_does_not_take_a_law_beside_it(tmp_path):
    write_csv(tmp_path / "arms.csv", law_arms(tmp_path))
    src = write_problem(tmp_path, TABLE + '"RI/MCP" = 0.005\n')
    with pytest.raises(ProblemError, match="a law for RI/MCP does not apply"):
        load_problem(src)


# --------------------------------------------------------------------------- the Storage reader


@pytest.mark.parametrize("path", ALL_STORAGE, ids=lambda p: p.name)
def test_read_storage_gives_the_numbers_of_the_file_text(path):
    table = read_storage(path)
    assert isinstance(table, Storage) and table.labels[0] == "time"
    assert table.data.shape[1] == len(table.labels) and not table.data.flags.writeable
    assert table.data.shape[0] >= 10
    for row in (0, 3, table.data.shape[0] - 1):
        hand = by_hand(path, row)
        assert list(hand) == list(table.labels)
        assert [table.column(k)[row] for k in hand] == list(hand.values())


def test_the_headers_of_opensim_3_and_4():
    """OpenSim 3.3 (version=1, inDegrees=no, and "Angles are in degrees." in the free
    text, which OpenSim reads only in files without a version), OpenSim 4.6's Storage
    (version=1) and its table adapter (version=3, OpenSimVersion=)."""
    knee = read_storage(MTU_KNEE)
    assert knee.name == "MomentArm_knee_angle_l"
    assert dict(knee.header) == {"version": "1", "nRows": "10", "nColumns": "93", "inDegrees": "no"}
    assert knee.in_degrees is False and knee.data.shape == (10, 93)
    arm = read_storage(FINGER_FILES["PIP"])
    assert arm.name == "MomentArm_pip_flexion" and arm.header["version"] == "1" and not arm.in_degrees
    assert arm.labels == ("time", "FDP", "FDS", "EDC", "LU", "RI", "UI")
    mot = read_storage(FINGER / "finger_motion.mot")
    assert mot.in_degrees and mot.labels == ("time", "mcp_flexion", "pip_flexion", "dip_flexion")
    v3 = read_storage(FINGER / "finger_motion_table.sto")
    assert v3.header["version"] == "3" and v3.header["OpenSimVersion"].startswith("4.6") and v3.in_degrees
    assert v3.labels == mot.labels
    assert np.allclose(v3.data, mot.data, rtol=0, atol=5e-9)  # the same motion, printed to other digits
    assert v3.column("pip_flexion")[5] == 40.0 and mot.column("time")[10] == 1.0
    with pytest.raises(KeyError):
        mot.column("wrist_flexion")


def test_a_version_0_file_says_its_unit_in_its_text(tmp_path):
    """Hand-written in the format of OpenSim's version-0 files (no version line; the
    unit in the description), as OpenSim 2 and 3 analyses wrote them."""
    text = ("MomentArm_block_ty\nnRows=2\nnColumns=2\n\nThis analysis gathers basic information.\n"
            "Units are S.I. units (second, meters, Newtons, ...)\nAngles are in degrees.\n\nendheader\n"
            "time\tmuscle\n      0.00000000\t      0.01000000\n      0.10000000\t      0.02000000\n")
    (tmp_path / "v0.sto").write_text(text, encoding="utf-8")
    table = read_storage(tmp_path / "v0.sto")
    assert table.in_degrees and table.name == "MomentArm_block_ty" and table.column("muscle").tolist() == [0.01, 0.02]
    (tmp_path / "v1.sto").write_text(text.replace("nRows=2", "version=1\nnRows=2"), encoding="utf-8")
    assert not read_storage(tmp_path / "v1.sto").in_degrees  # version 1: only inDegrees= counts


@pytest.mark.parametrize("header, suffix, degrees", [
    ("", ".mot", True), ("", ".sto", False), ("version=1\n", ".mot", False),
    ("version=1\ninDegrees=yes\n", ".sto", True), ("version=1\ninDegrees=y\n", ".sto", True),
])
def test_the_unit_of_angles_is_taken_as_opensim_takes_it(tmp_path, header, suffix, degrees):
    """Hand-written headers: a version-0 .mot (SIMM's) is in degrees, as OpenSim's
    Storage reader has it (checked against it where installed); one that says
    inDegrees=no contradicts itself and is refused (tests/test_storage_reader.py)."""
    path = tmp_path / f"motion{suffix}"
    path.write_text(f"motion\n{header}nRows=1\nnColumns=2\nendheader\ntime\tpip_flexion\n0\t30\n", encoding="utf-8")
    assert read_storage(path).in_degrees is degrees
    try:
        import opensim as osim
    except ImportError:
        return
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("warn")
    assert osim.Storage(str(path)).isInDegrees() is degrees


def test_opensims_own_readers_read_the_same_numbers():
    """OpenSim's Storage and TimeSeriesTable on every committed file: the same labels,
    numbers and unit as read_storage."""
    osim = pytest.importorskip("opensim")
    osim.Logger.removeFileSink()  # no opensim.log in the working folder
    osim.Logger.setLevelString("warn")
    for path in ALL_STORAGE:
        ours = read_storage(path)
        theirs = osim.Storage(str(path))
        labels = theirs.getColumnLabels()
        assert tuple(labels.get(i) for i in range(labels.getSize())) == ours.labels, path
        assert theirs.isInDegrees() == ours.in_degrees, path
        rows = []
        for i in range(theirs.getSize()):
            state = theirs.getStateVector(i)
            rows.append([state.getTime()] + [state.getData().get(j) for j in range(state.getSize())])
        assert np.array_equal(np.array(rows), ours.data), path
        if ours.header.get("version", "0") != "0":
            table = osim.TimeSeriesTable(str(path))
            assert np.array_equal(np.array(table.getIndependentColumn()), ours.column("time")), path
            assert tuple(table.getColumnLabels()) == ours.labels[1:], path
            assert np.array_equal(table.getMatrix().to_numpy(), ours.data[:, 1:]), path


def _edited(tmp_path, path: Path, old: str, new: str) -> Path:
    """A copy of a real file with one piece of text replaced (hand-edited)."""
    text = path.read_text(encoding="utf-8")
    assert old in text
    out = tmp_path / path.name
    out.write_text(text.replace(old, new, 1), encoding="utf-8")
    return out


@pytest.mark.parametrize("old, new, words", [
    ("endheader\n", "", "no 'endheader' line (not an OpenSim Storage file"),
    ("nRows=11", "nRows=12", "nRows=12 in the header, but the file has 11 data rows"),
    ("nColumns=7", "nColumns=6", "nColumns=6 in the header, but the file has 7 columns"),
    ("nRows=11", "nRows=eleven", "nRows=eleven in the header is not a whole number"),
    ("-0.00400000\n", "-0.004OO000\n", "column UI, row 2 (line 15): '-0.004OO000' is not a number"),
    ("\t     -0.00400000\n", "\n", "row 2 (line 15): 6 values, the column line names 7 columns"),
    ("\tRI\t", "\tFDP\t", "column FDP: twice in the column line"),
])
def test_a_broken_storage_file_is_one_line_naming_it(tmp_path, old, new, words):
    path = _edited(tmp_path, FINGER_FILES["PIP"], old, new)
    with pytest.raises(StorageError) as err:
        read_storage(path)
    assert str(err.value).startswith("finger3_MuscleAnalysis_MomentArm_pip_flexion.sto: ")
    assert words in str(err.value) and "\n" not in str(err.value)


# --------------------------------------------------------------------------- OpenSim moment arms


def test_the_finger_arms_are_the_files_numbers_with_the_mappings_signs():
    arms = read_opensim_arms(FINGER_FILES, FINGER_MUSCLES, 11, None)
    assert arms.shape == (11, 13) and np.all(arms >= 0)
    for row in (0, 6, 10):
        files = {j: by_hand(p, row) for j, p in FINGER_FILES.items()}
        for k, name in enumerate(MOMENT_ARMS):
            spec, joint = FINGER_MUSCLES[name], name.split("/")[1]
            sign = -1.0 if spec.startswith("-") else 1.0
            assert arms[row, k] == sign * files[joint][spec.lstrip("-")], (name, row)
    # the values as printed: TE/DIP is EDC's DIP arm flipped, FDP/MCP as it is
    assert arms[0, MOMENT_ARMS.index("TE/DIP")] == 0.00387317
    assert arms[10, MOMENT_ARMS.index("FDP/MCP")] == 0.01259179
    assert arms[3, MOMENT_ARMS.index("ES/PIP")] == 0.00411928


def test_the_rows_match_the_motions_times():
    times = read_mot_time(FINGER / "finger_motion.mot")
    assert times is not None and times.tolist() == [round(0.1 * i, 10) for i in range(11)]
    assert np.array_equal(read_opensim_arms(FINGER_FILES, FINGER_MUSCLES, 11, times),
                          read_opensim_arms(FINGER_FILES, FINGER_MUSCLES, 11, None))
    late = times.copy()
    late[7:] += 0.05
    with pytest.raises(GeometryError) as err:
        read_opensim_arms(FINGER_FILES, FINGER_MUSCLES, 11, late)
    assert err.value.key == "model.moment_arms.opensim"
    assert str(err.value).startswith("finger3_MuscleAnalysis_MomentArm_dip_flexion.sto: column time, row 7: 0.7 s, "
                                     "but the motion's time there is 0.75 s")
    # within the tolerance (OpenSim prints 8 decimals) is a match
    read_opensim_arms(FINGER_FILES, FINGER_MUSCLES, 11, times + 4e-7)


def test_the_three_files_must_share_their_times_without_a_motion(tmp_path):
    files = dict(FINGER_FILES, MCP=_edited(tmp_path, FINGER_FILES["MCP"], "0.30000000\t", "0.30100000\t"))
    with pytest.raises(GeometryError, match="_mcp_flexion.sto: column time, row 3: 0.301 s, but "
                                            "finger3_MuscleAnalysis_MomentArm_dip_flexion.sto's time there is 0.3 s"):
        read_opensim_arms(files, FINGER_MUSCLES, 11, None)


OPENSIM = "[model.moment_arms.opensim]\nDIP = \"{DIP}\"\nPIP = \"{PIP}\"\nMCP = \"{MCP}\"\nmuscles = {muscles}\n"
FINGER_MOT = f'[postures]\nmot = {{ file = "{FINGER / "finger_motion.mot"}", ' \
             'columns = ["dip_flexion", "pip_flexion", "mcp_flexion"] }\n'


def opensim_model(files=FINGER_FILES, muscles=FINGER_MUSCLES) -> str:
    return OPENSIM.format(muscles=toml_table(muscles), **{j: str(p) for j, p in files.items()})


def test_a_problem_with_opensim_arms_end_to_end(tmp_path, capsys):
    """The finger's MuscleAnalysis at the postures of the .mot it ran over: the problem's
    arms are the files', every posture solves, and validate names the geometry."""
    src = write_problem(tmp_path, opensim_model(), FINGER_MOT)
    problem = load_problem(src)
    assert problem.n == 11 and problem.geometry.kind == "opensim"
    assert "finger3_MuscleAnalysis_MomentArm_pip_flexion.sto" in problem.geometry.source
    np.testing.assert_allclose(np.degrees(problem.theta[10]), [60.0, 80.0, 70.0], rtol=1e-12)
    assert np.array_equal(problem.arms, read_opensim_arms(FINGER_FILES, FINGER_MUSCLES, 11, problem.times))
    assert problem.arms[5, MOMENT_ARMS.index("FDS/MCP")] == by_hand(FINGER_FILES["MCP"], 5)["FDS"]
    result = solve(problem)
    assert [p.status for p in result.postures] == [Status.OPTIMAL] * 11
    assert np.array_equal(result.postures[4].moment_arms_m, problem.arms[4])
    code, out, err = run(capsys, "validate", src)
    assert code == 0, err
    assert "opensim" in out.lower()


def test_real_opensim_3_files_of_another_model_load_as_a_problem(tmp_path):
    """OpenSim 3.3's MuscleAnalysis of gait2392 (the motion it ran over gives the
    postures and the times): the mapping names real columns, the signs flip where the
    coordinate is extension positive."""
    mot = (f'[postures]\nmot = {{ file = "{MTU / "angles_0.sto"}", '
           'columns = ["knee_angle_r", "ankle_angle_l", "hip_flexion_r"] }\n')
    problem = load_problem(write_problem(tmp_path, opensim_model(MTU_FILES, MTU_MUSCLES), mot))
    assert problem.n == 10 and problem.times is not None
    for row in (0, 9):
        ankle = by_hand(MTU_FILES["PIP"], row)
        assert problem.arms[row, MOMENT_ARMS.index("FDS/PIP")] == -ankle["flex_hal_l"]
        assert problem.arms[row, MOMENT_ARMS.index("ES/PIP")] == ankle["tib_ant_l"]
    assert problem.arms[0, MOMENT_ARMS.index("EDC/MCP")] == 0.04485998  # -glut_max1_l at the hip


def _opensim_case(tmp_path, kind):
    """(files, muscles, postures) of a bad case and the words its message must hold."""
    files, muscles, postures = dict(FINGER_FILES), dict(FINGER_MUSCLES), FINGER_MOT
    if kind == "absent":
        files["PIP"] = tmp_path / "hand_MuscleAnalysis_MomentArm_pip.sto"
        words = ["hand_MuscleAnalysis_MomentArm_pip.sto: cannot read"]
    elif kind == "not_storage":
        files["PIP"] = tmp_path / "arms.csv"
        write_csv(files["PIP"], law_arms(tmp_path))
        words = ["arms.csv: no 'endheader' line"]
    elif kind == "no_column":
        muscles["FDP/PIP"] = "FDPM"
        words = ["finger3_MuscleAnalysis_MomentArm_pip_flexion.sto: no column FDPM for FDP/PIP "
                 "(columns: time, FDP, FDS, EDC, LU, RI, UI)"]
    elif kind == "long_list":
        files = dict(MTU_FILES)
        muscles = dict(MTU_MUSCLES, **{"FDP/MCP": "FDPM"})
        postures = f'[postures]\nmot = {{ file = "{MTU / "angles_0.sto"}", columns = ["knee_angle_r", ' \
                   '"ankle_angle_l", "hip_flexion_r"] }\n'
        words = ["hip_flexion_l.sto: no column FDPM for FDP/MCP (columns: time, glut_med1_r, glut_med2_r",
                 "semiten_r, bifemlh_r, ... (83 more))"]
    elif kind == "rows":
        postures = '[postures]\nangles = [[0.1, 0.2, 0.3], [0.2, 0.3, 0.4], [0.3, 0.4, 0.5]]\n'
        words = ["finger3_MuscleAnalysis_MomentArm_dip_flexion.sto: 11 rows, the problem has 3 postures"]
    elif kind == "word":
        files["MCP"] = _edited(tmp_path, FINGER_FILES["MCP"], "0.01126260", "0.0112x260")
        words = ["finger3_MuscleAnalysis_MomentArm_mcp_flexion.sto: column FDP, row 4 (line 17): '0.0112x260' "
                 "is not a number"]
    elif kind == "sign":
        muscles["ES/PIP"] = "EDC"
        words = ["finger3_MuscleAnalysis_MomentArm_pip_flexion.sto: column EDC (EDC for ES/PIP): posture 0: "
                 "-0.00538059 m is negative", "flip the sign in the mapping"]
    elif kind == "flipped_flexor":
        muscles["FDS/MCP"] = "-FDS"
        words = ["column FDS (-FDS for FDS/MCP): posture 0: -0.0112594 m is negative"]
    elif kind == "too_long":
        files = dict(MTU_FILES, PIP=MTU_KNEE)
        muscles = dict(MTU_MUSCLES, **{"FDS/PIP": "rect_fem_l"})
        postures = f'[postures]\nmot = {{ file = "{MTU / "angles_0.sto"}", columns = ["knee_angle_r", ' \
                   '"ankle_angle_l", "hip_flexion_r"] }\n'
        words = ["knee_angle_l.sto: column rect_fem_l (rect_fem_l for FDS/PIP): posture 0: 0.0510948 m is above "
                 "0.05 m"]
    else:
        assert kind == "times"
        mot = _edited(tmp_path, FINGER / "finger_motion.mot", "0.40000000\t", "0.45000000\t")
        postures = FINGER_MOT.replace(str(FINGER / "finger_motion.mot"), str(mot))
        words = ["finger3_MuscleAnalysis_MomentArm_dip_flexion.sto: column time, row 4: 0.4 s, but the motion's "
                 "time there is 0.45 s"]
    return files, muscles, postures, words


OPENSIM_CASES = ("absent", "not_storage", "no_column", "long_list", "rows", "word", "sign", "flipped_flexor",
                 "too_long", "times")


@pytest.mark.parametrize("kind", OPENSIM_CASES)
def test_every_mistake_in_opensim_input_is_one_line_naming_file_and_column(tmp_path, kind):
    files, muscles, postures, words = _opensim_case(tmp_path, kind)
    src = write_problem(tmp_path, opensim_model(files, muscles), postures)
    with pytest.raises(ProblemError) as err:
        load_problem(src)
    msg = str(err.value)
    assert err.value.key == "model.moment_arms.opensim"
    assert msg.startswith(f"{src}: model.moment_arms.opensim: ") and "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


def test_cli_validate_reports_a_bad_mapping_on_one_line_and_exits_2(tmp_path, capsys):
    files, muscles, postures, _ = _opensim_case(tmp_path, "sign")
    code, out, err = run(capsys, "validate", write_problem(tmp_path, opensim_model(files, muscles), postures))
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert "model.moment_arms.opensim: finger3_MuscleAnalysis_MomentArm_pip_flexion.sto: column EDC" in err
