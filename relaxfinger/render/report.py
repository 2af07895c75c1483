"""``relaxfinger report``: a self-contained report of one solved problem.

The output folder gets ``index.html`` (figures embedded, opens offline), ``report.md``
(figures beside it as PNG, and as SVG and PDF at print size for a paper, each with its
caption), ``results.json`` (docs/contract.md), the CSV and OpenSim exports of
:mod:`relaxfinger.io.exports`, and ``manifest.json`` (what reproduces the run). The report
has the inputs and parameters with their sources, the Fig. 9 analogue (forces,
activations, strains and length changes, neural activations at the postures), β with the
interval of β over all optimal solutions, cost and proven lower bound with the gap,
residuals and solver statistics, the paper's Table 2 beside ours for a one-posture
problem, and the warnings. Each figure is drawn as its postures need
(:func:`relaxfinger.render.style.posture_layout`): bars for one posture, markers without
lines for postures that are not a motion, lines against the motion's time or the posture
index for a motion. Everything is written into a temporary folder first and moved into
place at the end, so a failed run leaves nothing half-written.
"""

from __future__ import annotations

import hashlib
import os
import platform
import warnings
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ..io.exports import answers, no_answer, write_exports
from ..io.myohand import MYOHAND_CITATION
from ..io.problem import index_runs
from ..model.params import BETA_MUSCLES, DEFAULT, JOINTS, MUSCLES, PER_SEGMENT, SCALARS, SEGMENTS, SOURCES
from ..results import json_text, numerics
from .beside import Beside, beside_figures, beside_section
from .charts import (
    GAP_FLOOR,
    NO_ANSWER,
    bars,
    legend,
    log_axis,
    log_bars,
    mark_no_answer,
    no_answer_text,
    plain_ticks,
    series,
    silent_label,
    silent_muscles,
    target_line,
    x_axis,
)
from .common import figure_caption, fmt, html_page, manifest_versions, markdown, markdown_table, staged_folder
from .style import (
    COLORS,
    FULL_WIDTH,
    HALF_WIDTH,
    MUSCLE_STYLE,
    TRAJECTORY_STEP_RAD,
    figure_style,
    posture_layout,
    readable_axis,
    save_figure,
)

#: Allouch et al. 2014, Table 2 as printed (docs/model.md §9): forces N, β, neural activations.
PAPER_TABLE2 = {
    "force_N": dict(zip(MUSCLES, (0.1113, 0.5098, 0.0061, 0.0105, 0.6557, 0.2094), strict=True)),
    "beta": {"EDC": 0.5, "LU": 1.0, "RI": 0.0001, "UI": 1.0},
    "neural_activation": dict(zip(MUSCLES, (0.0, 0.0028, 0.0007, 0.0, 0.0070, 0.0030), strict=True)),
}

def manifest(problem, result, input_path: Path | None, command_line: list[str] | None) -> dict:
    """What reproduces the run: versions, options (tolerances, seeds), machine, input
    hash (the problem's, of the bytes it was read from)."""
    digest = problem.sha256 if input_path else None
    return {
        "problem": problem.name,
        "input_file": str(input_path) if input_path else None,
        "input_sha256": digest,
        "command_line": command_line,
        "method": result.method,
        "qp_solver": result.qp_solver,
        "options": result.json_tail()["options"],
        "versions": manifest_versions(),
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpu_count": os.cpu_count()},
        "numerics": numerics(),
    }


_TITLE = "relaxfinger report"

# ----------------------------------------------------------------------------- figures

#: The joint angles' look (they are no muscles: greys, markers no muscle has).
_JOINT_STYLE = MappingProxyType({
    j: MappingProxyType({"color": c, "marker": k, "linestyle": s})
    for j, c, k, s in zip(JOINTS, ("0.0", "0.35", "0.6"), ("*", "h", "p"), ("-", "--", ":"), strict=True)})
#: The certificate's look: the cost a filled dot, the proven lower bound a ring around it.
_COST = MappingProxyType({"color": "black", "marker": "o", "linestyle": "-"})
_BOUND = MappingProxyType({"color": "0.45", "marker": "o", "linestyle": "--"})
#: The recording's look in the sEMG figure (grey: no muscle's colour).
_SEMG = MappingProxyType({"color": "0.55", "marker": "*", "linestyle": ":"})
_QUANTITIES = (("force_N", "force F (N)", 1.0), ("activation", "activation a", 1.0), ("strain", "strain ε", 1.0),
               ("length_change_m", "length change Δl (mm)", 1e3), ("neural_activation", "neural activation u", 1.0))


@dataclass(frozen=True)
class FigureView:
    """What every figure of a report draws against: the ``layout``
    (:func:`~relaxfinger.render.style.posture_layout`), the x values and their label
    (:func:`posture_axis`), the postures without an answer (``bad``), the silent
    muscles and the one posture's status (for a one-posture problem)."""

    layout: str
    x: np.ndarray
    xlabel: str
    bad: np.ndarray
    silent: tuple[str, ...]
    status: str

    @classmethod
    def of(cls, problem, result) -> FigureView:
        """The view of ``result``, the answer of ``problem``."""
        x, xlabel = posture_axis(problem)
        return cls(posture_layout(problem), x, xlabel, no_answer(result),
                   tuple(silent_muscles(answers(result, "force_N"), problem.params.fmax)),
                   str(result.postures[0].status))


def posture_axis(problem) -> tuple[np.ndarray, str]:
    """The figures' x values and label: the motion's time for a .mot input, else the
    posture index 0 … n−1 (the index of the JSON, the CSVs and ``--posture``)."""
    if problem.times is not None:
        return np.asarray(problem.times, dtype=float), "time (s)"
    return np.arange(problem.n), "posture"


def _figures(problem, result, folder: Path, emg=None, beside: Beside | None = None) -> dict[str, dict[str, str]]:
    """Write the figures as PNG, SVG and PDF; returns {key: {format: file name}}."""
    files = {}
    with figure_style(), warnings.catch_warnings():
        # All-NaN panels (an infeasible posture has no forces) are drawn empty.
        warnings.simplefilter("ignore")
        drawn = figures(problem, result, emg)
        if beside is not None:
            drawn.update(beside_figures(problem, result, beside, *posture_axis(problem)))
        for key, fig in drawn.items():
            files[key] = save_figure(fig, folder, key)
    return files


def figures(problem, result, emg=None) -> dict:
    """The report's matplotlib figures by key (muscles, beta, certificate, emg), drawn
    as the postures need (:class:`FigureView`): lines against the motion's time or the
    posture index for a motion, markers without lines for postures that are not a
    motion, bars for one posture. Postures without an answer are gaps, marked by a cross
    at the foot of each panel; silent muscles are named in the legend, not drawn."""
    with figure_style(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        view = FigureView.of(problem, result)
        figs = {"muscles": _muscles_figure(problem, result, view),
                "beta": _beta_figure(problem, result, view),
                "certificate": _certificate_figure(problem, result, view)}
        if emg is not None:
            figs["emg"] = _emg_figure(emg, view)
        for fig in figs.values():
            plain_ticks(fig)
    return figs


def _muscles_figure(problem, result, v: FigureView):
    """Forces, activations, strains, length changes, neural activations and the joint
    angles at the postures (the paper's Fig. 9)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(FULL_WIDTH[0], 6.6))
    drawn = [i for i, m in enumerate(MUSCLES) if m not in v.silent]
    for ax, (field, label, scale) in zip(axes.flat, _QUANTITIES, strict=False):
        values = answers(result, field) * scale
        if v.layout == "single":
            names = [m + ("\n(silent)" if m in v.silent else "") for m in MUSCLES]
            bars(ax, names, [(values[0], None, None, False)], [COLORS[m] for m in MUSCLES])
            no_answer_text(ax, v.status)
        else:
            for i in drawn:
                series(ax, v.layout, v.x, values[:, i], MUSCLE_STYLE[MUSCLES[i]], label=MUSCLES[i])
            mark_no_answer(ax, v.x, v.bad)
            x_axis(ax, v.xlabel)
            readable_axis(ax, values[:, drawn])
        ax.set_ylabel(label)
    _angles_panel(axes.flat[5], problem, v)
    if v.layout != "single":
        legend(axes.flat[0], [(MUSCLE_STYLE[m], silent_label(m)) for m in v.silent], ncol=4 if v.silent else 7,
               top=True)
    return fig


def _angles_panel(ax, problem, v: FigureView) -> None:
    """The last panel of the muscles' figure: the joint angles, to read the x axis as postures."""
    theta = np.degrees(np.asarray(problem.theta, dtype=float))
    if v.layout == "single":
        bars(ax, JOINTS, [(theta[0], None, None, False)], [str(_JOINT_STYLE[j]["color"]) for j in JOINTS], 4)
    else:
        for j, name in enumerate(JOINTS):
            series(ax, v.layout, v.x, theta[:, j], _JOINT_STYLE[name], label=name)
        mark_no_answer(ax, v.x, v.bad, label=False)
        x_axis(ax, v.xlabel)
        readable_axis(ax, theta)
        ax.legend(ncol=3, loc="best")
    ax.set_ylabel("joint angle (°)")


def _beta_band(result) -> np.ndarray:
    """(n, 4, 2) the interval of each β over all optimal solutions, NaN where there is none."""
    return np.array([p.beta_interval if p.beta_interval is not None else np.full((4, 2), np.nan)
                     for p in result.postures], dtype=float)


def unidentified_beta(result) -> list[str]:
    """The β muscles whose β is unidentified (the muscle carries no force) at every
    posture with an answer; none without any answer."""
    beta = answers(result, "beta")[~no_answer(result)]
    if beta.shape[0] == 0:
        return []
    return [m for j, m in enumerate(BETA_MUSCLES) if not np.isfinite(beta[:, j]).any()]


def _beta_figure(problem, result, v: FigureView):
    """β of the answer with the interval of β over all optimal solutions."""
    import matplotlib.pyplot as plt

    beta, band = answers(result, "beta"), _beta_band(result)
    free = unidentified_beta(result)
    if v.layout == "single":
        fig, ax = plt.subplots(figsize=HALF_WIDTH)
        _beta_bars(ax, beta[0], band[0], free)
        no_answer_text(ax, v.status)
        return fig
    fig, axes = plt.subplots(1, 4, figsize=(FULL_WIDTH[0], 2.6), sharex=True, sharey=True)
    for j, (ax, m) in enumerate(zip(axes, BETA_MUSCLES, strict=True)):
        style, lo, hi = MUSCLE_STYLE[m], band[:, j, 0], band[:, j, 1]
        known = np.isfinite(beta[:, j]) & np.isfinite(lo)
        if v.layout == "trajectory" and known.any():
            ax.fill_between(v.x, np.where(known, lo, np.nan), np.where(known, hi, np.nan), color=style["color"],
                            alpha=0.25, linewidth=0)
        elif known.any():
            b = beta[known, j]
            ax.errorbar(v.x[known], b, yerr=[np.maximum(b - lo[known], 0), np.maximum(hi[known] - b, 0)], fmt="none",
                        ecolor=style["color"], elinewidth=1.0, capsize=2.5)
        series(ax, v.layout, v.x, beta[:, j], style)
        if m in free:
            ax.text(0.5, 0.5, f"β {m} unidentified:\n{m} carries no force\nat any posture", transform=ax.transAxes,
                    ha="center", va="center", fontsize=7)
        mark_no_answer(ax, v.x, v.bad, label=False)
        ax.set_title(f"β {m}")
        x_axis(ax, v.xlabel, ticks=4)
    axes[0].set_ylim(-0.05, 1.08)
    axes[0].set_xlim(*_margins(v.x))
    axes[0].set_ylabel("β")
    legend(axes[0], entries=_beta_key(v), ncol=3, top=True)
    return fig


def _margins(x) -> tuple[float, float]:
    """The x limits that hold every posture, with a margin (a panel without data keeps them)."""
    lo, hi = float(np.min(x)), float(np.max(x))
    pad = 0.05 * (hi - lo) if hi > lo else 0.5
    return lo - pad, hi + pad


def _beta_key(v: FigureView) -> list:
    """The β figure's legend (in grey: each panel has its muscle's colour)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    entries: list[tuple[Any, str]] = [
        (Line2D([], [], color="0.4", marker="o", linestyle="-" if v.layout == "trajectory" else "None"),
         "β of the answer")]
    entries.append((Patch(color="0.4", alpha=0.25, linewidth=0), "all optimal β") if v.layout == "trajectory" else
                   (Line2D([], [], color="0.4", marker="|", markersize=9, linestyle="None"),
                    "all optimal β (error bar)"))
    if v.bad.any():
        entries.append((Line2D([], [], **NO_ANSWER), "no answer (infeasible or failed)"))
    return entries


def _beta_bars(ax, beta, band, free) -> None:
    """One posture's β as bars, the interval of all optimal β as an error bar, and
    "unidentified" where the muscle carries no force."""
    x = np.arange(len(BETA_MUSCLES))
    bars(ax, BETA_MUSCLES, [(beta, "β of the answer", None, False)], [COLORS[m] for m in BETA_MUSCLES])
    known = np.isfinite(beta) & np.isfinite(band).all(axis=1)
    if known.any():
        b = beta[known]
        ax.errorbar(x[known], b, yerr=[np.maximum(b - band[known, 0], 0), np.maximum(band[known, 1] - b, 0)],
                    fmt="none", ecolor="black", elinewidth=1.0, capsize=6, label="all optimal β")
    for j, m in enumerate(BETA_MUSCLES):
        if m in free:
            ax.text(j, 0.5, f"unidentified\n({m} silent)", ha="center", va="center", rotation=90, fontsize=7)
    ax.set_ylim(0.0, 1.25)
    ax.set_ylabel("β")
    ax.legend(loc="upper left", fontsize=6, ncol=2)


def _certificate_values(problem, result, v: FigureView) -> dict:
    """Cost, proven lower bound, relative gap and equilibrium residual per posture (NaN
    where there is none), the certificate's gap target and the floors of the log axes."""
    cost = np.where(v.bad, np.nan, [p.cost for p in result.postures])
    lower = np.array([np.nan if p.lower_bound is None else p.lower_bound for p in result.postures])
    with np.errstate(divide="ignore", invalid="ignore"):
        gap = (cost - lower) / cost
    target = next((p.certificate.tolerance for p in result.postures if p.certificate and p.certificate.tolerance), 1e-6)
    load = float(np.max(np.abs(np.asarray(problem.mext, dtype=float)), initial=0.0))
    return {"cost": cost, "lower": lower, "gap": gap, "target": float(target),
            "residual": np.where(v.bad, np.nan, [p.residuals.equilibrium_Nm for p in result.postures]),
            # A residual below the rounding of the load's moments is no error.
            "residual_floor": GAP_FLOOR * max(load, 1e-6)}


def _certificate_figure(problem, result, v: FigureView):
    """Cost and proven lower bound, the relative gap and the equilibrium residual."""
    import matplotlib.pyplot as plt

    c = _certificate_values(problem, result, v)
    fig, axes = plt.subplots(1, 3, figsize=(FULL_WIDTH[0], 2.6))
    if v.layout == "single":
        _certificate_bars(axes, c, v.status)
        return fig
    step = max(1, len(v.x) // 12)
    series(axes[0], v.layout, v.x, c["cost"], _COST, label="cost of the answer", markersize=3, markevery=step)
    series(axes[0], v.layout, v.x, c["lower"], _BOUND, label="proven lower bound", hollow=True, markersize=6,
           markevery=step)
    readable_axis(axes[0], np.r_[c["cost"], c["lower"]])
    axes[0].set_ylabel("paper's cost")
    gap = log_axis(axes[1], c["gap"], GAP_FLOOR)
    target_line(axes[1], c["target"])
    series(axes[1], v.layout, v.x, gap, _COST, label="proven gap", markersize=3)
    axes[1].set_ylabel("proven relative gap")
    residual = log_axis(axes[2], c["residual"], c["residual_floor"])
    series(axes[2], v.layout, v.x, residual, _COST, label="largest residual", markersize=3, linewidth=0.8)
    axes[2].set_ylabel("equilibrium residual (N·m)")
    for ax in axes:
        mark_no_answer(ax, v.x, v.bad)
        x_axis(ax, v.xlabel, ticks=5)
    axes[0].legend(fontsize=6)
    return fig


def _certificate_bars(axes, c: dict, status: str) -> None:
    """One posture's certificate: the cost beside the proven lower bound, the gap
    beside its target and the residual, each a bar with its value written."""
    bars(axes[0], ["cost", "proven\nlower bound"], [((c["cost"][0], c["lower"][0]), None, None, False)],
         [str(_COST["color"]), str(_BOUND["color"])], digits=10)
    axes[0].set_ylabel("paper's cost")
    log_bars(axes[1], ["proven\nrelative gap"], [(c["gap"][:1], None, None, False)], ["0.45"], GAP_FLOOR)
    target_line(axes[1], c["target"])
    axes[1].set_ylabel("proven relative gap")
    log_bars(axes[2], ["equilibrium\nresidual"], [(c["residual"][:1], None, None, False)], ["0.45"],
             c["residual_floor"])
    axes[2].set_ylabel("equilibrium residual (N·m)")
    for ax in axes:
        no_answer_text(ax, status)


def _emg_figure(emg, v: FigureView):
    """The model's neural activations beside the recording's (the paper's Fig. 11)."""
    import matplotlib.pyplot as plt

    k = len(emg.muscles)
    fig, axes = plt.subplots(1, k, figsize=(FULL_WIDTH[0], 2.6), squeeze=False, sharey=True)
    x = v.x[emg.postures]
    layout = "unordered" if v.layout == "single" else v.layout
    for j, (ax, m) in enumerate(zip(axes[0], emg.muscles, strict=True)):
        series(ax, layout, x, emg.model[:, j], MUSCLE_STYLE[m], label="model", markevery=1)
        series(ax, layout, x, emg.experiment[:, j], _SEMG, label="sEMG" + (" (SYNTHETIC)" if emg.synthetic else ""),
               markevery=1, markersize=6)
        ax.set_title(f"{m}: r = {emg.pearson_r[m]:.2f}, RMSE = {emg.rmse[m]:.2f}")
        x_axis(ax, v.xlabel, ticks=5)
        ax.set_ylim(-0.05, 1.1)
    axes[0][0].set_ylabel("neural activation / its maximum")
    axes[0][0].legend(fontsize=6)
    if emg.synthetic:
        fig.suptitle("SYNTHETIC recording (generated, not measured): the comparison shows the method only")
    return fig

# ----------------------------------------------------------------------------- text

def _indices(ks: list[int]) -> str:
    """'postures 3, 7–9' (runs joined); the first 20 runs at most."""
    return ("posture " if len(ks) == 1 else "postures ") + index_runs(ks, most=20)


def _sections(problem, result, doc: dict, files, emg=None, beside: Beside | None = None) -> list[tuple[str, list[str]]]:
    """(title, Markdown lines) of each section, ``doc`` the result's JSON document; the
    HTML is rendered from the same. Each figure is followed by its caption
    (``Figure N. …``), numbered in the order shown."""
    view = FigureView.of(problem, result)
    s = [("Summary", _summary_lines(problem, result, doc)),
         ("Inputs and parameters", _input_lines(problem))]
    axis = _axis_text(problem)
    bad = [q["index"] for q in doc["postures"] if q["status"] != "optimal"]
    gaps_note = ([f"Postures without an answer (infeasible or failed: {_indices(bad)}) are gaps in every line and "
                  "a cross at the foot of each panel; their numbers are null in results.json, empty in the "
                  "CSVs and NaN in the .sto files."] if bad and problem.n > 1 else [])
    title = {"single": "Muscles at the posture", "unordered": "Muscles at each posture"}.get(
        view.layout, f"Muscles against {'time' if problem.times is not None else 'posture'}")
    intro = [f"Against {axis}."] if view.layout != "single" else []
    s.append((title, intro + ([""] + gaps_note if gaps_note else []) + [""]
              + figure_caption(1, files["muscles"], _muscles_caption(problem, view), alt="muscles")))
    s.append(("Extensor mechanism: β", figure_caption(2, files["beta"], _beta_caption(result, view, axis), alt="beta")))
    s.append(("Cost, proven lower bound and residuals", figure_caption(
        3, files["certificate"], _certificate_caption(problem, result, view, axis), alt="certificate")))
    s.append(("Solver statistics", _statistics_lines(doc)))
    if problem.n == 1:
        q = doc["postures"][0]
        rows = [(f"F {m} (N)", fmt(q["force_N"][m]), fmt(PAPER_TABLE2["force_N"][m])) for m in MUSCLES]
        rows += [(f"β {m}", fmt(q["beta"][m]), fmt(PAPER_TABLE2["beta"][m])) for m in BETA_MUSCLES]
        rows += [(f"u {m}", fmt(q["neural_activation"][m]), fmt(PAPER_TABLE2["neural_activation"][m]))
                 for m in MUSCLES]
        s.append(("Beside the paper's Table 2", [
            "The paper's printed values (Allouch et al. 2014, Table 2; docs/model.md §9). Its moment "
            "arms and Fmax are not published, so compare which muscles are silent and which β "
            "sit at bounds, not the digits.", ""] + markdown_table(["quantity", "relaxfinger", "paper"], rows)))
    number = 4
    if emg is not None:
        label = "a SYNTHETIC recording (generated by relaxfinger, not measured)" if emg.synthetic else "the recording"
        rows = [(m, fmt(emg.pearson_r[m], 3), fmt(emg.rmse[m], 3)) for m in emg.muscles]
        s.append(("sEMG comparison (the paper's Fig. 11)", [
            f"Neural activations of the model and of {label}, each normalised to its maximum over the "
            f"{len(emg.postures)} recorded postures; the sEMG went through the processing chain and "
            "the Eq. 10 filter (docs/model.md §7) and was averaged over each posture's samples.", ""]
            + figure_caption(number, files["emg"], _emg_caption(emg, label, axis), alt="emg") + [""]
            + markdown_table(["muscle", "Pearson r", "RMSE"], rows)))
        number += 1
    if beside is not None:
        s.append(beside_section(problem, result, beside, files, number))
    s.append(("Warnings", [f"- {w}" for w in _warnings(problem, result, doc, emg)] or ["None."]))
    return s


def _axis_text(problem) -> str:
    return ("the motion's time (s, from the .mot file)" if problem.times is not None
            else "the posture index (0-based, as in the JSON and CSVs)")


def _names(names) -> str:
    """'LU', 'LU and RI', 'LU, RI and UI'."""
    names = list(names)
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _no_answer_caption(v: FigureView) -> str:
    if v.layout == "single":
        return f" The posture has no answer ({v.status}): the panels say so." if v.status != "optimal" else ""
    if not v.bad.any():
        return ""
    return (" A posture without an answer (infeasible or failed) is a gap in the lines and a cross (×) at the foot "
            "of each panel.")


def _muscles_caption(problem, v: FigureView) -> str:
    """What the muscles' figure shows, for its layout."""
    what = ("The six muscles' forces F, activations a, strains ε, length changes Δl and neural activations u "
            "(the paper's Fig. 9)")
    style = " Each muscle has its colour, marker and line style, the same in every figure."
    if v.layout == "single":
        theta = ", ".join(f"{j} {np.degrees(t):.4g}°" for j, t in zip(JOINTS, problem.theta[0], strict=True))
        text = (f"{what} at the one posture ({theta}): a bar per muscle, its value written above it (3 significant "
                "digits); the last panel the joint angles (°).")
        if v.silent:
            text += f" {_names(v.silent)} carr{'ies' if len(v.silent) == 1 else 'y'} no force (silent: bars of 0)."
        return text + _no_answer_caption(v)
    if v.layout == "unordered":
        text = (f"{what} at each of the {problem.n} postures, and their joint angles (last panel). The postures are "
                f"not one motion (a joint moves by more than {np.degrees(TRAJECTORY_STEP_RAD):.0f}° from one to the "
                "next), so each value is a marker, with no line between postures; x is the posture index (0-based, "
                "as in the JSON and CSVs).")
    else:
        text = (f"{what} against {_axis_text(problem)}, and the joint angles (last panel): a line per muscle, with "
                "a marker every few postures.")
    if v.silent:
        text += (f" {_names(v.silent)}: silent (0 at every posture), named in the legend and not drawn, so that "
                 "no line hides under another.")
    return text + style + _no_answer_caption(v)


def _beta_caption(result, v: FigureView, axis: str) -> str:
    """What the β figure shows, for its layout."""
    what = "The force-distribution coefficients β of the extensor mechanism (docs/model.md §2)"
    span = ("the interval of β over all optimal solutions (the β that balance the load at the optimal forces; "
            "of no width where β is identified)")
    if v.layout == "single":
        text = f"{what} at the one posture: a bar is β of the answer (its value written), the error bar {span}."
    elif v.layout == "unordered":
        text = (f"{what}, one panel each, at each posture: the marker is β of the answer, the error bar {span}; "
                "no line between postures, which are not one motion.")
    else:
        text = f"{what}, one panel each, against {axis}: the line is β of the answer, shaded {span}."
    text += " Where a muscle carries no force its β is unidentified (reported as null): no bar, marker or line there."
    free = unidentified_beta(result)
    if free:
        one = len(free) == 1
        where = "the chart says" if v.layout == "single" else "its panel says" if one else "their panels say"
        text += (f" β of {_names(free)} is unidentified at every posture (the muscle{'' if one else 's'} "
                 f"{'is' if one else 'are'} silent); {where} so.")
    return text + _no_answer_caption(v)


def _certificate_caption(problem, result, v: FigureView, axis: str) -> str:
    """What the certificate's figure shows, for its layout."""
    c = _certificate_values(problem, result, v)
    floors = (f"values below {GAP_FLOOR:.0e} (rounding; a bound above the cost by rounding) are drawn at that floor "
              f"(dotted)")
    residual = (f"the largest equilibrium residual |moments of the muscles + M_ext| (N·m), log axis; values below "
                f"{c['residual_floor']:.0e} N·m (rounding of the load's moments) are drawn at that floor")
    if v.layout == "single":
        text = ("The certificate of the one posture, as bars with their values written. Left: the paper's cost of "
                "the answer beside the proven lower bound on the global optimum (10 digits: they agree where the "
                f"answer is the global optimum). Middle: the proven relative gap (cost − bound)/cost, log axis, with "
                f"the certificate's target {c['target']:g} (dashed); {floors}. Right: {residual}.")
    else:
        lines = v.layout == "trajectory"
        text = (f"The certificate of each posture against {axis} ({'lines' if lines else 'markers without lines'}). "
                f"Left: the paper's cost of the answer (filled dots{', solid' if lines else ''}) and the proven lower "
                f"bound on the global optimum (rings{', dashed' if lines else ''}); where the ring holds the dot the "
                "answer is the global optimum. Middle: the proven relative gap "
                f"(cost − bound)/cost, log axis, with the certificate's target {c['target']:g} (dashed); {floors}. "
                f"Right: {residual}.")
    return text + _no_answer_caption(v)


def _emg_caption(emg, label: str, axis: str) -> str:
    return (f"Neural activations of the model (in the muscle's colour and marker) and of {label} (grey stars, "
            f"dotted), each normalised to its maximum over the {len(emg.postures)} recorded postures, against "
            f"{axis}; Pearson r and RMSE in each panel's title and in the table below.")


def _summary_lines(problem, result, doc: dict) -> list[str]:
    """The report's first section: the problem, the method, the counts and the largest gap."""
    counts = doc["summary"]
    gaps = [p["gap"] for p in doc["postures"] if p["gap"] is not None]
    return [
        f"Problem **{problem.name}**: {problem.description or ''}".strip(),
        "",
        f"{problem.n} posture(s); method `{result.method}`" + (f" ({result.qp_solver})" if result.qp_solver else "")
        + f"; {counts['optimal']} optimal, {counts['infeasible']} infeasible, {counts['failed']} failed; "
        f"solve time {result.time_s:.3f} s, certificate {doc.get('certificate_time_s', 0.0):.3f} s.",
        "",
        f"Largest proven relative gap to the global optimum: {max(gaps):.1e}." if gaps else "No lower bound.",
    ]


def _input_lines(problem) -> list[str]:
    """The muscles' parameters with their sources, the range of the angles and the largest load."""
    p = problem.params
    rows = [(m, fmt(p.fmax[i]), fmt(p.l0[i] * 1e3), fmt(p.ia[i]), fmt(p.shape_A[i])) for i, m in enumerate(MUSCLES)]
    lines = markdown_table(["muscle", "Fmax (N)", "l0 (mm)", "ia", "A"], rows)
    lines += ["", f"Geometry: {problem.geometry.describe()}.", "", "Sources:", ""]
    lines += [f"- `{k}`: {source_of(problem, k)}" for k in SOURCES]
    theta = np.degrees(problem.theta)
    lines += ["", f"Joint angles (°): DIP {theta[:, 0].min():.1f}–{theta[:, 0].max():.1f}, "
              f"PIP {theta[:, 1].min():.1f}–{theta[:, 1].max():.1f}, "
              f"MCP {theta[:, 2].min():.1f}–{theta[:, 2].max():.1f}; "
              f"largest external moment {np.abs(problem.mext).max() * 1e3:.3g} N·mm."]
    return lines


def _group_values(params, group: str) -> dict[str, Any]:
    """The values of a parameter group of SOURCES by name (a muscle, segment, moment arm
    or constant), comparable with ``==``."""
    if group == "moment_arms":
        return {n: (a.law, a.h, a.d) for n, a in params.moment_arms.items()}
    if group == "passive":
        return {"b1": params.passive_b1, "b2": params.passive_b2}
    if group in SCALARS:
        return {group: getattr(params, group)}
    names = {"band_fractions": ("RB", "UB"), "beta_max": BETA_MUSCLES}.get(
        group, SEGMENTS if group in PER_SEGMENT else MUSCLES)
    return dict(zip(names, map(float, getattr(params, group)), strict=True))


def _geometry_source(geometry) -> str:
    """Where a geometry given as data has its moment arms from, for the sources."""
    if geometry.kind == "myohand":
        return f"{geometry.source}, {MYOHAND_CITATION}: its actuators' moment arms at each posture"
    if geometry.kind == "table":
        return f"the table {geometry.source}"
    if geometry.kind == "arrays":
        return f"the arrays given with the problem ({geometry.source})"
    return geometry.source


def _fmax_source(geometry) -> str:
    """Where a geometry that brings maximal forces has them from, for the sources."""
    cited = f", {MYOHAND_CITATION}" if geometry.kind == "myohand" else ""
    return f"{geometry.fmax_from}{cited}: its actuators' maximal forces"


def source_of(problem, group: str) -> str:
    """Where the values of ``problem`` in the parameter group ``group`` (a key of
    :data:`~relaxfinger.model.params.SOURCES`) come from: its geometry where that brings
    them (moment arms as data, MyoHand's maximal forces), the published source where they
    are relaxfinger's defaults, and the problem's own ``[model]`` values, by name, where
    they differ from both."""
    g = problem.geometry
    if group == "moment_arms" and g.kind != "law":
        return _geometry_source(g)
    ours = _group_values(problem.params, group)
    base, reference = SOURCES[group], _group_values(DEFAULT, group)
    if group == "fmax" and g.fmax:
        base, reference = _fmax_source(g), dict(zip(MUSCLES, g.fmax, strict=True))
    own = [n for n in ours if ours[n] != reference[n]]
    if not own:
        return base
    if len(own) == len(ours):
        return "the problem's own value ([model])" if len(ours) == 1 else "the problem's own values ([model])"
    return f"the problem's own value{'s' if len(own) > 1 else ''} ([model]) for {', '.join(own)}; the others: {base}"


def _statistics_lines(doc: dict) -> list[str]:
    """The largest residuals of the answers, the iterations and what closed each gap."""
    stages: dict = {}
    for q in doc["postures"]:
        c = q.get("certificate") or {}
        stages[c.get("closed_by")] = stages.get(c.get("closed_by"), 0) + 1
    iters = [q["iterations"] for q in doc["postures"]]
    answers = [q for q in doc["postures"] if q["status"] == "optimal"]  # a non-answer's residual is no accuracy
    return markdown_table(["quantity", "value"], [
        ("largest equilibrium residual of an answer (N·m)",
         fmt(max((q["residuals"]["equilibrium_Nm"] or 0.0 for q in answers), default=None), 3)),
        ("largest Hill residual of an answer (N)",
         fmt(max((q["residuals"]["hill_N"] or 0.0 for q in answers), default=None), 3)),
        ("iterations (min / max)", f"{min(iters)} / {max(iters)}"),
        ("gap closed by", ", ".join(f"{k}: {v}" for k, v in stages.items())),
    ])


def _warnings(problem, result, doc: dict, emg) -> list[str]:
    """The problem's warnings, a synthetic recording, unidentified β, open gaps and postures without an answer."""
    warnings = list(problem.warnings)
    if emg is not None and emg.synthetic:
        warnings.append("the sEMG comparison uses a SYNTHETIC recording: it shows the method, "
                        "not agreement with a subject")
    # (a posture without an answer has no β at all: not unidentified, it has its own warning)
    unidentified = int(np.sum(~np.isfinite(answers(result, "beta")[~no_answer(result)])))
    if unidentified:
        warnings.append(f"{unidentified} β value(s) unidentified (their muscle carries no force): reported as null")
    for q in doc["postures"]:
        c = q.get("certificate") or {}
        if c.get("reason"):
            warnings.append(f"posture {q['index']}: {c['reason']}")
        if q["status"] != "optimal":
            warnings.append(f"posture {q['index']}: {q['status']}: {q['message']}")
    return warnings


def write_report(problem, result, out_dir, input_path=None, command_line=None, emg=None,
                 emg_files=(), beside: Beside | None = None) -> list[str]:
    """Write the report of ``result`` (a :class:`~relaxfinger.results.SolveResult` of
    ``problem``) into ``out_dir`` (created; files of the same names are replaced), with
    the sEMG comparison ``emg`` (:class:`~relaxfinger.studies.emg.EmgComparison`) of the
    recording files ``emg_files`` if given, and the comparison with a second problem of
    the same postures ``beside`` (:class:`~relaxfinger.render.beside.Beside`) if given.
    Returns the names of the files written."""
    with staged_folder(out_dir) as folder:
        doc = result.to_json()  # once: the sections and results.json read the same
        files = _figures(problem, result, folder, emg, beside)
        sections = _sections(problem, result, doc, files, emg, beside)
        man = manifest(problem, result, input_path, command_line)
        if beside is not None:
            man["beside"] = {"problem": beside.problem.name, "input_file": str(beside.problem.path),
                             "input_sha256": beside.problem.sha256}
            (folder / "results_beside.json").write_text(json_text(beside.result.to_json(), indent=1) + "\n",
                                                        encoding="utf-8")
        if emg_files:
            man["emg_files"] = {str(f): hashlib.sha256(Path(f).read_bytes()).hexdigest() for f in emg_files}
        if emg is not None:
            (folder / "emg_comparison.json").write_text(json_text({
                "synthetic": emg.synthetic, "muscles": emg.muscles, "postures": emg.postures.tolist(),
                "model_normalised": emg.model.tolist(), "experiment_normalised": emg.experiment.tolist(),
                "pearson_r": emg.pearson_r, "rmse": emg.rmse}, indent=1) + "\n", encoding="utf-8")
        (folder / "report.md").write_text(markdown(sections, man, _TITLE), encoding="utf-8")
        (folder / "index.html").write_text(html_page(sections, folder, man, _TITLE), encoding="utf-8")
        (folder / "manifest.json").write_text(json_text(man) + "\n", encoding="utf-8")
        (folder / "results.json").write_text(json_text(doc, indent=1) + "\n", encoding="utf-8")
        write_exports(result, folder, problem.name, times=problem.times)
        names = sorted(f.name for f in folder.iterdir())
    return names

