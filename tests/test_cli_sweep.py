"""`relaxfinger sweep`: bad input, an unreachable scheduler, the same numbers in this
process, on a local cluster and on a running scheduler, and the statistics of the output
files checked against a second computation from samples.csv and the nominal solution."""

from __future__ import annotations

import csv
import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from cli_cases import run
from scipy.stats import spearmanr

from relaxfinger.formulation.block import PostureBlock
from relaxfinger.formulation.feasibility import largest_load
from relaxfinger.io.problem import load_problem
from relaxfinger.model.params import DEFAULT, MUSCLES
from relaxfinger.pipeline import solve
from relaxfinger.results import reproduces
from relaxfinger.studies.sweep import rank_correlation

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = str(ROOT / "problems" / "table2.toml")

THREE_POSTURES = """\
name = "three"
[postures]
units = "deg"
angles = [[10.0, 20.0, 30.0], [40.0, 60.0, 20.0], [70.0, 90.0, 60.0]]
[load]
kind = "moments"
units = "N*mm"
moments = [[10.0, 20.0, 30.0], [0.0, 20.0, 50.0], [5.0, 10.0, 40.0]]
"""


def read_csv(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    path = tmp_path_factory.mktemp("problem") / "three.toml"
    path.write_text(THREE_POSTURES, encoding="utf-8")
    return path


@pytest.mark.parametrize("args, words", [
    (["--vary", "pcsa=20%"], "unknown parameter 'pcsa'"),
    (["--vary", "fmax=-5%"], "must be positive"),
    (["--vary", "fmax=0"], "must be positive"),
    (["--vary", "fmax=lots"], "must be a number or a percentage"),
    (["--vary", "fmax=nan"], "must be positive"),
    (["--vary", "segment_mass=10%"], "given as joint moments"),
    (["--samples", "0"], "--samples must be at least 1"),
    (["--samples", "-3"], "--samples must be at least 1"),
    (["--seed", "-1"], "--seed must be non-negative"),
    (["--workers", "-1"], "--workers must be 0 or more"),
    (["--connect-timeout", "0"], "--connect-timeout must be a positive"),
    (["--scheduler", "foo:bar:baz"], "invalid address"),
    (["--scheduler", "tcp://127.0.0.1:8786", "--workers", "2"], "with --scheduler"),
])
def test_bad_input_exits_2_with_one_message(capsys, tmp_path, args, words):
    out = tmp_path / "sweep"
    argv = ["sweep", TABLE2, "--samples", "3", "--out", out, *args]
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert err.startswith("relaxfinger: error: ") and words in err, err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_an_unknown_qp_solver_of_the_file_is_bad_input(capsys, tmp_path, three):
    path = tmp_path / "osqp.toml"
    path.write_text(three.read_text() + '[solver]\nqp_solver = "NOPE"\n', encoding="utf-8")
    code, _, err = run(capsys, "sweep", path, "--samples", "2", "--workers", "0", "--out", tmp_path / "s")
    assert code == 2 and "NOPE" in err and not (tmp_path / "s").exists()


@pytest.mark.parametrize("command", ["validate", "solve", "report", "compare", "explain", "sweep"])
def test_every_command_has_a_help(capsys, command):
    code, out, _ = run(capsys, command, "--help")
    assert code == 0 and f"usage: relaxfinger {command}" in out


def test_sweep_help_lists_the_quantities_and_the_default(capsys):
    code, out, _ = run(capsys, "sweep", "--help")
    assert code == 0
    for name in ("fmax", "l0", "moment_arms", "segment_length", "segment_mass", "--scheduler", "--workers 0"):
        assert name in out, name
    assert "default fmax=20%,moment_arms=15%,l0=10%" in " ".join(out.split())


def test_non_numeric_samples_is_a_usage_error(capsys, tmp_path):
    code, _, err = run(capsys, "sweep", TABLE2, "--samples", "many", "--out", tmp_path / "s")
    assert code == 2 and "invalid int value: 'many'" in err


@pytest.mark.slow
def test_unreachable_scheduler_exits_1_after_the_bounded_wait(tmp_path):
    """A port nobody listens on: status 1 after about --connect-timeout, one message,
    no traceback (a real process, so that anything printed at exit is seen too)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "relaxfinger.cli", "sweep", TABLE2, "--samples", "2",
                           "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", "2",
                           "--out", str(tmp_path / "s")], capture_output=True, text=True, timeout=120)
    elapsed = time.perf_counter() - t0
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"relaxfinger: error: cannot connect to the Dask scheduler at tcp://127.0.0.1:{port} within 2 s: "
        f"Timed out trying to connect to tcp://127.0.0.1:{port} after 2 s"]
    assert 2.0 <= elapsed < 30.0
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_a_scheduler_without_workers_exits_1_after_the_bounded_wait(capsys, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=0, dashboard_address=None, silence_logs=50) as cluster:
        t0 = time.perf_counter()
        code, _, err = run(capsys, "sweep", TABLE2, "--samples", "2", "--scheduler", cluster.scheduler_address,
                           "--connect-timeout", "1.5", "--out", tmp_path / "s")
        elapsed = time.perf_counter() - t0
    assert code == 1
    assert err.strip() == (f"relaxfinger: error: the Dask scheduler at {cluster.scheduler_address} "
                           "has no workers (waited 1.5 s)")
    assert 1.5 <= elapsed < 20 and not (tmp_path / "s").exists()


@pytest.mark.slow
@pytest.mark.parametrize("preload, words", [
    ("import relaxfinger\nrelaxfinger.__version__ = '0.0.0-other'\n",
     "2 of its 2 workers run another relaxfinger version"),
    ("import sys\nsys.modules['relaxfinger'] = None\n", "its workers cannot run relaxfinger"),
])
def test_workers_with_another_or_no_relaxfinger_are_refused(capsys, tmp_path, preload, words):
    """Workers that report another relaxfinger version (set by a preload script), or cannot
    import it at all: status 1 before any sample runs, saying so."""
    distributed = pytest.importorskip("distributed")
    script = tmp_path / "preload_worker.py"
    script.write_text(preload, encoding="utf-8")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None, silence_logs=50,
                                  preload=[str(script)]) as cluster:
        code, _, err = run(capsys, "sweep", TABLE2, "--samples", "2", "--scheduler", cluster.scheduler_address,
                           "--out", tmp_path / "s")
    assert code == 1
    assert err.startswith(f"relaxfinger: error: the Dask scheduler at {cluster.scheduler_address}: {words}"), err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "s").exists()


@pytest.mark.slow
def test_same_numbers_in_this_process_on_a_local_cluster_and_on_a_scheduler(capsys, tmp_path, three):
    """samples.csv byte for byte the same: --workers 0 (no Dask), the default local
    cluster with 2 worker processes, and a running cluster reached by its address."""
    distributed = pytest.importorskip("distributed")
    common = ["sweep", three, "--samples", "6", "--vary", "fmax=20%,moment_arms=15%,l0=10%", "--seed", "11", "--quiet"]
    assert run(capsys, *common, "--workers", "0", "--out", tmp_path / "serial")[0] == 0
    assert run(capsys, *common, "--workers", "2", "--out", tmp_path / "local")[0] == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=50) as cluster:
        assert run(capsys, *common, "--scheduler", cluster.scheduler_address, "--out", tmp_path / "remote")[0] == 0
    serial = (tmp_path / "serial" / "samples.csv").read_bytes()
    assert serial == (tmp_path / "local" / "samples.csv").read_bytes()
    assert serial == (tmp_path / "remote" / "samples.csv").read_bytes()
    summary = json.loads((tmp_path / "remote" / "summary.json").read_text())
    assert summary["workers"] == 2 and "scheduler" in summary["where"]
    assert summary["statuses"] == {"optimal": 18, "infeasible": 0, "failed": 0}
    for name in ("bands.csv", "sensitivity.csv", "report.md", "index.html", "manifest.json", "fig_bands.png",
                 "fig_sensitivity.png"):
        assert (tmp_path / "local" / name).stat().st_size > 0
    page = (tmp_path / "local" / "index.html").read_text(encoding="utf-8")
    assert "<h1>relaxfinger sweep</h1>" in page and page.count("<h1>") == 1
    assert (tmp_path / "local" / "report.md").read_text(encoding="utf-8").startswith("# relaxfinger sweep\n")


@pytest.mark.slow
def test_bands_of_a_vanishing_spread_are_the_nominal_answer(capsys, tmp_path, three):
    """With a spread of 1e-9 every percentile is the nominal solution's value."""
    assert run(capsys, "sweep", three, "--samples", "5", "--vary", "fmax=1e-9", "--workers", "0", "--quiet",
               "--out", tmp_path / "s")[0] == 0
    nominal = solve(load_problem(three))
    rows = read_csv(tmp_path / "s" / "bands.csv")
    assert len(rows) == 3 * 3 * 6
    for r in rows:
        want = nominal.array(r["quantity"])[int(r["posture"]), MUSCLES.index(r["muscle"])]
        for p in ("p5", "p25", "p50", "p75", "p95"):
            assert float(r[p]) == pytest.approx(want, rel=1e-6, abs=1e-12), r


def near_capacity_problem(tmp_path):
    """One posture loaded to 97 % of the largest moment the default muscles can balance in
    its direction: with Fmax varied by 20 % some samples cannot hold it."""
    theta = np.radians([30.0, 45.0, 30.0])
    direction = np.array([0.2, 0.5, 1.0])
    s = largest_load(PostureBlock.law(theta, np.zeros(3), DEFAULT), direction, DEFAULT)
    m = [float(v) for v in -0.97 * s * direction * 1e3]  # it balances −s·d
    path = tmp_path / "near.toml"
    path.write_text(f'name = "near"\n[postures]\nunits = "deg"\nangles = [[30.0, 45.0, 30.0]]\n'
                    f'[load]\nkind = "moments"\nunits = "N*mm"\nmoments = [{m[0]!r}, {m[1]!r}, {m[2]!r}]\n',
                    encoding="utf-8")
    return path


@pytest.mark.slow
def test_statistics_from_samples_csv_and_infeasible_samples(capsys, tmp_path):
    """Near capacity some samples are infeasible: exit 1, their rows have no forces, and the
    bands and rank correlations are those recomputed from samples.csv over the optimal
    rows (numpy percentiles, scipy's spearmanr)."""
    problem = near_capacity_problem(tmp_path)
    code, _, err = run(capsys, "sweep", problem, "--samples", "40", "--vary", "fmax=20%", "--workers", "0",
                       "--out", tmp_path / "s")
    assert code == 1
    rows = read_csv(tmp_path / "s" / "samples.csv")
    assert len(rows) == 40
    ok = [r for r in rows if r["status"] == "optimal"]
    bad = [r for r in rows if r["status"] != "optimal"]
    assert 3 <= len(bad) <= 37, len(bad)
    assert all(r["status"] == "infeasible" and r["force_N.EDC"] == "" for r in bad)
    assert f"{len(bad)} without an optimal answer" in err
    # Bands: numpy's percentiles of the optimal rows.
    for b in read_csv(tmp_path / "s" / "bands.csv"):
        x = np.array([float(r[f"{b['quantity']}.{b['muscle']}"]) for r in ok])
        assert int(b["samples"]) == len(ok)
        for q in (5, 25, 50, 75, 95):
            assert float(b[f"p{q}"]) == pytest.approx(np.percentile(x, q), rel=1e-12, abs=1e-300)
    # Sensitivity: scipy's Spearman ρ over the same rows.
    sens = {(r["parameter"], r["output"]): r for r in read_csv(tmp_path / "s" / "sensitivity.csv")}
    checked = 0
    for m in MUSCLES:
        f = np.array([float(r[f"fmax.{m}"]) for r in ok])
        for out in ("force_N.FDP", "activation.RI", "neural_activation.UI", "cost", "force_N.EDC"):
            y = np.array([float(r[out]) for r in ok])
            rho = sens[(f"fmax.{m}", out)]["rho_mean_over_postures"]
            if np.ptp(y) == 0:
                assert rho == ""
                continue
            assert float(rho) == pytest.approx(spearmanr(f, y).statistic, rel=1e-10, abs=1e-12)
            checked += 1
    assert checked == 24  # EDC is silent in this flexion load: no ρ
    # The physics: the muscles near their capacity get cheaper with a larger Fmax, so
    # the cost falls with it; the strongest negative correlation of the cost is an Fmax
    # of a muscle that works hard there.
    cost_rho = {m: float(sens[(f"fmax.{m}", "cost")]["rho_mean_over_postures"]) for m in MUSCLES}
    assert min(cost_rho.values()) < -0.3
    assert "infeasible" in (tmp_path / "s" / "report.md").read_text()


def test_rank_correlation_is_spearmans_with_ties_and_constant_columns():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(50, 4))
    y = np.column_stack([np.round(x[:, 0] * 2), np.exp(x[:, 1]) + rng.normal(scale=0.1, size=50), rng.normal(size=50),
                         np.zeros(50)])
    rho = rank_correlation(x, y)
    for i in range(4):
        for k in range(3):
            assert rho[i, k] == pytest.approx(spearmanr(x[:, i], y[:, k]).statistic, rel=1e-12, abs=1e-14)
    assert np.isnan(rho[:, 3]).all()
    # A monotone transformation correlates perfectly.
    assert rank_correlation(x[:, :1], np.exp(-x[:, :1]))[0, 0] == pytest.approx(-1.0, abs=1e-15)
    assert math.isclose(rank_correlation(x[:, :1], x[:, :1] ** 3)[0, 0], 1.0)


@pytest.mark.machine
def test_committed_sweeps_reproduce():
    """Samples of the committed sweeps (reports/regenerate.py SWEEPS), recomputed here
    one by one: the same factors, statuses and numbers, within the reproducibility
    contract (the factors are exp of a normal draw, whose last digit is the CPU's)."""
    import importlib.util

    from relaxfinger.studies.sweep import DEFAULT_VARY, QUANTITIES, parse_vary, solve_sample

    spec = importlib.util.spec_from_file_location("regenerate", ROOT / "reports" / "regenerate.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for problem_file, name, options in module.SWEEPS:
        opts = dict(zip(options[::2], options[1::2], strict=False))
        vary = parse_vary(opts.get("--vary", DEFAULT_VARY))
        summary = json.loads((ROOT / "reports" / name / "summary.json").read_text())
        assert summary["samples"] == int(opts["--samples"]) and summary["seed"] == int(opts["--seed"])
        assert summary["vary"] == vary
        rows = read_csv(ROOT / "reports" / name / "samples.csv")
        problem = load_problem(ROOT / problem_file)
        assert len(rows) == summary["samples"] * problem.n
        for index in (0, summary["samples"] - 1):
            mine = solve_sample(problem, vary, int(opts["--seed"]), index)
            committed = rows[index * problem.n:(index + 1) * problem.n]
            for k, row in enumerate(committed):
                assert int(row["sample"]) == index and int(row["posture"]) == k
                assert reproduces([float(row[p]) for p in summary["parameters"]], mine["factors"]), (name, index)
                assert row["status"] == mine["status"][k] == "optimal"
                assert reproduces(float(row["cost"]), mine["cost"][k]), (name, k)
                for q in QUANTITIES:
                    for i, m in enumerate(MUSCLES):
                        assert reproduces(float(row[f"{q}.{m}"]), mine[q][k][i]), (name, k, q, m)


@pytest.mark.slow
def test_the_report_counts_the_samples_without_an_answer_per_posture(capsys, tmp_path):
    """Posture 0 holds a light load, posture 1 the near-capacity one: only posture 1 loses
    samples. summary.json, report.md and the one quiet line count them as samples.csv
    does, and say that the bands are conditional on feasibility."""
    theta = np.radians([30.0, 45.0, 30.0])
    direction = np.array([0.2, 0.5, 1.0])
    near = [float(v) for v in -0.97 * largest_load(PostureBlock.law(theta, np.zeros(3), DEFAULT), direction,
                                                   DEFAULT) * direction * 1e3]
    path = tmp_path / "two.toml"
    path.write_text('name = "two"\n[postures]\nunits = "deg"\nangles = [[30.0, 45.0, 30.0], [30.0, 45.0, 30.0]]\n'
                    '[load]\nkind = "moments"\nunits = "N*mm"\n'
                    f'moments = [[0.5, 0.35, 0.15], [{near[0]!r}, {near[1]!r}, {near[2]!r}]]\n', encoding="utf-8")
    code, _, err = run(capsys, "sweep", path, "--samples", "40", "--vary", "fmax=20%", "--workers", "0",
                       "--quiet", "--out", tmp_path / "s")
    assert code == 1
    rows = read_csv(tmp_path / "s" / "samples.csv")
    lost = [sum(r["status"] != "optimal" for r in rows if r["posture"] == str(k)) for k in (0, 1)]
    assert lost[0] == 0 and 3 <= lost[1] <= 37, lost
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    none = summary["without_optimal_answer"]
    assert none["per_posture"] == lost and none["samples"] == lost[1] == none["posture_solves"]
    assert "conditional on feasibility" in none["bands"]
    bands = {(r["posture"], r["quantity"], r["muscle"]): int(r["samples"])
             for r in read_csv(tmp_path / "s" / "bands.csv")}
    assert bands[("0", "force_N", "FDP")] == 40 and bands[("1", "force_N", "FDP")] == 40 - lost[1]
    sentence = (f"{lost[1]} of 40 samples have no optimal answer at some posture ({lost[1]} of 80 posture solves: "
                f"{lost[1]} infeasible); samples without one, by posture: 1 ({lost[1]})")
    md = (tmp_path / "s" / "report.md").read_text(encoding="utf-8")
    assert "## Samples without an answer" in md and sentence in md
    assert "**the bands are conditional on feasibility**" in md
    assert err == f"relaxfinger: {sentence}\n"


def test_posture_counts_are_listed_compactly():
    from relaxfinger.render.sweep_report import _posture_counts

    assert (_posture_counts(np.array([3, 3, 2, 2, 0, 0, 1, 0, 2, 3, 3]))
            == "0–1 (3 each), 2–3 (2 each), 6 (1), 8 (2), 9–10 (3 each)")
    assert _posture_counts(np.array([0, 0])) == ""


# --------------------------------------------------------------------------- figures

#: Four postures a few degrees apart: a motion, drawn as bands against the posture.
MOTION = """\
name = "motion"
[postures]
units = "deg"
angles = [[10.0, 20.0, 30.0], [14.0, 26.0, 34.0], [18.0, 32.0, 38.0], [22.0, 38.0, 42.0]]
[load]
kind = "moments"
units = "N*mm"
moments = [[10.0, 20.0, 30.0], [10.0, 22.0, 32.0], [10.0, 24.0, 34.0], [10.0, 26.0, 36.0]]
"""


def _swept(path, samples=10):
    from relaxfinger.studies import sweep


    problem = load_problem(path)
    vary = sweep.parse_vary(sweep.DEFAULT_VARY)
    table = sweep.tabulate(sweep.run_sweep(problem, vary, samples, 5), vary)
    bands = {q: sweep.percentile_bands(table, q) for q in sweep.QUANTITIES}
    return problem, table, bands, sweep.sensitivity(table), solve(problem)


def _check_no_offset_text(fig):
    fig.canvas.draw()
    for ax in fig.axes:
        assert ax.xaxis.get_offset_text().get_text() == "" and ax.yaxis.get_offset_text().get_text() == ""


@pytest.mark.parametrize("posture_file", ["three", "motion"])
def test_bands_figure_draws_the_percentiles_in_each_muscles_style(tmp_path, three, posture_file):
    """Postures that are not a motion get a glyph per posture, a motion shaded bands; in
    both the median is numpy's median of the optimal samples, in the muscle's colour and
    marker, and the nominal answer is drawn beside it."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from relaxfinger.render.style import MUSCLE_STYLE
    from relaxfinger.render.sweep_report import figures
    from relaxfinger.studies.sweep import QUANTITIES

    path = three
    if posture_file == "motion":
        path = tmp_path / "motion.toml"
        path.write_text(MOTION, encoding="utf-8")
    problem, table, bands, sens, nominal = _swept(path)
    fig = figures(problem, table, bands, sens, nominal)["bands"]
    panels = np.array(fig.axes).reshape(len(QUANTITIES), len(MUSCLES))
    for r, q in enumerate(QUANTITIES):
        for c, m in enumerate(MUSCLES):
            ax = panels[r, c]
            style = MUSCLE_STYLE[m]
            median = [ln for ln in ax.get_lines()
                      if ln.get_marker() == style["marker"] and ln.get_color() == style["color"]]
            assert len(median) == 1, (q, m)
            ok = table.optimal
            want = [np.percentile(table.values[q][ok[:, k], k, c], 50) for k in range(problem.n)]
            assert np.asarray(median[0].get_ydata()) == pytest.approx(want, rel=1e-12, abs=1e-300)
            nom = [ln for ln in ax.get_lines() if ln.get_color() == "k"]
            assert len(nom) == 1 and np.asarray(nom[0].get_ydata()) == pytest.approx(nominal.array(q)[:, c])
            if posture_file == "motion":
                assert median[0].get_linestyle() == Line2D([], [], linestyle=style["linestyle"]).get_linestyle()
                assert nom[0].get_linestyle() == "--" and len(ax.collections) == 2  # shaded 5–95 % and 25–75 %
            else:
                assert nom[0].get_linestyle() == "None" and nom[0].get_marker() == "o"  # a ring per posture
    _check_no_offset_text(fig)
    plt.close(fig)


def test_sensitivity_figure_writes_the_significant_correlations(three):
    import matplotlib.pyplot as plt

    from relaxfinger.render.sweep_report import figures, significance
    from relaxfinger.studies.sweep import output_names

    problem, table, bands, sens, nominal = _swept(three, samples=12)
    fig = figures(problem, table, bands, sens, nominal)["sensitivity"]
    ax = fig.axes[0]
    rho = sens["mean"]
    assert ax.images[0].get_array().shape == rho.shape == (len(table.parameters), len(output_names()))
    written = sorted((round(t.get_position()[1]), round(t.get_position()[0]), t.get_text()) for t in ax.texts)
    threshold = significance(sens["count"])
    want = sorted((p, k, f"{rho[p, k]:+.2f}") for p, k in zip(*np.nonzero(np.abs(np.nan_to_num(rho)) >= threshold),
                                                              strict=True))
    assert written == want and want  # 12 samples: some correlations are above 0.59
    assert [t.get_text() for t in ax.get_yticklabels()] == table.parameters
    _check_no_offset_text(fig)
    plt.close(fig)


@pytest.mark.slow
def test_sweep_folder_has_vector_figures_and_captions(capsys, tmp_path, three):
    import xml.etree.ElementTree as ET

    assert run(capsys, "sweep", three, "--samples", "4", "--workers", "0", "--quiet", "--out", tmp_path / "s")[0] == 0
    folder = tmp_path / "s"
    for key in ("bands", "sensitivity"):
        assert (folder / f"fig_{key}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert ET.parse(folder / f"fig_{key}.svg").getroot().tag.endswith("svg")
        assert (folder / f"fig_{key}.pdf").read_bytes()[:5] == b"%PDF-"
    md = (folder / "report.md").read_text(encoding="utf-8")
    for n, key in ((1, "bands"), (2, "sensitivity")):
        caption = md.split(f"![Figure {n}](fig_{key}.png)", 1)[1].lstrip("\n").splitlines()[0]
        assert caption.startswith(f"*Figure {n}. ") and caption.endswith(
            f"* Vector graphics: [SVG](fig_{key}.svg), [PDF](fig_{key}.pdf)."), caption
    assert "over 4 samples" in md and "a thin whisker 5–95 %" in md  # three postures that are not a motion
    page = (folder / "index.html").read_text(encoding="utf-8")
    assert page.count("<em>Figure ") == 2 and '<a href="fig_bands.svg">SVG</a>' in page
