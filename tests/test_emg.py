"""The sEMG comparison (relaxfinger.studies.emg, `report --emg --mvc`): processing checked on
sinusoidal recordings whose answer is known by hand, and every bad input refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from relaxfinger.cli import main
from relaxfinger.io.problem import load_problem
from relaxfinger.pipeline import solve
from relaxfinger.studies.emg import EmgError, compare

ROOT = Path(__file__).resolve().parents[1]
CLOSING = str(ROOT / "problems" / "closing_opening.toml")


@pytest.fixture(scope="module")
def closing():
    return solve(load_problem(CLOSING))


def write_csv(path, header, rows):
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(header) + "\n")
        for r in rows:
            fh.write(",".join(str(v) for v in r) + "\n")


def sinusoid_recording(tmp_path, amplitudes, postures, fs=2000.0, hold=4.0, mvc_amp=2e-3):
    """A 100 Hz sinusoid of amplitude A_k (V) while posture k is held, silence between;
    the MVC a sinusoid of amplitude ``mvc_amp``. The envelope of a rectified sinusoid is
    proportional to its amplitude and Eq. 10 has unit gain, so in steady state the
    neural activation is A_k / mvc_amp."""
    n_hold, n_gap = int(hold * fs), int(0.5 * fs)
    t_all, marks, sigs = [], [], []
    k0 = 0
    for amp, p in zip(amplitudes, postures, strict=False):
        for n, a, m in ((n_gap, 0.0, -1), (n_hold, amp, p)):
            t = (k0 + np.arange(n)) / fs
            t_all.append(t)
            sigs.append(a * np.sin(2 * np.pi * 100.0 * t))
            marks.append(np.full(n, m))
            k0 += n
    t, mark, sig = np.concatenate(t_all), np.concatenate(marks), np.concatenate(sigs)
    rec = tmp_path / "rec.csv"
    write_csv(rec, ["time", "posture", "FDP", "EDC"], zip(t, mark, sig, 0.5 * sig, strict=False))
    tm = np.arange(int(3 * fs)) / fs
    mvc = tmp_path / "mvc.csv"
    s = mvc_amp * np.sin(2 * np.pi * 100.0 * tm)
    write_csv(mvc, ["time", "FDP", "EDC"], zip(tm, s, s, strict=False))
    return rec, mvc


def test_sinusoid_amplitudes_come_back_as_the_normalised_curve(tmp_path, closing):
    postures = [0, 50, 100, 150, 200, 250]
    amplitudes = [2e-4, 4e-4, 8e-4, 1e-3, 6e-4, 3e-4]
    rec, mvc = sinusoid_recording(tmp_path, amplitudes, postures)
    cmp_ = compare(closing, rec, mvc)
    assert cmp_.muscles == ["FDP", "EDC"] and list(cmp_.postures) == postures
    expected = np.array(amplitudes) / max(amplitudes)
    # Both columns (EDC at half the amplitude) normalise to the same curve; the window
    # edges (filter transients of ~0.1 s in 4 s) cost about a percent.
    np.testing.assert_allclose(cmp_.experiment[:, 0], expected, atol=0.03)
    np.testing.assert_allclose(cmp_.experiment[:, 1], expected, atol=0.03)
    u = closing.array("neural_activation")[postures]
    np.testing.assert_allclose(cmp_.model[:, 0], u[:, 0] / u[:, 0].max(), rtol=1e-12)
    np.testing.assert_allclose(cmp_.model[:, 1], u[:, 5] / u[:, 5].max(), rtol=1e-12)
    r = np.corrcoef(cmp_.model[:, 0], expected)[0, 1]
    assert cmp_.pearson_r["FDP"] == pytest.approx(r, abs=0.02)
    assert not cmp_.synthetic


@pytest.mark.slow
def test_report_with_emg_writes_the_comparison(tmp_path, closing):
    rec, mvc = sinusoid_recording(tmp_path, [2e-4, 1e-3, 5e-4], [0, 150, 299])
    out = tmp_path / "out"
    assert main(["report", CLOSING, "--out", str(out), "--emg", str(rec), "--mvc", str(mvc), "--quiet"]) == 0
    assert (out / "fig_emg.png").exists() and (out / "emg_comparison.json").exists()
    text = (out / "index.html").read_text(encoding="utf-8")
    assert "sEMG comparison" in text and "Pearson r" in text and "SYNTHETIC" not in text


@pytest.mark.slow
def test_synthetic_recordings_are_labelled(tmp_path, closing):
    from relaxfinger.studies.emg import synthetic_recording

    rec, mvc = tmp_path / "s.csv", tmp_path / "m.csv"
    synthetic_recording(closing, [0, 75, 150, 225, 299], rec, mvc, seed=3)
    assert "SYNTHETIC" in rec.read_text(encoding="utf-8").splitlines()[0]
    cmp_ = compare(closing, rec, mvc)
    assert cmp_.synthetic
    out = tmp_path / "out"
    assert main(["report", CLOSING, "--out", str(out), "--emg", str(rec), "--mvc", str(mvc), "--quiet"]) == 0
    assert "SYNTHETIC" in (out / "index.html").read_text(encoding="utf-8")


def _bad_cases(tmp_path):
    rec, mvc = sinusoid_recording(tmp_path, [5e-4, 1e-3], [0, 150], fs=2000.0, hold=1.0)
    lines = rec.read_text().splitlines()
    cases = {}

    def variant(name, text, which="rec"):
        p = tmp_path / f"{name}.csv"
        p.write_text(text, encoding="utf-8")
        cases[name] = (p, mvc) if which == "rec" else (rec, p)

    variant("no_posture_column",
            "\n".join(",".join(c for i, c in enumerate(line.split(",")) if i != 1) for line in lines))
    variant("non_monotone_time", "\n".join(lines[:100] + [lines[50]] + lines[100:]))
    variant("nan", "\n".join(lines[:200] + ["0.1000,-1,nan,0.0"] + lines[201:]))
    variant("unknown_column", lines[0].replace("EDC", "XYZ") + "\n" + "\n".join(lines[1:]))
    variant("posture_beyond", "\n".join([lines[0]] + [line.replace(",150,", ",999,") for line in lines[1:]]))
    mvc_lines = mvc.read_text().splitlines()
    variant("mvc_missing_muscle", "\n".join(",".join(line.split(",")[:2]) for line in mvc_lines), which="mvc")
    # 500 Hz: too low for the 10–450 Hz band-pass.
    t = np.arange(1000) / 500.0
    slow = tmp_path / "slow.csv"
    write_csv(slow, ["time", "posture", "FDP"],
              zip(t, np.where(t > 0.5, 0, -1), 1e-3 * np.sin(2 * np.pi * 50 * t), strict=False))
    slow_mvc = tmp_path / "slow_mvc.csv"
    write_csv(slow_mvc, ["time", "FDP"], zip(t, 1e-3 * np.sin(2 * np.pi * 50 * t), strict=False))
    cases["rate_too_low"] = (slow, slow_mvc)
    return cases


@pytest.mark.parametrize("case", ["no_posture_column", "non_monotone_time", "nan", "unknown_column",
                                  "posture_beyond", "mvc_missing_muscle", "rate_too_low"])
def test_bad_recordings_exit_2_naming_the_file(case, tmp_path, capsys, closing):
    rec, mvc = _bad_cases(tmp_path)[case]
    with pytest.raises(EmgError):
        compare(closing, rec, mvc)
    out = tmp_path / "out"
    assert main(["report", CLOSING, "--out", str(out), "--emg", str(rec), "--mvc", str(mvc), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("relaxfinger: error:") and "Traceback" not in err
    assert (Path(rec).name in err) or (Path(mvc).name in err), err
    assert not out.exists()


def test_emg_without_mvc_exits_2(tmp_path, capsys):
    rec, _ = sinusoid_recording(tmp_path, [5e-4], [0], hold=1.0)
    out = tmp_path / "out"
    assert main(["report", CLOSING, "--out", str(out), "--emg", str(rec)]) == 2
    assert "--mvc" in capsys.readouterr().err
    assert not out.exists()


# ------------------------------------------------------- the problem's T and d, and u as excitation

PRESS = """\
name = "press"
[postures]
units = "deg"
angles = [[20, 30, 30], [20, 30, 30], [20, 30, 30], [20, 30, 30]]
[load]
kind = "fingertip"
force = [[0, 1], [0, 4], [0, 8], [0, 14]]
"""


def eq10_by_hand(e, fs, T, d):
    """Paper Eq. 10 written out sample by sample (docs/model.md §7): a critically damped
    twitch of time-to-peak T gives γ1 = γ2 = γ = −1/(1 + 1/(fs T)); β1 = 2γ, β2 = γ²,
    α = 1 + β1 + β2; the input delayed by round(d fs) samples; at rest before the start."""
    g = -1.0 / (1.0 + 1.0 / (fs * T))
    b1, b2 = 2 * g, g * g
    alpha = 1 + b1 + b2
    nd = int(round(d * fs))
    u = np.empty_like(e)
    prev1 = prev2 = e[0]
    for n in range(e.shape[0]):
        x = e[n - nd] if n >= nd else e[0]
        u[n] = alpha * x - b1 * prev1 - b2 * prev2
        prev2, prev1 = prev1, u[n]
    return u


def back_to_back_recording(tmp_path, amplitudes, fs=1000.0, hold=0.25):
    """Postures 0, 1, … held back to back (no rest between), a 100 Hz sinusoid of
    amplitude A_k: each window starts from the previous level, so how fast u follows
    (T and d) shapes the normalised curve."""
    n = int(hold * fs)
    sig = np.concatenate([a * np.sin(2 * np.pi * 100.0 * np.arange(k * n, (k + 1) * n) / fs)
                          for k, a in enumerate(amplitudes)])
    lead = int(0.5 * fs)  # rest before the first posture
    sig = np.concatenate([np.zeros(lead), sig, np.zeros(lead)])
    mark = np.concatenate([np.full(lead, -1), np.repeat(np.arange(len(amplitudes)), n), np.full(lead, -1)])
    t = np.arange(sig.size) / fs
    rec = tmp_path / "rec.csv"
    write_csv(rec, ["time", "posture", "FDP"], zip(t, mark, sig, strict=False))
    tm = np.arange(int(2 * fs)) / fs
    mvc = tmp_path / "mvc.csv"
    write_csv(mvc, ["time", "FDP"], zip(tm, 2e-3 * np.sin(2 * np.pi * 100.0 * tm), strict=False))
    return rec, mvc, sig, mark


@pytest.mark.parametrize("twitch, delay", [pytest.param(0.005, 0.0, marks=pytest.mark.slow),
                                          pytest.param(0.15, 0.06, marks=pytest.mark.slow)])
def test_report_emg_uses_the_problems_twitch_time_and_delay(tmp_path, capsys, twitch, delay):
    import json

    from cli_cases import run

    from relaxfinger.model.activation import normalised_excitation

    fs = 1000.0
    rec, mvc, sig, mark = back_to_back_recording(tmp_path, [1e-3, 2e-4, 8e-4, 3e-4], fs)
    prob = tmp_path / "press.toml"
    prob.write_text(PRESS + f"[model]\ntwitch_time = {twitch}\nemg_delay = {delay}\n", encoding="utf-8")
    out = tmp_path / "out"
    code, _, err = run(capsys, "report", prob, "--out", out, "--emg", rec, "--mvc", mvc, "--quiet")
    assert code == 0, err
    got = np.array(json.loads((out / "emg_comparison.json").read_text())["experiment_normalised"])[:, 0]
    tm = np.arange(int(2 * fs)) / fs
    e = normalised_excitation(sig[:, None], fs, (2e-3 * np.sin(2 * np.pi * 100.0 * tm))[:, None])[:, 0]
    u = eq10_by_hand(e, fs, twitch, delay)
    means = np.array([u[mark == k].mean() for k in range(4)])
    np.testing.assert_allclose(got, means / means.max(), rtol=1e-9)
    # The default T = d = 40 ms gives another curve: the [model] values are used.
    u40 = eq10_by_hand(e, fs, 0.040, 0.040)
    m40 = np.array([u40[mark == k].mean() for k in range(4)])
    assert np.max(np.abs(got - m40 / m40.max())) > 0.02


def test_synthetic_recording_envelope_tracks_neural_activation_not_activation(tmp_path):
    """FDP (A = 0.1) under growing fingertip loads: u/max u = 0.04, 0.17, 0.42, 1 while
    a/max a = 0.07, 0.28, 0.57, 1, so a recording built from a differs visibly."""
    from relaxfinger.studies.emg import synthetic_recording

    prob = tmp_path / "press.toml"
    prob.write_text(PRESS, encoding="utf-8")
    result = solve(load_problem(prob))
    a, u = result.array("activation")[:, 0], result.array("neural_activation")[:, 0]
    assert np.min(np.abs(u / u.max() - a / a.max())[:3] / (u / u.max())[:3]) > 0.3  # they differ
    rec, mvc = tmp_path / "s.csv", tmp_path / "m.csv"
    synthetic_recording(result, [0, 1, 2, 3], rec, mvc, seed=5, muscles=("FDP",))
    data = np.loadtxt(rec, delimiter=",", skiprows=2)
    mark, raw = data[:, 1], data[:, 2]
    floor2 = np.mean(raw[mark == -1] ** 2)  # the amplifier floor, measured in the rests
    # RMS over each hold (the floor removed in quadrature) / 1 mV: the excitation level.
    level = np.array([np.sqrt(np.mean(raw[mark == k] ** 2) - floor2) / 1e-3 for k in range(4)])
    # 30 % of MVC at the largest, each posture perturbed by at most ±20 % (and the RMS
    # of 2 s of band-limited noise good to a few per cent).
    ratio_u = level / (0.3 * u / u.max())
    ratio_a = level / (0.3 * a / a.max())
    assert np.all((ratio_u > 0.75) & (ratio_u < 1.25)), ratio_u
    assert not np.all((ratio_a > 0.75) & (ratio_a < 1.25)), ratio_a
