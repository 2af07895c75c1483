"""Long closing–opening trials through ``relaxfinger solve`` in a fresh process: time,
peak memory and where the time goes.

    python benchmarks/bench_long_trial.py [--frames 3000,30000] [--no-certify] [--markdown]

For each number of frames, writes a closing–opening trajectory with a 5 N fingertip
force (``max_flexion_deg = [70, 100, 80]``), runs

    /usr/bin/time -f '%e %M' relaxfinger solve FILE --json out.json --csv out.csv --quiet

and prints the wall time, the peak resident memory, the method's solve time
(``summary.time_s``), the certificate and β intervals (``certificate_time_s``), and the
rest: start-up, loading, checks, writing (wall − solve − certificate). The document's
keys after ``postures`` are read from its end, so a long document is never loaded.

Measured 2026-12-15 on the project machine (2 cores, shared with other runs, so the
times are upper bounds), chunks of 10000 postures, certificate 1000 postures at a time:

| frames | certified | wall (s) | peak RSS (MB) | solve (s) | certificate + β intervals (s) | start-up, loading, checks, writing (s) | optimal |
|---|---|---|---|---|---|---|---|
| 3000 | yes | 4.7 | 362 | 0.5 | 2.5 | 1.7 | 3000 |
| 30000 | yes | 32.9 | 529 | 5.2 | 23.9 | 3.7 | 30000 |
| 300000 | yes | 481.9 | 742 | 65.1 | 374.1 | 42.7 | 300000 |

Before the chunks (one stack of every posture, one document in memory): 3000 frames
7.5 s and 826 MB, 30000 frames 58.6 s and 7.0 GB.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

PROBLEM = """\
name = "trial{n}"
[postures]
trajectory = {{ kind = "closing_opening", n = {n}, max_flexion_deg = [70, 100, 80] }}
[load]
kind = "fingertip"
force = [0.0, 5.0]
"""


def tail_of_document(path: Path) -> dict:
    """The keys after ``postures`` of a result document (its last 64 kB)."""
    with open(path, "rb") as fh:
        fh.seek(max(0, path.stat().st_size - 65536))
        text = fh.read().decode("utf-8", errors="ignore")
    return json.loads("{" + text[text.rindex('\n  ],\n  "summary"') + len("\n  ],\n"):])


def measure(n: int, certify: bool, folder: Path) -> dict:
    problem = folder / f"trial{n}.toml"
    problem.write_text(PROBLEM.format(n=n))
    relaxfinger = shutil.which("relaxfinger") or str(Path(sys.executable).with_name("relaxfinger"))
    cmd = ["/usr/bin/time", "-f", "%e %M", relaxfinger, "solve", str(problem), "--json", str(folder / "out.json"),
           "--csv", str(folder / "out.csv"), "--quiet"] + ([] if certify else ["--no-certify"])
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        raise SystemExit(proc.stderr)
    wall, rss_kb = proc.stderr.strip().splitlines()[-1].split()
    tail = tail_of_document(folder / "out.json")
    solve, cert = tail["summary"]["time_s"], tail["certificate_time_s"]
    return {"frames": n, "certified": certify, "wall_s": float(wall), "peak_rss_MB": int(rss_kb) / 1024,
            "solve_s": solve, "certificate_s": cert, "rest_s": float(wall) - solve - cert,
            "optimal": tail["summary"]["optimal"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", default="3000,30000")
    ap.add_argument("--no-certify", action="store_true")
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(v) for v in args.frames.split(",")):
            rows.append(measure(n, not args.no_certify, Path(tmp)))
            os.remove(Path(tmp) / "out.json")
            if not args.markdown:
                print(rows[-1], flush=True)
    if args.markdown:
        print("| frames | certified | wall (s) | peak RSS (MB) | solve (s) | certificate + β intervals (s) | "
              "start-up, loading, checks, writing (s) | optimal |")
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['frames']} | {'yes' if r['certified'] else 'no'} | {r['wall_s']:.1f} | {r['peak_rss_MB']:.0f} | "
                  f"{r['solve_s']:.1f} | {r['certificate_s']:.1f} | {r['rest_s']:.1f} | {r['optimal']} |")


if __name__ == "__main__":
    main()
