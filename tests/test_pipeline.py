"""Acceptance criteria of the whole pipeline (solve -> validate -> result document).

Every number the package reports is checked here against an independent derivation
written out in this file from docs/model.md: the band tensions of the extensor mechanism
(§2), the joint moments (§3), Maurel's active force-length law and the passive law (§5),
the paper's cost (§8), the Manal-Buchanan forward map (§6) and the force capacities.
Only the moment arms come from the package (``relaxfinger.model.geometry.moment_arms``; they
are spot-checked against the bowstring law in the JSON test). The real solvers are used
throughout; nothing is mocked.

Run with ``pytest -s`` to see the SLSQP comparison summary.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq, linprog, minimize_scalar

import relaxfinger
from relaxfinger.io.problem import load_problem, problem_from_arrays
from relaxfinger.methods.base import AlternatingOptions, NlpOptions, Options
from relaxfinger.model.geometry import moment_arms
from relaxfinger.model.params import BETA_MUSCLES, DEFAULT, JOINTS, MOMENT_ARMS, MUSCLES
from relaxfinger.pipeline import UsageError, solve

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = ROOT / "problems" / "table2.toml"
CLOSING = ROOT / "problems" / "closing_opening.toml"

# --------------------------------------------------------------------------- docs/model.md, written out

# §5 table, in MUSCLES order FDP, FDS, LU, RI, UI, EDC.
FMAX = np.array([184.5, 189.0, 9.0, 126.0, 99.0, 76.5])       # N = 45 N/cm² × PCSA
L0 = np.array([66e-3, 70e-3, 60e-3, 25e-3, 25e-3, 60e-3])     # m
IA = np.array([0.33, 0.38, 0.90, 0.40, 0.40, 0.50])
SHAPE_A = np.array([0.1, 0.015, 0.004, 0.002, 0.01, 0.0058])
EPS_MAX = 0.5
B1, B2 = 0.03, 7.0
# §2: β order EDC, LU, RI, UI.
BETA_MAX = np.array([0.5, 1.0, 1.0, 1.0])
FDP, FDS, LU, RI, UI, EDC = range(6)
B_EDC, B_LU, B_RI, B_UI = range(4)
BETA_COL = [EDC, LU, RI, UI]   # the force each β multiplies
ARM = {name: k for k, name in enumerate(MOMENT_ARMS)}

# Acceptance bounds of this file (stricter than the package's own 1e-9 / 1e-8).
EQ_BOUND_NM = 1e-10
HILL_BOUND_N = 1e-9


def test_model_constants_are_the_packages():
    """The constants written out above are the package's defaults (else every
    independent check below would compare against a different model)."""
    p = DEFAULT
    np.testing.assert_array_equal(p.fmax, FMAX)
    np.testing.assert_allclose(p.l0, L0, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(p.ia, IA)
    np.testing.assert_array_equal(p.shape_A, SHAPE_A)
    np.testing.assert_array_equal(p.beta_max, BETA_MAX)
    assert (p.strain_max, p.passive_b1, p.passive_b2) == (EPS_MAX, B1, B2)
    assert tuple(p.band_fractions) == (0.992, 0.995)
    assert MUSCLES == ("FDP", "FDS", "LU", "RI", "UI", "EDC")
    assert BETA_MUSCLES == ("EDC", "LU", "RI", "UI")


def maurel_f(eps, ia):
    """Maurel's active force-length factor (docs/model.md §5), per muscle on the last axis."""
    eps = np.asarray(eps, dtype=float)
    ia = np.broadcast_to(np.asarray(ia, dtype=float), eps.shape)
    out = np.empty(eps.shape)
    unit = ia == 1.0
    out[unit] = np.exp(-(2.727277 * np.log(1.0 + eps[unit])) ** 2)
    iu, eu = ia[~unit], eps[~unit]
    p = 0.96343 * (1.0 - 1.0 / iu)
    out[~unit] = np.exp(-(((1.0 + eu) ** p - 1.0) / (0.35327 * (1.0 - iu))) ** 2)
    return out


def passive_fp(eps):
    return B1 * (np.exp(B2 * np.asarray(eps, dtype=float)) - 1.0)


def hill(a, eps):
    """F = Fmax (a f(ε) + fp(ε)) in N (paper Eq. 4)."""
    return FMAX * (np.asarray(a) * maurel_f(eps, IA) + passive_fp(eps))


def cost_of(F, a, eps):
    """The paper's cost Σ (F/Fmax)² + a² + (ε/ε_max)² (docs/model.md §8)."""
    F, a, eps = (np.asarray(v, dtype=float) for v in (F, a, eps))
    return np.sum((F / FMAX) ** 2 + a**2 + (eps / EPS_MAX) ** 2, axis=-1)


def bands(F, beta):
    """(RB, UB, TE, ES) of docs/model.md §2."""
    F, b = np.asarray(F, dtype=float), np.asarray(beta, dtype=float)
    rb = b[..., B_EDC] * F[..., EDC] + b[..., B_LU] * F[..., LU] + b[..., B_RI] * F[..., RI]
    ub = b[..., B_EDC] * F[..., EDC] + b[..., B_UI] * F[..., UI]
    te = 0.992 * rb + 0.995 * ub
    es = (1 - b[..., B_UI]) * F[..., UI] + (1 - b[..., B_LU]) * F[..., LU] + (1 - 2 * b[..., B_EDC]) * F[..., EDC]
    return rb, ub, te, es


def moments_from_bands(r, F, rb, ub, te, es):
    """Joint moments (N·m, flexing +) of the muscles given the band tensions."""
    F = np.asarray(F, dtype=float)
    dip = F[..., FDP] * r[..., ARM["FDP/DIP"]] - te * r[..., ARM["TE/DIP"]]
    pip = (F[..., FDP] * r[..., ARM["FDP/PIP"]] + F[..., FDS] * r[..., ARM["FDS/PIP"]]
           - rb * r[..., ARM["RB/PIP"]] - ub * r[..., ARM["UB/PIP"]] - es * r[..., ARM["ES/PIP"]])
    mcp = (F[..., FDP] * r[..., ARM["FDP/MCP"]] + F[..., FDS] * r[..., ARM["FDS/MCP"]]
           + F[..., LU] * r[..., ARM["LU/MCP"]] + F[..., RI] * r[..., ARM["RI/MCP"]]
           + F[..., UI] * r[..., ARM["UI/MCP"]] - F[..., EDC] * r[..., ARM["EDC/MCP"]])
    return np.stack([dip, pip, mcp], axis=-1)


def joint_moments(theta, F, beta):
    r = moment_arms(np.asarray(theta, dtype=float))
    return moments_from_bands(r, F, *bands(F, beta))


def equilibrium_residual(theta, mext, F, beta):
    """Largest |muscle moment + M_ext| per posture (N·m). β of a muscle without force
    (NaN / None in the result) does not enter: use 0 there."""
    b = np.nan_to_num(np.asarray(beta, dtype=float), nan=0.0)
    return np.max(np.abs(joint_moments(theta, F, b) + np.asarray(mext)), axis=-1)


def hill_residual(F, a, eps):
    return np.max(np.abs(np.asarray(F) - hill(a, eps)), axis=-1)


def bounds_ok(F, a, eps, beta, tol=1e-12):
    F, a, eps = (np.asarray(v, dtype=float) for v in (F, a, eps))
    b = np.asarray(beta, dtype=float)
    ok = (np.all(F >= -tol * FMAX, axis=-1) & np.all(a >= -tol, axis=-1) & np.all(a <= 1 + tol, axis=-1)
          & np.all(np.abs(eps) <= EPS_MAX + tol, axis=-1))
    with np.errstate(invalid="ignore"):
        bok = np.where(np.isnan(b), True, (b >= -tol) & (b <= BETA_MAX + tol))
    return ok & np.all(bok, axis=-1)


def capacity_ratio():
    """Max over |ε| ≤ ε_max, 0 ≤ a ≤ 1 of a f(ε) + fp(ε) (a = 1 since f > 0): a fine grid,
    then a bounded scalar refinement around the best grid point."""
    g = np.linspace(-EPS_MAX, EPS_MAX, 200001)
    out = np.empty(6)
    for i, ia in enumerate(IA):
        def minus_total(e, ia=ia):
            return -float(maurel_f(np.array([e]), np.array([ia]))[0] + passive_fp(e))

        v = maurel_f(g, np.full(g.shape, ia)) + passive_fp(g)
        k = int(np.argmax(v))
        lo, hi = g[max(k - 1, 0)], g[min(k + 1, g.size - 1)]
        res = minimize_scalar(minus_total, bounds=(lo, hi), method="bounded", options={"xatol": 1e-14})
        out[i] = max(v[k], -res.fun)
    return out


def lifted_columns(r):
    """(3, 10) matrix of the joint moments as a linear map of (F (6), w (4)), w = β∘F
    (docs/model.md §3 key fact), built from the band tensions by evaluating them on unit
    vectors: with w_j = β_j F_j, RB = w_EDC + w_LU + w_RI, UB = w_EDC + w_UI,
    ES = (F_UI − w_UI) + (F_LU − w_LU) + (F_EDC − 2 w_EDC)."""
    cols = []
    for k in range(10):
        z = np.zeros(10)
        z[k] = 1.0
        F, w = z[:6], z[6:]
        rb = w[B_EDC] + w[B_LU] + w[B_RI]
        ub = w[B_EDC] + w[B_UI]
        te = 0.992 * rb + 0.995 * ub
        es = (F[UI] - w[B_UI]) + (F[LU] - w[B_LU]) + (F[EDC] - 2 * w[B_EDC])
        cols.append(moments_from_bands(r, F, rb, ub, te, es))
    return np.array(cols).T


def matrix_M(r, beta):
    """M(θ, β) (3, 6) written from the band tensions: column i = moments of a unit F_i."""
    return np.array([moments_from_bands(r, np.eye(6)[i], *bands(np.eye(6)[i], beta)) for i in range(6)]).T


# §6, Manal & Buchanan 2003, written out: node on the A-line through O = (0.3085, 0.3085).
def manal_buchanan(A):
    u0 = 0.3085 - A / math.sqrt(2)
    a0 = 0.3085 + A / math.sqrt(2)
    m = (1 - a0) / (1 - u0)
    c = 1 - m
    k = m * u0 / a0
    x = brentq(lambda x: (1 - math.exp(-x)) / x - k, 1e-12, 200.0, xtol=1e-300, rtol=1e-15)
    alpha = a0 / x
    beta = (math.exp(x) - 1) / u0
    return u0, a0, alpha, beta, m, c


def activation_from_u(u, A):
    u0, a0, alpha, beta, m, c = manal_buchanan(A)
    u = np.asarray(u, dtype=float)
    return np.where(u <= u0, alpha * np.log(beta * u + 1), m * u + c)


def test_manal_buchanan_written_out_matches_model_reference_numbers():
    _, _, alpha, beta, m, _ = manal_buchanan(0.1)
    assert alpha == pytest.approx(0.24672, abs=1e-5)
    assert beta == pytest.approx(15.352, abs=1e-3)
    assert m == pytest.approx(0.81446, abs=1e-5)
    _, _, alpha, beta, _, _ = manal_buchanan(0.015)
    assert alpha == pytest.approx(1.57701, abs=1e-5)
    assert beta == pytest.approx(0.75287, abs=1e-5)
    # the paper's example node (0.222, 0.395) is A = 0.1223
    u0, a0, *_ = manal_buchanan(0.1223)
    assert (u0, a0) == (pytest.approx(0.222, abs=1e-3), pytest.approx(0.395, abs=1e-3))


def test_maurel_written_out_is_continuous_at_ia_one():
    """The ia = 1 branch is the limit of the ia < 1 branch (docs/model.md §5), up to the
    rounding of the paper's constants: the limit is 0.96343 / 0.35327 = 2.727178, the
    printed constant 2.727277, so f differs by ≲ 1e-4 there (tests/test_muscle.py pins
    the exact factor)."""
    e = np.linspace(-0.4, 0.5, 19)
    near = maurel_f(e, np.full(e.shape, 1 - 1e-7))
    one = maurel_f(e, np.ones(e.shape))
    np.testing.assert_allclose(near, one, rtol=0, atol=1e-4)
    assert maurel_f(np.zeros(6), IA) == pytest.approx(np.ones(6))


# --------------------------------------------------------------------------- helpers on results


def arrays(result):
    F = result.array("force_N")
    a = result.array("activation")
    e = result.array("strain")
    b = result.array("beta")
    return F, a, e, b


def assert_validated(problem, result, label):
    """Criterion 1/2: every posture optimal; residuals recomputed here within the bounds;
    reported cost = the paper's cost recomputed here."""
    status = [p.status for p in result.postures]
    bad = [k for k, s in enumerate(status) if s != "optimal"]
    assert not bad, f"{label}: postures not optimal: {bad[:10]} ({[status[k] for k in bad[:10]]})"
    F, a, e, b = arrays(result)
    assert np.all(np.isfinite(F)) and np.all(np.isfinite(a)) and np.all(np.isfinite(e))
    eq = equilibrium_residual(problem.theta, problem.mext, F, b)
    hl = hill_residual(F, a, e)
    assert eq.max() <= EQ_BOUND_NM, f"{label}: equilibrium residual {eq.max():.3e} N·m at posture {int(eq.argmax())}"
    assert hl.max() <= HILL_BOUND_N, f"{label}: Hill residual {hl.max():.3e} N at posture {int(hl.argmax())}"
    assert np.all(bounds_ok(F, a, e, b)), f"{label}: bounds violated at {np.flatnonzero(~bounds_ok(F, a, e, b))[:10]}"
    np.testing.assert_allclose(result.array("cost"), cost_of(F, a, e), rtol=1e-12, atol=1e-300)
    return eq, hl


# --------------------------------------------------------------------------- fixtures (solved once)


@pytest.fixture(scope="module")
def closing():
    problem = load_problem(CLOSING)
    assert problem.n == 300
    return problem, solve(problem, "alternating", Options(trace=True))


@pytest.fixture(scope="module")
def table2():
    problem = load_problem(TABLE2)
    return problem, solve(problem, "alternating", Options(trace=True))


N_RANDOM = 200
RANDOM_SEED = 20140301
SLSQP_SEED = 1000
#: Seeded random starts per posture of the many-start SLSQP run.
SLSQP_STARTS = 8


def random_problem(n=N_RANDOM, seed=RANDOM_SEED):
    """Seeded random postures (DIP 0–90°, PIP 0–110°, MCP 0–90°) with loads built to be
    feasible: M_ext = −M(θ, β_rand) F_rand, F_rand 2–40 % of Fmax, each muscle zeroed
    with probability 0.3 (never all six), β_rand uniform in its box. M is written out
    here from the band tensions."""
    rng = np.random.default_rng(seed)
    theta = np.radians(np.column_stack([rng.uniform(0, 90, n), rng.uniform(0, 110, n), rng.uniform(0, 90, n)]))
    beta = rng.uniform(0, 1, (n, 4)) * BETA_MAX
    F = rng.uniform(0.02, 0.40, (n, 6)) * FMAX
    zero = rng.uniform(size=(n, 6)) < 0.3
    zero[zero.all(axis=1), rng.integers(0, 6)] = False
    F[zero] = 0.0
    r = moment_arms(theta)
    mext = -np.array([matrix_M(r[p], beta[p]) @ F[p] for p in range(n)])
    assert np.all(np.abs(mext).max(axis=1) > 0)
    return problem_from_arrays("random_submaximal", theta, mext)


@pytest.fixture(scope="module")
def random_alt():
    problem = random_problem()
    return problem, solve(problem, "alternating", Options(trace=True))


# --------------------------------------------------------------------------- 1. trajectory


def test_closing_opening_all_optimal_with_residuals_from_first_principles(closing):
    problem, result = closing
    eq, hl = assert_validated(problem, result, "closing_opening")
    # The package's own residuals are ours, to rounding (the same definitions, computed apart).
    for p, e_ours, h_ours in zip(result.postures, eq, hl, strict=True):
        assert abs(p.residuals.equilibrium_Nm - e_ours) <= 1e-15 and abs(p.residuals.hill_N - h_ours) <= 1e-12
        assert p.residuals.bounds == 0.0 or p.residuals.bounds <= 1e-12
    # Not a trivial answer: the load is gravity, something must pull at every posture,
    # and the rest postures at both ends of the motion are the same posture.
    F = result.array("force_N")
    assert np.all(F.max(axis=1) > 1e-3)
    np.testing.assert_allclose(F[0], F[-1], rtol=1e-9, atol=1e-12)
    print(f"\nclosing_opening: max equilibrium residual {eq.max():.2e} N·m, max Hill residual {hl.max():.2e} N")


# --------------------------------------------------------------------------- 2. random postures vs SLSQP


def test_random_postures_all_optimal_with_residuals(random_alt):
    problem, result = random_alt
    eq, hl = assert_validated(problem, result, "random")
    print(f"\nrandom ({problem.n}): max equilibrium residual {eq.max():.2e} N·m, max Hill residual {hl.max():.2e} N")


@pytest.fixture(scope="module")
def slsqp_runs(random_alt):
    """SLSQP on the same 200 random postures: once with the default single start (a
    warm-started chain, neutral start as fall-back) and once with 8 seeded random starts
    per posture (1,600 local solves). All 200 postures are used, not a 40-posture subset."""
    problem, _ = random_alt
    single = solve(problem, "slsqp", Options(nlp=NlpOptions(starts=1)))
    multi = solve(problem, "slsqp", Options(nlp=NlpOptions(starts=SLSQP_STARTS, seed=SLSQP_SEED)))
    return single, multi


@pytest.mark.slow
def test_alternating_dominates_slsqp(random_alt, slsqp_runs, record_property):
    problem, alt = random_alt
    single, multi = slsqp_runs
    c_alt = cost_of(*arrays(alt)[:3])
    rel = lambda c: (c - c_alt) / c_alt  # noqa: E731  (> 0: SLSQP higher)

    # Best of the seeded starts, where SLSQP succeeded (validated status optimal).
    c_multi = cost_of(*arrays(multi)[:3])
    ok_multi = np.array([p.status == "optimal" for p in multi.postures])
    worse = ok_multi & (c_alt > c_multi * (1 + 1e-9))
    assert not worse.any(), (f"alternating above the best of {SLSQP_STARTS} SLSQP starts at postures "
                             f"{np.flatnonzero(worse)}: relative excess {(c_alt[worse] / c_multi[worse] - 1)}")
    # The default single-start run, where it succeeded.
    c_single = cost_of(*arrays(single)[:3])
    ok_single = np.array([p.status == "optimal" for p in single.postures])
    worse = ok_single & (c_alt > c_single * (1 + 1e-9))
    assert not worse.any(), f"alternating above single-start SLSQP at postures {np.flatnonzero(worse)}"
    # Every individual random-start run that SLSQP itself calls a success (converged
    # and feasible to 1e-9 relative).
    runs = multi.multistart
    assert len(runs) == problem.n and all(len(r) == SLSQP_STARTS for r in runs)
    run_cost = np.array([[rec["cost"] for rec in r] for r in runs])
    run_ok = np.array([[rec["success"] for rec in r] for r in runs])
    below = run_ok & (run_cost < c_alt[:, None] * (1 - 1e-9))
    assert not below.any(), f"a successful SLSQP run beat alternating at postures {np.flatnonzero(below.any(axis=1))}"

    # The best of the starts is the best of its own runs: where it is validated optimal, some run
    # succeeded, and the cost of the reported answer (written out above from its F, a, ε)
    # is the least cost among that posture's successful runs in SLSQP's record.
    assert run_ok[ok_multi].any(axis=1).all(), (
        f"best of the starts validated optimal without a successful run at postures "
        f"{np.flatnonzero(ok_multi & ~run_ok.any(axis=1))}")
    best_run = np.where(run_ok, run_cost, np.inf).min(axis=1)
    np.testing.assert_allclose(c_multi[ok_multi], best_run[ok_multi], rtol=1e-9, atol=0)

    # Counted, not asserted: where single starts fail or land higher.
    single_fail = int((~ok_single).sum())
    single_high = int((ok_single & (rel(c_single) > 1e-9)).sum())
    run_fail = int((~run_ok).sum())
    run_high = int((run_ok & (run_cost > c_alt[:, None] * (1 + 1e-9))).sum())
    postures_any_bad_run = int(((~run_ok) | (run_cost > c_alt[:, None] * (1 + 1e-9))).any(axis=1).sum())
    multi_fail = int((~ok_multi).sum())
    gap_single = float(np.max(np.where(ok_single, rel(c_single), -np.inf)))
    gap_runs = float(np.max(np.where(run_ok, run_cost / c_alt[:, None] - 1, -np.inf)))
    gap_best = float(np.max(np.where(ok_multi, rel(c_multi), -np.inf)))
    lowest = float(np.min(np.where(ok_multi, rel(c_multi), np.inf)))
    summary = {
        "postures": problem.n,
        "single_start_default_failed": single_fail,
        "single_start_default_higher": single_high,
        "single_start_default_largest_rel_gap": gap_single,
        "random_start_runs": int(run_ok.size),
        "random_start_runs_failed": run_fail,
        "random_start_runs_higher": run_high,
        "random_start_runs_largest_rel_gap": gap_runs,
        "postures_with_a_bad_random_run": postures_any_bad_run,
        "best_of_starts_failed": multi_fail,
        "best_of_starts_largest_rel_gap": gap_best,
        "best_of_starts_lowest_rel_gap": lowest,
    }
    for k, v in summary.items():
        record_property(k, v)
    print("\nSLSQP vs alternating on", problem.n, "random postures:")
    for k, v in summary.items():
        print(f"  {k}: {v:.3e}" if isinstance(v, float) else f"  {k}: {v}")


@pytest.mark.slow
def test_near_capacity_feasible_loads_are_solved_within_capacity():
    """Loads built to be feasible as in criterion 2 but with F_rand at 70–98 % of each
    muscle's capacity (40 seeded postures; SLSQP with one start solves every one of
    them). Every posture must come back optimal, and no reported force may exceed its
    muscle's capacity Fmax max(f + fp).

    It guards the active-set polish (relaxfinger/formulation/polish.py): without the
    upper bound x ≤ capacity (a ≤ 1) in its working set and ratio test, 4 of these 40
    postures came back 'failed' (RI or FDS at 1.005–1.15 × capacity, NaN activation),
    the polish having certified a point outside the Hill model's domain."""
    rng = np.random.default_rng(5)
    n = 40
    cap = FMAX * capacity_ratio()
    theta = np.radians(np.column_stack([rng.uniform(0, 90, n), rng.uniform(0, 110, n), rng.uniform(0, 90, n)]))
    beta = rng.uniform(0, 1, (n, 4)) * BETA_MAX
    F = rng.uniform(0.70, 0.98, (n, 6)) * cap
    F[rng.uniform(size=(n, 6)) < 0.3] = 0.0
    r = moment_arms(theta)
    mext = -np.array([matrix_M(r[p], beta[p]) @ F[p] for p in range(n)])
    problem = problem_from_arrays("near_capacity", theta, mext)
    result = solve(problem)
    Fr = result.array("force_N")
    beyond = np.flatnonzero(np.any(Fr > cap * (1 + 1e-9), axis=1))
    status = [p.status for p in result.postures]
    not_optimal = [k for k, s in enumerate(status) if s != "optimal"]
    assert not beyond.size and not not_optimal, (
        f"postures beyond capacity: {beyond.tolist()} (force/capacity max "
        f"{[round(float(v), 4) for v in (Fr[beyond] / cap).max(axis=1)]}); "
        f"not optimal: {[(k, status[k]) for k in not_optimal]}")
    optimal = np.array([s == "optimal" for s in status])
    eq = equilibrium_residual(problem.theta, problem.mext, *arrays(result)[::3])
    assert np.all(eq[optimal] <= EQ_BOUND_NM)


# --------------------------------------------------------------------------- 3. merit decrease


def _merit_violations(trace):
    bad = []
    for k, sweeps in enumerate(trace):
        for s, rec in enumerate(sweeps):
            m0, m1, m2 = rec["merit_before"], rec["merit_after_forces"], rec["merit"]
            assert all(math.isfinite(v) for v in (m0, m1, m2))
            if not m1 <= m0 * (1 + 1e-12) + 1e-15:
                bad.append((k, s, "forces step", m0, m1))
            if not m2 <= m1 * (1 + 1e-12) + 1e-15:
                bad.append((k, s, "beta step", m1, m2))
    return bad


@pytest.mark.parametrize("which", ["closing", "table2", "random_alt"])
def test_merit_decreases_in_every_sweep(which, request):
    problem, result = request.getfixturevalue(which)
    assert result.trace is not None and len(result.trace) == problem.n
    bad = _merit_violations(result.trace)
    assert not bad, f"{which}: merit increased in {len(bad)} sweeps, e.g. {bad[:5]}"
    # The trace records the sweeps each posture took part in. (On a trajectory, postures
    # certified by a polish warm-started from a neighbour take no sweep at all.)
    sweeps = [len(t) for t in result.trace]
    assert sweeps == [p.iterations for p in result.postures] and sum(sweeps) >= 1
    print(f"\n{which}: {sum(sweeps)} traced sweeps checked")


# --------------------------------------------------------------------------- 4. Table 2 structure


def test_table2_structure_against_the_paper(table2):
    """Our structure at the paper's Table 2 posture, and where it departs from the
    paper's (docs/model.md §9: β_EDC = 0.5, β_LU = 1.0, β_UI = 1.0, β_RI = 0.0001; a_FDP = 0;
    forces F_FDP 0.1113, F_FDS 0.5098, F_LU 0.0061, F_RI 0.0105, F_UI 0.6557,
    F_EDC 0.2094 N).

    The paper's moment arms and Fmax are unpublished, so only the structure can be
    compared. What our default parameters give:

    - β_EDC = 0.5 and β_LU = 1 sit at their upper bounds — **as in the paper**.
    - FDP is silent (F = a = 0) — the paper also reports a_FDP = 0 (its F_FDP 0.11 N is
      then passive). FDS is silent too — **unlike the paper** (F_FDS 0.51 N): all three
      external moments flex (M_ext > 0), so the muscles must make extending moments at
      every joint; a flexor only adds a flexing moment that yet more extensor force has
      to cancel, so at the least-cost point both flexors are off (their reduced gradient
      φ'(0) + Fmax (Mᵀλ)_i is positive). The paper's FDS force is a co-contraction that
      the stated cost does not call for, which hints at different parameters or a local
      optimum (the paper reports sensitivity to the initial values).
    - β_RI = 1 at its *upper* bound — **unlike the paper** (0.0001, the lower bound): with
      β_RI = 1 all of RI goes into the radial band and extends DIP and PIP; RI's remainder
      (1 − β_RI) F_RI would act only at the MCP, as a flexor, against the required
      extension there, so our optimum sends none of it there.
    - β_UI ≈ 0.70 is *interior* — **unlike the paper** (1.0): UI's split between the ulnar
      band (DIP through TE and PIP with r_UB) and the extensor slip (PIP only, with the
      larger r_ES) is what matches the DIP/PIP ratio of the load at least cost; in the
      lifted variables (docs/model.md §3) w_UI lies strictly inside [0, F_UI].
    - LU, RI, UI and EDC all carry force (EDC the most: it is the only MCP extensor).
    """
    problem, result = table2
    assert_validated(problem, result, "table2")
    p = result.postures[0]
    F, a, b = p.force_N, p.activation, p.beta
    # β at bounds
    assert b[B_EDC] == pytest.approx(0.5, abs=1e-9)          # paper: 0.5
    assert b[B_LU] == pytest.approx(1.0, abs=1e-9)           # paper: 1.0
    assert b[B_RI] == pytest.approx(1.0, abs=1e-9)           # paper: 0.0001 (differs)
    assert 0.05 < b[B_UI] < 0.95                             # paper: 1.0 (differs)
    assert b[B_UI] == pytest.approx(0.7018, abs=1e-3)
    # silent muscles
    assert F[FDP] == 0.0 and a[FDP] == 0.0                   # paper: a_FDP = 0
    assert F[FDS] == 0.0 and a[FDS] == 0.0                   # paper: F_FDS 0.51 N (differs)
    assert p.neural_activation[FDP] == 0.0                   # paper: u_FDP = 0
    for m in (LU, RI, UI, EDC):
        assert F[m] > 1e-6 and a[m] > 0
    assert int(np.argmax(F)) == EDC
    # The extensors alone balance the load: with FDP = FDS = 0 the joint moments come
    # from the bands; the DIP moment is −r_TE TE, so TE = M_DIP / r_TE exactly.
    rb, ub, te, es = bands(F, b)
    assert te * 4.0e-3 == pytest.approx(problem.mext[0, 0], rel=1e-9)
    assert p.cost == pytest.approx(2.79455e-6, rel=1e-4)


def test_table2_same_answer_from_slsqp_with_20_starts(table2):
    problem, alt = table2
    sl = solve(problem, "slsqp", Options(nlp=NlpOptions(starts=20, seed=7)))
    assert sl.postures[0].status == "optimal"
    c_alt = cost_of(*[v[0] for v in arrays(alt)[:3]])
    c_sl = cost_of(*[v[0] for v in arrays(sl)[:3]])
    assert c_alt == pytest.approx(c_sl, rel=1e-8)
    # The same structure: same forces (to 1e-6 of the largest) and the same β of every
    # muscle that carries a force of at least 1 % of the largest.
    Fa, Fs = alt.postures[0].force_N, sl.postures[0].force_N
    np.testing.assert_allclose(Fs, Fa, rtol=0, atol=1e-6 * Fa.max())
    big = Fa[BETA_COL] > 1e-2 * Fa.max()
    np.testing.assert_allclose(sl.postures[0].beta[big], alt.postures[0].beta[big], rtol=0, atol=1e-4)


# --------------------------------------------------------------------------- 5. infeasible load


THETA_INF = np.radians([30.0, 45.0, 20.0])


def independent_joint_ranges(theta):
    """Least and largest moment the muscles can make at each joint alone (N·m), exactly:
    each column of M(θ, β) is affine in its own muscle's β only, so each joint's range is
    the sum over muscles of cap_i × min/max(0, column at β = 0, column at β = β_max)."""
    r = moment_arms(theta)
    cap = FMAX * capacity_ratio()
    lo, hi = np.zeros(3), np.zeros(3)
    cols0 = matrix_M(r, np.zeros(4))
    cols1 = matrix_M(r, BETA_MAX)
    for i in range(6):
        c = np.stack([np.zeros(3), cols0[:, i], cols1[:, i]])
        lo += cap[i] * c.min(axis=0)
        hi += cap[i] * c.max(axis=0)
    return np.column_stack([lo, hi]), cap


def test_capacity_ratio_written_out():
    cap = capacity_ratio()
    # f(0) + fp(0) = 1 bounds it below; LU (ia = 0.9) peaks by passive stretch at ε = 0.5.
    assert np.all(cap >= 1.0)
    lu_at_max = maurel_f(np.array([0.5]), np.array([0.9]))[0] + passive_fp(0.5)
    assert cap[LU] == pytest.approx(lu_at_max, rel=1e-12)
    assert cap[LU] == pytest.approx(1.19905, abs=1e-5)


def test_a_trajectory_with_an_infeasible_stretch_seeds_only_from_answers():
    """A trajectory (warm-started from neighbours) with a stretch of loads no muscle can
    hold, one of them among the postures alternated on first: the stretch is infeasible
    (outside the joint ranges of the closed form) and the rest optimal; the postures
    ruled out by the feasibility LP seed nothing (they have no answer to start from)."""
    n = 120
    k = np.arange(n)
    theta = np.radians([70.0, 100.0, 80.0]) * np.sin(np.pi * k / (n - 1))[:, None] ** 2
    mext = np.tile([0.002, 0.004, 0.008], (n, 1))
    stretch = np.arange(50, 70)  # holds posture 60, alternated on first (one in 40)
    mext[stretch] = [5.0, 5.0, 5.0]
    status = np.array([p.status for p in solve(problem_from_arrays("stretch", theta, mext)).postures])
    for p in stretch:
        ranges, _ = independent_joint_ranges(theta[p])
        assert np.any((-mext[p] < ranges[:, 0]) | (-mext[p] > ranges[:, 1])), p
    assert (status[stretch] == "infeasible").all()
    assert (np.delete(status, stretch) == "optimal").all()


def test_infeasible_load_diagnosed_with_the_right_ranges():
    mext = np.array([[0.5e-3, 0.35e-3, 0.15e-3], [5.0, 5.0, 5.0], [0.0, 0.0, 5.0]])
    theta = np.tile(THETA_INF, (3, 1))
    problem = problem_from_arrays("infeasible", theta, mext)
    result = solve(problem)
    st = [p.status for p in result.postures]
    assert st == ["optimal", "infeasible", "infeasible"]
    assert result.counts == {"optimal": 1, "infeasible": 2, "failed": 0}
    assert result.postures[0].diagnosis is None

    ranges, cap = independent_joint_ranges(THETA_INF)
    # Brute-force sanity of the closed form: the largest extending DIP moment is the
    # terminal extensor at full capacity of every band feeder, r_TE (0.992 (β_EDC cap_EDC
    # + cap_LU + cap_RI) + 0.995 (β_EDC cap_EDC + cap_UI)) with β_EDC = 0.5.
    te_max = 0.992 * (0.5 * cap[EDC] + cap[LU] + cap[RI]) + 0.995 * (0.5 * cap[EDC] + cap[UI])
    assert ranges[0, 0] == pytest.approx(-4.0e-3 * te_max, rel=1e-12)
    assert ranges[0, 1] == pytest.approx(moment_arms(THETA_INF)[ARM["FDP/DIP"]] * cap[FDP], rel=1e-12)
    assert ranges[2, 0] == pytest.approx(-9.2e-3 * cap[EDC], rel=1e-12)

    # Independent LP in the lifted band-tension form: the least Σ|slack| to balance.
    A = lifted_columns(moment_arms(THETA_INF))
    G = np.zeros((4, 10))
    for j, i in enumerate(BETA_COL):
        G[j, 6 + j], G[j, i] = 1.0, -BETA_MAX[j]

    def gap(m):
        res = linprog(np.r_[np.zeros(10), np.ones(6)], A_ub=np.hstack([G, np.zeros((4, 6))]), b_ub=np.zeros(4),
                      A_eq=np.hstack([A, np.eye(3), -np.eye(3)]), b_eq=-m,
                      bounds=[(0, c) for c in cap] + [(0, None)] * 10, method="highs")
        assert res.status == 0
        return res.fun

    assert gap(mext[0]) <= 1e-12  # the feasible posture is feasible

    for k, out_expected in ((1, {"DIP", "PIP", "MCP"}), (2, {"MCP"})):
        d = result.postures[k].diagnosis
        assert d is not None and d.kind == "infeasible"
        joints = {j["joint"]: j for j in d.joints}
        assert set(joints) == set(JOINTS)
        out = {name for name, j in joints.items() if not j["within_range"]}
        assert out == out_expected
        for name in out_expected:
            assert name in d.message
        for j, name in enumerate(JOINTS):
            lo, hi = joints[name]["range_Nm"]
            # The package's capacities come from a 4001-point grid, about 3e-7 below the
            # true maxima of f + fp: hence rel = 1e-6.
            assert lo == pytest.approx(ranges[j, 0], rel=1e-6)
            assert hi == pytest.approx(ranges[j, 1], rel=1e-6)
            assert joints[name]["required_Nm"] == pytest.approx(-mext[k, j])
            inside = ranges[j, 0] <= -mext[k, j] <= ranges[j, 1]
            assert joints[name]["within_range"] == inside
        # Each joint out of range needs at least its distance to the range.
        dist = sum(max(ranges[j, 0] + mext[k, j], -mext[k, j] - ranges[j, 1], 0.0) for j in range(3))
        assert d.shortfall_Nm >= dist * (1 - 1e-6)
        assert d.shortfall_Nm == pytest.approx(gap(mext[k]), rel=1e-6)
    # (5, 5, 5) N·m is out of reach by far: the numbers of the diagnosis.
    d = {j["joint"]: j for j in result.postures[1].diagnosis.joints}
    assert d["DIP"]["range_Nm"][0] > -2.0 and d["MCP"]["range_Nm"][0] > -1.0


# --------------------------------------------------------------------------- 6. zero load


@pytest.mark.parametrize("method", ["alternating", "slsqp"])
def test_zero_load_gives_zero(method):
    theta = np.radians([[0.0, 0.0, 0.0], [40.0, 60.0, 30.0]])
    problem = problem_from_arrays("zero", theta, np.zeros(3))
    result = solve(problem, method)
    for p in result.postures:
        assert p.status == "optimal"
        assert np.all(p.force_N == 0.0)
        assert np.all(p.activation == 0.0)
        assert np.all(p.strain == 0.0)
        assert np.all(p.neural_activation == 0.0)
        assert p.cost == 0.0
    doc = json.loads(json.dumps(result.to_json()))
    for p in doc["postures"]:
        assert p["beta"] == {m: None for m in BETA_MUSCLES}  # no force: unidentified
        assert p["cost"] == 0.0


# --------------------------------------------------------------------------- 7. JSON document


POSTURE_KEYS = ("index", "status", "angles_rad", "mext_Nm", "moment_arms_m", "beta", "force_N", "activation",
                "strain", "length_change_m", "neural_activation", "cost", "lower_bound", "residuals",
                "iterations", "time_s", "diagnosis")


def test_json_document_has_every_contract_key(closing):
    problem, result = closing
    doc = json.loads(json.dumps(result.to_json()))  # strictness: test_json_document_is_strict_json
    for key in ("problem", "method", "qp_solver", "relaxfinger_version", "postures", "summary", "environment"):
        assert key in doc, key
    assert doc["problem"] == "closing_opening"
    assert doc["method"] == "alternating"
    assert doc["qp_solver"] == "CLARABEL"
    assert doc["relaxfinger_version"] == relaxfinger.__version__
    assert isinstance(doc["environment"], dict) and "python" in doc["environment"]
    s = doc["summary"]
    counts = {k: s[k] for k in ("n", "optimal", "infeasible", "failed")}
    assert counts == {"n": 300, "optimal": 300, "infeasible": 0, "failed": 0}
    assert isinstance(s["time_s"], float) and s["time_s"] > 0
    assert len(doc["postures"]) == 300

    arms = moment_arms(problem.theta)
    for k, p in enumerate(doc["postures"]):
        for key in POSTURE_KEYS:
            assert key in p, (k, key)
        assert p["index"] == k and p["status"] == "optimal" and p["diagnosis"] is None
        assert list(p["angles_rad"]) == list(JOINTS) and list(p["mext_Nm"]) == list(JOINTS)
        assert [p["angles_rad"][j] for j in JOINTS] == pytest.approx(problem.theta[k], abs=0)
        assert [p["mext_Nm"][j] for j in JOINTS] == pytest.approx(problem.mext[k], abs=0)
        assert list(p["moment_arms_m"]) == list(MOMENT_ARMS) and len(p["moment_arms_m"]) == 13
        assert [p["moment_arms_m"][n] for n in MOMENT_ARMS] == pytest.approx(arms[k], abs=0)
        for q in ("force_N", "activation", "strain", "length_change_m", "neural_activation"):
            assert list(p[q]) == list(MUSCLES)
            assert all(isinstance(v, float) for v in p[q].values()), (k, q)
        assert list(p["beta"]) == list(BETA_MUSCLES)
        assert set(p["residuals"]) >= {"equilibrium_Nm", "hill_N", "bounds"}
        assert isinstance(p["iterations"], int) and p["iterations"] >= 0
        assert p["time_s"] is None or p["time_s"] >= 0
        assert p["lower_bound"] is None or p["lower_bound"] <= p["cost"] * (1 + 1e-9)

        F = np.array([p["force_N"][m] for m in MUSCLES])
        e = np.array([p["strain"][m] for m in MUSCLES])
        # β of a muscle without force is null; with a real force it is a number in its box.
        for j, m in enumerate(BETA_MUSCLES):
            f = p["force_N"][m]
            if f == 0.0:
                assert p["beta"][m] is None, (k, m)
            elif f > 1e-6 * FMAX[MUSCLES.index(m)]:
                assert p["beta"][m] is not None and 0.0 <= p["beta"][m] <= BETA_MAX[j], (k, m)
        # length change = strain × muscle-belly length l0/ia (docs/model.md §5)
        dl = np.array([p["length_change_m"][m] for m in MUSCLES])
        np.testing.assert_allclose(dl, e * L0 / IA, rtol=1e-15, atol=0)
        # residuals recomputed from the document itself
        a = np.array([p["activation"][m] for m in MUSCLES])
        b = np.array([np.nan if p["beta"][m] is None else p["beta"][m] for m in BETA_MUSCLES])
        assert equilibrium_residual(problem.theta[k], problem.mext[k], F, b) <= EQ_BOUND_NM
        assert hill_residual(F, a, e) <= HILL_BOUND_N
        assert p["cost"] == pytest.approx(float(cost_of(F, a, e)), rel=1e-12)

    # On this unloaded trajectory the intrinsics are off at every posture: their β null.
    assert all(doc["postures"][k]["beta"][m] is None for k in range(300) for m in ("LU", "RI", "UI"))
    # Spot check of the moment arms against the bowstring law of docs/model.md §4 (h, d in mm).
    p = doc["postures"][150]
    t = problem.theta[150]
    for name, (h, d, joint) in {"FDP/DIP": (4.6, 4.3, 0), "FDS/PIP": (5.1, 10.3, 1), "UI/MCP": (3.7, 12.7, 2)}.items():
        expect = 1e-3 * (h * math.cos(t[joint] / 2) + d * math.sin(t[joint] / 2))
        assert p["moment_arms_m"][name] == pytest.approx(expect, rel=1e-14)
    assert p["moment_arms_m"]["ES/PIP"] == pytest.approx(5.6e-3, rel=1e-14)


def _non_finite(obj, path=""):
    if isinstance(obj, dict):
        return [p for k, v in obj.items() for p in _non_finite(v, f"{path}.{k}")]
    if isinstance(obj, (list, tuple)):
        return [p for i, v in enumerate(obj) for p in _non_finite(v, f"{path}[{i}]")]
    if isinstance(obj, float) and not math.isfinite(obj):
        return [f"{path} = {obj}"]
    return []


@pytest.mark.parametrize("method", ["alternating", "slsqp"])
def test_json_document_is_strict_json(table2, method):
    """The document is standard JSON (no NaN/Infinity): the CLI writes it with
    ``allow_nan=False``, so any non-finite float anywhere in it breaks ``--json``."""
    problem, alt = table2
    result = alt if method == "alternating" else solve(problem, "slsqp")
    doc = result.to_json()
    assert _non_finite(doc) == []
    json.dumps(doc, allow_nan=False)


@pytest.mark.parametrize("muscle", ["FDP", "EDC"])
def test_neural_activation_is_the_exact_inverse(closing, table2, muscle):
    """U reported → a by the Manal–Buchanan forward map written out here (docs/model.md §6)
    gives back the reported activation, at every posture of the trajectory and Table 2."""
    i = MUSCLES.index(muscle)
    for _, result in (closing, table2):
        a = result.array("activation")[:, i]
        u = result.array("neural_activation")[:, i]
        assert np.all((u >= 0) & (u <= 1))
        np.testing.assert_allclose(activation_from_u(u, SHAPE_A[i]), a, rtol=1e-12, atol=1e-15)
    a = closing[1].array("activation")[:, i]
    assert a.max() > 1e-3  # the check is not vacuous: the muscle is active somewhere
    # FDP (A = 0.1): small activations lie on the log segment, slope αβ = 3.79 at 0,
    # so u is well below a there.
    if muscle == "FDP":
        u = closing[1].array("neural_activation")[:, i]
        on = a > 1e-4
        assert np.all(u[on] < a[on] / 3.0)


# --------------------------------------------------------------------------- 8. OSQP


def test_osqp_gives_the_same_costs_as_clarabel(closing):
    problem, clarabel = closing
    osqp = solve(problem, "alternating", Options(alternating=AlternatingOptions(qp_solver="OSQP")))
    assert osqp.qp_solver == "OSQP"
    assert_validated(problem, osqp, "closing_opening with OSQP")
    np.testing.assert_allclose(osqp.array("cost"), clarabel.array("cost"), rtol=1e-9, atol=0)


# --------------------------------------------------------------------------- options, methods, the public API


def test_solver_settings_reach_each_method_under_the_names_it_reads(tmp_path):
    """The problem file's [solver] keys and the command line's flags map onto the option
    groups as before the split: ``max_iterations`` is the alternation's sweeps and the
    direct NLP's iterations alike; ``qp_solver`` the alternation's; the rest the NLP's."""
    from relaxfinger.pipeline import solver_options_from

    path = tmp_path / "p.toml"
    path.write_text('name = "p"\n[postures]\nangles = [[0.1, 0.2, 0.3]]\n[solver]\nmethod = "slsqp"\n'
                    'qp_solver = "osqp"\nmax_iterations = 7\ntolerance = 1e-9\nstarts = 3\nseed = 4\n')
    options = solver_options_from(load_problem(path), {"seed": 11, "starts": None})
    assert (options.alternating.qp_solver, options.alternating.max_iterations) == ("osqp", 7)
    assert (options.nlp.max_iterations, options.nlp.tolerance, options.nlp.starts, options.nlp.seed) == (7, 1e-9, 3, 11)
    nlp = options.for_method("nlp")
    assert isinstance(nlp, NlpOptions) and (nlp.max_iterations, nlp.seed, nlp.warm_start) == (7, 11, True)
    options.trace = options.progress = True
    alt = options.for_method("alternating")
    assert isinstance(alt, AlternatingOptions) and (alt.trace, alt.progress, alt.max_iterations) == (True, True, 7)
    assert options.for_method(None) is options
    assert options.alternating.trace is False  # the group itself is left as it was
    # The result's "options": the 20 names of one flat table, progress left out.
    flat = options.to_json("nlp")
    assert list(flat) == ["qp_solver", "qp_solver_options", "canon_backend", "max_iterations", "min_iterations",
                          "tolerance", "starts", "seed", "rho0", "rho_growth", "rho_max", "min_curvature",
                          "polish_threshold", "polish_iterations", "trace", "warm_start", "trajectory_stride",
                          "feasibility_check_after", "seed_rounds", "trajectory_step"]
    assert flat["max_iterations"] == 7 and flat["tolerance"] == 1e-9 and flat["qp_solver"] == "osqp"
    with pytest.raises(UsageError, match="unknown solver option rho; expected one of qp_solver"):
        solver_options_from(load_problem(path), {"rho": 1.0})


def test_every_method_is_registered_once():
    """The problem file's methods are the registry's; only the convex pipeline adopts
    the certificate's cheaper point; only the alternation takes a QP solver."""
    import inspect

    from relaxfinger.methods import METHODS, QP_SOLVERS, SOLVE_SIGNATURE, installed_qp_solvers

    assert tuple(METHODS) == ("alternating", "lifted", "slsqp", "ipopt")
    for name, spec in METHODS.items():  # a file names each; the documented arguments reach each
        chosen = problem_from_arrays("m", [0.1, 0.2, 0.3], [0, 0, 0.1], solver={"method": name}).solver
        assert chosen == {"method": name}
        if not spec.requires:
            parameters = list(inspect.signature(spec.solve_function()).parameters)
            assert parameters[:len(SOLVE_SIGNATURE)] == list(SOLVE_SIGNATURE), name
    with pytest.raises(relaxfinger.ProblemError, match="expected one of alternating, lifted, slsqp, ipopt, got"):
        problem_from_arrays("m", [0.1, 0.2, 0.3], [0, 0, 0.1], solver={"method": "simplex"})
    assert [m for m, spec in METHODS.items() if spec.adopts_better] == ["alternating", "lifted"]
    assert [m for m, spec in METHODS.items() if spec.qp_solver] == ["alternating"]
    assert {"CLARABEL", "OSQP"} <= set(installed_qp_solvers()) <= set(QP_SOLVERS)
    assert METHODS["slsqp"].solve_function().__name__ == "solve_slsqp"


@pytest.mark.slow
def test_the_public_api_imports_the_numerical_libraries_only_when_used():
    import subprocess
    import sys

    code = ("import sys, relaxfinger\n"
            "assert 'cvxpy' not in sys.modules and 'relaxfinger.pipeline' not in sys.modules\n"
            "assert relaxfinger.Status.OPTIMAL == 'optimal' and 'cvxpy' not in sys.modules\n"
            "relaxfinger.solve\n"
            "assert 'relaxfinger.pipeline' in sys.modules\n"
            "import importlib\n"
            "print(sorted(n for n in relaxfinger.__all__ if n != '__version__' and getattr(relaxfinger, n) is not\n"
            "             getattr(importlib.import_module(relaxfinger._WHERE[n]), n)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"  # every public name is its defining module's object
    import relaxfinger

    assert relaxfinger.Problem is relaxfinger.model.problem.Problem
    with pytest.raises(AttributeError, match="no attribute 'solver'"):
        relaxfinger.solver  # noqa: B018


# --------------------------------------------------------------------------- the stages of assemble_chunk, alone


def _raw_answer(method, problem):
    """A method's raw answer, as the pipeline runs it (real solvers, nothing checked yet)."""
    from relaxfinger.formulation.block import PostureBlock
    from relaxfinger.methods.workspace import Workspace
    from relaxfinger.pipeline import run_method

    return run_method(method, PostureBlock.of(problem), problem.params, Options(), Workspace())


def test_check_and_certify_alone_bounds_the_answer_of_a_second_method():
    """The first stage on its own, for the alternation and the lifted method solved
    apart at seeded random postures and Table 2's: each checked point balances its load
    and keeps the Hill relation by the model written out above, each gap is within the
    tolerance, each method's proven bound lies below the other's cost, and the two
    costs agree. Without the certificate the stage checks only."""
    from relaxfinger.certificate.certify import GAP_TOLERANCE
    from relaxfinger.formulation.block import PostureBlock
    from relaxfinger.pipeline import check_and_certify

    for problem in (random_problem(6, seed=7), load_problem(TABLE2)):
        block = PostureBlock.of(problem)
        checked = {m: check_and_certify(problem, block, m, _raw_answer(m, problem), True)
                   for m in ("alternating", "lifted")}
        cost = {}
        for method, c in checked.items():
            p = c.point
            assert c.ok.all() and c.bounds is not None, method
            assert np.all(equilibrium_residual(problem.theta, problem.mext, p.force, p.beta) <= EQ_BOUND_NM)
            assert np.all(hill_residual(p.force, p.activation, p.strain) <= HILL_BOUND_N)
            cost[method] = cost_of(p.force, p.activation, p.strain)
            assert np.all((cost[method] - c.lower) / cost[method] <= GAP_TOLERANCE), method
        assert np.all(checked["alternating"].lower <= cost["lifted"] * (1 + 1e-12))
        assert np.all(checked["lifted"].lower <= cost["alternating"] * (1 + 1e-12))
        np.testing.assert_allclose(cost["alternating"], cost["lifted"], rtol=1e-6)
    plain = check_and_certify(problem, block, "lifted", _raw_answer("lifted", problem), False)
    assert plain.ok.all() and plain.bounds is None and np.isnan(plain.lower).all()


def test_identify_alone_against_the_model_written_out():
    """The second stage on its own, at the alternation's checked answer for Table 2's
    posture and at a copy of it without a point: the cost is the paper's, the neural
    activations give back the activations through the Manal-Buchanan map (both written
    out above), a β stands only where its muscle carries force and then lies in its
    interval; the posture without a point has neither cost, β nor interval."""
    import dataclasses

    from relaxfinger.formulation.block import PostureBlock
    from relaxfinger.model.point import MusclePoint
    from relaxfinger.pipeline import check_and_certify, identify

    one = load_problem(TABLE2)
    problem = problem_from_arrays("twice", np.tile(one.theta, (2, 1)), np.tile(one.mext, (2, 1)))
    raw = _raw_answer("alternating", problem)
    raw = dataclasses.replace(raw, point=MusclePoint.join([raw.point.rows([0]), MusclePoint.nan(1)]))
    block = PostureBlock.of(problem)
    checked = check_and_certify(problem, block, "alternating", raw, False)
    assert checked.ok.tolist() == [True, False]
    got = identify(problem, checked, block)
    p = checked.point.rows(0)
    F, a, eps, beta = p.force, p.activation, p.strain, p.beta
    assert got.cost[0] == pytest.approx(cost_of(F, a, eps), rel=1e-14)
    for i in range(6):
        assert activation_from_u(got.neural_activation[0, i], SHAPE_A[i]) == pytest.approx(a[i], abs=1e-12)
    for j, i in enumerate(BETA_COL):
        lo, hi = got.beta_interval[0, j]
        if F[i] > 1e-9 * FMAX[i]:
            assert got.beta[0, j] == beta[j] and lo - 1e-9 <= beta[j] <= hi + 1e-9
        else:
            assert np.isnan(got.beta[0, j])
    assert np.isnan(got.cost[1]) and np.isnan(got.beta[1]).all() and np.isnan(got.beta_interval[1]).all()


def test_diagnose_alone_tells_a_missing_point_from_a_load_out_of_reach():
    """The third stage on its own, where a method returned no point at two postures: the
    one whose load lies within the joint ranges written out above has failed, with the
    method's message; the one whose MCP load lies outside them is infeasible, its
    diagnosis naming MCP."""
    from relaxfinger.formulation.block import PostureBlock
    from relaxfinger.methods.base import RawSolution
    from relaxfinger.pipeline import check_and_certify, diagnose
    from relaxfinger.results import STATUSES, Status

    mext = np.array([[0.5e-3, 0.35e-3, 0.15e-3], [0.0, 0.0, 5.0]])
    problem = problem_from_arrays("no_point", np.tile(THETA_INF, (2, 1)), mext)
    ranges, _ = independent_joint_ranges(THETA_INF)
    within = (ranges[:, 0] <= -mext) & (-mext <= ranges[:, 1])
    assert within[0].all() and within[1].tolist() == [True, True, False]
    raw = RawSolution.without_point(2, "gave up")
    block = PostureBlock.of(problem)
    checked = check_and_certify(problem, block, "alternating", raw, True)
    assert not checked.ok.any() and checked.bounds is None
    verdicts = diagnose(problem, checked, raw.messages, block)
    assert [STATUSES[s] for s in verdicts.status] == [Status.FAILED, Status.INFEASIBLE]
    assert verdicts.message[0] == "the method returned no point: gave up"
    assert verdicts.diagnosis[0].checks_failed == ["equilibrium", "Hill relation", "bounds"]
    d = verdicts.diagnosis[1]
    assert d.kind == "infeasible" and verdicts.message[1] == d.message and "MCP" in d.message
    assert {j["joint"] for j in d.joints if not j["within_range"]} == {"MCP"}
