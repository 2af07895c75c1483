"""How tight the certificate is: the proven gap of every posture on the shipped problems,
a seeded random set and seeded near-capacity sets, with the stage that closed it.

    python benchmarks/certificate_gaps.py

The random and near-capacity generators are those of the tests (tests/test_bounds.py,
tests/test_certificate.py): random submaximal loads M_ext = −M(θ, β) F with F at 2–40 %
of Fmax; near-capacity loads at 90–99 % and 99–99.9 % of the largest moment the muscles
can balance in a random direction (an LP). Prints one line per set: postures, how many
are optimal, the largest gap, how many are above 1e-6, the stages, how many answers the
certificate replaced by a cheaper point, the solve and certificate times, and each
posture left with a gap and its reason.
"""

from __future__ import annotations

import collections
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from test_bounds import random_problem  # noqa: E402
from test_certificate import near_capacity_problem  # noqa: E402

from relaxfinger.io.problem import load_problem  # noqa: E402
from relaxfinger.pipeline import solve  # noqa: E402


def main() -> int:
    sets = [
        ("closing_opening", lambda: load_problem(ROOT / "problems" / "closing_opening.toml")),
        ("table2", lambda: load_problem(ROOT / "problems" / "table2.toml")),
        ("random, 2–40 % Fmax (seed 1)", lambda: random_problem(1, 200)),
        ("near capacity 90–99 % (seed 6)", lambda: near_capacity_problem(6, 300)),
        ("near capacity 99–99.9 % (seed 7)", lambda: near_capacity_problem(7, 200, 0.99, 0.999)),
    ]
    print("| set | postures | optimal | largest gap | gap > 1e-6 | closed by | improved | solve (s) "
          "| certificate (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    left = []
    for name, make in sets:
        problem = make()
        result = solve(problem)
        doc = result.to_json()
        gaps = np.array([p["gap"] if p["gap"] is not None else np.nan for p in doc["postures"]])
        stages = collections.Counter(p["certificate"]["closed_by"] if p["certificate"] else None
                                     for p in doc["postures"])
        improved = sum(1 for p in doc["postures"] if p["certificate"] and p["certificate"].get("improved"))
        optimal = sum(p["status"] == "optimal" for p in doc["postures"])
        closed = ", ".join(f"{k}: {v}" for k, v in stages.items())
        print(f"| {name} | {problem.n} | {optimal} | {np.nanmax(gaps):.1e} | {int(np.sum(gaps > 1e-6))} | {closed} | "
              f"{improved} | {result.time_s:.2f} | {doc['certificate_time_s']:.2f} |")
        left += [(name, p["index"], p["gap"], p["certificate"]["reason"]) for p in doc["postures"]
                 if p["certificate"] and p["certificate"].get("reason")]
    for name, k, gap, reason in left:
        print(f"\n{name}, posture {k}: gap {gap:.1e}; {reason}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
