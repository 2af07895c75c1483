"""Regenerate the committed reports: one `relaxfinger report` per shipped problem and
the committed parameter sweeps.

    python reports/regenerate.py            (from the repository root, or anywhere)

Writes reports/closing_opening/ (with the sEMG comparison against a seeded SYNTHETIC
recording at 13 positions, written to build/synthetic_emg/), reports/table2/,
reports/myohand/ (MyoHand's geometry beside the default; needs `pip install '.[myo]'`), and the
sweeps reports/sweep_table2/ and reports/sweep_closing_opening/ (`relaxfinger sweep` on a
local Dask cluster). tests/test_report.py regenerates the reports into a temporary
folder and compares the numbers with the committed ones; tests/test_cli_sweep.py
recomputes samples of the committed sweeps.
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

#: (problem file, report folder name, the problem shown beside it): MyoHand's geometry
#: beside the default one on the same motion; needs the optional extra ``myo``.
MYOHAND_REPORT = ("problems/myohand_closing_opening.toml", "myohand", "problems/closing_opening_myorange.toml")

#: (problem file, sweep folder name, the sweep's options)
SWEEPS = (
    ("problems/table2.toml", "sweep_table2", ["--samples", "1000", "--seed", "2014"]),
    ("problems/closing_opening_coarse.toml", "sweep_closing_opening",
     ["--samples", "100", "--seed", "2014", "--vary", "fmax=20%,moment_arms=15%,l0=10%,segment_mass=20%"]),
)


#: The closing–opening report compares with a SYNTHETIC recording at 13 positions, as
#: the paper recorded (seeded: the same file every time).
EMG_POSTURES = 13


def myohand_installed() -> bool:
    """Whether MuJoCo and MyoSuite's models are installed (the extra ``myo``)."""
    import importlib.util

    return all(importlib.util.find_spec(m) is not None for m in ("mujoco", "myo_sim"))


def regenerate(out_root: Path, sweeps: bool = True) -> int:
    """Write every report (and with ``sweeps`` every sweep) under ``out_root``; returns
    the worst exit status."""
    import numpy as np

    from relaxfinger.io.problem import load_problem
    from relaxfinger.pipeline import solve
    from relaxfinger.studies.emg import synthetic_recording

    os.chdir(ROOT)  # the manifests record the problem files relative to the repository
    status = 0
    # The synthetic recording goes to a fixed relative path, so that the manifest names it
    # the same way on every machine (its SHA-256 says it is the same file).
    emg = Path("build") / "synthetic_emg"
    emg.mkdir(parents=True, exist_ok=True)
    def out(name: str) -> str:  # relative to the repository where it is inside it, as typed there
        path = Path(out_root).resolve() / name
        return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)

    for problem, name in REPORTS:
        extra = []
        if name == "closing_opening":
            result = solve(load_problem(problem))
            postures = np.round(np.linspace(0, len(result.postures) - 1, EMG_POSTURES)).astype(int)
            rec, mvc = emg / "synthetic_emg.csv", emg / "synthetic_mvc.csv"
            synthetic_recording(result, postures.tolist(), rec, mvc, seed=2014)
            extra = ["--emg", str(rec), "--mvc", str(mvc)]
        status = max(status, main(["report", problem, "--out", out(name), "--quiet", *extra]))
    problem, name, other = MYOHAND_REPORT
    if myohand_installed():
        status = max(status, main(["report", problem, "--beside", other, "--out", out(name), "--quiet"]))
    else:
        print(f"regenerate: {name}/ not written: MyoHand needs pip install '.[myo]'", file=sys.stderr)
    for problem, name, options in SWEEPS if sweeps else ():
        status = max(status, main(["sweep", problem, *options, "--out", out(name), "--quiet"]))
    return status


if __name__ == "__main__":
    sys.exit(regenerate(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "reports"))
