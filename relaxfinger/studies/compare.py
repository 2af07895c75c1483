"""``relaxfinger compare``: every method × QP solver × tolerance × start on every posture
of some problems, judged by relaxfinger's own checks against the certified optimum.

Per run (one configuration on one problem) and posture: the status after
relaxfinger's validation (success = ``optimal``, whatever the solver said), the cost and
its relative gap to the certified optimum (the default pipeline with its certificate, run
once per problem as the reference), the largest equilibrium and Hill residuals, the
iterations, and the time. Per configuration: the success rate, the share at the certified
optimum (gap ≤ 1e-6), the shifted geometric mean of the time per posture (shift 10 ms,
failures counted at the time limit), and a Dolan–Moré performance profile over all
postures. Times per posture are the method's own where it solves posture by posture
(SLSQP, IPOPT) and the run's time shared equally where it solves all postures at once
(alternating, lifted).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import warnings
from pathlib import Path

import numpy as np

from ..io.problem import load_problem
from ..methods import METHODS, QP_SOLVERS, installed_qp_solvers
from ..pipeline import UsageError, solve
from ..methods import alternating
from ..methods.base import AlternatingOptions, NlpOptions, Options

STARTS = ("warm", "cold")
#: Relative gap to the certified optimum within which a run counts as at the optimum.
AT_OPTIMUM = 1e-6
SHIFT_S = 0.010
#: CSV columns; the timing column is the last.
COLUMNS = ("problem", "posture", "method", "qp_solver", "tolerance", "start", "status", "success", "at_optimum",
           "cost", "reference_cost", "gap", "equilibrium_Nm", "hill_N", "iterations", "time_s")


@dataclasses.dataclass(frozen=True)
class Config:
    method: str
    qp_solver: str | None
    tolerance: float | None
    start: str

    @property
    def label(self) -> str:
        parts = [self.method]
        if self.qp_solver:
            parts.append(self.qp_solver)
        if self.tolerance is not None:
            parts.append(f"tol {self.tolerance:g}")
        if self.start != "none":
            parts.append(self.start)
        return " ".join(parts)


def configurations(methods, qp_names, tolerances, starts):
    """The configurations to run and the (name, reason) of those skipped. Raises
    UsageError for unknown names."""
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise UsageError(f"unknown method {', '.join(repr(m) for m in unknown)}; valid methods: {', '.join(METHODS)}")
    qp_names = [q.upper() for q in qp_names]
    bad = [q for q in qp_names if q not in QP_SOLVERS]
    if bad:
        raise UsageError(f"unknown QP solver {', '.join(repr(q) for q in bad)}; known: {', '.join(QP_SOLVERS)}")
    bad = [s for s in starts if s not in STARTS]
    if bad:
        raise UsageError(f"unknown start {', '.join(repr(s) for s in bad)}; valid: {', '.join(STARTS)}")
    installed = installed_qp_solvers()
    skipped = [(f"alternating {q}", "not installed") for q in qp_names if q not in installed and "alternating" in methods]
    out = []
    for m in methods:
        if m == "ipopt":
            try:
                import casadi  # noqa: F401
            except ImportError:
                skipped.append(("ipopt", "CasADi not installed (pip install 'relaxfinger[ipopt]')"))
                continue
        if m == "alternating":
            out += [Config(m, q, None, s) for q in qp_names if q in installed for s in starts]
        elif m == "lifted":
            out.append(Config(m, None, None, "none"))
        else:
            out += [Config(m, None, float(t), s) for t in tolerances for s in starts]
    return out, skipped


def _fmt(v, digits=10) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return f"{v:.{digits}g}"


def run_comparison(problem_paths, configs, time_limit: float = 10.0, progress=None):
    """Run every configuration on every problem. Returns (rows: list of dict, one per
    run and posture; references: {problem: {"cost": [...], "lower_bound": [...]}})."""
    rows = []
    refs = {}
    for path in problem_paths:
        problem = load_problem(path)
        alternating.forget_stacks()  # every run's time includes building its stacks, as in a new process
        ref = solve(problem)  # the certified optimum: the default pipeline and its certificate
        ref_cost = np.array([p.cost if p.status == "optimal" else np.nan for p in ref.postures])
        refs[problem.name] = {"cost": ref_cost.tolist(),
                              "lower_bound": [p.lower_bound for p in ref.postures]}
        for cfg in configs:
            if progress:
                progress(f"{problem.name}: {cfg.label}")
            opts = Options(warm_start=cfg.start != "cold",
                           alternating=AlternatingOptions(qp_solver=cfg.qp_solver or "CLARABEL"))
            if cfg.tolerance is not None:
                opts.nlp = NlpOptions(tolerance=cfg.tolerance)
            alternating.forget_stacks()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = solve(problem, cfg.method, opts, certify=False)
            n = len(res.postures)
            for k, p in enumerate(res.postures):
                t = p.time_s if p.time_s is not None else res.time_s / n
                ok = p.status == "optimal"
                with np.errstate(invalid="ignore", divide="ignore"):
                    gap = (p.cost - ref_cost[k]) / ref_cost[k] if ok and ref_cost[k] > 0 else (
                        0.0 if ok and ref_cost[k] == 0 and p.cost == 0 else float("nan"))
                rows.append({
                    "problem": problem.name, "posture": k, "method": cfg.method, "qp_solver": cfg.qp_solver or "",
                    "tolerance": "" if cfg.tolerance is None else f"{cfg.tolerance:g}", "start": cfg.start,
                    "status": p.status, "success": ok, "at_optimum": bool(ok and np.isfinite(gap) and gap <= AT_OPTIMUM),
                    "cost": p.cost if ok else float("nan"), "reference_cost": float(ref_cost[k]), "gap": float(gap),
                    "equilibrium_Nm": p.residuals["equilibrium_Nm"], "hill_N": p.residuals["hill_N"],
                    "iterations": p.iterations, "time_s": min(float(t), time_limit) if ok else time_limit,
                    "label": cfg.label})
    return rows, refs


#: Relative gaps smaller than this are rounding of the two costs (printed as 0).
GAP_ROUNDING = 1e-12


def _rounded_gap(g: float) -> float:
    return 0.0 if math.isfinite(g) and abs(g) < GAP_ROUNDING else g


def rows_csv(rows) -> str:
    """The CSV of every run: costs to 10 significant digits, gaps (0 below 1e-12, the
    rounding of the two costs), residuals to 3; ``time_s`` last."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([r["problem"], r["posture"], r["method"], r["qp_solver"], r["tolerance"], r["start"], r["status"],
                    int(r["success"]), int(r["at_optimum"]), _fmt(r["cost"]), _fmt(r["reference_cost"]),
                    _fmt(_rounded_gap(r["gap"]), 3), _fmt(r["equilibrium_Nm"], 3), _fmt(r["hill_N"], 3), r["iterations"],
                    _fmt(r["time_s"], 4)])
    return buf.getvalue()


def shifted_geometric_mean(times, shift: float = SHIFT_S) -> float:
    t = np.asarray(times, dtype=float)
    return float(np.exp(np.mean(np.log(t + shift))) - shift)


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
            "max_equilibrium_Nm": float(max(r["equilibrium_Nm"] for r in rs if r["success"])) if gaps.size else float("nan"),
            "max_hill_N": float(max(r["hill_N"] for r in rs if r["success"])) if gaps.size else float("nan"),
            "sgm_time_ms": 1e3 * shifted_geometric_mean([r["time_s"] if r["success"] else time_limit for r in rs]),
            "mean_iterations": float(np.mean([r["iterations"] for r in rs])),
        }
    return out


def _figures(rows, folder: Path) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(r["label"] for r in rows))
    keys = list(dict.fromkeys((r["problem"], r["posture"]) for r in rows))
    index = {k: i for i, k in enumerate(keys)}
    T = np.full((len(keys), len(labels)), np.inf)
    for r in rows:
        # A run counts as solved only at the certified optimum.
        if r["at_optimum"]:
            T[index[(r["problem"], r["posture"])], labels.index(r["label"])] = max(r["time_s"], 1e-6)
    best = T.min(axis=1, keepdims=True)
    ratio = T / np.where(np.isfinite(best), best, np.inf)
    taus = np.logspace(0, 3, 300)
    # Colour per configuration, line style per method: fifteen curves stay apart.
    colors = plt.get_cmap("tab20")(np.linspace(0, 1, max(len(labels), 2)))
    styles = {"alternating": "-", "lifted": "-", "slsqp": "--", "ipopt": ":"}
    fig, ax = plt.subplots(figsize=(10, 5.5), constrained_layout=True)
    for j, label in enumerate(labels):
        ax.step(taus, [(ratio[:, j] <= t).mean() for t in taus], where="post", label=label, lw=1.8,
                color=colors[j], ls=styles.get(label.split()[0], "-"))
    ax.set_xscale("log")
    ax.set_xlabel("τ: time within this factor of the fastest configuration on the posture")
    ax.set_ylabel("share of postures solved to the optimum")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("Performance profile (Dolan & Moré 2002)")
    fig.savefig(folder / "fig_profile.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(9, 4.5), constrained_layout=True)
    bins = np.linspace(-16, 1, 35)
    for j, label in enumerate(labels):
        g = np.array([r["gap"] for r in rows if r["label"] == label and r["success"]])
        ax.hist(np.log10(np.clip(np.abs(g), 1e-16, 10.0)), bins=bins, histtype="step", lw=1.6, label=label,
                color=colors[j], ls=styles.get(label.split()[0], "-"))
    ax.axvline(np.log10(AT_OPTIMUM), color="r", ls=":", lw=1)
    ax.set_xlabel("log10 |relative gap to the certified optimum| (red: 1e-6; below 1e-16 at -16)")
    ax.set_ylabel("postures")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.savefig(folder / "fig_gaps.png", dpi=110)
    plt.close(fig)
    return {"profile": "fig_profile.png", "gaps": "fig_gaps.png"}


def write_comparison(problem_paths, configs, skipped, out_dir, time_limit=10.0, command_line=None, progress=None):
    """Run the comparison and write ``report.md``, ``report.html``, ``runs.csv``,
    ``summary.json`` and ``manifest.json`` into ``out_dir``. Returns the summary."""
    from ..render.report import _html, _markdown, _table, _versions, staged_folder

    rows, refs = run_comparison(problem_paths, configs, time_limit, progress)
    summ = summary(rows, time_limit)
    with staged_folder(out_dir, ".relaxfinger-compare-") as folder:
        (folder / "runs.csv").write_text(rows_csv(rows), encoding="utf-8")
        files = _figures(rows, folder)
        problems = [load_problem(p) for p in problem_paths]
        table = [(label, s["postures"], f"{100 * s['success_rate']:.1f} %", f"{100 * s['at_optimum_rate']:.1f} %",
                  _fmt(s["median_gap"], 2), _fmt(s["max_gap"], 2), _fmt(s["max_equilibrium_Nm"], 2),
                  _fmt(s["max_hill_N"], 2), f"{s['sgm_time_ms']:.3f}", f"{s['mean_iterations']:.1f}")
                 for label, s in summ.items()]
        sections = [
            ("Problems", [f"- `{p.name}`: {p.n} postures — {p.description}" for p in problems]),
            ("Configurations", ["Success = the answer passed relaxfinger's checks; at optimum = also within "
                                f"{AT_OPTIMUM:g} (relative) of the certified optimum. Time: shifted geometric mean "
                                f"per posture, shift {SHIFT_S * 1e3:g} ms, failures at the time limit "
                                f"({time_limit:g} s).", ""]
             + _table(["configuration", "postures", "success", "at optimum", "median gap", "largest gap",
                       "largest equilibrium residual (N·m)", "largest Hill residual (N)", "time (ms, SGM)",
                       "iterations (mean)"], table)),
            ("Performance profile", [f"![profile]({files['profile']})"]),
            ("Gaps to the certified optimum", [f"![gaps]({files['gaps']})"]),
            ("Skipped", [f"- {name}: {why}" for name, why in skipped] or ["None."]),
        ]
        man = {"problems": {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in problem_paths},
               "configurations": [c.label for c in configs], "skipped": [list(s) for s in skipped],
               "time_limit_s": time_limit, "command_line": command_line, "versions": _versions()}
        (folder / "report.md").write_text(_markdown(sections, man, "relaxfinger comparison"), encoding="utf-8")
        (folder / "report.html").write_text(_html(sections, folder, man, "relaxfinger comparison"), encoding="utf-8")
        (folder / "summary.json").write_text(json.dumps({"summary": summ, "references": refs}, indent=1) + "\n",
                                             encoding="utf-8")
        (folder / "manifest.json").write_text(json.dumps(man, indent=2) + "\n", encoding="utf-8")
    return summ
