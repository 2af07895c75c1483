"""The IPOPT method (CasADi, exact Hessian): equilibrium, agreement with the alternating
pipeline, multistart reproducibility, silence on stdout, and the missing-CasADi message.
Real IPOPT runs, no mocks."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("casadi")

from direct_nlp_cases import balance, check_raw_fields, closing_opening, cost_of, random_loads  # noqa: E402

from relaxfinger.formulation.block import PostureBlock  # noqa: E402
from relaxfinger.methods.alternating import solve_alternating  # noqa: E402
from relaxfinger.methods.base import AlternatingOptions, NlpOptions, Options, RawSolution  # noqa: E402
from relaxfinger.methods.ipopt import solve_ipopt  # noqa: E402
from relaxfinger.methods.workspace import Workspace  # noqa: E402
from relaxfinger.model.geometry import gravity_moments  # noqa: E402
from relaxfinger.model.params import DEFAULT  # noqa: E402

# Numbers that could depend on the CPU, BLAS or thread count: CI runs these again as another machine.
pytestmark = pytest.mark.machine


@pytest.fixture(scope="module", params=["gravity", "random"])
def case(request):
    if request.param == "gravity":
        theta = closing_opening(9)  # a full closing–opening cycle
        mext = gravity_moments(theta)
    else:
        theta, mext = random_loads(4, 13)
    return (theta, mext, solve_ipopt(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(), Workspace()),
            solve_alternating(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, AlternatingOptions(), Workspace()))


def test_balance_and_agreement_with_alternating(case):
    theta, mext, s, a = case
    assert isinstance(s, RawSolution)
    assert s.messages == [""] * len(theta)
    assert np.all(balance(s, theta, mext) <= 1e-9)
    ci, ca = cost_of(s), cost_of(a)
    np.testing.assert_allclose(ci, ca, rtol=1e-7)
    assert np.all(ca <= ci * (1 + 1e-9))


def test_raw_solution_fields(case):
    theta, _, s, _ = case
    check_raw_fields(s, len(theta))
    assert all(len(runs) == 1 and runs[0]["success"] for runs in s.multistart)
    np.testing.assert_array_equal(s.iterations, [runs[0]["iterations"] for runs in s.multistart])
    assert np.all(s.iterations > 0)


def test_multistart_is_reproducible_and_keeps_the_best_success():
    theta, mext = random_loads(2, 11)
    r1 = solve_ipopt(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(starts=3, seed=5), Workspace())
    r2 = solve_ipopt(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(starts=3, seed=5), Workspace())
    for name in ("force", "activation", "strain", "beta", "iterations"):
        np.testing.assert_array_equal(getattr(r1, name), getattr(r2, name))
    assert r1.messages == r2.messages == ["", ""]
    assert r1.multistart == r2.multistart
    assert [len(runs) for runs in r1.multistart] == [3, 3]
    for p, runs in enumerate(r1.multistart):
        assert all(run["start"] == "random" for run in runs)
        good = [run["cost"] for run in runs if run["success"]]
        assert good, "no successful start"
        assert cost_of(r1)[p] == pytest.approx(min(good), rel=1e-12)
        assert all(run["message"] == "" for run in runs if run["success"])
    assert np.all(balance(r1, theta, mext) <= 1e-9)
    # Posture p uses default_rng(seed + p), independently of the batch.
    alone = solve_ipopt(PostureBlock.law(theta[1:], mext[1:], DEFAULT), DEFAULT, NlpOptions(starts=3, seed=6),
                        Workspace())
    assert alone.multistart[0] == r1.multistart[1]
    # Another seed draws other starts.
    r3 = solve_ipopt(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(starts=3, seed=7), Workspace())
    assert r3.multistart != r1.multistart


def test_built_solver_is_kept_in_the_workspace_and_does_not_change_the_answer():
    """The IPOPT NLP is built once per parameter set and tolerance and kept in the caller's
    workspace (under a key starting with "ipopt"): a second solve in the same workspace
    builds nothing and gives the answer of a solve in a fresh one, bit for bit."""
    theta, mext = random_loads(2, 17)
    workspace = Workspace()
    first = solve_ipopt(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(), workspace)
    (built,) = workspace.items("ipopt")
    again = solve_ipopt(PostureBlock.law(theta[::-1], mext[::-1], DEFAULT), DEFAULT, NlpOptions(), workspace)
    assert workspace.items("ipopt") == [built] and len(workspace) == 1
    fresh = solve_ipopt(PostureBlock.law(theta[::-1], mext[::-1], DEFAULT), DEFAULT, NlpOptions(), Workspace())
    for name in ("force", "activation", "strain", "beta", "iterations"):
        np.testing.assert_array_equal(getattr(again, name), getattr(fresh, name))
    np.testing.assert_allclose(cost_of(again)[::-1], cost_of(first), rtol=1e-9)
    # Another tolerance is another solver, beside the first.
    solve_ipopt(PostureBlock.law(theta[:1], mext[:1], DEFAULT), DEFAULT, NlpOptions(tolerance=1e-8), workspace)
    assert len(workspace.items("ipopt")) == 2 and workspace.items("ipopt")[0] is built


def test_nothing_on_stdout_even_on_failure(capfd):
    theta = np.array([[0.3, 0.4, 0.5], [0.3, 0.4, 0.5], [0.2, 0.2, 0.2]])
    # An impossible load, a zero load, a feasible one.
    mext = np.array([[50.0, 50.0, 50.0], [0.0, 0.0, 0.0], [0.01, 0.02, 0.03]])
    capfd.readouterr()
    s = solve_ipopt(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, Options(progress=True).for_method("nlp"),
                    Workspace())
    out, _ = capfd.readouterr()
    assert out == ""
    assert s.messages[0].startswith("IPOPT:") and s.messages[1:] == ["", ""]
    assert s.multistart[1][0]["start"] == "zero load"
    np.testing.assert_array_equal(s.force[1], 0.0)
    assert balance(s, theta, mext)[2] <= 1e-9


def test_max_iterations_is_raised_to_200():
    theta = closing_opening(9)[2:4]
    mext = gravity_moments(theta)
    few = solve_ipopt(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, NlpOptions(max_iterations=2), Workspace())
    assert few.messages == ["", ""]
    assert np.all(balance(few, theta, mext) <= 1e-9)


def test_missing_casadi_says_how_to_install():
    code = ("import sys; sys.modules['casadi'] = None\n"
            "try:\n    import relaxfinger.methods.ipopt\n"
            "except ImportError as exc:\n    print(exc)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "pip install 'relaxfinger[ipopt]'" in out
