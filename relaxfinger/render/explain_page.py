"""The page of ``relaxfinger explain --html``: one self-contained HTML file with the
explanation's text and three figures, each embedded as PNG with its caption and its SVG
and PDF (vector graphics for a paper) embedded as downloads, so the page opens offline
and nothing beside it is needed.

The figures: each muscle's φ_i(r) with its convex quadratic under-estimator, the merit
and the residual per sweep of the alternation, and the local optima of 20-start SLSQP
relative to the certified optimum. :func:`figures` returns them as matplotlib figures;
the numbers come from :func:`relaxfinger.studies.explain.figure_data`.
"""

from __future__ import annotations

import base64
import contextlib
import html
import tempfile
from pathlib import Path

import numpy as np

from ..io.stops import entered
from ..io.stream import write_file
from ..model.params import MUSCLES
from ..studies.compare import AT_OPTIMUM
from ..studies.explain import figure_data
from .style import FULL_WIDTH, HALF_WIDTH, MUSCLE_STYLE, figure_style, readable_axis, save_figure

#: |cost/optimum − 1| below this is drawn at it: the rounding of two equal costs.
ROUNDING = 1e-16

_KINDS = {"svg": "image/svg+xml", "pdf": "application/pdf"}


def _phi_figure(data: dict):
    """φ_i(r) of each muscle up to its capacity, with (1 + κ_i) r² under it."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(FULL_WIDTH[0], 4.2))
    for ax, m in zip(axes.flat, MUSCLES, strict=True):
        d = data["phi"][m]
        style = MUSCLE_STYLE[m]
        ax.plot(d["r"], d["phi"], color=style["color"], marker=style["marker"], markevery=50, label="φ(r)")
        ax.plot(d["r"], d["floor"], color="0.45", ls="--", lw=1.0, label="(1 + κ) r²")  # grey: seen on EDC's black
        ax.set_title(f"{m} (κ = {d['kappa']:.3g})")
    for ax in axes[1]:
        ax.set_xlabel("force ratio r = F/Fmax")
    for ax in axes[:, 0]:
        ax.set_ylabel("cost φ")
    axes[0, 0].legend(loc="upper left")
    return fig


def _value_panel(ax, values, label: str, log: bool) -> None:
    """One series against the sweep: a line over several sweeps, a point with its
    number written beside it when there is one."""
    sweeps = np.arange(1, len(values) + 1)
    v = np.asarray(values, dtype=float)
    shown = v > 0 if log else np.isfinite(v)
    ax.plot(sweeps[shown], v[shown], color="k", marker="o")
    if log:
        ax.set_yscale("log")
    if v.size == 1:
        ax.annotate(f"{v[0]:.6g}", (1, v[0]), xytext=(8, 0), textcoords="offset points", va="center")
        ax.set_xlim(0.5, 2.0)
        if log and v[0] > 0:
            ax.set_ylim(v[0] / 10, v[0] * 10)
    if not log:
        readable_axis(ax, v)
    if v.size <= 10:
        ax.set_xticks(sweeps)
    else:
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("sweep")
    ax.set_ylabel(label)


def _merit_figure(data: dict):
    """The merit L and the equilibrium residual per sweep of the alternation."""
    import matplotlib.pyplot as plt

    trace = data["trace"]
    fig, axes = plt.subplots(1, 2, figsize=(FULL_WIDTH[0], 2.4))
    if not trace:
        for ax in axes:
            ax.text(0.5, 0.5, "no sweep: the load is zero, answered without a QP", ha="center", va="center",
                    transform=ax.transAxes)
            ax.set_axis_off()
        return fig
    _value_panel(axes[0], [t["merit"] for t in trace], "merit L", log=False)
    _value_panel(axes[1], [t["residual"] for t in trace], "residual ‖c‖ (N·m)", log=True)
    return fig


def end_points(data: dict) -> dict:
    """The SLSQP starts against the reference (the certified optimum, else the lowest
    SLSQP cost): ``deviation`` cost/reference − 1 of each start (sorted), ``reference``
    ("optimum" or "lowest"), ``at`` how many are within :data:`AT_OPTIMUM` of it, and
    ``others`` the other end points as (deviation, starts), those within AT_OPTIMUM of
    each other counted as one."""
    costs = np.asarray(data["multistart"], dtype=float)
    if costs.size == 0:
        return {"deviation": costs, "reference": None, "at": 0, "others": []}
    reference = "optimum" if data["optimum"] is not None else "lowest"
    ref = data["optimum"] if data["optimum"] is not None else float(costs.min())
    dev = costs / ref - 1.0 if ref > 0 else costs - ref
    at = np.abs(dev) <= AT_OPTIMUM
    others: list[list] = []
    for d in dev[~at]:
        if others and d - others[-1][0] <= AT_OPTIMUM * (1 + abs(others[-1][0])):
            others[-1][1] += 1
        else:
            others.append([float(d), 1])
    return {"deviation": dev, "reference": reference, "at": int(at.sum()), "others": [tuple(o) for o in others]}


def _multistart_figure(data: dict):
    """|cost/optimum − 1| of each SLSQP start on a log axis: a spread of rounding is
    drawn as what it is, every start at the optimum, not as an axis of 1e-17 steps."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    ends = end_points(data)
    dev = ends["deviation"]
    fig, ax = plt.subplots(figsize=HALF_WIDTH)
    if dev.size == 0:
        ax.text(0.5, 0.5, "no SLSQP start succeeded", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return fig
    x = np.arange(1, dev.size + 1)
    y = np.maximum(np.abs(dev), ROUNDING)
    at = np.abs(dev) <= AT_OPTIMUM
    ax.axhspan(ROUNDING / 10, AT_OPTIMUM, color="0.9", lw=0)
    # Below c*: a start that leaves the constraints by their tolerance.
    for where, marker, label in ((at, "o", "at c* (within 1e-6)"), (~at & (dev > 0), "s", "above c*"),
                                 (~at & (dev < 0), "v", "below c*")):
        if where.any():
            ax.plot(x[where], y[where], ls="none", marker=marker, color="k", mfc="k" if marker == "o" else "white",
                    label=label)
    ax.set_yscale("log")
    ax.set_ylim(ROUNDING / 10, max(1.0, 10 * float(y.max())))
    ax.set_xlim(0, dev.size + 1)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("SLSQP start (sorted by cost)")
    ax.set_ylabel("|cost / c* − 1|")
    fig.legend(loc="outside upper center", ncol=3, frameon=False)
    return fig


def figures(data: dict) -> dict:
    """The page's matplotlib figures by key (``phi``, ``merit``, ``multistart``) from
    :func:`relaxfinger.studies.explain.figure_data`, in
    :func:`relaxfinger.render.style.figure_style`."""
    with figure_style():
        return {"phi": _phi_figure(data), "merit": _merit_figure(data), "multistart": _multistart_figure(data)}


def captions(data: dict) -> dict[str, str]:
    """What each figure shows, with this posture's numbers."""
    trace = data["trace"]
    if not trace:
        merit = "No sweep: a zero load is answered without any QP."
    elif len(trace) == 1:
        merit = (f"The alternation needed a single sweep: merit L = {trace[0]['merit']:.6g} and equilibrium "
                 f"residual {trace[0]['residual']:.3g} N·m after it (shown as one value each), before the "
                 "active-set polish makes the equilibrium exact.")
    else:
        merit = (f"The merit L = Σφ + λᵀc + ρ/2‖c‖² (left) and the equilibrium residual ‖c‖ (right, log axis) "
                 f"over the {len(trace)} sweeps of the alternation, before the active-set polish makes the "
                 "equilibrium exact.")
    return {"phi": "Each muscle's cost φ_i as a function of its force ratio r = F/Fmax up to its capacity (solid, "
                   "the muscle's colour and marker) and the convex quadratic (1 + κ_i) r² below it (dashed), "
                   "which the certificate's lower bound uses.",
            "merit": merit, "multistart": _multistart_caption(data)}


def _multistart_caption(data: dict) -> str:
    """The multistart figure's caption: where the starts ended."""
    ends = end_points(data)
    dev = ends["deviation"]
    n, starts = int(dev.size), data["starts"]
    if n == 0:
        return f"None of the {starts} SLSQP starts (random, seed 0) succeeded at this posture."
    ref = ("the certified optimum c*" if ends["reference"] == "optimum" else
           f"the lowest SLSQP cost c* (no certified optimum: the posture is {data['status']})")
    head = (f"Where the {n} successful SLSQP starts of {starts} (random, seed 0) ended, against {ref}: "
            "|cost/c* − 1| on a log axis, below 1e-16 (the rounding of two equal costs) at 1e-16; grey: within "
            "1e-6 of c*. ")
    at = ends["at"]
    largest = float(np.max(np.abs(dev[np.abs(dev) <= AT_OPTIMUM]), initial=0.0))
    if at == n:
        return head + (f"All {n} end at c*: their costs differ from it by at most {largest:.1e} (relative), "
                       "the solver's tolerance and rounding.")
    others = ", ".join(f"{d:+.3g} ({c} start{'s' if c > 1 else ''})" for d, c in ends["others"])
    return head + (f"{at} of {n} end at c* (within {largest:.1e}); the others at cost/c* − 1 = {others}."
                   if at else f"None ends at c*; they end at cost/c* − 1 = {others}.")


def _page(problem, k: int, text: str, blocks: list[str]) -> str:
    title = f"relaxfinger explain: {html.escape(problem.name)}, posture {k}"
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>relaxfinger explain</title>"
            "<style>body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}img{max-width:100%}"
            "figure{margin:1em 0}figcaption{max-width:60em}"
            "pre{background:#f6f6f6;padding:1em;overflow:auto;font-size:12px}</style></head><body>"
            f"<h1>{title}</h1><pre>{html.escape(text)}</pre>" + "".join(blocks) + "</body></html>\n")


def write_explain_html(problem, k: int, text: str, facts: dict, path) -> None:
    """Write :func:`explain_html` to the file ``path`` (as every output is written:
    :func:`relaxfinger.io.stream.write_file`)."""
    write_file(str(path), explain_html(problem, k, text, facts))


def explain_html(problem, k: int, text: str, facts: dict) -> str:
    """The page of posture ``k`` (``text`` and ``facts`` from
    :func:`relaxfinger.studies.explain.explain`): one self-contained HTML file, each
    figure a PNG with its caption and its SVG and PDF as embedded downloads."""
    data = figure_data(problem, k, facts)
    text_of = captions(data)
    titles = {"phi": "φ and its under-estimator", "merit": "merit per sweep", "multistart": "multistart landscape"}
    blocks = []
    with contextlib.ExitStack() as stack:
        tmp = entered(stack, tempfile.TemporaryDirectory)  # a stop cannot leave it behind
        stack.enter_context(figure_style())
        for number, (key, fig) in enumerate(figures(data).items(), start=1):
            files = save_figure(fig, Path(tmp), key)
            raw = {fmt: base64.b64encode((Path(tmp) / name).read_bytes()).decode("ascii")
                   for fmt, name in files.items()}
            links = ", ".join(f'<a download="{files[fmt]}" href="data:{kind};base64,{raw[fmt]}">{fmt.upper()}</a>'
                              for fmt, kind in _KINDS.items())
            blocks.append(f"<h2>{html.escape(titles[key])}</h2><figure><img alt=\"{html.escape(titles[key])}\" "
                          f"src=\"data:image/png;base64,{raw['png']}\"><figcaption><em>Figure {number}. "
                          f"{html.escape(text_of[key])}</em> Vector graphics: {links}.</figcaption></figure>")
    return _page(problem, k, text, blocks)
