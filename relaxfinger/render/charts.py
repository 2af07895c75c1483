"""The drawing that the report's figures and those beside a second problem share: a
quantity per posture drawn as its postures need it (:func:`relaxfinger.render.style.posture_layout`:
lines for a motion, markers without lines for postures that are not one, bars for one
posture), the cross of a posture without an answer, silent muscles, log axes with a
floor, tick labels without offsets, and a figure's Markdown with its caption.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np

from ..model.params import MUSCLES
from .common import fmt

__all__ = ["NO_ANSWER", "SILENT_RATIO", "GAP_FLOOR", "silent_muscles", "silent_label", "series", "mark_no_answer",
           "x_axis", "line_label", "log_axis", "target_line", "bars", "log_bars", "no_answer_text", "plain_ticks",
           "legend"]

#: How a figure marks a posture without an answer: a cross at the foot of the panel
#: (no muscle has the marker "x"), where the lines have a gap.
NO_ANSWER: Mapping[str, Any] = MappingProxyType(
    {"linestyle": "None", "marker": "x", "markersize": 6, "markeredgewidth": 1.4, "color": "black"})
#: A muscle whose force is at most this fraction of its Fmax carries no force (the
#: certificate's test of a silent muscle, relaxfinger.certificate.certify).
SILENT_RATIO = 1e-9
#: Relative gaps below this are rounding (double precision): drawn at it.
GAP_FLOOR = 1e-16
#: About this many markers on a line of a motion (more would hide the line).
_MARKERS_PER_LINE = 12


def silent_muscles(forces, fmax) -> list[str]:
    """The muscles that carry no force (≤ :data:`SILENT_RATIO` · Fmax) at every posture
    with an answer; ``forces`` (n, 6) N, NaN in the rows of postures without one. None
    without any answer."""
    f = np.asarray(forces, dtype=float)
    rows = np.isfinite(f).all(axis=1)
    if not rows.any():
        return []
    quiet = np.all(f[rows] <= SILENT_RATIO * np.asarray(fmax, dtype=float), axis=0)
    return [m for m, q in zip(MUSCLES, quiet, strict=True) if q]


def silent_label(muscle: str, where: str = "") -> str:
    """The legend's entry of a silent muscle (not drawn)."""
    return f"{muscle} (silent{' ' + where if where else ''}: 0 at every posture)"


def series(ax, layout: str, x, y, style: Mapping[str, Any], **kw) -> None:
    """``y`` against ``x`` in ``style`` (color, marker, linestyle): a line with a marker
    every few points for a ``"trajectory"`` (a gap where y is NaN, a dot at a point with
    no neighbour), markers alone for ``"unordered"``. ``kw``: ``label``,
    ``linestyle`` (instead of the style's), ``hollow`` (open markers), ``shift`` (the
    markers half a step on, so that a second line's do not cover the first's), and the
    rest goes to ``ax.plot``."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    hollow, shift = kw.pop("hollow", False), kw.pop("shift", False)
    look = {"color": style["color"], "marker": style["marker"],
            "linestyle": kw.pop("linestyle", style["linestyle"]),
            "markerfacecolor": "none" if hollow else style["color"], "markeredgecolor": style["color"]}
    look.update(kw)
    if layout != "trajectory":
        look["linestyle"] = "None"
        ax.plot(x, y, **look)
        return
    step = max(1, len(x) // _MARKERS_PER_LINE)
    look.setdefault("markevery", (step // 2, step) if shift and step > 1 else step)
    ax.plot(x, y, **look)
    ok = np.isfinite(y)
    alone = ok & ~np.r_[False, ok[:-1]] & ~np.r_[ok[1:], False]
    if alone.any() and look["markevery"] != 1:
        ax.plot(x[alone], y[alone], linestyle="None", marker=look["marker"], color=look["color"],
                markerfacecolor=look["markerfacecolor"])


def mark_no_answer(ax, x, bad, label: bool = True) -> None:
    """A cross at the foot of ``ax`` at each posture without an answer (``bad``)."""
    bad = np.asarray(bad, dtype=bool)
    if bad.any():
        ax.plot(np.asarray(x)[bad], np.zeros(int(bad.sum())), transform=ax.get_xaxis_transform(), clip_on=False,
                label="no answer (infeasible or failed)" if label else None, **NO_ANSWER)


def x_axis(ax, label: str, ticks: int | None = None) -> None:
    """The posture axis' label; whole-number ticks for the posture index (postures are
    counted); at most ``ticks`` intervals (a narrow panel needs few)."""
    from matplotlib.ticker import MaxNLocator

    ax.set_xlabel(label)
    ax.xaxis.set_major_locator(MaxNLocator(nbins=ticks or "auto", integer=label == "posture"))


def line_label(ax, y: float, text: str, below: bool = False) -> None:
    """Write ``text`` on (or ``below``) the horizontal line at ``y``, at the right end of
    ``ax`` (a label on the line itself, no legend to look up)."""
    from matplotlib.transforms import blended_transform_factory

    ax.annotate(text, (0.99, y), xycoords=blended_transform_factory(ax.transAxes, ax.transData),
                xytext=(0, -2 if below else 2), textcoords="offset points", ha="right",
                va="top" if below else "bottom", fontsize=6, color="0.3")


def log_axis(ax, values, floor: float) -> np.ndarray:
    """A log y axis for ``values`` (≥ 0) that holds ``floor``: the values below it are
    returned at the floor (to be drawn there) and a dotted line marks it, labelled; the
    axis spans a decade below the floor to a decade above the largest value (three
    decades above the floor at least)."""
    v = np.asarray(values, dtype=float)
    shown = np.where(np.isfinite(v), np.maximum(v, floor), np.nan)
    top = float(np.nanmax(shown)) if np.isfinite(shown).any() else floor
    ax.set_yscale("log")
    ax.set_ylim(floor / 10.0, max(top * 10.0, floor * 1e3))  # three decades at least: no minor-tick labels
    ax.axhline(floor, color="0.5", linewidth=0.8, linestyle=(0, (1, 2)))
    line_label(ax, floor, f"floor {floor:.0e}", below=True)  # the values are drawn above it
    return shown


def target_line(ax, target: float) -> None:
    """The certificate's gap target on a gap axis: a dashed line, labelled, in view."""
    ax.axhline(target, color="black", linewidth=0.8, linestyle=(0, (4, 2)))
    ax.set_ylim(top=max(ax.get_ylim()[1], 30 * target))
    line_label(ax, target, f"target {target:g}")


def bars(ax, names: Sequence[str], groups: Sequence[tuple], colors: Sequence[str], digits: int = 3,
         missing: str = "–") -> None:
    """Bars of one posture: one group per name, one bar per entry of ``groups``, each
    ``(values, label, hatch, hollow)``, in the names' ``colors`` (hollow: white with a
    coloured edge and hatch); each bar's value written above it (``missing`` where there
    is none). The y axis starts at 0 and leaves room for the labels."""
    x = np.arange(len(names))
    width = 0.8 / len(groups)
    top = 0.0
    for g, (values, label, hatch, hollow) in enumerate(groups):
        v = np.asarray(values, dtype=float)
        at = x + (g - (len(groups) - 1) / 2) * width
        drawn = ax.bar(at, np.nan_to_num(v), width * 0.9, label=label, hatch=hatch,
                       color=["white" if hollow else c for c in colors], edgecolor=list(colors), linewidth=1.0)
        ax.bar_label(drawn, labels=[fmt(u, digits, missing) for u in v], fontsize=6, padding=1.5,
                     rotation=90 if len(groups) > 1 else 0)
        top = max(top, float(np.nanmax(np.r_[v, 0.0])))
    ax.set_xticks(x, list(names))
    if len(names) == 1:
        ax.set_xlim(-1.0, 1.0)
    ax.set_ylim(0.0, top * (1.45 if len(groups) > 1 else 1.25) if top > 0 else 1.0)
    ax.grid(axis="x", visible=False)


def log_bars(ax, names: Sequence[str], groups: Sequence[tuple], colors: Sequence[str], floor: float) -> None:
    """Bars on a log axis (:func:`log_axis` with its ``floor``): one group
    per name, one bar per entry of ``groups`` (``(values, label, hatch, hollow)``), each
    rising from the foot of the axis, its value written above it."""
    v = np.array([np.asarray(g[0], dtype=float) for g in groups])
    log_axis(ax, v.ravel(), floor)
    bottom = ax.get_ylim()[0]
    x = np.arange(len(names))
    width = 0.8 / len(groups) if len(names) > 1 or len(groups) > 1 else 0.5
    for g, (values, label, hatch, hollow) in enumerate(groups):
        shown = np.maximum(np.asarray(values, dtype=float), floor)
        at = x + (g - (len(groups) - 1) / 2) * width
        drawn = ax.bar(at, np.nan_to_num(shown - bottom), width * 0.9, bottom=bottom, label=label, hatch=hatch,
                       color=["white" if hollow else c for c in colors], edgecolor=list(colors), linewidth=1.0)
        ax.bar_label(drawn, labels=[fmt(u, 2) for u in np.asarray(values, dtype=float)], fontsize=6, padding=1.5)
    ax.set_xticks(x, list(names))
    ax.set_xlim(-0.8, len(names) - 0.2)
    ax.grid(axis="x", visible=False)


def no_answer_text(ax, status: str) -> None:
    """A one-posture panel of a posture without an answer says so instead of empty bars."""
    if status != "optimal":
        ax.text(0.5, 0.5, f"no answer: {status}", transform=ax.transAxes, ha="center", va="center",
                color="black", fontsize=10)


def _tick(v, _pos=None) -> str:
    """A tick label: the number itself (no offset, no ×10^k on the axis), rounding noise
    removed (0.30000000000000004 is 0.3), the exponent without a leading zero (5e-7)."""
    return f"{float(f'{v:.12g}'):g}".replace("e-0", "e-").replace("e+0", "e+")


def plain_ticks(fig) -> None:
    """Every linear axis of ``fig`` labels its ticks with the numbers themselves, so no
    axis carries an offset or a ×10^k label (a reader of 2.5e-06 needs no arithmetic)."""
    from matplotlib.ticker import FuncFormatter, ScalarFormatter

    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if isinstance(axis.get_major_formatter(), ScalarFormatter):  # not named ticks, not a log axis
                axis.set_major_formatter(FuncFormatter(_tick))


def legend(ax, extra: Sequence[tuple[Mapping[str, Any], str]] = (), ncol: int = 4, top: bool = False,
           entries: Sequence[tuple[Any, str]] | None = None) -> None:
    """``ax``'s legend of what is drawn (or the (handle, label) ``entries``), and on rows
    of their own ``extra`` entries (style, label) of what is not drawn (a silent muscle:
    its marker, no line), at most ``ncol`` entries a row. With ``top``, the legend sits
    above all panels of the figure, in a strip kept free for it."""
    from matplotlib.lines import Line2D

    if entries is None:
        handles, labels = ax.get_legend_handles_labels()
    else:
        handles, labels = [e[0] for e in entries], [e[1] for e in entries]
    missing = [(Line2D([], [], linestyle="None", marker=s["marker"], color=s["color"], markerfacecolor="white"), t)
               for s, t in extra]
    if not handles and not missing:
        return
    ncol = max(1, min(ncol, max(len(handles), len(missing))))
    blank = (Line2D([], [], linestyle="None"), "")
    rows = []
    for part in (list(zip(handles, labels, strict=True)), missing):
        for k in range(0, len(part), ncol):
            rows.append(part[k:k + ncol] + [blank] * (ncol - len(part[k:k + ncol])))
    # matplotlib fills a legend column by column: this order shows the rows above.
    cells = [rows[r][c] for c in range(ncol) for r in range(len(rows))]
    h, t = [c[0] for c in cells], [c[1] for c in cells]
    if not top:
        ax.legend(h, t, ncol=ncol)
        return
    fig = ax.get_figure()
    strip = (0.15 * len(rows) + 0.06) / fig.get_figheight()  # the legend's rows (inches) as a share of the figure
    fig.get_layout_engine().set(rect=(0.0, 0.0, 1.0, 1.0 - strip))
    drawn = ax.legend(h, t, ncol=ncol, loc="upper center", bbox_to_anchor=(0.5, 1.0), bbox_transform=fig.transFigure,
                      frameon=False)
    drawn.set_in_layout(False)
