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

import base64
import contextlib
import hashlib
import html
import json
import os
import platform
import re
import shutil
import tempfile
import warnings
from importlib import metadata
from pathlib import Path

import numpy as np

from ..io.exports import no_answer, write_exports
from ..model.params import BETA_MUSCLES, JOINTS, MUSCLES, SOURCES
from ..io.problem import index_runs

#: Allouch et al. 2014, Table 2 as printed (docs/model.md §9): forces N, β, neural activations.
PAPER_TABLE2 = {
    "force_N": dict(zip(MUSCLES, (0.1113, 0.5098, 0.0061, 0.0105, 0.6557, 0.2094))),
    "beta": {"EDC": 0.5, "LU": 1.0, "RI": 0.0001, "UI": 1.0},
    "neural_activation": dict(zip(MUSCLES, (0.0, 0.0028, 0.0007, 0.0, 0.0070, 0.0030))),
}

_COLORS = dict(zip(MUSCLES, ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")))


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("relaxfinger", "numpy", "scipy", "cvxpy", "clarabel", "osqp", "highspy", "matplotlib", "casadi"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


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
        "versions": _versions(),
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpu_count": os.cpu_count()},
    }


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


def _figures(problem, result, folder: Path, emg=None) -> dict[str, str]:
    """Write the PNG figures; returns {key: file name}."""
    import matplotlib.pyplot as plt

    files = {}
    with warnings.catch_warnings():
        # All-NaN panels (an infeasible posture has no forces) are drawn empty.
        warnings.simplefilter("ignore")
        drawn = figures(problem, result, emg)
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
    import matplotlib.pyplot as plt

    from ..io.exports import answers

    n = problem.n
    pos, xlabel = posture_axis(problem)
    bad = no_answer(result)
    figs = {}
    quantities = [("force_N", "force (N)", 1.0), ("activation", "activation a", 1.0),
                  ("strain", "strain ε", 1.0), ("length_change_m", "length change Δl (mm)", 1e3),
                  ("neural_activation", "neural activation u", 1.0)]
    fig, axes = plt.subplots(3, 2, figsize=(11, 10), constrained_layout=True)
    for ax, (field, label, scale) in zip(axes.flat, quantities):
        values = answers(result, field) * scale
        if n == 1:
            ax.bar(MUSCLES, np.nan_to_num(values[0]), color=[_COLORS[m] for m in MUSCLES])
            _no_answer_text(ax, result)
        else:
            for i, m in enumerate(MUSCLES):
                _line(ax, pos, values[:, i], label=m, color=_COLORS[m], lw=1.6)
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
    figs["muscles"] = fig

    beta = answers(result, "beta")
    bands = np.array([p.beta_interval if p.beta_interval is not None else np.full((4, 2), np.nan)
                      for p in result.postures])
    colors = [_COLORS[m] for m in BETA_MUSCLES]
    if n == 1:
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
    else:
        # One panel per coefficient: the band of a silent muscle spans its whole box.
        fig, axes = plt.subplots(1, 4, figsize=(12, 3.6), constrained_layout=True, sharey=True)
        for j, (ax, m) in enumerate(zip(axes, BETA_MUSCLES)):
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
    figs["beta"] = fig

    cost = np.where(bad, np.nan, [p.cost for p in result.postures])
    lower = np.array([np.nan if p.lower_bound is None else p.lower_bound for p in result.postures])
    with np.errstate(divide="ignore", invalid="ignore"):
        gap = (cost - lower) / cost
    eq = np.where(bad, np.nan, [p.residuals["equilibrium_Nm"] for p in result.postures])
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
    figs["certificate"] = fig
    if emg is not None:
        k = len(emg.muscles)
        fig, axes = plt.subplots(1, k, figsize=(4 * k, 3.6), constrained_layout=True, squeeze=False)
        for j, (ax, m) in enumerate(zip(axes[0], emg.muscles)):
            x = pos[emg.postures]
            ax.plot(x, emg.model[:, j], "o-", color=_COLORS[m], label="model")
            ax.plot(x, emg.experiment[:, j], "s--", color="k", label="sEMG" + (" (SYNTHETIC)" if emg.synthetic else ""))
            ax.set_title(f"{m}: r = {emg.pearson_r[m]:.2f}, RMSE = {emg.rmse[m]:.2f}")
            _x_axis(ax, xlabel)
            ax.set_ylim(-0.05, 1.1)
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel("neural activation / its maximum")
        axes[0][0].legend(fontsize=8)
        if emg.synthetic:
            fig.suptitle("SYNTHETIC recording (generated, not measured): the comparison shows the method only")
        figs["emg"] = fig
    return figs


# ----------------------------------------------------------------------------- text

def _table(header, rows) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def _fmt(v, digits=4) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    return f"{v:.{digits}g}"


def _indices(ks: list[int]) -> str:
    """'postures 3, 7–9' (runs joined); the first 20 runs at most."""
    return ("posture " if len(ks) == 1 else "postures ") + index_runs(ks, most=20)


def _sections(problem, result, files, emg=None) -> list[tuple[str, list[str]]]:
    """(title, Markdown lines) of each section; the HTML is rendered from the same."""
    doc = result.to_json()
    n = problem.n
    s = []
    counts = doc["summary"]
    gaps = [p["gap"] for p in doc["postures"] if p["gap"] is not None]
    s.append(("Summary", [
        f"Problem **{problem.name}**: {problem.description or ''}".strip(),
        "",
        f"{n} posture(s); method `{result.method}`" + (f" ({result.qp_solver})" if result.qp_solver else "")
        + f"; {counts['optimal']} optimal, {counts['infeasible']} infeasible, {counts['failed']} failed; "
        f"solve time {result.time_s:.3f} s, certificate {doc.get('certificate_time_s', 0.0):.3f} s.",
        "",
        f"Largest proven relative gap to the global optimum: {max(gaps):.1e}." if gaps else "No lower bound.",
    ]))
    # Inputs and parameters.
    p = problem.params
    rows = [(m, _fmt(p.fmax[i]), _fmt(p.l0[i] * 1e3), _fmt(p.ia[i]), _fmt(p.shape_A[i])) for i, m in enumerate(MUSCLES)]
    lines = _table(["muscle", "Fmax (N)", "l0 (mm)", "ia", "A"], rows)
    lines += ["", "Sources:", ""] + [f"- `{k}`: {v}" for k, v in SOURCES.items()]
    theta = np.degrees(problem.theta)
    lines += ["", f"Joint angles (°): DIP {theta[:, 0].min():.1f}–{theta[:, 0].max():.1f}, "
              f"PIP {theta[:, 1].min():.1f}–{theta[:, 1].max():.1f}, MCP {theta[:, 2].min():.1f}–{theta[:, 2].max():.1f}; "
              f"largest external moment {np.abs(problem.mext).max() * 1e3:.3g} N·mm."]
    s.append(("Inputs and parameters", lines))
    axis = "the motion's time (s, from the .mot file)" if problem.times is not None else "the posture index (0-based, as in the JSON and CSVs)"
    bad = [q["index"] for q in doc["postures"] if q["status"] != "optimal"]
    gaps_note = ([f"Postures without an answer (infeasible or failed: {_indices(bad)}) are gaps in every line and "
                  "a red cross at the foot of each panel; their rows in the wide CSVs and the .sto files are "
                  "empty / NaN."] if bad else [])
    s.append((f"Muscles against {'time' if problem.times is not None else 'posture'}", [f"Against {axis}."] + ([""] + gaps_note if gaps_note else [])
              + ["", f"![muscles]({files['muscles']})"]))
    s.append(("Extensor mechanism: β", [
        "β of the answer, and shaded the interval of each β over all optimal solutions (β of a "
        "silent muscle is free).", "", f"![beta]({files['beta']})"]))
    s.append(("Cost, proven lower bound and residuals", [f"![certificate]({files['certificate']})"]))
    stages: dict = {}
    for q in doc["postures"]:
        c = q.get("certificate") or {}
        stages[c.get("closed_by")] = stages.get(c.get("closed_by"), 0) + 1
    iters = [q["iterations"] for q in doc["postures"]]
    answers = [q for q in doc["postures"] if q["status"] == "optimal"]  # a non-answer's residual is no accuracy
    s.append(("Solver statistics", _table(["quantity", "value"], [
        ("largest equilibrium residual of an answer (N·m)",
         _fmt(max((q["residuals"]["equilibrium_Nm"] or 0.0 for q in answers), default=None), 3)),
        ("largest Hill residual of an answer (N)", _fmt(max((q["residuals"]["hill_N"] or 0.0 for q in answers), default=None), 3)),
        ("iterations (min / max)", f"{min(iters)} / {max(iters)}"),
        ("gap closed by", ", ".join(f"{k}: {v}" for k, v in stages.items())),
    ])))
    if n == 1:
        q = doc["postures"][0]
        rows = [(f"F {m} (N)", _fmt(q["force_N"][m]), _fmt(PAPER_TABLE2["force_N"][m])) for m in MUSCLES]
        rows += [(f"β {m}", _fmt(q["beta"][m]), _fmt(PAPER_TABLE2["beta"][m])) for m in BETA_MUSCLES]
        rows += [(f"u {m}", _fmt(q["neural_activation"][m]), _fmt(PAPER_TABLE2["neural_activation"][m])) for m in MUSCLES]
        s.append(("Beside the paper's Table 2", [
            "The paper's printed values (Allouch et al. 2014, Table 2; docs/model.md §9). Its moment "
            "arms and Fmax are not published, so compare which muscles are silent and which β "
            "sit at bounds, not the digits.", ""] + _table(["quantity", "relaxfinger", "paper"], rows)))
    if emg is not None:
        label = "a SYNTHETIC recording (generated by relaxfinger, not measured)" if emg.synthetic else "the recording"
        rows = [(m, _fmt(emg.pearson_r[m], 3), _fmt(emg.rmse[m], 3)) for m in emg.muscles]
        s.append(("sEMG comparison (the paper's Fig. 11)", [
            f"Neural activations of the model and of {label}, each normalised to its maximum over the "
            f"{len(emg.postures)} recorded postures; the sEMG went through the processing chain and "
            "the Eq. 10 filter (docs/model.md §7) and was averaged over each posture's samples.", "",
            f"![emg]({files['emg']})", ""] + _table(["muscle", "Pearson r", "RMSE"], rows)))
    warnings = list(problem.warnings)
    if emg is not None and emg.synthetic:
        warnings.append("the sEMG comparison uses a SYNTHETIC recording: it shows the method, not agreement with a subject")
    unidentified = sum(int(np.sum(~np.isfinite(q.beta))) for q in result.postures)
    if unidentified:
        warnings.append(f"{unidentified} β value(s) unidentified (their muscle carries no force): reported as null")
    for q in doc["postures"]:
        c = q.get("certificate") or {}
        if c.get("reason"):
            warnings.append(f"posture {q['index']}: {c['reason']}")
        if q["status"] != "optimal":
            warnings.append(f"posture {q['index']}: {q['status']}: {q['message']}")
    s.append(("Warnings", [f"- {w}" for w in warnings] or ["None."]))
    return s


def _markdown(sections, manifest_doc: dict, title: str = "relaxfinger report") -> str:
    """The Markdown of ``sections`` ((title, lines) pairs), the manifest last."""
    out = [f"# {title}", ""]
    for heading, lines in sections:
        out += [f"## {heading}", "", *lines, ""]
    out += ["## Reproducibility manifest", "", "```json", json.dumps(manifest_doc, indent=2), "```", ""]
    return "\n".join(out)


def _inline(text: str) -> str:
    """Markdown emphasis and code of one line, as HTML (the text is escaped first)."""
    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", t)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", t)


def _html(sections, folder: Path, manifest_doc: dict, title: str = "relaxfinger report") -> str:
    body = []
    for heading, lines in sections:
        body.append(f"<h2>{html.escape(heading)}</h2>")
        i = 0
        while i < len(lines):
            line = lines[i]
            m = re.fullmatch(r"!\[(.*?)\]\((.*?)\)", line)
            if m:
                data = base64.b64encode((folder / m.group(2)).read_bytes()).decode("ascii")
                body.append(f'<img alt="{html.escape(m.group(1))}" src="data:image/png;base64,{data}">')
            elif line.startswith("| "):
                rows = []
                while i < len(lines) and lines[i].startswith("|"):
                    if not lines[i].startswith("|---"):
                        rows.append([c.strip() for c in lines[i].strip("|").split("|")])
                    i += 1
                head = "".join(f"<th>{_inline(c)}</th>" for c in rows[0])
                cells = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in rows[1:])
                body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{cells}</tbody></table>")
                continue
            elif line.startswith("- "):
                items = []
                while i < len(lines) and lines[i].startswith("- "):
                    items.append(f"<li>{_inline(lines[i][2:])}</li>")
                    i += 1
                body.append("<ul>" + "".join(items) + "</ul>")
                continue
            elif line:
                body.append(f"<p>{_inline(line)}</p>")
            i += 1
    body.append("<h2>Reproducibility manifest</h2>")
    body.append(f"<pre>{html.escape(json.dumps(manifest_doc, indent=2))}</pre>")
    style = ("body{font-family:sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222}"
             "img{max-width:100%}table{border-collapse:collapse;margin:0.5em 0}"
             "td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}pre{background:#f6f6f6;padding:1em;overflow:auto}")
    # After loading, the page marks on <body> how many images it has and how many failed
    # to load, and how many script errors occurred (a browser test reads them; a reader
    # sees a note if a figure is missing).
    check = ("<script>(function(){var errors=0;window.addEventListener('error',function(){errors++;},true);"
             "window.addEventListener('load',function(){var im=[].slice.call(document.images);"
             "var bad=im.filter(function(i){return !(i.complete&&i.naturalWidth>0);});"
             "document.body.dataset.images=im.length;document.body.dataset.broken=bad.length;"
             "document.body.dataset.errors=errors;bad.forEach(function(i){var p=document.createElement('p');"
             "p.textContent='(figure '+i.alt+' did not load)';i.after(p);});});})();</script>")
    title = html.escape(title)
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>"
            f"<style>{style}</style>{check}</head><body><h1>{title}</h1>\n" + "\n".join(body) + "\n</body></html>\n")


@contextlib.contextmanager
def staged_folder(out_dir, prefix: str = ".relaxfinger-report-"):
    """A temporary folder beside ``out_dir`` whose files are moved into ``out_dir``
    (created; files of the same names replaced) when the block ends without an error,
    so that a failed run leaves nothing half-written."""
    out_dir = Path(out_dir)
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=out_dir.parent, prefix=prefix) as tmp:
            folder = Path(tmp)
            yield folder
            out_dir.mkdir(exist_ok=True)
            for f in sorted(folder.iterdir()):
                shutil.move(str(f), str(out_dir / f.name))
    except OSError as exc:
        if prefix not in str(exc.filename or "") and exc.filename not in (str(out_dir), str(out_dir.parent)):
            raise
        # Name the user's folder, not the hidden one beside it.
        raise OSError(exc.errno, f"cannot write the folder ({exc.strerror or exc})", str(out_dir)) from None


def write_report(problem, result, out_dir, input_path=None, command_line=None, emg=None,
                 emg_files=()) -> list[str]:
    """Write the report of ``result`` (a :class:`~relaxfinger.results.SolveResult` of
    ``problem``) into ``out_dir`` (created; files of the same names are replaced), with
    the sEMG comparison ``emg`` (:class:`~relaxfinger.studies.emg.EmgComparison`) of the
    recording files ``emg_files`` if given. Returns the names of the files written."""
    with staged_folder(out_dir) as folder:
        files = _figures(problem, result, folder, emg)
        sections = _sections(problem, result, files, emg)
        man = manifest(problem, result, input_path, command_line)
        if emg_files:
            man["emg_files"] = {str(f): hashlib.sha256(Path(f).read_bytes()).hexdigest() for f in emg_files}
        if emg is not None:
            (folder / "emg_comparison.json").write_text(json.dumps({
                "synthetic": emg.synthetic, "muscles": emg.muscles, "postures": emg.postures.tolist(),
                "model_normalised": emg.model.tolist(), "experiment_normalised": emg.experiment.tolist(),
                "pearson_r": emg.pearson_r, "rmse": emg.rmse}, indent=1) + "\n", encoding="utf-8")
        (folder / "report.md").write_text(_markdown(sections, man), encoding="utf-8")
        (folder / "index.html").write_text(_html(sections, folder, man), encoding="utf-8")
        (folder / "manifest.json").write_text(json.dumps(man, indent=2) + "\n", encoding="utf-8")
        (folder / "results.json").write_text(json.dumps(result.to_json(), indent=1) + "\n", encoding="utf-8")
        write_exports(result, folder, problem.name, times=problem.times)
        names = sorted(f.name for f in folder.iterdir())
    return names

