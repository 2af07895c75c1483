"""Regenerate the committed reports: one `relaxfinger report` per shipped problem.

    python reports/regenerate.py            (from the repository root, or anywhere)

Writes reports/closing_opening/ (with the sEMG comparison against a seeded SYNTHETIC
recording at 13 positions) and reports/table2/. tests/test_report.py regenerates them
into a temporary folder and compares the numbers with the committed ones.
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


#: The closing–opening report compares with a SYNTHETIC recording at 13 positions, as
#: the paper recorded (seeded: the same file every time).
EMG_POSTURES = 13


def regenerate(out_root: Path) -> int:
    """Write every report under ``out_root``; returns the worst exit status."""
    import tempfile

    import numpy as np

    from relaxfinger.emg import synthetic_recording
    from relaxfinger.problem import load_problem
    from relaxfinger.solve import solve

    os.chdir(ROOT)  # the manifests record the problem files relative to the repository
    status = 0
    with tempfile.TemporaryDirectory() as tmp:
        for problem, name in REPORTS:
            extra = []
            if name == "closing_opening":
                result = solve(load_problem(problem))
                postures = np.round(np.linspace(0, len(result.postures) - 1, EMG_POSTURES)).astype(int)
                rec, mvc = Path(tmp) / "synthetic_emg.csv", Path(tmp) / "synthetic_mvc.csv"
                synthetic_recording(result, postures.tolist(), rec, mvc, seed=2014)
                extra = ["--emg", str(rec), "--mvc", str(mvc)]
            status = max(status, main(["report", problem, "--out", str(Path(out_root) / name), "--quiet", *extra]))
    return status


if __name__ == "__main__":
    sys.exit(regenerate(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "reports"))
