"""The output folder of ``relaxfinger sweep``.

``samples.csv`` (one row per sample and posture: the sample's factors, status, cost, proven
gap, forces, activations, neural activations), ``bands.csv`` (per posture and muscle the
5th, 25th, 50th, 75th and 95th percentiles of each quantity over the samples optimal
there), ``sensitivity.csv`` (Spearman's rank correlation of each parameter with each
output), ``summary.json``, ``manifest.json``, and a report (``report.md``, ``index.html``
with the figures embedded) with the bands against posture and the sensitivity matrix.

A sample can leave a posture without an answer (its muscles cannot hold the load there):
the report, ``summary.json`` (``without_optimal_answer``) and the command's last line say
how many samples, at which postures, and that the bands are conditional on feasibility.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from ..model.params import MUSCLES
from ..results import format_number, json_text
from ..studies.sweep import PERCENTILES, QUANTITIES, SweepTable, output_names, percentile_bands
from .charts import plain_ticks
from .common import figure_caption, fmt, html_page, markdown, markdown_table, staged_folder
from .report import manifest
from .style import FULL_WIDTH, MUSCLE_STYLE, figure_style, posture_layout, readable_axis, save_figure

_LABELS = {"force_N": "force (N)", "activation": "activation a", "neural_activation": "neural activation u"}


def samples_csv(table: SweepTable) -> str:
    """One row per (sample, posture), every number in full precision; cost, gap and the
    muscles' values are empty where the posture has no optimal answer."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    values = [f"{q}.{m}" for q in QUANTITIES for m in MUSCLES]
    w.writerow(["sample", "posture", *table.parameters, "status", "cost", "gap", *values])
    for s, index in enumerate(table.index):
        factors = [format_number(f) for f in table.factors[s]]
        for k in range(table.status.shape[1]):
            numbers = [table.cost[s, k], table.gap[s, k], *(table.values[q][s, k, i] for q in QUANTITIES
                                                           for i in range(len(MUSCLES)))]
            if table.status[s, k] != "optimal":  # not an answer: nothing to average by mistake
                numbers = [None] * len(numbers)
            w.writerow([int(index), k, *factors, table.status[s, k], *(format_number(v) for v in numbers)])
    return buf.getvalue()


def bands_csv(bands: dict[str, np.ndarray], count: np.ndarray) -> str:
    """One row per (posture, quantity, muscle): the optimal samples there and the percentiles."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["posture", "quantity", "muscle", "samples", *(f"p{q}" for q in PERCENTILES)])
    for k in range(count.size):
        for q, b in bands.items():
            for i, m in enumerate(MUSCLES):
                w.writerow([k, q, m, int(count[k]), *(format_number(v) for v in b[:, k, i])])
    return buf.getvalue()


def sensitivity_rows(table: SweepTable, sens: dict) -> list[tuple]:
    """(parameter, output, ρ of the posture-mean output, largest |ρ| at one posture, that
    posture) for every pair; ρ None where the output does not vary."""
    rows = []
    by = sens["by_posture"]
    for p, name in enumerate(table.parameters):
        for k, out in enumerate(output_names()):
            r = by[p, k]
            at = None if np.all(np.isnan(r)) else int(np.nanargmax(np.abs(r)))
            rows.append((name, out, _float(sens["mean"][p, k]), None if at is None else float(r[at]), at))
    return rows


def no_answer_per_posture(table: SweepTable) -> np.ndarray:
    """(n,) the number of samples without an optimal answer at each posture."""
    return (~table.optimal).sum(axis=0)


def _posture_counts(per: np.ndarray) -> str:
    """'0 (12), 1 (9), 24 (3)': each posture with samples lacking an answer, and how many;
    runs of postures with the same count are joined ('3–7 (2 each)')."""
    parts, k, n = [], 0, per.size
    while k < n:
        if not per[k]:
            k += 1
            continue
        end = k
        while end + 1 < n and per[end + 1] == per[k]:
            end += 1
        parts.append(f"{k} ({per[k]})" if end == k else f"{k}\u2013{end} ({per[k]} each)")
        k = end + 1
    return ", ".join(parts)


def infeasible_summary(table: SweepTable) -> str:
    """One sentence: how many samples had no optimal answer at some posture, how many
    posture solves that is, of which kinds, and the samples lacking one at each posture."""
    bad = ~table.optimal
    S, n = bad.shape
    c = table.counts
    kinds = ", ".join(f"{c[k]} {k}" for k in ("infeasible", "failed") if c[k])
    return (f"{int(bad.any(axis=1).sum())} of {S} samples have no optimal answer at some posture "
            f"({int(bad.sum())} of {S * n} posture solves: {kinds}); samples without one, by posture: "
            + _posture_counts(no_answer_per_posture(table)))


def _float(v) -> float | None:
    return None if not np.isfinite(v) else float(v)


def sensitivity_csv(rows) -> str:
    """One row per (parameter, output): ρ of the posture-mean output, the largest |ρ| at a posture, where."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["parameter", "output", "rho_mean_over_postures", "rho_largest_at_a_posture", "posture"])
    for name, out, rho, rho_k, at in rows:
        w.writerow([name, out, format_number(rho), format_number(rho_k), "" if at is None else at])
    return buf.getvalue()


def significance(samples: int) -> float:
    """|ρ| above which a rank correlation differs from 0 at the 5 % level (two-sided,
    normal approximation 1.96 / √(S − 1))."""
    return 1.96 / math.sqrt(samples - 1) if samples > 1 else math.inf


# ----------------------------------------------------------------------------- figures


#: The outputs' short names in the sensitivity figure (the caption spells them out).
_SHORT = {"force_N": "F", "activation": "a", "neural_activation": "u"}


def _band_lines(ax, x, b, style, nominal) -> None:
    """A motion's bands: shaded 5–95 % and 25–75 %, the median in the muscle's style,
    the nominal answer dashed."""
    ax.fill_between(x, b[0], b[4], color=style["color"], alpha=0.18, lw=0)
    ax.fill_between(x, b[1], b[3], color=style["color"], alpha=0.35, lw=0)
    ax.plot(x, b[2], markevery=max(1, x.size // 6), **style)
    if nominal is not None:
        ax.plot(x, nominal, color="k", ls="--", lw=0.8)


def _band_glyphs(ax, x, b, style, nominal) -> None:
    """Bands of one posture or of postures that are not a motion: per posture a thin
    whisker 5–95 %, a thick bar 25–75 %, the median as the muscle's marker and the
    nominal answer as a black ring (around the median where the two agree)."""
    room = 60.0 / x.size  # points of a panel's width per posture: the glyphs shrink to fit
    ax.vlines(x, b[0], b[4], color=style["color"], lw=min(0.8, 0.3 * room))
    ax.vlines(x, b[1], b[3], color=style["color"], lw=min(4.0, 0.6 * room), alpha=0.5)
    if nominal is not None:
        ax.plot(x, nominal, ls="none", marker="o", ms=min(7.0, 0.9 * room), mfc="none", mew=0.9, color="k")
    ax.plot(x, b[2], ls="none", marker=style["marker"], ms=min(3.5, 0.6 * room), color=style["color"])


def _bands_legend(fig, layout: str, no_answer: bool) -> None:
    """One legend for the bands' panels, drawn in grey: it is the same in every panel."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if layout == "trajectory":
        handles = [Patch(color="0.3", alpha=0.18, label="5–95 %"), Patch(color="0.3", alpha=0.45, label="25–75 %"),
                   Line2D([], [], color="0.3", marker="o", label="median (the muscle's line and marker)"),
                   Line2D([], [], color="k", ls="--", lw=0.8, label="nominal parameters")]
    else:
        handles = [Line2D([], [], color="0.3", lw=0.8, label="5–95 %"),
                   Line2D([], [], color="0.3", lw=4, alpha=0.5, label="25–75 %"),
                   Line2D([], [], color="0.3", marker="o", ls="none", label="median (the muscle's marker)"),
                   Line2D([], [], color="k", marker="o", ms=7, mfc="none", mew=0.9, ls="none",
                          label="nominal parameters")]
    if no_answer:
        handles.append(Line2D([], [], color="crimson", marker="|", ms=8, ls="none",
                              label="samples without an answer"))
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles) if len(handles) <= 4 else 3,
               frameon=False)


def _bands_figure(problem, table: SweepTable, bands: dict, nominal):
    """The percentile bands per quantity (rows) and muscle (columns) against posture."""
    import matplotlib.pyplot as plt

    layout = posture_layout(problem)
    n = table.status.shape[1]
    x = np.arange(n)
    nominal_values = {q: nominal.array(q) for q in QUANTITIES} if nominal is not None else {}
    fig, axes = plt.subplots(len(QUANTITIES), len(MUSCLES), figsize=(FULL_WIDTH[0], 5.4), sharex=True, squeeze=False)
    per = no_answer_per_posture(table)
    for r, q in enumerate(QUANTITIES):
        for c, m in enumerate(MUSCLES):
            ax = axes[r, c]
            b = bands[q][:, :, c]
            nom = nominal_values[q][:, c] if q in nominal_values else None
            (_band_lines if layout == "trajectory" else _band_glyphs)(ax, x, b, MUSCLE_STYLE[m], nom)
            readable_axis(ax, np.concatenate([b.ravel(), [] if nom is None else nom]))
            if per.any() and n > 1:
                # A tick at the foot where samples have no answer: the band there rests on
                # fewer samples (conditional on feasibility).
                ax.plot(x[per > 0], np.zeros(int((per > 0).sum())), ls="none", marker="|", ms=8,
                        color="crimson", transform=ax.get_xaxis_transform())
            if r == 0:
                ax.set_title(m)
            if c == 0:
                ax.set_ylabel(_LABELS[q])
    if n == 1:
        axes[0, 0].set_xticks([])
        axes[0, 0].set_xlim(-1, 1)
    else:
        from matplotlib.ticker import MaxNLocator

        axes[0, 0].xaxis.set_major_locator(MaxNLocator(integer=True, nbins=4))
        if n <= 30:  # room for the first and last posture's markers
            axes[0, 0].set_xlim(-0.5, n - 0.5)
        for ax in axes[-1]:
            ax.set_xlabel("posture")
    plain_ticks(fig)
    _bands_legend(fig, layout, bool(per.any()) and n > 1)
    return fig


def _sensitivity_figure(table: SweepTable, sens: dict):
    """The rank correlations as a heat map, the significant ones written in their cells."""
    import matplotlib.pyplot as plt

    outputs = output_names()
    rho = sens["mean"]
    P, K = rho.shape
    fig, ax = plt.subplots(figsize=(FULL_WIDTH[0], max(2.6, 0.17 * P + 1.5)))
    ax.set_facecolor("0.85")  # the cells of an output that does not vary
    im = ax.imshow(np.ma.masked_invalid(rho), cmap="RdBu_r", vmin=-1, vmax=1, aspect="auto")
    ax.grid(False)
    ax.set_xticks(range(K), [" ".join((_SHORT.get(o.split(".")[0], o), *o.split(".")[1:])) for o in outputs],
                  rotation=90)
    ax.set_yticks(range(P), table.parameters, fontsize=6)
    for edge in np.arange(len(MUSCLES), K, len(MUSCLES)) - 0.5:  # between F, a, u and the cost
        ax.axvline(edge, color="white", lw=2)
    threshold = significance(sens["count"])
    for p, k in zip(*np.nonzero(np.abs(np.nan_to_num(rho)) >= threshold), strict=True):
        ax.text(k, p, f"{rho[p, k]:+.2f}", ha="center", va="center", fontsize=5,
                color="white" if abs(rho[p, k]) > 0.6 else "black")
    fig.colorbar(im, ax=ax, label="Spearman ρ", shrink=0.8)
    return fig


def figures(problem, table: SweepTable, bands: dict, sens: dict, nominal=None) -> dict:
    """The sweep's matplotlib figures by key: ``bands`` (the percentile bands per
    quantity and muscle) and ``sensitivity`` (the rank correlations), in
    :func:`relaxfinger.render.style.figure_style`."""
    with figure_style():
        return {"bands": _bands_figure(problem, table, bands, nominal), "sensitivity": _sensitivity_figure(table, sens)}


def _figures(problem, table: SweepTable, bands: dict, sens: dict, nominal, folder: Path) -> dict[str, dict[str, str]]:
    """Write the figures as PNG, SVG and PDF; returns {key: {format: file name}}."""
    with figure_style():
        drawn = figures(problem, table, bands, sens, nominal)
        return {key: save_figure(fig, folder, key) for key, fig in drawn.items()}


def _bands_caption(problem, table: SweepTable) -> str:
    """What the bands' figure shows, for this problem's postures."""
    S = len(table.index)
    layout = posture_layout(problem)
    how = ("shaded 5–95 % and 25–75 %, the median in the muscle's colour, marker and line style, the nominal "
           "parameters' answer dashed" if layout == "trajectory" else
           "per posture a thin whisker 5–95 %, a thick bar 25–75 %, the median as the muscle's marker, the "
           "nominal parameters' answer as a black ring")
    where = "at the one posture" if problem.n == 1 else "against the posture index"
    lost = (~table.optimal).any()
    return (f"Percentile bands of the optimal answers over {S} samples, {where}: force, activation a and "
            f"neural activation u (rows) of each muscle (columns; each panel its own scale); {how}. Each "
            "posture's band is over the samples whose answer there is optimal (conditional on feasibility)"
            + ("; red ticks mark the postures where samples have none." if lost and problem.n > 1 else "."))


def _sensitivity_caption(table: SweepTable, sens: dict) -> str:
    """What the sensitivity figure shows."""
    return (f"Spearman's rank correlation ρ of each varied parameter (rows) with each output (columns) averaged "
            f"over the postures, over the {sens['count']} samples optimal at every posture: F force, a activation, "
            "u neural activation of each muscle, and the cost. Red: the output rises with the parameter, blue: it "
            f"falls; the value is written where |ρ| is above {significance(sens['count']):.2f} (different from 0 "
            "at the 5 % level); grey: the output does not vary.")


# ----------------------------------------------------------------------------- text


def _shown_postures(n: int) -> list[int]:
    return list(range(n)) if n <= 8 else sorted({int(round(k)) for k in np.linspace(0, n - 1, 6)})


def _sections(problem, table, bands, count, rows, sens, files, run) -> list:
    n = problem.n
    S = len(table.index)
    ok = table.optimal
    gaps = table.gap[ok & np.isfinite(table.gap)]
    statuses = table.counts
    vary = ", ".join(f"{k} {100 * v:g} %" for k, v in sorted(run["vary"].items()))
    s = [("Summary", [
        f"Problem **{problem.name}**: {problem.description or ''}".strip(), "",
        f"{S} samples × {n} postures = {S * n} posture solves (the alternating method and its certificate); "
        f"{statuses['optimal']} optimal, {statuses['infeasible']} infeasible, {statuses['failed']} failed.", "",
        f"Varied: {vary} (seed {run['seed']}). Each varied quantity is multiplied by an independent log-normal "
        "factor exp(σz), z standard normal, σ = ln(1 + spread): one factor per muscle, per moment arm or per "
        "segment (docs/sweep.md).", "",
        f"Ran on {run['where']} in {run['time_s']:.1f} s: {run['posture_solves_per_s']:.0f} posture solves per second.",
        "", f"Largest proven relative gap of an optimal answer: {gaps.max():.1e}." if gaps.size else "No lower bound.",
    ])]
    s.append(("Samples without an answer", _no_answer_lines(table)))
    lines = ["Per posture and muscle, the percentiles over the samples whose answer there is optimal. Every "
             "posture is in `bands.csv`, with the number of samples behind it. The bands are conditional on "
             "feasibility: a sample whose muscles cannot hold the load at a posture has no forces there and is "
             "left out of that posture's band"
             + (" (red ticks mark those postures)." if (~ok).any() else " (every sample had an answer here)."),
             "", *figure_caption(1, files["bands"], _bands_caption(problem, table)), ""]
    header = ["posture", "samples"] + [f"F {m} (N)" for m in MUSCLES]
    body = [(k, int(count[k]), *(f"{fmt(bands['force_N'][2, k, i], 3)} [{fmt(bands['force_N'][0, k, i], 3)}, "
                                 f"{fmt(bands['force_N'][4, k, i], 3)}]" for i in range(len(MUSCLES))))
            for k in _shown_postures(n)]
    lines += ["Forces: median [5 %, 95 %]" + (" at six postures." if n > 8 else "."), ""] + markdown_table(header, body)
    s.append(("Percentile bands", lines))
    threshold = significance(sens["count"])
    strongest = []
    for out in output_names():
        rs = sorted((r for r in rows if r[1] == out and r[2] is not None), key=lambda r: -abs(r[2]))[:3]
        strongest.append((out, ", ".join(f"{r[0]} {r[2]:+.2f}" for r in rs) if rs else "– (does not vary)"))
    s.append(("Sensitivity", [
        "Spearman's rank correlation ρ of each parameter's factor with each output averaged over the postures "
        f"(cost: the mean cost), over the {sens['count']} samples optimal at every posture; |ρ| above "
        f"{threshold:.2f} differs from 0 at the 5 % level. `sensitivity.csv` has every pair, also the largest "
        "|ρ| at a single posture and where.", "",
        *figure_caption(2, files["sensitivity"], _sensitivity_caption(table, sens)), "",
        "The three strongest parameters of each output:", ""]
        + markdown_table(["output", "parameters (ρ)"], strongest)))
    warnings = []
    if (~ok).any():
        warnings.append(infeasible_summary(table) + "; the bands are conditional on feasibility")
    open_gaps = int((ok & (table.gap > 1e-6)).sum())
    if open_gaps:
        warnings.append(f"{open_gaps} optimal answer(s) with a proven gap above 1e-6 (see samples.csv)")
    s.append(("Warnings", [f"- {w}" for w in warnings] or ["None."]))
    return s


def _no_answer_lines(table: SweepTable) -> list[str]:
    """The report's account of the samples without an optimal answer, and what that
    means for the bands."""
    bad = ~table.optimal
    if not bad.any():
        return [f"Every sample has an optimal answer at every posture: the bands are over all "
                f"{bad.shape[0]} samples."]
    return [infeasible_summary(table) + ".", "",
            "A posture is infeasible in a sample when the sampled muscles (a smaller F_max, shorter moment "
            "arms) cannot balance the load there, e.g. the finger's own weight at the extended postures: a "
            "property of that parameter sample, not a failure of the solver. Its row in `samples.csv` has "
            "the status and no numbers, and it is left out of that posture's bands and of the "
            "sensitivities: **the bands are conditional on feasibility** (`samples` in `bands.csv` says how "
            "many samples each posture's band rests on)."]


def write_sweep(problem, table: SweepTable, sens: dict, out_dir, run: dict, nominal=None, input_path=None,
                command_line=None) -> list[str]:
    """Write the sweep's folder (module docstring) into ``out_dir``. ``run`` has ``vary``,
    ``seed``, ``where``, ``workers``, ``time_s`` and ``posture_solves_per_s``; ``nominal``
    is the answer with the nominal parameters (drawn beside the bands and the source of
    the manifest's options). Returns the names of the files written."""
    import warnings

    bands = {q: percentile_bands(table, q) for q in QUANTITIES}
    count = table.optimal.sum(axis=0)
    rows = sensitivity_rows(table, sens)
    with staged_folder(out_dir, ".relaxfinger-sweep-") as folder:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # all-NaN bands are drawn empty
            files = _figures(problem, table, bands, sens, nominal, folder)
        sections = _sections(problem, table, bands, count, rows, sens, files, run)
        man = manifest(problem, nominal, input_path, command_line) if nominal is not None else {}
        man.update(sweep={"samples": int(len(table.index)), "seed": run["seed"], "vary": run["vary"],
                          "distribution": "log-normal factor exp(sigma z), sigma = ln(1 + spread)",
                          "where": run["where"], "workers": run["workers"]})
        summary = {
            "problem": problem.name, "samples": int(len(table.index)), "postures": problem.n, **man["sweep"],
            "parameters": table.parameters, "outputs": output_names(),
            "statuses": table.counts,
            "without_optimal_answer": {
                "samples": int((~table.optimal).any(axis=1).sum()),
                "posture_solves": int((~table.optimal).sum()),
                "per_posture": [int(c) for c in no_answer_per_posture(table)],
                "bands": "conditional on feasibility: each posture's percentiles are over the samples "
                         "optimal there (bands.csv: samples)"},
            "time_s": run["time_s"], "posture_solves_per_s": run["posture_solves_per_s"],
            "percentiles": list(PERCENTILES), "significance_abs_rho": _float(significance(sens["count"])),
            "sensitivity_samples": sens["count"],
        }
        (folder / "samples.csv").write_text(samples_csv(table), encoding="utf-8")
        (folder / "bands.csv").write_text(bands_csv(bands, count), encoding="utf-8")
        (folder / "sensitivity.csv").write_text(sensitivity_csv(rows), encoding="utf-8")
        (folder / "summary.json").write_text(json_text(summary, indent=1) + "\n", encoding="utf-8")
        (folder / "manifest.json").write_text(json_text(man) + "\n", encoding="utf-8")
        (folder / "report.md").write_text(markdown(sections, man, "relaxfinger sweep"), encoding="utf-8")
        (folder / "index.html").write_text(html_page(sections, folder, man, "relaxfinger sweep"), encoding="utf-8")
        names = sorted(f.name for f in folder.iterdir())
    return names
