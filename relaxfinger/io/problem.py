"""Problem files: parse, validate and evaluate a ``problems/*.toml`` file.

A problem is a list of postures (joint angles, rad) with the external moment at each
(N·m, flexing positive), the model parameters to use and optional solver settings. The
file format is described in ``problems/README.md`` and in the outside contract; this
module is its single reader. Everything a file may get wrong is a :class:`ProblemError`
whose message names the file, the key and what was expected::

    problems/x.toml: postures.angles[1]: expected 3 numbers [DIP, PIP, MCP], got 2

Units are converted here, at the edge: a :class:`Problem` holds SI values only. Every
``[model]`` number must lie in its physical range (``params.PHYSICAL_RANGES``,
docs/model.md §10), and a refused value names the likely unit slip::

    problems/x.toml: model.segment_length.P3: 22 m is outside 0.005…0.08 m (given in mm? 22 mm = 0.022 m)
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import re
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..methods import MAX_COUNT, MAX_ITERATIONS, MAX_SEED
from ..methods import METHODS as _METHODS
from ..model.params import (
    DEFAULT,
    JOINTS,
    MOMENT_ARMS,
    MUSCLES,
    OVERRIDE_KEYS,
    PER_MUSCLE,
    PHYSICAL_RANGES,
    SCALARS,
    SEGMENTS,
    Parameters,
    finite_number,
    one_of,
    passive_problem,
)
from ..model.problem import USUAL_RANGE_DEG, Geometry, Problem, external_moments, index_runs, posture_warnings
from .geometry import (
    GEOMETRY_KEY,
    TABLE_KEYS,
    GeometryError,
    arm_problem,
    arms_problem,
    arms_warnings,
    read_geometry,
    split_geometry,
)
from .storage import StorageError, read_storage

__all__ = [
    "ProblemError",
    "Problem",
    "load_problem",
    "problem_from_arrays",
    "METHODS",
    "LOAD_KINDS",
    "ANGLE_LIMITS_RAD",
    "USUAL_RANGE_DEG",
    "CLOSING_OPENING_DEFAULT_MAX_DEG",
    "CLOSING_OPENING_DEFAULT_N",
    "index_runs",
]

#: Solution methods of the contract (``[solver] method``): those of relaxfinger.methods.
METHODS: tuple[str, ...] = tuple(_METHODS)
#: Load kinds (``[load] kind``); ``gravity`` is the default.
LOAD_KINDS: tuple[str, ...] = ("moments", "gravity", "fingertip")
#: Angles outside this closed interval (rad) are errors (docs/model.md §1).
ANGLE_LIMITS_RAD: tuple[float, float] = (-math.pi / 2, math.pi)
#: Default peak flexion (deg) of the ``closing_opening`` trajectory, [DIP, PIP, MCP] (docs/model.md §9).
CLOSING_OPENING_DEFAULT_MAX_DEG: tuple[float, float, float] = (70.0, 100.0, 80.0)
#: Default number of positions of the ``closing_opening`` trajectory (docs/model.md §9).
CLOSING_OPENING_DEFAULT_N = 300
#: The most positions a generated trajectory may have (an hour sampled at 250 Hz is
#: 900 000; a longer motion comes from a .mot file).
MAX_POSITIONS = 1_000_000

_NAME_RE = re.compile(r"[a-z0-9_-]+")
_TOP_KEYS = ("name", "description", "postures", "load", "model", "solver")
_POSTURE_KEYS = ("units", "angles", "trajectory", "mot")
_MOT_KEYS = ("file", "columns")
_TRAJECTORY_KEYS = ("kind", "n", "max_flexion_deg")
_TRAJECTORY_KINDS = ("closing_opening",)
_LOAD_KEYS = ("kind", "units", "moments", "force")
_ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
_MOMENT_UNITS = {"N*m": 1.0, "N*mm": 1e-3, "N*cm": 1e-2}
_SOLVER_KEYS = ("method", "qp_solver", "tolerance", "max_iterations", "starts", "seed")
#: The keys of ``[model]``: the parameters' overrides and the geometry's name.
_MODEL_KEYS = OVERRIDE_KEYS + (GEOMETRY_KEY,)
#: The keys of ``[model.moment_arms]``: a law per moment arm, or a tabulated geometry.
_MOMENT_ARM_KEYS = MOMENT_ARMS + TABLE_KEYS
#: Per-muscle quantities that must be strictly positive when overridden in ``[model]``.
_POSITIVE_PER_MUSCLE = {"fmax": "a positive force in N", "l0": "a positive length in m"}


class ProblemError(Exception):
    """A problem file (or array input) is unusable. ``str(err)`` is one line naming the
    file, the key and what was expected; ``err.file`` and ``err.key`` hold the parts."""

    def __init__(self, file: str, key: str | None, message: str):
        self.file = str(file)
        self.key = key
        self.detail = message
        text = f"{self.file}: {key}: {message}" if key else f"{self.file}: {message}"
        super().__init__(text)

    def __reduce__(self):  # keep picklable (multiprocessing, dask)
        return (type(self), (self.file, self.key, self.detail))


# --------------------------------------------------------------------------- public API


def load_problem(path) -> Problem:
    """Read, validate and evaluate a problem file (``path``: a str or os.PathLike).
    Raises :class:`ProblemError`."""
    if not isinstance(path, (str, os.PathLike)):
        raise ProblemError(repr(path), None, f"expected the path of a problem file (a str or pathlib.Path), "
                           f"got {_type_name(path)}")
    src = str(path)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise ProblemError(src, None, "file not found") from None
    except IsADirectoryError:
        raise ProblemError(src, None, "is a directory, expected a problem file (TOML)") from None
    except OSError as exc:
        raise ProblemError(src, None, f"cannot read file: {exc.strerror or exc}") from None
    except (ValueError, TypeError) as exc:  # a path the system cannot take, e.g. with a NUL character
        raise ProblemError(repr(src), None, f"cannot read file: {exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProblemError(src, None, f"not valid TOML: not UTF-8 text (byte {exc.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(src, None, f"not valid TOML: {exc}") from None
    return _from_dict(data, src, hashlib.sha256(raw).hexdigest(), DEFAULT)


def problem_from_arrays(  # long: keyword options of the public constructor, one per problem-file part
    name: str,
    theta,
    mext=None,
    params: Parameters = DEFAULT,
    *,
    description: str = "",
    fingertip_force=None,
    solver: Mapping[str, Any] | None = None,
    source: str = "<arrays>",
    arms=None,
) -> Problem:
    """A :class:`Problem` built in code, validated like a file.

    ``theta``: one [DIP, PIP, MCP] posture (3,) or n postures (n, 3), rad.
    ``mext``: external moments in N·m, (3,) for all postures or (n, 3); when given the
    load kind is ``moments``. Without ``mext`` the load is ``gravity``, or ``fingertip``
    when ``fingertip_force`` ([fx, fy] N, (2,) or (n, 2)) is given.
    ``params`` is used as is (a :class:`~relaxfinger.model.params.Parameters`).
    ``source`` names the input in error messages and in ``Problem.path``.
    ``arms``: the moment arms (m) of a geometry given as data, (13,) for all postures or
    (n, 13) in :data:`~relaxfinger.model.params.MOMENT_ARMS` order, instead of the law.
    """
    _check_arguments(source, params, solver)
    t = _array_to_list(source, "postures.angles", theta, "one posture [DIP, PIP, MCP] (3,) or n postures (n, 3), rad")
    if t and not isinstance(t[0], list):
        t = [t]
    data: dict[str, Any] = {"name": name, "postures": {"units": "rad", "angles": t}}
    if not (isinstance(description, str) and description == ""):
        data["description"] = description
    if mext is not None and fingertip_force is not None:
        raise ProblemError(source, "load",
                           "give either mext (kind moments) or fingertip_force (kind fingertip), not both")
    if mext is not None:
        data["load"] = {"kind": "moments", "units": "N*m", "moments": _array_to_list(
            source, "load.moments", mext, "moments [DIP, PIP, MCP] (3,) or one row per posture (n, 3), N·m")}
    elif fingertip_force is not None:
        data["load"] = {"kind": "fingertip", "force": _array_to_list(
            source, "load.force", fingertip_force, "a force [fx, fy] (2,) or one row per posture (n, 2), N")}
    else:
        data["load"] = {"kind": "gravity"}
    if solver is not None:
        data["solver"] = dict(solver)
    digest = hashlib.sha256(repr(data).encode()).hexdigest()
    problem = _from_dict(data, source, digest, params)
    return problem if arms is None else _with_given_arms(problem, source, arms)


def _check_arguments(source: Any, params: Any, solver: Any) -> None:
    """The arguments of :func:`problem_from_arrays` that are not arrays, of the right types."""
    if not isinstance(source, str):
        raise ProblemError("<arrays>", "source", f"expected a string naming the input, got {_type_name(source)}")
    if not isinstance(params, Parameters):
        raise ProblemError(source, "params",
                           f"expected a relaxfinger.model.params.Parameters, got {type(params).__name__}")
    if solver is not None and not isinstance(solver, Mapping):
        raise ProblemError(source, "solver", f"expected a mapping of [solver] keys ({', '.join(_SOLVER_KEYS)}), "
                           f"got {_type_name(solver)}")


def _with_given_arms(problem: Problem, source: str, arms) -> Problem:
    table = np.array(_array_to_list(source, "arms", arms, f"{len(MOMENT_ARMS)} moment arms (m) for all postures "
                                    f"or one row per posture ({problem.n}, {len(MOMENT_ARMS)})"), dtype=float)
    if table.shape == (len(MOMENT_ARMS),):
        table = np.tile(table, (problem.n, 1))
    if table.shape != (problem.n, len(MOMENT_ARMS)):
        raise ProblemError(source, "arms", f"expected {len(MOMENT_ARMS)} moment arms (m) for all postures or "
                           f"one row per posture ({problem.n}, {len(MOMENT_ARMS)}), got shape {table.shape}")
    for k, name in enumerate(MOMENT_ARMS):
        fault = arm_problem(table[:, k])
        if fault:
            raise ProblemError(source, f"arms[{name}]", fault)
    fault = arms_problem(table)
    if fault:
        raise ProblemError(source, "arms", fault)
    geometry = Geometry("arrays", source, warnings=arms_warnings(table))
    return dataclasses.replace(problem, geometry=geometry).with_arms(table)


# --------------------------------------------------------------------------- validation


def _array_to_list(src: str, key: str, value, what: str) -> list:
    """``value`` (a number array of one or two axes) as nested lists of floats, for the
    file's validators to check; a ProblemError saying ``what`` was expected otherwise."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):  # ragged
        arr = np.asarray(None)
    if arr.dtype.kind not in "iuf" or arr.ndim not in (1, 2):
        got = (f"an array of shape {arr.shape}" if arr.dtype.kind in "iuf"
               else f"{_type_name(value)} (not all numbers)" if isinstance(value, (list, tuple))
               else _type_name(value))
        raise ProblemError(src, key, f"expected {what}, got {got}")
    return arr.astype(float).tolist()


def _type_name(value: Any) -> str:
    if value is None:
        return "None"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int) and value.bit_length() > 64:
        return "an integer beyond 64 bits"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    return f"a {type(value).__name__}"


def _check_keys(src: str, where: str, table: Mapping[str, Any], allowed: Sequence[str]) -> None:
    for key in table:
        if key not in allowed:
            full = f"{where}.{key}" if where else key
            raise ProblemError(src, full, f"unknown key; {one_of(key, allowed)}")


def _table(src: str, key: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ProblemError(src, key, f"expected a table ([{key}] or {key} = {{ ... }}), got {_type_name(value)}")
    return value


def _string(src: str, key: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ProblemError(src, key, f"expected a string, got {_type_name(value)}")
    return value


def _number(src: str, key: str, value: Any) -> float:
    try:
        return finite_number(value)
    except TypeError:
        raise ProblemError(src, key, f"expected a number, got {_type_name(value)}") from None
    except ValueError:
        raise ProblemError(src, key, f"expected a finite number, got {_type_name(value)}") from None


def _integer(src: str, key: str, value: Any, minimum: int, maximum: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProblemError(src, key, f"expected {what}, got {_type_name(value)}")
    if not minimum <= value <= maximum:
        raise ProblemError(src, key, f"expected {what}, got {_type_name(value)}")
    return value


def _vector(src: str, key: str, value: Any, length: int, what: str) -> list[float]:
    if not isinstance(value, list):
        raise ProblemError(src, key, f"expected {length} numbers {what}, got {_type_name(value)}")
    if len(value) != length:
        raise ProblemError(src, key, f"expected {length} numbers {what}, got {len(value)}")
    return [_number(src, f"{key}[{i}]", v) for i, v in enumerate(value)]


def _per_posture(src: str, key: str, value: Any, length: int, what: str, n: int) -> np.ndarray:
    """One vector for all postures, or a list of n vectors: returns (n, length)."""
    if isinstance(value, list) and value and all(isinstance(v, list) for v in value):
        if len(value) != n:
            raise ProblemError(
                src, key,
                f"expected one {what} for all postures or one per posture ({n}), got {len(value)}",
            )
        return np.array([_vector(src, f"{key}[{i}]", v, length, what) for i, v in enumerate(value)])
    if isinstance(value, list) and any(isinstance(v, list) for v in value):
        raise ProblemError(src, key, f"expected one {what} for all postures or a list of them, "
                           "got a mixture of numbers and lists")
    return np.tile(_vector(src, key, value, length, what), (n, 1))


def _from_dict(data: Mapping[str, Any], src: str, digest: str, base: Parameters) -> Problem:
    _check_keys(src, "", data, _TOP_KEYS)

    if "name" not in data:
        raise ProblemError(src, "name", "missing; expected a name matching [a-z0-9_-]+, e.g. name = \"table2\"")
    name = _string(src, "name", data["name"])
    if not _NAME_RE.fullmatch(name):
        raise ProblemError(src, "name", f"expected lower-case letters, digits, '_' or '-' ([a-z0-9_-]+), got {name!r}")
    description = _string(src, "description", data.get("description", ""))

    _check_model_keys(src, data.get("model"))
    try:
        model, spec = split_geometry(src, data.get("model"))
    except GeometryError as exc:
        raise ProblemError(src, exc.key, str(exc)) from None
    params = _params(src, model, base)
    solver = _solver(src, data.get("solver"))

    if "postures" not in data:
        raise ProblemError(src, "postures", "missing; expected a [postures] table with angles or trajectory")
    theta = _postures(src, _table(src, "postures", data["postures"]))
    theta.setflags(write=False)
    times = _motion_times(src, data["postures"])
    try:
        geometry = read_geometry(spec, theta, times)
    except GeometryError as exc:
        raise ProblemError(src, exc.key, str(exc)) from None
    if geometry.fmax is not None:  # the geometry's forces, under the file's own [model] values
        params = _params(src, model, base.replace(fmax=geometry.fmax))

    with np.errstate(over="ignore", invalid="ignore"):  # (a force near the largest float: refused below)
        load_kind, mext, force = _load(src, data.get("load"), theta, params)
    mext.setflags(write=False)
    if force is not None:
        force.setflags(write=False)
    if not np.all(np.isfinite(mext)):  # finite forces whose moments are not
        raise ProblemError(src, "load", "the moments of this force overflow (it is near the largest float)")

    return Problem(
        name=name,
        description=description,
        path=src,
        sha256=digest,
        times=times,
        theta=theta,
        mext=mext,
        load_kind=load_kind,
        fingertip_force=force,
        params=params,
        solver=solver,
        warnings=posture_warnings(theta, params, geometry.arms) + geometry.geometry.warnings,
        arms=geometry.arms,
        geometry=geometry.geometry,
    )


def _check_model_keys(src: str, model: Any) -> None:
    """The keys of ``[model]`` and ``[model.moment_arms]`` are those the file may give
    (the parameters' overrides, the geometry's keys); the names inside the per-muscle
    and per-segment tables are Parameters.with_overrides's to check."""
    if not isinstance(model, dict):
        return  # refused as not a table by _params
    _check_keys(src, "model", model, _MODEL_KEYS)
    if isinstance(model.get("moment_arms"), dict):
        _check_keys(src, "model.moment_arms", model["moment_arms"], _MOMENT_ARM_KEYS)


def _params(src: str, model: Any, base: Parameters) -> Parameters:
    if model is None:
        return base
    model = _table(src, "model", model)
    for key, spec in _POSITIVE_PER_MUSCLE.items():
        table = model.get(key)
        if isinstance(table, dict):
            for muscle, v in table.items():
                if muscle in MUSCLES and not isinstance(v, bool) and isinstance(v, (int, float)) and not v > 0:
                    raise ProblemError(src, f"model.{key}.{muscle}", f"expected {spec}, got {v!r}")
    _check_physical(src, model)
    try:
        params = base.with_overrides(model)
    except (KeyError, ValueError) as exc:
        msg = str(exc.args[0]) if exc.args else str(exc)
        key, sep, rest = msg.partition(": ")
        if sep and key.startswith("model"):
            first = rest.split(" ", 1)[0]
            if key == "model" and first in model:  # e.g. "model: ia must lie in (0, 1]"
                key = f"model.{first}"
            raise ProblemError(src, key, rest) from None
        raise ProblemError(src, "model", msg) from None
    passive = [k for k in ("passive_b2", "passive_b1", "strain_max") if k in model]
    fault = passive_problem(params) if passive else None
    if fault:
        raise ProblemError(src, f"model.{passive[0]}", fault)
    return params


def _check_physical(src: str, model: Mapping[str, Any]) -> None:
    """Every number of ``[model]`` inside its physical range (params.PHYSICAL_RANGES),
    so that a value in the wrong unit is refused, naming the likely unit. Other faults
    (unknown names, non-numbers) are left to Parameters.with_overrides."""
    for key, value in model.items():
        rng = PHYSICAL_RANGES.get(key)
        if rng is None:
            continue
        if key in SCALARS:
            items = [(f"model.{key}", value)]
        elif isinstance(value, dict):
            names = MUSCLES if key in PER_MUSCLE else SEGMENTS
            items = [(f"model.{key}.{n}", v) for n, v in value.items() if n in names]
        else:
            continue
        for full, v in items:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                continue
            problem = rng.problem(float(v))
            if problem is not None:
                raise ProblemError(src, full, problem)


def _solver(src: str, solver: Any) -> dict[str, Any]:
    if solver is None:
        return {}
    solver = _table(src, "solver", solver)
    _check_keys(src, "solver", solver, _SOLVER_KEYS)
    out: dict[str, Any] = {}
    if "method" in solver:
        m = _string(src, "solver.method", solver["method"])
        if m not in METHODS:
            raise ProblemError(src, "solver.method", f"{one_of(m, METHODS)}, got {m!r}")
        out["method"] = m
    if "qp_solver" in solver:
        s = _string(src, "solver.qp_solver", solver["qp_solver"])
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", s):
            raise ProblemError(src, "solver.qp_solver",
                               f"expected a solver name such as \"CLARABEL\" or \"OSQP\", got {s!r}")
        out["qp_solver"] = s
    if "tolerance" in solver:
        t = _number(src, "solver.tolerance", solver["tolerance"])
        if not t > 0:
            raise ProblemError(src, "solver.tolerance", f"expected a positive number, got {solver['tolerance']!r}")
        out["tolerance"] = t
    for key, most in (("max_iterations", MAX_ITERATIONS), ("starts", MAX_COUNT)):
        if key in solver:
            out[key] = _integer(src, f"solver.{key}", solver[key], 1, most, f"an integer 1\u2026{most}")
    if "seed" in solver:
        out["seed"] = _integer(src, "solver.seed", solver["seed"], 0, MAX_SEED, f"an integer 0\u2026{MAX_SEED}")
    return out


def read_mot(path, columns, shown: str | None = None) -> tuple[np.ndarray, bool]:
    """Joint angles from an OpenSim motion (.mot) or Storage file, read by
    :func:`relaxfinger.io.storage.read_storage` (OpenSim's rules for the header, the
    labels, the counts, the time and the unit). Returns (angles (n, 3) in the file's unit
    for the ``columns`` [DIP, PIP, MCP] named, in that order; whether the file is in
    degrees, as OpenSim reads the unit). Raises
    :class:`~relaxfinger.io.storage.StorageError` where the file is at fault and
    ``KeyError`` where a named column is missing, one line starting with ``shown``
    (default: the file's name)."""
    table = read_storage(path, shown)
    fname = Path(path).name if shown is None else shown
    missing = [c for c in columns if c not in table.labels]
    if missing:
        raise KeyError(f"{fname}: no column {', '.join(repr(c) for c in missing)} (columns: {', '.join(table.labels)})")
    if not table.data.shape[0]:
        raise StorageError(f"{fname}: no rows after the column line; expected one row per posture")
    data = np.column_stack([table.column(c) for c in columns])
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        r, j = (int(x) for x in bad[0])
        raise StorageError(f"{fname}: column {columns[j]}, row {r}: {data[r, j]} is not an angle")
    return data, table.in_degrees


def read_mot_time(path, shown: str | None = None) -> np.ndarray | None:
    """The ``time`` column (s) of an OpenSim motion file (finite and increasing, as
    :func:`~relaxfinger.io.storage.read_storage` checks), or None without one."""
    table = read_storage(path, shown)
    return np.array(table.column("time")) if "time" in table.labels else None


def _motion_times(src: str, postures: Mapping[str, Any]) -> np.ndarray | None:
    """The motion's time column when the postures come from a .mot file (read and
    checked by :func:`_postures_from_mot` already), else None."""
    if "mot" not in postures:
        return None
    fname = postures["mot"]["file"]
    try:
        times = read_mot_time(Path(src).parent / fname, fname)
    except StorageError as exc:
        raise ProblemError(src, "postures.mot.file", str(exc)) from None
    if times is not None:
        times.setflags(write=False)
    return times


def _postures_from_mot(src: str, mot: Any) -> np.ndarray:
    table = _table(src, "postures.mot", mot)
    _check_keys(src, "postures.mot", table, _MOT_KEYS)
    if "file" not in table:
        raise ProblemError(src, "postures.mot.file", "missing; the .mot file, relative to the problem file")
    fname = _string(src, "postures.mot.file", table["file"])
    columns = table.get("columns")
    if (not isinstance(columns, list) or len(columns) != 3 or not all(isinstance(c, str) for c in columns)):
        raise ProblemError(src, "postures.mot.columns", "expected the three column names [DIP, PIP, MCP], "
                           "e.g. [\"dip_flexion\", \"pip_flexion\", \"mcp_flexion\"]")
    try:
        angles, in_degrees = read_mot(Path(src).parent / fname, columns, fname)
    except KeyError as exc:
        raise ProblemError(src, "postures.mot.columns", str(exc.args[0])) from None
    except StorageError as exc:
        raise ProblemError(src, "postures.mot.file", str(exc)) from None
    units = "deg" if in_degrees else "rad"
    theta = angles * _ANGLE_UNITS[units]
    _check_limits(src, "postures.mot", theta, units, deg_hint="say inDegrees=yes in the file's header")
    return theta


def _postures(src: str, postures: dict[str, Any]) -> np.ndarray:
    _check_keys(src, "postures", postures, _POSTURE_KEYS)
    given = [k for k in ("angles", "trajectory", "mot") if k in postures]
    if len(given) > 1:
        raise ProblemError(src, "postures",
                           f"give only one of angles, trajectory or mot, not both {' and '.join(given)}")
    if not given:
        raise ProblemError(src, "postures",
                           "expected angles = [[DIP, PIP, MCP], ...], trajectory = { kind = \"closing_opening\" } "
                           "or mot = { file = \"motion.mot\", columns = [...] }")
    if "mot" in postures:
        if "units" in postures:
            raise ProblemError(src, "postures.units", "a .mot file says its unit in its header (inDegrees)")
        return _postures_from_mot(src, postures["mot"])
    has_angles, has_traj = "angles" in postures, "trajectory" in postures
    if "units" in postures:
        units = _string(src, "postures.units", postures["units"])
        if units not in _ANGLE_UNITS:
            raise ProblemError(src, "postures.units", f"{one_of(units, tuple(_ANGLE_UNITS))}, got {units!r}")
        if has_traj:
            raise ProblemError(src, "postures.units",
                               "applies to angles only; a trajectory's peak angles are given by max_flexion_deg")
    else:
        units = "rad"

    if has_angles:
        angles = postures["angles"]
        if not isinstance(angles, list):
            raise ProblemError(src, "postures.angles",
                               f"expected a list of [DIP, PIP, MCP] triples, got {_type_name(angles)}")
        if not angles:
            raise ProblemError(src, "postures.angles", "expected at least one posture, got an empty list")
        if not isinstance(angles[0], list):
            raise ProblemError(src, "postures.angles",
                               "expected a list of [DIP, PIP, MCP] triples, e.g. [[0.1, 0.2, 0.3]], got a flat list")
        scale = _ANGLE_UNITS[units]
        theta = np.array([_vector(src, f"postures.angles[{i}]", t, 3, "[DIP, PIP, MCP]")
                          for i, t in enumerate(angles)]) * scale
        _check_limits(src, "postures.angles", theta, units, deg_hint='set units = "deg" in [postures]')
        return theta

    traj = _table(src, "postures.trajectory", postures["trajectory"])
    _check_keys(src, "postures.trajectory", traj, _TRAJECTORY_KEYS)
    if "kind" not in traj:
        raise ProblemError(src, "postures.trajectory.kind", f"missing; expected one of {', '.join(_TRAJECTORY_KINDS)}")
    kind = _string(src, "postures.trajectory.kind", traj["kind"])
    if kind not in _TRAJECTORY_KINDS:
        raise ProblemError(src, "postures.trajectory.kind", f"{one_of(kind, _TRAJECTORY_KINDS)}, got {kind!r}")
    n = _integer(src, "postures.trajectory.n", traj.get("n", CLOSING_OPENING_DEFAULT_N), 2, MAX_POSITIONS,
                 f"an integer 2\u2026{MAX_POSITIONS}")
    peak_deg = np.array(_vector(src, "postures.trajectory.max_flexion_deg",
                                traj.get("max_flexion_deg", list(CLOSING_OPENING_DEFAULT_MAX_DEG)), 3,
                                "[DIP, PIP, MCP] in deg"))
    peak = np.deg2rad(peak_deg)
    _check_limits(src, "postures.trajectory.max_flexion_deg", peak[None, :], "deg", indexed=False)
    if np.all(np.abs(peak_deg) <= math.pi) and np.any(peak_deg != 0):
        as_deg = ", ".join(f"{math.degrees(v):.1f}" for v in peak_deg)
        raise ProblemError(src, "postures.trajectory.max_flexion_deg",
                           f"peak flexion [{', '.join(f'{v:g}' for v in peak_deg)}] deg is at most 3.14 deg, not a "
                           f"closing-opening motion (given in rad? that is [{as_deg}] deg)")
    k = np.arange(n)
    s = np.sin(np.pi * k / (n - 1)) ** 2
    s[0] = s[-1] = 0.0  # exact rest posture at both ends
    return s[:, None] * peak[None, :]


def _check_limits(src: str, key: str, theta: np.ndarray, units: str, indexed: bool = True,
                  deg_hint: str = "") -> None:
    """Angles (rad) inside ANGLE_LIMITS_RAD. ``deg_hint`` says how to declare degrees; it
    is shown when the angles, given in rad, would all be allowed read as degrees."""
    lo, hi = ANGLE_LIMITS_RAD
    bad = np.argwhere((theta < lo) | (theta > hi))
    if bad.size:
        i, j = (int(x) for x in bad[0])
        v = theta[i, j]
        full = f"{key}[{i}][{j}]" if indexed else f"{key}[{j}]"
        given = f"{math.degrees(v):.6g} deg" if units == "deg" else f"{v:.6g} rad ({math.degrees(v):.1f} deg)"
        msg = f"{JOINTS[j]} angle {given} outside the allowed range [-pi/2, pi] rad (-90 to 180 deg)"
        as_deg = np.deg2rad(theta)
        if units == "rad" and deg_hint and np.all((as_deg >= lo) & (as_deg <= hi)):
            msg += f" (given in degrees? {deg_hint})"
        raise ProblemError(src, full, msg)


def _load(src: str, load: Any, theta: np.ndarray, params: Parameters):
    n = theta.shape[0]
    load = {} if load is None else _table(src, "load", load)
    _check_keys(src, "load", load, _LOAD_KEYS)
    kind = _string(src, "load.kind", load.get("kind", "gravity"))
    if kind not in LOAD_KINDS:
        raise ProblemError(src, "load.kind", f"{one_of(kind, LOAD_KINDS)}, got {kind!r}")

    if kind == "moments":
        if "force" in load:
            raise ProblemError(src, "load.force", "only for kind = \"fingertip\"; kind \"moments\" takes moments")
        if "moments" not in load:
            raise ProblemError(src, "load.moments",
                               "missing; kind \"moments\" needs moments = [DIP, PIP, MCP] (or one triple per posture)")
        units = _string(src, "load.units", load.get("units", "N*m"))
        if units not in _MOMENT_UNITS:
            raise ProblemError(src, "load.units", f"{one_of(units, tuple(_MOMENT_UNITS))}, got {units!r}")
        mext = _per_posture(src, "load.moments", load["moments"], 3, "[DIP, PIP, MCP]", n) * _MOMENT_UNITS[units]
        return kind, mext, None

    for key in ("moments", "units"):
        if key in load:
            raise ProblemError(src, f"load.{key}", f"only for kind = \"moments\", not {kind!r}")
    if kind == "gravity":
        if "force" in load:
            raise ProblemError(src, "load.force", "only for kind = \"fingertip\", not 'gravity'")
        return kind, external_moments(theta, params), None

    if "force" not in load:
        raise ProblemError(src, "load.force",
                           "missing; kind \"fingertip\" needs force = [fx, fy] in N (or one pair per posture)")
    force = _per_posture(src, "load.force", load["force"], 2, "[fx, fy] in N", n)
    return kind, external_moments(theta, params, force), force
