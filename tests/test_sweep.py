"""Parameter sampling for sweeps (relaxfinger.studies.sweep): spreads parsed, distributions as
documented, samples reproducible by seed and index."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relaxfinger.io.problem import problem_from_arrays
from relaxfinger.model.params import DEFAULT, MOMENT_ARMS
from relaxfinger.pipeline import solve
from relaxfinger.studies.sweep import parse_vary, sample_factors, sample_parameters


def test_parse_vary():
    assert parse_vary("fmax=20%,moment_arms=0.15") == {"fmax": 0.2, "moment_arms": 0.15}
    for bad, words in (("pcsa=20%", "unknown parameter"), ("fmax=-5%", "positive"), ("fmax=abc", "number"),
                       ("fmax", "name=spread"), ("", "at least one")):
        with pytest.raises(ValueError, match=words):
            parse_vary(bad)
    with pytest.raises(ValueError, match=r"unknown parameter 'fmx'; valid: fmax, l0, moment_arms, segment_length, "
                                         r"segment_mass \(did you mean fmax\?\)$"):
        parse_vary("fmx=20%")
    with pytest.raises(ValueError, match=r"^--vary: fmax is given twice \(fmax=20% and fmax=10%\); give each "
                                         r"parameter once$"):
        parse_vary("fmax=20%,moment_arms=15%,fmax=10%")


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


@pytest.mark.slow
def test_serial_and_distributed_sweeps_agree_and_a_killed_worker_loses_nothing():
    """A real LocalCluster with two worker processes: the same seed gives bit-identical
    results to the serial sweep; a worker killed while it runs samples of the sweep
    (after the first four have arrived) loses no sample."""
    import os
    import signal

    distributed = pytest.importorskip("distributed")
    from relaxfinger.studies.sweep import iter_sweep, local_cluster, run_sweep

    problem = problem_from_arrays("sweep", np.radians([[10.0, 20.0, 30.0], [40.0, 60.0, 20.0], [70.0, 90.0, 60.0]]),
                                  [[0.01, 0.02, 0.03], [0.0, 0.02, 0.05], [0.005, 0.01, 0.04]])
    vary = {"fmax": 0.2, "moment_arms": 0.15}
    serial = run_sweep(problem, vary, 24, 5)
    with local_cluster(2) as cluster, distributed.Client(cluster) as client:
        same = run_sweep(problem, vary, 8, 5, client)
        survived, victim = [], None
        for record in iter_sweep(problem, vary, 24, 5, client):
            survived.append(record)
            if len(survived) == 4:
                busy = [w for w, keys in client.processing().items() if keys]
                assert busy, "no worker has samples left to run: nothing to kill mid-run"
                victim = busy[0]
                pid = client.run(os.getpid, workers=[victim])[victim]
                os.kill(pid, signal.SIGKILL)  # as the out-of-memory killer would
        # The worker was killed (its nanny started a new one at another address).
        assert victim is not None and victim not in client.scheduler_info()["workers"]
        # Every worker, the new one too, keeps its samples' workspace in the sweep's plugin.
        from relaxfinger.studies.sweep_worker import PLUGIN_NAME
        kept = client.run(lambda dask_worker: PLUGIN_NAME in dask_worker.plugins)
        assert len(kept) == 2 and all(kept.values())
    assert [r["index"] for r in same] == list(range(8))
    for a, b in zip(serial, same, strict=False):
        assert np.array_equal(a["factors"], b["factors"])
        assert np.array_equal(np.array(a["force_N"]), np.array(b["force_N"]))
        assert a["status"] == b["status"] == ["optimal"] * 3
    survived.sort(key=lambda r: r["index"])
    assert [r["index"] for r in survived] == list(range(24))
    for a, b in zip(serial, survived, strict=True):
        assert np.array_equal(a["factors"], b["factors"])
        assert np.array_equal(np.array(a["force_N"]), np.array(b["force_N"]))


def test_a_sample_recomputes_gravity_and_fingertip_loads_but_keeps_given_moments():
    """The DIP carries P3's weight alone, so its gravity moment scales with P3's mass
    factor; a fingertip load adds the same force's moments; given moments stay."""
    from relaxfinger.model.geometry import fingertip_moments, gravity_moments

    theta = np.radians([[10.0, 20.0, 30.0], [60.0, 80.0, 40.0]])
    f = sample_factors({"segment_mass": 0.3, "segment_length": 0.1}, 2, 5)
    p = sample_parameters(DEFAULT, f)
    gravity = problem_from_arrays("g", theta)
    sampled = gravity.with_params(p)
    np.testing.assert_allclose(sampled.mext, gravity_moments(theta, p), rtol=1e-15)
    only_mass = gravity.with_params(sample_parameters(DEFAULT, {"segment_mass": f["segment_mass"]}))
    np.testing.assert_allclose(only_mass.mext[:, 0], gravity.mext[:, 0] * f["segment_mass"][2], rtol=1e-13)
    tip = problem_from_arrays("t", theta, fingertip_force=[0.5, -1.0]).with_params(p)
    np.testing.assert_allclose(tip.mext, gravity_moments(theta, p) + fingertip_moments(theta, [0.5, -1.0], p),
                               rtol=1e-14)
    given = problem_from_arrays("m", theta, [0.01, 0.02, 0.03]).with_params(p)
    assert np.array_equal(given.mext, np.tile([0.01, 0.02, 0.03], (2, 1))) and given.params is p


def test_segments_cannot_be_varied_under_given_moments():
    from relaxfinger.studies.sweep import check_vary

    moments = problem_from_arrays("m", np.radians([10.0, 20.0, 30.0]), [0.01, 0.02, 0.03])
    with pytest.raises(ValueError, match="segment_mass: the load of m is given as joint moments"):
        check_vary({"fmax": 0.2, "segment_mass": 0.1}, moments)
    check_vary({"fmax": 0.2}, moments)
    check_vary({"segment_mass": 0.1}, problem_from_arrays("g", np.radians([10.0, 20.0, 30.0])))


def test_a_tabulated_geometry_is_varied_as_the_law_would_be():
    """A sample scales a table's moment arms by the factors that scale the law's h and d:
    the law's arms given as data then give the law's answers, sample by sample."""
    from relaxfinger.model.geometry import moment_arms
    from relaxfinger.studies.sweep import solve_sample

    theta = np.radians([[10.0, 30.0, 20.0], [40.0, 60.0, 50.0]])
    mext = np.array([[0.5e-3, 1.0e-3, 2.0e-3], [0.8e-3, 1.5e-3, 2.5e-3]])
    law = problem_from_arrays("law", theta, mext)
    table = problem_from_arrays("table", theta, mext, arms=moment_arms(theta, DEFAULT))
    vary = parse_vary("moment_arms=15%,fmax=20%")
    for index in (0, 3):
        a, b = solve_sample(law, vary, 7, index), solve_sample(table, vary, 7, index)
        np.testing.assert_allclose(b["force_N"], a["force_N"], rtol=1e-12, atol=1e-15)
        assert not np.allclose(a["force_N"], solve_sample(law, vary, 7, index + 1)["force_N"])


@pytest.mark.slow
def test_a_local_cluster_beside_another_one_starts_without_a_warning():
    """Dask's scheduler serves HTTP on port 8787 even without a dashboard; with the port
    taken (another cluster, a second sweep) Dask moves to a free one and warns. A user's
    second sweep must not print that warning."""
    import socket
    import warnings

    pytest.importorskip("distributed")
    from relaxfinger.studies.sweep import local_cluster

    holder = socket.socket()
    try:
        holder.bind(("127.0.0.1", 8787))
        holder.listen(1)
    except OSError:
        pass  # something holds it already: the same situation
    try:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            with local_cluster(1):
                pass
    finally:
        holder.close()
    assert not [str(w.message) for w in seen if "already in use" in str(w.message)]
