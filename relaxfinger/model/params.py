"""The default parameter set of the middle-finger model, each number with its source.

Everything is SI (m, N, kg, s). A problem file's ``[model]`` table overrides entries by
muscle or moment-arm name through :meth:`Parameters.with_overrides`; unknown names are
errors, and a problem file's values must lie in :data:`PHYSICAL_RANGES`. Numbers marked
*estimate* are defensible choices, not measurements.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Any, Callable, Hashable, Mapping, TypeVar

import numpy as np

#: Joints in the paper's order (1 = DIP, 2 = PIP, 3 = MCP).
JOINTS: tuple[str, ...] = ("DIP", "PIP", "MCP")
#: Muscles in the paper's column order.
MUSCLES: tuple[str, ...] = ("FDP", "FDS", "LU", "RI", "UI", "EDC")
#: Muscles with a force-distribution coefficient β, in β order.
BETA_MUSCLES: tuple[str, ...] = ("EDC", "LU", "RI", "UI")
#: Column of each β muscle in the force vector (F[BETA_INDEX] are the β muscles' forces).
BETA_INDEX: tuple[int, ...] = tuple(MUSCLES.index(m) for m in BETA_MUSCLES)
#: The same columns as a read-only integer array, to pick the β muscles out of an array
#: (``F[..., BETA_COLUMNS]``; a tuple there would index several axes).
BETA_COLUMNS: np.ndarray = np.array(BETA_INDEX)
BETA_COLUMNS.setflags(write=False)
#: The 13 moment arms, in the order of docs/model.md §4.
MOMENT_ARMS: tuple[str, ...] = (
    "FDP/DIP", "FDP/PIP", "FDS/PIP", "FDP/MCP", "FDS/MCP",
    "LU/MCP", "RI/MCP", "UI/MCP",
    "TE/DIP", "ES/PIP", "RB/PIP", "UB/PIP", "EDC/MCP",
)
#: Joint each moment arm acts at (0 = DIP, 1 = PIP, 2 = MCP).
MOMENT_ARM_JOINT: tuple[int, ...] = tuple(JOINTS.index(n.split("/")[1]) for n in MOMENT_ARMS)
#: Phalanges, proximal to distal.
SEGMENTS: tuple[str, ...] = ("P1", "P2", "P3")
#: Usual range of motion per joint in degrees (docs/model.md §1): postures outside it are
#: warned about, and a moment-arm law must give a usable arm over it.
USUAL_RANGE_DEG: Mapping[str, tuple[float, float]] = MappingProxyType(
    {"DIP": (-20.0, 90.0), "PIP": (-10.0, 110.0), "MCP": (-30.0, 90.0)})


def nearest(given: str, allowed: Sequence[str]) -> str:
    """' (did you mean b?)' with the name of ``allowed`` closest to ``given`` (case
    aside), or '' where none is close."""
    lower = {a.lower(): a for a in allowed}
    near = difflib.get_close_matches(str(given).lower(), list(lower), n=1, cutoff=0.6)
    return f" (did you mean {lower[near[0]]}?)" if near else ""


def one_of(given: str, allowed: Sequence[str]) -> str:
    """'expected one of a, b, c' for a name ``given`` that is not in ``allowed``, with
    the nearest allowed name where one is close: '… (did you mean b?)'."""
    return f"expected one of {', '.join(allowed)}{nearest(given, allowed)}"


#: The keys a moment arm's table in ``[model.moment_arms]`` may give, by law.
ARM_KEYS: Mapping[str, tuple[str, ...]] = MappingProxyType({"bowstring": ("law", "h", "d"),
                                                           "constant": ("law", "h")})


@dataclass(frozen=True)
class MomentArm:
    """One tendon's moment arm about one joint, in m.

    ``law = "bowstring"``: r(θ) = h cos(θ/2) + d sin(θ/2), a tendon running straight
    between pulley mouths at distance ``d`` along each bone and depth ``h``.
    ``law = "constant"``: r = h.
    """

    law: str
    h: float
    d: float = 0.0
    source: str = ""

    def __post_init__(self) -> None:
        if self.law not in ARM_KEYS:
            raise ValueError(f"moment-arm law must be 'bowstring' or 'constant', not {self.law!r}")

    @property
    def peak(self) -> float | None:
        """The joint angle (rad) where a bowstring arm is largest, θ* = 2 atan(d/h)
        (r(θ*) = √(h² + d²)); None for a constant arm."""
        return 2.0 * math.atan2(self.d, self.h) if self.law == "bowstring" else None

    def at(self, theta) -> np.ndarray:
        """The arm r(θ) (m) at the joint angle(s) ``theta`` (rad)."""
        theta = np.asarray(theta, dtype=float)
        if self.law == "constant":
            return np.full(theta.shape, float(self.h))
        return self.h * np.cos(0.5 * theta) + self.d * np.sin(0.5 * theta)

    def extremes(self, lo: float, hi: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """((θ, r) where the arm is least, (θ, r) where it is largest) over lo ≤ θ ≤ hi
        (rad, within [−π/2, π]; h > 0): at an end, or at the bowstring's peak
        θ* = 2 atan(d/h) for the largest (r is a cosine of θ/2 there, and its trough
        lies outside)."""
        angles = [lo, hi]
        if self.peak is not None and lo < self.peak < hi:
            angles.append(self.peak)
        r = self.at(angles)
        least, most = int(np.argmin(r)), int(np.argmax(r))
        return (angles[least], float(r[least])), (angles[most], float(r[most]))


_AN1979 = "An et al. 1979 digit-3 tendon geometry, scaled as in Synek et al. 2019 (PeerJ 7:e7470)"

_DEFAULT_MOMENT_ARMS = {
    "FDP/DIP": MomentArm("bowstring", 4.6e-3, 4.3e-3, _AN1979),
    "FDP/PIP": MomentArm("bowstring", 6.4e-3, 10.2e-3, _AN1979),
    "FDS/PIP": MomentArm("bowstring", 5.1e-3, 10.3e-3, _AN1979),
    "FDP/MCP": MomentArm("bowstring", 10.0e-3, 8.6e-3, _AN1979),
    "FDS/MCP": MomentArm("bowstring", 12.0e-3, 9.3e-3, _AN1979),
    "LU/MCP": MomentArm("bowstring", 9.9e-3, 14.3e-3, _AN1979),
    # The least certain entry: 2.5-8 mm at 0 deg across sources.
    "RI/MCP": MomentArm("bowstring", 8.2e-3, 14.3e-3, _AN1979 + "; least certain (2.5-8 mm)"),
    "UI/MCP": MomentArm("bowstring", 3.7e-3, 12.7e-3, _AN1979),
    "TE/DIP": MomentArm("constant", 4.0e-3, 0.0, _AN1979 + " at 0 deg"),
    "ES/PIP": MomentArm("constant", 5.6e-3, 0.0, _AN1979 + " at 0 deg"),
    "RB/PIP": MomentArm("constant", 2.7e-3, 0.0, _AN1979 + " at 0 deg"),
    "UB/PIP": MomentArm("constant", 2.2e-3, 0.0, _AN1979 + " at 0 deg"),
    "EDC/MCP": MomentArm("constant", 9.2e-3, 0.0, _AN1979 + " at 0 deg"),
}

#: Where each per-muscle and scalar default comes from (shown in reports and docs).
SOURCES: Mapping[str, str] = MappingProxyType({
    "fmax": "45 N/cm^2 x PCSA of Chao et al. 1989 (via Synek et al. 2019)",
    "l0": "FDP, FDS: Brand et al. 1981 digit-3 resting fibre length; LU, RI, UI, EDC: estimate",
    "ia": "estimate (Lieber 1992 / Jacobson 1992 type fibre-to-muscle length ratios)",
    "shape_A": "Manal & Buchanan 2003 shape factor, values of Allouch et al. 2014 Sec. 4",
    "moment_arms": _AN1979,
    "passive": "Allouch et al. 2014 Eq. 6 (b1 = 0.03, b2 = 7)",
    "strain_max": "Allouch et al. 2014 (|eps| <= 0.5)",
    "band_fractions": "TE transmission from RB and UB, Chao et al. 1989 / Brook et al. 1995 via Allouch Table 1",
    "beta_max": "Allouch et al. 2014 Sec. 2 (beta_EDC <= 0.5, others <= 1)",
    "segment_length": "P1, P2: An 1979 / Synek 2019 scaling; P3 DIP-to-tip with pulp added",
    "segment_mass": "estimate (a 22 g finger)",
    "com_fraction": "estimate (centre of mass at 0.45 L from the proximal joint)",
    "gravity": "standard gravity",
    "twitch_time": "estimate (time-to-peak of the EMG-to-activation twitch)",
    "emg_delay": "estimate (electromechanical delay)",
})

#: The constants of the muscles' Hill curves (force-length laws and strain bound): all
#: that :meth:`Parameters.derived` values may depend on.
HILL_CONSTANTS = ("ia", "passive_b1", "passive_b2", "strain_max")
#: Per-muscle quantities that the ``[model]`` table may override by muscle name.
PER_MUSCLE = ("fmax", "l0", "ia", "shape_A")
#: Per-segment quantities that the ``[model]`` table may override by segment name.
PER_SEGMENT = ("segment_length", "segment_mass", "com_fraction")
#: Scalar quantities that the ``[model]`` table may override.
SCALARS = ("passive_b1", "passive_b2", "strain_max", "gravity", "twitch_time", "emg_delay")
#: Every quantity :meth:`Parameters.with_overrides` takes, in the order messages list them.
OVERRIDE_KEYS = PER_MUSCLE + PER_SEGMENT + SCALARS + ("moment_arms",)


#: Why the passive law's constants must be positive (the certificate's proofs rest on it).
CERTIFICATE_PASSIVE = ("the certificate's proofs need the passive law fp(ε) = b1 (exp(b2 ε) − 1) "
                       "increasing and convex, i.e. passive_b1 > 0 and passive_b2 > 0")


@dataclass(frozen=True)
class PhysicalRange:
    """The values a problem file may give a parameter (SI units), the unit slips that
    would bring an outside value into it (name, factor to SI) and where the range comes
    from (docs/model.md §10). ``zero``: exactly 0 is allowed too (what leaves the
    quantity out, e.g. a weightless finger), though values between 0 and ``lo`` are
    not. ``why`` replaces the usual message for a value ≤ 0 where refusing it is an
    assumption of the certificate rather than physiology."""

    lo: float
    hi: float
    unit: str
    source: str
    slips: tuple[tuple[str, float], ...] = ()
    lo_open: bool = False
    hi_open: bool = False
    why: str = ""
    zero: bool = False

    def contains(self, v: float) -> bool:
        """Whether the value ``v`` (SI units) lies in the range."""
        above = v > self.lo if self.lo_open else v >= self.lo
        below = v < self.hi if self.hi_open else v <= self.hi
        return (above and below) or (self.zero and v == 0)

    def interval(self) -> str:
        """The range as text, e.g. ``1…500 N``, ``0 or 0.5…20 m/s^2`` or ``(0, 1)``."""
        unit = f" {self.unit}" if self.unit else ""
        zero = "0 or " if self.zero else ""
        if not (self.lo_open or self.hi_open):
            return f"{zero}{self.lo:g}\u2026{self.hi:g}{unit}"
        hi = "\u221e" if np.isinf(self.hi) else f"{self.hi:g}"
        return f"{zero}{'(' if self.lo_open else '['}{self.lo:g}, {hi}{')' if self.hi_open else ']'}{unit}"

    def problem(self, v: float) -> str | None:
        """None for a value inside the range; else the one-line complaint, with the likely
        unit slip where one fits."""
        if self.contains(v):
            return None
        unit = f" {self.unit}" if self.unit else ""
        if self.why and v <= 0:
            return f"{v:g}{unit} is not allowed: {self.why}"
        if self.zero:
            within = dataclasses.replace(self, zero=False).interval()
            msg = f"{v:g}{unit} is neither 0 nor within {within}"
        else:
            msg = f"{v:g}{unit} is outside {self.interval()}"
        fits = [(name, factor) for name, factor in self.slips if self.contains(v * factor)]
        if fits:
            names = " or ".join(name for name, _ in fits)
            values = ", ".join(f"{v:g} {name} = {v * factor:.6g}{unit}" for name, factor in fits)
            msg += f" (given in {names}? {values})"
        return msg


_MM, _CM, _G, _MS, _PCT = ("mm", 1e-3), ("cm", 1e-2), ("g", 1e-3), ("ms", 1e-3), ("%", 1e-2)

#: Physical range of every parameter a problem file's ``[model]`` table may override
#: (moment arms: :data:`MOMENT_ARM_LIMIT_M`). Sources in docs/model.md §10.
PHYSICAL_RANGES: Mapping[str, PhysicalRange] = MappingProxyType({
    "fmax": PhysicalRange(1.0, 500.0, "N", "PCSA 0.1-4.2 cm^2 (Chao et al. 1989 via Synek et al. 2019; "
                          "Jacobson et al. 1992) x 35-45 N/cm^2, with margin", slips=(("kN", 1e3),)),
    "l0": PhysicalRange(0.005, 0.2, "m", "finger-muscle fibre lengths 20-70 mm (Brand et al. 1981; Lieber et al. "
                        "1992; Jacobson et al. 1992), with margin", slips=(_MM, _CM)),
    "ia": PhysicalRange(0.05, 1.0, "", "definition: fibre length / muscle-belly length (Woittiez et al. "
                        "1984), at most 1; finger muscles 0.3-0.9 (Lieber et al. 1992; Jacobson et al. 1992)",
                        slips=(_PCT,)),
    "shape_A": PhysicalRange(0.0, 0.12, "", "Manal & Buchanan 2003"),
    "segment_length": PhysicalRange(0.005, 0.08, "m", "phalanx lengths 0.1-0.27 of a 0.16-0.22 m hand "
                                    "(Buchholz et al. 1992), with margin", slips=(_MM, _CM)),
    "segment_mass": PhysicalRange(1e-4, 0.05, "kg", "the whole hand is 0.6 % of body mass (de Leva 1996): "
                                  "phalanges of a few grams in an adult, down to about 1 g in a newborn; 0 leaves "
                                  "the phalanx's weight out", slips=(_G,), zero=True),
    "com_fraction": PhysicalRange(0.1, 0.9, "", "estimate: well inside the phalanx (default 0.45)",
                                  slips=(_PCT,)),
    "passive_b1": PhysicalRange(1e-4, 1.0, "", "exponential passive laws fp = b1 (exp(b2 eps) - 1) of the "
                                "literature: b1 0.03 (Allouch et al. 2014), 1/(e^4 - 1) = 0.019 (Thelen 2003), "
                                "with a wide margin; > 0 for the certificate (docs/model.md §10.3)",
                                why=CERTIFICATE_PASSIVE),
    "passive_b2": PhysicalRange(0.5, 50.0, "", "exponential passive laws of the literature: b2 7 (Allouch et al. "
                                "2014), k_PE/eps0 = 4/0.6 = 6.7 (Thelen 2003), with a wide margin; > 0 for the "
                                "certificate (docs/model.md §10.3)", why=CERTIFICATE_PASSIVE),
    "strain_max": PhysicalRange(0.05, 0.95, "", "a muscle works between about 0.5 and 1.6 times its optimal "
                                "length (Gordon, Huxley & Julian 1966), |eps| <= 0.5 in Allouch et al. 2014; "
                                "below 1 for Maurel's law (1 + eps > 0)", slips=(_PCT,)),
    "gravity": PhysicalRange(0.5, 20.0, "m/s^2", "standard gravity 9.80665 m/s^2; from below the Moon's "
                             "1.62 m/s^2 to 2 g, or 0 (weightless)", slips=(("ft/s^2", 0.3048),), zero=True),
    "twitch_time": PhysicalRange(0.005, 0.2, "s", "twitch contraction times of human muscle 20-100 ms "
                                 "(Buchthal & Schmalbruch 1970), with margin", slips=(_MS,)),
    "emg_delay": PhysicalRange(0.0, 0.2, "s", "electromechanical delay 10-100 ms (Buchanan et al. 2004), "
                               "with margin", slips=(_MS,)),
})
#: Largest passive force at the strain bound a problem file may give, in units of Fmax:
#: b1 (exp(b2 ε_max) − 1). Published laws give about 1 (Allouch et al. 2014: 0.96 at
#: ε = 0.5; Thelen 2003: 1 at ε0 = 0.6 by definition); tendons are built to a safety
#: factor of about 2–8 over their muscle's maximal force (Ker, Alexander & Bennett 1988),
#: so no tissue carries 100 × Fmax.
PASSIVE_AT_BOUND_MAX = 100.0
#: Largest moment-arm geometry h, |d| a problem file may give, m (An et al. 1979: 2-17 mm).
MOMENT_ARM_LIMIT_M = 0.05
#: Least arm a moment-arm law may give over its joint's usual range of motion, m: a
#: tendon, about a millimetre thick, runs at least its own radius from the joint's axis
#: (the default law's least arm is UI/MCP's 0.29 mm at MCP -30 deg).
MOMENT_ARM_MIN_M = 1e-4


_T = TypeVar("_T")


def frozen_array(values) -> np.ndarray:
    """``values`` as a new read-only float array (a parameter's or a geometry's, shared
    by every solve that reads it, must not change under them)."""
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Parameters:
    """The model's parameters, SI units. Arrays are in :data:`MUSCLES` or
    :data:`SEGMENTS` order and read-only; use :meth:`with_overrides` or
    :func:`dataclasses.replace` to change them. Two parameter sets are equal when every
    field holds the same values (arrays element by element), and equal ones hash alike."""

    #: Maximum isometric force Fmax per muscle, N.
    fmax: np.ndarray = field(default_factory=lambda: frozen_array([184.5, 189.0, 9.0, 126.0, 99.0, 76.5]))
    #: Optimal fibre length l0 per muscle, m (only converts strain to length change).
    l0: np.ndarray = field(default_factory=lambda: frozen_array([66e-3, 70e-3, 60e-3, 25e-3, 25e-3, 60e-3]))
    #: Index of architecture ia (fibre / muscle length) per muscle, in (0, 1].
    ia: np.ndarray = field(default_factory=lambda: frozen_array([0.33, 0.38, 0.90, 0.40, 0.40, 0.50]))
    #: Manal-Buchanan shape factor A per muscle, in [0, 0.12].
    shape_A: np.ndarray = field(default_factory=lambda: frozen_array([0.1, 0.015, 0.004, 0.002, 0.01, 0.0058]))
    #: The 13 moment arms, by name.
    moment_arms: Mapping[str, MomentArm] = field(default_factory=lambda: MappingProxyType(dict(_DEFAULT_MOMENT_ARMS)))
    #: Passive force fp(eps) = b1 (exp(b2 eps) - 1), in units of Fmax.
    passive_b1: float = 0.03
    passive_b2: float = 7.0
    #: Strain bound eps_max: |eps| <= eps_max (dimensionless).
    strain_max: float = 0.5
    #: TE = 0.992 RB + 0.995 UB.
    band_fractions: tuple[float, float] = (0.992, 0.995)
    #: Upper bounds of beta, in BETA_MUSCLES order (EDC, LU, RI, UI).
    beta_max: np.ndarray = field(default_factory=lambda: frozen_array([0.5, 1.0, 1.0, 1.0]))
    #: Phalanx lengths P1, P2, P3 (P3 from DIP to tip), m.
    segment_length: np.ndarray = field(default_factory=lambda: frozen_array([47.0e-3, 28.8e-3, 21.0e-3]))
    #: Phalanx masses, kg.
    segment_mass: np.ndarray = field(default_factory=lambda: frozen_array([12e-3, 6e-3, 4e-3]))
    #: Centre of mass of each phalanx as a fraction of its length from the proximal joint.
    com_fraction: np.ndarray = field(default_factory=lambda: frozen_array([0.45, 0.45, 0.45]))
    #: Gravitational acceleration, m/s^2.
    gravity: float = 9.80665
    #: Twitch time-to-peak T of the EMG-to-neural-activation filter, s.
    twitch_time: float = 0.040
    #: Electromechanical delay d, s.
    emg_delay: float = 0.040

    def __post_init__(self) -> None:
        for name in PER_MUSCLE:
            _check_array(name, getattr(self, name), len(MUSCLES))
        for name in PER_SEGMENT:
            _check_array(name, getattr(self, name), len(SEGMENTS))
        _check_array("beta_max", self.beta_max, len(BETA_MUSCLES))
        if set(self.moment_arms) != set(MOMENT_ARMS):
            raise ValueError("moment_arms must name exactly the 13 moment arms of docs/model.md")
        if np.any(self.fmax <= 0):
            raise ValueError("fmax must be positive")
        if np.any(self.l0 <= 0):
            raise ValueError("l0 must be positive")
        if np.any((self.ia <= 0) | (self.ia > 1)):
            raise ValueError("ia must lie in (0, 1]")
        if np.any((self.shape_A < 0) | (self.shape_A > 0.12)):
            raise ValueError("shape_A must lie in [0, 0.12]")
        if not 0 < self.strain_max < 1:
            raise ValueError("strain_max must lie in (0, 1)")
        if np.any(self.segment_length <= 0) or np.any(self.segment_mass < 0):
            raise ValueError("segment lengths must be positive and masses non-negative")
        if self.twitch_time <= 0 or self.emg_delay < 0:
            raise ValueError("twitch_time must be positive and emg_delay non-negative")
        if not (self.passive_b1 > 0 and self.passive_b2 > 0):
            bad = "passive_b1" if not self.passive_b1 > 0 else "passive_b2"
            raise ValueError(f"{bad} must be positive: {CERTIFICATE_PASSIVE}")

    def _values(self) -> tuple:
        """Every field's value in a hashable form (arrays and mappings as tuples), for
        ``==`` and :func:`hash` (the dataclass's own ``==`` would compare arrays as truth
        values, which numpy refuses)."""
        def hashable(v):
            if isinstance(v, np.ndarray):
                return tuple(v.tolist())
            return tuple(sorted(v.items())) if isinstance(v, Mapping) else v
        return tuple(hashable(getattr(self, f.name)) for f in dataclasses.fields(self))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Parameters):
            return NotImplemented
        return self is other or self._values() == other._values()

    def __hash__(self) -> int:
        return hash(self._values())

    @cached_property
    def _derived_values(self) -> dict[Hashable, Any]:
        # Not a field: it holds what the Hill constants determine. A copy made by
        # replace (or with_overrides) that leaves them as they are shares it; any other
        # new instance starts empty.
        return {}

    def derived(self, compute: Callable[..., _T], *args: Hashable) -> _T:
        """``compute(self, *args)``, computed on first use and kept, read-only, with this
        parameter set: the values the muscles' Hill constants (:data:`HILL_CONSTANTS`)
        fix once (capacities, the critical points of f + fp, the LP's samples of φ, the
        quadratic floor), which every solve with these parameters asks for again.
        ``compute`` must depend on those constants only: :meth:`replace` hands the values
        on to a copy with the same constants (a sweep's samples that vary Fmax or the
        moment arms). The callers fix ``compute`` and ``args`` (a handful of keys), so
        what is kept does not grow with the solves."""
        store = self._derived_values
        key = (compute, args)
        if key not in store:
            value = compute(self, *args)
            for a in value if isinstance(value, tuple) else (value,):
                if isinstance(a, np.ndarray):
                    a.setflags(write=False)
            store[key] = value
        return store[key]

    def replace(self, **changes: Any) -> "Parameters":
        """:func:`dataclasses.replace` that keeps the values :meth:`derived` has computed
        where ``changes`` leave the Hill constants (:data:`HILL_CONSTANTS`) as they are."""
        new = dataclasses.replace(self, **changes)
        if all(np.array_equal(getattr(new, name), getattr(self, name)) for name in HILL_CONSTANTS):
            new.__dict__["_derived_values"] = self._derived_values
        return new

    @property
    def muscle_length(self) -> np.ndarray:
        """Optimal muscle-belly length l0 / ia per muscle, m: the length the strain ε is a
        strain of (docs/model.md §5), since ia is fibre length over muscle-belly length."""
        return self.l0 / self.ia

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Parameters":
        """A copy with entries replaced, as a problem file's ``[model]`` table gives them.

        ``overrides`` maps a quantity to a value: per-muscle quantities (``fmax``, ``l0``,
        ``ia``, ``shape_A``) and per-segment ones (``segment_length``, ``segment_mass``,
        ``com_fraction``) take a table by name, e.g. ``{"fmax": {"LU": 12.0}}``; scalars
        take a number; ``moment_arms`` takes a table by moment-arm name whose values are a
        number (a constant arm, m) or a table ``{h = …, d = …, law = …}``.
        Raises :class:`KeyError` naming the key for unknown names and :class:`ValueError`
        for bad values.
        """
        changes: dict[str, Any] = {}
        for key, value in overrides.items():
            if key in PER_MUSCLE or key in PER_SEGMENT:
                changes[key] = _named_values(f"model.{key}", value, getattr(self, key),
                                             MUSCLES if key in PER_MUSCLE else SEGMENTS)
            elif key in SCALARS:
                changes[key] = _number(f"model.{key}", value)
            elif key == "moment_arms":
                if not isinstance(value, Mapping):
                    raise ValueError("model.moment_arms: expected a table by moment-arm name")
                arms = dict(self.moment_arms)
                for name, spec in value.items():
                    if name not in MOMENT_ARMS:
                        raise KeyError(f"model.moment_arms.{name}: unknown moment arm; {one_of(name, MOMENT_ARMS)}")
                    arms[name] = _moment_arm(name, spec, arms[name])
                changes[key] = MappingProxyType(arms)
            else:
                raise KeyError(f"model.{key}: unknown parameter; {one_of(key, OVERRIDE_KEYS)}")
        try:
            return self.replace(**changes)
        except ValueError as exc:
            raise ValueError(f"model: {exc}") from None

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready view, SI units, with moment arms as {law, h, d}."""
        out: dict[str, Any] = {}
        for name in PER_MUSCLE:
            out[name] = dict(zip(MUSCLES, map(float, getattr(self, name)), strict=True))
        for name in PER_SEGMENT:
            out[name] = dict(zip(SEGMENTS, map(float, getattr(self, name)), strict=True))
        for name in SCALARS:
            out[name] = float(getattr(self, name))
        out["band_fractions"] = list(self.band_fractions)
        out["beta_max"] = dict(zip(BETA_MUSCLES, map(float, self.beta_max), strict=True))
        out["moment_arms"] = {n: {"law": a.law, "h": a.h, "d": a.d} for n, a in self.moment_arms.items()}
        return out


def passive_problem(params: Parameters) -> str | None:
    """What is absurd about the passive law of ``params`` as a whole, or None: the
    passive force at the strain bound, b1 (exp(b2 ε_max) − 1), above
    :data:`PASSIVE_AT_BOUND_MAX` × Fmax (each constant may lie in its range while their
    combination does not)."""
    at_bound = params.passive_b1 * math.expm1(min(params.passive_b2 * params.strain_max, 700.0))
    if at_bound <= PASSIVE_AT_BOUND_MAX:
        return None
    return (f"passive_b1 = {params.passive_b1:g}, passive_b2 = {params.passive_b2:g} and strain_max = "
            f"{params.strain_max:g} give a passive force b1 (exp(b2 strain_max) - 1) = {at_bound:.3g} x Fmax at the "
            f"strain bound, above {PASSIVE_AT_BOUND_MAX:g} x Fmax (published laws: about 1)")


def _check_array(name: str, value: np.ndarray, n: int) -> None:
    if np.shape(value) != (n,):
        raise ValueError(f"{name} must have {n} entries")
    if not np.all(np.isfinite(value)):
        raise ValueError(f"{name} must be finite")


def finite_number(value: Any) -> float:
    """``value`` as a float: TypeError unless it is a real number (a boolean is not),
    ValueError unless it is finite (an integer beyond the floats' range is not). The one
    test of a number that the parameters and the problem file share; each says in its
    own words what was given."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError("not a number")
    try:
        v = float(value)
    except OverflowError:  # an int beyond any float
        raise ValueError("beyond the floats' range") from None
    if not math.isfinite(v):
        raise ValueError("not finite")
    return v


def _number(key: str, value: Any) -> float:
    try:
        return finite_number(value)
    except TypeError:
        raise ValueError(f"{key}: expected a number, got {value!r}") from None
    except ValueError:
        shown = "one beyond the floats' range (\u00b11.8e308)" if isinstance(value, numbers.Integral) else repr(value)
        raise ValueError(f"{key}: expected a finite number, got {shown}") from None


def _named_values(key: str, value: Any, current: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """``current`` with the entries the table ``value`` gives by name replaced."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{key}: expected a table by name ({', '.join(names)})")
    arr = np.array(current, dtype=float)
    for name, v in value.items():
        if name not in names:
            raise KeyError(f"{key}.{name}: unknown name; {one_of(name, names)}")
        arr[names.index(name)] = _number(f"{key}.{name}", v)
    return frozen_array(arr)


def _moment_arm(name: str, spec: Any, current: MomentArm) -> MomentArm:
    """The moment arm ``name`` as a ``[model.moment_arms]`` entry gives it (a number: a
    constant arm; a table: its law's keys, :data:`ARM_KEYS`, the others as ``current``
    has them), checked over its joint's usual range of motion (:func:`law_problem`)."""
    key = f"model.moment_arms.{name}"
    if isinstance(spec, Mapping):
        law = spec.get("law", current.law if "d" not in spec else "bowstring")
        if not isinstance(law, str) or law not in ARM_KEYS:
            raise ValueError(f"{key}.law: expected 'bowstring' or 'constant', got {law!r}")
        unknown = [k for k in spec if k not in ARM_KEYS[law]]
        if unknown:
            raise KeyError(f"{key}.{unknown[0]}: unknown key for law {law!r}; {one_of(unknown[0], ARM_KEYS[law])}")
        h = _number(f"{key}.h", spec.get("h", current.h))
        d = _number(f"{key}.d", spec.get("d", current.d if law == "bowstring" else 0.0))
    else:
        law, h, d = "constant", _number(key, spec), 0.0
    if h <= 0 or h > MOMENT_ARM_LIMIT_M or abs(d) > MOMENT_ARM_LIMIT_M:
        slip = ""
        if h > MOMENT_ARM_LIMIT_M and h * 1e-3 <= MOMENT_ARM_LIMIT_M and abs(d) * 1e-3 <= MOMENT_ARM_LIMIT_M:
            slip = f" (given in mm? {h:g} mm = {h * 1e-3:g} m)"
        raise ValueError(f"{key}: moment-arm geometry must be positive and below {MOMENT_ARM_LIMIT_M:g} m "
                         f"(SI units), got h={h:g}, d={d:g}{slip}")
    arm = MomentArm(law, h, d, "problem file override")
    fault = law_problem(arm, JOINTS[MOMENT_ARM_JOINT[MOMENT_ARMS.index(name)]])
    if fault:
        raise ValueError(f"{key}: {fault}")
    return arm


def law_problem(arm: MomentArm, joint: str) -> str | None:
    """What is wrong with the moment arm ``arm`` of a tendon crossing ``joint``, or None:
    the arm its law gives must lie in :data:`MOMENT_ARM_MIN_M` … :data:`MOMENT_ARM_LIMIT_M`
    m over the joint's usual range of motion (:data:`USUAL_RANGE_DEG`), the range the
    law was fitted over (relaxfinger's moment arms are positive lengths: the sign of each
    tendon's action is in its equations)."""
    lo, hi = USUAL_RANGE_DEG[joint]
    least, most = arm.extremes(math.radians(lo), math.radians(hi))
    bad = least if least[1] < MOMENT_ARM_MIN_M else most if most[1] > MOMENT_ARM_LIMIT_M else None
    if bad is None:
        return None
    law = (f"the bowstring law r = h cos(\u03b8/2) + d sin(\u03b8/2) with h = {arm.h:g} m, d = {arm.d:g} m"
           if arm.law == "bowstring" else f"the constant law r = h = {arm.h:g} m")
    return (f"{law} gives {bad[1]:.3g} m at {joint} {math.degrees(bad[0]):.1f}\u00b0; a moment arm must lie in "
            f"{MOMENT_ARM_MIN_M:g}\u2026{MOMENT_ARM_LIMIT_M:g} m over the usual range {joint} {lo:g}\u2026{hi:g}\u00b0")


DEFAULT = Parameters()
