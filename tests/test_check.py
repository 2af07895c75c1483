"""The independent checks of relaxfinger.certificate.check at the scale of the load: the equilibrium
residual is judged relative to max |M_ext| (with an absolute floor near zero load), so
that Table 2's load of 5e-4 N·m is checked as tightly as a load of 1 N·m."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from relaxfinger.certificate.check import residuals
from relaxfinger.io.problem import load_problem, problem_from_arrays
from relaxfinger.model.muscle import active_force_length, passive_force_length
from relaxfinger.model.params import DEFAULT
from relaxfinger.model.point import MusclePoint
from relaxfinger.pipeline import solve

# Numbers that could depend on the CPU, BLAS or thread count: CI runs these again as another machine.
pytestmark = pytest.mark.machine

ROOT = Path(__file__).resolve().parents[1]


def _scaled_point(posture, delta):
    """The answer with every force scaled by (1 + δ) and a recomputed from the Hill
    relation at the same strain: the muscle moments, linear in F at fixed β, then miss
    −M_ext by exactly δ M_ext, while the Hill relation and the bounds still hold."""
    F = np.asarray(posture.force_N, dtype=float) * (1 + delta)
    eps = np.asarray(posture.strain, dtype=float)
    a = (F / DEFAULT.fmax - passive_force_length(eps)) / active_force_length(eps, DEFAULT.ia)
    a = np.where(F > 0, a, 0.0)
    beta = np.nan_to_num(np.array(posture.beta, dtype=float))
    return F[None], a[None], eps[None], beta[None]


def _cases():
    table2 = load_problem(ROOT / "problems" / "table2.toml")
    near = load_problem(ROOT / "problems" / "bench" / "near_capacity.toml")
    big = problem_from_arrays("one_near_capacity", near.theta[[15]], near.mext[[15]])
    return {"table2": table2, "near_capacity_15": big}


@pytest.fixture(scope="module")
def answers():
    return {name: (problem, solve(problem, certify=False).postures[0]) for name, problem in _cases().items()}


@pytest.mark.parametrize("name", ["table2", "near_capacity_15"])
@pytest.mark.parametrize("delta, passes", [(1e-7, False), (-1e-7, False), (1e-10, True), (0.0, True)])
def test_equilibrium_check_is_relative_to_the_load(answers, name, delta, passes):
    """Table 2 (max |M_ext| = 5e-4 N·m) and a load of 2.8 N·m (near_capacity.toml, posture 15): a point off by 1e-7
    relative fails, one off by 1e-10 passes. An absolute 1e-9 N·m passed Table 2's
    point off by 1e-7 (5e-11 N·m), looser than the 1e-6 gap the certificate proves."""
    problem, posture = answers[name]
    assert posture.status == "optimal"
    F, a, eps, beta = _scaled_point(posture, delta)
    res = residuals(problem.theta, problem.mext, MusclePoint(F, a, eps, beta), DEFAULT)
    load = np.abs(problem.mext[0]).max()
    assert res.equilibrium_Nm[0] == pytest.approx(abs(delta) * load, rel=1e-3, abs=1e-15 * load)
    assert res.hill_N[0] <= 1e-12 and res.bounds[0] == 0.0
    assert bool(res.passed()[0]) == passes


def test_equilibrium_tolerance_has_an_absolute_floor_at_zero_load():
    """No load: the forces are zero and the residual too; a residual of 1e-13 N·m still
    passes (the floor, 1e-12 N·m), one of 1e-11 N·m does not."""
    from relaxfinger.certificate.check import EQUILIBRIUM_TOL_NM, equilibrium_tolerance

    assert equilibrium_tolerance(np.zeros((1, 3)))[0] == EQUILIBRIUM_TOL_NM == 1e-12
    assert equilibrium_tolerance(np.array([[5e-4, -1e-4, 0.0]]))[0] == 1e-12
    assert equilibrium_tolerance(np.array([[0.0, 3.0, -1.0]]))[0] == pytest.approx(3e-9)
