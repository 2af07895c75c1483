"""What the exports and figures say where a posture has no answer, the motion's time on
their axis, and output folders and files checked before any work."""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import tempfile
from pathlib import Path

import numpy as np
import pytest
from cli_cases import run

from relaxfinger.io.problem import load_problem
from relaxfinger.model.params import BETA_MUSCLES, MUSCLES
from relaxfinger.pipeline import solve
from relaxfinger.render.report import figures

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = ROOT / "problems" / "table2.toml"
CLOSING = ROOT / "problems" / "closing_opening.toml"

#: Postures 0 and 2 hold Table 2's load; posture 1 asks 5 N·m at every joint, beyond what
#: the muscles can make at any joint (about 1.2 N·m at the DIP): infeasible.
MIDDLE_INFEASIBLE = """\
name = "middle_infeasible"
[postures]
units = "deg"
angles = [[30.0, 45.0, 20.0], [30.0, 45.0, 20.0], [30.0, 45.0, 25.0]]
[load]
kind = "moments"
units = "N*m"
moments = [[0.0005, 0.00035, 0.00015], [5.0, 5.0, 5.0], [0.0005, 0.00035, 0.00015]]
"""


def read_sto(path: Path):
    lines = path.read_text(encoding="utf-8").splitlines()
    end = lines.index("endheader")
    return lines[end + 1].split("\t"), [[float(v) for v in ln.split("\t")] for ln in lines[end + 2:]]


def read_csv(path: Path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def infeasible_report(tmp_path_factory):
    folder = tmp_path_factory.mktemp("infeasible")
    problem = folder / "p.toml"
    problem.write_text(MIDDLE_INFEASIBLE, encoding="utf-8")
    out = folder / "out"
    from relaxfinger.cli import main
    assert main(["report", str(problem), "--out", str(out), "--quiet"]) == 1
    return problem, out


# --------------------------------------------------------------------------- no answer, no numbers


def test_sto_rows_of_an_infeasible_posture_are_nan_and_the_others_the_json(infeasible_report):
    _, out = infeasible_report
    doc = json.loads((out / "results.json").read_text())
    assert [p["status"] for p in doc["postures"]] == ["optimal", "infeasible", "optimal"]
    for kind, key in (("force", "force_N"), ("activation", "activation")):
        columns, rows = read_sto(out / f"middle_infeasible_StaticOptimization_{kind}.sto")
        assert columns == ["time", *MUSCLES] and [r[0] for r in rows] == [0.0, 1.0, 2.0]
        assert all(math.isnan(v) for v in rows[1][1:])
        for k in (0, 2):
            assert rows[k][1:] == [doc["postures"][k][key][m] for m in MUSCLES]


def test_wide_csvs_have_no_numbers_for_an_infeasible_posture(infeasible_report):
    _, out = infeasible_report
    doc = json.loads((out / "results.json").read_text())
    for stem, key, names in (("forces_N", "force_N", MUSCLES), ("activations", "activation", MUSCLES),
                             ("strains", "strain", MUSCLES), ("neural_activations", "neural_activation", MUSCLES),
                             ("length_changes_m", "length_change_m", MUSCLES), ("beta", "beta", BETA_MUSCLES)):
        rows = read_csv(out / f"{stem}.csv")
        assert [r["status"] for r in rows] == ["optimal", "infeasible", "optimal"]
        assert [rows[1][m] for m in names] == [""] * len(names), stem
        for k in (0, 2):
            for m in names:
                want = doc["postures"][k][key][m]
                assert (rows[k][m] == "") if want is None else (float(rows[k][m]) == want), (stem, k, m)
    # The result document keeps its form: the posture's status and message, no bound.
    bad = doc["postures"][1]
    assert bad["status"] == "infeasible" and bad["lower_bound"] is None and bad["gap"] is None
    assert "cannot balance" in bad["message"]


def test_figures_leave_a_gap_and_mark_the_posture_without_an_answer(infeasible_report):
    problem_path, _ = infeasible_report
    problem = load_problem(problem_path)
    result = solve(problem)
    figs = figures(problem, result)
    try:
        for key in ("muscles", "beta", "certificate"):
            for ax in figs[key].axes:
                marks = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
                assert len(marks) == 1, (key, ax.get_ylabel())
                assert list(marks[0].get_xdata()) == [1]
                assert ax.get_xlabel() == "posture"
                for ln in ax.get_lines():
                    if ln in marks or len(ln.get_xdata()) != 3:
                        continue
                    assert list(ln.get_xdata()) == [0, 1, 2]  # 0-based, as the JSON and CSVs
                    if "joint angle" not in ax.get_ylabel():  # the inputs are defined everywhere
                        assert np.isnan(ln.get_ydata()[1]), (key, ax.get_ylabel(), ln.get_label())
        labels = [t.get_text() for t in figs["muscles"].axes[0].get_legend().get_texts()]
        assert "no answer (infeasible or failed)" in labels
        force_ax = figs["muscles"].axes[0]
        edc = next(ln for ln in force_ax.get_lines() if ln.get_label() == "EDC")
        assert edc.get_ydata()[0] == result.postures[0].force_N[MUSCLES.index("EDC")]
    finally:
        import matplotlib.pyplot as plt
        for fig in figs.values():
            plt.close(fig)


def test_one_infeasible_posture_says_no_answer_on_its_figures(tmp_path):
    text = TABLE2.read_text(encoding="utf-8").replace('units = "N*mm"', 'units = "N*m"')
    (tmp_path / "t2.toml").write_text(text, encoding="utf-8")
    problem = load_problem(tmp_path / "t2.toml")
    figs = figures(problem, solve(problem))
    try:
        for key in ("muscles", "beta"):
            texts = [t.get_text() for ax in figs[key].axes for t in ax.texts]
            assert "no answer: infeasible" in texts, key
    finally:
        import matplotlib.pyplot as plt
        for fig in figs.values():
            plt.close(fig)


# --------------------------------------------------------------------------- the motion's time


def write_motion(folder: Path, times) -> Path:
    n = len(times)
    s = np.sin(np.pi * np.arange(n) / (n - 1)) ** 2
    rows = "".join(f"{t!r}\t{70 * v:.6f}\t{100 * v:.6f}\t{80 * v:.6f}\n" for t, v in zip(times, s, strict=True))
    (folder / "motion.mot").write_text(
        f"finger\nversion=1\nnRows={n}\nnColumns=4\ninDegrees=yes\nendheader\n"
        "time\tdip\tpip\tmcp\n" + rows, encoding="utf-8")
    path = folder / "p.toml"
    path.write_text('name = "motion"\n[postures]\nmot = { file = "motion.mot", columns = ["dip", "pip", "mcp"] }\n'
                    '[load]\nkind = "gravity"\n', encoding="utf-8")
    return path


@pytest.mark.slow
def test_a_motions_time_is_the_sto_time_and_the_figures_axis(tmp_path, capsys):
    times = [0.0, 0.05, 0.2, 0.45, 1.0, 1.01]  # not evenly spaced
    path = write_motion(tmp_path, times)
    problem = load_problem(path)
    assert list(problem.times) == times
    code, _, _ = run(capsys, "report", path, "--out", tmp_path / "out", "--quiet")
    assert code == 0
    for kind in ("force", "activation"):
        _, rows = read_sto(tmp_path / "out" / f"motion_StaticOptimization_{kind}.sto")
        assert [r[0] for r in rows] == times
    figs = figures(problem, solve(problem))
    try:
        for key in ("muscles", "beta", "certificate"):
            for ax in figs[key].axes:
                assert ax.get_xlabel() == "time (s)"
                curves = [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]  # not the 1e-6 target line
                assert curves and all(list(ln.get_xdata()) == times for ln in curves), key
    finally:
        import matplotlib.pyplot as plt
        for fig in figs.values():
            plt.close(fig)


def test_a_motion_without_a_time_column_is_numbered_from_0(tmp_path):
    path = write_motion(tmp_path, [0.0, 0.1, 0.3])
    text = (tmp_path / "motion.mot").read_text().replace("time\tdip", "frame\tdip")
    (tmp_path / "motion.mot").write_text(text, encoding="utf-8")
    problem = load_problem(path)
    assert problem.times is None
    from relaxfinger.render.report import posture_axis
    x, label = posture_axis(problem)
    assert list(x) == [0, 1, 2] and label == "posture"


def test_a_motion_time_that_is_not_a_number_is_bad_input(tmp_path, capsys):
    path = write_motion(tmp_path, [0.0, 0.1, 0.3])
    text = (tmp_path / "motion.mot").read_text().replace("\n0.1\t", "\nsoon\t")
    (tmp_path / "motion.mot").write_text(text, encoding="utf-8")
    code, _, err = run(capsys, "validate", path)
    assert code == 2 and "postures.mot" in err and "not a number" in err and len(err.splitlines()) == 1


# --------------------------------------------------------------------------- outputs checked first


def _unwritable_folder() -> Path | None:
    """A folder that even root cannot create anything in (sysfs refuses new files), or
    None where there is none to be had."""
    for base in (Path("/sys"), Path("/proc")):
        try:
            Path(tempfile.mkdtemp(dir=base)).rmdir()
        except OSError:
            return base
    return None


def _commands(out: Path, tmp_path: Path):
    """The four commands that write a folder or page, each given a long run to do: a
    150-sample sweep, the full comparison, explain's page (20-start SLSQP), a
    300-posture report."""
    return {
        "sweep": ["sweep", CLOSING, "--samples", "150", "--workers", "0", "--out", out],
        "compare": ["compare", CLOSING, TABLE2, "--out", out],
        "explain": ["explain", CLOSING, "--posture", "150", "--html", out.with_suffix(".html")],
        "report": ["report", CLOSING, "--out", out],
    }


def _refused_at_once(capsys, monkeypatch, argv, out: Path, why: str) -> str:
    """Run ``argv``: exit 2 before any method runs (each method is reached through
    ``Method.solve_function``, which here fails the run if called), with one error line
    naming the user's path ``out`` (not the hidden staging folder) and saying ``why``;
    returns stdout."""
    from relaxfinger.methods import Method

    def no_method(self):
        raise AssertionError(f"the {self.name} method ran before the output was refused")

    monkeypatch.setattr(Method, "solve_function", no_method)
    code, stdout, err = run(capsys, *argv)
    assert code == 2, (code, err)
    assert len(err.splitlines()) == 1 and err.startswith("relaxfinger: error: ")
    assert str(out) in err and why in err and ".relaxfinger-" not in err
    return stdout


@pytest.mark.parametrize("command", ["sweep", "compare", "explain", "report"])
def test_an_output_below_a_regular_file_is_refused_before_any_work(tmp_path, capsys, monkeypatch, command):
    (tmp_path / "afile").write_text("x", encoding="utf-8")
    out = tmp_path / "afile" / "out"
    stdout = _refused_at_once(capsys, monkeypatch, _commands(out, tmp_path)[command], out, "is not a directory")
    assert stdout == ""


@pytest.mark.parametrize("command", ["sweep", "compare", "explain", "report"])
def test_an_unwritable_output_is_refused_before_any_work(tmp_path, capsys, monkeypatch, command):
    base = _unwritable_folder()
    if base is None:
        pytest.skip("no folder here refuses to be written")
    out = base / "relaxfinger-out"
    _refused_at_once(capsys, monkeypatch, _commands(out, tmp_path)[command], out, "cannot write")


@pytest.mark.parametrize("command", ["sweep", "compare", "report"])
def test_an_output_folder_that_is_a_file_is_refused(tmp_path, capsys, command):
    out = tmp_path / "taken"
    out.write_text("keep me", encoding="utf-8")
    code, _, err = run(capsys, *_commands(out, tmp_path)[command])
    assert code == 2 and f"--out {out}: exists and is not a directory" in err
    assert out.read_text(encoding="utf-8") == "keep me"


@pytest.mark.parametrize("argv, option", [
    (["solve", TABLE2, "--json"], "--json"), (["solve", TABLE2, "--csv"], "--csv"),
    (["solve", TABLE2, "--trace"], "--trace"), (["validate", TABLE2, "--json"], "--json"),
])
def test_result_files_below_a_regular_file_are_refused_before_solving(tmp_path, capsys, argv, option):
    (tmp_path / "afile").write_text("x", encoding="utf-8")
    dest = tmp_path / "afile" / "r.json"
    code, stdout, err = run(capsys, *argv, dest)
    assert code == 2 and stdout == "" and len(err.splitlines()) == 1
    assert f"{option} {dest}: " in err and "is not a directory" in err


def test_explain_page_into_a_missing_folder_is_refused(tmp_path, capsys):
    page = tmp_path / "nowhere" / "page.html"
    code, stdout, err = run(capsys, "explain", TABLE2, "--html", page)
    assert code == 2 and stdout == "" and f"--html {page}: the folder {page.parent} does not exist" in err


def test_solve_table_shows_no_numbers_for_a_posture_without_an_answer(infeasible_report, capsys, tmp_path):
    problem_path, out = infeasible_report
    code, text, _ = run(capsys, "solve", problem_path, "--json", tmp_path / "r.json")
    assert code == 1
    doc = json.loads((tmp_path / "r.json").read_text())
    rows = {int(line.split()[0]): line.split()[1:] for line in text.splitlines() if line[:7].strip().isdigit()}
    assert rows[1] == ["infeasible"] + ["-"] * 11  # cost, six forces, four β
    assert rows[0][0] == "optimal" and float(rows[0][1]) == pytest.approx(doc["postures"][0]["cost"], rel=1e-4)
    # The residuals summarised are those of the answers, not the closest point of posture 1.
    eq = max(doc["postures"][k]["residuals"]["equilibrium_Nm"] for k in (0, 2))
    assert f"largest residuals of the answers: equilibrium {eq:.2e} N·m" in text
    md = (out / "report.md").read_text(encoding="utf-8")
    report = json.loads((out / "results.json").read_text())
    eq = max(report["postures"][k]["residuals"]["equilibrium_Nm"] for k in (0, 2))
    assert f"| largest equilibrium residual of an answer (N·m) | {eq:.3g} |" in md



def test_writing_the_folder_names_it_not_the_hidden_one_beside_it():
    """Called from Python (no command-line check first), a folder that cannot be written
    is named in the error, not the hidden staging folder beside it."""
    from relaxfinger.render.report import staged_folder

    base = _unwritable_folder()
    if base is None:
        pytest.skip("no folder here refuses to be written")
    out = base / "relaxfinger-out"
    with pytest.raises(OSError) as info:
        with staged_folder(out):
            pass
    assert info.value.filename == str(out) and ".relaxfinger-" not in str(info.value)


def test_typed_records_write_the_documents_records(tmp_path):
    """A posture's status, diagnosis and certificate are typed (relaxfinger.results);
    their JSON is the document's, and the infeasible posture's diagnosis is what the
    feasibility LP of that posture alone says."""
    from relaxfinger.formulation.block import PostureBlock
    from relaxfinger.formulation.feasibility import diagnose
    from relaxfinger.results import Certificate, Diagnosis, Status

    path = tmp_path / "middle.toml"
    path.write_text(MIDDLE_INFEASIBLE, encoding="utf-8")
    problem = load_problem(path)
    result = solve(problem)
    doc = json.loads(json.dumps(result.to_json()))
    statuses = [p.status for p in result.postures]
    assert statuses == [Status.OPTIMAL, Status.INFEASIBLE, Status.OPTIMAL]
    assert [p["status"] for p in doc["postures"]] == ["optimal", "infeasible", "optimal"]
    assert doc["summary"]["optimal"] == 2 and doc["summary"]["infeasible"] == 1
    middle = result.postures[1]
    assert isinstance(middle.diagnosis, Diagnosis) and middle.diagnosis.kind == "infeasible"
    alone = diagnose(PostureBlock.of(problem).rows(1), problem.params)
    assert middle.diagnosis.to_json() == doc["postures"][1]["diagnosis"]
    assert middle.diagnosis.joints == alone["joints"] and middle.diagnosis.message == alone["message"]
    assert middle.diagnosis.shortfall_Nm == pytest.approx(alone["shortfall_Nm"], rel=1e-9)
    assert Diagnosis.from_json(doc["postures"][1]["diagnosis"]) == middle.diagnosis
    first = result.postures[0]
    assert isinstance(first.certificate, Certificate) and middle.certificate is None
    assert first.certificate.to_json() == doc["postures"][0]["certificate"]
    assert first.certificate.tolerance == 1e-6 and not first.certificate.improved
    assert first.kkt_point is doc["postures"][0]["certified_kkt"] is True
    assert first.gap is not None and 0 <= first.gap <= 1e-6  # the lower bound, not the KKT flag
    assert result.certificate_time_s is not None and doc["certificate_time_s"] == result.certificate_time_s
    assert result.multistart is None and "multistart" not in doc


def test_package_versions_are_the_environments():
    from importlib import metadata

    from relaxfinger.results import environment, package_versions

    versions = package_versions()
    assert versions["numpy"] == np.__version__ and versions["cvxpy"] == metadata.version("cvxpy")
    env = environment()
    assert {k: env[k] for k in versions} == versions and set(env) == {"python", "machine", "numerics", *versions}


@pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"), reason="x86-64's numpy dispatch")
def test_numerics_record_what_the_last_digits_depend_on():
    """A process started as a second machine (numpy's X86_V3/V4 kernels off, OpenBLAS's
    Nehalem kernel, one thread) says so in ``environment()["numerics"]``."""
    import subprocess
    import sys

    variables = {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4", "OPENBLAS_CORETYPE": "Nehalem",
                 "OPENBLAS_NUM_THREADS": "1"}
    code = "import json; from relaxfinger.results import environment; print(json.dumps(environment()['numerics']))"
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, **variables}, capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parents[1]).stdout
    n = json.loads(out)
    assert {k: n["variables"].get(k) for k in variables} == variables
    assert not {"X86_V3", "X86_V4"} & set(n["cpu_found"]) and "X86_V2" in n["cpu_baseline"]
    openblas = [b for b in n["blas"] if b["library"] == "openblas"]
    assert openblas and all(b["threads"] == 1 and b["architecture"] == "Nehalem" for b in openblas)
    assert n["cpu_count"] >= 1


def test_posture_differences_follow_the_contract():
    """A posture of the committed Table 2 report against itself changed by hand: inside
    the tolerances nothing is listed; past them, exactly what moved."""
    import copy

    from relaxfinger.results import INTERVAL_ATOL, REPRODUCE_ATOL, REPRODUCE_RTOL, posture_differences

    committed = json.loads((Path(__file__).resolve().parents[1] / "reports" / "table2" / "results.json")
                           .read_text(encoding="utf-8"))["postures"][0]
    assert posture_differences(committed, committed) == []
    near = copy.deepcopy(committed)
    near["force_N"]["EDC"] *= 1 + 0.5 * REPRODUCE_RTOL
    near["cost"] += 0.5 * REPRODUCE_ATOL
    near["gap"] += 0.5 * REPRODUCE_ATOL
    near["beta_interval"]["UI"][1] += 0.5 * INTERVAL_ATOL
    near["beta"]["UI"] = committed["beta_interval"]["UI"][0]  # another β of the interval
    assert posture_differences(committed, near) == []
    far = copy.deepcopy(committed)
    far["force_N"]["EDC"] += 2 * (REPRODUCE_ATOL + REPRODUCE_RTOL * committed["force_N"]["EDC"])
    far["gap"] += 2 * REPRODUCE_ATOL
    far["beta"]["UI"] = committed["beta_interval"]["UI"][1] + 2 * INTERVAL_ATOL
    found = posture_differences(committed, far)
    assert [d.split()[0] for d in found] == ["gap", "force_N.EDC", "beta.UI"], found
    assert posture_differences(committed, {**committed, "status": "failed"}) == ["status optimal vs failed"]
