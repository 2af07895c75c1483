"""The output folder of ``relaxfinger compare``: ``runs.csv`` (every run and posture),
``report.md`` and ``report.html`` (a table per configuration, a Dolan–Moré performance
profile, gap histograms), ``summary.json`` and ``manifest.json``."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from pathlib import Path

import numpy as np

from ..io.problem import load_problem
from ..studies.compare import AT_OPTIMUM, COLUMNS, SHIFT_S, Comparison
from .common import fmt, html_page, manifest_versions, markdown, markdown_table, staged_folder

#: Relative gaps smaller than this are rounding of the two costs (printed as 0).
GAP_ROUNDING = 1e-12

_TITLE = "relaxfinger comparison"


def _number(v, digits: int = 10) -> str:
    """A number of ``runs.csv`` and of the configurations' table: empty when missing."""
    return fmt(v, digits, missing="")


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
                    int(r["success"]), int(r["at_optimum"]), _number(r["cost"]), _number(r["reference_cost"]),
                    _number(_rounded_gap(r["gap"]), 3), _number(r["equilibrium_Nm"], 3), _number(r["hill_N"], 3),
                    r["iterations"], _number(r["time_s"], 4)])
    return buf.getvalue()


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
    bins = list(np.linspace(-16, 1, 35))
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


def _sections(comparison: Comparison, files: dict) -> list[tuple[str, list[str]]]:
    """(title, Markdown lines) of each section of the comparison's report."""
    problems = [load_problem(p) for p in comparison.problem_paths]
    rows = [(label, s["postures"], f"{100 * s['success_rate']:.1f} %", f"{100 * s['at_optimum_rate']:.1f} %",
             _number(s["median_gap"], 2), _number(s["max_gap"], 2), _number(s["max_equilibrium_Nm"], 2),
             _number(s["max_hill_N"], 2), f"{s['sgm_time_ms']:.3f}", f"{s['mean_iterations']:.1f}")
            for label, s in comparison.summary.items()]
    return [
        ("Problems", [f"- `{p.name}`: {p.n} postures — {p.description}" for p in problems]),
        ("Configurations", ["Success = the answer passed relaxfinger's checks; at optimum = also within "
                            f"{AT_OPTIMUM:g} (relative) of the certified optimum. Time: shifted geometric mean "
                            f"per posture, shift {SHIFT_S * 1e3:g} ms, failures at the time limit "
                            f"({comparison.time_limit:g} s).", ""]
         + markdown_table(["configuration", "postures", "success", "at optimum", "median gap", "largest gap",
                           "largest equilibrium residual (N·m)", "largest Hill residual (N)", "time (ms, SGM)",
                           "iterations (mean)"], rows)),
        ("Performance profile", [f"![profile]({files['profile']})"]),
        ("Gaps to the certified optimum", [f"![gaps]({files['gaps']})"]),
        ("Skipped", [f"- {name}: {why}" for name, why in comparison.skipped] or ["None."]),
    ]


def write_comparison(comparison: Comparison, out_dir, command_line=None) -> list[str]:
    """Write ``report.md``, ``report.html``, ``runs.csv``, ``summary.json`` and
    ``manifest.json`` of ``comparison`` into ``out_dir`` (created; files of the same names
    replaced). Returns the names of the files written."""
    with staged_folder(out_dir, ".relaxfinger-compare-") as folder:
        (folder / "runs.csv").write_text(rows_csv(comparison.rows), encoding="utf-8")
        files = _figures(comparison.rows, folder)
        sections = _sections(comparison, files)
        man = {"problems": {str(p): hashlib.sha256(Path(p).read_bytes()).hexdigest()
                            for p in comparison.problem_paths},
               "configurations": [c.label for c in comparison.configs],
               "skipped": [list(s) for s in comparison.skipped],
               "time_limit_s": comparison.time_limit, "command_line": command_line,
               "versions": manifest_versions()}
        (folder / "report.md").write_text(markdown(sections, man, _TITLE), encoding="utf-8")
        (folder / "report.html").write_text(html_page(sections, folder, man, _TITLE), encoding="utf-8")
        (folder / "summary.json").write_text(
            json.dumps({"summary": comparison.summary, "references": comparison.references}, indent=1) + "\n",
            encoding="utf-8")
        (folder / "manifest.json").write_text(json.dumps(man, indent=2) + "\n", encoding="utf-8")
        names = sorted(f.name for f in folder.iterdir())
    return names
