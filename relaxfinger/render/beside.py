"""A report's comparison with a second problem of the same postures (``relaxfinger
report A.toml --beside B.toml``): two geometries (MyoHand's moment arms beside the
default law, docs/models.md) or two parameter sets of one motion.

Both are solved with the same method and options. The report of A then gains a section
with figures of both — moment arms, forces, activations, β, cost and the certificate's
gap — and a table of where they differ most; ``results_beside.json`` is B's result
document.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..io.exports import answers, no_answer
from ..model.params import BETA_MUSCLES, JOINTS, MOMENT_ARMS, MUSCLES
from ..model.problem import Problem
from ..results import SolveResult
from .common import COLORS, Section, fmt, markdown_table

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


def _lines(ax, pos, ya, yb, names, colors) -> None:
    for i, name in enumerate(names):
        ax.plot(pos, ya[:, i], color=colors[i], lw=1.6, label=name)
        ax.plot(pos, yb[:, i], color=colors[i], lw=1.2, ls="--")


def beside_figures(problem, result, beside: Beside, pos, xlabel: str) -> dict:
    """The comparison's figures by key: ``beside_arms`` (the 13 moment arms of both) and
    ``beside_muscles`` (forces, activations, β, cost and gap of both); solid lines are
    the report's problem, dashed the other."""
    import matplotlib.pyplot as plt

    other, res_b = beside.problem, beside.result
    figs = {}
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    arms_a, arms_b = problem.moment_arms_m * 1e3, other.moment_arms_m * 1e3
    for ax, joint in zip(axes, JOINTS, strict=True):
        cols = [k for k, name in enumerate(MOMENT_ARMS) if name.endswith("/" + joint)]
        names = [MOMENT_ARMS[k] for k in cols]
        _lines(ax, pos, arms_a[:, cols], arms_b[:, cols], names, [f"C{i}" for i in range(len(cols))])
        ax.set_title(f"moment arms at the {joint}")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("moment arm (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.suptitle(f"solid: {_label(problem)}; dashed: {_label(other)}")
    figs["beside_arms"] = fig

    fig, axes = plt.subplots(2, 2, figsize=(12, 8), constrained_layout=True)
    colors = [COLORS[m] for m in MUSCLES]
    for ax, field, label in ((axes[0, 0], "force_N", "force (N)"), (axes[0, 1], "activation", "activation a")):
        _lines(ax, pos, answers(result, field), answers(res_b, field), MUSCLES, colors)
        ax.set_ylabel(label)
    _lines(axes[1, 0], pos, answers(result, "beta"), answers(res_b, "beta"), BETA_MUSCLES,
           [COLORS[m] for m in BETA_MUSCLES])
    axes[1, 0].set_ylabel("β")
    ax = axes[1, 1]
    twin = ax.twinx()  # the gap on its own (log) scale
    for res, ls, name in ((result, "-", problem.name), (res_b, "--", other.name)):
        cost = np.where(no_answer(res), np.nan, [p.cost for p in res.postures])
        ax.plot(pos, cost, "k", ls=ls, lw=1.4, label=f"cost, {name}")
        gap = np.array([np.nan if p.gap is None else max(p.gap, 1e-17) for p in res.postures])
        twin.plot(pos, gap, color="C3", ls=ls, lw=1.0, label=f"proven gap, {name}")
    ax.set_ylabel("paper's cost")
    twin.set_ylabel("proven relative gap (dotted: the 1e-6 target)", color="C3")
    twin.axhline(1e-6, color="C3", lw=0.8, ls=":")
    twin.set_yscale("log")
    twin.set_ylim(1e-17, 1e-3)  # a fixed scale: gaps at rounding level stay flat at the foot
    twin.legend(fontsize=7, loc="center right")
    for ax in axes.flat:
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2, loc="upper center")
    fig.suptitle(f"solid: {_label(problem)}; dashed: {_label(other)}")
    figs["beside_muscles"] = fig
    return figs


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


def beside_section(problem, result, beside: Beside, files: dict[str, str]) -> Section:
    """The report's section on the other problem: what differs in the inputs, both
    certificates, the figures and the table of the largest differences."""
    other, res_b = beside.problem, beside.result
    arms_diff = np.abs(problem.moment_arms_m - other.moment_arms_m) * 1e3
    k = np.unravel_index(int(np.argmax(arms_diff)), arms_diff.shape)
    fmax = [(m, fmt(problem.params.fmax[i]), fmt(other.params.fmax[i])) for i, m in enumerate(MUSCLES)]
    lines = [
        f"The same {problem.n} postures solved with **{other.name}** ({other.path}) by the same method and options; "
        f"its result document is `results_beside.json`. Solid lines: {_label(problem)}; dashed: {_label(other)}.",
        "",
        f"- moment arms of {problem.name}: {problem.geometry.describe()}",
        f"- moment arms of {other.name}: {other.geometry.describe()}",
        (f"- the moment arms differ most for {MOMENT_ARMS[k[1]]} at posture {k[0]}: "
         f"{problem.moment_arms_m[k] * 1e3:.3g} mm beside {other.moment_arms_m[k] * 1e3:.3g} mm"
         if arms_diff[k] > 0 else "- the moment arms are the same"),
        f"- certificate of {problem.name}: {_gap_summary(result)}",
        f"- certificate of {other.name}: {_gap_summary(res_b)}",
        "",
    ] + markdown_table(["muscle", f"Fmax (N), {problem.name}", f"Fmax (N), {other.name}"], fmax) + [
        "", f"![moment arms]({files['beside_arms']})", "", f"![muscles]({files['beside_muscles']})", "",
        "Where they differ most (over the postures where both have an answer):", ""]
    rows = [(name, fmt(d), "–" if p < 0 or d == 0 else str(p), fmt(a), fmt(b))
            for name, d, p, a, b in largest_differences(result, res_b)]
    lines += markdown_table(["quantity", "largest difference", "at posture", problem.name, other.name], rows)
    return (f"Beside {other.name}", lines)
