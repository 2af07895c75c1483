"""`relaxfinger report A.toml --beside B.toml`: a second problem of the same postures
shown beside the first (relaxfinger.render.beside)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from relaxfinger.io.problem import problem_from_arrays
from relaxfinger.model.geometry import moment_arms
from relaxfinger.model.params import DEFAULT
from relaxfinger.pipeline import solve
from relaxfinger.render.beside import largest_differences, same_postures
from relaxfinger.render.style import MUSCLE_STYLE

THETA = np.radians([[10.0, 20.0, 15.0], [30.0, 45.0, 40.0], [50.0, 70.0, 60.0]])
MEXT = np.array([[0.6e-3, 1.2e-3, 2.0e-3], [0.9e-3, 1.6e-3, 2.6e-3], [0.4e-3, 2.0e-3, 3.1e-3]])


def _problem_file(folder: Path, name: str, angles, extra: str = "") -> Path:
    rows = ", ".join("[" + ", ".join(f"{v:.6f}" for v in row) + "]" for row in angles)
    loads = ", ".join("[" + ", ".join(f"{v * 1e3:.6f}" for v in row) + "]" for row in MEXT[:len(angles)])
    path = folder / f"{name}.toml"
    path.write_text(f'name = "{name}"\n[postures]\nunits = "deg"\nangles = [{rows}]\n'
                    f'[load]\nkind = "moments"\nunits = "N*mm"\nmoments = [{loads}]\n{extra}', encoding="utf-8")
    return path


def test_largest_differences_are_those_of_the_two_answers():
    a = problem_from_arrays("law", THETA, MEXT)
    # The same postures with moment arms 20 % longer: a second geometry, given as data.
    b = problem_from_arrays("longer", THETA, MEXT, arms=1.2 * moment_arms(THETA, DEFAULT))
    ra, rb = solve(a), solve(b)
    assert same_postures(a, b) is None
    rows = {name: (d, k, va, vb) for name, d, k, va, vb in largest_differences(ra, rb)}
    Fa, Fb = ra.array("force_N"), rb.array("force_N")
    for i, m in enumerate(("FDP", "FDS", "LU", "RI", "UI", "EDC")):
        d, k, va, vb = rows[f"F {m} (N)"]
        assert d == np.max(np.abs(Fa[:, i] - Fb[:, i])) and va == Fa[k, i] and vb == Fb[k, i]
    # Longer arms balance the same moments with smaller forces, so the cost falls.
    d, k, va, vb = rows["cost"]
    assert va > vb and d == np.max(np.abs(ra.array("cost") - rb.array("cost")))


def test_same_postures_names_what_differs(tmp_path):
    a = problem_from_arrays("a", THETA, MEXT)
    assert "2 postures" in same_postures(a, problem_from_arrays("b", THETA[:2], MEXT[:2]))
    shifted = THETA.copy()
    shifted[1, 2] += np.radians(1.0)
    assert "posture 1 " in same_postures(a, problem_from_arrays("c", shifted, MEXT))


@pytest.mark.slow
def test_cli_report_beside_writes_both_answers(tmp_path):
    deg = np.degrees(THETA)
    a = _problem_file(tmp_path, "a", deg)
    b = _problem_file(tmp_path, "b", deg, "[model]\nfmax = { LU = 40.0 }\n")
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "relaxfinger", "report", str(a), "--beside", str(b), "--out", str(out),
                          "--quiet"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    beside = json.loads((out / "results_beside.json").read_text())
    solo = subprocess.run([sys.executable, "-m", "relaxfinger", "solve", str(b), "--json", "-", "--quiet"],
                          capture_output=True, text=True)
    alone = json.loads(solo.stdout)
    assert [p["force_N"] for p in beside["postures"]] == [p["force_N"] for p in alone["postures"]]
    report = (out / "report.md").read_text()
    assert "## Beside b" in report and "fig_beside_arms.png" in report
    assert json.loads((out / "manifest.json").read_text())["beside"]["problem"] == "b"
    # Both beside figures as PNG, SVG and PDF, each with its caption (after the report's three).
    lines = report.splitlines()
    for number, (alt, key) in enumerate((("moment arms", "beside_arms"), ("muscles beside", "beside_muscles")), 4):
        for fmt in ("png", "svg", "pdf"):
            assert (out / f"fig_{key}.{fmt}").stat().st_size > 1000, (key, fmt)
        caption = lines[lines.index(f"![{alt}](fig_{key}.png)") + 2]
        assert caption.startswith(f"*Figure {number}. ") and f"[SVG](fig_{key}.svg)" in caption
    # The three postures are no motion (joints move by 20–25° a step): markers, no lines.
    assert "markers without lines" in lines[lines.index("![muscles beside](fig_beside_muscles.png)") + 2]
    page = (out / "index.html").read_text()
    assert page.count("<em>Figure ") == 5 and '<a href="fig_beside_muscles.pdf">PDF</a>' in page


def test_beside_figures_draw_both_answers_as_the_postures_need():
    """Three postures (no motion): each problem's forces as markers without lines, the
    report's problem filled, the other open; one posture: grouped bars of both, and the
    silent muscles of both named in the legend."""
    import matplotlib.pyplot as plt

    from relaxfinger.render.beside import Beside, beside_figures

    a = problem_from_arrays("law", THETA, MEXT)
    b = problem_from_arrays("longer", THETA, MEXT, arms=1.2 * moment_arms(THETA, DEFAULT))
    ra, rb = solve(a), solve(b)
    figs = beside_figures(a, ra, Beside(b, rb), np.arange(3), "posture")
    try:
        force_ax = figs["beside_muscles"].axes[0]
        Fa, Fb = ra.array("force_N"), rb.array("force_N")
        lines = [ln for ln in force_ax.get_lines() if len(ln.get_xdata()) == 3]
        assert lines and all(ln.get_linestyle() == "None" for ln in lines)
        filled = {ln.get_color(): ln for ln in lines if ln.get_markerfacecolor() != "none"}
        hollow = {ln.get_color(): ln for ln in lines if ln.get_markerfacecolor() == "none"}
        for i, m in enumerate(("FDP", "FDS", "LU", "RI", "UI", "EDC")):
            color = MUSCLE_STYLE[m]["color"]
            if np.all(Fa[:, i] <= 1e-9 * DEFAULT.fmax[i]):
                assert color not in filled  # silent: not drawn
            else:
                np.testing.assert_array_equal(filled[color].get_ydata(), Fa[:, i])
            if not np.all(Fb[:, i] <= 1e-9 * DEFAULT.fmax[i]):
                np.testing.assert_array_equal(hollow[color].get_ydata(), Fb[:, i])
        legend = [t.get_text() for t in figs["beside_muscles"].axes[-1].get_legend().get_texts()]
        assert legend[:2] == ["filled: law", "open, larger: longer (a ring round the dot: the same)"]
    finally:
        for fig in figs.values():
            plt.close(fig)
    one_a, one_b = problem_from_arrays("law", THETA[1], MEXT[1]), problem_from_arrays(
        "longer", THETA[1], MEXT[1], arms=1.2 * moment_arms(THETA[1:2], DEFAULT))
    ra, rb = solve(one_a), solve(one_b)
    figs = beside_figures(one_a, ra, Beside(one_b, rb), np.arange(1), "posture")
    try:
        heights = [p.get_height() for p in figs["beside_muscles"].axes[0].patches]
        assert heights == [*ra.postures[0].force_N, *rb.postures[0].force_N]
        arms = [p.get_height() for p in figs["beside_arms"].axes[0].patches]  # the DIP's two arms, both problems
        np.testing.assert_allclose(arms, [*one_a.moment_arms_m[0, [0, 8]] * 1e3, *one_b.moment_arms_m[0, [0, 8]] * 1e3],
                                   rtol=1e-12)
    finally:
        for fig in figs.values():
            plt.close(fig)


def test_cli_report_beside_refuses_other_postures(tmp_path):
    deg = np.degrees(THETA)
    a = _problem_file(tmp_path, "a", deg)
    b = _problem_file(tmp_path, "b", deg[:2])
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "relaxfinger", "report", str(a), "--beside", str(b), "--out", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 2 and not out.exists()
    assert run.stderr.count("\n") == 1 and "same postures" in run.stderr and "Traceback" not in run.stderr
