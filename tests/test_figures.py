"""The figures of `relaxfinger report` as a paper needs them: every figure as PNG, SVG
and PDF with its caption in report.md and index.html; the chart the postures need
(bars for one posture, markers without lines for postures that are not a motion, lines
against the time or the posture index for a motion); axes without offsets; silent
muscles named, not hidden. The drawn values are checked against the result document."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from relaxfinger.cli import main
from relaxfinger.io.problem import load_problem
from relaxfinger.model.params import BETA_MUSCLES, MUSCLES
from relaxfinger.pipeline import solve
from relaxfinger.render.report import figures
from relaxfinger.render.style import MUSCLE_STYLE, posture_layout
from relaxfinger.results import reproduces

#: Every test here renders reports of four problems (about 20 s): the fast loop leaves them out.
pytestmark = [pytest.mark.slow, pytest.mark.machine]

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("muscles", "beta", "certificate")


def _random_postures(folder: Path) -> Path:
    """Six postures drawn at random (seeded) across the range of motion, a fingertip
    force: postures that are not one motion."""
    angles = np.random.default_rng(2014).uniform([0.0, 0.0, 0.0], [70.0, 90.0, 80.0], size=(6, 3))
    rows = ", ".join("[" + ", ".join(f"{v:.4f}" for v in row) + "]" for row in angles)
    path = folder / "random.toml"
    path.write_text(f'name = "random"\n[postures]\nunits = "deg"\nangles = [{rows}]\n'
                    '[load]\nkind = "fingertip"\nforce = [0.0, -1.0]\n', encoding="utf-8")
    return path


def _motion(folder: Path, n: int = 12) -> Path:
    """A closing–opening motion as an OpenSim .mot file (time 0 … 1.1 s) and its problem."""
    s = np.sin(np.pi * np.arange(n) / (n - 1)) ** 2
    rows = "".join(f"{0.1 * i:.3f}\t{70 * v:.6f}\t{100 * v:.6f}\t{80 * v:.6f}\n" for i, v in enumerate(s))
    (folder / "motion.mot").write_text(f"motion\nversion=1\nnRows={n}\nnColumns=4\ninDegrees=yes\nendheader\n"
                                       "time\tdip_flexion\tpip_flexion\tmcp_flexion\n" + rows, encoding="utf-8")
    path = folder / "motion.toml"
    path.write_text('name = "motion"\n[postures]\nmot = { file = "motion.mot", columns = '
                    '["dip_flexion", "pip_flexion", "mcp_flexion"] }\n[load]\nkind = "gravity"\n', encoding="utf-8")
    return path


class Case:
    """A problem's report folder, its result document and the figures' objects."""

    def __init__(self, path: Path, out: Path):
        assert main(["report", str(path), "--out", str(out), "--quiet"]) == 0
        self.out = out
        self.problem = load_problem(path)
        self.doc = json.loads((out / "results.json").read_text(encoding="utf-8"))
        self.figs = figures(self.problem, solve(self.problem))
        for fig in self.figs.values():
            fig.canvas.draw()  # offsets and tick labels are set when drawn

    def column(self, key: str, names) -> np.ndarray:
        return np.array([[np.nan if p[key][m] is None else p[key][m] for m in names] for p in self.doc["postures"]])

    def silent(self) -> set[str]:
        """The muscles at ≤ 1e-9 Fmax at every posture, from the result document."""
        forces = self.column("force_N", MUSCLES)
        return {m for i, m in enumerate(MUSCLES) if np.all(forces[:, i] <= 1e-9 * self.problem.params.fmax[i])}


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    folder = tmp_path_factory.mktemp("figures")
    made = {"single": Case(ROOT / "problems" / "table2.toml", folder / "single"),
            "unordered": Case(_random_postures(folder), folder / "unordered"),
            "trajectory": Case(ROOT / "problems" / "closing_opening_coarse.toml", folder / "trajectory"),
            "mot": Case(_motion(folder), folder / "mot")}
    yield made
    import matplotlib.pyplot as plt

    for case in made.values():
        for fig in case.figs.values():
            plt.close(fig)


def test_each_problem_gets_the_chart_its_postures_need(cases):
    assert {k: posture_layout(c.problem) for k, c in cases.items()} == {
        "single": "single", "unordered": "unordered", "trajectory": "trajectory", "mot": "trajectory"}


@pytest.mark.parametrize("kind", ["single", "unordered", "trajectory", "mot"])
def test_every_figure_is_png_svg_and_pdf(cases, kind):
    out = cases[kind].out
    for key in KEYS:
        assert (out / f"fig_{key}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (out / f"fig_{key}.pdf").read_bytes()[:5] == b"%PDF-"
        root = ET.parse(out / f"fig_{key}.svg").getroot()
        assert root.tag == "{http://www.w3.org/2000/svg}svg"
        # Print size: the SVG is as wide as a journal's column or page (3.5 or 7.2 in = 252 or 518.4 pt).
        assert root.get("width") in ("252pt", "518.4pt"), root.get("width")


@pytest.mark.parametrize("kind", ["single", "unordered", "trajectory", "mot"])
def test_every_figure_has_its_caption_in_the_markdown_and_the_html(cases, kind):
    out = cases[kind].out
    md = (out / "report.md").read_text(encoding="utf-8").splitlines()
    page = (out / "index.html").read_text(encoding="utf-8")
    for number, key in enumerate(KEYS, start=1):
        k = md.index(f"![{key}](fig_{key}.png)")
        blank, caption = md[k + 1], md[k + 2]  # its own paragraph, under the figure
        assert blank == "", blank
        assert caption.startswith(f"*Figure {number}. ") and len(caption) > 200, caption
        assert f"[SVG](fig_{key}.svg)" in caption and f"[PDF](fig_{key}.pdf)" in caption
        m = re.search(rf'<img alt="{key}" src="data:image/png;base64,[^"]+">\s*<p><em>Figure {number}\. (.+?)</em>',
                      page)
        assert m, key
        assert f'<a href="fig_{key}.svg">SVG</a>' in page and f'<a href="fig_{key}.pdf">PDF</a>' in page
    assert "*Figure 4." not in "\n".join(md)  # three figures, numbered in order


@pytest.mark.parametrize("kind", ["single", "unordered", "trajectory", "mot"])
def test_no_axis_has_an_offset_or_a_power_of_ten_label(cases, kind):
    for key, fig in cases[kind].figs.items():
        for ax in fig.axes:
            assert ax.xaxis.get_offset_text().get_text() == "", (key, ax.get_ylabel())
            assert ax.yaxis.get_offset_text().get_text() == "", (key, ax.get_ylabel())


def test_one_posture_certificate_is_bars_of_cost_bound_gap_and_residual(cases):
    case = cases["single"]
    q = case.doc["postures"][0]
    cost_ax, gap_ax, res_ax = case.figs["certificate"].axes
    heights = [b.get_height() for b in cost_ax.patches]
    assert heights == [q["cost"], q["lower_bound"]]
    lo, hi = cost_ax.get_ylim()
    assert lo == 0.0 and hi > max(heights)
    # The tick labels are numbers a reader reads, not a spread of rounding.
    labels = [t.get_text() for v, t in zip(cost_ax.get_yticks(), cost_ax.get_yticklabels(), strict=True) if v <= hi]
    assert labels[:3] == ["0", "5e-7", "1e-6"] and "2.5e-6" in labels
    assert [t.get_text() for t in cost_ax.texts if "e-06" in t.get_text()] == [f"{q['cost']:.10g}",
                                                                               f"{q['lower_bound']:.10g}"]
    # The gap: a bar from the foot of a log axis up to the gap, below the target line.
    assert gap_ax.get_yscale() == "log" and res_ax.get_yscale() == "log"
    bar = gap_ax.patches[0]
    assert bar.get_y() + bar.get_height() == pytest.approx(q["gap"], rel=1e-12)
    glo, ghi = gap_ax.get_ylim()
    assert 0 < glo < 1e-16 and glo < q["gap"] < 1e-6 < ghi
    bar = res_ax.patches[0]
    assert bar.get_y() + bar.get_height() == pytest.approx(q["residuals"]["equilibrium_Nm"], rel=1e-12)
    rlo, rhi = res_ax.get_ylim()
    assert rlo < q["residuals"]["equilibrium_Nm"] < rhi


def test_one_posture_is_bars_labelled_with_their_values(cases):
    case = cases["single"]
    q = case.doc["postures"][0]
    force_ax = case.figs["muscles"].axes[0]
    assert reproduces([b.get_height() for b in force_ax.patches], [q["force_N"][m] for m in MUSCLES])
    assert [b.get_facecolor()[:3] for b in force_ax.patches] == [
        tuple(int(MUSCLE_STYLE[m]["color"][k:k + 2], 16) / 255 for k in (1, 3, 5)) for m in MUSCLES]
    silent = case.silent()
    assert silent == {"FDP", "FDS"}  # Table 2's posture: the flexors rest
    ticks = [t.get_text() for t in force_ax.get_xticklabels()]
    assert ticks == [m + ("\n(silent)" if m in silent else "") for m in MUSCLES]
    # Each bar's label is its value to three significant digits, read back as a number.
    values = [float(t.get_text()) for t in force_ax.texts]
    for v, m in zip(values, MUSCLES, strict=True):
        f = q["force_N"][m]
        half = 0.0 if f == 0 else 0.5 * 10.0 ** (np.floor(np.log10(abs(f))) - 2)  # half the third digit
        assert abs(v - f) <= half * (1 + 1e-9), (m, v, f)
    # β: a bar per β muscle, the interval of all optimal β as an error bar on it.
    beta_ax = case.figs["beta"].axes[0]
    assert reproduces([b.get_height() for b in beta_ax.patches], [q["beta"][m] for m in BETA_MUSCLES])
    segments = np.concatenate([c.get_segments() for c in beta_ax.collections])
    spans = sorted((float(s[:, 1].min()), float(s[:, 1].max())) for s in segments)
    # The bar is drawn as β − (β − lo) … β + (hi − β): lo and hi to rounding, not to the bit.
    assert reproduces(spans, sorted(tuple(q["beta_interval"][m]) for m in BETA_MUSCLES))


def test_postures_that_are_no_motion_are_markers_without_lines(cases):
    case = cases["unordered"]
    n = case.problem.n
    for key, fig in case.figs.items():
        for ax in fig.axes:
            data = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == n]
            assert data, (key, ax.get_title(), ax.get_ylabel())
            for ln in data:
                assert ln.get_linestyle() == "None" and ln.get_marker() not in ("", "None", None), (key, ln.get_label())
                assert list(ln.get_xdata()) == list(range(n))
            ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
            assert ticks and all(float(t).is_integer() for t in ticks), (key, ticks)
    # Each marker is the value of the result document.
    force_ax = case.figs["muscles"].axes[0]
    forces = case.column("force_N", MUSCLES)
    for i, m in enumerate(MUSCLES):
        drawn = [ln for ln in force_ax.get_lines() if ln.get_label() == m]
        if m in case.silent():
            assert not drawn
        else:
            np.testing.assert_array_equal(drawn[0].get_ydata(), forces[:, i])


@pytest.mark.parametrize("kind, xlabel", [("trajectory", "posture"), ("mot", "time (s)")])
def test_a_motion_is_lines_against_its_time_or_the_posture_index(cases, kind, xlabel):
    case = cases[kind]
    x = list(case.problem.times) if kind == "mot" else list(range(case.problem.n))
    for key, fig in case.figs.items():
        for ax in fig.axes:
            assert ax.get_xlabel() == xlabel
            curves = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == case.problem.n]
            assert curves, (key, ax.get_title())
            for ln in curves:
                assert list(ln.get_xdata()) == x
                assert ln.get_linestyle() != "None", (key, ax.get_ylabel(), ln.get_label())
    force_ax = case.figs["muscles"].axes[0]
    for m in set(MUSCLES) - case.silent():
        line = next(ln for ln in force_ax.get_lines() if ln.get_label() == m)
        assert (line.get_color(), line.get_marker()) == (MUSCLE_STYLE[m]["color"], MUSCLE_STYLE[m]["marker"])
        assert line.get_linestyle() == {"-": "-", "--": "--", "-.": "-.", ":": ":"}.get(
            MUSCLE_STYLE[m]["linestyle"], "--")  # matplotlib names a dash pattern "--"


@pytest.mark.parametrize("kind", ["unordered", "trajectory", "mot"])
def test_silent_muscles_are_named_in_the_legend_and_not_drawn(cases, kind):
    case = cases[kind]
    silent = case.silent()
    assert silent  # each of these problems has muscles that carry no force anywhere
    fig = case.figs["muscles"]
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    for m in MUSCLES:
        assert (f"{m} (silent: 0 at every posture)" in legend) == (m in silent), m
        assert (m in legend) == (m not in silent), m
    for ax in fig.axes[:5]:
        assert not {ln.get_label() for ln in ax.get_lines()} & silent
    caption = next(ln for ln in (case.out / "report.md").read_text(encoding="utf-8").splitlines()
                   if ln.startswith("*Figure 1."))
    assert "silent (0 at every posture)" in caption and all(m in caption for m in silent)


@pytest.mark.parametrize("kind", ["unordered", "trajectory", "mot"])
def test_beta_of_a_silent_muscle_is_said_unidentified_not_a_band(cases, kind):
    case = cases[kind]
    beta = case.column("beta", BETA_MUSCLES)
    free = {m for j, m in enumerate(BETA_MUSCLES) if not np.isfinite(beta[:, j]).any()}
    assert free <= case.silent() and (free or kind == "unordered")  # the motion: LU, RI and UI rest throughout
    for m, ax in zip(BETA_MUSCLES, case.figs["beta"].axes, strict=True):
        said = [t.get_text() for t in ax.texts if "unidentified" in t.get_text()]
        if m in free:
            assert said == [f"β {m} unidentified:\n{m} carries no force\nat any posture"]
            assert not ax.collections  # no band (nor error bars) spanning the box
        else:
            assert not said and ax.collections  # the interval of all optimal β is drawn


@pytest.mark.parametrize("kind", ["trajectory", "unordered"])
def test_gaps_and_residuals_are_on_log_axes_above_their_floors(cases, kind):
    case = cases[kind]
    _, gap_ax, res_ax = case.figs["certificate"].axes
    gaps = np.array([p["gap"] for p in case.doc["postures"]])
    for ax, values in ((gap_ax, gaps), (res_ax, np.array([p["residuals"]["equilibrium_Nm"]
                                                          for p in case.doc["postures"]]))):
        assert ax.get_yscale() == "log"
        drawn = next(ln for ln in ax.get_lines() if len(ln.get_xdata()) == case.problem.n)
        floor = ax.get_ylim()[0] * 10.0
        np.testing.assert_allclose(drawn.get_ydata(), np.maximum(values, floor), rtol=1e-12)
        assert ax.get_ylim()[1] > values.max()
    assert gap_ax.get_ylim()[0] * 10.0 == pytest.approx(1e-16, rel=1e-12)
    assert gap_ax.get_ylim()[1] > 1e-6  # the target is in view


def test_the_same_figure_gives_the_same_files_and_markdown_stays_text(cases, tmp_path):
    """A second report of Table 2: the SVG and PDF carry no date, so their bytes are the
    same; the page shows a unit's asterisk (N*mm) as written, not as emphasis."""
    again = tmp_path / "again"
    assert main(["report", str(ROOT / "problems" / "table2.toml"), "--out", str(again), "--quiet"]) == 0
    for key in KEYS:
        for fmt in ("svg", "pdf"):
            assert (again / f"fig_{key}.{fmt}").read_bytes() == (cases["single"].out / f"fig_{key}.{fmt}").read_bytes()
    page = (again / "index.html").read_text(encoding="utf-8")
    assert "M_ext in N*mm" in page and page.count("<em>") == len(KEYS)
