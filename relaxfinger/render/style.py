"""One look for every figure relaxfinger draws: a colour, a marker and a line style per
muscle (readable without colour, the Okabe–Ito palette for colour-blind readers), print
sizes, axes without offset labels, and every figure written as PNG (for the page), SVG
and PDF (for a paper).

    with figure_style():
        fig, ax = plt.subplots(figsize=FULL_WIDTH)
        ...
    files = save_figure(fig, folder, "muscles")   # fig_muscles.png, .svg, .pdf

:func:`posture_layout` says which chart a problem's postures need: bars for one posture,
lines against the time or the posture index for a trajectory, points for postures that
are not a motion.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ..model.params import BETA_MUSCLES, MUSCLES

__all__ = ["MUSCLE_STYLE", "COLORS", "FORMATS", "FULL_WIDTH", "HALF_WIDTH", "RC", "figure_style", "save_figure",
           "posture_layout", "readable_axis", "TRAJECTORY_STEP_RAD"]

#: Okabe & Ito (2008)'s colour-blind-safe palette, one colour per muscle, with a marker
#: and a line style each, so that a figure printed in grey still tells the muscles apart.
MUSCLE_STYLE: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    m: MappingProxyType({"color": c, "marker": k, "linestyle": s})
    for m, c, k, s in zip(MUSCLES, ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#000000"),
                          ("o", "s", "^", "v", "D", "P"), ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (3, 1))),
                          strict=True)})
#: The colour of each muscle (and of each β muscle: β_j is drawn in its muscle's colour).
COLORS: Mapping[str, str] = MappingProxyType({m: str(s["color"]) for m, s in MUSCLE_STYLE.items()})
assert set(BETA_MUSCLES) <= set(COLORS)
#: The files every figure is written as: PNG for the HTML page and the Markdown, SVG and
#: PDF (vector graphics) for a paper.
FORMATS: tuple[str, ...] = ("png", "svg", "pdf")
#: Print sizes (inches): a two-column figure of a journal page, and a one-column one.
FULL_WIDTH: tuple[float, float] = (7.2, 4.8)
HALF_WIDTH: tuple[float, float] = (3.5, 2.8)
#: matplotlib settings of every figure: print-size fonts, no offset labels on the axes
#: (``1e-16+2.79e-6`` tells a reader nothing), reproducible SVG and PDF files.
RC: Mapping[str, Any] = MappingProxyType({
    "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "legend.fontsize": 7, "xtick.labelsize": 7,
    "ytick.labelsize": 7, "lines.linewidth": 1.2, "lines.markersize": 4, "axes.grid": True, "grid.alpha": 0.3,
    "axes.formatter.useoffset": False, "axes.formatter.limits": (-3, 4), "figure.dpi": 100, "savefig.dpi": 150,
    "svg.hashsalt": "relaxfinger", "svg.fonttype": "none", "pdf.fonttype": 42, "figure.constrained_layout.use": True,
})
#: Consecutive postures at most this far apart (rad, every joint) are a motion, drawn as
#: lines; farther apart they are a set of postures, drawn as points. 20° holds the
#: closing–opening motion sampled at 25 positions (13° a step at the PIP).
TRAJECTORY_STEP_RAD = np.radians(20.0)


@contextlib.contextmanager
def figure_style() -> Iterator[None]:
    """Matplotlib (Agg backend) with :data:`RC` for the figures made inside."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with plt.rc_context(dict(RC)):  # type: ignore[arg-type]  # matplotlib types the keys as literals
        yield


def save_figure(fig: Any, folder: Path, key: str) -> dict[str, str]:
    """Write ``fig`` as ``fig_<key>.png``, ``.svg`` and ``.pdf`` into ``folder`` and close
    it; returns {format: file name}. The SVG and PDF carry no date, so the same figure
    gives the same bytes."""
    import matplotlib.pyplot as plt

    files = {}
    for fmt in FORMATS:
        files[fmt] = f"fig_{key}.{fmt}"
        metadata = {"Date": None} if fmt in ("svg", "pdf") else None
        if fmt == "pdf":
            metadata = {"CreationDate": None, "ModDate": None}
        fig.savefig(Path(folder) / files[fmt], format=fmt, metadata=metadata)
        # The layout is solved once, at the first file: the others take the same positions.
        fig.set_layout_engine("none")
    plt.close(fig)
    return files


def posture_layout(problem: Any) -> str:
    """Which chart the postures of ``problem`` need: ``"single"`` (one posture: bars),
    ``"trajectory"`` (a motion: lines against the time of a ``.mot`` input or the
    posture index; consecutive postures within :data:`TRAJECTORY_STEP_RAD`) or
    ``"unordered"`` (postures that are not a motion: points against the posture index)."""
    theta = np.asarray(problem.theta, dtype=float)
    if theta.shape[0] == 1:
        return "single"
    if problem.times is not None:
        return "trajectory"
    step = np.max(np.abs(np.diff(theta, axis=0)), axis=1)
    return "trajectory" if bool(np.all(step <= TRAJECTORY_STEP_RAD)) else "unordered"


def readable_axis(ax: Any, values: Any, axis: str = "y", relative: float = 1e-9) -> None:
    """Limits of ``ax``'s axis that show ``values`` as a reader reads them: where they
    are the same to ``relative`` (a constant up to rounding), the axis is centred on
    their value with a ±10 % margin (or ±1 for zero), instead of a spread of rounding."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return
    lo, hi = float(v.min()), float(v.max())
    scale = max(abs(lo), abs(hi))
    if hi - lo <= relative * scale or scale == 0.0:
        mid = 0.5 * (lo + hi)
        half = 0.1 * abs(mid) if mid != 0.0 else 1.0
        (ax.set_ylim if axis == "y" else ax.set_xlim)(mid - half, mid + half)
