"""The output folder of ``relaxfinger compare``: ``runs.csv`` (every run and posture),
``report.md`` and ``report.html`` (a table per configuration, a Dolan–Moré performance
profile, the gaps' distribution per method), the figures as ``fig_*.png``, ``.svg`` and
``.pdf``, ``summary.json`` and ``manifest.json``."""

from __future__ import annotations

import csv
import hashlib
import io
import math
from pathlib import Path

import numpy as np

from ..io.problem import load_problem
from ..results import format_number, json_text, numerics
from ..studies.compare import AT_OPTIMUM, COLUMNS, SHIFT_S, Comparison, problem_labels
from .common import figure_caption, html_page, manifest_versions, markdown, markdown_table, staged_folder
from .style import FULL_WIDTH, MUSCLE_STYLE, figure_style, save_figure

#: Relative gaps smaller than this are rounding of the two costs (printed as 0).
GAP_ROUNDING = 1e-12

_TITLE = "relaxfinger comparison"


#: Significant digits of the costs in ``runs.csv``.
DIGITS = 10


def _rounded_gap(g: float) -> float:
    return 0.0 if math.isfinite(g) and abs(g) < GAP_ROUNDING else g


def rows_csv(rows) -> str:
    """The CSV of every run: costs to 10 significant digits, gaps (0 below 1e-12, the
    rounding of the two costs), residuals to 3; ``time_s`` (the time measured, a
    failure's too) last."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([r["problem"], r["posture"], r["method"], r["qp_solver"], r["tolerance"], r["start"], r["status"],
                    int(r["success"]), int(r["at_optimum"]), format_number(r["cost"], DIGITS),
                    format_number(r["reference_cost"], DIGITS), format_number(_rounded_gap(r["gap"]), 3),
                    format_number(r["equilibrium_Nm"], 3), format_number(r["hill_N"], 3), r["iterations"],
                    format_number(r["time_s"], 4)])
    return buf.getvalue()


#: Okabe & Ito (2008)'s palette (style.MUSCLE_STYLE's colours and sky blue): one colour
#: and one marker per method and QP solver or tolerance, a line style per start.
_PALETTE = (*(str(s["color"]) for s in MUSCLE_STYLE.values()), "#56B4E9")
_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "*")
_START_STYLE = {"warm": "-", "cold": "--", "none": "-"}
#: A panel of the gap figure shows at most this many configurations.
PANEL_SERIES = 4
#: The gap axis: |gaps| below the first are drawn at it (rounding of two equal costs), above the last at it.
_GAP_AXIS = (1e-16, 10.0)


def _configs(rows) -> dict[str, dict]:
    """Per configuration label (in run order): its method, QP solver, tolerance and start."""
    out: dict[str, dict] = {}
    for r in rows:
        out.setdefault(r["label"], {k: r[k] for k in ("method", "qp_solver", "tolerance", "start")})
    return out


def config_styles(rows) -> dict[str, dict]:
    """The look of each configuration in both figures: colour and marker by method and
    QP solver or tolerance, line style by start (warm solid, cold dashed), so that the
    curves stay apart in grey too."""
    configs = _configs(rows)
    families = list(dict.fromkeys((c["method"], c["qp_solver"], c["tolerance"]) for c in configs.values()))
    out = {}
    for label, c in configs.items():
        f = families.index((c["method"], c["qp_solver"], c["tolerance"]))
        out[label] = {"color": _PALETTE[f % len(_PALETTE)], "marker": _MARKERS[f % len(_MARKERS)],
                      "linestyle": _START_STYLE.get(c["start"], ":")}
    return out


def gap_panels(rows) -> list[tuple[str, list[str]]]:
    """The panels of the gap figure: (title, configuration labels), one panel per method,
    split by start and then in fours where a method has more than :data:`PANEL_SERIES`."""
    configs = _configs(rows)
    panels = []
    for method in dict.fromkeys(c["method"] for c in configs.values()):
        labels = [lb for lb, c in configs.items() if c["method"] == method]
        groups = [(method, labels)]
        if len(labels) > PANEL_SERIES:
            groups = [(f"{method}, {start} start", [lb for lb in labels if configs[lb]["start"] == start])
                      for start in dict.fromkeys(configs[lb]["start"] for lb in labels)]
        for title, group in groups:
            chunks = [group[i:i + PANEL_SERIES] for i in range(0, len(group), PANEL_SERIES)]
            panels += [(title if len(chunks) == 1 else f"{title} ({j + 1})", chunk) for j, chunk in enumerate(chunks)]
    return panels


def _short(label: str, title: str) -> str:
    """A configuration's name in its panel's legend: the words the panel's title lacks."""
    words = [w for w in label.split() if w not in title.replace(",", " ").split()]
    return " ".join(words) or label


def _profile_figure(rows, styles: dict):
    """The Dolan–Moré performance profile of the configurations' times."""
    import matplotlib.pyplot as plt

    labels = list(styles)
    keys = list(dict.fromkeys((r["problem"], r["posture"]) for r in rows))
    index = {k: i for i, k in enumerate(keys)}
    T = np.full((len(keys), len(labels)), np.inf)
    for r in rows:
        # A run counts as solved only at the certified optimum.
        if r["at_optimum"]:
            T[index[(r["problem"], r["posture"])], labels.index(r["label"])] = max(r["time_s"], 1e-6)
    best = T.min(axis=1, keepdims=True)
    with np.errstate(invalid="ignore"):  # a posture none solved (infeasible): NaN, never within τ
        ratio = T / np.where(np.isfinite(best), best, np.inf)
    taus = np.logspace(0, 3, 301)
    fig, ax = plt.subplots(figsize=FULL_WIDTH)
    for j, label in enumerate(labels):
        # Markers at staggered taus, so that curves on top of each other still show each marker.
        ax.step(taus, [(ratio[:, j] <= t).mean() for t in taus], where="post", label=label,
                markevery=(j * 45 // len(labels), 45), **styles[label])
    ax.set_xscale("log")
    ax.set_xlim(1, 1e3)
    ax.set_xlabel("τ: time within this factor of the fastest configuration on the posture")
    ax.set_ylabel("share of postures solved to the optimum")
    ax.set_ylim(0, 1.02)
    fig.legend(loc="outside lower center", ncol=3, frameon=False)
    return fig


def _gap_figure(rows, styles: dict):
    """Small multiples: per panel at most four configurations' empirical distribution
    functions of |relative gap to the certified optimum|, shared log axis."""
    import matplotlib.pyplot as plt

    panels = gap_panels(rows)
    ncols = min(3, len(panels))
    nrows = -(-len(panels) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(FULL_WIDTH[0], 0.4 + 2.1 * nrows), sharex=True, sharey=True,
                             squeeze=False)
    lo, hi = _GAP_AXIS
    x = np.logspace(np.log10(lo), np.log10(hi), 341)
    for ax, (title, labels) in zip(axes.flat, panels, strict=False):
        for j, label in enumerate(labels):
            runs = [r for r in rows if r["label"] == label]
            g = np.clip([abs(r["gap"]) for r in runs if r["success"]], lo, hi)
            # Failed runs never reach the curve: it ends at the share of successes.
            share = (g[None, :] <= x[:, None]).sum(axis=1) / len(runs)
            ax.step(x, share, where="post", label=_short(label, title), markevery=(8 + 10 * j, 40), **styles[label])
        ax.axvline(AT_OPTIMUM, color="0.4", ls=":", lw=1)
        ax.set_title(title)
        ax.set_xscale("log")
        ax.legend(loc="lower right")
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    ax = axes.flat[0]
    ax.set_xlim(lo / 3, hi * 3)
    ax.set_ylim(0, 1.05)
    ax.set_xticks([1e-16, 1e-12, 1e-8, 1e-4, 1])
    size = plt.rcParams["axes.labelsize"]  # as the other axes' labels, not the larger figure label
    fig.supxlabel("|relative gap to the certified optimum| (below 1e-16 at 1e-16; dotted: 1e-6)", fontsize=size)
    fig.supylabel("share of postures with a gap at most this", fontsize=size)
    return fig


def figures(rows) -> dict:
    """The comparison's matplotlib figures by key: ``profile`` (the performance profile)
    and ``gaps`` (the gaps' distribution, a panel per method), in
    :func:`relaxfinger.render.style.figure_style`."""
    styles = config_styles(rows)
    with figure_style():
        return {"profile": _profile_figure(rows, styles), "gaps": _gap_figure(rows, styles)}


def _figures(rows, folder: Path) -> dict[str, dict[str, str]]:
    """Write the figures as PNG, SVG and PDF; returns {key: {format: file name}}."""
    with figure_style():
        return {key: save_figure(fig, folder, key) for key, fig in figures(rows).items()}


_PROFILE_CAPTION = (
    "Performance profile (Dolan & Moré 2002): for each configuration, the share of all postures it solved "
    "to the certified optimum (relative gap at most 1e-6) within τ times the fastest configuration's "
    "time on that posture; a run that failed or stopped away from the optimum never counts. Higher and "
    "further left is better; the curve's height at τ = 1 is the share of postures on which the configuration "
    "was the fastest. Colour and marker: method and QP solver or tolerance; solid: warm start, dashed: cold.")
_GAPS_CAPTION = (
    "Gaps to the certified optimum: per configuration, the share of its postures whose answer passed "
    "relaxfinger's checks with a relative cost gap |cost/optimum − 1| at most the value on the axis "
    "(an empirical distribution function; gaps below 1e-16, the rounding of two equal costs, at 1e-16). "
    "A curve ending below 1 leaves that share of postures without an answer. One panel per method, "
    "split by start where it has more than four configurations; dotted: 1e-6, the bound of “at the optimum”.")


def _sections(comparison: Comparison, files: dict) -> list[tuple[str, list[str]]]:
    """(title, Markdown lines) of each section of the comparison's report."""
    problems = [load_problem(p) for p in comparison.problem_paths]
    labels = problem_labels(comparison.problem_paths, [p.name for p in problems])
    rows = [(label, s["postures"], f"{100 * s['success_rate']:.1f} %", f"{100 * s['at_optimum_rate']:.1f} %",
             *(format_number(s[k], 2) for k in ("median_gap", "max_gap", "max_equilibrium_Nm", "max_hill_N")),
             f"{s['sgm_time_ms']:.3f}", f"{s['mean_iterations']:.1f}")
            for label, s in comparison.summary.items()]
    return [
        ("Problems", [f"- `{label}`: {p.n} postures — {p.description}"
                      for label, p in zip(labels, problems, strict=True)]),
        ("Configurations", ["Success = the answer passed relaxfinger's checks; at optimum = also within "
                            f"{AT_OPTIMUM:g} (relative) of the certified optimum. Time: shifted geometric mean "
                            f"per posture, shift {SHIFT_S * 1e3:g} ms, failures at the time limit "
                            f"({comparison.time_limit:g} s).", ""]
         + markdown_table(["configuration", "postures", "success", "at optimum", "median gap", "largest gap",
                           "largest equilibrium residual (N·m)", "largest Hill residual (N)", "time (ms, SGM)",
                           "iterations (mean)"], rows)),
        ("Performance profile", figure_caption(1, files["profile"], _PROFILE_CAPTION)),
        ("Gaps to the certified optimum", figure_caption(2, files["gaps"], _GAPS_CAPTION)),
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
               "versions": manifest_versions(), "numerics": numerics()}
        (folder / "report.md").write_text(markdown(sections, man, _TITLE), encoding="utf-8")
        (folder / "report.html").write_text(html_page(sections, folder, man, _TITLE), encoding="utf-8")
        (folder / "summary.json").write_text(
            json_text({"summary": comparison.summary, "references": comparison.references}, indent=1) + "\n",
            encoding="utf-8")
        (folder / "manifest.json").write_text(json_text(man) + "\n", encoding="utf-8")
        names = sorted(f.name for f in folder.iterdir())
    return names
