"""Unit slips in problem files: every parameter a file may give has a physical range
(docs/model.md §10); a value outside it is refused in one line naming the key and the
likely unit mistake, through ``validate`` (in process) and ``load_problem`` alike. The
passive law's constants must be positive, which the certificate's proofs assume."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from cli_cases import run

from relaxfinger.io.problem import ProblemError, load_problem
from relaxfinger.model.params import DEFAULT

BASE = 'name = "slip"\n[postures]\nangles = [[0.1, 0.2, 0.3]]\n'

# name: (accepted [model] text, the SI value it must give, refused text, key, words of the message)
CASES = {
    "fmax": ("fmax = { FDP = 184.5 }", lambda p: p.fmax[0], 184.5,
             "fmax = { FDP = 0.1845 }", "model.fmax.FDP",
             "0.1845 N is outside 1…500 N (given in kN? 0.1845 kN = 184.5 N)"),
    "l0": ("l0 = { FDP = 0.066 }", lambda p: p.l0[0], 0.066,
           "l0 = { FDP = 66 }", "model.l0.FDP", "66 m is outside 0.005…0.2 m (given in mm? 66 mm = 0.066 m)"),
    "l0_cm": ("l0 = { FDS = 0.07 }", lambda p: p.l0[1], 0.07,
              "l0 = { FDS = 7 }", "model.l0.FDS", "(given in mm or cm? 7 mm = 0.007 m, 7 cm = 0.07 m)"),
    "ia": ("ia = { LU = 0.85 }", lambda p: p.ia[2], 0.85,
           "ia = { LU = 85 }", "model.ia.LU", "85 is outside 0.05…1 (given in %? 85 % = 0.85)"),
    "shape_A": ("shape_A = { FDS = 0.02 }", lambda p: p.shape_A[1], 0.02,
                "shape_A = { FDS = 0.2 }", "model.shape_A.FDS", "0.2 is outside 0…0.12"),
    "segment_length": ("segment_length = { P3 = 0.022 }", lambda p: p.segment_length[2], 0.022,
                       "segment_length = { P3 = 22 }", "model.segment_length.P3",
                       "22 m is outside 0.005…0.08 m (given in mm? 22 mm = 0.022 m)"),
    "segment_length_cm": ("segment_length = { P2 = 0.029 }", lambda p: p.segment_length[1], 0.029,
                          "segment_length = { P2 = 2.9 }", "model.segment_length.P2",
                          "(given in cm? 2.9 cm = 0.029 m)"),
    "segment_mass": ("segment_mass = { P1 = 0.013 }", lambda p: p.segment_mass[0], 0.013,
                     "segment_mass = { P1 = 13 }", "model.segment_mass.P1",
                     "13 kg is neither 0 nor within 0.0001…0.05 kg (given in g? 13 g = 0.013 kg)"),
    "com_fraction": ("com_fraction = { P2 = 0.5 }", lambda p: p.com_fraction[1], 0.5,
                     "com_fraction = { P2 = 45 }", "model.com_fraction.P2", "(given in %? 45 % = 0.45)"),
    "strain_max": ("strain_max = 0.4", lambda p: p.strain_max, 0.4,
                   "strain_max = 50", "model.strain_max", "50 is outside 0.05…0.95 (given in %? 50 % = 0.5)"),
    "gravity": ("gravity = 9.81", lambda p: p.gravity, 9.81,
                "gravity = 32.174", "model.gravity", "(given in ft/s^2? 32.174 ft/s^2 = 9.80664 m/s^2)"),
    "twitch_time": ("twitch_time = 0.05", lambda p: p.twitch_time, 0.05,
                    "twitch_time = 40", "model.twitch_time",
                    "40 s is outside 0.005…0.2 s (given in ms? 40 ms = 0.04 s)"),
    "emg_delay": ("emg_delay = 0.02", lambda p: p.emg_delay, 0.02,
                  "emg_delay = 40", "model.emg_delay", "40 s is outside 0…0.2 s (given in ms? 40 ms = 0.04 s)"),
    "moment_arm": ('[model.moment_arms]\n"FDP/DIP" = { h = 0.0046, d = 0.0043 }',
                   lambda p: p.moment_arms["FDP/DIP"].h, 0.0046,
                   '[model.moment_arms]\n"FDP/DIP" = { h = 4.6, d = 4.3 }', "model.moment_arms.FDP/DIP",
                   "(given in mm? 4.6 mm = 0.0046 m)"),
    "passive_b1": ("passive_b1 = 0.05", lambda p: p.passive_b1, 0.05,
                   "passive_b1 = -0.03", "model.passive_b1", "increasing and convex"),
    "passive_b2": ("passive_b2 = 5", lambda p: p.passive_b2, 5.0,
                   "passive_b2 = -7", "model.passive_b2", "increasing and convex"),
    "passive_b2_zero": ("passive_b2 = 7", lambda p: p.passive_b2, 7.0,
                        "passive_b2 = 0", "model.passive_b2", "passive_b1 > 0 and passive_b2 > 0"),
}


def _file(tmp_path, model_text, name):
    text = BASE + (model_text + "\n" if model_text.startswith("[model.") else f"[model]\n{model_text}\n")
    path = tmp_path / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize("case", sorted(CASES))
def test_value_in_range_is_accepted(tmp_path, capsys, case):
    good, get, si, *_ = CASES[case]
    path = _file(tmp_path, good, case)
    assert get(load_problem(path).params) == pytest.approx(si, rel=1e-15)
    code, out, err = run(capsys, "validate", path)
    assert code == 0 and err == "", err


@pytest.mark.parametrize("case", sorted(CASES))
def test_unit_slip_is_refused_with_the_hint(tmp_path, capsys, case):
    *_, bad, key, words = CASES[case]
    path = _file(tmp_path, bad, case)
    with pytest.raises(ProblemError) as info:
        load_problem(path)
    assert info.value.key == key and words in str(info.value), str(info.value)
    code, out, err = run(capsys, "validate", path)
    assert code == 2 and out == ""
    assert err == f"relaxfinger: error: {path}: {key}: {info.value.detail}\n"
    assert words in err


def test_certificate_assumptions_hold_for_parameters_built_in_code():
    for key, value in (("passive_b1", -0.03), ("passive_b2", -7.0), ("passive_b2", 0.0)):
        with pytest.raises(ValueError, match=f"{key} must be positive.*increasing and convex"):
            dataclasses.replace(DEFAULT, **{key: value})  # type: ignore[arg-type]
        with pytest.raises(ValueError, match=key):
            DEFAULT.with_overrides({key: value})


ANGLES = {
    # degrees without units: 30 rad is refused, and read as degrees all would be allowed
    "deg_without_units": ("[postures]\nangles = [[30, 45, 20]]\n", "postures.angles[0][0]",
                          'DIP angle 30 rad (1718.9 deg) outside the allowed range [-pi/2, pi] rad (-90 to 180 deg) '
                          '(given in degrees? set units = "deg" in [postures])'),
    # radians as max_flexion_deg: peaks of at most π degrees are not a motion
    "rad_as_max_flexion_deg": ('[postures]\n'
                               'trajectory = { kind = "closing_opening", max_flexion_deg = [1.2, 1.7, 1.4] }\n',
                               "postures.trajectory.max_flexion_deg",
                               "(given in rad? that is [68.8, 97.4, 80.2] deg)"),
}


@pytest.mark.parametrize("case", sorted(ANGLES))
def test_angle_unit_slips_suggest_the_unit(tmp_path, capsys, case):
    text, key, words = ANGLES[case]
    path = tmp_path / f"{case}.toml"
    path.write_text('name = "slip"\n' + text, encoding="utf-8")
    with pytest.raises(ProblemError) as info:
        load_problem(path)
    assert info.value.key == key and words in str(info.value), str(info.value)
    code, out, err = run(capsys, "validate", path)
    assert code == 2 and words in err and err.count("\n") == 1


def test_angles_in_degrees_with_units_and_real_radians_are_accepted(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text('name = "ok"\n[postures]\nunits = "deg"\nangles = [[30, 45, 20]]\n', encoding="utf-8")
    np.testing.assert_allclose(load_problem(path).theta[0], np.radians([30, 45, 20]), rtol=1e-15)
    path.write_text('name = "ok"\n[postures]\n'
                    'trajectory = { kind = "closing_opening", n = 3, max_flexion_deg = [5, 0, 0] }\n',
                    encoding="utf-8")
    assert load_problem(path).theta[1, 0] == pytest.approx(math.radians(5.0), rel=1e-12)


def test_far_beyond_degrees_gets_no_unit_hint(tmp_path):
    # 400 deg is no angle either: the message must not suggest units = "deg"
    path = tmp_path / "x.toml"
    path.write_text('name = "x"\n[postures]\nangles = [[400, 0, 0]]\n', encoding="utf-8")
    with pytest.raises(ProblemError) as info:
        load_problem(path)
    assert "units" not in str(info.value)


def test_mot_in_degrees_without_header_flag(tmp_path):
    mot = tmp_path / "m.mot"
    mot.write_text("name\ninDegrees=no\nendheader\ntime dip pip mcp\n0.0 30 45 20\n", encoding="utf-8")
    path = tmp_path / "x.toml"
    path.write_text('name = "x"\n[postures]\nmot = { file = "m.mot", columns = ["dip", "pip", "mcp"] }\n',
                    encoding="utf-8")
    with pytest.raises(ProblemError, match="inDegrees=yes"):
        load_problem(path)
