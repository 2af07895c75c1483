"""The feasibility LPs for many postures at once: the stacked LP and the closed-form
joint ranges give what the one-posture LPs give, and diagnose_all what diagnose gives."""

import numpy as np
import pytest

from relaxfinger.formulation.block import PostureBlock
from relaxfinger.formulation.feasibility import (
    diagnose,
    diagnose_all,
    feasibility_gap,
    feasibility_gaps,
    joint_ranges,
    joint_ranges_all,
)
from relaxfinger.model.geometry import fingertip_moments
from relaxfinger.model.params import DEFAULT


def closing_opening(n, force):
    """A closing–opening of n frames under a fingertip force (N, distal-phalanx frame)."""
    k = np.arange(n)
    theta = np.radians([70.0, 100.0, 80.0]) * np.sin(np.pi * k / (n - 1))[:, None] ** 2
    return theta, fingertip_moments(theta, force)


def test_joint_ranges_in_closed_form_equal_the_lps():
    theta = np.random.default_rng(5).uniform([0, 0, 0], np.radians([90, 110, 90]), (25, 3))
    block = PostureBlock.law(theta, np.zeros_like(theta), DEFAULT)
    closed = joint_ranges_all(block, DEFAULT)
    lp = np.array([joint_ranges(block.rows(k), DEFAULT) for k in range(len(theta))])
    np.testing.assert_allclose(closed, lp, rtol=1e-12, atol=1e-14)
    # Extending (negative) and flexing (positive) moments at every joint.
    assert np.all(closed[..., 0] < 0) and np.all(closed[..., 1] > 0)


@pytest.mark.parametrize("chunk", [256, 7])
def test_stacked_gaps_equal_the_one_posture_lps(chunk):
    theta, mext = closing_opening(60, [0.0, 10.0])
    block = PostureBlock.law(theta, mext, DEFAULT)
    gap, slack = feasibility_gaps(block, DEFAULT, chunk=chunk)
    one = [feasibility_gap(block.rows(k), DEFAULT) for k in range(len(theta))]
    np.testing.assert_allclose(gap, [g for g, _ in one], rtol=1e-9, atol=1e-12)
    # Some loads out of reach, some within.
    assert (gap > 1e-3).sum() >= 10 and (gap == 0).sum() >= 10
    # The slack closes the balance: the total is the gap.
    np.testing.assert_allclose(np.abs(slack).sum(axis=1), gap, rtol=1e-9, atol=1e-12)


def test_diagnose_all_is_diagnose_for_each_posture():
    theta, mext = closing_opening(60, [0.0, 10.0])
    block = PostureBlock.law(theta, mext, DEFAULT)
    many = diagnose_all(block, DEFAULT)
    one = [diagnose(block.rows(k), DEFAULT) for k in range(len(theta))]
    assert [d is None for d in many] == [d is None for d in one]
    assert sum(d is not None for d in one) >= 10
    for a, b in zip(many, one, strict=True):
        if b is None:
            continue
        assert a is not None
        assert a["message"] == b["message"] and a["kind"] == b["kind"] == "infeasible"
        assert a["shortfall_Nm"] == pytest.approx(b["shortfall_Nm"], rel=1e-9, abs=1e-12)
        assert len(a["joints"]) == len(b["joints"])
        for ja, jb in zip(a["joints"], b["joints"], strict=True):
            assert ja.keys() == jb.keys()
            keys = ("joint", "within_range", "required_Nm")
            assert [ja[k] for k in keys] == [jb[k] for k in keys]
            np.testing.assert_allclose(ja["range_Nm"], jb["range_Nm"], rtol=1e-12, atol=1e-14)
            assert ja["shortfall_Nm"] == pytest.approx(jb["shortfall_Nm"], rel=1e-9, abs=1e-12)
    assert diagnose_all(PostureBlock.law(np.zeros((0, 3)), np.zeros((0, 3)), DEFAULT), DEFAULT) == []
