"""What MyoHand's geometry costs beside the solve, as a user meets it.

    python benchmarks/bench_geometry.py [--frames 300,3000,30000] [--markdown]

For the closing–opening motion inside MyoHand's joint range (peaks 70°, 90°, 80°; the
phalanges' weights) at each number of frames, two problem files: MyoHand's geometry
(``[model] geometry = "myohand"``) and the default law. Each row runs, in fresh processes
under ``/usr/bin/time`` (wall time, peak resident memory):

- ``relaxfinger validate`` of each file: reading the problem, building MyoHand once and
  computing the 13 moment arms at every posture (the law's arms for the other file);
- ``relaxfinger solve --json OUT --quiet`` of each file, with its solve and certificate
  times from the document.

Then, in this process, MyoHand's build and the moment arms of all frames timed alone
(``relaxfinger.io.myohand.MyoHand``). The ratio that matters is the geometry's cost
against the solve's: the extra validate time (MyoHand − law) over the MyoHand solve's
wall time. Needs the optional extra ``myo``.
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
PEAKS = (70, 90, 80)


def problem_file(folder: Path, n: int, myohand: bool) -> Path:
    """The closing–opening motion inside MyoHand's range at ``n`` frames."""
    name = f"{'myohand' if myohand else 'law'}_{n}"
    path = folder / f"{name}.toml"
    model = '\n[model]\ngeometry = "myohand"\n' if myohand else ""
    path.write_text(f'name = "{name}"\n\n[postures]\n'
                    f'trajectory = {{ kind = "closing_opening", n = {n}, max_flexion_deg = {list(PEAKS)} }}\n\n'
                    f'[load]\nkind = "gravity"\n{model}', encoding="utf-8")
    return path


def timed(args: list[str]) -> tuple[float, float, subprocess.CompletedProcess]:
    """(wall s, peak resident MB, the process) of ``args`` under /usr/bin/time."""
    with tempfile.NamedTemporaryFile("r", suffix=".time") as t:
        start = time.perf_counter()
        proc = subprocess.run(["/usr/bin/time", "-f", "%M", "-o", t.name, *args], capture_output=True, text=True,
                              cwd=ROOT)
        wall = time.perf_counter() - start
        peak_mb = int(open(t.name).read().split()[-1]) / 1024
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)} exited {proc.returncode}: {proc.stderr.strip()}")
    return wall, peak_mb, proc


def fresh_rows(folder: Path, n: int) -> dict:
    """The validate and solve rows of both files at ``n`` frames."""
    out = {}
    for myohand in (True, False):
        path = problem_file(folder, n, myohand)
        key = "myohand" if myohand else "law"
        out[f"{key}_validate"] = timed(CLI + ["validate", str(path)])[:2]
        doc_path = folder / f"{key}_{n}.json"
        wall, peak, _ = timed(CLI + ["solve", str(path), "--json", str(doc_path), "--quiet"])
        doc = json.loads(doc_path.read_text())
        out[f"{key}_solve"] = (wall, peak, doc["summary"]["time_s"], doc.get("certificate_time_s", 0.0),
                               doc["summary"]["optimal"])
    return out


def in_process(n: int) -> tuple[float, float]:
    """(build s, arms of n frames s) of MyoHand in this process."""
    from relaxfinger.io.myohand import MyoHand

    k = np.arange(n)
    theta = (np.sin(np.pi * k / (n - 1)) ** 2)[:, None] * np.radians(PEAKS)[None, :]
    t0 = time.perf_counter()
    hand = MyoHand()
    t1 = time.perf_counter()
    hand.arms(theta)
    return t1 - t0, time.perf_counter() - t1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", default="300,3000,30000", help="numbers of frames, comma-separated")
    ap.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    args = ap.parse_args(argv)
    sizes = [int(v) for v in args.frames.split(",")]
    print(f"# {platform.platform()}, {os.cpu_count()} cores, Python {platform.python_version()}", file=sys.stderr)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            r = fresh_rows(Path(tmp), n)
            build, arms = in_process(n)
            extra = r["myohand_validate"][0] - r["law_validate"][0]
            rows.append((n, r, build, arms, extra / r["myohand_solve"][0]))
            print(f"# {n} frames done", file=sys.stderr, flush=True)
    header = ["frames", "validate MyoHand / law (s)", "peak MB MyoHand / law (validate)",
              "MyoHand build, arms in process (s)", "solve wall MyoHand / law (s)", "solve + certificate (s)",
              "peak MB MyoHand / law (solve)", "optimal", "(validate MyoHand − law) / solve wall"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for n, r, build, arms, ratio in rows:
        mv, lv, ms, ls = r["myohand_validate"], r["law_validate"], r["myohand_solve"], r["law_solve"]
        lines.append(f"| {n} | {mv[0]:.2f} / {lv[0]:.2f} | {mv[1]:.0f} / {lv[1]:.0f} | {build:.2f}, {arms:.3f} | "
                     f"{ms[0]:.2f} / {ls[0]:.2f} | {ms[2] + ms[3]:.2f} / {ls[2] + ls[3]:.2f} | "
                     f"{ms[1]:.0f} / {ls[1]:.0f} | {ms[4]} / {ls[4]} of {n} each | {ratio:.2f} |")
    print("\n".join(lines) if args.markdown else "\n".join(line.replace("|", " ") for line in lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
