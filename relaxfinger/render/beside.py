"""A report's comparison with a second problem of the same postures (``relaxfinger
report A.toml --beside B.toml``): two geometries (MyoHand's moment arms beside the
default law, docs/models.md) or two parameter sets of one motion.

Both are solved with the same method and options. The report of A then gains a section
with figures of both — moment arms, forces, activations, β, cost and the certificate's
gap — and a table of where they differ most; ``results_beside.json`` is B's result
document.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from ..io.exports import answers, no_answer
from ..model.params import BETA_MUSCLES, JOINTS, MOMENT_ARMS, MUSCLES
from ..model.problem import Problem
from ..results import SolveResult
from .charts import (
    GAP_FLOOR,
    NO_ANSWER,
    bars,
    log_axis,
    log_bars,
    mark_no_answer,
    plain_ticks,
    series,
    silent_label,
    silent_muscles,
    target_line,
    x_axis,
)
from .common import Section, figure_caption, fmt, markdown_table
from .style import FULL_WIDTH, MUSCLE_STYLE, figure_style, posture_layout, readable_axis

__all__ = ["Beside", "same_postures", "beside_figures", "beside_section", "largest_differences"]


@dataclass(frozen=True)
class Beside:
    """The second problem and its result, shown beside the report's own."""

    problem: Problem
    result: SolveResult


def same_postures(a, b) -> str | None:
    """Why the problems ``a`` and ``b`` cannot be shown side by side (not the same
    postures), or None."""
    if a.n != b.n:
        return f"{b.path} has {b.n} postures, {a.path} {a.n}: the problems must hold the same postures"
    worst = float(np.max(np.abs(np.asarray(a.theta) - np.asarray(b.theta)), initial=0.0))
    if worst > 1e-9:
        k = int(np.argmax(np.max(np.abs(np.asarray(a.theta) - np.asarray(b.theta)), axis=1)))
        return (f"posture {k} of {b.path} is not that of {a.path} (angles differ by up to {np.degrees(worst):.3g}°): "
                "the problems must hold the same postures")
    return None


def _label(problem) -> str:
    return f"{problem.name} ({problem.geometry.kind} geometry)"


#: The extensor mechanism's bands (no muscle of their own): greys, and markers no muscle has.
_BAND_STYLE: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    b: MappingProxyType({"color": c, "marker": k, "linestyle": "-"})
    for b, c, k in (("TE", "0.0", "*"), ("ES", "0.3", "h"), ("RB", "0.45", "p"), ("UB", "0.6", "<"))})
#: The cost's look (no muscle): black dots.
_COST: Mapping[str, Any] = MappingProxyType({"color": "black", "marker": "o", "linestyle": "-"})
#: How the two problems are told apart in every beside figure: the report's problem
#: solid with filled markers (and filled bars), the other dashed with open markers
#: (hatched open bars); colour and marker stay the muscle's.
_SOLID, _DASHED = "-", "--"
#: The other problem's markers: open, and where there are no lines (postures that are
#: no motion) larger, a ring around the report's dot where the two agree; on a line,
#: half a step on.
_OTHER: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "unordered": MappingProxyType({"hollow": True, "markersize": 7}),
    "trajectory": MappingProxyType({"hollow": True, "shift": True})})


def _arm_style(name: str) -> Mapping[str, Any]:
    """The look of a moment arm: its muscle's, or its band's for the extensor mechanism's."""
    part = name.split("/")[0]
    return MUSCLE_STYLE[part] if part in MUSCLE_STYLE else _BAND_STYLE[part]


def _pair(ax, layout: str, x, values: tuple, names, styles, skip: tuple = ((), ())) -> None:
    """``values`` = (A, B), (n, k) each, of the ``names``: A solid with filled markers, B
    dashed with open markers (grouped bars, B hatched, for one posture); the names in
    ``skip[0]`` (``skip[1]``) are not drawn for A (B): silent there."""
    ya, yb = (np.asarray(v, dtype=float) for v in values)
    if layout == "single":  # the panel's title names the joint of an arm: its tendon names the bar
        bars(ax, [n.split("/")[0] for n in names], [(ya[0], None, None, False), (yb[0], None, "/////", True)],
             [str(s["color"]) for s in styles], missing="unidentified")
        return
    for i, name in enumerate(names):
        if name not in skip[0]:
            series(ax, layout, x, ya[:, i], styles[i], label=name, linestyle=_SOLID)
        if name not in skip[1]:
            series(ax, layout, x, yb[:, i], styles[i], label=None if name not in skip[0] else name,
                   linestyle=_DASHED, **_OTHER[layout])
    readable_axis(ax, np.r_[ya.ravel(), yb.ravel()])


def _key(problem, other, layout: str) -> tuple[list, list[str]]:
    """Legend entries saying which look is which problem, for the postures' ``layout``."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if layout == "single":
        return ([Patch(facecolor="0.3", edgecolor="0.3"), Patch(facecolor="white", edgecolor="0.3", hatch="/////")],
                [f"filled bars: {problem.name}", f"hatched, open bars: {other.name}"])
    if layout == "unordered":
        return ([Line2D([], [], color="0.3", linestyle="None", marker="o"),
                 Line2D([], [], color="0.3", linestyle="None", marker="o", markerfacecolor="none", markersize=7)],
                [f"filled: {problem.name}", f"open, larger: {other.name} (a ring round the dot: the same)"])
    return ([Line2D([], [], color="0.3", linestyle="-", marker="o"),
             Line2D([], [], color="0.3", linestyle="--", marker="o", markerfacecolor="none")],
            [f"solid, filled: {problem.name}", f"dashed, open: {other.name}"])


def beside_figures(problem, result, beside: Beside, pos, xlabel: str) -> dict:
    """The comparison's figures by key: ``beside_arms`` (the 13 moment arms of both) and
    ``beside_muscles`` (forces, activations, β, cost and gap of both), drawn as the
    postures need (:func:`~relaxfinger.render.style.posture_layout`); the report's
    problem solid with filled markers, the other dashed with open markers."""
    with figure_style():
        figs = {"beside_arms": _arms_figure(problem, beside.problem, pos, xlabel),
                "beside_muscles": _muscles_figure(problem, result, beside, pos, xlabel)}
        for fig in figs.values():
            plain_ticks(fig)
    return figs


def _arms_figure(problem, other, pos, xlabel: str):
    """The moment arms of both problems at each joint."""
    import matplotlib.pyplot as plt

    layout = posture_layout(problem)
    fig, axes = plt.subplots(1, 3, figsize=(FULL_WIDTH[0], 3.0))
    arms = (problem.moment_arms_m * 1e3, other.moment_arms_m * 1e3)
    for ax, joint in zip(axes, JOINTS, strict=True):
        cols = [k for k, name in enumerate(MOMENT_ARMS) if name.endswith("/" + joint)]
        names = [MOMENT_ARMS[k] for k in cols]
        _pair(ax, layout, pos, (arms[0][:, cols], arms[1][:, cols]), names, [_arm_style(n) for n in names])
        ax.set_title(f"moment arms at the {joint}")
        ax.set_ylabel("moment arm (mm)")
        if layout != "single":  # one posture: the bars are named on the axis
            x_axis(ax, xlabel, ticks=5)
            ax.legend(ncol=2, fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.2))
    fig.legend(*_key(problem, other, layout), loc="outside upper center", ncol=2)
    return fig


def _muscles_figure(problem, result, beside: Beside, pos, xlabel: str):
    """Forces, activations, β, cost and proven gap of both problems, and a legend panel."""
    import matplotlib.pyplot as plt

    other, res_b = beside.problem, beside.result
    layout = posture_layout(problem)
    silent = (silent_muscles(answers(result, "force_N"), problem.params.fmax),
              silent_muscles(answers(res_b, "force_N"), other.params.fmax))
    bad = no_answer(result) | no_answer(res_b)
    fig, axes = plt.subplots(3, 2, figsize=(FULL_WIDTH[0], 6.6))
    muscles = [MUSCLE_STYLE[m] for m in MUSCLES]
    for ax, field, label in ((axes[0, 0], "force_N", "force F (N)"), (axes[0, 1], "activation", "activation a")):
        _pair(ax, layout, pos, (answers(result, field), answers(res_b, field)), MUSCLES, muscles, silent)
        ax.set_ylabel(label)
    _pair(axes[1, 0], layout, pos, (answers(result, "beta"), answers(res_b, "beta")), BETA_MUSCLES,
          [MUSCLE_STYLE[m] for m in BETA_MUSCLES], silent)
    axes[1, 0].set_ylabel("β")
    costs = [np.where(no_answer(r), np.nan, [p.cost for p in r.postures]) for r in (result, res_b)]
    gaps = [np.array([np.nan if p.gap is None else p.gap for p in r.postures]) for r in (result, res_b)]
    target = float(next((p.certificate.tolerance for r in (result, res_b) for p in r.postures
                         if p.certificate and p.certificate.tolerance), 1e-6))
    if layout == "single":
        bars(axes[1, 1], ["cost"], [(costs[0], problem.name, None, False), (costs[1], other.name, "/////", True)],
             ["black"], digits=4)
        log_bars(axes[2, 0], ["proven relative gap"], [(gaps[0], problem.name, None, False),
                                                       (gaps[1], other.name, "/////", True)], ["0.45"], GAP_FLOOR)
    else:
        gap_shown = [np.where(np.isfinite(g), np.maximum(g, GAP_FLOOR), np.nan) for g in gaps]
        log_axis(axes[2, 0], np.r_[gaps[0], gaps[1]], GAP_FLOOR)
        for ax, values in ((axes[1, 1], costs), (axes[2, 0], gap_shown)):
            series(ax, layout, pos, values[0], _COST, markersize=3)
            series(ax, layout, pos, values[1], _COST, linestyle=_DASHED, **{"markersize": 5, **_OTHER[layout]})
    target_line(axes[2, 0], target)
    axes[1, 1].set_ylabel("paper's cost")
    axes[2, 0].set_ylabel("proven relative gap")
    for ax in axes.flat[:5]:
        if layout != "single":
            mark_no_answer(ax, pos, bad, label=False)
            x_axis(ax, xlabel)
    if layout == "single":
        axes[1, 1].legend(fontsize=6, loc="upper left")
    _legend_panel(axes[2, 1], (problem, other), silent, bool(bad.any()), layout)
    return fig


def _legend_panel(ax, problems: tuple, silent: tuple, crosses: bool, layout: str) -> None:
    """The last panel of the muscles' figure: which look is which muscle and which problem,
    the silent muscles (not drawn) and the cross of a posture without an answer."""
    from matplotlib.lines import Line2D

    problem, other = problems
    single = layout == "single"
    handles, labels = _key(problem, other, layout)
    for m in MUSCLES:
        s = MUSCLE_STYLE[m]
        where = ("in both" if m in silent[0] and m in silent[1] else f"with {problem.name}" if m in silent[0]
                 else f"with {other.name}" if m in silent[1] else "")
        # Here the line style tells the problems apart: a muscle is its colour and marker.
        handles.append(Line2D([], [], color=s["color"], marker=s["marker"], linestyle="-" if layout == "trajectory"
                              and where != "in both" else "None",
                              markerfacecolor="white" if where == "in both" else s["color"]))
        if single:
            labels.append(f"{m} (silent {where}: 0)" if where else m)
        else:
            labels.append(silent_label(m, where) + (", not drawn" if where == "in both" else "") if where else m)
    if crosses and not single:
        handles.append(Line2D([], [], **NO_ANSWER))
        labels.append("no answer with either (infeasible or failed)")
    ax.axis("off")
    ax.legend(handles, labels, loc="center", fontsize=6.5, frameon=False)


def largest_differences(result, other_result) -> list[tuple[str, float, int, float, float]]:
    """Per quantity (forces and activations per muscle, β per β muscle, the cost), the
    largest absolute difference over the postures where both have an answer:
    (name, difference, posture, value of the report's problem, value of the other).
    NaN difference where no posture has both."""
    both = ~(no_answer(result) | no_answer(other_result))
    rows = []
    for field, names, unit in (("force_N", MUSCLES, "F {} (N)"), ("activation", MUSCLES, "a {}"),
                               ("beta", BETA_MUSCLES, "β {}")):
        a, b = answers(result, field), answers(other_result, field)
        for i, m in enumerate(names):
            rows.append((unit.format(m), *_largest(a[:, i], b[:, i], both)))
    cost_a = np.array([p.cost for p in result.postures], dtype=float)
    cost_b = np.array([p.cost for p in other_result.postures], dtype=float)
    rows.append(("cost", *_largest(cost_a, cost_b, both)))
    return rows


def _largest(a, b, both) -> tuple[float, int, float, float]:
    d = np.where(both & np.isfinite(a) & np.isfinite(b), np.abs(a - b), np.nan)
    if not np.isfinite(d).any():
        return float("nan"), -1, float("nan"), float("nan")
    k = int(np.nanargmax(d))
    return float(d[k]), k, float(a[k]), float(b[k])


def _gap_summary(result) -> str:
    gaps = [p.gap for p in result.postures if p.gap is not None]
    c = result.counts
    worst = f"largest proven gap {max(gaps):.1e}" if gaps else "no lower bound"
    return f"{c['optimal']} optimal, {c['infeasible']} infeasible, {c['failed']} failed; {worst}"


def beside_section(problem, result, beside: Beside, files: Mapping[str, Mapping[str, str]], number: int = 4) -> Section:
    """The report's section on the other problem: what differs in the inputs, both
    certificates, the figures (numbered from ``number``, each with its caption) and the
    table of the largest differences."""
    other, res_b = beside.problem, beside.result
    arms_diff = np.abs(problem.moment_arms_m - other.moment_arms_m) * 1e3
    k = np.unravel_index(int(np.argmax(arms_diff)), arms_diff.shape)
    fmax = [(m, fmt(problem.params.fmax[i]), fmt(other.params.fmax[i])) for i, m in enumerate(MUSCLES)]
    lines = [
        f"The same {problem.n} postures solved with **{other.name}** ({other.path}) by the same method and options; "
        f"its result document is `results_beside.json`. Filled markers (solid lines, filled bars): "
        f"{_label(problem)}; open markers (dashed lines, hatched open bars): {_label(other)}.",
        "",
        f"- moment arms of {problem.name}: {problem.geometry.describe()}",
        f"- moment arms of {other.name}: {other.geometry.describe()}",
        (f"- the moment arms differ most for {MOMENT_ARMS[k[1]]} at posture {k[0]}: "
         f"{problem.moment_arms_m[k] * 1e3:.3g} mm beside {other.moment_arms_m[k] * 1e3:.3g} mm"
         if arms_diff[k] > 0 else "- the moment arms are the same"),
        f"- certificate of {problem.name}: {_gap_summary(result)}",
        f"- certificate of {other.name}: {_gap_summary(res_b)}",
        "",
    ] + markdown_table(["muscle", f"Fmax (N), {problem.name}", f"Fmax (N), {other.name}"], fmax) + [""]
    captions = _captions(problem, result, beside)
    lines += figure_caption(number, files["beside_arms"], captions[0], alt="moment arms") + [""]
    lines += figure_caption(number + 1, files["beside_muscles"], captions[1], alt="muscles beside") + [""]
    lines += ["Where they differ most (over the postures where both have an answer):", ""]
    rows = [(name, fmt(d), "–" if p < 0 or d == 0 else str(p), fmt(a), fmt(b))
            for name, d, p, a, b in largest_differences(result, res_b)]
    lines += markdown_table(["quantity", "largest difference", "at posture", problem.name, other.name], rows)
    return (f"Beside {other.name}", lines)


def _captions(problem, result, beside: Beside) -> tuple[str, str]:
    """The captions of the two beside figures, for the postures' layout."""
    other, res_b = beside.problem, beside.result
    layout = posture_layout(problem)
    against = {"single": "at the one posture, as grouped bars (filled: {a}; hatched, open: {b}), values written",
               "unordered": "at each posture (markers without lines: the postures are not one motion; "
                            "filled: {a}, open: {b})",
               "trajectory": "against {x} (solid lines, filled markers: {a}; dashed, open: {b})"}[layout].format(
        a=problem.name, b=other.name,
        x="the motion's time (s)" if problem.times is not None else "the posture index (0-based)")
    arms = (f"The 13 moment arms (mm) at the DIP, PIP and MCP of both problems {against}. A muscle's tendon has its "
            "muscle's colour and marker, the extensor mechanism's bands (TE, ES, RB, UB) greys with markers of "
            "their own.")
    silent = (silent_muscles(answers(result, "force_N"), problem.params.fmax),
              silent_muscles(answers(res_b, "force_N"), other.params.fmax))
    muscles = (f"Forces, activations and β of both problems, their paper's cost and the proven relative gap "
               f"(log axis, the certificate's target dashed, gaps below {GAP_FLOOR:.0e} drawn at that floor) "
               f"{against}. Each muscle has its colour and marker, as in every figure; here "
               + {"single": "filled and hatched bars tell", "unordered": "filled and open markers tell",
                  "trajectory": "the line style and filled or open markers tell"}[layout] + " the problems apart.")
    for names, where in ((sorted(set(silent[0]) & set(silent[1])), "with both"),
                         (sorted(set(silent[0]) - set(silent[1])), f"with {problem.name} only"),
                         (sorted(set(silent[1]) - set(silent[0])), f"with {other.name} only")):
        if names:
            muscles += (f" Silent (0 at every posture) {where}: {', '.join(names)}, not drawn there, named in "
                        "the legend.")
    if (no_answer(result) | no_answer(res_b)).any() and layout != "single":
        muscles += (" A posture without an answer with either problem is a gap and a cross (×) at the foot of "
                    "each panel.")
    return arms, muscles
