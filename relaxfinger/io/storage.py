"""OpenSim's Storage format (.sto, .mot): relaxfinger's one reader of it.

Both kinds of OpenSim file a problem may name go through :func:`read_storage`: a motion
whose columns are the postures (``[postures] mot``, :mod:`relaxfinger.io.problem`) and the
MuscleAnalysis files of the moment arms (:mod:`relaxfinger.io.arms`). The rules are
OpenSim's (Delp et al. 2007; Seth et al. 2018), checked against its own readers on files
OpenSim 3.3 and 4.6 wrote (tests/data/opensim/); where OpenSim would read a file that
contradicts itself, relaxfinger refuses it instead. Every message is one line starting
with the file's name.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

__all__ = ["Storage", "StorageError", "read_storage", "read_text"]

_ROW_KEYS = ("nRows", "nr", "datarows")  # the spellings OpenSim's Storage reader accepts
_COLUMN_KEYS = ("nColumns", "nc", "datacolumns")
_IN_DEGREES = {"yes": True, "y": True, "no": False, "n": False}  # OpenSim reads the first letter


class StorageError(ValueError):
    """An OpenSim Storage file is unusable; ``str(err)`` is one line starting with the
    file's name."""


@dataclass(frozen=True)
class Storage:
    """An OpenSim Storage file (.sto, .mot) as read by :func:`read_storage`.

    ``name`` is the header's first line where it is not a ``key=value`` line (OpenSim
    writes the table's name there); ``header`` the header's ``key=value`` lines as
    written (e.g. ``version``, ``nRows``, ``nColumns``, ``inDegrees``,
    ``OpenSimVersion``); ``labels`` the column labels (``time`` first, as OpenSim writes
    them); ``data`` the (rows, columns) numbers, read-only; ``in_degrees`` whether the
    file's rotational values are in degrees, as OpenSim takes it.
    """

    name: str
    header: Mapping[str, str]
    labels: tuple[str, ...]
    data: np.ndarray
    in_degrees: bool

    def column(self, label: str) -> np.ndarray:
        """The values (rows,) of the column ``label``; KeyError where there is none."""
        try:
            return self.data[:, self.labels.index(label)]
        except ValueError:
            raise KeyError(label) from None


def read_text(path: Path, shown: str | None = None) -> str:
    """The file's text (UTF-8, an optional byte-order mark dropped); ValueError starting
    with ``shown`` (default: the file's name) saying why not."""
    shown = Path(path).name if shown is None else shown
    try:
        return Path(path).read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise ValueError(f"{shown}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ValueError(f"{shown}: not UTF-8 text") from None


def read_storage(path: Path, shown: str | None = None) -> Storage:
    """Read an OpenSim Storage file (.sto, .mot) the way OpenSim writes it.

    The header runs up to the line ``endheader``: the table's name on the first line,
    ``key=value`` lines and free text (e.g. "Units are S.I. units ..."). OpenSim 4 writes
    ``version=1`` (MuscleAnalysis, via ``Storage``; ``version=3`` with
    ``OpenSimVersion=`` from its table adapters), OpenSim 3 may write no version line.
    Blank lines may follow ``endheader``; then comes the line of column labels
    (tab-separated, so a label may hold spaces; whitespace-separated where the line holds
    no tab) and one line of whitespace-separated numbers per row (``nan`` allowed).

    The unit of angles follows OpenSim's own reader: a .mot file without a version
    (OpenSim's version 0, as SIMM wrote them) is in degrees; otherwise
    ``inDegrees=yes|no``, and in a version-0 file without it the line "Angles are in
    degrees."; without either, radians (OpenSim's default; its TimeSeriesTable-based tools
    too convert only where ``inDegrees=yes``). ``inDegrees`` is read by its first letter,
    as OpenSim does (``yes``, ``y``; ``no``, ``n``); any other value is refused, not read
    as radians.

    Parameters
    ----------
    path : Path
        The file.
    shown : str, optional
        The file as the user named it, to start the messages with (default: its name).

    Returns
    -------
    Storage
        The header, the labels and the numbers.

    Raises
    ------
    StorageError
        One line starting with the file: unreadable; not a Storage file (no
        ``endheader``); ``version``, ``nRows`` or ``nColumns`` not a whole number;
        ``inDegrees`` other than yes or no, or no in a .mot file without a version
        (which OpenSim reads as degrees whatever it says); no column line; a label empty
        or twice; a row of another length than the labels or with a value that is not a
        number; ``nRows`` or ``nColumns`` disagreeing with the data; a ``time`` column
        whose values are not finite and increasing from row to row.
    """
    fname = Path(path).name if shown is None else shown
    try:
        lines = read_text(path, fname).splitlines()
    except ValueError as exc:
        raise StorageError(str(exc)) from None
    end = next((i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader"), None)
    if end is None:
        raise StorageError(f"{fname}: no 'endheader' line (not an OpenSim Storage file: .sto/.mot)")
    name, header, text = _storage_header(lines[:end])
    in_degrees = _unit(fname, header, text, Path(path).suffix.lower() == ".mot")
    body = [(i, ln) for i, ln in enumerate(lines[end + 1:], end + 2) if ln.strip()]  # blank lines skipped, as OpenSim
    if not body:
        raise StorageError(f"{fname}: no column labels after 'endheader'")
    labels = _labels(body[0][1])
    _check_labels(fname, labels)
    data = _storage_rows(fname, labels, body[1:])
    _check_counts(fname, header, data.shape)
    _check_time(fname, labels, data, body[1:])
    data.setflags(write=False)
    return Storage(name, MappingProxyType(header), labels, data, in_degrees)


def _storage_header(lines: list[str]) -> tuple[str, dict[str, str], list[str]]:
    """(name, key=value pairs, free text lines) of the header lines before ``endheader``."""
    name = ""
    header: dict[str, str] = {}
    text = []
    for k, ln in enumerate(lines):
        s = ln.strip()
        if "=" in s:
            key, value = s.split("=", 1)
            header[key.strip()] = value.strip()
        elif k == 0:
            name = s
        elif s:
            text.append(s)
    return name, header, text


def _whole(fname: str, header: Mapping[str, str], key: str) -> int:
    try:
        return int(header[key])
    except ValueError:
        raise StorageError(f"{fname}: {key}={header[key]} in the header is not a whole number") from None


def _unit(fname: str, header: Mapping[str, str], text: list[str], mot: bool) -> bool:
    """Whether the file is in degrees, as OpenSim's Storage reader takes it."""
    version_0 = "version" not in header or header["version"] == "" or _whole(fname, header, "version") == 0
    key = next((k for k in header if k.lower() == "indegrees"), None)
    degrees = None
    if key is not None:
        degrees = _IN_DEGREES.get(header[key].lower())
        if degrees is None:
            raise StorageError(f"{fname}: {key}={header[key]} in the header: expected {key}=yes (degrees) "
                               f"or {key}=no (radians)")
    if version_0 and mot:  # OpenSim: version-0 motion files (SIMM's) are in degrees, whatever they say
        if degrees is False:
            raise StorageError(f"{fname}: {key}=no in the header, but OpenSim reads a .mot file without a version "
                               "line in degrees; add version=1 for inDegrees=no to count, or say inDegrees=yes")
        return True
    if degrees is not None:
        return degrees
    # OpenSim's version-0 files say it in their description; versioned ones default to radians.
    return version_0 and "Angles are in degrees." in text


def _labels(line: str) -> tuple[str, ...]:
    """The column labels: tab-separated (a label may hold spaces), else whitespace-separated."""
    if "\t" in line:
        return tuple(s.strip() for s in line.rstrip("\t\r ").split("\t"))
    return tuple(line.split())


def _check_labels(fname: str, labels: tuple[str, ...]) -> None:
    for j, label in enumerate(labels):
        if not label:
            raise StorageError(f"{fname}: column {j + 1} of the column line has no label")
        if label in labels[:j]:
            raise StorageError(f"{fname}: column {label}: twice in the column line (columns {labels.index(label) + 1} "
                               f"and {j + 1}); each label must name one column")


def _storage_rows(fname: str, labels: tuple[str, ...], rows: list[tuple[int, str]]) -> np.ndarray:
    data = np.empty((len(rows), len(labels)))
    for r, (line, text) in enumerate(rows):
        fields = text.split()
        if len(fields) != len(labels):
            raise StorageError(f"{fname}: row {r} (line {line}): {len(fields)} values, the column line names "
                               f"{len(labels)} columns")
        for j, field in enumerate(fields):
            try:
                data[r, j] = float(field)
            except ValueError:
                raise StorageError(f"{fname}: column {labels[j]}, row {r} (line {line}): {field!r} is not a number"
                                   ) from None
    return data


def _check_counts(fname: str, header: Mapping[str, str], shape: tuple[int, ...]) -> None:
    for keys, found, what in ((_ROW_KEYS, shape[0], "data rows"), (_COLUMN_KEYS, shape[1], "columns")):
        for key in keys:
            if key in header and (said := _whole(fname, header, key)) != found:
                raise StorageError(f"{fname}: {key}={said} in the header, but the file has {found} {what}")


def _check_time(fname: str, labels: tuple[str, ...], data: np.ndarray, rows: list[tuple[int, str]]) -> None:
    """The ``time`` column finite and strictly increasing, as OpenSim's tables require."""
    if "time" not in labels:
        return
    t = data[:, labels.index("time")]
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        r = int(bad[0])
        raise StorageError(f"{fname}: column time, row {r} (line {rows[r][0]}): {t[r]} is not a time")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        r = int(back[0]) + 1
        raise StorageError(f"{fname}: column time, row {r} (line {rows[r][0]}): {t[r]:.9g} s is not after the row "
                           f"before ({t[r - 1]:.9g} s); the times must increase from row to row")
