"""The answers of every committed problem, to compare two versions of relaxfinger bit for bit.

Each committed problem is solved with each method by ``relaxfinger solve`` in a fresh
process, and the result documents are kept without their times and environment. A change
that must leave every answer as it is (a restructuring, a faster path) is checked by
running this before and after it and comparing:

    python tools/answers.py OUTDIR             (from the repository root, with .venv installed)
    python tools/answers.py --diff BASE NEW    (exit 1, with the first differences, if any number differs)
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

ALL = ["problems/closing_opening.toml", "problems/table2.toml", "problems/closing_opening_coarse.toml",
       "problems/bench/closing_opening.toml", "problems/bench/degenerate.toml", "problems/bench/near_capacity.toml",
       "problems/bench/random_submaximal.toml", "problems/bench/table2.toml", "problems/closing_opening_myorange.toml",
       "problems/myohand_closing_opening.toml"]
#: The problems each method solves (the direct NLP methods take seconds per posture).
METHODS = {"alternating": ALL, "lifted": ALL, "slsqp": ["problems/table2.toml", "problems/bench/degenerate.toml"],
           "ipopt": ["problems/table2.toml", "problems/bench/degenerate.toml"]}
#: Keys whose values depend on the machine or the moment, not on the answer.
DROP = {"time_s", "timings", "environment", "elapsed_s", "wall_s", "created"}


def strip(doc: Any) -> Any:
    """``doc`` without the keys of :data:`DROP` and those ending in ``_s`` (times)."""
    if isinstance(doc, dict):
        return {k: strip(v) for k, v in doc.items() if k not in DROP and not k.endswith("_s")}
    if isinstance(doc, list):
        return [strip(v) for v in doc]
    return doc


def run(out: Path) -> int:
    """Solve every problem of :data:`METHODS` and write each stripped document to ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    exe = str(Path(".venv/bin/relaxfinger").resolve())
    for method, problems in METHODS.items():
        for problem in problems:
            path = out / f"{method}__{Path(problem).parent.name}__{Path(problem).stem}.json"
            raw = path.with_suffix(".raw")
            proc = subprocess.run([exe, "solve", problem, "--method", method, "--json", str(raw), "--quiet"],
                                  capture_output=True, text=True)
            doc = json.loads(raw.read_text()) if raw.exists() else {"missing": proc.stderr}
            raw.unlink(missing_ok=True)
            path.write_text(json.dumps({"exit": proc.returncode, "doc": strip(doc)}, indent=1, sort_keys=True))
            print(path.name, proc.returncode, flush=True)
    return 0


def differences(a: Any, b: Any, where: str = "", most: int = 8) -> list[tuple[str, Any, Any]]:
    """Up to ``most`` (path, a's value, b's value) where the documents ``a`` and ``b`` differ."""
    if type(a) is not type(b):
        return [(where, a, b)]
    if isinstance(a, dict):
        found = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                found.append((f"{where}.{k}", a.get(k, "<absent>"), b.get(k, "<absent>")))
            else:
                found += differences(a[k], b[k], f"{where}.{k}", most)
            if len(found) >= most:
                break
        return found[:most]
    if isinstance(a, list):
        if len(a) != len(b):
            return [(where, f"{len(a)} items", f"{len(b)} items")]
        found = []
        for i, (u, v) in enumerate(zip(a, b, strict=True)):
            found += differences(u, v, f"{where}[{i}]", most)
            if len(found) >= most:
                break
        return found[:most]
    return [] if a == b else [(where, a, b)]


def diff(base: Path, new: Path) -> int:
    """Compare the documents of two runs; 0 when every one is identical."""
    bad = 0
    for path in sorted(base.glob("*.json")):
        other = new / path.name
        if not other.exists():
            print("missing", path.name)
            bad += 1
        elif path.read_text() != other.read_text():
            print("DIFF", path.name)
            bad += 1
            for found in differences(json.loads(path.read_text()), json.loads(other.read_text())):
                print("   ", str(found)[:300])
    print("identical" if not bad else f"{bad} files differ")
    return 1 if bad else 0


if __name__ == "__main__":
    args = sys.argv[1:]
    sys.exit(diff(Path(args[1]), Path(args[2])) if args[:1] == ["--diff"] else run(Path(args[0])))
