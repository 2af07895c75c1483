"""Speed of the methods on the closing-opening trajectory, side by side in one run.

    python benchmarks/bench_trajectory.py [--repeats 5] [--markdown]

Measures the in-process solve time (``summary.time_s`` of the result JSON: everything a
method does, CVXPY's canonicalisation included, validation excluded) of

- ``alternating`` with CLARABEL and with OSQP, all postures stacked in one problem:
  ``relaxfinger solve`` in a fresh process (everything built and cached in the run;
  its reported in-process solve time), and again in this process with the problems
  already built (a second solve in the same process);
- ``alternating`` with the proven lower bound of every posture (solve time plus
  ``certificate_time_s``; every gap must be within 1e-6): the certified trajectory;
- ``lifted``: the LP relaxation of the lifted problem and the polish, alone and with
  the lower bounds;
- ``alternating`` posture by posture (each posture its own one-posture problem, built
  once and re-solved), the other way to organise a trajectory;
- ``slsqp``: the paper's direct NLP, single start, each posture warm-started from the
  previous one, analytic gradients; in a fresh process and in this one;
- ``ipopt`` (when CasADi is installed): the same NLP with IPOPT, exact derivatives,
  warm-started the same way.

The ratio column compares like with like: a fresh-process row against SLSQP in a fresh
process, an in-process row against SLSQP in this process.

Prints the medians over the repeats, the ratios against SLSQP, and the largest cost
difference between the methods (the answers must agree for the timing to mean anything).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from relaxfinger.formulation.block import PostureBlock  # noqa: E402
from relaxfinger.io.problem import load_problem  # noqa: E402
from relaxfinger.methods import alternating  # noqa: E402
from relaxfinger.methods.base import AlternatingOptions, Options  # noqa: E402
from relaxfinger.methods.workspace import Workspace  # noqa: E402
from relaxfinger.pipeline import solve  # noqa: E402


def run(problem, method, workspace, certified=False, **kw):
    """In-process solve time (and, with ``certified``, plus the time of the proven lower
    bounds) and the costs, in ``workspace``: what the first repeat builds (the stacked
    QPs, IPOPT's NLP), the others reuse, as a program that solves again does."""
    res = solve(problem, method, Options(alternating=AlternatingOptions(**kw)), certify=certified,
                workspace=workspace)
    costs = np.array([p.cost for p in res.postures])
    assert res.all_optimal, f"{method} {kw}: not every posture optimal"
    extra = res.certificate_time_s or 0.0 if certified else 0.0
    if certified:
        gaps = [p.to_json()["gap"] for p in res.postures]
        assert max(gaps) <= 1e-6, f"{method}: largest gap {max(gaps):.1e}"
    return res.time_s + extra, costs


def fresh_process(problem_path, method="alternating", certified=False, **kw):
    """``relaxfinger solve`` in a new process: the in-process solve time it reports
    (summary.time_s, plus certificate_time_s with ``certified``), with nothing built or
    cached beforehand."""
    cmd = [sys.executable, "-m", "relaxfinger", "solve", problem_path, "--method", method, "--json", "-", "--quiet"]
    if "qp_solver" in kw:
        cmd += ["--qp-solver", kw["qp_solver"]]
    if not certified:
        cmd.append("--no-certify")
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT).stdout
    doc = json.loads(out)
    if certified:
        gaps = [p["gap"] for p in doc["postures"]]
        assert max(gaps) <= 1e-6, f"{method}: largest gap {max(gaps):.1e}"
    t = doc["summary"]["time_s"] + (doc.get("certificate_time_s", 0.0) if certified else 0.0)
    return t, np.array([p["cost"] for p in doc["postures"]])


def per_posture(problem, **kw):
    """Alternating, one posture at a time (one-posture stacks)."""
    t = 0.0
    costs = []
    workspace = Workspace()  # the one-posture stacks built once, as in a process that keeps them
    for k in range(problem.n):
        raw = alternating.solve_alternating(PostureBlock.of(problem).rows(slice(k, k + 1)), problem.params,
                                            AlternatingOptions(**kw), workspace)
        t += raw.time_s
        from relaxfinger.certificate.check import paper_cost
        costs.append(paper_cost(raw.force, raw.activation, raw.strain, problem.params)[0])
    return t, np.array(costs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--problem", default=str(ROOT / "problems" / "closing_opening.toml"))
    ap.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = ap.parse_args(argv)
    problem = load_problem(args.problem)
    ws = Workspace()

    cases = {
        "alternating CLARABEL, stacked, fresh process": lambda: fresh_process(args.problem, qp_solver="CLARABEL"),
        "alternating CLARABEL, stacked (already built)": lambda: run(problem, "alternating", ws, qp_solver="CLARABEL"),
        "alternating OSQP, stacked, fresh process": lambda: fresh_process(args.problem, qp_solver="OSQP"),
        "alternating OSQP, stacked (already built)": lambda: run(problem, "alternating", ws, qp_solver="OSQP"),
        "alternating CLARABEL + lower bounds, fresh process":
            lambda: fresh_process(args.problem, certified=True, qp_solver="CLARABEL"),
        "alternating CLARABEL + lower bounds (already built)":
            lambda: run(problem, "alternating", ws, certified=True, qp_solver="CLARABEL"),
        "lifted, fresh process": lambda: fresh_process(args.problem, "lifted"),
        "lifted (already built)": lambda: run(problem, "lifted", ws),
        "lifted + lower bounds (already built)": lambda: run(problem, "lifted", ws, certified=True),
        "alternating CLARABEL, posture by posture": lambda: per_posture(problem, qp_solver="CLARABEL"),
        "slsqp, single start, warm-started, fresh process": lambda: fresh_process(args.problem, "slsqp"),
        "slsqp, single start, warm-started": lambda: run(problem, "slsqp", ws),
    }
    try:
        import casadi  # noqa: F401  (the ipopt method's extra)
        cases["ipopt, single start, warm-started"] = lambda: run(problem, "ipopt", ws)
    except ImportError:
        print("ipopt: CasADi is not installed (pip install '.[ipopt]'); skipped", file=sys.stderr)
    # Ratios compare like with like: a fresh process against SLSQP in a fresh process,
    # a solve in this process against SLSQP in this process.
    reference = {name: ("slsqp, single start, warm-started, fresh process" if "fresh process" in name
                        else "slsqp, single start, warm-started") for name in cases}
    times: dict[str, list[float]] = {k: [] for k in cases}
    costs: dict[str, np.ndarray] = {}
    for r in range(args.repeats):
        for name, fn in cases.items():
            if "posture by posture" in name and r >= 2:
                continue  # slow; two repeats are enough
            t, c = fn()
            times[name].append(t)
            costs[name] = c
    ref = costs["slsqp, single start, warm-started"]
    rows = []
    for name in cases:
        t = statistics.median(times[name])
        t_ref = statistics.median(times[reference[name]])
        gap = float(np.max((costs[name] - ref) / np.maximum(np.abs(ref), 1e-300)))
        rows.append((name, t, t_ref / t, gap))
    cpu = platform.processor() or platform.machine()
    header = (f"{problem.name}: {problem.n} postures; median of {args.repeats} runs; {os.cpu_count()} cores ({cpu}); "
              f"Python {platform.python_version()}")
    if args.markdown:
        print(header + "\n")
        print("| method | in-process solve time (s) | SLSQP time / this time "
              "| largest (cost − SLSQP cost)/SLSQP cost |")
        print("|---|---|---|---|")
        for name, t, ratio, gap in rows:
            print(f"| {name} | {t:.3f} | {ratio:.2f} | {gap:.1e} |")
    else:
        print(header)
        for name, t, ratio, gap in rows:
            print(f"{name:55s} {t:8.3f} s   x{ratio:5.2f} vs SLSQP   cost gap {gap:.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
