"""The answers of every committed problem, to compare two versions of relaxfinger bit for bit
or two machines within the reproducibility tolerance.

Each committed problem is solved with each method by ``relaxfinger solve`` (the working
tree's code, run by this interpreter) in a fresh process, and the result documents are
kept without their times and environment. A change that must leave every answer as it is
(a restructuring, a faster path) is checked by running this before and after it and
comparing; the answers of two machines (or of one with other numerics) are compared as
numbers, within :data:`relaxfinger.results.REPRODUCE_RTOL` and ``REPRODUCE_ATOL``:

    python tools/answers.py OUTDIR               (with the venv active)
    python tools/answers.py --diff BASE NEW      (exit 1, with the first differences, if any number differs)
    python tools/answers.py --within BASE NEW    (the largest differences by key; exit 1 if one exceeds the tolerance)
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

#: The repository root, where the problems' paths start and the working tree's package is.
ROOT = Path(__file__).resolve().parents[1]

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
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    for method, problems in METHODS.items():
        for problem in problems:
            path = out / f"{method}__{Path(problem).parent.name}__{Path(problem).stem}.json"
            raw = path.with_suffix(".raw")
            command = [sys.executable, "-m", "relaxfinger", "solve", problem, "--method", method, "--json", str(raw),
                       "--quiet"]
            proc = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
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


def is_real(value: Any) -> bool:
    """Whether ``value`` is a number of the answer (a float, or an int beside one), not a flag."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class Spread:
    """The largest differences of two runs' numbers by key name, the numbers outside the
    tolerance and the counts of the other values that differ."""

    def __init__(self) -> None:
        self.numbers: dict[str, int] = {}
        self.largest: dict[str, tuple[float, str]] = {}
        self.relative: dict[str, tuple[float, str]] = {}
        self.failed: list[str] = []
        self.other: dict[str, int] = {}

    def number(self, key: str, where: str, a: float, b: float) -> None:
        """Record the numbers ``a`` and ``b`` of ``key`` at ``where``."""
        self.numbers[key] = self.numbers.get(key, 0) + 1
        self.largest.setdefault(key, (0.0, ""))
        self.relative.setdefault(key, (0.0, ""))
        if a == b:
            return
        gap, size = abs(a - b), max(abs(a), abs(b))
        if gap > self.largest[key][0]:
            self.largest[key] = (gap, where)
        if size > 0 and gap / size > self.relative[key][0]:
            self.relative[key] = (gap / size, where)

    def value(self, key: str) -> None:
        """Record a differing value (a string, flag, count or shape) of ``key``."""
        self.other[key] = self.other.get(key, 0) + 1


def key_of(where: str) -> str:
    """The name of the last key of the path ``where`` with a small letter: its list indices
    and the names of muscles and joints (capitals: ``force_N.FDP``, ``moment_arms_m.FDP/MCP``)
    left out."""
    keys = re.sub(r"\[\d+\]", "", where).split(".")
    return next((k for k in reversed(keys[1:]) if re.search("[a-z]", k)), keys[-1])


def compare(a: Any, b: Any, where: str, spread: Spread) -> None:
    """Record in ``spread`` every difference between the documents ``a`` and ``b``."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in a and k in b:
                compare(a[k], b[k], f"{where}.{k}", spread)
            else:
                spread.value(f"{k} (absent in one)")
                spread.failed.append(f"{where}.{k}: absent in one")
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (u, v) in enumerate(zip(a, b, strict=True)):
            compare(u, v, f"{where}[{i}]", spread)
    elif is_real(a) and is_real(b) and (isinstance(a, float) or isinstance(b, float)):
        spread.number(key_of(where), where, float(a), float(b))
    elif a != b:
        spread.value(key_of(where))
        if is_real(a) is not is_real(b) or isinstance(a, (list, dict)) or isinstance(b, (list, dict)):
            spread.failed.append(f"{where}: {str(a)[:60]} vs {str(b)[:60]}")


def within(base: Path, new: Path) -> int:
    """Compare the documents of two runs as numbers; 0 when every number reproduces."""
    sys.path.insert(0, str(ROOT))  # the working tree's tolerances, not an installed version's
    from relaxfinger.results import INTERVAL_ATOL, REPRODUCE_ATOL, REPRODUCE_RTOL, posture_differences

    spread = Spread()
    for path in sorted(base.glob("*.json")):
        other = new / path.name
        if not other.exists():
            spread.failed.append(f"{path.name}: missing")
        else:
            a, b = json.loads(path.read_text()), json.loads(other.read_text())
            compare(a, b, path.stem, spread)
            spread.failed += [f"{path.stem}: exit {a['exit']} vs {b['exit']}"] if a["exit"] != b["exit"] else []
            for u, v in zip(a["doc"].get("postures", []), b["doc"].get("postures", []), strict=False):
                spread.failed += [f"{path.stem} posture {u['index']}: {d}" for d in posture_differences(u, v)]
    print(f"{'key':<24} {'numbers':>8} {'largest |a-b|':>14} {'largest rel.':>12}  where (abs; rel)")
    for key, count in sorted(spread.numbers.items()):
        (gap, at_gap), (rel, at_rel) = spread.largest[key], spread.relative[key]
        print(f"{key:<24} {count:>8} {gap:>14.3e} {rel:>12.3e}  {at_gap or '-'}; {at_rel or '-'}")
    for key, count in sorted(spread.other.items()):
        print(f"differs: {key} ({count})")
    print(f"contract: rtol {REPRODUCE_RTOL:g}, atol {REPRODUCE_ATOL:g}, β intervals {INTERVAL_ATOL:g} "
          "(relaxfinger.results.posture_differences)")
    for failure in spread.failed[:10]:
        print("  FAIL", failure[:300])
    print("every number reproduces" if not spread.failed else f"{len(spread.failed)} differences exceed the tolerance")
    return 1 if spread.failed else 0


if __name__ == "__main__":
    args = sys.argv[1:]
    modes = {"--diff": diff, "--within": within}
    sys.exit(modes[args[0]](Path(args[1]), Path(args[2])) if args[0] in modes else run(Path(args[0])))
