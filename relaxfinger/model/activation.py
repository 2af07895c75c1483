"""Excitation, neural activation and muscle activation (docs/model.md §6-7, paper Eqs. 7, 8, 10).

The chain is raw sEMG (V) -> :func:`semg_envelope` -> :func:`normalised_excitation`
e(t) in [0, 1] -> :func:`neural_activation_from_excitation` u(t) in [0, 1] ->
:func:`activation_from_neural` a(t) in [0, 1]. The estimation pipeline needs the way back,
:func:`neural_from_activation` (a -> u).

All quantities are dimensionless fractions except the sampling rate ``fs`` (Hz), times
(s) and raw sEMG (V). Time runs along axis 0; channels (muscles) along axis 1.
Manal-Buchanan shape factors ``A`` may be a scalar or an array that broadcasts against the
activations, e.g. ``DEFAULT.shape_A`` of shape (6,) against u of shape (n, 6).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import lambertw

from .params import DEFAULT


def _signal():
    # scipy.signal takes about a second to import (it pulls in scipy.stats); only the
    # sEMG filters need it, never a solve.
    from scipy import signal

    return signal

#: Centre O = (0.3085, 0.3085) of the Manal-Buchanan A-line (biceps node point).
_O = 0.3085
#: Largest allowed shape factor (Manal & Buchanan 2003).
A_MAX = 0.12
#: Below this the curve is the identity: the root x -> 0 and the log segment degenerates.
A_IDENTITY = 1e-6

# Taylor coefficients of g1(x) = 1 - (1 - e^-x)/x = sum_{n>=1} (-1)^(n+1) x^n / (n+1)!.
_NSER = 18
_G1_SERIES = np.array([(-1.0) ** (n + 1) / math.factorial(n + 1) for n in range(1, _NSER + 1)])


@dataclass(frozen=True)
class ManalBuchanan:
    """Coefficients of one Manal-Buchanan curve (all dimensionless).

    ``a = alpha ln(beta u + 1)`` for ``0 <= u < u0`` and ``a = m u + c`` for
    ``u0 <= u <= 1``; (u0, a0) is the node point. For ``identity=True`` (A < 1e-6) the curve
    is ``a = u`` and ``alpha = inf``, ``beta = 0`` are its limits.
    """

    A: float
    u0: float
    a0: float
    alpha: float
    beta: float
    m: float
    c: float
    identity: bool = False

    @property
    def initial_slope(self) -> float:
        """da/du at u = 0, i.e. alpha beta (1 for the identity)."""
        return 1.0 if self.identity else self.alpha * self.beta


def _check_A(A) -> np.ndarray:
    A = np.asarray(A, dtype=float)
    if not np.all(np.isfinite(A)) or np.any((A < 0) | (A > A_MAX)):
        raise ValueError(f"Manal-Buchanan shape factor A must lie in [0, {A_MAX}], got {A!r}")
    return A


def _g1(x: np.ndarray) -> np.ndarray:
    """1 - (1 - e^-x)/x, without cancellation for small x (series below 0.5)."""
    x = np.asarray(x, dtype=float)
    small = x < 0.5
    xs = np.where(small, x, 0.0)
    ser = np.polynomial.polynomial.polyval(xs, np.concatenate(([0.0], _G1_SERIES)))
    xl = np.where(small, 1.0, x)
    direct = (xl + np.expm1(-xl)) / xl
    return np.where(small, ser, direct)


def _g1_prime(x: np.ndarray) -> np.ndarray:
    """d/dx of :func:`_g1` (only steers Newton, so modest accuracy suffices)."""
    x = np.asarray(x, dtype=float)
    small = x < 0.5
    xs = np.where(small, x, 0.0)
    dcoef = _G1_SERIES * np.arange(1, _NSER + 1)
    ser = np.polynomial.polynomial.polyval(xs, dcoef)
    xl = np.where(small, 1.0, x)
    direct = -(xl * np.exp(-xl) + np.expm1(-xl)) / xl**2
    return np.where(small, ser, direct)


def _coefficient_arrays(A: np.ndarray):
    """Elementwise (u0, a0, alpha, beta, m, c, identity) for an array of valid A.

    Identity entries get placeholder alpha = beta = 1 so that callers can evaluate both
    branches without inf * 0; callers must mask them with ``identity``.
    """
    identity = A < A_IDENTITY
    Ae = np.where(identity, 0.05, A)  # any valid non-identity value; masked later
    h = Ae / math.sqrt(2.0)
    u0 = _O - h
    a0 = _O + h
    m = (1.0 - a0) / (1.0 - u0)
    c = 2.0 * h / (1.0 - u0)  # = 1 - m = (a0 - u0)/(1 - u0), without cancellation
    s = c / a0  # = 1 - k, k = m u0 / a0; solve g1(x) = s
    k = 1.0 - s
    # Closed form x = 1/k + W0(-e^{-1/k}/k); W0 is ill-conditioned near its branch point
    # (small A), so it only seeds Newton on the cancellation-free g1(x) = s.
    with np.errstate(all="ignore"):
        x = (1.0 / k + lambertw(-np.exp(-1.0 / k) / k, 0).real).astype(float)
    bad = ~np.isfinite(x) | (x <= 0)
    x = np.where(bad, 2.0 * s * (1.0 + 2.0 * s / 3.0), x)  # series inverse of g1
    for _ in range(8):
        dx = (_g1(x) - s) / _g1_prime(x)
        x = x - dx
    alpha = a0 / x
    beta = np.expm1(x) / u0
    alpha = np.where(identity, 1.0, alpha)
    beta = np.where(identity, 1.0, beta)
    u0 = np.where(identity, _O, u0)
    a0 = np.where(identity, _O, a0)
    m = np.where(identity, 1.0, m)
    c = np.where(identity, 0.0, c)
    return u0, a0, alpha, beta, m, c, identity


def manal_buchanan_coefficients(A: float) -> ManalBuchanan:
    """Coefficients of the Manal-Buchanan curve for one shape factor ``A`` in [0, 0.12].

    Node u0 = 0.3085 - A/√2, a0 = 0.3085 + A/√2; m = (1 - a0)/(1 - u0), c = 1 - m;
    α = a0/x and β = expm1(x)/u0 with x > 0 the root of (1 - e^-x)/x = m u0/a0 (value and
    slope continuity at the node). A < 1e-6 gives the identity. Raises ValueError outside
    [0, 0.12].
    """
    A_arr = _check_A(A)
    if A_arr.ndim != 0:
        raise ValueError("manal_buchanan_coefficients takes one scalar A")
    a = float(A_arr)
    if a < A_IDENTITY:
        return ManalBuchanan(a, _O, _O, math.inf, 0.0, 1.0, 0.0, identity=True)
    u0, a0, alpha, beta, m, c, _ = _coefficient_arrays(A_arr)
    return ManalBuchanan(a, float(u0), float(a0), float(alpha), float(beta), float(m), float(c))


def _result(x: np.ndarray):
    return x[()] if x.ndim == 0 else x


def activation_from_neural(u, A):
    """Muscle activation a(u) (paper Eq. 8); ``u`` clipped to [0, 1].

    ``u``: any shape; ``A``: scalar or array broadcasting against ``u``. Returns a of the
    broadcast shape (a float for scalar inputs).
    """
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    u0, a0, alpha, beta, m, c, ident = _coefficient_arrays(_check_A(A))
    with np.errstate(invalid="ignore"):
        log_part = alpha * np.log1p(beta * u)
    a = np.where(u < u0, log_part, m * u + c)
    # m u + c can round to 1 + eps at u = 1
    return _result(np.clip(np.where(ident, u, a), 0.0, 1.0))


def neural_from_activation(a, A):
    """Neural activation u(a), the exact inverse of :func:`activation_from_neural`;
    ``a`` clipped to [0, 1]. u = expm1(a/α)/β below a0, (a - c)/m above.

    Shapes as in :func:`activation_from_neural`.
    """
    a = np.clip(np.asarray(a, dtype=float), 0.0, 1.0)
    u0, a0, alpha, beta, m, c, ident = _coefficient_arrays(_check_A(A))
    with np.errstate(over="ignore", invalid="ignore"):
        log_part = np.expm1(a / alpha) / beta
    u = np.where(a < a0, log_part, (a - c) / m)
    return _result(np.clip(np.where(ident, a, u), 0.0, 1.0))


def activation_slope(u, A):
    """da/du of :func:`activation_from_neural`: αβ/(1 + βu) below u0, m above (C¹ at u0).

    Shapes as in :func:`activation_from_neural`; ``u`` clipped to [0, 1].
    """
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    u0, a0, alpha, beta, m, c, ident = _coefficient_arrays(_check_A(A))
    s = np.where(u < u0, alpha * beta / (1.0 + beta * u), m)
    return _result(np.asarray(np.where(ident, 1.0, s)))


# --------------------------------------------------------------------------- EMG filter


def emg_filter_coefficients(fs: float, twitch_time: float = DEFAULT.twitch_time,
                            delay: float = DEFAULT.emg_delay):
    """Coefficients ``(alpha, beta1, beta2, delay_samples)`` of paper Eq. 10 at rate ``fs`` (Hz).

    A critically damped twitch of time-to-peak ``twitch_time`` T (s), discretised with
    backward differences, gives γ1 = γ2 = -1/(1 + 1/(fs T)); β1 = γ1 + γ2, β2 = γ1 γ2,
    α = 1 + β1 + β2 (unit DC gain); ``delay_samples`` = round(``delay`` fs) with delay in s.
    """
    fs, T, d = float(fs), float(twitch_time), float(delay)
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"sampling rate fs must be a positive number of Hz, got {fs}")
    if not (np.isfinite(T) and T > 0):
        raise ValueError(f"twitch_time must be positive (s), got {T}")
    if not (np.isfinite(d) and d >= 0):
        raise ValueError(f"delay must be non-negative (s), got {d}")
    gamma = -1.0 / (1.0 + 1.0 / (fs * T))
    beta1 = 2.0 * gamma
    beta2 = gamma * gamma
    alpha = 1.0 + beta1 + beta2
    return alpha, beta1, beta2, int(round(d * fs))


def neural_activation_from_excitation(e, fs: float, twitch_time: float = DEFAULT.twitch_time,
                                      delay: float = DEFAULT.emg_delay):
    """Neural activation u(t) from excitation e(t) (paper Eq. 10), along axis 0.

    u(t) = α e(t - d) - β1 u(t-1) - β2 u(t-2). ``e``: shape (n,) or (n, k), sampled at
    ``fs`` Hz, clamped to [0, 1]. The filter starts in steady state at e[0] and the delay
    shifts by whole samples holding e[0] before the start, so a constant input gives a
    constant output. Returns u of the same shape.
    """
    e = np.asarray(e, dtype=float)
    if e.ndim not in (1, 2) or e.shape[0] == 0:
        raise ValueError(f"excitation must have shape (n,) or (n, k) with n >= 1, got {e.shape}")
    if not np.all(np.isfinite(e)):
        raise ValueError("excitation contains NaN or inf")
    alpha, beta1, beta2, nd = emg_filter_coefficients(fs, twitch_time, delay)
    e = np.clip(e, 0.0, 1.0)
    if nd > 0:
        head = np.repeat(e[:1], min(nd, e.shape[0]), axis=0)
        e = np.concatenate([head, e[: max(e.shape[0] - nd, 0)]], axis=0)
    b, a = [alpha], [1.0, beta1, beta2]
    # Exact steady state of lfilter's transposed direct form II at unit gain (lfilter_zi
    # solves a system whose conditioning ~1/(1 + gamma)^2 costs ~1e-13 here).
    zi = np.array([-(beta1 + beta2), -beta2]).reshape((2,) + (1,) * (e.ndim - 1)) * e[:1]
    u, _ = _signal().lfilter(b, a, e, axis=0, zi=zi)
    return u


# ------------------------------------------------------------------------ sEMG processing


def _as_signal(x, name: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim not in (1, 2):
        raise ValueError(f"{name} must have shape (n,) or (n, k), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} contains NaN or inf")
    return x


def _filtfilt(sos: np.ndarray, x: np.ndarray, what: str) -> np.ndarray:
    # scipy's default padlen for sosfiltfilt; shorter signals cannot be filtered zero-lag.
    ntaps = 2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum())
    padlen = 3 * ntaps
    if x.shape[0] <= padlen:
        raise ValueError(f"signal too short for the zero-lag {what}: {x.shape[0]} samples, "
                         f"need more than {padlen}")
    return _signal().sosfiltfilt(sos, x, axis=0)


def semg_envelope(raw, fs: float, band=(10.0, 450.0), lowpass: float = 6.0, order: int = 2):
    """Linear envelope (V) of raw sEMG (V), along axis 0.

    Remove the mean, zero-lag Butterworth band-pass ``band`` (Hz), full-wave rectify,
    zero-lag Butterworth low-pass at ``lowpass`` Hz. ``order`` is the design order of each
    filter (forward-backward doubles it). ``raw``: shape (n,) or (n, k) at ``fs`` Hz;
    returns the same shape. Raises ValueError if a cut-off is not below fs/2, the band is
    not increasing, or the signal is too short or not finite.
    """
    x = _as_signal(raw, "raw sEMG")
    fs = float(fs)
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"sampling rate fs must be a positive number of Hz, got {fs}")
    lo, hi = map(float, band)
    nyq = fs / 2.0
    if not 0 < lo < hi:
        raise ValueError(f"band must satisfy 0 < low < high, got {band}")
    if hi >= nyq:
        raise ValueError(f"fs = {fs} Hz is too low for the band-pass {band} Hz: the high cut "
                         f"must be below fs/2 = {nyq} Hz")
    if not 0 < lowpass < nyq:
        raise ValueError(f"low-pass cut-off must lie in (0, fs/2 = {nyq}) Hz, got {lowpass}")
    if int(order) != order or order < 1:
        raise ValueError(f"filter order must be a positive integer, got {order}")
    x = x - x.mean(axis=0)
    bp = _signal().butter(int(order), [lo, hi], btype="bandpass", fs=fs, output="sos")
    x = np.abs(_filtfilt(bp, x, "band-pass"))
    lp = _signal().butter(int(order), lowpass, btype="lowpass", fs=fs, output="sos")
    return _filtfilt(lp, x, "low-pass")


def normalised_excitation(raw, fs: float, mvc_raw, **kw):
    """Excitation e(t) in [0, 1]: the envelope of ``raw`` divided, per column, by the peak
    of the envelope of ``mvc_raw`` (same ``fs`` and processing), clipped to [0, 1].

    ``raw``: (n,) or (n, k); ``mvc_raw``: (n_mvc,) or (n_mvc, k) with the same columns.
    ``kw`` goes to :func:`semg_envelope`. Returns the shape of ``raw``.
    """
    env = semg_envelope(raw, fs, **kw)
    mvc = semg_envelope(mvc_raw, fs, **kw)
    if mvc.shape[1:] != env.shape[1:]:
        raise ValueError(f"MVC recording has columns {mvc.shape[1:]}, signal has {env.shape[1:]}")
    peak = mvc.max(axis=0)
    if np.any(peak <= 0):
        raise ValueError("MVC envelope peak must be positive")
    return np.clip(env / peak, 0.0, 1.0)


# ----------------------------------------------------------------- synthetic sEMG (demo)


def synthetic_semg(activation_profile, fs: float, seed: int, amplitude: float | np.ndarray = 1e-3,
                   band=(20.0, 250.0), noise_rms: float = 5e-6):
    """SYNTHETIC raw sEMG (V) for demos and tests; not a physiological model.

    Gaussian noise band-limited to ``band`` Hz (where surface EMG power mostly lies; high
    cut capped at 0.45 fs), scaled to RMS ``amplitude`` V at excitation 1, multiplied sample
    by sample by ``activation_profile`` (shape (n,) or (n, k), in [0, 1], at ``fs`` Hz),
    plus white noise of RMS ``noise_rms`` V (the amplifier floor). Deterministic for a given ``seed``.
    Returns the profile's shape.
    """
    prof = _as_signal(activation_profile, "activation profile")
    fs = float(fs)
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError(f"sampling rate fs must be a positive number of Hz, got {fs}")
    lo, hi = float(band[0]), min(float(band[1]), 0.45 * fs)
    if not 0 < lo < hi:
        raise ValueError(f"fs = {fs} Hz is too low for a synthetic band starting at {lo} Hz")
    rng = np.random.default_rng(seed)
    white = rng.standard_normal(prof.shape)
    sos = _signal().butter(4, [lo, hi], btype="bandpass", fs=fs, output="sos")
    carrier = _signal().sosfilt(sos, white, axis=0)
    rms = np.sqrt(np.mean(carrier**2, axis=0))
    carrier = carrier / np.where(rms > 0, rms, 1.0)
    floor = noise_rms * rng.standard_normal(prof.shape)
    return amplitude * np.clip(prof, 0.0, 1.0) * carrier + floor


def synthetic_mvc(duration: float, fs: float, seed: int, n_channels: int | None = None,
                  amplitude: float | np.ndarray = 1e-3, **kw):
    """SYNTHETIC raw MVC recording (V): :func:`synthetic_semg` at excitation 1 for
    ``duration`` s. Shape (n,) if ``n_channels`` is None, else (n, n_channels)."""
    n = int(round(float(duration) * float(fs)))
    if n < 1:
        raise ValueError(f"MVC duration {duration} s gives no samples at fs = {fs} Hz")
    shape = (n,) if n_channels is None else (n, int(n_channels))
    return synthetic_semg(np.ones(shape), fs, seed, amplitude=amplitude, **kw)
