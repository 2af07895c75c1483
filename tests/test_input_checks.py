"""Bad input refused before any work, in one line naming what was given: every ``[model]``
number outside its physical range, moment-arm laws that turn negative or grow past
5 cm where the joint moves, keys a law does not take, geometries of zero arms, mistyped
keys (with the nearest suggested), and the Python API's arguments and options of the
wrong type or range. Every published value still loads."""

from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest
from cli_cases import run
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import relaxfinger
from relaxfinger.io.problem import ProblemError, load_problem, problem_from_arrays
from relaxfinger.methods.base import AlternatingOptions, NlpOptions, Options
from relaxfinger.methods.workspace import Workspace
from relaxfinger.model.params import (
    DEFAULT,
    MOMENT_ARMS,
    OVERRIDE_KEYS,
    PER_MUSCLE,
    PER_SEGMENT,
    PHYSICAL_RANGES,
    SCALARS,
    USUAL_RANGE_DEG,
    law_problem,
)
from relaxfinger.pipeline import UsageError, solve, solver_options_from

BASE = 'name = "check"\n[postures]\nangles = [[0.1, 0.2, 0.3]]\n'
TABLE2 = "problems/table2.toml"


def _file(tmp_path, text: str):
    path = tmp_path / "p.toml"
    path.write_text(BASE + text + "\n", encoding="utf-8")
    return path


def _refused(tmp_path, capsys, text: str, key: str, words: str) -> str:
    """The file's ProblemError names ``key`` and says ``words``; validate prints the same
    single line and exits 2."""
    path = _file(tmp_path, text)
    with pytest.raises(ProblemError) as info:
        load_problem(path)
    assert info.value.key == key, str(info.value)
    assert words in info.value.detail, info.value.detail
    code, out, err = run(capsys, "validate", path)
    assert (code, out) == (2, "")
    assert err == f"relaxfinger: error: {path}: {key}: {info.value.detail}\n"
    return info.value.detail


# --------------------------------------------------------------------------- physical ranges

# text in [model], key, words of the message
ABSURD = {
    "passive_b2_1000": ("[model]\npassive_b2 = 1000", "model.passive_b2", "1000 is outside 0.5…50"),
    "passive_b2_1e4": ("[model]\npassive_b2 = 1e4", "model.passive_b2", "10000 is outside 0.5…50"),
    "passive_b2_1e300": ("[model]\npassive_b2 = 1e300", "model.passive_b2", "1e+300 is outside 0.5…50"),
    "passive_b1_1e300": ("[model]\npassive_b1 = 1e300", "model.passive_b1", "1e+300 is outside 0.0001…1"),
    "passive_b1_tiny": ("[model]\npassive_b1 = 1e-12", "model.passive_b1", "1e-12 is outside 0.0001…1"),
    "strain_max_tiny": ("[model]\nstrain_max = 1e-12", "model.strain_max", "1e-12 is outside 0.05…0.95"),
    "strain_max_one": ("[model]\nstrain_max = 0.999", "model.strain_max", "0.999 is outside 0.05…0.95"),
    "gravity_tiny": ("[model]\ngravity = 1e-11", "model.gravity",
                     "1e-11 m/s^2 is neither 0 nor within 0.5…20 m/s^2"),
    "gravity_huge": ("[model]\ngravity = 1e6", "model.gravity", "1e+06 m/s^2 is neither 0 nor within 0.5…20 m/s^2"),
    "segment_mass_tiny": ("[model]\nsegment_mass = { P2 = 1e-12 }", "model.segment_mass.P2",
                          "1e-12 kg is neither 0 nor within 0.0001…0.05 kg"),
    "segment_mass_negative": ("[model]\nsegment_mass = { P1 = -0.01 }", "model.segment_mass.P1",
                              "-0.01 kg is neither 0 nor within 0.0001…0.05 kg"),
}


@pytest.mark.parametrize("case", sorted(ABSURD))
def test_absurd_physics_is_refused_with_its_range(tmp_path, capsys, case):
    _refused(tmp_path, capsys, *ABSURD[case])


def test_every_numeric_model_key_has_a_physical_range():
    assert set(PHYSICAL_RANGES) == set(PER_MUSCLE + PER_SEGMENT + SCALARS)
    assert set(OVERRIDE_KEYS) - set(PHYSICAL_RANGES) == {"moment_arms"}  # checked by law_problem
    for key, rng in PHYSICAL_RANGES.items():
        assert rng.source and np.isfinite([rng.lo, rng.hi]).all(), key


def test_every_default_lies_in_its_range():
    for key, rng in PHYSICAL_RANGES.items():
        values = np.atleast_1d(getattr(DEFAULT, key))
        assert all(rng.contains(float(v)) for v in values), (key, values)
    for name, arm in DEFAULT.moment_arms.items():
        joint = name.split("/")[1]
        assert law_problem(arm, joint) is None, name


# published or physically meaningful values that must keep loading: [model] text, what it gives
PUBLISHED = {
    "allouch_passive": ("passive_b1 = 0.03\npassive_b2 = 7", lambda p: (p.passive_b1, p.passive_b2), (0.03, 7.0)),
    "thelen_passive": ("passive_b1 = 0.0187\npassive_b2 = 6.667", lambda p: (p.passive_b1, p.passive_b2),
                       (0.0187, 6.667)),
    "strain_max_allouch": ("strain_max = 0.5", lambda p: p.strain_max, 0.5),
    "strain_max_wide": ("strain_max = 0.7", lambda p: p.strain_max, 0.7),
    "moon": ("gravity = 1.62", lambda p: p.gravity, 1.62),
    "weightless": ("gravity = 0", lambda p: p.gravity, 0.0),
    "two_g": ("gravity = 19.6", lambda p: p.gravity, 19.6),
    "newborn_phalanx": ("segment_mass = { P3 = 0.0005 }", lambda p: p.segment_mass[2], 0.0005),
    "massless_phalanx": ("segment_mass = { P3 = 0 }", lambda p: p.segment_mass[2], 0.0),
    "ri_least_certain_low": ('[model.moment_arms]\n"RI/MCP" = 0.0025', lambda p: p.moment_arms["RI/MCP"].h, 0.0025),
    "ri_least_certain_high": ('[model.moment_arms]\n"RI/MCP" = 0.008', lambda p: p.moment_arms["RI/MCP"].h, 0.008),
    "an_1979_fdp": ('[model.moment_arms]\n"FDP/DIP" = { h = 0.0046, d = 0.0043 }',
                    lambda p: (p.moment_arms["FDP/DIP"].h, p.moment_arms["FDP/DIP"].d), (0.0046, 0.0043)),
    "an_1979_ui": ('[model.moment_arms]\n"UI/MCP" = { h = 0.0037, d = 0.0127, law = "bowstring" }',
                   lambda p: p.moment_arms["UI/MCP"].d, 0.0127),
    "constant_without_d": ('[model.moment_arms]\n"TE/DIP" = { h = 0.004, law = "constant" }',
                           lambda p: (p.moment_arms["TE/DIP"].law, p.moment_arms["TE/DIP"].d), ("constant", 0.0)),
}


@pytest.mark.parametrize("case", sorted(PUBLISHED))
def test_published_values_still_load(tmp_path, capsys, case):
    text, get, want = PUBLISHED[case]
    path = _file(tmp_path, text if text.startswith("[model.") else f"[model]\n{text}")
    assert get(load_problem(path).params) == want  # as written: no unit converted
    code, _, err = run(capsys, "validate", path)
    assert code == 0 and err == "", err


def test_the_default_law_written_out_loads(tmp_path):
    lines = [f'"{n}" = {{ h = {a.h!r}, d = {a.d!r}, law = "{a.law}" }}' if a.law == "bowstring"
             else f'"{n}" = {{ h = {a.h!r}, law = "constant" }}' for n, a in DEFAULT.moment_arms.items()]
    p = load_problem(_file(tmp_path, "[model.moment_arms]\n" + "\n".join(lines)))
    np.testing.assert_array_equal(p.moment_arms_m, load_problem(_file(tmp_path, "")).moment_arms_m)


def test_a_passive_law_absurd_only_in_combination_is_refused(tmp_path, capsys):
    detail = _refused(tmp_path, capsys, "[model]\npassive_b2 = 50\nstrain_max = 0.95", "model.passive_b2",
                      "above 100 x Fmax (published laws: about 1)")
    assert "b1 (exp(b2 strain_max) - 1) = 1.28e+19 x Fmax" in detail


# the passive laws the ranges admit at their extremes: the weakest, and the strongest
# (100 x Fmax at the strain bound) at the steepest, the longest and the tiniest b1
@pytest.mark.slow
@pytest.mark.parametrize("corner", [(1e-4, 0.5, 0.05), (1.0, 50.0, 0.09), (1.0, 4.8, 0.95), (1e-4, 50.0, 0.27)])
def test_the_corners_of_the_passive_ranges_solve_with_a_bound(tmp_path, corner):
    b1, b2, em = corner
    path = tmp_path / "c.toml"
    path.write_text(open(TABLE2, encoding="utf-8").read().split("[model]")[0]
                    + f"\n[model]\npassive_b1 = {b1}\npassive_b2 = {b2}\nstrain_max = {em}\n", encoding="utf-8")
    posture = solve(load_problem(path)).postures[0]
    assert posture.status == "optimal"
    assert posture.lower_bound is not None and 0 < posture.lower_bound <= posture.cost * (1 + 1e-9)


# --------------------------------------------------------------------------- moment-arm laws

LAWS = {
    # an arm of a micrometre
    "tiny": ('"RI/MCP" = 1e-6', "model.moment_arms.RI/MCP", "the constant law r = h = 1e-06 m gives 1e-06 m"),
    # a negative FDP/DIP arm where the DIP flexes
    "negative": ('"FDP/DIP" = { h = 0.001, d = -0.01 }', "model.moment_arms.FDP/DIP",
                 "gives -0.00636 m at DIP 90.0°; a moment arm must lie in 0.0001…0.05 m over the usual range "
                 "DIP -20…90°"),
    # 70 mm at the peak, within the DIP's range
    "too_long": ('"FDP/DIP" = { h = 0.05, d = 0.05 }', "model.moment_arms.FDP/DIP", "gives 0.0707 m at DIP 90.0°"),
    # negative in hyperextension only: MCP -30° is in the usual range
    "negative_in_hyperextension": ('"UI/MCP" = { h = 0.0037, d = 0.02 }', "model.moment_arms.UI/MCP",
                                   "at MCP -30.0°"),
    "constant_with_d": ('"TE/DIP" = { law = "constant", h = 0.004, d = 0.01 }', "model.moment_arms.TE/DIP.d",
                        "unknown key for law 'constant'; expected one of law, h"),
    "constant_arm_with_d_only": ('"TE/DIP" = { law = "constant", d = 0.001 }', "model.moment_arms.TE/DIP.d",
                                 "unknown key for law 'constant'"),
    "law_not_a_name": ('"TE/DIP" = { law = [1], h = 0.004 }', "model.moment_arms.TE/DIP.law",
                       "expected 'bowstring' or 'constant'"),
    "misspelt_key": ('"FDP/DIP" = { h = 0.004, dd = 0.001 }', "model.moment_arms.FDP/DIP.dd",
                     "expected one of law, h, d (did you mean d?)"),
}


@pytest.mark.parametrize("case", sorted(LAWS))
def test_moment_arm_laws_are_checked_over_the_joints_range(tmp_path, capsys, case):
    text, key, words = LAWS[case]
    _refused(tmp_path, capsys, "[model.moment_arms]\n" + text, key, words)


def test_with_overrides_checks_the_law_as_a_file_does():
    with pytest.raises(ValueError, match=r"FDP/DIP: the bowstring law .* gives -0\.00636 m at DIP 90\.0°"):
        DEFAULT.with_overrides({"moment_arms": {"FDP/DIP": {"h": 0.001, "d": -0.01}}})
    with pytest.raises(KeyError, match="unknown key for law 'constant'"):
        DEFAULT.with_overrides({"moment_arms": {"TE/DIP": {"law": "constant", "h": 0.004, "d": 0.001}}})


@settings(deadline=None, max_examples=60)
@given(st.sampled_from(MOMENT_ARMS), st.floats(1e-4, 0.05), st.floats(-0.05, 0.05))
def test_an_accepted_law_gives_arms_in_range_over_the_usual_range(name, h, d):
    try:
        params = DEFAULT.with_overrides({"moment_arms": {name: {"h": h, "d": d, "law": "bowstring"}}})
    except ValueError as exc:
        assert "a moment arm must lie in 0.0001…0.05 m" in str(exc)
        return
    joint = name.split("/")[1]
    lo, hi = USUAL_RANGE_DEG[joint]
    r = params.moment_arms[name].at(np.radians(np.linspace(lo, hi, 201)))
    assert np.all(r >= 1e-4 * (1 - 1e-12)) and np.all(r <= 0.05 * (1 + 1e-12))


# --------------------------------------------------------------------------- geometries of zeros

def _arms_problem(tmp_path, arms: np.ndarray):
    rows = ["posture," + ",".join(MOMENT_ARMS)] + [f"{k}," + ",".join(repr(float(v)) for v in row)
                                                    for k, row in enumerate(arms)]
    (tmp_path / "arms.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    return _file(tmp_path, '[model.moment_arms]\ntable = "arms.csv"')


def test_a_table_of_zero_arms_is_refused(tmp_path, capsys):
    path = _arms_problem(tmp_path, np.zeros((1, 13)))
    with pytest.raises(ProblemError) as info:
        load_problem(path)
    assert info.value.key == "model.moment_arms.table"
    assert info.value.detail == "arms.csv: posture 0: all 13 moment arms are 0, no tendon crosses any joint"
    code, out, err = run(capsys, "validate", path)
    assert code == 2 and err.count("\n") == 1 and "all 13 moment arms are 0" in err


def test_a_joint_no_tendon_turns_is_warned_about(tmp_path, capsys):
    arms = problem_from_arrays("a", [0.1, 0.2, 0.3]).moment_arms_m.copy()
    arms[:, MOMENT_ARMS.index("FDP/DIP")] = 0.0
    arms[:, MOMENT_ARMS.index("TE/DIP")] = 0.0
    arms[:, MOMENT_ARMS.index("EDC/MCP")] = 0.0
    problem = load_problem(_arms_problem(tmp_path, arms))
    assert list(problem.warnings) == [
        "posture 0: every moment arm at DIP is 0: no muscle makes a moment there; a load there that needs it "
        "cannot be balanced",
        "posture 0: no tendon extends MCP (EDC/MCP = 0); a load there that needs it cannot be balanced"]
    code, out, _ = run(capsys, "validate", tmp_path / "p.toml")
    assert code == 0 and "every moment arm at DIP is 0" in out
    given = problem_from_arrays("a", [0.1, 0.2, 0.3], arms=arms[0])
    assert given.warnings == problem.warnings
    with pytest.raises(ProblemError, match="arms: posture 0: all 13 moment arms are 0"):
        problem_from_arrays("a", [0.1, 0.2, 0.3], arms=np.zeros(13))


# --------------------------------------------------------------------------- unknown keys

KEYS = {
    "finger": ('[model]\nfinger = "index"', "model.finger",
               "unknown key; expected one of fmax, l0, ia, shape_A, segment_length, segment_mass, com_fraction, "
               "passive_b1, passive_b2, strain_max, gravity, twitch_time, emg_delay, moment_arms, geometry"),
    "geometri": ('[model]\ngeometri = "myohand"', "model.geometri", "moment_arms, geometry (did you mean geometry?)"),
    "Fmax": ("[model]\nFmax = { FDP = 100 }", "model.Fmax", "(did you mean fmax?)"),
    "muscle": ("[model]\nfmax = { FDPP = 100 }", "model.fmax.FDPP",
               "unknown name; expected one of FDP, FDS, LU, RI, UI, EDC (did you mean FDP?)"),
    "segment": ("[model]\nsegment_mass = { p3 = 0.004 }", "model.segment_mass.p3", "(did you mean P3?)"),
    "arm": ('[model.moment_arms]\n"FDP/DIIP" = 0.004', "model.moment_arms.FDP/DIIP",
            "EDC/MCP, table, opensim (did you mean FDP/DIP?)"),
    "geometry_value": ('[model]\ngeometry = "myohnad"', "model.geometry",
                       "expected one of law, myohand (did you mean myohand?), got 'myohnad'"),
    "solver": ("[solver]\nmax_iteration = 5", "solver.max_iteration",
               "expected one of method, qp_solver, tolerance, max_iterations, starts, seed "
               "(did you mean max_iterations?)"),
    "method": ('[solver]\nmethod = "slsq"', "solver.method", "(did you mean slsqp?), got 'slsq'"),
    "load": ('[load]\nkind = "moment"', "load.kind",
             "expected one of moments, gravity, fingertip (did you mean moments?)"),
    "load_key": ('[load]\nkind = "moments"\nmoment = [0, 0, 0]', "load.moment", "(did you mean moments?)"),
    "top": ('[solvers]\nmethod = "slsqp"', "solvers", "(did you mean solver?)"),
    "trajectory": ("", "postures.trajectory.nn", "expected one of kind, n, max_flexion_deg (did you mean n?)"),
}


@pytest.mark.parametrize("case", sorted(KEYS))
def test_unknown_keys_list_what_is_accepted_and_the_nearest(tmp_path, capsys, case):
    text, key, words = KEYS[case]
    if case == "trajectory":
        path = tmp_path / "p.toml"
        path.write_text('name = "t"\n[postures]\ntrajectory = { kind = "closing_opening", nn = 5 }\n', encoding="utf-8")
        with pytest.raises(ProblemError) as info:
            load_problem(path)
        assert info.value.key == key and words in info.value.detail
        return
    _refused(tmp_path, capsys, text, key, words)


def test_every_listed_model_key_is_accepted(tmp_path):
    """The list the message gives is what [model] takes: each key of it loads."""
    values = {"geometry": '"law"', "moment_arms": '{ "RI/MCP" = 0.005 }', **{k: "0.5" for k in SCALARS}}
    values.update({k: "{}" for k in PER_MUSCLE + PER_SEGMENT})
    values.update({"passive_b1": "0.03", "passive_b2": "7", "gravity": "9.81", "twitch_time": "0.04",
                   "emg_delay": "0.04"})
    path = _file(tmp_path, '[model]\nnot_a_key = 1')
    with pytest.raises(ProblemError) as info:
        load_problem(path)
    listed = re.search(r"expected one of (.*)$", info.value.detail).group(1).split(", ")
    assert sorted(listed) == sorted(values)
    for key in listed:
        load_problem(_file(tmp_path, f"[model]\n{key} = {values[key]}"))


# --------------------------------------------------------------------------- the [solver] table and counts

@pytest.mark.parametrize("text, key, words", [
    ("max_iterations = 2147483648", "solver.max_iterations", "expected an integer 1…1000000"),
    ("starts = 0", "solver.starts", "expected an integer 1…2147483647"),
    ("seed = -1", "solver.seed", "expected an integer 0…9223372036854775807"),
    ("tolerance = nan", "solver.tolerance", "expected a finite number"),
])
def test_solver_values_outside_their_range(tmp_path, capsys, text, key, words):
    _refused(tmp_path, capsys, "[solver]\n" + text, key, words)


def test_a_trajectory_of_a_trillion_positions_is_refused(tmp_path, capsys):
    path = tmp_path / "p.toml"
    path.write_text('name = "t"\n[postures]\ntrajectory = { kind = "closing_opening", n = 1000000000000 }\n',
                    encoding="utf-8")
    code, out, err = run(capsys, "validate", path)
    assert code == 2 and "postures.trajectory.n: expected an integer 2…1000000" in err


def test_max_iterations_beyond_32_bits_on_the_command_line_is_refused_before_any_work(capsys):
    code, out, err = run(capsys, "solve", TABLE2, "--method", "slsqp", "--max-iterations", "2147483648")
    assert (code, out) == (2, "")
    assert err == "relaxfinger: error: --max-iterations: expected an integer 1…1000000, got 2147483648\n"


# --------------------------------------------------------------------------- the Python API

@pytest.fixture(scope="module")
def table2():
    return load_problem(TABLE2)


def _usage(call, words: str) -> str:
    with pytest.raises(UsageError) as info:
        call()
    text = str(info.value)
    assert words in text and "\n" not in text, text
    return text


def test_solve_refuses_a_path_instead_of_a_problem():
    _usage(lambda: relaxfinger.solve("problems/table2.toml"),
           "problem: expected a relaxfinger.Problem, got a str (relaxfinger.load_problem(path) reads a problem file")


def test_solve_refuses_a_dict_instead_of_options(table2):
    _usage(lambda: relaxfinger.solve(table2, "alternating", {"qp_solver": "OSQP"}),
           "options: expected a relaxfinger.Options, got a dict (e.g. relaxfinger.Options(alternating="
           "relaxfinger.AlternatingOptions(qp_solver='OSQP')))")


@pytest.mark.parametrize("kwargs, words", [
    (dict(method=3), "method: expected a method name"),
    (dict(method="alternatng"), "valid methods: alternating, lifted, slsqp, ipopt (did you mean alternating?)"),
    (dict(certify="yes"), "certify: expected True or False, got 'yes'"),
    (dict(workspace={}), "workspace: expected a relaxfinger.Workspace, got a dict"),
    (dict(chunk_size=2.5), "chunk_size: expected an integer ≥ 1, got a float"),
    (dict(chunk_size=0), "the chunk size must be at least 1, got 0"),
    (dict(on_chunk="x"), "on_chunk: expected a function"),
])
def test_solve_refuses_bad_arguments_before_any_work(table2, kwargs, words):
    _usage(lambda: relaxfinger.solve(table2, **kwargs), words)


def test_the_promised_error_classes_are_the_public_ones():
    assert relaxfinger.UsageError is UsageError and issubclass(UsageError, ValueError)
    assert relaxfinger.ProblemError is ProblemError


@pytest.mark.parametrize("call, key, words", [
    (lambda: problem_from_arrays("x", None), "postures.angles", "expected one posture [DIP, PIP, MCP] (3,)"),
    (lambda: problem_from_arrays("x", 0.3), "postures.angles", "got an array of shape ()"),
    (lambda: problem_from_arrays("x", [["a", "b", "c"]]), "postures.angles", "(not all numbers)"),
    (lambda: problem_from_arrays("x", np.zeros((2, 3, 1))), "postures.angles", "got an array of shape (2, 3, 1)"),
    (lambda: problem_from_arrays("x", [0.1, 0.2, 0.3], solver={"tolerance": 10**400}), "solver.tolerance",
     "expected a finite number, got an integer beyond 64 bits"),
    (lambda: problem_from_arrays("x", [0.1, 0.2, 0.3], solver={"max_iterations": 2**31}), "solver.max_iterations",
     "expected an integer 1…1000000"),
    (lambda: problem_from_arrays("x", [0.1, 0.2, 0.3], solver=[("seed", 1)]), "solver", "expected a mapping"),
    (lambda: problem_from_arrays("x", [0.1, 0.2, 0.3], mext=np.array([1, 2, 3j])), "load.moments", "expected moments"),
    (lambda: problem_from_arrays("x", [0.1, 0.2, 0.3], description=None), "description", "expected a string"),
    (lambda: problem_from_arrays(None, [0.1, 0.2, 0.3]), "name", "expected a string"),
    (lambda: problem_from_arrays("x", [0.1, 0.2, 0.3], source=3), "source", "expected a string"),
    (lambda: problem_from_arrays("x", [0.1, 0.2, 0.3], arms="x"), "arms", "expected 13 moment arms"),
])
def test_problem_from_arrays_raises_problem_errors(call, key, words):
    with pytest.raises(ProblemError) as info:
        call()
    assert info.value.key == key and words in info.value.detail, str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("path, words", [(None, "expected the path of a problem file"),
                                         (3, "got the number 3"), ("a\0b", "embedded null byte")])
def test_load_problem_refuses_what_is_not_a_path(path, words):
    with pytest.raises(ProblemError, match=re.escape(words)):
        load_problem(path)


OPTIONS = [
    (lambda: NlpOptions(starts=-2), "NlpOptions.starts: expected an integer 1…2147483647, got -2"),
    (lambda: NlpOptions(tolerance=math.nan), "NlpOptions.tolerance: expected a finite number > 0, got nan"),
    (lambda: NlpOptions(tolerance=10**400), "NlpOptions.tolerance: expected a finite number > 0, got an integer "
                                            "beyond 64 bits"),
    (lambda: NlpOptions(max_iterations=2**31), "NlpOptions.max_iterations: expected an integer 1…1000000"),
    (lambda: NlpOptions(max_iterations=2.5), "NlpOptions.max_iterations: expected an integer"),
    (lambda: NlpOptions(seed=True), "NlpOptions.seed: expected an integer 0…"),
    (lambda: AlternatingOptions(qp_solver=None), "AlternatingOptions.qp_solver: expected a name"),
    (lambda: AlternatingOptions(qp_solver_options=[1]), "AlternatingOptions.qp_solver_options: expected a dict"),
    (lambda: AlternatingOptions(rho0=0), "AlternatingOptions.rho0: expected a finite number > 0, got 0"),
    (lambda: AlternatingOptions(rho_growth=0.5), "AlternatingOptions.rho_growth: expected a finite number ≥ 1"),
    (lambda: AlternatingOptions(rho_max=10.0), "AlternatingOptions.rho_max: expected a finite number ≥ 2000"),
    (lambda: AlternatingOptions(polish_threshold=math.nan), "AlternatingOptions.polish_threshold: expected a number"),
    (lambda: AlternatingOptions(trajectory_stride=0), "AlternatingOptions.trajectory_stride: expected an integer 1…"),
    (lambda: AlternatingOptions(max_iterations=-1), "AlternatingOptions.max_iterations: expected an integer 1…"),
    (lambda: Options(trace="no"), "Options.trace: expected True or False, got 'no'"),
    (lambda: Options(alternating={"qp_solver": "OSQP"}), "Options.alternating: expected a relaxfinger."
                                                         "AlternatingOptions, got a dict"),
    (lambda: Options(nlp=AlternatingOptions()), "Options.nlp: expected a relaxfinger.NlpOptions"),
    (lambda: Workspace(0), "Workspace.max_items: expected an integer 1…"),
    (lambda: solver_options_from(problem_from_arrays("x", [0.1, 0.2, 0.3]), {"tolerence": 1e-8}),
     "unknown solver option tolerence; expected one of qp_solver, tolerance, max_iterations, starts, seed, trace, "
     "progress, warm_start (did you mean tolerance?)"),
]


@pytest.mark.parametrize("k", range(len(OPTIONS)))
def test_options_refuse_values_outside_their_range(k):
    call, words = OPTIONS[k]
    _usage(call, words)


def test_good_options_are_kept_as_plain_numbers():
    o = NlpOptions(max_iterations=np.int64(300), tolerance=1, starts=5, seed=np.uint32(1))
    assert (o.max_iterations, o.tolerance, o.starts, o.seed) == (300, 1.0, 5, 1)
    assert type(o.max_iterations) is int and type(o.tolerance) is float
    a = AlternatingOptions(polish_threshold=math.inf, min_iterations=0, seed_rounds=0)
    assert a.polish_threshold == math.inf
    assert Options(progress=np.bool_(True)).progress is True
    assert Options().for_method("nlp") == NlpOptions()


# --------------------------------------------------------------------------- any [model] value

_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**30, 10**30),
                    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 1e-300, 1e300, -1.0]),
                    st.text(max_size=3), st.lists(st.floats(-1, 1), max_size=2))


def _toml(v) -> str:
    if v is None:
        return "{}"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(max(min(v, 2**63 - 1), -(2**63)))
    if isinstance(v, str):
        return '"' + "".join(c for c in v if c.isalnum()) + '"'
    return "[" + ", ".join(repr(x) for x in v) + "]"


@settings(deadline=None, max_examples=150, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(OVERRIDE_KEYS + ("geometry",)), st.sampled_from(["", "FDP", "P2", "RI/MCP", "x"]), _VALUES)
def test_any_model_value_loads_in_range_or_is_one_line(tmp_path, key, name, value):
    text = f"[model]\n{key} = {_toml(value)}" if not name else f'[model]\n{key} = {{ "{name}" = {_toml(value)} }}'
    try:
        problem = load_problem(_file(tmp_path, text))
    except ProblemError as exc:
        assert "\n" not in str(exc) and exc.key and exc.key.startswith("model"), str(exc)
        return
    params = problem.params
    for k, rng in PHYSICAL_RANGES.items():
        assert all(rng.contains(float(v)) for v in np.atleast_1d(getattr(params, k))), (k, text)


def test_a_fingertip_force_whose_moments_overflow_is_one_line_and_no_warning(tmp_path, capsys):
    """A force near the largest float is finite, but its moments are not: refused in one
    line, with no numpy warning before it (a smaller one is an infeasible posture)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _refused(tmp_path, capsys, '[load]\nkind = "fingertip"\nforce = [1.7e308, 1.7e308]', "load",
                 "the moments of this force overflow")
