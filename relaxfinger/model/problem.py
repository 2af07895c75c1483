"""A problem: the postures (joint angles), the external moment at each, the model
parameters and the solver settings, in SI units (relaxfinger.io.problem reads and
validates problem files into it).

A problem also says what is unusual about its postures (:func:`posture_warnings`):
angles outside the usual range of motion, and bowstring moment arms past their peak
(docs/model.md §1, §4).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import __version__
from .geometry import bowstring_peak, fingertip_moments, gravity_moments, past_bowstring_peak, posture_arms
from .params import JOINTS, MOMENT_ARM_JOINT, MOMENT_ARMS, USUAL_RANGE_DEG, Parameters

__all__ = ["Problem", "Geometry", "LAW", "USUAL_RANGE_DEG", "external_moments", "posture_warnings", "index_runs"]


@dataclass(frozen=True)
class Geometry:
    """Where a problem's moment arms come from. ``kind`` is ``law`` (the parameters'
    moment-arm law, docs/model.md §4), ``myohand`` (MuJoCo's MyoHand at each posture),
    ``table`` (a CSV file) or ``opensim`` (OpenSim MuscleAnalysis files); ``source``
    names the files or the packages and their versions; ``fmax_from`` names where the
    maximal forces come from when the geometry brings them (MyoHand), else "";
    ``warnings`` what the geometry says of the postures (one line each; part of the
    problem's warnings); ``fmax`` the maximal forces (N, MUSCLES order) the geometry
    brings, before the problem's own ``[model]`` values (empty where it brings none)."""

    kind: str = "law"
    source: str = ""
    fmax_from: str = ""
    warnings: tuple[str, ...] = ()
    fmax: tuple[float, ...] = ()

    def to_json(self) -> dict[str, str]:
        """The ``geometry`` entry of ``validate --json`` and of a result document."""
        return {"kind": self.kind, "source": self.source, "fmax_from": self.fmax_from}

    def describe(self) -> str:
        """One line for people: where the moment arms (and forces) come from."""
        if self.kind == "law":
            return "moment arms from the parameters' law (docs/model.md §4)"
        if self.fmax_from == self.source:
            return f"moment arms and maximal forces from {self.source}"
        text = f"moment arms from {self.source}"
        return text + (f"; maximal forces from {self.fmax_from}" if self.fmax_from else "")


#: The default geometry: the moment-arm law of the parameters.
LAW = Geometry()


@dataclass(frozen=True, eq=False)
class Problem:
    """A validated problem, SI units throughout. Arrays are read-only.

    ``theta`` (n, 3) rad and ``mext`` (n, 3) N·m are in [DIP, PIP, MCP] order; ``mext``
    is the total external moment (for ``fingertip`` loads: gravity + fingertip force).
    ``fingertip_force`` is (n, 2) N in the distal-phalanx frame, or None. ``solver``
    holds only the keys the file gave (the CLI's options override them). ``warnings``
    are human-readable strings (angles outside the usual range of motion; bowstring
    moment arms past their peak, docs/model.md §4).

    ``arms`` (n, 13) m holds the moment arms of a geometry given as data (MyoHand's, a
    table's, OpenSim's; docs/models.md), None for the law of the parameters;
    ``geometry`` says where they come from (a :class:`Geometry`). ``moment_arms_m``
    (n, 13) m are the arms the postures are solved with, whichever the geometry: computed
    when the problem is made, and again by every change of it (:meth:`rows`,
    :meth:`with_params`, :meth:`with_arms`, ``dataclasses.replace``).
    """

    name: str
    description: str
    path: str
    sha256: str
    theta: np.ndarray
    mext: np.ndarray
    load_kind: str
    fingertip_force: np.ndarray | None
    params: Parameters
    solver: dict[str, Any] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    #: (n,) s: the ``time`` column of a ``.mot`` input, or None (postures are then
    #: numbered 0 … n−1).
    times: np.ndarray | None = None
    arms: np.ndarray | None = None
    geometry: Geometry = LAW
    #: (n, 13) m, MOMENT_ARMS order: the tabulated ``arms``, else the law of ``params``.
    #: Not an argument: it follows from theta, params and arms, so no change can leave
    #: it stale.
    moment_arms_m: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        arms = posture_arms(self.theta, self.params, self.arms)
        if arms is not self.arms:  # the law's, new here
            arms.setflags(write=False)
        object.__setattr__(self, "moment_arms_m", arms)

    @property
    def n(self) -> int:
        """Number of postures."""
        return int(self.theta.shape[0])

    def rows(self, start: int, stop: int) -> Problem:
        """The postures ``start`` … ``stop − 1`` as a problem of their own (the same
        input, parameters and geometry)."""
        sl = slice(start, stop)

        def part(a):
            return None if a is None else a[sl]

        return dataclasses.replace(self, theta=self.theta[sl], mext=self.mext[sl],
                                   fingertip_force=part(self.fingertip_force), times=part(self.times),
                                   arms=part(self.arms))

    def with_arms(self, arms: np.ndarray) -> Problem:
        """The same problem with the tabulated moment arms ``arms`` (n, 13) m (the warnings
        are those of the postures with these arms)."""
        arms = np.array(arms, dtype=float)
        arms.setflags(write=False)
        return dataclasses.replace(self, arms=arms,
                                   warnings=posture_warnings(self.theta, self.params, arms) + self.geometry.warnings)

    def with_params(self, params: Parameters) -> Problem:
        """The same postures and load with the parameters ``params``: a ``moments`` load
        stays as given; ``gravity`` and ``fingertip`` loads are recomputed with the new
        segment lengths and masses, and the warnings with the new moment arms. The input
        (``path``, ``sha256``) is the same."""
        mext = self.mext
        if self.load_kind != "moments":
            mext = external_moments(self.theta, params, self.fingertip_force)
            mext.setflags(write=False)
        return dataclasses.replace(self, mext=mext, params=params,
                                   warnings=posture_warnings(self.theta, params, self.arms) + self.geometry.warnings)

    def posture_json(self, k: int) -> dict[str, Any]:
        """The ``index``, ``angles_rad``, ``mext_Nm`` and ``moment_arms_m`` of posture k
        (the keys a result posture shares with ``validate``)."""
        arms = self.moment_arms_m[k]
        return {
            "index": int(k),
            "angles_rad": {j: float(v) for j, v in zip(JOINTS, self.theta[k], strict=True)},
            "mext_Nm": {j: float(v) for j, v in zip(JOINTS, self.mext[k], strict=True)},
            "moment_arms_m": {a: float(v) for a, v in zip(MOMENT_ARMS, arms, strict=True)},
        }

    def to_validate_json(self) -> dict[str, Any]:
        """The document ``relaxfinger validate --json`` writes (docs/contract.md)."""
        postures = []
        for k in range(self.n):
            p = self.posture_json(k)
            if self.fingertip_force is not None:
                fx, fy = self.fingertip_force[k]
                p["fingertip_force_N"] = {"fx": float(fx), "fy": float(fy)}
            postures.append(p)
        return {
            "problem": self.name,
            "description": self.description,
            "relaxfinger_version": __version__,
            "path": self.path,
            "sha256": self.sha256,
            "n": self.n,
            "load_kind": self.load_kind,
            "geometry": self.geometry.to_json(),
            "solver": dict(self.solver),
            "postures": postures,
            "warnings": list(self.warnings),
        }


def external_moments(theta: np.ndarray, params: Parameters, fingertip_force: np.ndarray | None = None) -> np.ndarray:
    """(n, 3) N·m: the gravity moments at the postures ``theta`` (n, 3) rad, plus those of
    the fingertip force (n, 2) N in the distal-phalanx frame where given."""
    mext = np.array(gravity_moments(theta, params), dtype=float)
    if fingertip_force is not None:
        mext = mext + fingertip_moments(theta, fingertip_force, params)
    return mext


def posture_warnings(theta: np.ndarray, params: Parameters, arms: np.ndarray | None = None) -> tuple[str, ...]:
    """What is unusual about the postures ``theta`` (n, 3) rad, one line each: angles
    outside the usual range of motion and, where the moment arms follow the law (no
    tabulated ``arms``), bowstring moment arms past their peak."""
    bowstring = _bowstring_warnings(theta, params) if arms is None else []
    return tuple(_range_warnings(theta) + bowstring)


def index_runs(indices: Sequence[int], most: int | None = None) -> str:
    """'0–3, 7, 9–12' for [0, 1, 2, 3, 7, 9, 10, 11, 12]; with ``most``, the first
    ``most`` runs and how many more."""
    parts = []
    start = prev = indices[0]
    for i in list(indices[1:]) + [None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        parts.append(f"{start}" if start == prev else f"{start}\u2013{prev}")
        if i is not None:
            start = prev = i
    if most is not None and len(parts) > most:
        return ", ".join(parts[:most]) + f", … ({len(parts) - most} more runs)"
    return ", ".join(parts)


def _fmt_deg(v: float) -> str:
    return f"{v:g}".replace("-", "\u2212") + "\u00b0"


def _deg1(v: float) -> str:
    return f"{v:.1f}".replace("-", "\u2212") + "\u00b0"


def _range_warnings(theta: np.ndarray) -> list[str]:
    out = []
    deg = np.degrees(theta)
    for j, joint in enumerate(JOINTS):
        lo, hi = USUAL_RANGE_DEG[joint]
        col = deg[:, j]
        idx = [int(i) for i in np.flatnonzero((col < lo - 1e-9) | (col > hi + 1e-9))]
        if not idx:
            continue
        rng = f"outside the usual range {_fmt_deg(lo)}\u2026{_fmt_deg(hi)}"
        if len(idx) == 1:
            out.append(f"posture {idx[0]}: {joint} {_deg1(col[idx[0]])} {rng}")
        elif len(idx) <= 4:
            vals = ", ".join(_deg1(col[i]) for i in idx)
            out.append(f"postures {', '.join(map(str, idx))}: {joint} {vals} {rng}")
        else:
            vals = col[idx]
            span = (f"at {_deg1(vals.min())}" if _deg1(vals.min()) == _deg1(vals.max())
                    else f"from {_deg1(vals.min())} to {_deg1(vals.max())}")
            out.append(f"{len(idx)} of {len(col)} postures ({index_runs(idx)}): {joint} {span} {rng}")
    return out


def _bowstring_warnings(theta: np.ndarray, params: Parameters) -> list[str]:
    """One warning per posture whose bowstring moment arms are past their peak
    θ* = 2 atan(d/h), naming them (geometry.bowstring_peak); postures with the same
    arms past the peak share a line, summarised as the range warnings are when many."""
    past = past_bowstring_peak(theta, params)
    rows = np.flatnonzero(past.any(axis=1))
    patterns, first, inverse = np.unique(past[rows], axis=0, return_index=True, return_inverse=True)
    groups: dict[tuple[int, ...], list[int]] = {}
    for g in np.argsort(first):  # in the order the postures first show them
        groups[tuple(np.flatnonzero(patterns[g]).tolist())] = rows[inverse.ravel() == g].tolist()
    out = []
    for arms, idx in groups.items():
        # Only an arm with a peak can be past it.
        peaks = [bowstring_peak(params.moment_arms[MOMENT_ARMS[a]]) or 0.0 for a in arms]
        names = ", ".join(f"{MOMENT_ARMS[a]} ({JOINTS[MOMENT_ARM_JOINT[a]]} > {_deg1(math.degrees(peak))})"
                          for a, peak in zip(arms, peaks, strict=True))
        what = (f"{names}: past the peak \u03b8 = 2 atan(d/h) of the bowstring law "
                "r = h cos(\u03b8/2) + d sin(\u03b8/2), where the law is an extrapolation")
        if len(idx) == 1:
            out.append(f"posture {idx[0]}: {what}")
        elif len(idx) <= 4:
            out.append(f"postures {', '.join(map(str, idx))}: {what}")
        else:
            out.append(f"{len(idx)} of {theta.shape[0]} postures ({index_runs(idx)}): {what}")
    return out
