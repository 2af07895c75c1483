"""Writers of the result document and the tidy CSV that take the answers chunk by
chunk (:func:`relaxfinger.solve.solve`'s ``on_chunk``), so a long trial reaches the
disk as it is solved and never sits whole in memory as text or as dicts.

The bytes are those of ``json.dumps(result.to_json(), indent=2)`` and of
:meth:`~relaxfinger.results.SolveResult.to_csv`. A file is written beside its
destination and moved there when complete: a run that stops half-way leaves no
half-written document under the name given (standard output, ``-``, is written as the
run goes)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from .results import CSV_HEADER

#: What stands for the posture list while the document around it is laid out.
_SLOT = "\x00postures"


class _Output:
    """A text destination: a file written under a temporary name and moved into place
    by :meth:`commit`, or standard output (``-``)."""

    def __init__(self, dest: str):
        self.dest = dest
        if dest == "-":
            self.fh, self.tmp = _stdout(), None
        else:
            path = Path(dest)
            self.tmp = path.with_name(f".{path.name}.relaxfinger-partial")
            self.fh = open(self.tmp, "w", encoding="utf-8")

    def write(self, text: str) -> None:
        self.fh.write(text)

    def commit(self) -> None:
        if self.tmp is None:
            self.fh.flush()
            if self.fh is not sys.stdout:
                self.fh.close()
            return
        self.fh.close()
        os.replace(self.tmp, self.dest)

    def discard(self) -> None:
        if self.tmp is not None:
            self.fh.close()
            self.tmp.unlink(missing_ok=True)
        elif self.fh is not sys.stdout:
            self.fh.close()


def _stdout():
    """Standard output as it is now, kept while the numerical libraries' own output is
    sent to standard error (the CLI moves file descriptor 1 during the solve)."""
    sys.stdout.flush()
    try:
        fd = os.dup(sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):  # no real file descriptor (captured in-process)
        return sys.stdout
    return os.fdopen(fd, "w", encoding="utf-8")


class JsonWriter:
    """The result document (docs/contract.md): ``head`` (the keys before ``postures``),
    then each chunk's posture records as they come, then the rest from the result at
    :meth:`finish`. Nothing is written before the first chunk (a run refused at once
    leaves standard output empty)."""

    def __init__(self, dest: str, head: dict):
        self.out = _Output(dest)
        text = _dumps({**head, "postures": _SLOT})
        self.pending = text[:text.index(json.dumps(_SLOT))] + "[\n"

    def write(self, columns) -> None:
        records = columns.json_records()
        if records:
            self.out.write(self.pending + ",\n".join(records))
            self.pending = ",\n"

    def finish(self, result) -> None:
        text = _dumps({"postures": _SLOT, **result.json_tail()})
        self.out.write("\n  ]" + text[text.index(json.dumps(_SLOT)) + len(json.dumps(_SLOT)):] + "\n")
        self.out.commit()

    def discard(self) -> None:
        self.out.discard()


class CsvWriter:
    """The tidy CSV: the header at once, each chunk's rows as they come."""

    def __init__(self, dest: str):
        self.out = _Output(dest)
        self.pending = CSV_HEADER

    def write(self, columns) -> None:
        self.out.write(self.pending + columns.csv_text())
        self.pending = ""

    def finish(self, result=None) -> None:
        self.out.commit()

    def discard(self) -> None:
        self.out.discard()


def _dumps(doc) -> str:
    return json.dumps(doc, indent=2, allow_nan=False)
