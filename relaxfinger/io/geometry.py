"""Where a problem's moment arms come from: the ``[model]`` keys that bring a geometry
of another model (docs/models.md).

* ``geometry = "myohand"``: MuJoCo's MyoHand at every posture (:mod:`relaxfinger.io.myohand`,
  the optional extra ``myo``), its six maximal forces too;
* ``[model.moment_arms] table = "arms.csv"``: a CSV file, a row per posture
  (:func:`relaxfinger.io.arms.read_arms_csv`);
* ``[model.moment_arms.opensim]``: OpenSim MuscleAnalysis ``_MomentArm_<coordinate>.sto``
  files, one per joint, and the muscles they name (:func:`relaxfinger.io.arms.read_opensim_arms`).

Without them the moment arms follow the parameters' law (docs/model.md §4). Every value
a geometry brings is checked the same way (:func:`arm_problem`): a moment arm is a
length of the sign relaxfinger's equations take (positive) and at most
:data:`MAX_ARM_M`. A posture whose arms are all 0 is refused (:func:`arms_problem`); a
joint no tendon can turn there is warned about (:func:`arms_warnings`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..model.params import JOINTS, MOMENT_ARM_JOINT, MOMENT_ARMS, frozen_array, one_of
from ..model.problem import LAW, Geometry, index_runs

__all__ = ["GEOMETRIES", "GEOMETRY_KEY", "TABLE_KEYS", "MAX_ARM_M", "GeometryError", "GeometrySpec", "GeometryData",
           "split_geometry", "read_geometry", "arm_problem", "arms_problem", "arms_warnings"]

#: The ``[model]`` key that names a geometry, and its values.
GEOMETRY_KEY = "geometry"
GEOMETRIES: tuple[str, ...] = ("law", "myohand")
#: The keys of ``[model.moment_arms]`` that bring a tabulated geometry instead of the law.
TABLE_KEYS: tuple[str, ...] = ("table", "opensim")
#: The largest moment arm a geometry may bring (m): a finger's tendons pass within a
#: few centimetres of its joints, so a larger value is a unit or column mistake.
MAX_ARM_M = 0.05
_OPENSIM_KEYS = ("DIP", "PIP", "MCP", "muscles")


class GeometryError(ValueError):
    """A geometry's input is unusable; ``str(err)`` is one line naming the file (or the
    posture) and the column. ``key`` is the problem file's key it belongs to."""

    def __init__(self, message: str, key: str = "model"):
        self.key = key
        super().__init__(message)


@dataclass(frozen=True)
class GeometrySpec:
    """What a problem file's ``[model]`` asks for: ``kind`` (``myohand``, ``table`` or
    ``opensim``); ``table`` the CSV path, ``files`` the .sto path per joint and
    ``muscles`` the model's muscle (with sign) per moment-arm name, paths relative to
    the problem file's folder ``base``."""

    kind: str
    base: Path
    table: str = ""
    files: Mapping[str, str] | None = None
    muscles: Mapping[str, str] | None = None


def split_geometry(src: str, model: Any) -> tuple[Any, GeometrySpec | None]:
    """``[model]`` without its geometry keys, and what they ask for (None: the law).
    Raises :class:`GeometryError` for a geometry key that is wrong, or two geometries."""
    if not isinstance(model, dict):
        return model, None
    rest = dict(model)
    base = Path(src).parent
    specs = []
    kind = rest.pop(GEOMETRY_KEY, "law")
    if not isinstance(kind, str) or kind not in GEOMETRIES:
        raise GeometryError(f"{one_of(str(kind), GEOMETRIES)}, got {kind!r}", f"model.{GEOMETRY_KEY}")
    if kind == "myohand":
        specs.append(GeometrySpec("myohand", base))
    arms = rest.get("moment_arms")
    if isinstance(arms, dict) and any(k in arms for k in TABLE_KEYS):
        arms = dict(arms)
        specs.extend(_table_specs(arms, base))
        law_keys = [k for k in arms if k not in TABLE_KEYS]
        if law_keys:
            raise GeometryError("the moment arms come from a table; a law for "
                                f"{', '.join(law_keys)} does not apply", f"model.moment_arms.{law_keys[0]}")
        del rest["moment_arms"]
    if len(specs) > 1:
        raise GeometryError(f"give one geometry, not {' and '.join(s.kind for s in specs)}", "model")
    if specs and isinstance(rest.get("moment_arms"), dict):
        name = next(iter(rest["moment_arms"]), "")
        raise GeometryError(f"the moment arms come from {specs[0].kind}; a law for {name} does not apply",
                            f"model.moment_arms.{name}")
    return rest, (specs[0] if specs else None)


def _table_specs(arms: dict[str, Any], base: Path) -> list[GeometrySpec]:
    out = []
    if "table" in arms:
        if not isinstance(arms["table"], str):
            raise GeometryError(f"expected the CSV file's path, got {arms['table']!r}", "model.moment_arms.table")
        out.append(GeometrySpec("table", base, table=arms["table"]))
    if "opensim" in arms:
        out.append(_opensim_spec(arms["opensim"], base))
    return out


def _opensim_spec(table: Any, base: Path) -> GeometrySpec:
    key = "model.moment_arms.opensim"
    if not isinstance(table, dict):
        raise GeometryError("expected a table: DIP, PIP, MCP (the _MomentArm_<coordinate>.sto files) and muscles",
                            key)
    for k in table:
        if k not in _OPENSIM_KEYS:
            raise GeometryError(f"unknown key; {one_of(k, _OPENSIM_KEYS)}", f"{key}.{k}")
    files = {}
    for joint in JOINTS:
        path = table.get(joint)
        if not isinstance(path, str):
            raise GeometryError(f"expected the path of the {joint} coordinate's _MomentArm_<coordinate>.sto file, "
                                f"got {path!r}", f"{key}.{joint}")
        files[joint] = path
    muscles = table.get("muscles")
    if not isinstance(muscles, dict):
        raise GeometryError("expected a table naming, for each of relaxfinger's 13 moment arms, the model's "
                            "muscle, with a leading '-' where the sign flips, e.g. \"FDP/DIP\" = \"FDPM\"",
                            f"{key}.muscles")
    for name, muscle in muscles.items():
        if name not in MOMENT_ARMS:
            raise GeometryError(f"unknown moment arm; {one_of(name, MOMENT_ARMS)}", f"{key}.muscles.{name}")
        if not isinstance(muscle, str) or not muscle.lstrip("+-"):
            raise GeometryError(f"expected a muscle name of the model, e.g. \"FDPM\" or \"-EDCM\", got {muscle!r}",
                                f"{key}.muscles.{name}")
    missing = [a for a in MOMENT_ARMS if a not in muscles]
    if missing:
        raise GeometryError(f"no muscle for {', '.join(missing)}; every moment arm needs one", f"{key}.muscles")
    return GeometrySpec("opensim", base, files=files, muscles=dict(muscles))


@dataclass(frozen=True)
class GeometryData:
    """What a geometry brings: the moment arms ``arms`` (n, 13) m (None: the law), its
    :class:`Geometry` record (with its warnings about the postures) and the maximal
    forces ``fmax`` (6,) N where it has its own (else None)."""

    arms: np.ndarray | None
    geometry: Geometry
    fmax: np.ndarray | None = None


def read_geometry(spec: GeometrySpec | None, theta: np.ndarray, times: np.ndarray | None) -> GeometryData:
    """What the geometry ``spec`` brings at the postures ``theta`` (n, 3) rad. ``times``
    are the postures' times (s) where they come from a motion, to match OpenSim's rows
    to. Raises :class:`GeometryError`."""
    if spec is None:
        return GeometryData(None, LAW)
    n = theta.shape[0]
    if spec.kind == "myohand":
        from .myohand import myohand_geometry

        arms, fmax, source, warnings = myohand_geometry(theta)
        _check_arms(arms, "MyoHand", f"model.{GEOMETRY_KEY}")
        geometry = Geometry("myohand", source, source, tuple(warnings) + arms_warnings(arms),
                            tuple(map(float, fmax)))
        return GeometryData(frozen_array(arms), geometry, frozen_array(fmax))
    from .arms import read_arms_csv, read_opensim_arms

    if spec.kind == "table":
        path = spec.base / spec.table
        arms = read_arms_csv(path, n)
        _check_arms(arms, path.name, "model.moment_arms.table")
        return GeometryData(frozen_array(arms), Geometry("table", str(path), warnings=arms_warnings(arms)))
    assert spec.files is not None and spec.muscles is not None
    files = {j: spec.base / f for j, f in spec.files.items()}
    arms = read_opensim_arms(files, spec.muscles, n, times)
    _check_arms(arms, ", ".join(files[j].name for j in JOINTS), "model.moment_arms.opensim")
    source = "OpenSim MuscleAnalysis " + ", ".join(str(files[j]) for j in JOINTS)
    return GeometryData(frozen_array(arms), Geometry("opensim", source, warnings=arms_warnings(arms)))


def _check_arms(arms: np.ndarray, where: str, key: str) -> None:
    fault = arms_problem(arms)
    if fault:
        raise GeometryError(f"{where}: {fault}", key)


def arm_problem(values, sign_hint: str = "") -> str | None:
    """What is wrong with one moment arm's values (n,) m, one per posture, or None: not a
    finite number, the wrong sign (relaxfinger's moment arms are positive lengths: the
    sign of each tendon's action is in its equations), or above :data:`MAX_ARM_M`. The
    message names the first posture at fault, for the caller to prefix with the file and
    the column; ``sign_hint`` says how to fix a wrong sign where there is a mapping."""
    v = np.asarray(values, dtype=float)
    for test, what in ((~np.isfinite(v), "is not a finite number"),
                       (v < 0, "is negative (the wrong sign: relaxfinger's moment arms are positive lengths"
                               + (f"; {sign_hint})" if sign_hint else ")")),
                       (v > MAX_ARM_M, f"is above {MAX_ARM_M} m (given in mm?)")):
        bad = np.flatnonzero(test)
        if bad.size:
            k = int(bad[0])
            more = f" (and {bad.size - 1} more postures)" if bad.size > 1 else ""
            return f"posture {k}: {v[k]:.6g} m {what}{more}"
    return None


#: The moment arms of the extensor mechanism (the others flex their joint).
_EXTENDING = ("TE/DIP", "ES/PIP", "RB/PIP", "UB/PIP", "EDC/MCP")


def arms_problem(arms) -> str | None:
    """What makes a geometry's moment arms (n, 13) m meaningless, or None: a posture at
    which every arm is 0 (no tendon crosses any joint: a missing row, or a column of
    the wrong file). The message names the first such posture."""
    rows = np.flatnonzero(np.all(np.asarray(arms, dtype=float) == 0, axis=1))
    if not rows.size:
        return None
    more = f" (and {rows.size - 1} more postures)" if rows.size > 1 else ""
    return f"posture {int(rows[0])}: all 13 moment arms are 0, no tendon crosses any joint{more}"


def arms_warnings(arms) -> tuple[str, ...]:
    """One line per joint whose moment arms (n, 13) m leave it unable to turn: at the
    postures named, every tendon crossing it has a zero arm (no moment at all), or every
    flexing or every extending one does; a load there that needs the missing moment is
    infeasible."""
    zero = np.asarray(arms, dtype=float) == 0
    out = []
    for j, joint in enumerate(JOINTS):
        at = [k for k in range(len(MOMENT_ARMS)) if MOMENT_ARM_JOINT[k] == j]
        ext = [k for k in at if MOMENT_ARMS[k] in _EXTENDING]
        flex = [k for k in at if k not in ext]
        none = zero[:, at].all(axis=1)
        for rows, what in ((none, f"every moment arm at {joint} is 0: no muscle makes a moment there"),
                           (zero[:, flex].all(axis=1) & ~none, f"no tendon flexes {joint} "
                            f"({', '.join(MOMENT_ARMS[k] for k in flex)} = 0)"),
                           (zero[:, ext].all(axis=1) & ~none, f"no tendon extends {joint} "
                            f"({', '.join(MOMENT_ARMS[k] for k in ext)} = 0)")):
            idx = np.flatnonzero(rows).tolist()
            if idx:
                where = (f"posture {idx[0]}" if len(idx) == 1
                         else f"{len(idx)} of {len(rows)} postures ({index_runs(idx)})")
                out.append(f"{where}: {what}; a load there that needs it cannot be balanced")
    return tuple(out)
