"""`relaxfinger compare`: configurations, metrics against hand-worked values, the report
folder, reproducible CSVs, skipped and unknown solvers."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from relaxfinger.cli import main
from relaxfinger.io.problem import load_problem
from relaxfinger.pipeline import solve
from relaxfinger.render.compare_report import rows_csv
from relaxfinger.studies.compare import COLUMNS, configurations, run_comparison, shifted_geometric_mean

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "problems" / "bench"
SMALL = [str(BENCH / "table2.toml"), str(BENCH / "degenerate.toml")]


def test_shifted_geometric_mean_by_hand():
    t = [0.001, 0.010, 0.100]
    by_hand = math.exp((math.log(0.011) + math.log(0.020) + math.log(0.110)) / 3) - 0.010
    assert shifted_geometric_mean(t) == pytest.approx(by_hand, rel=1e-14)
    assert shifted_geometric_mean([0.5, 0.5]) == pytest.approx(0.5, rel=1e-14)


def test_rows_judged_by_validation_against_the_certified_optimum():
    configs, _ = configurations(["alternating", "slsqp"], ["CLARABEL"], [1e-8], ["warm", "cold"])
    rows, refs = run_comparison(SMALL, configs)
    ref = solve(load_problem(SMALL[1]))
    assert refs["degenerate"]["cost"] == pytest.approx([p.cost for p in ref.postures], rel=1e-12)
    for r in rows:
        assert r["success"] == (r["status"] == "optimal")
        if r["success"]:
            assert r["gap"] == pytest.approx((r["cost"] - r["reference_cost"]) / r["reference_cost"], abs=1e-300) \
                if r["reference_cost"] > 0 else True
            assert r["at_optimum"] == (r["gap"] <= 1e-6)
            # No validated point lies below the certified optimum by more than rounding.
            assert r["gap"] >= -1e-9
    assert len(rows) == len(configs) * 13


@pytest.mark.slow
def test_two_runs_give_the_same_csv_apart_from_timing():
    configs, _ = configurations(["alternating", "lifted", "slsqp"], ["CLARABEL", "OSQP"], [1e-10], ["warm", "cold"])
    a = rows_csv(run_comparison(SMALL, configs)[0])
    b = rows_csv(run_comparison(SMALL, configs)[0])

    def untimed(text):
        rows = list(csv.reader(io.StringIO(text)))
        assert rows[0] == list(COLUMNS)
        return [r[:-1] for r in rows]

    assert untimed(a) == untimed(b)
    assert a != "" and len(untimed(a)) == 1 + len(configs) * 13


@pytest.mark.slow
def test_compare_writes_the_report_and_lists_skipped_solvers(tmp_path, capsys):
    out = tmp_path / "cmp"
    code = main(["compare", *SMALL, "--methods", "alternating,lifted", "--qp-solvers", "CLARABEL,GUROBI",
                 "--out", str(out), "--quiet"])
    assert code == 0
    for name in ("report.md", "report.html", "runs.csv", "summary.json", "manifest.json", "fig_profile.png",
                 "fig_gaps.png"):
        assert (out / name).exists(), name
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "alternating GUROBI: not installed" in md
    summary = json.loads((out / "summary.json").read_text())["summary"]
    assert summary["lifted"]["success_rate"] == 1.0 and summary["lifted"]["at_optimum_rate"] == 1.0
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.count('src="data:image/png;base64,') == 2
    assert "<h1>relaxfinger comparison</h1>" in html and html.count("<h1>") == 1


@pytest.mark.parametrize("args, names", [
    (["--methods", "alternating,newton"], ["newton", "alternating", "slsqp"]),
    (["--qp-solvers", "CLARABEL,FOO"], ["FOO", "OSQP", "SCS"]),
    (["--starts", "hot"], ["hot", "warm", "cold"]),
])
def test_unknown_names_are_usage_errors(tmp_path, capsys, args, names):
    out = tmp_path / "cmp"
    assert main(["compare", SMALL[0], "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("relaxfinger: error:")
    for n in names:
        assert n in err
    assert not out.exists()


# --------------------------------------------------------------------------- figures


@pytest.fixture(scope="module")
def full_comparison():
    """The default configurations (every method, QP solver, tolerance and start) on the two small problems."""
    from relaxfinger.studies.compare import compare

    configs, skipped = configurations(["alternating", "lifted", "slsqp", "ipopt"], ["CLARABEL", "OSQP", "SCS"],
                                      [1e-8, 1e-12], ["warm", "cold"])
    return compare(SMALL, configs, skipped)


def _no_offset_text(fig):
    """Every axis of ``fig`` after drawing: no offset or ×10ⁿ label to combine with the ticks."""
    fig.canvas.draw()
    for ax in fig.axes:
        assert ax.xaxis.get_offset_text().get_text() == "" and ax.yaxis.get_offset_text().get_text() == ""


def test_the_gap_figure_has_at_most_four_configurations_a_panel(full_comparison):
    import matplotlib.pyplot as plt

    from relaxfinger.render.compare_report import figures, gap_panels

    rows = full_comparison.rows
    labels = list(full_comparison.summary)
    panels = gap_panels(rows)
    assert sorted(lb for _, group in panels for lb in group) == sorted(labels)  # each configuration once
    figs = figures(rows)
    shown = [ax for ax in figs["gaps"].axes if ax.get_visible()]
    assert len(shown) == len(panels) and all(ax.get_xscale() == "log" for ax in shown)
    assert shared_limits(shown)
    for ax, (_, group) in zip(shown, panels, strict=True):
        curves = [ln for ln in ax.get_lines() if ln.get_label() and not ln.get_label().startswith("_")]
        assert len(curves) == len(group) <= 4
        for line, label in zip(curves, group, strict=True):
            # The curve at 1e-6 is the share of the configuration's postures at the optimum.
            x, y = line.get_xdata(), line.get_ydata()
            at = y[np.searchsorted(x, 1e-6 * (1 + 1e-9), side="right") - 1]
            assert at == pytest.approx(full_comparison.summary[label]["at_optimum_rate"], abs=1e-12), label
            assert y[-1] == pytest.approx(full_comparison.summary[label]["success_rate"], abs=1e-12), label
    for fig in figs.values():
        _no_offset_text(fig)
        plt.close(fig)


def shared_limits(axes) -> bool:
    return len({ax.get_xlim() for ax in axes}) == 1 and len({ax.get_ylim() for ax in axes}) == 1


def test_the_profile_tells_every_configuration_apart(full_comparison):
    import matplotlib.pyplot as plt

    from relaxfinger.render.compare_report import figures

    labels = list(full_comparison.summary)
    fig = figures(full_comparison.rows)["profile"]
    lines = [ln for ln in fig.axes[0].get_lines() if not ln.get_label().startswith("_")]
    assert [ln.get_label() for ln in lines] == labels
    looks = {(ln.get_color(), ln.get_marker(), str(ln.get_linestyle())) for ln in lines}
    assert len(looks) == len(labels)  # apart in grey too: no two share marker and line style and colour
    assert [t.get_text() for t in fig.legends[0].get_texts()] == labels
    fig.canvas.draw()
    legend, axes = fig.legends[0].get_window_extent(), fig.axes[0].get_window_extent()
    assert legend.y1 <= axes.y0 and fig.bbox.contains(legend.x0, legend.y0) and fig.bbox.contains(legend.x1, legend.y1)
    for ln in lines:  # a share of postures that never falls, at most the share at the optimum
        y = ln.get_ydata()
        assert np.all(np.diff(y) >= 0) and y[-1] <= full_comparison.summary[ln.get_label()]["at_optimum_rate"] + 1e-12
    _no_offset_text(fig)
    plt.close(fig)


@pytest.mark.slow
def test_the_comparison_folder_has_vector_figures_and_captions(full_comparison, tmp_path):
    import xml.etree.ElementTree as ET

    from relaxfinger.render.compare_report import write_comparison

    names = write_comparison(full_comparison, tmp_path / "cmp")
    folder = tmp_path / "cmp"
    for key in ("profile", "gaps"):
        assert {f"fig_{key}.png", f"fig_{key}.svg", f"fig_{key}.pdf"} <= set(names)
        assert (folder / f"fig_{key}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert ET.parse(folder / f"fig_{key}.svg").getroot().tag.endswith("svg")
        assert (folder / f"fig_{key}.pdf").read_bytes()[:5] == b"%PDF-"
    md = (folder / "report.md").read_text(encoding="utf-8")
    for n, key in ((1, "profile"), (2, "gaps")):
        image = f"![Figure {n}](fig_{key}.png)"
        caption = md.split(image, 1)[1].lstrip("\n").splitlines()[0]
        assert caption.startswith(f"*Figure {n}. ") and caption.endswith(
            f"* Vector graphics: [SVG](fig_{key}.svg), [PDF](fig_{key}.pdf)."), caption
    page = (folder / "report.html").read_text(encoding="utf-8")
    assert page.count("<em>Figure ") == 2 and '<a href="fig_gaps.pdf">PDF</a>' in page
    assert page.count('src="data:image/png;base64,') == 2
