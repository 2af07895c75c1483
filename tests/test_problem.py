"""Problem files: loading, unit conversion, the trajectory, loads and strict validation."""

from __future__ import annotations

import math
import pickle
from pathlib import Path

import numpy as np
import pytest

from relaxfinger.io.problem import Problem, ProblemError, load_problem, problem_from_arrays
from relaxfinger.model.geometry import fingertip_moments, gravity_moments
from relaxfinger.model.params import DEFAULT, JOINTS, MOMENT_ARMS

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"

BASE = """\
name = "case"
[postures]
angles = [[0.1, 0.2, 0.3]]
"""


def write(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def load_text(tmp_path: Path, text: str) -> Problem:
    return load_problem(write(tmp_path, text))


# --------------------------------------------------------------------------- good files


def test_table2_values():
    p = load_problem(PROBLEMS / "table2.toml")
    assert p.name == "table2"
    assert p.n == 1
    assert p.load_kind == "moments"
    np.testing.assert_allclose(p.theta, [[2.0735, 2.0735, 2.0735]])
    np.testing.assert_allclose(p.mext, [[0.5e-3, 0.35e-3, 0.15e-3]], rtol=1e-12)
    assert p.fingertip_force is None
    assert p.params is DEFAULT
    assert len(p.sha256) == 64


def test_table2_warns_about_dip_and_pip():
    p = load_problem(PROBLEMS / "table2.toml")
    text = "\n".join(p.warnings)
    assert any("DIP" in w and "posture 0" in w and "118.8" in w for w in p.warnings), text
    assert any("PIP" in w and "posture 0" in w and "−10°…110°" in w for w in p.warnings), text
    # one warning per joint
    assert len(p.warnings) == len({w.split(":")[1].split()[0] for w in p.warnings})


def test_closing_opening_trajectory():
    p = load_problem(PROBLEMS / "closing_opening.toml")
    assert p.n == 300
    assert p.load_kind == "gravity"
    np.testing.assert_array_equal(p.theta[0], 0.0)
    np.testing.assert_array_equal(p.theta[299], 0.0)
    peak = np.deg2rad([70, 100, 80])
    np.testing.assert_allclose(p.theta[149], peak, rtol=1e-4)
    np.testing.assert_allclose(p.theta[150], peak, rtol=1e-4)
    assert np.all(p.theta <= peak + 1e-15)
    k = np.arange(300)
    np.testing.assert_allclose(p.theta, np.sin(np.pi * k / 299)[:, None] ** 2 * peak, atol=1e-15)
    np.testing.assert_allclose(p.theta[:150], p.theta[::-1][:150], atol=1e-12)  # symmetric
    # The default motion stays within the usual range; its MCP (80°) passes only the
    # peak of FDS/MCP's bowstring law, 2 atan(9.3/12.0) = 75.55° (docs/model.md §4).
    mcp = 80.0 * np.sin(np.pi * k / 299) ** 2
    past = np.flatnonzero(mcp > math.degrees(2 * math.atan(9.3 / 12.0)))
    (w,) = p.warnings
    assert w.startswith(f"{past.size} of 300 postures ({past[0]}\u2013{past[-1]}): "
                        "FDS/MCP (MCP > 75.6°): past the peak")


def test_closing_opening_gravity_by_hand():
    p = load_problem(PROBLEMS / "closing_opening.toml")
    g = 9.80665
    m1, m2, m3 = 12e-3, 6e-3, 4e-3
    L1, L2, L3 = 47e-3, 28.8e-3, 21e-3
    c = 0.45
    dip = m3 * g * c * L3
    pip = m2 * g * c * L2 + m3 * g * (L2 + c * L3)
    mcp = m1 * g * c * L1 + m2 * g * (L1 + c * L2) + m3 * g * (L1 + L2 + c * L3)
    np.testing.assert_allclose(p.mext[0], [dip, pip, mcp], rtol=1e-12)
    np.testing.assert_allclose(p.mext[0] * 1e3, [0.37, 2.26, 9.36], atol=0.005)
    np.testing.assert_allclose(p.mext, gravity_moments(p.theta, DEFAULT))


def test_defaults_and_units(tmp_path):
    p = load_text(tmp_path, BASE)
    assert p.load_kind == "gravity" and p.description == "" and p.solver == {} and p.warnings == ()
    np.testing.assert_allclose(p.mext, gravity_moments(p.theta))
    p = load_text(tmp_path, 'name = "d"\n[postures]\nunits = "deg"\nangles = [[90, 45, 180]]\n')
    np.testing.assert_allclose(p.theta, [[math.pi / 2, math.pi / 4, math.pi]])
    for units, scale in [("N*m", 1.0), ("N*mm", 1e-3), ("N*cm", 1e-2)]:
        p = load_text(tmp_path, BASE + f'[load]\nkind = "moments"\nunits = "{units}"\nmoments = [1, 2, 3]\n')
        np.testing.assert_allclose(p.mext, [[scale, 2 * scale, 3 * scale]])
    p = load_text(tmp_path, BASE + '[load]\nkind = "moments"\nmoments = [1, 2, 3]\n')  # N*m default
    np.testing.assert_allclose(p.mext, [[1, 2, 3]])


def test_trajectory_defaults(tmp_path):
    p = load_text(tmp_path, 'name = "t"\n[postures]\ntrajectory = { kind = "closing_opening" }\n')
    assert p.n == 300
    np.testing.assert_allclose(p.theta.max(axis=0), np.deg2rad([70, 100, 80]), rtol=1e-4)
    p = load_text(tmp_path, 'name = "t"\n[postures]\n'
                            'trajectory = { kind = "closing_opening", n = 3, max_flexion_deg = [10, 20, 30] }\n')
    np.testing.assert_allclose(p.theta, [[0, 0, 0], np.deg2rad([10, 20, 30]), [0, 0, 0]], atol=1e-15)


def test_per_posture_moments_and_fingertip(tmp_path):
    two = 'name = "two"\n[postures]\nangles = [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]]\n'
    p = load_text(tmp_path, two + '[load]\nkind = "moments"\nunits = "N*mm"\nmoments = [[1, 2, 3], [4, 5, 6]]\n')
    np.testing.assert_allclose(p.mext, [[1e-3, 2e-3, 3e-3], [4e-3, 5e-3, 6e-3]])
    p = load_text(tmp_path, two + '[load]\nkind = "fingertip"\nforce = [0.5, 1.0]\n')
    assert p.load_kind == "fingertip"
    np.testing.assert_allclose(p.fingertip_force, [[0.5, 1.0], [0.5, 1.0]])
    expected = gravity_moments(p.theta) + fingertip_moments(p.theta, [0.5, 1.0])
    np.testing.assert_allclose(p.mext, expected)
    p = load_text(tmp_path, two + '[load]\nkind = "fingertip"\nforce = [[0, 1], [0, 2]]\n')
    np.testing.assert_allclose(p.mext[1], gravity_moments(p.theta[1]) + fingertip_moments(p.theta[1], [0, 2]))


def test_model_overrides_and_solver(tmp_path):
    text = BASE + """
[load]
kind = "gravity"
[model]
fmax = { LU = 12.0 }
segment_mass = { P3 = 0.008 }
[model.moment_arms]
"RI/MCP" = 0.005
"FDP/DIP" = { h = 0.005, d = 0.004, law = "bowstring" }
[solver]
method = "lifted"
qp_solver = "OSQP"
tolerance = 1e-9
max_iterations = 50
starts = 4
seed = 7
"""
    p = load_text(tmp_path, text)
    assert p.params.fmax[2] == 12.0
    assert p.params.moment_arms["RI/MCP"].law == "constant"
    assert p.params.moment_arms["RI/MCP"].h == 0.005
    assert p.params.moment_arms["FDP/DIP"].h == 0.005
    assert p.solver == {"method": "lifted", "qp_solver": "OSQP", "tolerance": 1e-9,
                        "max_iterations": 50, "starts": 4, "seed": 7}
    # the gravity load uses the overridden masses
    np.testing.assert_allclose(p.mext, gravity_moments(p.theta, p.params))
    assert not np.allclose(p.mext, gravity_moments(p.theta, DEFAULT))
    assert p.moment_arms_m[0, MOMENT_ARMS.index("RI/MCP")] == 0.005


def test_readme_examples_are_valid(tmp_path):
    """The [model] and [solver] blocks of problems/README.md load as written."""
    readme = (PROBLEMS / "README.md").read_text(encoding="utf-8")
    blocks = [b.split("```", 1)[0] for b in readme.split("```toml\n")[1:]]
    model = next(b for b in blocks if b.startswith("[model]"))
    solver = next(b for b in blocks if b.startswith("[solver]"))
    p = load_text(tmp_path, BASE + model + solver)
    assert p.params.fmax[2] == 12.0 and p.solver["method"] == "alternating"
    # The .mot example names its file and columns; give it one with those columns.
    (tmp_path / "motion.mot").write_text(
        "m\nversion=1\ninDegrees=yes\nendheader\ntime\tdip_flexion\tpip_flexion\tmcp_flexion\n0\t10\t20\t30\n",
        encoding="utf-8")
    for b in blocks:
        if b.startswith("[postures]"):
            load_text(tmp_path, 'name = "x"\n' + b)
        elif b.startswith("[load]"):
            load_text(tmp_path, BASE + b)


def test_problem_is_read_only_and_picklable_error(tmp_path):
    p = load_text(tmp_path, BASE)
    with pytest.raises(ValueError):
        p.theta[0, 0] = 1.0
    with pytest.raises(AttributeError):
        p.name = "other"  # type: ignore[misc]
    err = ProblemError("f.toml", "name", "bad")
    again = pickle.loads(pickle.dumps(err))
    assert str(again) == str(err) == "f.toml: name: bad"
    assert (again.file, again.key) == ("f.toml", "name")


def test_sha256_is_of_the_file_bytes(tmp_path):
    import hashlib

    path = write(tmp_path, BASE)
    assert load_problem(path).sha256 == hashlib.sha256(path.read_bytes()).hexdigest()


def test_validate_json_document():
    p = load_problem(PROBLEMS / "table2.toml")
    doc = p.to_validate_json()
    for key in ("problem", "description", "postures", "warnings"):
        assert key in doc
    assert doc["problem"] == "table2"
    (post,) = doc["postures"]
    assert post["index"] == 0
    assert list(post["angles_rad"]) == list(JOINTS)
    assert post["mext_Nm"] == pytest.approx({"DIP": 0.5e-3, "PIP": 0.35e-3, "MCP": 0.15e-3})
    assert list(post["moment_arms_m"]) == list(MOMENT_ARMS) and len(post["moment_arms_m"]) == 13
    assert post["moment_arms_m"]["TE/DIP"] == pytest.approx(4.0e-3)
    assert isinstance(doc["warnings"], list) and len(doc["warnings"]) >= 2


# --------------------------------------------------------------------------- from arrays


def test_problem_from_arrays():
    p = problem_from_arrays("arr", [2.0735] * 3, [0.5e-3, 0.35e-3, 0.15e-3])
    assert p.n == 1 and p.load_kind == "moments" and p.path == "<arrays>"
    np.testing.assert_allclose(p.mext, [[0.5e-3, 0.35e-3, 0.15e-3]])
    assert any("DIP" in w for w in p.warnings)
    theta = np.zeros((4, 3))
    p = problem_from_arrays("arr", theta)
    assert p.load_kind == "gravity" and p.n == 4
    np.testing.assert_allclose(p.mext, gravity_moments(theta))
    p = problem_from_arrays("arr", theta, fingertip_force=[0, 1])
    assert p.load_kind == "fingertip" and p.fingertip_force.shape == (4, 2)
    p = problem_from_arrays("arr", theta, np.ones((4, 3)), solver={"method": "slsqp"})
    assert p.solver == {"method": "slsqp"}


@pytest.mark.parametrize(
    "kwargs, key",
    [
        (dict(name="Bad Name", theta=[0, 0, 0]), "name"),
        (dict(name="a", theta=[0, 0]), "postures.angles[0]"),
        (dict(name="a", theta=[0, 0, float("nan")]), "postures.angles[0][2]"),
        (dict(name="a", theta=[0, 0, 4.0]), "postures.angles[0][2]"),
        (dict(name="a", theta=np.zeros((0, 3))), "postures.angles"),
        (dict(name="a", theta=np.zeros((2, 3)), mext=np.zeros((3, 3))), "load.moments"),
        (dict(name="a", theta=[0, 0, 0], mext=[0, 0, float("inf")]), "load.moments[2]"),
        (dict(name="a", theta=[0, 0, 0], solver={"method": "magic"}), "solver.method"),
        (dict(name="a", theta=[0, 0, 0], fingertip_force=[1, 2, 3]), "load.force"),
    ],
)
def test_problem_from_arrays_rejects(kwargs, key):
    with pytest.raises(ProblemError) as info:
        problem_from_arrays(**kwargs)
    assert info.value.file == "<arrays>"
    assert info.value.key == key, str(info.value)


# --------------------------------------------------------------------------- bad files

TWO = 'name = "two"\n[postures]\nangles = [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]]\n'

#: (file text, key the message must name, a fragment of what was expected)
BAD = {
    "not_toml": ('name = "x"\n[postures\nangles = 1\n', None, "line 2"),
    "unknown_top": ("colour = 1\n" + BASE, "colour", "unknown key"),
    "unknown_postures": ('name = "x"\n[postures]\nangles = [[0, 0, 0]]\nextra = 1\n', "postures.extra", "unknown key"),
    "unknown_trajectory": ('name = "x"\n[postures]\ntrajectory = { kind = "closing_opening", speed = 2 }\n',
                           "postures.trajectory.speed", "unknown key"),
    "unknown_load": (BASE + '[load]\nkind = "gravity"\nstrength = 2\n', "load.strength", "unknown key"),
    "unknown_model": (BASE + "[model]\nfmaxx = { LU = 1.0 }\n", "model.fmaxx", "unknown"),
    "unknown_muscle": (BASE + "[model]\nfmax = { XX = 1.0 }\n", "model.fmax.XX", "unknown"),
    "unknown_arm": (BASE + '[model.moment_arms]\n"XX/DIP" = 0.004\n', "model.moment_arms.XX/DIP", "unknown"),
    "unknown_solver": (BASE + "[solver]\nspeed = 1\n", "solver.speed", "unknown key"),
    "name_missing": ('[postures]\nangles = [[0, 0, 0]]\n', "name", "missing"),
    "name_bad": ('name = "Table 2"\n[postures]\nangles = [[0, 0, 0]]\n', "name", "[a-z0-9_-]+"),
    "name_not_string": ('name = 3\n[postures]\nangles = [[0, 0, 0]]\n', "name", "string"),
    "description_not_string": ("description = 3\n" + BASE, "description", "string"),
    "postures_missing": ('name = "x"\n', "postures", "missing"),
    "postures_not_table": ('name = "x"\npostures = 3\n', "postures", "table"),
    "postures_empty": ('name = "x"\n[postures]\nangles = []\n', "postures.angles", "at least one"),
    "postures_both": ('name = "x"\n[postures]\nangles = [[0, 0, 0]]\ntrajectory = { kind = "closing_opening" }\n',
                      "postures", "not both"),
    "postures_neither": ('name = "x"\n[postures]\nunits = "rad"\n', "postures", "angles"),
    "flat_angles": ('name = "x"\n[postures]\nangles = [0, 0, 0]\n', "postures.angles", "triples"),
    "triple_short": ('name = "x"\n[postures]\nangles = [[0, 0, 0], [0, 0]]\n', "postures.angles[1]", "3 numbers"),
    "triple_long": ('name = "x"\n[postures]\nangles = [[0, 0, 0, 0]]\n', "postures.angles[0]", "3 numbers"),
    "angle_string": ('name = "x"\n[postures]\nangles = [[0, "a", 0]]\n', "postures.angles[0][1]", "number"),
    "angle_bool": ('name = "x"\n[postures]\nangles = [[0, true, 0]]\n', "postures.angles[0][1]", "number"),
    "angle_nan": ('name = "x"\n[postures]\nangles = [[0, nan, 0]]\n', "postures.angles[0][1]", "finite"),
    "angle_inf": ('name = "x"\n[postures]\nangles = [[0, 0, inf]]\n', "postures.angles[0][2]", "finite"),
    "angle_too_big": ('name = "x"\n[postures]\nangles = [[3.2, 0, 0]]\n', "postures.angles[0][0]", "[-pi/2, pi]"),
    "angle_too_small_deg": ('name = "x"\n[postures]\nunits = "deg"\nangles = [[0, 0, -91]]\n',
                            "postures.angles[0][2]", "[-pi/2, pi]"),
    "angle_units": ('name = "x"\n[postures]\nunits = "grad"\nangles = [[0, 0, 0]]\n', "postures.units", "deg"),
    "units_with_trajectory": ('name = "x"\n[postures]\nunits = "deg"\ntrajectory = { kind = "closing_opening" }\n',
                              "postures.units", "max_flexion_deg"),
    "trajectory_kind": ('name = "x"\n[postures]\ntrajectory = { kind = "waving" }\n',
                        "postures.trajectory.kind", "closing_opening"),
    "trajectory_kind_missing": ('name = "x"\n[postures]\ntrajectory = { n = 10 }\n',
                                "postures.trajectory.kind", "closing_opening"),
    "trajectory_n_small": ('name = "x"\n[postures]\ntrajectory = { kind = "closing_opening", n = 1 }\n',
                           "postures.trajectory.n", "an integer 2…1000000"),
    "trajectory_n_float": ('name = "x"\n[postures]\ntrajectory = { kind = "closing_opening", n = 10.5 }\n',
                           "postures.trajectory.n", "integer"),
    "trajectory_n_string": ('name = "x"\n[postures]\ntrajectory = { kind = "closing_opening", n = "300" }\n',
                            "postures.trajectory.n", "integer"),
    "trajectory_max_short": ('name = "x"\n[postures]\n'
                             'trajectory = { kind = "closing_opening", max_flexion_deg = [70, 100] }\n',
                             "postures.trajectory.max_flexion_deg", "3 numbers"),
    "trajectory_max_big": ('name = "x"\n[postures]\n'
                           'trajectory = { kind = "closing_opening", max_flexion_deg = [70, 200, 80] }\n',
                           "postures.trajectory.max_flexion_deg[1]", "[-pi/2, pi]"),
    "load_kind": (BASE + '[load]\nkind = "wind"\n', "load.kind", "moments, gravity, fingertip"),
    "load_not_table": ('load = "gravity"\n' + BASE, "load", "table"),
    "moment_units": (BASE + '[load]\nkind = "moments"\nunits = "kN*m"\nmoments = [1, 2, 3]\n', "load.units", "N*mm"),
    "moments_missing": (BASE + '[load]\nkind = "moments"\n', "load.moments", "missing"),
    "moments_short": (BASE + '[load]\nkind = "moments"\nmoments = [1, 2]\n', "load.moments", "3 numbers"),
    "moments_nan": (BASE + '[load]\nkind = "moments"\nmoments = [1, nan, 2]\n', "load.moments[1]", "finite"),
    "moments_per_posture_count": (TWO + '[load]\nkind = "moments"\nmoments = [[1, 2, 3], [1, 2, 3], [1, 2, 3]]\n',
                                  "load.moments", "one per posture (2), got 3"),
    "moments_per_posture_shape": (TWO + '[load]\nkind = "moments"\nmoments = [[1, 2, 3], [1, 2]]\n',
                                  "load.moments[1]", "3 numbers"),
    "moments_mixed": (TWO + '[load]\nkind = "moments"\nmoments = [[1, 2, 3], 1, 2]\n', "load.moments", "mixture"),
    "moments_with_gravity": (BASE + '[load]\nkind = "gravity"\nmoments = [1, 2, 3]\n', "load.moments",
                             "kind = \"moments\""),
    "moments_default_kind": (BASE + '[load]\nmoments = [1, 2, 3]\n', "load.moments", "kind = \"moments\""),
    "units_with_gravity": (BASE + '[load]\nunits = "N*mm"\n', "load.units", "kind = \"moments\""),
    "force_with_moments": (BASE + '[load]\nkind = "moments"\nmoments = [1, 2, 3]\nforce = [0, 1]\n', "load.force",
                           "fingertip"),
    "force_with_gravity": (BASE + '[load]\nforce = [0, 1]\n', "load.force", "fingertip"),
    "fingertip_no_force": (BASE + '[load]\nkind = "fingertip"\n', "load.force", "missing"),
    "fingertip_force_short": (BASE + '[load]\nkind = "fingertip"\nforce = [1]\n', "load.force", "[fx, fy]"),
    "fingertip_force_count": (TWO + '[load]\nkind = "fingertip"\nforce = [[0, 1], [0, 1], [0, 1]]\n',
                              "load.force", "one per posture (2)"),
    "fingertip_force_pair": (TWO + '[load]\nkind = "fingertip"\nforce = [[0, 1], [0, 1, 2]]\n', "load.force[1]",
                             "[fx, fy]"),
    "fingertip_force_inf": (BASE + '[load]\nkind = "fingertip"\nforce = [0, -inf]\n', "load.force[1]", "finite"),
    "fmax_negative": (BASE + "[model]\nfmax = { LU = -1.0 }\n", "model.fmax.LU", "positive"),
    "fmax_zero": (BASE + "[model]\nfmax = { FDP = 0 }\n", "model.fmax.FDP", "positive"),
    "fmax_not_table": (BASE + "[model]\nfmax = 3.0\n", "model.fmax", "table"),
    "fmax_string": (BASE + '[model]\nfmax = { LU = "big" }\n', "model.fmax.LU", "number"),
    "ia_bad": (BASE + "[model]\nia = { LU = 1.5 }\n", "model.ia.LU", "1.5 is outside 0.05…1"),
    "arm_mm": (BASE + '[model.moment_arms]\n"RI/MCP" = 5.0\n', "model.moment_arms.RI/MCP", "0.05 m"),
    "arm_law": (BASE + '[model.moment_arms]\n"RI/MCP" = { h = 0.005, law = "spline" }\n',
                "model.moment_arms.RI/MCP.law", "bowstring"),
    "model_not_table": ('model = 3\n' + BASE, "model", "table"),
    "solver_method": (BASE + '[solver]\nmethod = "magic"\n', "solver.method", "alternating"),
    "solver_method_type": (BASE + '[solver]\nmethod = 1\n', "solver.method", "string"),
    "solver_qp_type": (BASE + '[solver]\nqp_solver = 3\n', "solver.qp_solver", "string"),
    "solver_tolerance": (BASE + '[solver]\ntolerance = 0\n', "solver.tolerance", "positive"),
    "solver_tolerance_type": (BASE + '[solver]\ntolerance = "small"\n', "solver.tolerance", "number"),
    "solver_iterations": (BASE + '[solver]\nmax_iterations = 0\n', "solver.max_iterations", "an integer 1…1000000"),
    "solver_iterations_float": (BASE + '[solver]\nmax_iterations = 10.0\n', "solver.max_iterations", "integer"),
    "solver_starts": (BASE + '[solver]\nstarts = -1\n', "solver.starts", "an integer 1…2147483647"),
    "solver_seed": (BASE + '[solver]\nseed = 1.5\n', "solver.seed", "integer"),
    "solver_not_table": ('solver = "fast"\n' + BASE, "solver", "table"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_file_is_a_problem_error(tmp_path, case):
    text, key, expected = BAD[case]
    path = write(tmp_path, text, f"{case}.toml")
    with pytest.raises(ProblemError) as info:
        load_problem(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(path) + ": "), msg
    assert info.value.file == str(path)
    if key is not None:
        assert info.value.key == key, msg
        assert f": {key}: " in msg, msg
    assert expected in msg, msg


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ProblemError, match="nope.toml: file not found"):
        load_problem(path)


def test_directory_and_binary(tmp_path):
    with pytest.raises(ProblemError, match="directory"):
        load_problem(tmp_path)
    path = tmp_path / "bin.toml"
    path.write_bytes(b"\xff\xfe\x00name")
    with pytest.raises(ProblemError, match="UTF-8"):
        load_problem(path)


# --------------------------------------------------------------------------- warnings


def test_out_of_usual_range_warnings(tmp_path):
    p = load_text(tmp_path, 'name = "w"\n[postures]\nunits = "deg"\nangles = [[-25, 0, 0], [0, 115, 0], [0, 0, 95]]\n')
    assert [w for w in p.warnings if "usual range" in w] == [
        "posture 0: DIP −25.0° outside the usual range −20°…90°",
        "posture 1: PIP 115.0° outside the usual range −10°…110°",
        "posture 2: MCP 95.0° outside the usual range −30°…90°",
    ]
    p = load_text(tmp_path, 'name = "w"\n[postures]\nunits = "deg"\nangles = [[90, 110, 90], [-20, -10, -30]]\n')
    assert not [w for w in p.warnings if "usual range" in w]  # the bounds themselves are usual


def test_many_warnings_are_summarised(tmp_path):
    p = load_text(tmp_path, 'name = "w"\n[postures]\n'
                            'trajectory = { kind = "closing_opening", n = 100, max_flexion_deg = [120, 100, 80] }\n')
    (w,) = [w for w in p.warnings if "usual range" in w]
    assert w.startswith("DIP") is False and "DIP" in w
    assert "of 100 postures" in w and "–" in w and "120.0°" in w
    assert len(w) < 200


# --------------------------------------------------------------------------- bowstring peaks


def _bowstring(p):
    return [w for w in p.warnings if "bowstring" in w]


def test_bowstring_warning_just_below_and_above_the_peak(tmp_path):
    fds = math.degrees(2 * math.atan(9.3 / 12.0))  # FDS/MCP peaks at 75.55°
    fdp = math.degrees(2 * math.atan(8.6 / 10.0))  # FDP/MCP at 81.39°
    angles = [[0, 0, fds - 0.01], [0, 0, fds + 0.01], [0, 0, fdp + 0.01]]
    p = load_text(tmp_path, 'name = "w"\n[postures]\nunits = "deg"\nangles = ' + repr(angles) + "\n")
    assert _bowstring(p) == [
        "posture 1: FDS/MCP (MCP > 75.6°): past the peak θ = 2 atan(d/h) of the bowstring law "
        "r = h cos(θ/2) + d sin(θ/2), where the law is an extrapolation",
        "posture 2: FDP/MCP (MCP > 81.4°), FDS/MCP (MCP > 75.6°): past the peak θ = 2 atan(d/h) of the "
        "bowstring law r = h cos(θ/2) + d sin(θ/2), where the law is an extrapolation",
    ]


def test_bowstring_warning_of_table2_names_five_arms():
    (w,) = _bowstring(load_problem(PROBLEMS / "table2.toml"))
    assert w.startswith("posture 0: FDP/DIP (DIP > 86.1°), FDP/PIP (PIP > 115.8°), FDP/MCP (MCP > 81.4°), "
                        "FDS/MCP (MCP > 75.6°), LU/MCP (MCP > 110.6°): past the peak")


def test_bowstring_warning_follows_overridden_geometry(tmp_path):
    # d = h puts the peak at 2 atan(1) = 90°: MCP 85° is then below it
    p = load_text(tmp_path, 'name = "w"\n[postures]\nunits = "deg"\nangles = [[0, 0, 85]]\n'
                  '[model.moment_arms]\n"FDS/MCP" = { h = 0.012, d = 0.012 }\n"FDP/MCP" = { h = 0.01, d = 0.01 }\n')
    assert _bowstring(p) == []


def test_new_parameters_recompute_the_load_and_warnings_as_a_problem_built_with_them():
    """``with_params`` gives the problem ``problem_from_arrays`` builds with the new
    parameters (the same numbers, bit for bit), keeping the input's identity."""
    theta = np.radians([[10.0, 20.0, 30.0], [85.0, 105.0, 85.0]])
    heavier = DEFAULT.with_overrides({"segment_mass": {"P3": 0.01}, "segment_length": {"P1": 0.05}})
    for kwargs in ({}, {"fingertip_force": [0.5, -1.0]}, {"mext": [0.01, 0.02, 0.03]}):
        before = problem_from_arrays("p", theta, **kwargs)
        after = before.with_params(heavier)
        built = problem_from_arrays("p", theta, params=heavier, **kwargs)
        assert after.params is heavier and after.load_kind == built.load_kind
        assert np.array_equal(after.mext, built.mext) and not after.mext.flags.writeable
        assert after.warnings == built.warnings
        assert (after.path, after.sha256) == (before.path, before.sha256)
    # A given load stays; gravity changes with the distal segment's mass.
    assert np.array_equal(problem_from_arrays("m", theta, [0.01, 0.02, 0.03]).with_params(heavier).mext,
                          np.tile([0.01, 0.02, 0.03], (2, 1)))
    g = problem_from_arrays("g", theta).with_params(heavier)
    np.testing.assert_array_equal(g.mext, gravity_moments(theta, heavier))


def test_the_problem_data_lives_below_the_file_reader():
    """The pipeline reads the problem's data from relaxfinger.model.problem; the file
    reader's ``Problem`` is that class."""
    from relaxfinger.model import problem as model_problem

    assert Problem is model_problem.Problem
    p = problem_from_arrays("x", [0.1, 0.2, 0.3])
    assert isinstance(p, model_problem.Problem)


def test_parameter_sets_compare_and_hash_by_their_values():
    """Two parameter sets built alike are equal and hash alike (a set or a dict key holds
    one of them); any one field changed, array or number or moment arm, tells them apart."""
    import dataclasses

    from relaxfinger.model.params import MomentArm, Parameters

    a, b = Parameters(), Parameters()
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    arms = dict(a.moment_arms)
    arms["FDP/DIP"] = MomentArm("constant", 0.005)
    changed = [a.with_overrides({"fmax": {"FDP": 100.0}}), dataclasses.replace(a, passive_b2=7.5),
               dataclasses.replace(a, moment_arms=arms)]
    assert all(c != a for c in changed) and len({a, *changed}) == 4
    assert (a == "fmax") is False and a != None  # noqa: E711
