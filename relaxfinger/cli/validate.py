"""``relaxfinger validate``: parse and check a problem file, and show its postures."""

from __future__ import annotations

import argparse
import math

from ..io.problem import Problem, load_problem
from ..model.params import JOINTS, MOMENT_ARM_JOINT, MOMENT_ARMS
from .common import (
    EXIT_OK,
    PROBLEM_INPUT,
    SHOW_ALL_UP_TO,
    SHOW_HEAD,
    SHOW_TAIL,
    Command,
    human_stream,
    json_argument,
    problem_argument,
    write_json,
)

_MEXT_HEADER = "M_ext/N\u00b7mm"

_VALIDATE_DESCRIPTION = """\
Parse and check a problem file without solving it. Prints, for each posture, the joint
angles (deg and rad), the external moments M_ext (N*mm; flexing positive) and the 13
moment arms (mm) at that posture, then any warnings (angles outside the usual range of
motion; bowstring moment arms past their peak, where the law is an extrapolation). A
number outside its physical range is an error naming the likely unit slip
(docs/model.md §10). Exit status 0 if the file is valid, 2 otherwise (with a one-line
message naming the file and the offending key).

examples:
  relaxfinger validate problems/table2.toml
  relaxfinger validate problems/closing_opening.toml --json closing.json
  relaxfinger validate problems/table2.toml --json - | python -m json.tool
"""


def _validate_arguments(p: argparse.ArgumentParser) -> None:
    problem_argument(p)
    json_argument(p, "the validated postures")


def _fmt_num(v: float, width: int, prec: int) -> str:
    return f"{v:{width}.{prec}f}"


def format_problem(problem: Problem) -> str:
    """The readable summary ``validate`` prints: one small table per posture."""
    lines = []
    title = f"problem {problem.name}"
    if problem.description:
        title += f" \u2014 {problem.description}"
    lines.append(title)
    lines.append(f"  file: {problem.path}  (sha256 {problem.sha256[:12]}\u2026)")
    load = {"moments": "external moments as given",
            "gravity": "segment weights (palm down, metacarpal horizontal)",
            "fingertip": "segment weights + fingertip force"}[problem.load_kind]
    lines.append(f"  postures: {problem.n}   load: {problem.load_kind} ({load})")
    lines.append(f"  geometry: {problem.geometry.describe()}")
    if problem.solver:
        lines.append("  solver: " + ", ".join(f"{k} = {v}" for k, v in problem.solver.items()))
    lines.append("")

    arms = problem.moment_arms_m * 1e3  # mm
    if problem.n <= SHOW_ALL_UP_TO:
        shown = list(range(problem.n))
        elided_after = None
    else:
        shown = list(range(SHOW_HEAD)) + list(range(problem.n - SHOW_TAIL, problem.n))
        elided_after = SHOW_HEAD - 1
    header = f"    {'joint':<5} {'angle/deg':>9} {'angle/rad':>9} {_MEXT_HEADER:>11}   moment arms/mm"
    for k in shown:
        extra = ""
        if problem.fingertip_force is not None:
            fx, fy = problem.fingertip_force[k]
            extra = f"   fingertip force fx = {fx:g} N, fy = {fy:g} N"
        lines.append(f"  posture {k}{extra}")
        lines.append(header)
        for j, joint in enumerate(JOINTS):
            deg = math.degrees(problem.theta[k, j])
            cells = [f"{MOMENT_ARMS[a].split('/')[0]} {arms[k, a]:.2f}"
                     for a in range(len(MOMENT_ARMS)) if MOMENT_ARM_JOINT[a] == j]
            lines.append(f"    {joint:<5} {_fmt_num(deg, 9, 2)} {_fmt_num(problem.theta[k, j], 9, 4)} "
                         f"{_fmt_num(problem.mext[k, j] * 1e3, 11, 3)}   " + "  ".join(cells))
        if k == elided_after:
            hidden = problem.n - SHOW_HEAD - SHOW_TAIL
            lines.append(f"  \u2026 {hidden} postures elided ({SHOW_HEAD}\u2013{problem.n - SHOW_TAIL - 1}; "
                         "--json OUT lists them all) \u2026")
    lines.append("")
    if problem.warnings:
        lines.append(f"warnings ({len(problem.warnings)}):")
        lines.extend(f"  - {w}" for w in problem.warnings)
    else:
        lines.append("warnings: none")
    lines.append(f"ok: {problem.path} is a valid problem with {problem.n} posture{'s' if problem.n != 1 else ''}")
    return "\n".join(lines) + "\n"


def _run_validate(args: argparse.Namespace) -> int:
    problem = load_problem(args.problem)
    if args.json is not None:
        write_json(problem.to_validate_json(), args.json)
    out = human_stream(args)
    out.write(format_problem(problem))
    out.flush()
    return EXIT_OK


COMMAND = Command(
    help="check a problem file and show its postures, loads and moment arms",
    description=_VALIDATE_DESCRIPTION,
    add_arguments=_validate_arguments,
    run=_run_validate,
    outputs=(("json", "--json", "file"),),
    inputs=(PROBLEM_INPUT,),
)
