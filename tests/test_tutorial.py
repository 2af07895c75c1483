"""The course notebook: docs/tutorial.md (jupytext Markdown) runs in Jupyter, cell by cell in
one kernel, from the repository root; every "Expected output" block of its text is what the
cell before it prints; every figure cell shows a figure; each exercise has a solution that
checks its own numbers (an ``assert`` that fails the run); and the committed
docs/tutorial.ipynb is that notebook, executed (rebuilt by docs/build_tutorial.py).
Also the Python example of docs/sweep.md runs."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

# Numbers that could depend on the CPU, BLAS or thread count: CI runs these again as another machine.
pytestmark = pytest.mark.machine

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "docs" / "tutorial.md"
NOTEBOOK = ROOT / "docs" / "tutorial.ipynb"

# A block of expected output: the words, then a fenced text block.
_EXPECTED = re.compile(r"Expected output:\s*\n\s*```text\n(.*?)```", re.S)
# A line that shows a figure (not the helper's definition).
_SHOWS_FIGURE = re.compile(r"^\s*show_figure\(", re.M)


def _read_source():
    jupytext = pytest.importorskip("jupytext")
    return jupytext.read(SOURCE)


def expected_blocks(nb) -> list[tuple[int, list[str]]]:
    """(index of the code cell, expected lines) for every "Expected output" block of a
    markdown cell: the block belongs to the last code cell before that markdown cell."""
    out = []
    last_code = None
    for k, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            last_code = k
            continue
        for block in _EXPECTED.findall(cell.source):
            assert last_code is not None, "an Expected output block before any code cell"
            out.append((last_code, [line.rstrip() for line in block.strip("\n").splitlines()]))
    return out


def printed(cell) -> str:
    """What a code cell printed on stdout (its stream outputs joined)."""
    return "".join(o.get("text", "") for o in cell.get("outputs", [])
                   if o.get("output_type") == "stream" and o.get("name") == "stdout")


def missing_lines(expected: list[str], text: str) -> list[str]:
    """The lines of ``expected`` that do not appear, in order, as whole lines of ``text``
    (trailing spaces ignored; numbers as :func:`same_line` compares them); empty when
    every one does."""
    lines = [line.rstrip() for line in text.splitlines()]
    at, missing = 0, []
    for want in expected:
        found = next((i for i in range(at, len(lines)) if same_line(want, lines[i])), None)
        if found is None:
            missing.append(want)
        else:
            at = found + 1
    return missing


_DECIMAL = re.compile(r"\d+\.\d+(?:e[-+]?\d+)?|\d+e[-+]?\d+")


def same_line(want: str, got: str) -> bool:
    """Whether a printed line is the expected one: the same words and integers, and each
    decimal number within one unit of its last printed digit. Both are the same value
    rounded to the same digits, and on another machine the value may differ in its last
    bits (docs/contract.md#reproducibility), so a value on the edge of rounding may
    print one unit away."""
    if _DECIMAL.sub("#", want) != _DECIMAL.sub("#", got):
        return False
    for w, g in zip(_DECIMAL.findall(want), _DECIMAL.findall(got), strict=True):
        mantissa, _, exp = w.partition("e")
        unit = 10.0 ** ((int(exp) if exp else 0) - len(mantissa.partition(".")[2]))
        if len(w) != len(g) or abs(float(w) - float(g)) > unit * (1 + 1e-9):  # another format, or too far
            return False
    return True


def figure_cells(nb) -> list[int]:
    """The code cells that show a figure."""
    return [k for k, c in enumerate(nb.cells) if c.cell_type == "code" and _SHOWS_FIGURE.search(c.source)]


def images(cell) -> int:
    """How many PNG images a code cell's outputs hold."""
    return sum("image/png" in o.get("data", {}) for o in cell.get("outputs", []))


def solution_cells(nb) -> list[int]:
    """The code cells tagged ``solution``."""
    return [k for k, c in enumerate(nb.cells) if c.cell_type == "code" and "solution" in c.metadata.get("tags", [])]


# --------------------------------------------------------------------------- the checks themselves


def test_the_checks_catch_a_wrong_output_and_a_missing_figure():
    nbformat = pytest.importorskip("nbformat")
    v4 = nbformat.v4
    nb = v4.new_notebook(cells=[
        v4.new_code_cell("print(1)\nshow_figure(fig)",
                         outputs=[v4.new_output("stream", name="stdout", text="a 1\nb 2\n")]),
        v4.new_markdown_cell("Expected output:\n\n```text\na 1\nb 2\n```\n\nExpected output:\n\n```text\nb 3\n```"),
        v4.new_code_cell("def show_figure(fig):\n    pass"),
    ])
    blocks = expected_blocks(nb)
    assert blocks == [(0, ["a 1", "b 2"]), (0, ["b 3"])]
    assert missing_lines(blocks[0][1], printed(nb.cells[0])) == []
    assert missing_lines(blocks[1][1], printed(nb.cells[0])) == ["b 3"]
    assert missing_lines(["b 2", "a 1"], "a 1\nb 2\n") == ["a 1"]  # out of order
    assert missing_lines(["a"], "a 1\n") == ["a"]                  # whole lines only
    # Decimals within one unit of their last digit; words, integers and formats exactly.
    assert missing_lines(["gap 0.4054094, 40 runs"], "gap 0.4054093, 40 runs\n") == []
    assert missing_lines(["gap 0.4054094, 40 runs"], "gap 0.4054092, 40 runs\n") != []
    assert missing_lines(["gap 0.4054094, 40 runs"], "gap 0.4054094, 41 runs\n") != []
    assert missing_lines(["bound 2.794550e-06"], "bound 2.794551e-06\n") == []
    assert missing_lines(["bound 2.794550e-06"], "bound 2.794550e-05\n") != []
    assert missing_lines(["cost 0.27%"], "cost 0.270%\n") != []
    assert figure_cells(nb) == [0] and images(nb.cells[0]) == 0


def test_the_source_is_a_jupytext_notebook_with_exercises_and_solutions():
    nb = _read_source()
    assert nb.metadata["kernelspec"]["name"] == "python3"
    assert nb.metadata["jupytext"]["text_representation"]["format_name"] == "markdown"
    text = SOURCE.read_text(encoding="utf-8")
    assert text.count("### Exercise") >= 3 and text.count("### Solution") == text.count("### Exercise")
    solutions = solution_cells(nb)
    assert len(solutions) == text.count("### Solution")
    for k in solutions:
        # Each solution follows its "### Solution" heading and checks its numbers.
        assert nb.cells[k - 1].cell_type == "markdown" and nb.cells[k - 1].source.rstrip().endswith("### Solution")
        assert "assert " in nb.cells[k].source
    blocks = expected_blocks(nb)
    assert len(blocks) >= 15 and {k for k, _ in blocks} >= set(solutions)
    assert len(figure_cells(nb)) >= 4


# --------------------------------------------------------------------------- the notebook, executed


@pytest.fixture(scope="module")
def executed():
    """docs/tutorial.md executed in the kernel python3 from the repository root. A failing
    cell — an exercise's assert among them — raises here."""
    nb = _read_source()
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    client = nbclient.NotebookClient(nb, timeout=120, kernel_name="python3",
                                     resources={"metadata": {"path": str(ROOT)}})
    client.execute()
    return nb


@pytest.mark.slow
def test_every_expected_output_is_what_its_cell_prints(executed):
    wrong = []
    for k, expected in expected_blocks(executed):
        missing = missing_lines(expected, printed(executed.cells[k]))
        if missing:
            wrong.append(f"cell {k} ({executed.cells[k].source.splitlines()[0]!r}) does not print:\n    "
                         + "\n    ".join(missing) + "\n  it prints:\n    "
                         + "\n    ".join(printed(executed.cells[k]).splitlines()))
    assert not wrong, "\n".join(wrong)


@pytest.mark.slow
def test_every_figure_cell_shows_a_figure(executed):
    cells = figure_cells(executed)
    assert cells and all(images(executed.cells[k]) == 1 for k in cells), [images(executed.cells[k]) for k in cells]


@pytest.mark.slow
def test_the_solutions_ran_without_error(executed):
    # An assert that fails stops the execution in the fixture; here: each solution ran,
    # printed its numbers and raised nothing.
    for k in solution_cells(executed):
        cell = executed.cells[k]
        assert cell.execution_count is not None and printed(cell)
        assert not [o for o in cell.outputs if o.output_type == "error"]


# --------------------------------------------------------------------------- the committed notebook


def test_committed_notebook_is_the_source_executed():
    """docs/tutorial.ipynb holds docs/tutorial.md's cells in order, with their outputs
    (rebuild it with ``python docs/build_tutorial.py`` after changing the source)."""
    nbformat = pytest.importorskip("nbformat")
    source = _read_source()
    committed = nbformat.read(NOTEBOOK, as_version=4)
    assert [(c.cell_type, c.source) for c in committed.cells] == [(c.cell_type, c.source) for c in source.cells], (
        "docs/tutorial.ipynb is out of date: run python docs/build_tutorial.py")
    for k, expected in expected_blocks(committed):
        assert not missing_lines(expected, printed(committed.cells[k])), f"cell {k}'s committed output differs"
    assert all(images(committed.cells[k]) == 1 for k in figure_cells(committed))
    code = [c for c in committed.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code)
    assert [c.execution_count for c in code] == list(range(1, len(code) + 1))  # one run, in order


@pytest.mark.slow
def test_sweep_guide_code_runs(capsys):
    """The Python example of docs/sweep.md."""
    text = (ROOT / "docs" / "sweep.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        exec(compile(blocks[0], "docs/sweep.md", "exec"), {})
    finally:
        os.chdir(cwd)
    assert "['fmax.FDP', 'fmax.FDS', 'fmax.LU']" in capsys.readouterr().out
