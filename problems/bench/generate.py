"""Write the comparison's problem sets (seeded; the committed files are its output).

    python problems/bench/generate.py

- ``random_submaximal.toml``: 40 random postures (DIP 0–90°, PIP 0–110°, MCP 0–90°) with
  loads M_ext = −M(θ, β) F, F at 2–40 % of Fmax, each muscle silent with probability 0.3;
- ``near_capacity.toml``: 20 random postures loaded at 90–99 % of the largest moment the
  muscles can balance in a random direction;
- ``degenerate.toml``: the all-zero posture (where the paper reports numerical
  instability) and postures with one or two joints at zero, under submaximal loads, plus
  a zero load.
The trajectory and Table 2 sets are the shipped problem files, copied.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT))

from relaxfinger.formulation.block import PostureBlock  # noqa: E402
from relaxfinger.formulation.feasibility import largest_load  # noqa: E402
from relaxfinger.model.extensor import muscle_moments  # noqa: E402
from relaxfinger.model.geometry import moment_arms  # noqa: E402
from relaxfinger.model.params import DEFAULT  # noqa: E402


def submaximal(rng, theta):
    n = theta.shape[0]
    F = rng.uniform(0.02, 0.40, (n, 6)) * DEFAULT.fmax
    zero = rng.uniform(size=(n, 6)) < 0.3
    zero[zero.all(axis=1), 0] = False
    F[zero] = 0.0
    beta = rng.uniform(0, 1, (n, 4)) * DEFAULT.beta_max
    return -muscle_moments(F, beta, moment_arms(theta, DEFAULT))


def write(name, description, theta, mext):
    rows = ",\n  ".join("[" + ", ".join(repr(float(v)) for v in t) + "]" for t in theta)
    loads = ",\n  ".join("[" + ", ".join(repr(float(v)) for v in m) + "]" for m in mext)
    text = (f"# {description}\n# Written by problems/bench/generate.py (seeded); do not edit by hand.\n\n"
            f'name = "{name}"\ndescription = "{description}"\n\n[postures]\nunits = "rad"\nangles = [\n  {rows},\n]\n\n'
            f'[load]\nkind = "moments"\nunits = "N*m"\nmoments = [\n  {loads},\n]\n')
    (HERE / f"{name}.toml").write_text(text, encoding="utf-8")


def main() -> int:
    rng = np.random.default_rng(2026)
    theta = rng.uniform([0, 0, 0], np.radians([90, 110, 90]), (40, 3))
    write("random_submaximal", "40 seeded random postures, submaximal loads (2-40 % Fmax)", theta,
          submaximal(rng, theta))

    theta = rng.uniform([0, 0, 0], np.radians([90, 110, 90]), (20, 3))
    mext = np.zeros((20, 3))
    for k in range(20):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        one = PostureBlock.law(theta[k], np.zeros(3), DEFAULT)  # its own load does not enter
        mext[k] = -rng.uniform(0.90, 0.99) * largest_load(one, d, DEFAULT) * d
    write("near_capacity", "20 seeded random postures at 90-99 % of the largest load in a random direction",
          theta, mext)

    zero = np.zeros((6, 3))
    some = np.array([[0, 0, 0.6], [0, 0.8, 0], [0.7, 0, 0], [0, 0.8, 0.6], [0.7, 0.8, 0], [0.7, 0, 0.6]])
    theta = np.vstack([zero, some])
    mext = submaximal(rng, theta)
    mext[0] = 0.0  # a zero load
    write("degenerate", "all-zero and partly zero joint angles under submaximal loads (and one zero load)", theta, mext)

    for name in ("closing_opening", "table2"):
        shutil.copy(ROOT / "problems" / f"{name}.toml", HERE / f"{name}.toml")
    return 0


if __name__ == "__main__":
    sys.exit(main())
