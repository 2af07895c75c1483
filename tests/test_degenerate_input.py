"""Degenerate numbers that pass validation, through the real solvers: loads below the
checks' resolution, passive laws that overflow, a strain range of 1e-12, moment arms of
zero, iteration limits beyond a C int; and a solver error at one posture, which costs that
posture only.

Every solve here must end with a proper status at every posture (optimal with a bound or
the reason there is none, infeasible with its diagnosis, or failed with a reason), never
an error of the run, and no RuntimeWarning may reach the user.
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings

import numpy as np
import pytest
from cli_cases import run

import relaxfinger
from relaxfinger.formulation.block import PostureBlock
from relaxfinger.formulation.feasibility import NEGLIGIBLE_LOAD_NM
from relaxfinger.methods import alternating
from relaxfinger.methods.base import MAX_ITERATIONS, AlternatingOptions, NlpOptions, Options
from relaxfinger.methods.workspace import Workspace
from relaxfinger.model.geometry import posture_arms
from relaxfinger.model.muscle import RATIO_LIMIT, max_force_ratio, passive_force_length
from relaxfinger.model.params import DEFAULT, MOMENT_ARMS
from relaxfinger.pipeline import in_pieces

METHODS = ("alternating", "lifted", "slsqp", "ipopt")
ANGLES = [[0.3, 0.5, 0.4], [0.6, 0.9, 0.7], [2.0735, 2.0735, 2.0735]]


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def moments_file(tmp_path, moments, units="N*mm", extra=""):
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in m) + "]" for m in moments)
    return write(tmp_path, "p.toml", f'name = "degenerate"\n[postures]\nangles = {ANGLES!r}\n'
                                     f'[load]\nkind = "moments"\nunits = "{units}"\nmoments = [{rows}]\n{extra}')


def solve_quietly(problem, method="alternating", options=None):
    """relaxfinger.solve with every warning an error: none may reach the user."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return relaxfinger.solve(problem, method, options)


def assert_proper(result):
    """Every posture has a proper status: optimal with a bound (or the reason there is
    none, and no claim of a closure), else a diagnosis with a message."""
    for p in result.postures:
        doc = p.to_json()
        json.dumps(doc, allow_nan=False)
        if doc["status"] == "optimal":
            cert = doc["certificate"]
            closed = doc["lower_bound"] is not None and (
                doc["lower_bound"] == doc["cost"] if doc["gap"] is None else doc["gap"] <= cert["tolerance"])
            if closed:
                assert cert["closed_by"] in ("dual", "refinement", "branch and bound"), doc
            else:
                assert cert["closed_by"] is None and cert["reason"], doc
        else:
            assert doc["diagnosis"]["kind"] == doc["status"] and doc["message"], doc


# --------------------------------------------------------------------------- loads below the resolution


@pytest.mark.parametrize("method", METHODS)
def test_a_tiny_load_at_one_posture_costs_nothing_else(capsys, tmp_path, method):
    path = moments_file(tmp_path, [[1, 2, 3], [0, 0, 1e-11], [0.5, 0.35, 0.15]])
    code, out, err = run(capsys, "solve", path, "--method", method, "--json", "-")
    assert code == 0, err
    doc = json.loads(out)
    assert [p["status"] for p in doc["postures"]] == ["optimal"] * 3
    tiny = doc["postures"][1]
    assert all(v == 0.0 for v in tiny["force_N"].values())
    assert tiny["cost"] == 0.0 and tiny["lower_bound"] == 0.0 and tiny["gap"] is None  # 0/0
    assert tiny["certificate"]["closed_by"] == "dual"
    assert "resolution of the equilibrium check" in tiny["message"]
    # the others are the answers they have without the tiny posture beside them
    assert doc["postures"][2]["cost"] == pytest.approx(2.7946e-06, rel=1e-4)
    assert doc["postures"][0]["gap"] <= 1e-6


@pytest.mark.parametrize("extra, key", [("[model]\ngravity = 1e-11\n", "model.gravity"),
                                        ("[model]\nsegment_mass = { P1 = 1e-12, P2 = 1e-12, P3 = 1e-12 }\n",
                                         "model.segment_mass")])
def test_a_nearly_weightless_finger_is_refused_with_its_range(capsys, tmp_path, extra, key):
    # (the loads it would give are answered: see the tests of negligible loads below)
    path = write(tmp_path, "p.toml", f'name = "light"\n[postures]\nangles = {ANGLES!r}\n{extra}')
    code, out, err = run(capsys, "solve", path, "--json", "-")
    assert (code, out) == (2, "")
    assert err.startswith("relaxfinger: error: ") and key in err and "within" in err, err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("size", [1e-19, 1e-16, 3e-13, NEGLIGIBLE_LOAD_NM])
def test_zero_forces_answer_a_load_the_checks_cannot_resolve(size):
    problem = relaxfinger.problem_from_arrays("tiny", ANGLES[:2], mext=[size, -size, size])
    result = solve_quietly(problem)
    for p in result.postures:
        assert p.status == "optimal" and not np.any(p.force_N) and p.lower_bound == 0.0
        assert p.residuals.equilibrium_Nm == pytest.approx(size, rel=1e-15)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("size", [3e-12, 1e-10, 1e-8])
def test_loads_just_above_the_resolution_get_proper_statuses(method, size):
    """Above 1e-12 N·m a load is solved; what the checks accept (1e-12 N·m of it) is
    then worth more than 1e-6 of the cost, which the certificate says at once."""
    load = np.array([0.5, 0.35, 0.15]) * size / 0.5
    problem = relaxfinger.problem_from_arrays("small", ANGLES, mext=load)
    t0 = time.perf_counter()
    result = solve_quietly(problem, method)
    assert time.perf_counter() - t0 < 30.0
    assert_proper(result)
    for p in result.postures:
        if method in ("alternating", "ipopt"):
            assert p.status == "optimal", p.message
        if p.status == "optimal":
            assert p.cost > 0 and p.lower_bound is not None
            assert p.gap == pytest.approx(2 * 1e-12 / size, rel=0.7)  # about twice the share of the floor
            assert "the checks accept an equilibrium residual of 1.0e-12 N·m" in p.certificate.reason


# --------------------------------------------------------------------------- one posture's solver error


def test_a_qp_solver_error_at_one_posture_leaves_the_stack_solved(monkeypatch):
    """Clarabel fails on the QP of a load of 1e-14 N·m (without the zero-load answer for
    it): the stack is solved again posture by posture, and only that posture fails."""
    monkeypatch.setattr(alternating, "negligible_load", lambda m: np.max(np.abs(m), axis=-1) == 0.0)
    mext = np.array([[1e-3, 2e-3, 3e-3], [0.0, 0.0, 1e-14], [0.5e-3, 0.35e-3, 0.15e-3]])
    raw = alternating.solve_alternating(PostureBlock.law(ANGLES, mext, DEFAULT), DEFAULT, AlternatingOptions(),
                                        Workspace())
    assert raw.kkt_point[[0, 2]].all() and np.all(np.isfinite(raw.force[[0, 2]]))
    assert "QP solver CLARABEL failed on the forces step: SolverError" in raw.messages[1]


def test_a_method_error_at_one_posture_costs_that_posture_only():
    """A load that is not a number makes HiGHS refuse the feasibility LP of the
    alternation's screen: the method raises, and is run again on each half."""
    base = relaxfinger.problem_from_arrays("three", ANGLES, mext=[5e-4, 3.5e-4, 1.5e-4])
    mext = base.mext.copy()
    mext[1, 0] = np.nan
    result = relaxfinger.solve(dataclasses.replace(base, mext=mext))
    assert [p.status for p in result.postures] == ["optimal", "failed", "optimal"]
    assert "alternating stopped with an error at this posture: ValueError" in result.postures[1].message
    assert result.postures[2].cost == pytest.approx(result.postures[0].cost, rel=0.5)


def test_pieces_isolate_the_postures_that_raise():
    calls = []

    def run_rows(a, b):
        calls.append((a, b))
        if a <= 5 < b:
            raise RuntimeError("no")
        return list(range(a, b))

    pieces = in_pieces(run_rows, 0, 16, lambda k, exc: ["failed", k, str(exc)])
    flat = [x for piece in pieces for x in piece]
    assert flat == [0, 1, 2, 3, 4, "failed", 5, "no", 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]
    assert len(calls) == 1 + 2 * 4  # each level halves the failing piece


# --------------------------------------------------------------------------- passive laws that overflow


def test_an_overflowing_passive_force_is_infinite_not_nan():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        eps = np.array([-0.5, 0.0, 0.1, 0.5])
        for b1, b2 in ((0.03, 1e4), (1e300, 100.0), (1e300, 1e300), (0.03, 1e300)):
            for k, v in enumerate(passive_force_length(eps, b1, b2, derivatives=2)):
                assert not np.any(np.isnan(v)), (b1, b2, k)
                assert v[-1] == np.inf
        # the slope at a compressed strain, where exp underflows, is 0 even when b1 b2 overflows
        assert passive_force_length(-0.5, 1e300, 1e300, derivatives=1)[1] == 0.0
        # as before for the defaults, to the bit
        fp, d1, d2 = passive_force_length(eps, 0.03, 7.0, derivatives=2)
        assert np.array_equal(d1, 0.03 * 7.0 * np.exp(7.0 * eps))
        assert np.array_equal(d2, 0.03 * 7.0 * 7.0 * np.exp(7.0 * eps))


@pytest.mark.parametrize("change", [{"passive_b2": 1000.0}, {"passive_b2": 1e4}, {"passive_b1": 1e300}])
def test_a_stiff_passive_law_has_a_capacity_the_model_represents(change):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cap = max_force_ratio(DEFAULT.replace(**change))
    assert np.all(np.isfinite(cap)) and np.all(cap <= RATIO_LIMIT) and np.all(cap >= 1.0)


def test_a_stiff_passive_law_is_solved_and_certified():
    """passive_b2 = 1000: capacities of 1e100 Fmax, and every bound as tight as usual."""
    base = relaxfinger.problem_from_arrays("stiff", ANGLES)  # the segments' weights
    result = solve_quietly(dataclasses.replace(base, params=DEFAULT.replace(passive_b2=1000.0)))
    for p in result.postures:
        assert p.status == "optimal" and p.certificate.closed_by == "dual"
        assert p.lower_bound is not None and p.gap <= 1e-8


STIFF = [{"passive_b2": 1000.0}, {"passive_b2": 1e4}, {"passive_b1": 1e300}, {"passive_b2": 1e300},
         {"strain_max": 1e-12}, {"passive_b2": 1e-300}, {"passive_b1": 1e-300}]
#: (the alternation polishes for minutes with passive_b2 = 1e4: its exact inversion on a
#: 101-point strain grid does not resolve a passive force that rises by e^10 per 0.001)
SLOW = {("alternating", 1e4)}


@pytest.mark.parametrize("method, change",
                         [(m, c) for m in METHODS for c in STIFF if (m, c.get("passive_b2")) not in SLOW],
                         ids=lambda x: x if isinstance(x, str) else "-".join(f"{k}={v:g}" for k, v in x.items()))
def test_absurd_hill_constants_give_proper_statuses(method, change):
    base = relaxfinger.problem_from_arrays("stiff", ANGLES)  # the segments' weights
    problem = dataclasses.replace(base, params=DEFAULT.replace(**change))
    result = solve_quietly(problem, method)
    assert_proper(result)


# --------------------------------------------------------------------------- moment arms of zero


@pytest.mark.parametrize("method", METHODS)
def test_moment_arms_of_zero_cannot_balance_a_load(method):
    # (a table of zeros for every joint is refused at load; zeros at one joint are not)
    arms = posture_arms(np.asarray(ANGLES), DEFAULT).copy()
    arms[:, [MOMENT_ARMS.index("FDP/DIP"), MOMENT_ARMS.index("TE/DIP")]] = 0.0
    problem = relaxfinger.problem_from_arrays("no_dip_arms", ANGLES, mext=[[5e-4, 3.5e-4, 1.5e-4]] * 3, arms=arms)
    result = solve_quietly(problem, method)
    assert_proper(result)
    assert [p.status for p in result.postures] == ["infeasible"] * 3
    assert all("cannot balance" in p.message for p in result.postures)


# --------------------------------------------------------------------------- iteration limits


@pytest.mark.parametrize("method", METHODS)
def test_an_iteration_limit_beyond_the_maximum_is_refused_before_any_work(capsys, tmp_path, method):
    path = moments_file(tmp_path, [[0.5, 0.35, 0.15]] * 3)
    t0 = time.perf_counter()
    code, out, err = run(capsys, "solve", path, "--method", method, "--max-iterations", "2147483648")
    assert code == 2 and out == ""
    assert err.strip().splitlines() == [f"relaxfinger: error: --max-iterations: expected an integer 1\u2026"
                                        f"{MAX_ITERATIONS}, got 2147483648"]
    assert time.perf_counter() - t0 < 2.0


def test_an_iteration_limit_in_the_file_beyond_the_maximum_is_refused(capsys, tmp_path):
    path = moments_file(tmp_path, [[0.5, 0.35, 0.15]] * 3, extra="[solver]\nmax_iterations = 2147483648\n")
    code, out, err = run(capsys, "solve", path)
    assert code == 2 and out == ""
    assert "solver.max_iterations: expected an integer 1…1000000, got the number 2147483648" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("make", [lambda: NlpOptions(max_iterations=2**31),
                                  lambda: AlternatingOptions(max_iterations=0)])
def test_the_api_refuses_an_iteration_limit_out_of_range(make):
    with pytest.raises(relaxfinger.UsageError, match="max_iterations: expected an integer 1\u20261000000"):
        make()


@pytest.mark.parametrize("method", ["slsqp", "ipopt"])
def test_the_largest_iteration_limit_is_accepted(method):
    problem = relaxfinger.problem_from_arrays("limits", ANGLES[:1], mext=[5e-4, 3.5e-4, 1.5e-4])
    result = relaxfinger.solve(problem, method, Options(nlp=NlpOptions(max_iterations=MAX_ITERATIONS)))
    assert result.postures[0].status == "optimal"
