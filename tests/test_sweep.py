"""Parameter sampling for sweeps (relaxfinger.sweep): spreads parsed, distributions as
documented, samples reproducible by seed and index."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relaxfinger.params import DEFAULT, MOMENT_ARMS
from relaxfinger.problem import problem_from_arrays
from relaxfinger.solve import solve
from relaxfinger.sweep import parse_vary, sample_factors, sample_parameters


def test_parse_vary():
    assert parse_vary("fmax=20%,moment_arms=0.15") == {"fmax": 0.2, "moment_arms": 0.15}
    for bad, words in (("pcsa=20%", "unknown parameter"), ("fmax=-5%", "positive"), ("fmax=abc", "number"),
                       ("fmax", "name=spread"), ("", "at least one")):
        with pytest.raises(ValueError, match=words):
            parse_vary(bad)


def test_factors_are_lognormal_with_the_documented_spread():
    """σ of ln(factor) = ln(1 + s), median 1, over 4000 samples."""
    logs = np.array([np.log(sample_factors({"fmax": 0.2}, 7, i)["fmax"]) for i in range(4000)])
    assert logs.std() == pytest.approx(math.log(1.2), rel=0.03)
    assert abs(np.median(logs)) < 0.01


def test_a_sample_depends_on_seed_and_index_only():
    a = sample_factors({"fmax": 0.2, "moment_arms": 0.15}, 3, 17)
    b = sample_factors({"moment_arms": 0.15, "fmax": 0.2}, 3, 17)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["fmax"], sample_factors({"fmax": 0.2, "moment_arms": 0.15}, 4, 17)["fmax"])


def test_sampled_parameters_scale_what_they_should_and_solve():
    f = sample_factors({"fmax": 0.2, "moment_arms": 0.15}, 1, 0)
    p = sample_parameters(DEFAULT, f)
    np.testing.assert_allclose(p.fmax, DEFAULT.fmax * f["fmax"], rtol=1e-15)
    for i, name in enumerate(MOMENT_ARMS):
        assert p.moment_arms[name].h == pytest.approx(DEFAULT.moment_arms[name].h * f["moment_arms"][i], rel=1e-15)
    np.testing.assert_array_equal(p.l0, DEFAULT.l0)
    problem = problem_from_arrays("sample", np.radians([30.0, 40.0, 20.0]), [0.01, 0.02, 0.03], p)
    res = solve(problem)
    assert res.all_optimal and res.to_json()["postures"][0]["gap"] <= 1e-6
