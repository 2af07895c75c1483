"""Execute the course notebook's source, docs/tutorial.md (jupytext Markdown), and write the
executed notebook docs/tutorial.ipynb (outputs and figures embedded, so that it opens
without running).

    python docs/build_tutorial.py            # run docs/tutorial.md, write docs/tutorial.ipynb
    python docs/build_tutorial.py --check    # exit 1 if docs/tutorial.ipynb is not current

Needs the ``course`` extra (``pip install -e '.[course]'``: jupytext, nbformat, nbclient,
ipykernel). The notebook runs in the kernel ``python3`` with the repository root as its
working directory, as tests/test_tutorial.py runs it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "docs" / "tutorial.md"
NOTEBOOK = ROOT / "docs" / "tutorial.ipynb"


def executed(source: Path = SOURCE, timeout: int = 120):
    """The notebook of ``source`` (jupytext Markdown), executed in the kernel python3 from
    the repository root; raises nbclient's CellExecutionError where a cell fails (an
    exercise's ``assert`` included)."""
    import jupytext
    import nbclient

    nb = jupytext.read(source)
    # No timestamps in the cells' metadata: the written notebook changes only where the
    # source or its outputs do.
    client = nbclient.NotebookClient(nb, timeout=timeout, kernel_name="python3", record_timing=False,
                                     resources={"metadata": {"path": str(ROOT)}})
    client.execute()
    return reproducible(nb)


def reproducible(nb):
    """``nb`` with what varies from run to run taken out: cell ids by position (jupytext
    draws them at random), and each cell's consecutive stream outputs of one name joined
    (how the kernel splits a cell's printing depends on timing). Returns ``nb``."""
    for k, cell in enumerate(nb.cells):
        cell["id"] = f"cell-{k}"
        if cell.cell_type != "code":
            continue
        joined: list = []
        for out in cell.outputs:
            last = joined[-1] if joined else None
            if (out.output_type == "stream" and last is not None and last.output_type == "stream"
                    and last.name == out.name):
                last.text += out.text
            else:
                joined.append(out)
        cell.outputs = joined
    return nb


def same_cells(a, b) -> bool:
    """Whether two notebooks hold the same cells (kinds and sources) in the same order."""
    return [(c.cell_type, c.source) for c in a.cells] == [(c.cell_type, c.source) for c in b.cells]


def main(argv: list[str] | None = None) -> int:
    """Build (or with ``--check`` compare) docs/tutorial.ipynb; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="only check that docs/tutorial.ipynb holds docs/tutorial.md's cells")
    args = parser.parse_args(argv)
    import jupytext
    import nbformat

    if args.check:
        current = NOTEBOOK.exists() and same_cells(jupytext.read(SOURCE), nbformat.read(NOTEBOOK, as_version=4))
        print(f"{NOTEBOOK.relative_to(ROOT)} is {'current' if current else 'out of date'}")
        return 0 if current else 1
    t0 = time.perf_counter()
    nb = executed()
    nbformat.write(nb, NOTEBOOK)
    print(f"wrote {NOTEBOOK.relative_to(ROOT)} ({time.perf_counter() - t0:.1f} s to execute and write)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
