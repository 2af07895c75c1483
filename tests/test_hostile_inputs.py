"""Whatever a problem file or a command line holds, relaxfinger ends cleanly.

The contract, checked on drawn inputs, each run a fresh ``python -m relaxfinger`` in a
folder of its own:

- it ends within a time limit, and no process of it runs on after it;
- exit 0 or 1, and every JSON document asked for (``--json``, ``--trace``, the folders'
  ``*.json``) parses strictly (no NaN or Infinity: a number that is not finite is
  ``null``); or exit 2 with exactly one line ``relaxfinger: error: ...`` on standard error
  and nothing written (the refusal comes before any work);
- never a traceback, an ``internal error`` or a Python warning on standard error;
- no file changes but the outputs named on the command line (a symlink, FIFO or device
  named as an output stays what it is), and no ``*-partial`` file or ``.relaxfinger-*``
  folder is left behind, also when a signal stops the run;
- an ``unknown key`` error lists every key its table accepts.

Problem files start from small valid problems (one to three postures, each kind of
posture and load) with one to three keys changed to a hostile value: zero, tiny, huge,
negative, NaN or infinite, the wrong type, missing, unknown, an empty or wrong-length
list. Command lines draw every option of every command with such values, and paths that
are folders, missing, the input itself, standard output, a symlink, a FIFO or a device.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import math
import os
import re
import select
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, assume, example, given, settings
from hypothesis import strategies as st

from relaxfinger.model.params import (
    DEFAULT,
    MOMENT_ARMS,
    MUSCLES,
    PER_MUSCLE,
    PER_SEGMENT,
    PHYSICAL_RANGES,
    SCALARS,
    SEGMENTS,
)

# --------------------------------------------------------------------------- problem files

#: Three postures (rad) and their moments (N·mm): the paper's Table 2 posture first.
ANGLES = [[2.0735, 2.0735, 2.0735], [0.5, 0.8, 0.3], [1.0, 1.2, 0.6]]
MOMENTS = [[0.5, 0.35, 0.15], [0.3, 0.2, 0.1], [0.6, 0.4, 0.2]]
MOT_COLUMNS = ["dip_flexion", "pip_flexion", "mcp_flexion"]
DELETE = object()  # a key left out


def toml_value(v) -> str:
    """``v`` as a TOML value (inline tables, TOML's nan and inf)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and not math.isfinite(v):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(map(toml_value, v)) + "]"
    return "{ " + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + " }"


def toml_text(doc: dict) -> str:
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in doc.items())


def base_problem(kind: str, n: int) -> dict:
    """A small valid problem of ``n`` postures: given moments, a trajectory under gravity,
    a fingertip force, or postures from a .mot file (of 3 rows)."""
    if kind == "moments":
        return {"name": "table2", "postures": {"units": "rad", "angles": ANGLES[:n]},
                "load": {"kind": "moments", "units": "N*mm", "moments": MOMENTS[0] if n == 1 else MOMENTS[:n]}}
    if kind == "gravity":
        return {"name": "closing", "postures": {"trajectory": {"kind": "closing_opening", "n": n + 1}}}
    if kind == "fingertip":
        angles = [[10.0 * k, 20.0, 30.0] for k in range(1, n + 1)]
        return {"name": "tip", "postures": {"units": "deg", "angles": angles},
                "load": {"kind": "fingertip", "force": [0.0, 1.0]}}
    return {"name": "mot", "postures": {"mot": {"file": "motion.mot", "columns": MOT_COLUMNS}}}


BASES = [base_problem(kind, n) for kind in ("moments", "gravity", "fingertip") for n in (1, 2, 3)]
BASES.append(base_problem("mot", 3))


def set_key(doc: dict, path: tuple, value) -> None:
    """Set (or with DELETE remove) the key at ``path``, making the tables on the way."""
    *tables, key = path
    for name in tables:
        if not isinstance(doc.get(name), dict):
            doc[name] = {}
        doc = doc[name]
    if value is DELETE:
        doc.pop(key, None)
    else:
        doc[key] = value


def table2(changes: dict | None = None, n: int = 3) -> str:
    """The Table 2 problem at ``n`` postures with ``changes`` (dotted key: value) made."""
    doc = base_problem("moments", n)
    for dotted, value in (changes or {}).items():
        set_key(doc, tuple(dotted.split(".")), value)
    return toml_text(doc)


def _model_keys() -> dict[tuple, object]:
    keys: dict[tuple, object] = {}
    for quantity in PER_MUSCLE + PER_SEGMENT:
        names = MUSCLES if quantity in PER_MUSCLE else SEGMENTS
        for i, name in enumerate(names):
            keys[("model", quantity, name)] = float(getattr(DEFAULT, quantity)[i])
    for quantity in SCALARS:
        keys[("model", quantity)] = float(getattr(DEFAULT, quantity))
    for name, arm in DEFAULT.moment_arms.items():
        keys[("model", "moment_arms", name)] = {"h": arm.h, "d": arm.d, "law": arm.law}
    keys[("model", "geometry")] = "law"
    keys[("model", "moment_arms", "table")] = "arms.csv"
    keys[("model", "moment_arms", "opensim")] = {"DIP": "dip.sto", "PIP": "pip.sto", "MCP": "mcp.sto"}
    return keys


#: Every key a problem file takes, by table, with a valid value for it.
KEYS: dict[str, dict[tuple, object]] = {
    "top": {("name",): "table2", ("description",): "a hostile case"},
    "postures": {("postures", "units"): "rad", ("postures", "angles"): ANGLES,
                 ("postures", "trajectory"): {"kind": "closing_opening", "n": 3,
                                              "max_flexion_deg": [70.0, 100.0, 80.0]},
                 ("postures", "trajectory", "kind"): "closing_opening", ("postures", "trajectory", "n"): 3,
                 ("postures", "trajectory", "max_flexion_deg"): [70.0, 100.0, 80.0],
                 ("postures", "mot"): {"file": "motion.mot", "columns": MOT_COLUMNS},
                 ("postures", "mot", "file"): "motion.mot", ("postures", "mot", "columns"): MOT_COLUMNS},
    "load": {("load", "kind"): "moments", ("load", "units"): "N*mm", ("load", "moments"): MOMENTS,
             ("load", "force"): [0.0, 1.0]},
    "model": _model_keys(),
    "solver": {("solver", "method"): "alternating", ("solver", "qp_solver"): "CLARABEL",
               ("solver", "tolerance"): 1e-8, ("solver", "max_iterations"): 200, ("solver", "starts"): 2,
               ("solver", "seed"): 0},
}
#: Keys no table takes (the last a likely slip for ``geometry``).
UNKNOWN_KEYS = [("frobnicate",), ("postures", "angle"), ("postures", "trajectory", "steps"), ("load", "moment"),
                ("model", "finger"), ("model", "geometri"), ("model", "fmax", "ED"),
                ("model", "moment_arms", "FDP/MCP2"), ("model", "moment_arms", "FDP/DIP", "r"), ("solver", "iters")]

#: The words of every enumerated value, tried at every string key.
WORDS = ["rad", "deg", "N*m", "N*mm", "N*cm", "moments", "gravity", "fingertip", "closing_opening", "alternating",
         "lifted", "slsqp", "ipopt", "CLARABEL", "OSQP", "SCS", "law", "myohand", "bowstring", "constant",
         "arms.csv", "zeros.csv", "motion.mot", "missing.csv", "sub", "p.toml", "", " ", "Table2", "x" * 300]
SCALES = [0.0, 1e-300, 1e-12, -1.0, 1e12, 1e20, 1e300]
ODD_NUMBERS = [0, -0.0, 1e-300, 1e-12, -1e-12, 1e20, 1e300, -1, -1e300, 2**31, 2**63 - 1, -(2**63),
               math.nan, math.inf, -math.inf]
WRONG_TYPES = ["", "x", "1.5", True, False, [], [1.0], [[1.0]], {}, {"x": 1}]


def scaled(value, factor):
    """``value`` with every number in it multiplied by ``factor``."""
    if isinstance(value, bool) or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return value * factor
    if isinstance(value, list):
        return [scaled(v, factor) for v in value]
    return {k: scaled(v, factor) for k, v in value.items()}


def hostile(valid) -> st.SearchStrategy:
    """Values for a key whose valid value is ``valid``: itself, scaled to zero, tiny,
    huge or negative, odd numbers, the wrong type, left out; for a list also an element
    changed, cut short or lengthened; for a table also one entry changed or left out."""
    kinds = [st.just(valid), st.sampled_from(ODD_NUMBERS + WRONG_TYPES + [DELETE]),
             st.sampled_from(SCALES).map(lambda f: scaled(valid, f))]
    if isinstance(valid, (int, float)) and not isinstance(valid, bool):
        kinds += [st.floats(), st.integers(-(2**63), 2**63 - 1)]
    if isinstance(valid, str):
        kinds += [st.sampled_from(WORDS), st.text(max_size=12)]
    if isinstance(valid, list) and valid:
        kinds += [st.integers(0, len(valid) - 1).flatmap(lambda i: hostile(valid[i]).map(
                      lambda v: [*valid[:i], *([] if v is DELETE else [v]), *valid[i + 1:]])),
                  st.integers(0, len(valid) + 1).map(lambda k: (valid * 2)[:k])]
    if isinstance(valid, dict) and valid:
        kinds += [st.sampled_from(sorted(valid)).flatmap(
            lambda k: hostile(valid[k]).map(lambda v: {**{a: b for a, b in valid.items() if a != k},
                                                       **({} if v is DELETE else {k: v})}))]
    return st.one_of(kinds)


@st.composite
def key_changes(draw) -> tuple[tuple, object]:
    """One key of one table (or an unknown key) and a hostile value for it."""
    table = draw(st.sampled_from([*KEYS, "unknown"]))
    if table == "unknown":
        return draw(st.sampled_from(UNKNOWN_KEYS)), draw(st.sampled_from([1.0, "x", {}]))
    path = draw(st.sampled_from(sorted(KEYS[table], key=str)))
    edges = range_edges(path)
    return path, draw(st.sampled_from(edges) if edges and draw(st.booleans()) else hostile(KEYS[table][path]))


def range_edges(path: tuple) -> list[float]:
    """The extremes a ``[model]`` number may take inside its physical range (and just outside)."""
    rng = PHYSICAL_RANGES.get(path[1]) if path[0] == "model" and len(path) > 1 else None
    if rng is None:
        return []
    hi = [1e3, 1e4, 1e300] if math.isinf(rng.hi) else [rng.hi, rng.hi * (1 + 1e-12)]
    lo = [1e-300, 1e-12, rng.lo] if rng.lo == 0 else [rng.lo, rng.lo * (1 - 1e-12)]
    return lo + hi


#: Files that are not a problem at all.
NOT_PROBLEMS = ["", "\n", "name = ", "[postures\n", "\ufeffname = \"x\"\n", "name = \"x\"\n[[postures]]\n",
                'name = "x"\nname = "y"\n', "x" * 10000]


@st.composite
def problem_files(draw) -> str:
    """A small valid problem with one to three keys changed (or, now and then, a file
    that is no problem at all)."""
    if draw(st.integers(0, 19)) == 0:
        return draw(st.sampled_from(NOT_PROBLEMS))
    doc = copy.deepcopy(draw(st.sampled_from(BASES)))
    for path, value in draw(st.lists(key_changes(), min_size=1, max_size=3)):
        set_key(doc, path, value)
    assume(not much_work(doc))
    return toml_text(doc)


def much_work(doc: dict) -> bool:
    """Whether the problem asks for a long run (many postures or starts): that takes long
    by right, it is no fault."""
    def number(*path):
        value = doc
        for key in path:
            value = value.get(key) if isinstance(value, dict) else None
        return value if isinstance(value, (int, float)) and not isinstance(value, bool) else 0
    return number("postures", "trajectory", "n") > 50 or number("solver", "starts") > 20


#: What is run on a drawn problem file (``p.toml``).
SOLVE = ["solve", "p.toml", "--json", "out.json", "--csv", "out.csv"]
REPORT = ["report", "p.toml", "--out", "rep", "--quiet"]
PROBLEM_COMMANDS = [SOLVE, SOLVE, ["solve", "p.toml", "--json", "-", "--quiet"],
                    ["validate", "p.toml", "--json", "o.json"],
                    ["solve", "p.toml", "--method", "lifted", "--json", "out.json"],
                    ["solve", "p.toml", "--method", "slsqp", "--json", "out.json"], REPORT]

# --------------------------------------------------------------------------- command lines

FLAG = object()  # an option without a value
INTS = ["0", "1", "2", "-1", "2147483648", "9223372036854775808", "1.5", "nan", "x", ""]
COUNTS = ["0", "1", "2", "-1", "1.5", "x", ""]  # amounts of work: never huge (that is a long run, not a fault)
FLOATS = ["0", "-1", "1e-300", "1e-8", "1", "1e300", "nan", "inf", "-inf", "x", ""]
METHODS = ["alternating", "lifted", "slsqp", "ipopt", "SLSQP", "nonsense", "", "-"]
QP_SOLVERS = ["CLARABEL", "OSQP", "clarabel", "SCS", "ECOS", "HIGHS", "nonsense", "", "-"]
OUT_FILES = ["out.json", "out.csv", "-", "sub", "sub/keep.txt", "missing/out.json", "p.toml", "", "link.json",
             "fifo", "null", "x" * 300]
OUT_FOLDERS = ["outdir", "sub", "p.toml", "missing/deeper/out", "-", "link.json", "x" * 300]
INPUTS = ["p.toml", "p.toml", "p.toml", "other.toml", "bad.toml", "missing.toml", "sub", "-", "", "link.json",
          "motion.mot"]
SCHEDULERS = ["tcp://127.0.0.1:1", "SILENT", "nonsense", "", "tcp://[::1]:99999", "inproc://x"]
WORKERS = ["0", "0", "0", "1", "-1", "x", "1.5"]  # never many: each is a process
TIMEOUTS = ["0", "-1", "0.5", "2", "nan", "inf", "x"]
VARY = ["fmax=20%", "fmax=0", "fmax=-5%", "fmax=nan", "fmax=inf", "moment_arms=1e20%", "l0=1e-300",
        "nonsense=10%", "", "fmax", "fmax=20%,fmax=30%", "segment_mass=10%,segment_length=10%"]
TOLERANCES = ["1e-8", "1e-8,1e-12", "0", "-1", "nan", "inf", "x", "", ","]
STARTS = ["warm", "cold", "warm,cold", "hot", "", ","]
METHOD_LISTS = ["alternating", "lifted", "slsqp", "slsqp,slsqp", "alternating,lifted", "ipopt", "nonsense", "", ","]
QP_LISTS = ["CLARABEL", "CLARABEL,OSQP", "OSQP,OSQP", "nonsense", "", ","]

#: Every option of every command, with the values drawn for it. Compare and sweep always
#: get a cheap --methods / --qp-solvers / --workers unless another value is drawn.
OPTIONS: dict[str, dict[str, list]] = {
    "validate": {"--json": OUT_FILES},
    "solve": {"--method": METHODS, "--qp-solver": QP_SOLVERS, "--tolerance": FLOATS, "--max-iterations": INTS,
              "--starts": COUNTS, "--seed": INTS, "--json": OUT_FILES, "--csv": OUT_FILES, "--trace": OUT_FILES,
              "--no-certify": [FLAG], "--quiet": [FLAG], "--chunk-size": INTS, "--scheduler": SCHEDULERS,
              "--workers": WORKERS, "--connect-timeout": TIMEOUTS},
    "report": {"--out": OUT_FOLDERS, "--method": METHODS, "--qp-solver": QP_SOLVERS,
               "--emg": ["missing.csv", "sub", "arms.csv", "p.toml", "-"], "--mvc": ["missing.csv", "arms.csv", "-"],
               "--beside": INPUTS, "--quiet": [FLAG]},
    "compare": {"--methods": METHOD_LISTS, "--qp-solvers": QP_LISTS, "--tolerances": TOLERANCES, "--starts": STARTS,
                "--time-limit": FLOATS, "--out": OUT_FOLDERS, "--quiet": [FLAG]},
    "explain": {"--posture": INTS, "--qp-solver": QP_SOLVERS, "--html": OUT_FILES},
    "sweep": {"--samples": COUNTS, "--vary": VARY, "--seed": INTS, "--out": OUT_FOLDERS, "--scheduler": SCHEDULERS,
              "--workers": WORKERS, "--connect-timeout": TIMEOUTS, "--quiet": [FLAG]},
}
#: Given unless drawn otherwise (required, or cheap in place of a costly default).
USUALLY = {("report", "--out"): "outdir", ("compare", "--out"): "outdir", ("sweep", "--out"): "outdir",
           ("sweep", "--samples"): "1", ("sweep", "--workers"): "0", ("compare", "--methods"): "alternating",
           ("compare", "--qp-solvers"): "CLARABEL", ("compare", "--starts"): "warm"}


@st.composite
def command_lines(draw) -> list[str]:
    """A command with its inputs and a drawn subset of its options, each with a drawn value."""
    command = draw(st.sampled_from(["validate", "solve", "solve", "solve", "report", "compare", "explain", "sweep"]))
    inputs = st.one_of(st.just("p.toml"), st.sampled_from(INPUTS))  # mostly the valid problem
    problems = draw(st.lists(inputs, min_size=1, max_size=2 if command == "compare" else 1))
    argv = [command, *problems]
    for option, values in OPTIONS[command].items():
        if draw(st.sampled_from([False, False, False, True])):  # drawn: one time in four
            value = draw(st.sampled_from(values))
            argv += [option] if value is FLAG else [option, value]
        elif (command, option) in USUALLY and draw(st.sampled_from([True] * 9 + [False])):
            argv += [option, USUALLY[command, option]]
    return argv

# --------------------------------------------------------------------------- running one


def write_inputs(cwd: Path, problem: str) -> None:
    """The folder a run starts in: the problem ``p.toml`` and what options may name."""
    (cwd / "p.toml").write_text(problem, encoding="utf-8")
    (cwd / "other.toml").write_text(table2({"model.fmax.LU": 12.0}), encoding="utf-8")
    (cwd / "bad.toml").write_text('name = "Bad"\n', encoding="utf-8")
    rows = "".join(f"{0.1 * k:.1f}\t" + "\t".join(f"{v:g}" for v in a) + "\n" for k, a in enumerate(ANGLES))
    (cwd / "motion.mot").write_text("motion\nversion=1\nnRows=3\nnColumns=4\ninDegrees=no\nendheader\n"
                                    "time\t" + "\t".join(MOT_COLUMNS) + "\n" + rows, encoding="utf-8")
    for name, arm in (("arms.csv", "0.005"), ("zeros.csv", "0")):
        (cwd / name).write_text(",".join(MOMENT_ARMS) + "\n" + (",".join([arm] * 13) + "\n") * 3, encoding="utf-8")
    (cwd / "sub").mkdir()
    (cwd / "sub" / "keep.txt").write_text("not an output\n", encoding="utf-8")
    (cwd / "target.json").write_text("{}\n", encoding="utf-8")
    (cwd / "link.json").symlink_to("target.json")
    os.mkfifo(cwd / "fifo")
    with contextlib.suppress(PermissionError):  # a device like /dev/null, inside the folder (root only)
        os.mknod(cwd / "null", 0o666 | stat.S_IFCHR, os.makedev(1, 3))


def snapshot(root: Path) -> dict[str, tuple]:
    """Every file, symlink, FIFO and device under ``root``: kind, mtime and content."""
    entries = {}
    for folder, dirs, files in os.walk(root):
        for name in files + [d for d in dirs if os.path.islink(os.path.join(folder, d))]:
            path = os.path.join(folder, name)
            info = os.lstat(path)
            kind = stat.S_IFMT(info.st_mode)
            if stat.S_ISREG(info.st_mode):
                with open(path, "rb") as fh:
                    content = hashlib.file_digest(fh, "sha256").hexdigest()
            else:
                content = os.readlink(path) if stat.S_ISLNK(info.st_mode) else None
            entries[os.path.relpath(path, root)] = (kind, info.st_mtime_ns, content)
    return entries


def leftovers(root: Path) -> list[str]:
    """Half-written files and staging folders under ``root``."""
    return [os.path.relpath(os.path.join(folder, n), root) for folder, dirs, files in os.walk(root)
            for n in files + dirs if n.endswith("-partial") or n.startswith(".relaxfinger-")]


class FifoReader(threading.Thread):
    """Reads whatever is written to a FIFO while a run goes on (its read end is open, so
    a writer is never blocked)."""

    def __init__(self, path: Path):
        super().__init__(daemon=True)
        self.fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        self.data, self.stopped = bytearray(), threading.Event()
        self.start()

    def run(self) -> None:
        while not self.stopped.is_set():
            if select.select([self.fd], [], [], 0.1)[0] and not self._read():
                time.sleep(0.05)  # no writer now

    def _read(self) -> bool:
        try:
            chunk = os.read(self.fd, 1 << 16)
        except BlockingIOError:
            return False
        self.data += chunk
        return bool(chunk)

    def finish(self) -> bytes:
        self.stopped.set()
        self.join()
        while self._read():
            pass
        os.close(self.fd)
        return bytes(self.data)


@dataclass
class Outcome:
    code: int | None  # None: still running at the time limit (then killed)
    out: str
    err: str
    seconds: float
    stray_processes: bool


def group_ended(pgid: int, seconds: float) -> bool:
    """Whether every process of the group ``pgid`` ends within ``seconds`` (else they are killed)."""
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            os.killpg(pgid, 0)
            time.sleep(0.1)
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        return True
    return False


def relaxfinger(argv: list[str], cwd: Path, home: Path, limit: float, send: tuple | None = None) -> Outcome:
    """Run ``python -m relaxfinger ARGV`` in ``cwd`` in a process group of its own, at most
    ``limit`` seconds; with ``send`` = (signal, delay, pattern) signal the group ``delay``
    seconds after a file or folder matching ``pattern`` appears in ``cwd``."""
    env = {k: v for k, v in os.environ.items() if k != "RELAXFINGER_TRACEBACK"} | {"HOME": str(home)}
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "relaxfinger", *argv], cwd=cwd, env=env, text=True,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    if send:
        threading.Thread(target=_signal_when, args=(proc, cwd, *send), daemon=True).start()
    try:
        out, err = proc.communicate(timeout=limit)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        code = None
    return Outcome(code, out, err, time.monotonic() - t0, not group_ended(proc.pid, 10.0))


def _signal_when(proc: subprocess.Popen, cwd: Path, sig: int, delay: float, pattern: str) -> None:
    """Signal ``proc``'s group ``delay`` s after ``pattern`` matches in ``cwd`` (if it still runs)."""
    while proc.poll() is None and not any(cwd.glob(pattern)):
        time.sleep(0.02)
    time.sleep(delay)
    if proc.poll() is None:
        os.killpg(proc.pid, sig)

# --------------------------------------------------------------------------- the contract


def strict_json(text: str, where: str):
    """The document ``text`` (from ``where``), refusing NaN and Infinity as strict parsers do."""
    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")
    try:
        return json.loads(text, parse_constant=refuse)
    except ValueError as exc:
        raise AssertionError(f"{where}: not a strict JSON document: {exc}") from None


FILE_OPTIONS = {"--json": "json", "--trace": "json", "--csv": "csv", "--html": "html"}
PYTHON_WARNING = re.compile(r"^.*:\d+: \w*Warning: ", re.M)
UNKNOWN = re.compile(r": (\S+): unknown [^;]*; expected one of (.*?)(?: \(did you mean [^)]*\))?$", re.M)


def named_outputs(argv: list[str]) -> tuple[dict[str, str], list[str]]:
    """The files the command line names as outputs (path: kind) and its output folders."""
    files, folders = {}, []
    for option, value in zip(argv, argv[1:], strict=False):
        if option in FILE_OPTIONS:
            files[value] = FILE_OPTIONS[option]
        elif option == "--out":
            folders.append(value)
    return files, folders


def inputs_of(argv: list[str]) -> list[str]:
    """The files the command line reads: its problems, --beside, --emg and --mvc."""
    positional = next((i for i, a in enumerate(argv[1:], 1) if a.startswith("--")), len(argv))
    named = [v for o, v in zip(argv, argv[1:], strict=False) if o in ("--beside", "--emg", "--mvc")]
    return argv[1:positional] + named


def clashing(argv: list[str], cwd: Path) -> list[str]:
    """Paths named as two outputs, or as an input and an output (``-`` as two outputs)."""
    outputs = [v for o, v in zip(argv, argv[1:], strict=False) if o in FILE_OPTIONS or o == "--out"]
    real = [v if v == "-" else os.path.realpath(cwd / v) for v in outputs]
    read = {os.path.realpath(cwd / v) for v in inputs_of(argv) if v not in ("", "-")}
    return sorted({v for v, r in zip(outputs, real, strict=True) if real.count(r) > 1 or r in read})


def is_output(rel: str, cwd: Path, files: dict[str, str], folders: list[str]) -> bool:
    """Whether ``rel`` (relative to ``cwd``) is a named output, its target, or in an output folder."""
    def forms(given):
        return {os.path.relpath(os.path.abspath(cwd / given), cwd), os.path.relpath(os.path.realpath(cwd / given), cwd)}
    if any(rel in forms(f) for f in files if f != "-"):
        return True
    return any(rel == d or rel.startswith(d.rstrip("/") + "/") or d == "." for f in folders for d in forms(f))


#: Every key each table accepts, for the lists of ``unknown key`` errors.
ACCEPTED: dict[str, set[str]] = {}
for _path in (path for table in KEYS.values() for path in table):
    for _i, _key in enumerate(_path):
        ACCEPTED.setdefault(".".join(_path[:_i]), set()).add(_key)


def check_unknown_key_lists(err: str) -> None:
    """An ``unknown key`` error lists every key its table accepts."""
    for key, listed in UNKNOWN.findall(err):
        table = key.rpartition(".")[0]
        if table in ACCEPTED:
            missing = ACCEPTED[table] - {name.strip() for name in listed.split(",")}
            assert not missing, f"the list of accepted keys of [{table or 'top level'}] leaves out {sorted(missing)}"


def check_result_document(doc, certified: bool) -> None:
    """A posture is ``optimal`` with a proven bound, or with the reason there is none."""
    postures = doc.get("postures") if isinstance(doc, dict) else None
    for p in postures if isinstance(postures, list) and certified else []:
        if not isinstance(p, dict) or p.get("status") != "optimal":
            continue
        cert = p.get("certificate") or {}
        assert p.get("lower_bound") is not None or cert.get("reason"), \
            f"posture {p.get('index')} is optimal without a bound or a reason: certificate {cert}"


def check_documents(argv, cwd: Path, outcome: Outcome, fifo_data: bytes | None) -> None:
    """Exit 0 or 1: every JSON document asked for is there and strict, the CSV too."""
    files, folders = named_outputs(argv)
    certified = "--no-certify" not in argv and argv[0] in ("solve", "report")
    for name, kind in files.items():
        if name == "-":
            text = outcome.out
        elif name == "fifo" and fifo_data is not None and stat.S_ISFIFO(os.lstat(cwd / name).st_mode):
            text = fifo_data.decode()
        elif name == "null":
            continue
        else:
            assert (cwd / name).is_file(), f"{name}: asked for, not written"
            text = (cwd / name).read_text(encoding="utf-8")
        if kind == "json":
            check_result_document(strict_json(text, name), certified)
        elif kind == "csv":
            assert text.startswith("posture,muscle,quantity,value\n"), f"{name}: not the tidy CSV"
    for folder in folders:
        for doc in sorted((cwd / folder).rglob("*.json")):
            check_result_document(strict_json(doc.read_text(encoding="utf-8"), str(doc.relative_to(cwd))), certified)


def changes(before: dict, after: dict) -> list[str]:
    return sorted(p for p in before.keys() | after.keys() if before.get(p) != after.get(p))


def not_outputs(paths: list[str], cwd: Path, argv: list[str]) -> list[str]:
    files, folders = named_outputs(argv)
    return [p for p in paths if not is_output(p, cwd, files, folders)]


def check_contract(argv: list[str], cwd: Path, before: dict, outcome: Outcome, fifo_data: bytes | None) -> None:
    after = snapshot(cwd)
    files, _ = named_outputs(argv)
    err = outcome.err
    assert outcome.code is not None, f"still running after {outcome.seconds:.0f} s: {err[-600:]}"
    assert not outcome.stray_processes, "processes of the run still ran after it ended"
    assert "Traceback" not in err, err[-2000:]
    assert "internal error" not in err, err
    assert not PYTHON_WARNING.search(err), f"a Python warning reached the user: {PYTHON_WARNING.search(err)[0]}"
    assert outcome.code in (0, 1, 2), f"exit status {outcome.code}: {err[-600:]}"
    assert not leftovers(cwd), f"left behind: {leftovers(cwd)}"
    changed = changes(before, after)
    assert not not_outputs(changed, cwd, argv), f"changed, not an output: {not_outputs(changed, cwd, argv)}"
    for name in files:
        if name in before and name in after:
            assert before[name][0] == after[name][0], f"{name}: a {stat.filemode(before[name][0])[0]!r} " \
                f"node was replaced by a {stat.filemode(after[name][0])[0]!r} one"
    check_unknown_key_lists(err)
    assert outcome.code == 2 or not clashing(argv, cwd), \
        f"not refused: {clashing(argv, cwd)} named as two outputs, or as an input and an output"
    if outcome.code == 2:
        assert len(err.splitlines()) == 1 and err.startswith("relaxfinger: error: "), f"not one error line: {err!r}"
        assert not changed, f"refused, but wrote {changed}"
        assert outcome.out == "", f"refused, but wrote to stdout: {outcome.out[:200]!r}"
    elif outcome.code == 1 and not_carried_out(err):
        # the run could not be carried out (a scheduler that cannot be reached): one line,
        # and nothing written
        assert not changed, f"not carried out, but wrote {changed}"
    else:
        check_documents(argv, cwd, outcome, fifo_data)


def not_carried_out(err: str) -> bool:
    """Whether ``err`` says, in one line, that the run could not be carried out (exit 1
    without documents) rather than that it ran and some posture has no answer."""
    lines = err.splitlines()
    return len(lines) == 1 and lines[0].startswith("relaxfinger: error: ") and "the Dask scheduler at" in lines[0]


#: Seconds a command may take on these small problems before it counts as hanging (on a
#: busy 2-core machine a report takes about 75 s).
LIMITS = {"validate": 60, "solve": 120, "report": 300, "compare": 300, "explain": 300, "sweep": 300}


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> Path:
    """The user's home (one for all runs: matplotlib's font cache is built once)."""
    return tmp_path_factory.mktemp("home")


@pytest.fixture(scope="module")
def silent_scheduler():
    """A port that accepts connections and never answers (a dead remote behind a tunnel)."""
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(64)
        yield f"tcp://127.0.0.1:{listener.getsockname()[1]}"


def run_and_check(argv: list[str], problem: str, home: Path, silent: str = "tcp://127.0.0.1:1") -> None:
    """Run the command line on ``problem`` in a fresh folder and check the contract."""
    argv = [silent if a == "SILENT" else a for a in argv]
    with tempfile.TemporaryDirectory(prefix="hostile-") as tmp:
        cwd = Path(tmp)
        write_inputs(cwd, problem)
        before = snapshot(cwd)
        fifo = FifoReader(cwd / "fifo") if "fifo" in argv else None
        limit = LIMITS.get(argv[0], 60) if silent not in argv else 60 + _connect_wait(argv)
        outcome = relaxfinger(argv, cwd, home, limit)
        check_contract(argv, cwd, before, outcome, fifo.finish() if fifo else None)


def _connect_wait(argv: list[str]) -> float:
    """How long --connect-timeout lets a run wait for a scheduler that never answers
    (twice: the scheduler, then a first worker)."""
    try:
        wait = float(argv[argv.index("--connect-timeout") + 1])
    except (ValueError, IndexError):
        wait = 10.0  # the default
    return 2 * wait if math.isfinite(wait) and wait > 0 else 0.0


#: Each example is a process of a few seconds: no shrinking (a failure is shown as drawn).
FAST = settings(max_examples=8, deadline=None, derandomize=True, database=None,
                phases=[Phase.explicit, Phase.generate],
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])
THOROUGH = settings(FAST, max_examples=12)

# --------------------------------------------------------------------------- the properties


@FAST
@given(problem=problem_files(), command=st.sampled_from(PROBLEM_COMMANDS[:-1]))
def test_a_hostile_problem_file_ends_cleanly(home, problem, command):
    run_and_check(command, problem, home)


@pytest.mark.slow
@THOROUGH
@given(problem=problem_files(), command=st.sampled_from(PROBLEM_COMMANDS))
# one posture of tiny moments beside two ordinary ones; the same through gravity and the masses
@example(problem=table2({"load.moments": [[1, 2, 3], [0, 0, 1e-11], [0.5, 0.35, 0.15]]}), command=SOLVE)
@example(problem=toml_text({**base_problem("gravity", 2), "model": {"gravity": 1e-11}}), command=SOLVE)
@example(problem=toml_text({**base_problem("gravity", 2),
                            "model": {"segment_mass": dict.fromkeys(SEGMENTS, 1e-12)}}), command=SOLVE)
# moments of 1e20 N·m: the documents carry null, never NaN
@example(problem=table2({"load.units": "N*m", "load.moments": [1e20, 1e20, 1e20]}), command=SOLVE)
@example(problem=table2({"load.units": "N*m", "load.moments": [1e20, 1e20, 1e20]}, n=1), command=REPORT)
# passive laws steep or huge enough to overflow
@example(problem=table2({"model.passive_b2": 1000.0}), command=SOLVE)
@example(problem=table2({"model.passive_b2": 1e4}), command=SOLVE)
@example(problem=table2({"model.passive_b1": 1e300}), command=SOLVE)
@example(problem=table2({"model.passive_b2": 1e300}), command=SOLVE)
# accepted by validate, then crashing the solve
@example(problem=table2({"model.strain_max": 1e-12}), command=SOLVE)
@example(problem=table2({"model.moment_arms.table": "zeros.csv"}), command=SOLVE)
# moment-arm laws outside the contract's range (a negative or 70 mm arm), d ignored by a constant law
@example(problem=table2({"model.moment_arms.FDP/DIP": {"h": 0.001, "d": -0.01}}), command=SOLVE)
@example(problem=table2({"model.moment_arms.FDP/DIP": {"h": 0.05, "d": 0.05}}), command=SOLVE)
@example(problem=table2({"model.moment_arms.TE/DIP": {"h": 0.004, "d": 0.003, "law": "constant"}}), command=SOLVE)
# a name whose files are too long for the file system, found only when the report is written
@example(problem=table2({"name": "x" * 300}, n=1), command=REPORT)
# mistyped [model] keys: the list of what is accepted names geometry
@example(problem=table2({"model.finger": "index"}), command=SOLVE)
@example(problem=table2({"model.geometri": "myohand"}), command=SOLVE)
# MyoHand's geometry leaves no MUJOCO_LOG.TXT in the user's folder
@example(problem=table2({"model.geometry": "myohand", "postures.angles": [[0.3, 0.5, 0.4]],
                         "load.moments": MOMENTS[0]}), command=SOLVE)
def test_a_hostile_problem_file_ends_cleanly_thoroughly(home, problem, command):
    run_and_check(command, problem, home)


@FAST
@given(argv=command_lines())
def test_a_hostile_command_line_ends_cleanly(home, silent_scheduler, argv):
    run_and_check(argv, table2(), home, silent_scheduler)


@pytest.mark.slow
@THOROUGH
@given(argv=command_lines())
# a scheduler that accepts connections and never answers
@example(argv=["solve", "p.toml", "--scheduler", "SILENT", "--connect-timeout", "3", "--json", "out.json"])
@example(argv=["sweep", "p.toml", "--samples", "1", "--out", "outdir", "--scheduler", "SILENT",
               "--connect-timeout", "3"])
# outputs that are a symlink, a FIFO or a device: written through or refused, never replaced
@example(argv=["solve", "p.toml", "--json", "link.json"])
@example(argv=["solve", "p.toml", "--json", "fifo"])
@example(argv=["solve", "p.toml", "--csv", "null", "--json", "out.json"])
# the same path twice, or the input as an output
@example(argv=["solve", "p.toml", "--json", "out.json", "--csv", "out.json"])
@example(argv=["solve", "p.toml", "--json", "out.json", "--trace", "out.json"])
@example(argv=["solve", "p.toml", "--json", "p.toml"])
# two documents on standard output
@example(argv=["solve", "p.toml", "--json", "-", "--trace", "-"])
@example(argv=["solve", "p.toml", "--csv", "-", "--trace", "-"])
# an iteration limit beyond a C int
@example(argv=["solve", "p.toml", "--method", "slsqp", "--max-iterations", "2147483648", "--json", "out.json"])
@example(argv=["solve", "p.toml", "--method", "ipopt", "--max-iterations", "2147483648", "--json", "out.json"])
# one method twice
@example(argv=["compare", "p.toml", "--methods", "slsqp,slsqp", "--out", "outdir"])
def test_a_hostile_command_line_ends_cleanly_thoroughly(home, silent_scheduler, argv):
    run_and_check(argv, table2(), home, silent_scheduler)


# --------------------------------------------------------------------------- signals

SIX_POSTURES = toml_text({"name": "six", "postures": {"trajectory": {"kind": "closing_opening", "n": 6}}})
SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]
#: A solve of six chunks, signalled once its first half-written output appears.
CHUNKED_SOLVE = (["solve", "p.toml", "--chunk-size", "1", "--json", "r.json", "--csv", "r.csv", "--quiet"],
                 ".*-partial")
#: A report, signalled once its staging folder appears.
STAGED_REPORT = (["report", "p.toml", "--out", "rep", "--quiet"], ".relaxfinger-*")


def check_stopped_run(run: tuple[list[str], str], sig: int, delay: float, home: Path) -> None:
    """Signal the run's process group ``delay`` s into its writing: nothing half-written
    is left, no other file changed, and each output is either absent or complete."""
    argv, pattern = run
    with tempfile.TemporaryDirectory(prefix="hostile-") as tmp:
        cwd = Path(tmp)
        write_inputs(cwd, SIX_POSTURES)
        before = snapshot(cwd)
        outcome = relaxfinger(argv, cwd, home, LIMITS[argv[0]], send=(sig, delay, pattern))
        name = signal.Signals(sig).name
        assert outcome.code is not None, f"still running after {name}"
        assert not outcome.stray_processes, "processes of the run still ran after it ended"
        assert "Traceback" not in outcome.err and "internal error" not in outcome.err, outcome.err[-2000:]
        assert not leftovers(cwd), f"left behind after {name} {delay:.2f} s into the writing: {leftovers(cwd)}"
        assert not not_outputs(changes(before, snapshot(cwd)), cwd, argv), "a file that is not an output changed"
        if (cwd / "r.json").exists():
            assert len(strict_json((cwd / "r.json").read_text(encoding="utf-8"), "r.json")["postures"]) == 6
        if (cwd / "r.csv").exists():
            assert (cwd / "r.csv").read_text(encoding="utf-8").splitlines()[-1].startswith("5,"), "r.csv: cut short"
        for doc in (cwd / "rep").glob("*.json"):
            strict_json(doc.read_text(encoding="utf-8"), doc.name)


@settings(FAST, max_examples=3)
@given(sig=st.sampled_from(SIGNALS), delay=st.floats(0.0, 1.0))
def test_a_signal_leaves_no_half_written_output(home, sig, delay):
    check_stopped_run(CHUNKED_SOLVE, sig, delay, home)


@pytest.mark.slow
@settings(FAST, max_examples=8)
@given(run=st.sampled_from([CHUNKED_SOLVE, STAGED_REPORT]), sig=st.sampled_from(SIGNALS), delay=st.floats(0.0, 1.0))
@example(run=CHUNKED_SOLVE, sig=signal.SIGINT, delay=0.0)  # while the outputs are being opened
@example(run=CHUNKED_SOLVE, sig=signal.SIGTERM, delay=0.2)
@example(run=CHUNKED_SOLVE, sig=signal.SIGHUP, delay=0.2)
@example(run=STAGED_REPORT, sig=signal.SIGTERM, delay=0.5)
@example(run=STAGED_REPORT, sig=signal.SIGHUP, delay=0.5)
def test_a_signal_leaves_no_half_written_output_thoroughly(home, run, sig, delay):
    check_stopped_run(run, sig, delay, home)
