"""The polish and the lifted method on many postures: each posture is polished on its own,
so blocks and chunks change no bit of the polish and no cost of the lifted method; the
polish's activations are the exact Hill inversion's at its forces."""

import numpy as np

import relaxfinger.formulation.polish as polish_module
from relaxfinger.formulation import feasibility
from relaxfinger.formulation.block import PostureBlock
from relaxfinger.formulation.polish import polish
from relaxfinger.formulation.relaxation import relax
from relaxfinger.methods import lifted
from relaxfinger.methods.base import Options
from relaxfinger.methods.workspace import Workspace
from relaxfinger.model.geometry import fingertip_moments
from relaxfinger.model.muscle import invert_force
from relaxfinger.model.params import DEFAULT

FIELDS = ("x", "beta", "lam", "eps", "kkt", "violation", "balance", "phi", "activation")


def unrelated(n, seed):
    theta = np.random.default_rng(seed).uniform([0, 0, 0], np.radians([90, 110, 90]), (n, 3))
    return theta, fingertip_moments(theta, [0.0, 5.0])


def test_polish_in_blocks_is_the_polish_of_each_posture(monkeypatch):
    theta, mext = unrelated(200, seed=11)
    block = PostureBlock.law(theta, mext, DEFAULT)
    rl = relax(block, DEFAULT, K=9)  # a coarse start: the polish has work to do
    start = (rl.x, rl.beta, np.zeros_like(rl.x))
    whole = polish(block, DEFAULT, *start)
    assert whole.kkt.all() and whole.newton_iterations > 3
    monkeypatch.setattr(polish_module, "POLISH_BLOCK", 37)
    blocked = polish(block, DEFAULT, *start)
    for f in FIELDS:
        assert np.array_equal(getattr(whole, f), getattr(blocked, f), equal_nan=True), f
    # The activations are the exact inversion's at the polished forces.
    exact = invert_force(whole.x, DEFAULT)
    assert whole.activation is not None
    assert np.array_equal(whole.activation, exact.activation)
    assert np.array_equal(whole.eps, exact.strain)
    # A posture polished alone: the same bits.
    k = 123
    one = polish(block.rows(slice(k, k + 1)), DEFAULT, *(v[k:k + 1] for v in start))
    for f in FIELDS:
        assert np.array_equal(getattr(one, f)[0], getattr(whole, f)[k], equal_nan=True), f


def test_lifted_method_in_chunks_gives_the_same_costs(monkeypatch):
    theta, mext = unrelated(300, seed=12)
    one = lifted.solve_lifted(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, Options(), Workspace())
    monkeypatch.setattr(feasibility, "LP_CHUNK", 64)
    chunked = lifted.solve_lifted(PostureBlock.law(theta, mext, DEFAULT), DEFAULT, Options(), Workspace())
    assert one.kkt_point is not None and chunked.kkt_point is not None
    assert one.kkt_point.all() and chunked.kkt_point.all()
    cost = [invert_force(r.force / DEFAULT.fmax, DEFAULT).phi.sum(axis=1) for r in (one, chunked)]
    np.testing.assert_allclose(cost[0], cost[1], rtol=1e-12)
    # The method's activations are the exact inversion's at its forces (F/Fmax to rounding).
    np.testing.assert_allclose(chunked.activation, invert_force(chunked.force / DEFAULT.fmax, DEFAULT).activation,
                               rtol=1e-12, atol=1e-15)
