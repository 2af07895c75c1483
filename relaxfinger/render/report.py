"""``relaxfinger report``: a self-contained report of one solved problem.

The output folder gets ``index.html`` (figures embedded, opens offline), ``report.md``
(figures beside it as PNG), ``results.json`` (docs/contract.md), the CSV and OpenSim exports
of :mod:`relaxfinger.io.exports`, and ``manifest.json`` (what reproduces the run). The report
has the inputs and parameters with their sources, the Fig. 9 analogue (forces,
activations, strains and length changes, neural activations against the posture index or
the motion's time), β against the same with the bands of β over all optimal solutions, cost and proven lower
bound with the gap, residuals and solver statistics, the paper's Table 2 beside ours for
a one-posture problem, and the warnings. Everything is written into a temporary folder
first and moved into place at the end, so a failed run leaves nothing half-written.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import warnings
from pathlib import Path

import numpy as np

from ..io.exports import no_answer, write_exports
from ..io.problem import index_runs
from ..model.params import BETA_MUSCLES, JOINTS, MUSCLES, SOURCES
from .beside import Beside, beside_figures, beside_section
from .common import COLORS, fmt, html_page, manifest_versions, markdown, markdown_table, staged_folder

#: Allouch et al. 2014, Table 2 as printed (docs/model.md §9): forces N, β, neural activations.
PAPER_TABLE2 = {
    "force_N": dict(zip(MUSCLES, (0.1113, 0.5098, 0.0061, 0.0105, 0.6557, 0.2094), strict=True)),
    "beta": {"EDC": 0.5, "LU": 1.0, "RI": 0.0001, "UI": 1.0},
    "neural_activation": dict(zip(MUSCLES, (0.0, 0.0028, 0.0007, 0.0, 0.0070, 0.0030), strict=True)),
}

def manifest(problem, result, input_path: Path | None, command_line: list[str] | None) -> dict:
    """What reproduces the run: versions, options (tolerances, seeds), machine, input hash."""
    digest = hashlib.sha256(Path(input_path).read_bytes()).hexdigest() if input_path else None
    return {
        "problem": problem.name,
        "input_file": str(input_path) if input_path else None,
        "input_sha256": digest,
        "command_line": command_line,
        "method": result.method,
        "qp_solver": result.qp_solver,
        "options": result.to_json()["options"],
        "versions": manifest_versions(),
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpu_count": os.cpu_count()},
    }


_TITLE = "relaxfinger report"

# ----------------------------------------------------------------------------- figures

#: How a figure marks a posture without an answer (its lines have a gap there).
_NO_ANSWER = dict(linestyle="none", marker="x", ms=7, mew=1.6, color="crimson")


def posture_axis(problem) -> tuple[np.ndarray, str]:
    """The figures' x values and label: the motion's time for a .mot input, else the
    posture index 0 … n−1 (the index of the JSON, the CSVs and ``--posture``)."""
    if problem.times is not None:
        return np.asarray(problem.times, dtype=float), "time (s)"
    return np.arange(problem.n), "posture"


def _mark_no_answer(ax, x, bad, label=True) -> None:
    """A cross at the foot of ``ax`` at each posture without an answer, where the lines
    have a gap (NaN); labelled for the legend."""
    if bad.any():
        ax.plot(x[bad], np.zeros(int(bad.sum())), transform=ax.get_xaxis_transform(), clip_on=False,
                label="no answer (infeasible or failed)" if label else None, **_NO_ANSWER)


def _line(ax, x, y, **kw) -> None:
    """``ax.plot`` of a line with gaps (NaN), with a dot at each point that has no
    neighbour to draw a line to, so that no answer goes unseen."""
    ax.plot(x, y, **kw)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(y)
    left = np.r_[False, ok[:-1]]
    right = np.r_[ok[1:], False]
    alone = ok & ~left & ~right
    if alone.any():
        ax.plot(np.asarray(x)[alone], y[alone], linestyle="none", marker="o", ms=3.5, color=kw.get("color"))


def _x_axis(ax, label: str) -> None:
    ax.set_xlabel(label)
    if label == "posture":  # whole numbers: postures are counted
        from matplotlib.ticker import MaxNLocator
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def _no_answer_text(ax, result) -> None:
    """The one-posture panels: say there is no answer instead of drawing empty bars."""
    p = result.postures[0]
    if p.status != "optimal":
        ax.text(0.5, 0.5, f"no answer: {p.status}", transform=ax.transAxes, ha="center", va="center",
                color="crimson", fontsize=12)


def _figures(problem, result, folder: Path, emg=None, beside: Beside | None = None) -> dict[str, str]:
    """Write the PNG figures; returns {key: file name}."""
    import matplotlib.pyplot as plt

    files = {}
    with warnings.catch_warnings():
        # All-NaN panels (an infeasible posture has no forces) are drawn empty.
        warnings.simplefilter("ignore")
        drawn = figures(problem, result, emg)
        if beside is not None:
            drawn.update(beside_figures(problem, result, beside, *posture_axis(problem)))
    for key, fig in drawn.items():
        files[key] = f"fig_{key}.png"
        fig.savefig(folder / files[key], dpi=110)
        plt.close(fig)
    return files


def figures(problem, result, emg=None) -> dict:
    """The report's matplotlib figures by key (muscles, beta, certificate, emg). The x
    axis is :func:`posture_axis`; postures without an answer are gaps in every line,
    marked by a cross at the foot of each panel."""
    import matplotlib
    matplotlib.use("Agg")

    pos, xlabel = posture_axis(problem)
    bad = no_answer(result)
    figs = {"muscles": _muscles_figure(problem, result, pos, xlabel, bad),
            "beta": _beta_figure(problem, result, pos, xlabel, bad),
            "certificate": _certificate_figure(problem, result, pos, xlabel, bad)}
    if emg is not None:
        figs["emg"] = _emg_figure(emg, pos, xlabel)
    return figs


def _muscles_figure(problem, result, pos, xlabel: str, bad):
    """Forces, activations, strains, length changes, neural activations and the joint
    angles against the postures (the paper's Fig. 9)."""
    import matplotlib.pyplot as plt

    from ..io.exports import answers

    n = problem.n
    quantities = [("force_N", "force (N)", 1.0), ("activation", "activation a", 1.0),
                  ("strain", "strain ε", 1.0), ("length_change_m", "length change Δl (mm)", 1e3),
                  ("neural_activation", "neural activation u", 1.0)]
    fig, axes = plt.subplots(3, 2, figsize=(11, 10), constrained_layout=True)
    for ax, (field, label, scale) in zip(axes.flat, quantities, strict=False):
        values = answers(result, field) * scale
        if n == 1:
            ax.bar(MUSCLES, np.nan_to_num(values[0]), color=[COLORS[m] for m in MUSCLES])
            _no_answer_text(ax, result)
        else:
            for i, m in enumerate(MUSCLES):
                _line(ax, pos, values[:, i], label=m, color=COLORS[m], lw=1.6)
            _mark_no_answer(ax, pos, bad)
            _x_axis(ax, xlabel)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if n > 1:
        axes.flat[0].legend(ncol=3, fontsize=9)
    # The last panel: the joint angles, to read the x axis as postures.
    ax = axes.flat[5]
    if n == 1:
        ax.bar(JOINTS, np.degrees(problem.theta[0]), color="0.5")
    else:
        for j, name in enumerate(JOINTS):
            ax.plot(pos, np.degrees(problem.theta[:, j]), label=name, lw=1.6)
        _mark_no_answer(ax, pos, bad)
        ax.legend(fontsize=9)
        _x_axis(ax, xlabel)
    ax.set_ylabel("joint angle (°)")
    ax.grid(alpha=0.3)
    fig.suptitle(f"{problem.name}: muscles against {xlabel.split(' ')[0]} (the paper's Fig. 9)"
                 + (f"; {int(bad.sum())} posture(s) without an answer: gaps, red crosses" if bad.any() else ""))
    return fig


def _beta_figure(problem, result, pos, xlabel: str, bad):
    """β of the answer with the band of β over all optimal solutions."""
    import matplotlib.pyplot as plt

    from ..io.exports import answers

    beta = answers(result, "beta")
    bands = np.array([p.beta_interval if p.beta_interval is not None else np.full((4, 2), np.nan)
                      for p in result.postures])
    colors = [COLORS[m] for m in BETA_MUSCLES]
    if problem.n == 1:
        fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
        x = np.arange(4)
        ax.bar(x, np.nan_to_num(beta[0]), color=colors, alpha=0.8, label="β of the answer")
        _no_answer_text(ax, result)
        known = np.isfinite(bands[0]).all(axis=1)  # none without an answer
        if known.any():
            b = bands[0][known]
            ax.errorbar(x[known], b.mean(axis=1), yerr=(b[:, 1] - b[:, 0]) / 2, fmt="none", ecolor="k", capsize=8,
                        label="all optimal β")
        ax.set_xticks(x, BETA_MUSCLES)
        ax.legend(fontsize=9)
        ax.set_ylabel("β")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
        return fig
    # One panel per coefficient: the band of a silent muscle spans its whole box.
    fig, axes = plt.subplots(1, 4, figsize=(12, 3.6), constrained_layout=True, sharey=True)
    for j, (ax, m) in enumerate(zip(axes, BETA_MUSCLES, strict=True)):
        ax.fill_between(pos, bands[:, j, 0], bands[:, j, 1], color=colors[j], alpha=0.2, lw=0,
                        label="all optimal β")
        _line(ax, pos, beta[:, j], color=colors[j], lw=1.8, label="answer")
        _mark_no_answer(ax, pos, bad)
        ax.set_title(f"β {m}")
        _x_axis(ax, xlabel)
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("β")
    axes[0].legend(fontsize=8)
    return fig


def _certificate_figure(problem, result, pos, xlabel: str, bad):
    """Cost and proven lower bound, the relative gap and the equilibrium residual."""
    import matplotlib.pyplot as plt

    n = problem.n
    cost = np.where(bad, np.nan, [p.cost for p in result.postures])
    lower = np.array([np.nan if p.lower_bound is None else p.lower_bound for p in result.postures])
    with np.errstate(divide="ignore", invalid="ignore"):
        gap = (cost - lower) / cost
    eq = np.where(bad, np.nan, [p.residuals.equilibrium_Nm for p in result.postures])
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), constrained_layout=True)
    kind = dict(marker="o") if n == 1 else dict(lw=1.6)
    _line(axes[0], pos, cost, label="cost", color="C0", **kind)
    _line(axes[0], pos, lower, linestyle="--", label="proven lower bound", color="C1", **kind)
    axes[0].set_ylabel("paper's cost")
    _line(axes[1], pos, np.maximum(gap, 1e-17), color="C0", **kind)
    axes[1].axhline(1e-6, color="r", lw=0.8, ls=":")
    axes[1].set_ylabel("relative gap (red: 1e-6 target)")
    _line(axes[2], pos, np.maximum(eq, 1e-20), color="C0", **kind)
    axes[2].set_ylabel("equilibrium residual (N·m)")
    for ax in axes:
        _mark_no_answer(ax, pos, bad, label=ax is axes[0])
        _x_axis(ax, xlabel)
        if n == 1:
            _no_answer_text(ax, result)
            ax.set_xticks(pos)
            ax.set_xlim(pos[0] - 0.5, pos[0] + 0.5)
        ax.grid(alpha=0.3)
    if np.isfinite(gap).any():
        axes[1].set_yscale("log")
    if np.isfinite(eq).any():
        axes[2].set_yscale("log")
    axes[0].legend(fontsize=9)
    return fig


def _emg_figure(emg, pos, xlabel: str):
    """The model's neural activations beside the recording's (the paper's Fig. 11)."""
    import matplotlib.pyplot as plt

    k = len(emg.muscles)
    fig, axes = plt.subplots(1, k, figsize=(4 * k, 3.6), constrained_layout=True, squeeze=False)
    for j, (ax, m) in enumerate(zip(axes[0], emg.muscles, strict=True)):
        x = pos[emg.postures]
        ax.plot(x, emg.model[:, j], "o-", color=COLORS[m], label="model")
        ax.plot(x, emg.experiment[:, j], "s--", color="k", label="sEMG" + (" (SYNTHETIC)" if emg.synthetic else ""))
        ax.set_title(f"{m}: r = {emg.pearson_r[m]:.2f}, RMSE = {emg.rmse[m]:.2f}")
        _x_axis(ax, xlabel)
        ax.set_ylim(-0.05, 1.1)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("neural activation / its maximum")
    axes[0][0].legend(fontsize=8)
    if emg.synthetic:
        fig.suptitle("SYNTHETIC recording (generated, not measured): the comparison shows the method only")
    return fig


# ----------------------------------------------------------------------------- text

def _indices(ks: list[int]) -> str:
    """'postures 3, 7–9' (runs joined); the first 20 runs at most."""
    return ("posture " if len(ks) == 1 else "postures ") + index_runs(ks, most=20)


def _sections(problem, result, files, emg=None, beside: Beside | None = None) -> list[tuple[str, list[str]]]:
    """(title, Markdown lines) of each section; the HTML is rendered from the same."""
    doc = result.to_json()
    s = [("Summary", _summary_lines(problem, result, doc)),
         ("Inputs and parameters", _input_lines(problem))]
    axis = ("the motion's time (s, from the .mot file)" if problem.times is not None
            else "the posture index (0-based, as in the JSON and CSVs)")
    bad = [q["index"] for q in doc["postures"] if q["status"] != "optimal"]
    gaps_note = ([f"Postures without an answer (infeasible or failed: {_indices(bad)}) are gaps in every line and "
                  "a red cross at the foot of each panel; their rows in the wide CSVs and the .sto files are "
                  "empty / NaN."] if bad else [])
    s.append((f"Muscles against {'time' if problem.times is not None else 'posture'}",
              [f"Against {axis}."] + ([""] + gaps_note if gaps_note else []) + ["", f"![muscles]({files['muscles']})"]))
    s.append(("Extensor mechanism: β", [
        "β of the answer, and shaded the interval of each β over all optimal solutions (β of a "
        "silent muscle is free).", "", f"![beta]({files['beta']})"]))
    s.append(("Cost, proven lower bound and residuals", [f"![certificate]({files['certificate']})"]))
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
    if emg is not None:
        label = "a SYNTHETIC recording (generated by relaxfinger, not measured)" if emg.synthetic else "the recording"
        rows = [(m, fmt(emg.pearson_r[m], 3), fmt(emg.rmse[m], 3)) for m in emg.muscles]
        s.append(("sEMG comparison (the paper's Fig. 11)", [
            f"Neural activations of the model and of {label}, each normalised to its maximum over the "
            f"{len(emg.postures)} recorded postures; the sEMG went through the processing chain and "
            "the Eq. 10 filter (docs/model.md §7) and was averaged over each posture's samples.", "",
            f"![emg]({files['emg']})", ""] + markdown_table(["muscle", "Pearson r", "RMSE"], rows)))
    if beside is not None:
        s.append(beside_section(problem, result, beside, files))
    s.append(("Warnings", [f"- {w}" for w in _warnings(problem, result, doc, emg)] or ["None."]))
    return s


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
    lines += [f"- `{k}`: {v}" for k, v in SOURCES.items()]
    theta = np.degrees(problem.theta)
    lines += ["", f"Joint angles (°): DIP {theta[:, 0].min():.1f}–{theta[:, 0].max():.1f}, "
              f"PIP {theta[:, 1].min():.1f}–{theta[:, 1].max():.1f}, "
              f"MCP {theta[:, 2].min():.1f}–{theta[:, 2].max():.1f}; "
              f"largest external moment {np.abs(problem.mext).max() * 1e3:.3g} N·mm."]
    return lines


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
    unidentified = sum(int(np.sum(~np.isfinite(q.beta))) for q in result.postures)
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
        files = _figures(problem, result, folder, emg, beside)
        sections = _sections(problem, result, files, emg, beside)
        man = manifest(problem, result, input_path, command_line)
        if beside is not None:
            path = Path(beside.problem.path)
            man["beside"] = {"problem": beside.problem.name, "input_file": str(path),
                             "input_sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
            (folder / "results_beside.json").write_text(json.dumps(beside.result.to_json(), indent=1) + "\n",
                                                        encoding="utf-8")
        if emg_files:
            man["emg_files"] = {str(f): hashlib.sha256(Path(f).read_bytes()).hexdigest() for f in emg_files}
        if emg is not None:
            (folder / "emg_comparison.json").write_text(json.dumps({
                "synthetic": emg.synthetic, "muscles": emg.muscles, "postures": emg.postures.tolist(),
                "model_normalised": emg.model.tolist(), "experiment_normalised": emg.experiment.tolist(),
                "pearson_r": emg.pearson_r, "rmse": emg.rmse}, indent=1) + "\n", encoding="utf-8")
        (folder / "report.md").write_text(markdown(sections, man, _TITLE), encoding="utf-8")
        (folder / "index.html").write_text(html_page(sections, folder, man, _TITLE), encoding="utf-8")
        (folder / "manifest.json").write_text(json.dumps(man, indent=2) + "\n", encoding="utf-8")
        (folder / "results.json").write_text(json.dumps(result.to_json(), indent=1) + "\n", encoding="utf-8")
        write_exports(result, folder, problem.name, times=problem.times)
        names = sorted(f.name for f in folder.iterdir())
    return names

