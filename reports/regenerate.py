"""Regenerate the committed reports: one `relaxfinger report` per shipped problem.

    python reports/regenerate.py            (from the repository root, or anywhere)

Writes reports/closing_opening/ and reports/table2/. tests/test_report.py regenerates
them into a temporary folder and compares the numbers with the committed ones.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from relaxfinger.cli import main  # noqa: E402

#: (problem file relative to the repository root, report folder name)
REPORTS = (("problems/closing_opening.toml", "closing_opening"), ("problems/table2.toml", "table2"))


def regenerate(out_root: Path) -> int:
    """Write every report under ``out_root``; returns the worst exit status."""
    os.chdir(ROOT)  # the manifests record the problem files relative to the repository
    status = 0
    for problem, name in REPORTS:
        status = max(status, main(["report", problem, "--out", str(Path(out_root) / name), "--quiet"]))
    return status


if __name__ == "__main__":
    sys.exit(regenerate(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "reports"))
