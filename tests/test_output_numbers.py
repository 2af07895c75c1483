"""What the outputs say with their numbers: every JSON document a command writes is strict
JSON (a number that is not finite is null), a load of any finite size beyond the muscles
is an infeasible posture with a finite shortfall, and a posture without an answer shows
no forces in any output, the same way in each (docs/contract.md)."""

from __future__ import annotations

import csv
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from cli_cases import run

from relaxfinger.formulation.block import PostureBlock
from relaxfinger.formulation.feasibility import diagnose, diagnose_all, feasibility_gaps, joint_ranges_all
from relaxfinger.io.problem import load_problem, problem_from_arrays
from relaxfinger.model.params import BETA_MUSCLES, DEFAULT, MUSCLES
from relaxfinger.pipeline import solve
from relaxfinger.results import ANSWER, CSV_QUANTITIES, finite_json, json_text, posture_differences

T2 = "[2.0735, 2.0735, 2.0735]"
T2_LOAD = "[0.0005, 0.00035, 0.00015]"
#: Postures 0 and 3 hold Table 2's load (N·m); posture 1 asks 5 N·m at every joint, beyond
#: what the muscles make (about 1.2 N·m at the DIP); posture 2 asks 1e20 N·m at the DIP.
BEYOND = f"""\
name = "beyond"
[postures]
angles = [{T2}, [0.5236, 0.7854, 0.3491], [0.5236, 0.7854, 0.3491], {T2}]
[load]
kind = "moments"
units = "N*m"
moments = [{T2_LOAD}, [5.0, 5.0, 5.0], [1e20, 0.00035, 0.00015], {T2_LOAD}]
"""
#: The postures of BEYOND that have an answer, alone.
ANSWERED = f"""\
name = "answered"
[postures]
angles = [{T2}, {T2}]
[load]
kind = "moments"
units = "N*m"
moments = [{T2_LOAD}, {T2_LOAD}]
"""
NO_ANSWER = (1, 2)


def strict(text: str):
    """``text`` parsed as strict JSON: NaN, Infinity and -Infinity are refused."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def beyond(tmp_path_factory):
    """BEYOND solved from the command line, with every output of ``solve``."""
    folder = tmp_path_factory.mktemp("beyond")
    path = folder / "beyond.toml"
    path.write_text(BEYOND, encoding="utf-8")
    (folder / "answered.toml").write_text(ANSWERED, encoding="utf-8")
    return folder, path


@pytest.fixture(scope="module")
def solved(beyond):
    """``solve --json --csv --trace`` of BEYOND: (exit status, stdout, folder)."""
    from relaxfinger.cli import main

    folder, path = beyond
    code = main(["solve", str(path), "--json", str(folder / "r.json"), "--csv", str(folder / "r.csv"),
                 "--trace", str(folder / "trace.json")])
    return code, folder


@pytest.fixture(scope="module")
def reported(beyond):
    """``report`` of BEYOND, with a synthetic sEMG recording over every posture."""
    from relaxfinger.cli import main
    from relaxfinger.studies.emg import synthetic_recording

    folder, path = beyond
    answered = solve(load_problem(folder / "answered.toml"))
    rec, mvc = folder / "emg.csv", folder / "mvc.csv"
    synthetic_recording(answered, [0, 1], rec, mvc, seed=1)
    text = rec.read_text(encoding="utf-8").replace(",1,", ",3,")  # the second hold is posture 3
    rec.write_text(text, encoding="utf-8")
    out = folder / "report"
    code = main(["report", str(path), "--out", str(out), "--emg", str(rec), "--mvc", str(mvc), "--quiet"])
    return code, out


# --------------------------------------------------------------------------- strict JSON


def test_json_text_writes_every_number_that_is_not_finite_as_null():
    doc = {"a": float("nan"), "b": [np.inf, -np.inf, 1.5], "c": np.float64(np.nan), "d": np.array([1.0, np.nan]),
           "e": (np.int64(3), np.bool_(True), np.float32(0.5)), "f": {"g": np.array([[np.inf]])}, "h": "nan"}
    assert strict(json_text(doc)) == {"a": None, "b": [None, None, 1.5], "c": None, "d": [1.0, None],
                                      "e": [3, True, 0.5], "f": {"g": [[None]]}, "h": "nan"}
    assert finite_json(2.5) == 2.5 and json_text([0.1, 1e300]) == json.dumps([0.1, 1e300], indent=2)


def test_a_load_of_any_finite_size_beyond_the_muscles_has_a_finite_shortfall():
    """The gap LP sees the load at size 1: 1e20 N·m (HiGHS's infinity) and 1e300 N·m get
    the shortfall the load's size says, in the stacked LP and in one posture's alike."""
    theta = np.tile([0.5236, 0.7854, 0.3491], (4, 1))
    mext = np.array([[1e20, 0.0, 0.0], [0.0, -1e300, 0.0], [5.0, 5.0, 5.0], [1e15, 1e15, 1e15]])
    block = PostureBlock.law(theta, mext, DEFAULT)
    gap, slack = feasibility_gaps(block, DEFAULT)
    reach = np.abs(joint_ranges_all(block, DEFAULT)).max(axis=(1, 2))
    size = np.abs(mext).sum(axis=1)
    assert np.all(np.isfinite(gap)) and np.all(np.isfinite(slack))
    for k in (0, 1, 3):  # the muscles' few N·m are below the rounding of these loads
        assert gap[k] == pytest.approx(size[k], rel=1e-9)
    assert size[2] - 3 * reach[2] <= gap[2] <= size[2]
    for k, d in enumerate(diagnose_all(block, DEFAULT)):
        alone = diagnose(block.rows(k), DEFAULT)
        assert d is not None and d["kind"] == "infeasible" and "cannot balance" in d["message"]
        assert d["shortfall_Nm"] == pytest.approx(gap[k], rel=1e-9)
        assert alone["shortfall_Nm"] == pytest.approx(gap[k], rel=1e-6)
        assert all(math.isfinite(j["shortfall_Nm"]) for j in d["joints"])


def test_a_sum_past_the_largest_float_is_said_and_null():
    theta = np.array([[0.5236, 0.7854, 0.3491]])
    (d,) = diagnose_all(PostureBlock.law(theta, np.array([[1.7e308, 1.7e308, 0.0]]), DEFAULT), DEFAULT)
    assert d["shortfall_Nm"] is None and "beyond the largest floating-point number" in d["message"]
    assert [j["shortfall_Nm"] for j in d["joints"]][:2] == [pytest.approx(1.7e308)] * 2
    assert strict(json_text(d))["shortfall_Nm"] is None


@pytest.mark.parametrize("method", ["alternating", "lifted", "slsqp", "ipopt"])
def test_every_method_answers_a_load_up_to_the_largest_float_as_infeasible(method):
    """However large a finite load, each method's answer is a valid infeasible posture,
    the other postures' answers optimal; a total shortfall past the largest float is null."""
    theta = np.array([[0.5236, 0.7854, 0.3491]] * 2 + [[2.0735, 2.0735, 2.0735]])
    mext = np.array([[1e300, -1e300, 1e300], [1.7e308, -1.7e308, 1.7e308], [5e-4, 3.5e-4, 1.5e-4]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the methods' own overflow on the way
        result = solve(problem_from_arrays("huge", theta, mext), method)
    doc = strict(json_text(result.to_json()))
    assert [p["status"] for p in doc["postures"]] == ["infeasible", "infeasible", "optimal"]
    assert doc["postures"][0]["diagnosis"]["shortfall_Nm"] == pytest.approx(3e300, rel=1e-9)
    assert doc["postures"][1]["diagnosis"]["shortfall_Nm"] is None


def test_solve_with_a_huge_moment_exits_1_with_strict_json_and_the_other_answers_unchanged(solved, beyond):
    code, folder = solved
    assert code == 1
    doc = strict((folder / "r.json").read_text(encoding="utf-8"))
    trace = strict((folder / "trace.json").read_text(encoding="utf-8"))
    assert [p["status"] for p in doc["postures"]] == ["optimal", "infeasible", "infeasible", "optimal"]
    assert len(trace["postures"]) == 4
    huge = doc["postures"][2]["diagnosis"]
    assert huge["shortfall_Nm"] == pytest.approx(1e20, rel=1e-9)
    assert "DIP needs -1e+20 N·m" in huge["message"]
    alone = solve(load_problem(folder / "answered.toml")).to_json()["postures"]
    for k, other in ((0, 0), (3, 1)):
        assert posture_differences(alone[other], doc["postures"][k]) == []


@pytest.mark.slow
def test_report_with_a_huge_moment_exits_1_and_every_json_is_strict(reported):
    code, out = reported
    assert code == 1
    names = sorted(p.name for p in out.glob("*.json"))
    assert names == ["emg_comparison.json", "manifest.json", "results.json"]
    docs = {name: strict((out / name).read_text(encoding="utf-8")) for name in names}
    assert docs["results.json"]["postures"][2]["diagnosis"]["shortfall_Nm"] == pytest.approx(1e20, rel=1e-9)
    emg = docs["emg_comparison.json"]
    assert emg["postures"] == [0, 3] and all(math.isfinite(v) for v in emg["rmse"].values())
    manifest = (out / "report.md").read_text(encoding="utf-8").split("```json\n")[1].split("```")[0]
    assert strict(manifest) == docs["manifest.json"]


@pytest.mark.slow
def test_compare_and_sweep_write_strict_json(beyond, tmp_path, capsys):
    folder, path = beyond
    code, _, err = run(capsys, "compare", path, "--methods", "lifted", "--out", tmp_path / "cmp", "--quiet")
    assert code == 0, err
    summary = strict((tmp_path / "cmp" / "summary.json").read_text(encoding="utf-8"))
    assert summary["references"]["beyond"]["cost"][1] is None  # no certified optimum where infeasible
    strict((tmp_path / "cmp" / "manifest.json").read_text(encoding="utf-8"))
    code, _, err = run(capsys, "sweep", path, "--samples", "3", "--workers", "0", "--out", tmp_path / "sw",
                       "--quiet")
    assert code == 1, err
    for name in ("summary.json", "manifest.json"):
        strict((tmp_path / "sw" / name).read_text(encoding="utf-8"))


# --------------------------------------------------------------------------- no answer, no numbers


def test_a_posture_without_an_answer_has_null_numbers_and_its_last_iterate(solved):
    _, folder = solved
    doc = strict((folder / "r.json").read_text(encoding="utf-8"))
    for k in NO_ANSWER:
        p = doc["postures"][k]
        for key in CSV_QUANTITIES:
            assert p[key] == {m: None for m in MUSCLES}, (k, key)  # the keys stay
        assert p["beta"] == {m: None for m in BETA_MUSCLES} and p["cost"] is None
        assert p["lower_bound"] is None and p["gap"] is None and p["beta_interval"] is None
        last = p["diagnosis"]["last_iterate"]
        assert set(last) == set(ANSWER) and sum(last["force_N"].values()) > 0  # what the method returned
    for k in (0, 3):
        assert all(isinstance(v, float) for v in doc["postures"][k]["force_N"].values())
        assert "last_iterate" not in json.dumps(doc["postures"][k])


@pytest.mark.slow
def test_every_output_shows_no_numbers_for_a_posture_without_an_answer(solved, reported):
    _, folder = solved
    code, out = reported
    doc = strict((out / "results.json").read_text(encoding="utf-8"))
    for tidy in (folder / "r.csv", out / "results.csv"):
        rows = read_csv(tidy)
        for r in rows:
            k, q = int(r["posture"]), r["quantity"]
            if q == "status":
                assert r["value"] == doc["postures"][k]["status"]
            elif k in NO_ANSWER and (q in (*CSV_QUANTITIES, "beta", "cost")):
                assert r["value"] == "", (tidy.name, r)
            elif k not in NO_ANSWER and q == "force_N":
                assert float(r["value"]) == doc["postures"][k]["force_N"][r["muscle"]]
    for stem, names in (("forces_N", MUSCLES), ("activations", MUSCLES), ("strains", MUSCLES),
                        ("length_changes_m", MUSCLES), ("neural_activations", MUSCLES), ("beta", BETA_MUSCLES)):
        rows = read_csv(out / f"{stem}.csv")
        for k in NO_ANSWER:
            assert rows[k]["status"] == "infeasible" and [rows[k][m] for m in names] == [""] * len(names)
    for kind in ("force", "activation"):
        lines = (out / f"beyond_StaticOptimization_{kind}.sto").read_text(encoding="utf-8").splitlines()
        body = lines[lines.index("endheader") + 2:]
        for k in NO_ANSWER:
            assert body[k].split("\t")[1:] == ["NaN"] * len(MUSCLES)


def test_the_api_and_the_table_show_no_numbers_for_a_posture_without_an_answer(beyond, capsys):
    folder, path = beyond
    result = solve(load_problem(path))
    forces = result.array("force_N")
    assert np.all(np.isnan(forces[list(NO_ANSWER)])) and np.all(np.isfinite(forces[[0, 3]]))
    for k in NO_ANSWER:
        p = result.postures[k]
        assert all(np.all(np.isnan(getattr(p, name))) for name in ANSWER)
        assert np.all(np.isfinite(list(p.diagnosis.last_iterate["force_N"].values())))
    code, out, _ = run(capsys, "solve", path)
    assert code == 1
    rows = [line.split() for line in out.splitlines() if line.split()[:2] in (["1", "infeasible"], ["2", "infeasible"])]
    assert len(rows) == 2 and all(set(r[2:]) == {"-"} for r in rows)
    code, out, _ = run(capsys, "explain", path, "--posture", "1")
    assert code in (0, 1) and "forces of the closest point found (N; not an answer)" in out and "nan" not in out


def test_a_failed_posture_is_treated_as_an_infeasible_one_in_every_output(beyond):
    """A posture whose point fails the checks (``failed``) has no numbers either: its
    columns hold NaN from the moment they are made, so the document, the tidy and wide
    CSVs and the .sto rows agree, and the rejected point is its ``last_iterate``."""
    import dataclasses

    from relaxfinger.io.exports import WIDE, storage_text, wide_csv
    from relaxfinger.results import Diagnosis, Postures

    folder, _ = beyond
    result = solve(load_problem(folder / "answered.toml"))
    (cols,) = result.chunks
    point = cols.force_N[1].copy()
    failed = dataclasses.replace(cols, status=np.array([0, 2], np.int8), message=["", "fails"],
                                 diagnosis={1: Diagnosis("failed", "fails", checks_failed=["equilibrium"])})
    assert np.array_equal(cols.force_N[1], point)  # the caller's arrays stay as they were
    out = dataclasses.replace(result, postures=Postures([failed]))
    doc = strict(json_text(out.to_json()))
    streamed = strict("[\n" + ",\n".join(failed.json_records()) + "\n]")
    assert streamed == doc["postures"]
    p = doc["postures"][1]
    assert all(p[key] == {m: None for m in MUSCLES} for key in CSV_QUANTITIES) and p["cost"] is None
    assert p["diagnosis"]["last_iterate"]["force_N"] == dict(zip(MUSCLES, point.tolist(), strict=True))
    assert doc["postures"][0] == result.to_json()["postures"][0]
    tidy = [line.split(",") for line in out.to_csv().splitlines()[1:] if line.startswith("1,")]
    assert {v for _, _, q, v in tidy if q not in ("status",) and not q.startswith("residual_")} == {""}
    for _, field, names in WIDE:
        assert wide_csv(out, field, names).splitlines()[2] == "1,failed" + "," * len(names)
    sto = storage_text("x", MUSCLES, out.array("force_N")).splitlines()
    assert sto[-1] == "1.0\t" + "\t".join(["NaN"] * len(MUSCLES))
