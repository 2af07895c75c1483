"""A problem's 13 moment arms read from data instead of the law (docs/models.md).

* :func:`read_arms_csv`: a CSV table, a row per posture and a column per moment arm (m);
* :func:`read_opensim_arms`: the ``<name>_MuscleAnalysis_MomentArm_<coordinate>.sto``
  files OpenSim's MuscleAnalysis writes (Delp et al. 2007; Seth et al. 2018), one per
  joint, with the model's muscle (and sign) for each moment arm, read by
  :func:`relaxfinger.io.storage.read_storage` (OpenSim's Storage format, .sto and .mot).

Every message is one line naming the file and the column (and the row where it is a
value); the readers raise :class:`relaxfinger.io.geometry.GeometryError`, which
``load_problem`` reports under the problem file's key.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..model.params import JOINTS, MOMENT_ARM_JOINT, MOMENT_ARMS
from .geometry import GeometryError, arm_problem
from .storage import Storage, StorageError, read_storage
from .storage import read_text as _read_text

__all__ = ["POSTURE_COLUMN", "TIME_TOLERANCE_S", "Storage", "StorageError", "read_storage", "read_arms_csv",
           "read_opensim_arms"]

#: The one column a moment-arm table may hold besides the 13 moment arms: the posture's
#: index, checked to run 0, 1, ..., n-1 (the rows are in the problem's posture order).
POSTURE_COLUMN = "posture"
#: How far a .sto file's time may lie from the motion's at the same row (s): OpenSim
#: prints times with 8 or more decimals, so a real mismatch is far larger.
TIME_TOLERANCE_S = 1e-6
_TABLE_KEY = "model.moment_arms.table"
_OPENSIM_KEY = "model.moment_arms.opensim"
_MAX_LISTED = 10


def _listed(names) -> str:
    names = list(names)
    more = f", ... ({len(names) - _MAX_LISTED} more)" if len(names) > _MAX_LISTED else ""
    return ", ".join(names[:_MAX_LISTED]) + more


# --------------------------------------------------------------------------- CSV table


def read_arms_csv(path: Path, n: int) -> np.ndarray:
    """The 13 moment arms (m) of ``n`` postures from a CSV table.

    The file is UTF-8 (an optional byte-order mark is dropped), comma-separated: a header
    row naming the columns, then one row per posture in the problem's posture order.
    The columns are the 13 moment arms by name (:data:`~relaxfinger.model.params.MOMENT_ARMS`,
    in any order, all of them) in m, and optionally :data:`POSTURE_COLUMN` (checked to run
    0 … n−1); any other column is an error naming it, so that a misspelt name is caught.
    Blank lines and lines starting with ``#`` are skipped.

    Parameters
    ----------
    path : Path
        The CSV file.
    n : int
        The problem's number of postures (the rows the table must have).

    Returns
    -------
    np.ndarray
        (n, 13) moment arms in m, in MOMENT_ARMS order.

    Raises
    ------
    GeometryError
        One line naming the file and the column (and the row where it is a value), under
        the key ``model.moment_arms.table``: the file missing or unreadable; a column
        missing, twice, or unknown; a row count other than ``n``; a value that is not a
        number; a moment arm that :func:`~relaxfinger.io.geometry.arm_problem` refuses.
    """
    name = Path(path).name
    try:
        header, rows = _csv_rows(name, _read_text(path))
        columns = _csv_columns(name, header)
        values = _csv_values(name, header, rows)
    except ValueError as exc:
        raise GeometryError(str(exc), _TABLE_KEY) from None
    if len(rows) != n:
        raise GeometryError(f"{name}: {len(rows)} rows, the problem has {n} postures", _TABLE_KEY)
    if POSTURE_COLUMN in columns:
        _check_posture_column(name, values[:, columns[POSTURE_COLUMN]], rows)
    out = np.empty((n, len(MOMENT_ARMS)))
    for k, arm in enumerate(MOMENT_ARMS):
        out[:, k] = values[:, columns[arm]]
        problem = arm_problem(out[:, k])
        if problem is not None:
            raise GeometryError(f"{name}: column {arm}: {problem}", _TABLE_KEY)
    return out


def _csv_rows(name: str, text: str) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """(the header's fields, [(line number, fields)] of the data rows) of a CSV text."""
    lines = [(i, ln) for i, ln in enumerate(text.splitlines(), 1)
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{name}: no header row; expected a row naming the 13 columns: {', '.join(MOMENT_ARMS)}")
    parsed = [(i, next(csv.reader([ln]))) for i, ln in lines]
    header = [h.strip() for h in parsed[0][1]]
    return header, parsed[1:]


def _csv_columns(name: str, header: list[str]) -> dict[str, int]:
    """Column index of each name in the header, after checking the names."""
    allowed = (*MOMENT_ARMS, POSTURE_COLUMN)
    columns: dict[str, int] = {}
    for j, h in enumerate(header):
        if not h:
            raise ValueError(f"{name}: column {j + 1} has no name; expected the 13 moment arms: "
                             f"{', '.join(MOMENT_ARMS)}")
        if h in columns:
            raise ValueError(f"{name}: column {h}: twice in the header")
        if h not in allowed:
            sep = " (columns are separated by commas)" if ("\t" in h or ";" in h) else ""
            raise ValueError(f"{name}: column {h}: unknown{sep}; expected the 13 moment arms "
                             f"{', '.join(MOMENT_ARMS)} (m) and optionally {POSTURE_COLUMN}")
        columns[h] = j
    missing = [a for a in MOMENT_ARMS if a not in columns]
    if missing:
        more = f" (and {', '.join(missing[1:])})" if len(missing) > 1 else ""
        raise ValueError(f"{name}: column {missing[0]}: missing{more}; the table needs all 13: "
                         f"{', '.join(MOMENT_ARMS)}")
    return columns


def _csv_values(name: str, header: list[str], rows: list[tuple[int, list[str]]]) -> np.ndarray:
    values = np.empty((len(rows), len(header)))
    for r, (line, fields) in enumerate(rows):
        if len(fields) != len(header):
            raise ValueError(f"{name}: row {r} (line {line}): {len(fields)} values, the header names "
                             f"{len(header)} columns")
        for j, field in enumerate(fields):
            try:
                values[r, j] = float(field)
            except ValueError:
                raise ValueError(f"{name}: column {header[j]}, row {r} (line {line}): {field.strip()!r} "
                                 "is not a number") from None
    return values


def _check_posture_column(name: str, column: np.ndarray, rows: list[tuple[int, list[str]]]) -> None:
    bad = np.flatnonzero(column != np.arange(column.size))
    if bad.size:
        r = int(bad[0])
        raise GeometryError(f"{name}: column {POSTURE_COLUMN}, row {r} (line {rows[r][0]}): {column[r]:g}, expected "
                            f"{r} (the rows are the problem's postures, in order, from 0)", _TABLE_KEY)


# --------------------------------------------------------------------------- OpenSim moment arms


def read_opensim_arms(files: Mapping[str, Path], muscles: Mapping[str, str], n: int,
                      times: np.ndarray | None) -> np.ndarray:
    """The 13 moment arms (m) of ``n`` postures from OpenSim MuscleAnalysis files.

    OpenSim's MuscleAnalysis writes ``<name>_MuscleAnalysis_MomentArm_<coordinate>.sto``,
    one file per coordinate, with a ``time`` column and a column per muscle (m). The
    moment arm "X/J" is joint J's file's column ``muscles["X/J"]``, times −1 where the
    name has a leading ``-``: OpenSim's moment arm is positive where the muscle turns
    the coordinate positive, relaxfinger's are positive lengths (the equations carry
    each tendon's sign), so with flexion-positive coordinates the flexors map as
    ``"NAME"`` and the extensor mechanism as ``"-NAME"``.

    Parameters
    ----------
    files : Mapping[str, Path]
        The file of each joint, "DIP", "PIP" and "MCP".
    muscles : Mapping[str, str]
        For each of the 13 moment-arm names, the model's muscle (a column of the
        files), with a leading ``-`` where the sign flips.
    n : int
        The problem's number of postures: each file has one row per posture, in order.
    times : np.ndarray or None
        The postures' times (s) where they come from a motion (.mot): each file's time
        column must match them to :data:`TIME_TOLERANCE_S`. Without them the files'
        time columns must match each other's.

    Returns
    -------
    np.ndarray
        (n, 13) moment arms in m, in MOMENT_ARMS order.

    Raises
    ------
    GeometryError
        One line naming the file and the column, under the key
        ``model.moment_arms.opensim``: a file missing or not a Storage file; a muscle
        that is not one of its columns; a row count other than ``n``; times that do not
        match; a moment arm that :func:`~relaxfinger.io.geometry.arm_problem` refuses.
    """
    tables = {}
    for joint in JOINTS:
        try:
            tables[joint] = read_storage(files[joint])
        except StorageError as exc:
            raise GeometryError(str(exc), _OPENSIM_KEY) from None
    reference, ref_name = (times, "the motion's") if times is not None else (None, "")
    for joint in JOINTS:
        table, fname = tables[joint], Path(files[joint]).name
        if table.data.shape[0] != n:
            raise GeometryError(f"{fname}: {table.data.shape[0]} rows, the problem has {n} postures", _OPENSIM_KEY)
        if reference is None:
            if "time" in table.labels:
                reference, ref_name = table.column("time"), f"{fname}'s"
            continue
        _check_times(fname, table, np.asarray(reference, dtype=float), ref_name)
    out = np.empty((n, len(MOMENT_ARMS)))
    for k, arm in enumerate(MOMENT_ARMS):
        joint = JOINTS[MOMENT_ARM_JOINT[k]]
        out[:, k] = _opensim_column(Path(files[joint]).name, tables[joint], arm, muscles[arm])
    return out


def _check_times(fname: str, table: Storage, reference: np.ndarray, ref_name: str) -> None:
    if "time" not in table.labels:
        raise GeometryError(f"{fname}: no column time to match {ref_name} times to (columns: "
                            f"{_listed(table.labels)})", _OPENSIM_KEY)
    t = table.column("time")
    bad = np.flatnonzero(~(np.abs(t - reference) <= TIME_TOLERANCE_S))
    if bad.size:
        r = int(bad[0])
        raise GeometryError(f"{fname}: column time, row {r}: {t[r]:.9g} s, but {ref_name} time there is "
                            f"{reference[r]:.9g} s (the MuscleAnalysis must be run over the problem's motion, "
                            "a row per posture)", _OPENSIM_KEY)


def _opensim_column(fname: str, table: Storage, arm: str, spec: str) -> np.ndarray:
    """The moment arm ``arm`` (n,) m: the column ``spec`` names, with its sign."""
    sign, muscle = (-1.0, spec[1:]) if spec.startswith("-") else (1.0, spec.removeprefix("+"))
    if muscle not in table.labels:
        raise GeometryError(f"{fname}: no column {muscle} for {arm} (columns: {_listed(table.labels)})", _OPENSIM_KEY)
    values = sign * table.column(muscle) + 0.0  # + 0.0: no negative zeros
    problem = arm_problem(values, "flip the sign in the mapping")
    if problem is not None:
        raise GeometryError(f"{fname}: column {muscle} ({spec} for {arm}): {problem}", _OPENSIM_KEY)
    return values
