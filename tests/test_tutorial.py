"""Every code block of docs/tutorial.md runs, in order, in one namespace."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_tutorial_code_blocks_run(capsys):
    text = (ROOT / "docs" / "tutorial.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 6
    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        namespace: dict = {}
        for i, block in enumerate(blocks):
            exec(compile(block, f"docs/tutorial.md block {i + 1}", "exec"), namespace)
    finally:
        os.chdir(cwd)
    out = capsys.readouterr().out
    assert "True" in out and "gap" in out and "success" in out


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
