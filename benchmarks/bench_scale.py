"""How the cost grows with the work: trajectories and sets of unrelated postures from a
few hundred to a few hundred thousand, as a user meets them.

    python benchmarks/bench_scale.py [--quick] [--markdown] [--skip-largest]

Every row is ``relaxfinger solve FILE --json OUT --csv OUT --quiet`` in a fresh process
under ``/usr/bin/time`` (wall time and peak resident memory of the whole run: start-up,
reading, solving, the certificate, writing), with the solve and certificate times the
result document reports (``summary.time_s``, ``certificate_time_s``):

- the closing–opening trajectory (``problems/closing_opening.toml``'s motion and load,
  the phalanges' weights) at 300, 3,000, 30,000 and 300,000 frames;
- 1,000, 10,000 and 100,000 unrelated postures (seeded uniform angles, DIP 0–90°,
  PIP 0–110°, MCP 0–90°, explicit ``angles``) under a 5 N fingertip force;
- the closing–opening at 300 and 30,000 frames with a 5 N and a 10 N fingertip force
  (about a third of the postures cannot be balanced at 10 N): what an infeasible
  posture costs;
- ``relaxfinger --help``, ``--version`` and ``validate``: start-up.

Then, in this process, the certified trajectory against IPOPT warm-started along it
(both on the same problem, one after the other): the ratio of IPOPT's solve time to the
alternating method's solve plus certificate time.

``--frames`` and ``--unrelated`` choose the sizes; ``--quick`` leaves out the 300,000-frame
and 100,000-posture rows. Every certified row asserts that every optimal posture's gap
is within 1e-6 (the largest is read from the document line by line).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CLI = [sys.executable, "-m", "relaxfinger"]


def trajectory_file(folder: Path, n: int, force: tuple[float, float] | None = None) -> Path:
    """The closing–opening motion with ``n`` frames; the phalanges' weights, plus a
    fingertip force (N, distal-phalanx frame) when given."""
    load = 'kind = "gravity"' if force is None else f'kind = "fingertip"\nforce = [{force[0]}, {force[1]}]'
    path = folder / f"closing_opening_{n}{'' if force is None else f'_{force[1]:g}N'}.toml"
    path.write_text(f'name = "closing_opening_{n}"\n\n[postures]\n'
                    f'trajectory = {{ kind = "closing_opening", n = {n}, max_flexion_deg = [70, 100, 80] }}\n\n'
                    f'[load]\n{load}\n', encoding="utf-8")
    return path


def unrelated_file(folder: Path, n: int, seed: int = 2026) -> Path:
    """``n`` seeded random postures (explicit angles) under a 5 N fingertip force."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform([0, 0, 0], np.radians([90, 110, 90]), (n, 3))
    rows = ",\n".join("[" + ", ".join(repr(float(v)) for v in t) + "]" for t in theta)
    path = folder / f"unrelated_{n}.toml"
    path.write_text(f'name = "unrelated_{n}"\n\n[postures]\nunits = "rad"\nangles = [\n{rows}\n]\n\n'
                    '[load]\nkind = "fingertip"\nforce = [0.0, 5.0]\n', encoding="utf-8")
    return path


def tail_of_document(path: Path) -> dict:
    """The keys after ``postures`` of a result document, read from its end (a long
    document is never loaded whole)."""
    size, window = path.stat().st_size, 65536
    while True:  # the warnings after the postures can be long: widen the window until found
        with path.open("rb") as fh:
            fh.seek(max(0, size - window))
            text = fh.read().decode("utf-8", errors="ignore")
        at = text.rfind('\n  ],\n  "summary"')
        if at >= 0 or window >= size:
            return json.loads("{" + text[at + len("\n  ],\n"):])
        window *= 8


def largest_gap(path: Path) -> float | None:
    """The largest ``gap`` of a result document, line by line (it is indented: one key
    a line)."""
    worst = None
    with path.open("r", encoding="utf-8") as fh:
        for line in fh:
            s = line.strip()
            if s.startswith('"gap": ') and not s.startswith('"gap": null'):
                v = float(s[7:].rstrip(","))
                worst = v if worst is None else max(worst, v)
    return worst


def timed(cmd: list[str], cwd: Path) -> tuple[float, float, int]:
    """Wall time (s) and peak resident memory (MB) of ``cmd`` in a fresh process, and its
    exit status."""
    with tempfile.NamedTemporaryFile(suffix=".time") as out:
        proc = subprocess.run(["/usr/bin/time", "-o", out.name, "-f", "%e %M"] + cmd, cwd=cwd,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        wall, kb = Path(out.name).read_text().split()[-2:]
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr.strip()[-500:]}")
    return float(wall), float(kb) / 1024.0, proc.returncode


def solve_row(label: str, problem: Path, folder: Path, certify: bool = True) -> dict:
    out_json, out_csv = folder / "result.json", folder / "result.csv"
    cmd = CLI + ["solve", str(problem), "--json", str(out_json), "--csv", str(out_csv), "--quiet"]
    if not certify:
        cmd.append("--no-certify")
    wall, mb, rc = timed(cmd, ROOT)
    tail = tail_of_document(out_json)
    summary, cert = tail["summary"], tail.get("certificate_time_s", 0.0)
    n = int(summary["n"])
    row = {"work": label, "postures": n, "wall_s": wall, "peak_mb": mb, "ms_per_posture": 1e3 * wall / max(n, 1),
           "solve_s": float(summary["time_s"]), "certificate_s": float(cert), "optimal": int(summary["optimal"]),
           "max_gap": largest_gap(out_json) if certify else None, "exit": rc,
           "json_mb": out_json.stat().st_size / 2**20}
    row["rest_s"] = wall - row["solve_s"] - row["certificate_s"]
    row["certificate_share"] = row["certificate_s"] / wall if wall > 0 else float("nan")
    if certify and row["max_gap"] is not None:
        assert row["max_gap"] <= 1e-6, f"{label}: largest gap {row['max_gap']:.1e}"
    out_json.unlink(missing_ok=True)
    out_csv.unlink(missing_ok=True)
    return row


def startup_rows() -> list[dict]:
    rows = []
    for args in (["--help"], ["--version"], ["validate", "problems/table2.toml"]):
        best = min(timed(CLI + args, ROOT)[:2] for _ in range(5))
        rows.append({"work": "relaxfinger " + " ".join(args), "wall_s": best[0], "peak_mb": best[1]})
    return rows


def ipopt_ratio(n: int) -> dict | None:
    """The certified trajectory against IPOPT warm-started along it, in this process."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return None
    from relaxfinger.io.problem import load_problem
    from relaxfinger.methods.base import Options
    from relaxfinger.methods.workspace import Workspace
    from relaxfinger.pipeline import solve

    with tempfile.TemporaryDirectory() as tmp:
        problem = load_problem(trajectory_file(Path(tmp), n))
    workspace = Workspace()
    solve(problem, workspace=workspace)  # everything imported and built once, as in a second solve
    t0 = time.perf_counter()
    ours = solve(problem, workspace=workspace)
    ours_wall = time.perf_counter() - t0
    ours_t = ours.time_s + ours.certificate_time_s
    ip = solve(problem, "ipopt", Options(), certify=False, workspace=workspace)
    diff = max(abs(a.cost - b.cost) / b.cost for a, b in zip(ours.postures, ip.postures, strict=True) if b.cost > 0)
    return {"frames": n, "alternating_certified_s": ours_t, "alternating_wall_s": ours_wall, "ipopt_s": ip.time_s,
            "ratio": ip.time_s / ours_t, "largest_cost_difference": diff}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", default="300,3000,30000,300000", help="trajectory lengths (comma-separated)")
    ap.add_argument("--unrelated", default="1000,10000,100000", help="numbers of unrelated postures")
    ap.add_argument("--ipopt-frames", default="300,3000", help="trajectory lengths of the IPOPT comparison")
    ap.add_argument("--quick", action="store_true", help="leave out the 300,000-frame and 100,000-posture rows")
    ap.add_argument("--markdown", action="store_true", help="print Markdown tables")
    args = ap.parse_args(argv)
    frames = [int(v) for v in args.frames.split(",") if v]
    unrelated = [int(v) for v in args.unrelated.split(",") if v]
    if args.quick:
        frames = [n for n in frames if n < 300_000]
        unrelated = [n for n in unrelated if n < 100_000]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for n in frames:
            rows.append(solve_row(f"closing–opening, {n:,} frames", trajectory_file(folder, n), folder))
            print(f"# {rows[-1]}", file=sys.stderr)
        for n in unrelated:
            rows.append(solve_row(f"{n:,} unrelated postures", unrelated_file(folder, n), folder))
            print(f"# {rows[-1]}", file=sys.stderr)
        for n, f in ((300, 5.0), (300, 10.0), (30_000, 5.0), (30_000, 10.0)):
            rows.append(solve_row(f"closing–opening, {n:,} frames, {f:g} N fingertip force",
                                  trajectory_file(folder, n, (0.0, f)), folder))
            print(f"# {rows[-1]}", file=sys.stderr)
    starts = startup_rows()
    ipopt = [r for r in (ipopt_ratio(int(v)) for v in args.ipopt_frames.split(",") if v) if r]
    machine = (f"{os.cpu_count()} cores ({platform.processor() or platform.machine()}), "
               f"Python {platform.python_version()}, "
               f"{time.strftime('%Y-%m-%d')}")
    if args.markdown:
        print(machine + "\n")
        print("| work | postures | wall time (s) | peak memory (MB) | ms per posture | solve (s) | certificate (s) "
              "| start-up, reading, checks, writing (s) | certificate share | optimal | largest gap |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            gap = "–" if r["max_gap"] is None else f"{r['max_gap']:.1e}"
            print(f"| {r['work']} | {r['postures']:,} | {r['wall_s']:.2f} | {r['peak_mb']:.0f} "
                  f"| {r['ms_per_posture']:.3f} "
                  f"| {r['solve_s']:.2f} | {r['certificate_s']:.2f} | {r['rest_s']:.2f} | {r['certificate_share']:.0%} "
                  f"| {r['optimal']:,} | {gap} |")
        print("\n| start-up | wall time (s), best of 5 | peak memory (MB) |\n|---|---|---|")
        for r in starts:
            print(f"| `{r['work']}` | {r['wall_s']:.2f} | {r['peak_mb']:.0f} |")
        print("\n| certified trajectory vs IPOPT, in process | frames | alternating solve + certificate (s) "
              "| IPOPT warm-started (s) | IPOPT / certified | largest cost difference |\n|---|---|---|---|---|---|")
        for r in ipopt:
            print(f"| closing–opening | {r['frames']:,} | {r['alternating_certified_s']:.3f} | {r['ipopt_s']:.2f} "
                  f"| {r['ratio']:.1f} | {r['largest_cost_difference']:.1e} |")
    else:
        print(machine)
        for r in rows + starts:
            print(json.dumps(r))
        for r in ipopt:
            print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
