"""The sEMG comparison of the paper's Sec. 7 (Fig. 11): recorded and modelled neural
activations, each normalised to its maximum over the postures, side by side.

Input format (CSV, comma-separated, a header line):

- the recording: ``time`` (s, strictly increasing, uniformly sampled), ``posture`` (the
  index of the problem's posture held at that sample, −1 between postures), and one
  column per recorded muscle, named as relaxfinger names them (``FDP``, ``FDS``, ``EDC``,
  … any of the six), raw sEMG in V;
- the MVC recording: ``time`` and the same muscle columns (raw sEMG in V during maximal
  voluntary contractions).

Processing (docs/model.md §7): mean removal, zero-lag 10–450 Hz band-pass, rectification,
6 Hz low-pass envelope, division by the MVC envelope's peak, the Eq. 10 filter (the
problem's twitch time T and electromechanical delay d, γ = −1/(1 + 1/(fs T)) for the
recording's rate fs) → neural activation u(t); then the mean of u over each posture's samples. Agreement per muscle:
Pearson r and RMSE between the two normalised curves over the recorded postures.
:func:`synthetic_recording` makes a seeded SYNTHETIC recording for demos and tests — no
public recording fits the protocol.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model.activation import neural_activation_from_excitation, normalised_excitation, synthetic_mvc, synthetic_semg
from ..model.params import DEFAULT, MUSCLES, Parameters


class EmgError(ValueError):
    """A recording that cannot be used: the message names the file and the problem."""


@dataclass
class EmgComparison:
    """``muscles`` compared; ``postures`` (m,) the posture indices recorded; ``model`` and
    ``experiment`` (m, k) neural activations normalised to their maxima; ``pearson_r``
    and ``rmse`` per muscle; ``synthetic`` whether the recording says it is synthetic."""

    muscles: list
    postures: np.ndarray
    model: np.ndarray
    experiment: np.ndarray
    pearson_r: dict
    rmse: dict
    synthetic: bool


def _read(path: Path, need_posture: bool):
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise EmgError(f"{path}: cannot read ({exc.strerror or exc})") from None
    lines = [ln for ln in text.splitlines() if ln.strip()]
    synthetic = bool(lines) and lines[0].startswith("#") and "SYNTHETIC" in lines[0].upper()
    lines = [ln for ln in lines if not ln.startswith("#")]
    if len(lines) < 2:
        raise EmgError(f"{path}: no data (a header line and rows are needed)")
    rows = list(csv.reader(lines))
    header = [h.strip() for h in rows[0]]
    if "time" not in header:
        raise EmgError(f"{path}: no 'time' column (columns: {', '.join(header)})")
    if need_posture and "posture" not in header:
        raise EmgError(f"{path}: no 'posture' column (the index of the posture held at each sample)")
    muscles = [h for h in header if h in MUSCLES]
    unknown = [h for h in header if h not in MUSCLES and h not in ("time", "posture")]
    if unknown:
        raise EmgError(f"{path}: unknown column(s) {', '.join(unknown)}; muscles are named {', '.join(MUSCLES)}")
    if not muscles:
        raise EmgError(f"{path}: no muscle column (expected some of {', '.join(MUSCLES)})")
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:]])
    except ValueError as exc:
        raise EmgError(f"{path}: a value is not a number ({exc})") from None
    if data.ndim != 2 or data.shape[1] != len(header):
        raise EmgError(f"{path}: every row needs {len(header)} values")
    if not np.all(np.isfinite(data)):
        bad = np.argwhere(~np.isfinite(data))[0]
        raise EmgError(f"{path}: NaN or inf in column '{header[bad[1]]}' at data row {bad[0] + 1}")
    col = {h: data[:, i] for i, h in enumerate(header)}
    t = col["time"]
    dt = np.diff(t)
    if t.size < 2 or np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1 if t.size >= 2 else 0
        raise EmgError(f"{path}: time is not strictly increasing (data row {k + 1})")
    if np.max(np.abs(dt - dt.mean())) > 0.01 * dt.mean():
        raise EmgError(f"{path}: time is not uniformly sampled (steps from {dt.min():.3g} to {dt.max():.3g} s)")
    fs = 1.0 / dt.mean()
    return col, muscles, fs, synthetic


def compare(result, recording, mvc, params: Parameters = DEFAULT) -> EmgComparison:
    """Compare ``result`` (a SolveResult) with the recording and MVC files (paths). The
    Eq. 10 filter uses ``params``' twitch time T and electromechanical delay d (the
    problem's ``[model]``), with γ = −1/(1 + 1/(fs T)) for the recording's rate fs."""
    rec, muscles, fs, synthetic = _read(recording, True)
    mv, mv_muscles, fs_mvc, _ = _read(mvc, False)
    missing = [m for m in muscles if m not in mv_muscles]
    if missing:
        raise EmgError(f"{mvc}: no MVC recording for {', '.join(missing)}")
    if abs(fs_mvc - fs) > 0.01 * fs:
        raise EmgError(f"{mvc}: sampled at {fs_mvc:.6g} Hz, the recording at {fs:.6g} Hz")
    raw = np.column_stack([rec[m] for m in muscles])
    mvc_raw = np.column_stack([mv[m] for m in muscles])
    try:
        e = normalised_excitation(raw, fs, mvc_raw)
    except ValueError as exc:
        raise EmgError(f"{recording}: {exc}") from None
    u = neural_activation_from_excitation(e, fs, params.twitch_time, params.emg_delay)
    posture = rec["posture"]
    if np.any(posture != np.round(posture)):
        raise EmgError(f"{recording}: 'posture' must hold whole numbers")
    n = len(result.postures)
    held = np.unique(posture[posture >= 0]).astype(int)
    if held.size == 0:
        raise EmgError(f"{recording}: no sample is marked with a posture (all 'posture' values are −1)")
    if held.max() >= n:
        raise EmgError(f"{recording}: posture {held.max()} marked, but the problem has {n} postures")
    exp = np.array([u[posture == k].mean(axis=0) for k in held])
    idx = [MUSCLES.index(m) for m in muscles]
    mod = result.array("neural_activation")[held][:, idx]
    # A posture without an answer has no activations (NaN): both sides are compared,
    # and normalised, over the postures with one.
    ok = np.isfinite(mod).all(axis=1)
    exp_n = exp / _largest(exp[ok])
    mod_n = mod / _largest(mod[ok])
    r, rmse = {}, {}
    for j, m in enumerate(muscles):
        a, b = mod_n[ok, j], exp_n[ok, j]
        r[m] = float(np.corrcoef(a, b)[0, 1]) if a.size > 1 and a.std() > 0 and b.std() > 0 else float("nan")
        rmse[m] = float(np.sqrt(np.mean((a - b) ** 2))) if a.size else float("nan")
    return EmgComparison(muscles, held, mod_n, exp_n, r, rmse, synthetic)


def _largest(values) -> np.ndarray:
    """Each column's largest value, 1 where it is not positive or there is no row."""
    top = values.max(axis=0) if len(values) else np.zeros(values.shape[1])
    return np.where(top > 0, top, 1.0)


@dataclass(frozen=True)
class HoldProtocol:
    """How a synthetic recording is taken: sampled at ``fs`` Hz, each posture held
    ``hold`` s with ``gap`` s of rest between."""

    fs: float = 1000.0
    hold: float = 2.0
    gap: float = 0.5


def synthetic_recording(result, postures, path, mvc_path, protocol: HoldProtocol = HoldProtocol(), seed: int = 0,
                        muscles=("FDP", "FDS", "EDC")) -> None:
    """Write a SYNTHETIC recording and MVC file in the format above: the model's own
    excitations at ``postures`` (its neural activations u — a held excitation e gives
    u = e through the unit-gain Eq. 10 filter, so e = u is what the comparison inverts —
    each muscle scaled to 30 % of MVC at its largest, with a seeded ±20 % per-posture
    perturbation so the comparison is not perfect), held as ``protocol`` says, turned
    into raw sEMG by :func:`~relaxfinger.model.activation.synthetic_semg`.
    The first line says the data are synthetic."""
    rng = np.random.default_rng(seed)
    idx = [MUSCLES.index(m) for m in muscles]
    u = result.array("neural_activation")[list(postures)][:, idx]
    # Scale to a visible share of MVC; only the shape across postures matters.
    level = 0.3 * u / np.maximum(u.max(axis=0), 1e-300) * rng.uniform(0.8, 1.2, u.shape)
    fs = protocol.fs
    nh, ng = int(round(protocol.hold * fs)), int(round(protocol.gap * fs))
    pieces, marks = [np.zeros((ng, len(idx)))], [np.full(ng, -1)]
    for k, p in enumerate(postures):
        pieces += [np.repeat(level[k:k + 1], nh, axis=0), np.zeros((ng, len(idx)))]
        marks += [np.full(nh, p), np.full(ng, -1)]
    prof, mark = np.concatenate(pieces), np.concatenate(marks)
    raw = synthetic_semg(prof, fs, seed)
    mvc = synthetic_mvc(3.0, fs, seed + 1, n_channels=len(idx))
    t = np.arange(raw.shape[0]) / fs
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write("# SYNTHETIC sEMG made by relaxfinger.studies.emg.synthetic_recording (not a measurement)\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["time", "posture", *muscles])
        for i in range(raw.shape[0]):
            w.writerow([f"{t[i]:.4f}", int(mark[i]), *(f"{v:.4e}" for v in raw[i])])
    with open(mvc_path, "w", encoding="utf-8", newline="") as fh:
        fh.write("# SYNTHETIC MVC made by relaxfinger.studies.emg.synthetic_recording (not a measurement)\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["time", *muscles])
        for i in range(mvc.shape[0]):
            w.writerow([f"{i / fs:.4f}", *(f"{v:.4e}" for v in mvc[i])])
