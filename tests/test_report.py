"""`relaxfinger report`: the folder it writes, checked file by file against the result
and against OpenSim's Storage format rules; bad input leaves nothing behind."""

from __future__ import annotations

import base64
import csv
import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

from relaxfinger.cli import main
from relaxfinger.model.params import BETA_MUSCLES, MUSCLES
from relaxfinger.results import posture_differences

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = str(ROOT / "problems" / "table2.toml")
CLOSING = str(ROOT / "problems" / "closing_opening.toml")


def read_sto(path: Path):
    """Parse an OpenSim Storage file by its rules: header lines up to ``endheader``
    (name first, then key=value), a tab-separated column line, tab-separated rows."""
    lines = path.read_text(encoding="utf-8").splitlines()
    end = lines.index("endheader")
    header = dict(line.split("=", 1) for line in lines[1:end])
    columns = lines[end + 1].split("\t")
    rows = [line.split("\t") for line in lines[end + 2:]]
    return lines[0], header, columns, rows


@pytest.fixture(scope="module")
def table2_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep") / "table2"
    assert main(["report", TABLE2, "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def closing_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep") / "closing"
    assert main(["report", CLOSING, "--out", str(out), "--quiet"]) == 0
    return out


def test_report_folder_has_every_file(table2_report):
    names = {p.name for p in table2_report.iterdir()}
    figures = [f"fig_{key}.{fmt}" for key in ("muscles", "beta", "certificate") for fmt in ("png", "svg", "pdf")]
    for name in ("index.html", "report.md", "results.json", "results.csv", "manifest.json", *figures,
                 "table2_StaticOptimization_force.sto", "table2_StaticOptimization_activation.sto",
                 "forces_N.csv", "activations.csv", "strains.csv", "length_changes_m.csv",
                 "neural_activations.csv", "beta.csv"):
        assert name in names, name
    page = (table2_report / "index.html").read_text(encoding="utf-8")
    assert "<h1>relaxfinger report</h1>" in page and page.count("<h1>") == 1
    # Nothing of the temporary folder is left beside it.
    assert not [p for p in table2_report.parent.iterdir() if p.name.startswith(".relaxfinger-report-")]


@pytest.mark.parametrize("which, n", [("table2_report", 1),
                                      pytest.param("closing_report", 300, marks=pytest.mark.slow)])
def test_sto_files_follow_the_storage_format(which, n, request):
    folder = request.getfixturevalue(which)
    doc = json.loads((folder / "results.json").read_text())
    name = doc["problem"]
    for kind, key in (("force", "force_N"), ("activation", "activation")):
        first, header, columns, rows = read_sto(folder / f"{name}_StaticOptimization_{kind}.sto")
        assert first == f"{name}_StaticOptimization_{kind}"
        assert header["version"] == "1" and header["inDegrees"] == "no"
        assert int(header["nRows"]) == n == len(rows)
        assert int(header["nColumns"]) == len(columns) == 7
        assert columns == ["time", *MUSCLES]
        for k, row in enumerate(rows):
            assert len(row) == 7
            assert float(row[0]) == k
            np.testing.assert_allclose([float(v) for v in row[1:]],
                                       [doc["postures"][k][key][m] for m in MUSCLES], rtol=1e-15)


@pytest.mark.slow
def test_csv_exports_match_the_json(closing_report):
    doc = json.loads((closing_report / "results.json").read_text())
    with open(closing_report / "forces_N.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 300
    for p, row in zip(doc["postures"], rows, strict=False):
        assert int(row["posture"]) == p["index"] and row["status"] == p["status"]
        for m in MUSCLES:
            assert float(row[m]) == p["force_N"][m]
    with open(closing_report / "beta.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for p, row in zip(doc["postures"], rows, strict=False):
        for m in BETA_MUSCLES:
            assert (row[m] == "") == (p["beta"][m] is None)
    tidy = (closing_report / "results.csv").read_text().splitlines()
    assert tidy[0] == "posture,muscle,quantity,value"


def test_html_is_self_contained_and_its_images_decode(table2_report):
    text = (table2_report / "index.html").read_text(encoding="utf-8")
    srcs = re.findall(r'<img[^>]*src="([^"]+)"', text)
    assert len(srcs) == 3
    for src in srcs:
        assert src.startswith("data:image/png;base64,")
        png = base64.b64decode(src.split(",", 1)[1])
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
    # No address outside the folder (the SVG's DTD and namespace are in the files beside it, not in the page).
    assert "http://" not in text and "https://" not in text
    # Each figure's caption links its vector graphics, files beside the page.
    links = re.findall(r'<a href="([^"]+)">', text)
    assert links == [f"fig_{key}.{fmt}" for key in ("muscles", "beta", "certificate") for fmt in ("svg", "pdf")]
    assert all((table2_report / link).is_file() for link in links)
    # The Table 2 section sits beside the paper's printed values.
    assert "Beside the paper" in text and "0.6557" in text


def test_manifest_reproduces_the_run(table2_report):
    man = json.loads((table2_report / "manifest.json").read_text())
    assert man["input_sha256"] == hashlib.sha256(Path(TABLE2).read_bytes()).hexdigest()
    assert man["method"] == "alternating"
    for pkg in ("python", "numpy", "scipy", "cvxpy", "clarabel", "matplotlib"):
        assert pkg in man["versions"]
    assert man["machine"]["cpu_count"] >= 1
    assert "tolerance" in man["options"] and "seed" in man["options"]


def test_report_numbers_are_the_solve_numbers(table2_report, capsys):
    assert main(["solve", TABLE2, "--json", "-", "--quiet"]) == 0
    solved = json.loads(capsys.readouterr().out)
    reported = json.loads((table2_report / "results.json").read_text())
    for a, b in zip(solved["postures"], reported["postures"], strict=True):
        for m in MUSCLES:
            assert a["force_N"][m] == pytest.approx(b["force_N"][m], rel=1e-12, abs=1e-15)
        assert a["cost"] == pytest.approx(b["cost"], rel=1e-12)


def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["report", TABLE2, "--out", str(out), "--method", "newton"]) == 2
    assert "newton" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[postures]\nangles = [[0, 0]]\n", encoding="utf-8")
    assert main(["report", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "Traceback" not in err
    assert not out.exists()
    afile = tmp_path / "a_file"
    afile.write_text("x", encoding="utf-8")
    assert main(["report", TABLE2, "--out", str(afile)]) == 2
    assert afile.read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "bad.toml"]


@pytest.mark.slow
@pytest.mark.machine
def test_committed_reports_regenerate_to_the_same_numbers(tmp_path):
    """reports/regenerate.py into a temporary folder: every number of each results.json
    (forces, activations, strains, β and their intervals, cost, lower bound, gap) matches
    the committed one within the reproducibility contract."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("regenerate", ROOT / "reports" / "regenerate.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.regenerate(tmp_path, sweeps=False) == 0
    documents = [(name, "results.json") for _, name in module.REPORTS]
    if module.myohand_installed():
        documents += [(module.MYOHAND_REPORT[1], doc) for doc in ("results.json", "results_beside.json")]
    for name, doc in documents:
        new = json.loads((tmp_path / name / doc).read_text())
        old = json.loads((ROOT / "reports" / name / doc).read_text())
        assert len(new["postures"]) == len(old["postures"])
        for a, b in zip(new["postures"], old["postures"], strict=True):
            assert not posture_differences(b, a), (name, doc, a["index"], posture_differences(b, a)[:3])
        # The committed folder has the same files.
        assert sorted(p.name for p in (tmp_path / name).iterdir()) == sorted(
            p.name for p in (ROOT / "reports" / name).iterdir())


@pytest.mark.slow
def test_report_of_an_infeasible_problem_is_written_with_exit_1(tmp_path, capsys):
    """Table 2 read in N·m cannot be balanced: the report is still written, says so,
    and the exit status is 1."""
    text = Path(TABLE2).read_text(encoding="utf-8").replace('units = "N*mm"', 'units = "N*m"')
    problem = tmp_path / "t2_nm.toml"
    problem.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    assert main(["report", str(problem), "--out", str(out), "--quiet"]) == 1
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "infeasible" in md and "1 infeasible" in md
    assert "RuntimeWarning" not in capsys.readouterr().err


def test_numbers_are_written_as_each_output_needs():
    """A report's tables: 4 significant digits, a dash where there is no number; the
    comparison's CSV: 10 digits, empty; the sweep's CSVs: every digit, empty."""
    from relaxfinger.render.common import fmt

    assert fmt(2 / 3) == "0.6667" and fmt(2 / 3, 3) == "0.667"
    assert fmt(float("nan")) == fmt(None) == fmt(float("inf")) == "\u2013"
    assert fmt(2 / 3, 10, missing="") == "0.6666666667" and fmt(float("nan"), 10, missing="") == ""
    assert fmt(2 / 3, None, missing="") == "0.6666666666666666" and float(fmt(0.1 + 0.2, None)) == 0.1 + 0.2
    assert fmt(np.float64("nan"), None, missing="") == "" and fmt(7, 4) == "7"


# --------------------------------------------------------------------------- the sources of this problem's values


def _problem_with(tmp_path, model: str, extra: str = ""):
    from relaxfinger.io.problem import load_problem

    path = tmp_path / "p.toml"
    path.write_text(f'name = "p"\n[postures]\nangles = [[0.1, 0.2, 0.3], [0.2, 0.3, 0.4]]\n[model]\n{model}\n{extra}',
                    encoding="utf-8")
    return load_problem(path)


def test_the_sources_of_the_defaults_are_the_published_ones(tmp_path):
    from relaxfinger.io.problem import load_problem
    from relaxfinger.model.params import SOURCES
    from relaxfinger.render.report import source_of

    p = load_problem(TABLE2)
    assert {k: source_of(p, k) for k in SOURCES} == dict(SOURCES)


def test_the_sources_name_the_problems_own_values_and_its_table(tmp_path):
    from relaxfinger.model.params import SOURCES
    from relaxfinger.render.report import source_of

    p = _problem_with(tmp_path, 'fmax = { LU = 12.0, RI = 100.0 }\ngravity = 9.81\npassive_b2 = 7.0\n'
                                'segment_mass = { P3 = 0.005 }\n[model.moment_arms]\n"RI/MCP" = 0.005')
    assert source_of(p, "fmax") == f"the problem's own values ([model]) for LU, RI; the others: {SOURCES['fmax']}"
    assert source_of(p, "gravity") == "the problem's own value ([model])"
    assert source_of(p, "passive") == SOURCES["passive"]  # b2 = 7 is the published value
    assert source_of(p, "segment_mass") == f"the problem's own value ([model]) for P3; the others: " \
                                           f"{SOURCES['segment_mass']}"
    assert source_of(p, "moment_arms") == f"the problem's own value ([model]) for RI/MCP; the others: " \
                                          f"{SOURCES['moment_arms']}"
    # a table of moment arms: the table, not An et al.
    from relaxfinger.model.params import MOMENT_ARMS

    rows = "\n".join(",".join(["0.005"] * 13) for _ in range(2))
    (tmp_path / "arms.csv").write_text(",".join(MOMENT_ARMS) + "\n" + rows + "\n", encoding="utf-8")
    t = _problem_with(tmp_path, '[model.moment_arms]\ntable = "arms.csv"')
    assert source_of(t, "moment_arms") == f"the table {tmp_path / 'arms.csv'}"
    assert source_of(t, "fmax") == SOURCES["fmax"]
