"""The alternating method on many postures: its stacked QPs stay bounded in size (chunks
on a ladder of stack sizes), and its answer for a set of postures depends on those
postures alone, not on what the process solved before."""

import os
import subprocess
import sys

import numpy as np
import pytest

from relaxfinger.certificate.check import paper_cost
from relaxfinger.formulation.block import PostureBlock
from relaxfinger.io.problem import load_problem
from relaxfinger.methods.alternating import MAX_STACK, STACK_SIZES, chunks, solve_alternating, stack_size
from relaxfinger.methods.base import AlternatingOptions, Options
from relaxfinger.methods.lifted import solve_lifted
from relaxfinger.methods.workspace import Workspace


def random_problem(tmp_path, n, seed, force="[0.0, 5.0]"):
    """N unrelated postures (explicit angles) under a fingertip load, as a user writes them."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform([0, 0, 0], np.radians([90, 110, 90]), (n, 3))
    rows = ",\n".join("[" + ", ".join(repr(float(v)) for v in t) + "]" for t in theta)
    path = tmp_path / f"rand{n}_{seed}.toml"
    path.write_text(f'name = "rand{n}"\n[postures]\nunits = "rad"\nangles = [\n{rows}\n]\n'
                    f'[load]\nkind = "fingertip"\nforce = {force}\n')
    return load_problem(path)


def answer(raw):
    return {k: np.asarray(getattr(raw, k)) for k in ("force", "activation", "strain", "beta")}


def test_stack_ladder_and_chunks():
    # Every count up to the largest stack has the smallest power of two that holds it.
    assert STACK_SIZES == (1, 2, 4, 8, 16, 32, 64, 128, 256)
    assert [stack_size(k) for k in (1, 2, 3, 5, 17, 129, 256)] == [1, 2, 4, 8, 32, 256, 256]
    # 1000 rows: four consecutive chunks of 250, covering every row once.
    parts = chunks(np.arange(1000))
    assert [p.size for p in parts] == [250] * 4
    assert np.array_equal(np.concatenate(parts), np.arange(1000))
    assert [p.size for p in chunks(np.arange(257))] == [129, 128]
    assert chunks(np.arange(0)) == []


_FRESH = """
import json, sys, numpy as np
from relaxfinger.formulation.block import PostureBlock
from relaxfinger.io.problem import load_problem
from relaxfinger.methods.alternating import solve_alternating
from relaxfinger.methods.base import AlternatingOptions
from relaxfinger.methods.workspace import Workspace
p = load_problem(sys.argv[1])
raw = solve_alternating(PostureBlock.of(p), p.params, AlternatingOptions(), Workspace())
np.savez(sys.argv[2], **{k: getattr(raw, k) for k in ("force", "activation", "strain", "beta")})
"""


def test_an_answer_does_not_depend_on_earlier_solves(tmp_path):
    """B solved after A in the same workspace (whose stacks A built and used) gives the
    same bits as B in a new workspace, and as B in a new process."""
    a = random_problem(tmp_path, 70, seed=1)
    b = random_problem(tmp_path, 37, seed=2)
    workspace = Workspace()
    solve_alternating(PostureBlock.of(a), a.params, AlternatingOptions(), workspace)
    after_a = answer(solve_alternating(PostureBlock.of(b), b.params, AlternatingOptions(), workspace))
    alone = answer(solve_alternating(PostureBlock.of(b), b.params, AlternatingOptions(), Workspace()))
    out = tmp_path / "fresh.npz"
    subprocess.run([sys.executable, "-c", _FRESH, str(tmp_path / "rand37_2.toml"), str(out)], check=True,
                   env={**os.environ, "PYTHONHASHSEED": "0"})
    fresh = np.load(out)
    for key in after_a:
        assert np.array_equal(after_a[key], alone[key]), key
        assert np.array_equal(after_a[key], fresh[key]), key


@pytest.mark.slow
def test_five_thousand_unrelated_postures_in_bounded_stacks(tmp_path):
    """5000 unrelated postures: every QP stack built has at most MAX_STACK postures, every
    posture is certified, and each cost equals that of a second method (the lifted LP
    relaxation and polish, which shares no code with the alternation but the polish)
    and, for a sample, that of the posture solved on its own."""
    problem = random_problem(tmp_path, 5000, seed=3)
    workspace = Workspace()
    raw = solve_alternating(PostureBlock.of(problem), problem.params, AlternatingOptions(), workspace)
    sizes = {stack.n for stack in workspace.items("alternating")}
    assert sizes <= set(STACK_SIZES) and max(sizes) == MAX_STACK
    assert raw.kkt_point is not None and raw.kkt_point.all()
    params = problem.params
    cost = paper_cost(raw.force, raw.activation, raw.strain, params)
    second = solve_lifted(PostureBlock.law(problem.theta, problem.mext, params), params, Options(), Workspace())
    assert second.kkt_point is not None and second.kkt_point.all()
    other = paper_cost(second.force, second.activation, second.strain, params)
    np.testing.assert_allclose(cost, other, rtol=1e-9)
    for p in np.random.default_rng(0).choice(5000, 12, replace=False):
        one = solve_alternating(PostureBlock.law(problem.theta[p:p + 1], problem.mext[p:p + 1], params), params,
                                AlternatingOptions(), workspace)
        alone = paper_cost(one.force, one.activation, one.strain, params)[0]
        assert cost[p] == pytest.approx(alone, rel=1e-12)


@pytest.mark.parametrize("qp_solver", ["CLARABEL", "OSQP"])
def test_a_trajectory_chunk_does_not_depend_on_the_chunk_before(tmp_path, qp_solver):
    """Frames 24–47 of a closing–opening under a fingertip force, solved right after
    frames 0–23 (the same stacks, their solvers' state from the last solve of the chunk
    before), give the same bits as in a new workspace: each call starts its QP solvers
    afresh."""
    path = tmp_path / "traj.toml"
    path.write_text('name = "traj"\n[postures]\ntrajectory = { kind = "closing_opening", n = 96, '
                    'max_flexion_deg = [70, 100, 80] }\n[load]\nkind = "fingertip"\nforce = [0.0, 5.0]\n')
    p = load_problem(path)
    options = AlternatingOptions(qp_solver=qp_solver)
    workspace = Workspace()
    solve_alternating(PostureBlock.law(p.theta[:24], p.mext[:24], p.params), p.params, options, workspace)
    after = answer(solve_alternating(PostureBlock.law(p.theta[24:48], p.mext[24:48], p.params), p.params, options,
                                     workspace))
    alone = answer(solve_alternating(PostureBlock.law(p.theta[24:48], p.mext[24:48], p.params), p.params, options,
                                     Workspace()))
    for key in after:
        assert np.array_equal(after[key], alone[key]), key
