"""The convex relaxation of the lifted posture problem (docs/model.md §3 and §8), as one LP.

In the lifted variables x = F/Fmax and ω_j = β_j x_j the constraints are linear:

    A_F D x + A_w D ω + M_ext = 0,   0 ≤ ω_j ≤ β_max,j x_j,   lo_i ≤ x_i ≤ hi_i

(D = diag(Fmax)). Each φ_i is replaced by the piecewise-linear interpolant of its values
at ``K`` force ratios spread over [lo_i, hi_i]; writing x_i = Σ_k r_ik μ_ik with μ_i in
the simplex, the problem becomes the LP

    minimise Σ_ik φ_i(r_ik) μ_ik  over μ ≥ 0, ω ≥ 0

whose optimum is the minimum of the convex envelope of those samples — the lifted
problem convexified. It is not a proven bound by itself (the samples miss what lies
between them); it supplies the point and the multipliers λ that
:func:`relaxfinger.certificate.bounds.exact_dual_bound` turns into one. All postures are stacked
into one sparse LP for HiGHS (through scipy), which returns the duals.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.optimize import linprog

from ..model.muscle import invert_force, max_force_ratio
from ..model.params import BETA_COLUMNS, Parameters
from .block import PostureBlock
from .polish import PolishResult, polish

#: Samples of φ per muscle over its range, unless a caller asks for others.
SAMPLES = 33


@dataclass
class Relaxation:
    """The LP's answer for n postures: ``x`` (n, 6) force ratios and ``omega`` (n, 4)
    (ω = β x), ``lam`` (n, 3) the equilibrium multipliers in the sign convention of
    :mod:`relaxfinger.certificate.bounds` (NaN where the LP is infeasible), ``value`` (n,) the LP
    optimum, ``envelope_error`` (n, 6) φ_i(x_i) minus the interpolated cost at x_i (where
    the relaxation is loose), ``feasible`` (n,) where the LP was solved; ``status`` (n,)
    scipy's linprog status (0 solved, 1 iteration limit, 2 infeasible, 3 unbounded,
    4 numerical difficulties) and ``message`` (n,) HiGHS's words for it.

    Only status 2 proves the node empty (:attr:`empty`); any other failure leaves it
    unresolved: nothing is known about its points."""

    x: np.ndarray
    omega: np.ndarray
    lam: np.ndarray
    value: np.ndarray
    envelope_error: np.ndarray
    feasible: np.ndarray
    status: np.ndarray
    message: list

    @property
    def empty(self) -> np.ndarray:
        """Where HiGHS proved the LP infeasible: the box holds no feasible point (the
        LP's constraints are the lifted problem's, restricted to the box)."""
        return np.asarray(self.status) == 2

    @property
    def beta(self) -> np.ndarray:
        """β = ω / x of the LP's point (n, 4); 0 for a muscle without force (its β is free)."""
        xs = self.x[:, BETA_COLUMNS]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.nan_to_num(np.where(xs > 0, self.omega / xs, 0.0))


def _samples(params: Parameters, lo, hi, K: int):
    """Force ratios (n, 6, K) spread over [lo, hi] and φ there. Denser towards lo and
    hi's ends of the whole range is not needed: the polish and the exact bound take it
    from the LP's point."""
    t = np.linspace(0.0, 1.0, K)
    r = lo[..., None] + (hi - lo)[..., None] * t
    phi = invert_force(np.swapaxes(r, -1, -2), params).phi  # (n, K, 6)
    return r, np.swapaxes(phi, -1, -2)


def default_samples(params: Parameters, K: int):
    """The samples over each muscle's whole range [0, cap], computed once per parameter
    set (:meth:`~relaxfinger.model.params.Parameters.derived`; read-only)."""
    return params.derived(_whole_range_samples, K)


def _whole_range_samples(params: Parameters, K: int):
    return _samples(params, np.zeros(6), max_force_ratio(params), K)


def relax(block: PostureBlock, params: Parameters, lo=None, hi=None, K: int = SAMPLES,
          lp_options: dict | None = None) -> Relaxation:
    """Solve the LP of the module doc for the n postures of ``block`` at once (its
    matrices per unit force ratio and its loads); ``lo``, ``hi`` (n, 6) force-ratio bounds
    (default the whole range of each muscle, up to its capacity); ``lp_options`` are
    passed to HiGHS (scipy's linprog ``options``, e.g. ``maxiter``)."""
    AFd, Awd, mext = block.AFd, block.Awd, block.mext  # (n, 3, 6), (n, 3, 4) N·m per unit force ratio
    n = AFd.shape[0]
    if lo is None and hi is None:
        r1, p1 = default_samples(params, K)
        r = np.broadcast_to(r1, (n, 6, K))
        phi = np.broadcast_to(p1, (n, 6, K))
    else:
        cap = max_force_ratio(params)
        lo = np.zeros((n, 6)) if lo is None else np.asarray(lo, dtype=float)
        hi = np.broadcast_to(cap, (n, 6)) if hi is None else np.asarray(hi, dtype=float)
        r, phi = _samples(params, lo, hi, K)
    nv = 6 * K + 4                                   # μ (6K) then ω (4) per posture
    # Equilibrium rows: Σ_ik AFd[:, i] r_ik μ_ik + Awd ω = −M_ext.
    eq_mu = (AFd[:, :, :, None] * r[:, None, :, :]).reshape(n, 3, 6 * K)
    eq_block = np.concatenate([eq_mu, Awd], axis=2)  # (n, 3, nv)
    rows = (np.arange(n)[:, None, None] * 9 + np.arange(3)[None, :, None]) * np.ones((1, 1, nv))
    cols = (np.arange(n)[:, None, None] * nv + np.arange(nv)[None, None, :]) * np.ones((1, 3, 1))
    # Simplex rows: Σ_k μ_ik = 1.
    s_rows = (np.arange(n)[:, None, None] * 9 + 3 + np.arange(6)[None, :, None]) * np.ones((1, 1, K))
    s_cols = np.arange(n)[:, None, None] * nv + (np.arange(6)[:, None] * K + np.arange(K)[None, :])[None]
    A_eq = sparse.csr_matrix(
        (np.r_[eq_block.ravel(), np.ones(n * 6 * K)],
         (np.r_[rows.ravel(), s_rows.ravel()], np.r_[cols.ravel(), np.broadcast_to(s_cols, (n, 6, K)).ravel()])),
        shape=(9 * n, n * nv))
    b_eq = np.concatenate([-np.asarray(mext, dtype=float), np.ones((n, 6))], axis=1).ravel()
    # ω_j − β_max,j Σ_k r_jk μ_jk ≤ 0.
    bmax = params.beta_max
    u_rows = np.arange(n)[:, None] * 4 + np.arange(4)[None, :]
    mu_cols = np.arange(n)[:, None, None] * nv + (BETA_COLUMNS[:, None] * K + np.arange(K)[None, :])[None]
    w_cols = np.arange(n)[:, None] * nv + 6 * K + np.arange(4)[None, :]
    A_ub = sparse.csr_matrix(
        (np.r_[np.ones(n * 4), (-bmax[None, :, None] * r[:, BETA_COLUMNS, :]).ravel()],
         (np.r_[u_rows.ravel(), np.broadcast_to(u_rows[:, :, None], (n, 4, K)).ravel()],
          np.r_[w_cols.ravel(), np.broadcast_to(mu_cols, (n, 4, K)).ravel()])),
        shape=(4 * n, n * nv))
    cost = np.concatenate([phi.reshape(n, 6 * K), np.zeros((n, 4))], axis=1).ravel()
    res = linprog(cost, A_ub=A_ub, b_ub=np.zeros(4 * n), A_eq=A_eq, b_eq=b_eq, bounds=(0, None), method="highs",
                  options=lp_options)
    x = np.full((n, 6), np.nan)
    om = np.full((n, 4), np.nan)
    lam = np.full((n, 3), np.nan)
    value = np.full(n, np.nan)
    err = np.full((n, 6), np.nan)
    feasible = np.zeros(n, dtype=bool)
    status = np.full(n, res.status, dtype=int)
    message = [res.message] * n
    if res.status == 0:
        z = res.x.reshape(n, nv)
        mu = np.maximum(z[:, :6 * K].reshape(n, 6, K), 0.0)
        x = np.einsum("pik,pik->pi", mu, r)
        om = z[:, 6 * K:]
        # HiGHS's marginals are ∂(optimum)/∂b_eq; with b = −M_ext, λ = −marginal.
        lam = -res.eqlin.marginals.reshape(n, 9)[:, :3]
        value = np.einsum("pik,pik->p", mu, phi)
        err = invert_force(x, params).phi - np.einsum("pik,pik->pi", mu, phi)
        feasible[:] = True
    elif n > 1:
        # One posture the muscles cannot balance makes the stacked LP infeasible (and one
        # hard posture can stop it early): solve each posture on its own.
        for p in range(n):
            one = relax(block.rows(slice(p, p + 1)), params,
                        None if lo is None else lo[p:p + 1], None if hi is None else hi[p:p + 1], K, lp_options)
            x[p], om[p], lam[p], value[p], err[p], feasible[p], status[p], message[p] = (
                one.x[0], one.omega[0], one.lam[0], one.value[0], one.envelope_error[0], one.feasible[0],
                one.status[0], one.message[0])
    return Relaxation(x=x, omega=om, lam=lam, value=value, envelope_error=err, feasible=feasible,
                      status=status, message=message)


def polish_from_relaxation(block: PostureBlock, params: Parameters, lo=None, hi=None, *, K: int = SAMPLES,
                           max_iterations: int = 100, timings: dict | None = None, lp_options: dict | None = None):
    """The LP of :func:`relax` for the postures of ``block``, then the active-set polish
    of the exact problem from its point at the postures where the LP is feasible (the
    LP lands in the global optimum's basin; the polish makes the point a KKT point).
    Returns (Relaxation, PolishResult of the feasible postures in order, or None if
    there are none); adds the times of the two to ``timings["lp"]`` and
    ``timings["polish"]`` when given."""
    t0 = time.perf_counter()
    rl = relax(block, params, lo, hi, K=K, lp_options=lp_options)
    t1 = time.perf_counter()
    ok = rl.feasible
    pol: PolishResult | None = None
    if ok.any():
        pol = polish(block.rows(ok), params, rl.x[ok], rl.beta[ok], np.zeros_like(rl.x[ok]),
                     max_iterations=max_iterations)
    if timings is not None:
        timings["lp"] = timings.get("lp", 0.0) + t1 - t0
        timings["polish"] = timings.get("polish", 0.0) + time.perf_counter() - t1
    return rl, pol
