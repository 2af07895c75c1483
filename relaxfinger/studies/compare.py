"""``relaxfinger compare``: every method × QP solver × tolerance × start on every posture
of some problems, judged by relaxfinger's own checks against the certified optimum.

Per run (one configuration on one problem) and posture: the status after
relaxfinger's validation (success = ``optimal``, whatever the solver said), the cost and
its relative gap to the certified optimum (the default pipeline with its certificate, run
once per problem as the reference), the largest equilibrium and Hill residuals, the
iterations, and the time measured (a failure's too). Per configuration: the success rate, the share at the certified
optimum (gap ≤ 1e-6), the shifted geometric mean of the time per posture (shift 10 ms,
failures counted at the time limit), and a Dolan–Moré performance profile over all
postures. Times per posture are the method's own where it solves posture by posture
(SLSQP, IPOPT) and the run's time shared equally where it solves all postures at once
(alternating, lifted). :func:`compare` returns a :class:`Comparison`, whose folder
:mod:`relaxfinger.render.compare_report` writes.
"""

from __future__ import annotations

import dataclasses
import os
import warnings

import numpy as np

from ..io.problem import load_problem
from ..io.stops import stop_behind
from ..methods import METHODS, QP_SOLVERS, installed_qp_solvers
from ..methods.base import AlternatingOptions, NlpOptions, Options
from ..methods.workspace import Workspace
from ..model.params import nearest
from ..pipeline import UsageError, solve

STARTS = ("warm", "cold")
#: Relative gap to the certified optimum within which a run counts as at the optimum.
AT_OPTIMUM = 1e-6
SHIFT_S = 0.010
#: CSV columns; the timing column is the last.
COLUMNS = ("problem", "posture", "method", "qp_solver", "tolerance", "start", "status", "success", "at_optimum",
           "cost", "reference_cost", "gap", "equilibrium_Nm", "hill_N", "iterations", "time_s")


@dataclasses.dataclass(frozen=True)
class Config:
    """One configuration: a method, its QP solver or tolerance, and its start."""

    method: str
    qp_solver: str | None
    tolerance: float | None
    start: str

    @property
    def label(self) -> str:
        """The configuration's name in the tables and figures: ``alternating CLARABEL warm``."""
        parts = [self.method]
        if self.qp_solver:
            parts.append(self.qp_solver)
        if self.tolerance is not None:
            parts.append(f"tol {self.tolerance:g}")
        if self.start != "none":
            parts.append(self.start)
        return " ".join(parts)


def _known(what: str, given, allowed, listed: str, form=str) -> None:
    """UsageError naming each of ``given`` whose ``form`` is not in ``allowed``, the
    list of ``allowed`` after ``listed``, and the name nearest the first of them."""
    unknown = [g for g in given if form(g) not in allowed]
    if unknown:
        raise UsageError(f"unknown {what} {', '.join(repr(g) for g in unknown)}; {listed}: {', '.join(allowed)}"
                         + nearest(unknown[0], tuple(allowed)))


def _once(what: str, given, shown) -> None:
    """UsageError where two of the values ``given`` are one configuration: their forms
    ``shown`` (as the labels print them) are equal, which would run one configuration
    twice and count its postures twice."""
    seen: dict = {}
    for value, form in zip(given, shown, strict=True):
        if form in seen:
            same = "" if str(seen[form]) == str(value) else f" ({seen[form]!r} and {value!r} are both {form})"
            raise UsageError(f"{what} {form} is given twice{same}; each configuration runs once")
        seen[form] = value


def configurations(methods, qp_names, tolerances, starts):
    """The configurations to run and the (name, reason) of those skipped. Raises
    UsageError for unknown names and for a method, QP solver, tolerance or start given
    twice (as its label prints it: QP solvers in capitals, tolerances to 6 digits)."""
    _known("method", methods, METHODS, "valid methods")
    _known("QP solver", qp_names, QP_SOLVERS, "known", form=str.upper)
    _known("start", starts, STARTS, "valid")
    _once("method", methods, methods)
    _once("QP solver", qp_names, [q.upper() for q in qp_names])
    _once("tolerance", tolerances, [f"{float(t):g}" for t in tolerances])
    _once("start", starts, starts)
    qp_names = [q.upper() for q in qp_names]
    installed = installed_qp_solvers()
    skipped = [(f"{m} {q}", "not installed") for m in methods if METHODS[m].qp_solver
               for q in qp_names if q not in installed]
    out = []
    for m in methods:
        spec = METHODS[m]
        try:
            spec.import_requirements()
        except ImportError as exc:
            if (stop := stop_behind(exc)) is not None:  # a stop during the import: not a missing package
                raise stop from None
            skipped.append((m, spec.missing))
            continue
        solvers = [q for q in qp_names if q in installed] if spec.qp_solver else [None]
        tols = [float(t) for t in tolerances] if spec.tolerance else [None]
        out += [Config(m, q, t, s) for q in solvers for t in tols for s in (starts if spec.starts else ["none"])]
    return out, skipped


def problem_labels(problem_paths, names) -> list[str]:
    """The name of each problem in the rows, from the paths as given and the problems'
    ``names``: its name, or its path where two problems share a name. Raises UsageError
    where one file is given twice (its postures would be counted twice)."""
    for i, path in enumerate(problem_paths):
        for earlier in problem_paths[:i]:
            if os.path.samefile(earlier, path):
                same = "is given twice" if str(earlier) == str(path) else f"and {earlier} are the same file"
                raise UsageError(f"problem {path} {same}; each problem runs once")
    names = list(names)
    labels = [str(p) if names.count(n) > 1 else n for p, n in zip(problem_paths, names, strict=True)]
    return labels if len(set(labels)) == len(labels) else [str(p) for p in problem_paths]


def run_comparison(problem_paths, configs, time_limit: float = 10.0, progress=None):
    """Run every configuration on every problem. Returns (rows: list of dict, one per
    run and posture; references: {problem: {"cost": [...], "lower_bound": [...]}}),
    each problem named as :func:`problem_labels` names it. ``time_s`` is the time
    measured, of a failure too; ``time_limit`` is what :func:`summary` counts a failure
    at, not part of the rows."""
    rows = []
    refs = {}
    problems = [load_problem(p) for p in problem_paths]
    for problem, label in zip(problems, problem_labels(problem_paths, [p.name for p in problems]), strict=True):
        # Every run gets a workspace of its own: its time includes building its stacks, as in a new process.
        ref = solve(problem, workspace=Workspace())  # the certified optimum: the default pipeline and its certificate
        ref_cost = np.array([p.cost if p.status == "optimal" else np.nan for p in ref.postures])
        refs[label] = {"cost": ref_cost.tolist(), "lower_bound": [p.lower_bound for p in ref.postures]}
        for cfg in configs:
            if progress:
                progress(f"{label}: {cfg.label}")
            opts = Options(warm_start=cfg.start != "cold",
                           alternating=AlternatingOptions(qp_solver=cfg.qp_solver or "CLARABEL"))
            if cfg.tolerance is not None:
                opts.nlp = NlpOptions(tolerance=cfg.tolerance)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = solve(problem, cfg.method, opts, certify=False, workspace=Workspace())
            n = len(res.postures)
            for k, p in enumerate(res.postures):
                t = p.time_s if p.time_s is not None else res.time_s / n
                ok = p.status == "optimal"
                with np.errstate(invalid="ignore", divide="ignore"):
                    gap = (p.cost - ref_cost[k]) / ref_cost[k] if ok and ref_cost[k] > 0 else (
                        0.0 if ok and ref_cost[k] == 0 and p.cost == 0 else float("nan"))
                rows.append({
                    "problem": label, "posture": k, "method": cfg.method, "qp_solver": cfg.qp_solver or "",
                    "tolerance": "" if cfg.tolerance is None else f"{cfg.tolerance:g}", "start": cfg.start,
                    "status": p.status, "success": ok,
                    "at_optimum": bool(ok and np.isfinite(gap) and gap <= AT_OPTIMUM),
                    "cost": p.cost if ok else float("nan"), "reference_cost": float(ref_cost[k]), "gap": float(gap),
                    "equilibrium_Nm": p.residuals.equilibrium_Nm, "hill_N": p.residuals.hill_N,
                    "iterations": p.iterations, "time_s": float(t),
                    "label": cfg.label})
    return rows, refs


def shifted_geometric_mean(times, shift: float = SHIFT_S) -> float:
    """exp(mean(log(t + shift))) − shift: a mean time in which no posture dominates."""
    t = np.asarray(times, dtype=float)
    return float(np.exp(np.mean(np.log(t + shift))) - shift)


def counted_time(row, time_limit: float) -> float:
    """The time a run counts for in the summary (s): its measured ``time_s``, at most
    ``time_limit``; a failure (or infeasible posture) at ``time_limit``."""
    return min(row["time_s"], time_limit) if row["success"] else time_limit


def summary(rows, time_limit: float):
    """Per configuration label: runs, success rate, share at the optimum, median and
    largest gap, largest residuals, shifted geometric mean time, mean iterations."""
    out = {}
    for label in dict.fromkeys(r["label"] for r in rows):
        rs = [r for r in rows if r["label"] == label]
        gaps = np.array([r["gap"] for r in rs if r["success"]])
        out[label] = {
            "postures": len(rs),
            "success_rate": float(np.mean([r["success"] for r in rs])),
            "at_optimum_rate": float(np.mean([r["at_optimum"] for r in rs])),
            "median_gap": float(np.median(gaps)) if gaps.size else float("nan"),
            "max_gap": float(np.max(gaps)) if gaps.size else float("nan"),
            "max_equilibrium_Nm": (float(max(r["equilibrium_Nm"] for r in rs if r["success"])) if gaps.size
                                   else float("nan")),
            "max_hill_N": float(max(r["hill_N"] for r in rs if r["success"])) if gaps.size else float("nan"),
            "sgm_time_ms": 1e3 * shifted_geometric_mean([counted_time(r, time_limit) for r in rs]),
            "mean_iterations": float(np.mean([r["iterations"] for r in rs])),
        }
    return out


@dataclasses.dataclass(frozen=True)
class Comparison:
    """A comparison that ran: the problem files, the configurations run and skipped, the
    time limit, every run and posture (:func:`run_comparison`'s rows), the certified
    optimum of each problem and the summary per configuration (:func:`summary`)."""

    problem_paths: list[str]
    configs: list[Config]
    skipped: list[tuple[str, str]]
    time_limit: float
    rows: list[dict]
    references: dict
    summary: dict


def compare(problem_paths, configs, skipped, time_limit: float = 10.0, progress=None) -> Comparison:
    """Run every configuration on every problem (:func:`run_comparison`) and summarise them."""
    rows, refs = run_comparison(problem_paths, configs, time_limit, progress)
    return Comparison(list(problem_paths), list(configs), list(skipped), time_limit, rows, refs,
                      summary(rows, time_limit))
