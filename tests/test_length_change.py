"""Length changes: ε is a strain of the muscle belly (Maurel's force-length law narrows
with the index of architecture ia = fibre / belly length), so Δl = ε · l0/ia, the belly's
optimal length being the fibre length l0 over ia (docs/model.md §5)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from cli_cases import run

from relaxfinger.model.params import DEFAULT, MUSCLES
from relaxfinger.results import length_change_m

# l0/ia by hand from the defaults (l0 in mm: 66, 70, 60, 25, 25, 60; ia 0.33, 0.38, 0.90,
# 0.40, 0.40, 0.50): the optimal belly lengths in m.
BELLY_M = {"FDP": 0.200, "FDS": 0.070 / 0.38, "LU": 0.060 / 0.9, "RI": 0.0625, "UI": 0.0625, "EDC": 0.120}

PRESS = """\
name = "press"
[postures]
units = "deg"
angles = [[20, 30, 30]]
[load]
kind = "fingertip"
force = [0, 8]
"""


def test_belly_lengths_by_hand():
    np.testing.assert_allclose(DEFAULT.muscle_length, [BELLY_M[m] for m in MUSCLES], rtol=1e-15)
    np.testing.assert_allclose(length_change_m(np.full(6, 0.01), DEFAULT), [0.01 * BELLY_M[m] for m in MUSCLES],
                               rtol=1e-15)


@pytest.mark.parametrize("model, belly", [
    ("", BELLY_M), ("[model]\nl0 = { FDP = 0.06 }\nia = { FDP = 0.5 }\n", {**BELLY_M, "FDP": 0.12})])
def test_result_length_change_is_strain_times_belly_length(tmp_path, capsys, model, belly):
    prob = tmp_path / "press.toml"
    prob.write_text(PRESS + model, encoding="utf-8")
    out = tmp_path / "r.json"
    code, _, err = run(capsys, "solve", prob, "--json", out, "--quiet", "--no-certify")
    assert code == 0, err
    (p,) = json.loads(out.read_text())["postures"]
    assert p["status"] == "optimal"
    eps = {m: p["strain"][m] for m in MUSCLES}
    assert eps["FDP"] > 1e-3  # a stretched FDP: the check below is not 0 = 0
    for m in MUSCLES:
        assert p["length_change_m"][m] == pytest.approx(eps[m] * belly[m], rel=1e-14, abs=1e-300), m
