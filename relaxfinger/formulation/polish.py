"""Active-set Newton polish of the posture problem in (F, β), and its KKT certificate.

At a point (x, β) near the optimum (x = F/Fmax), the muscles at zero force and the β at
their bounds are held fixed; Newton's method on the remaining KKT equations

    φ_i'(x_i) + Fmax_i (M(β)ᵀ λ)_i = 0          (x_i > 0)
    λᵀ A_w[:, j] F_j = 0                        (β_j strictly inside its box, F_j > 0)
    M(β) diag(Fmax) x + M_ext = 0

converges quadratically, so the returned point balances the external moment to
rounding. Variables that leave their bounds are fixed there and Newton restarts (a
primal active-set method). :func:`kkt_violation` then checks the multiplier signs of
the fixed bounds against the lifted problem (docs/model.md §3): where they hold, the point is
a KKT point of the lifted problem, which is convex wherever φ is, so the point is its
global optimum. Everything is vectorised over postures; no solver calls.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..model.extensor import equilibrium_matrix
from ..model.muscle import POLISH_CAPACITY_MARGIN, invert_force, local_inversion, max_force_ratio
from ..model.params import BETA_COLUMNS, BETA_INDEX, Parameters
from ..model.point import posture_rows
from .block import PostureBlock


@dataclass
class PolishResult:
    """Polished points for n postures: ``x`` (n, 6) force ratios, ``beta`` (n, 4),
    ``lam`` (n, 3) multipliers of the equilibrium (per unit cost), ``eps`` (n, 6)
    strains; ``kkt`` (n,) where the certificate holds, ``violation`` (n,) its worst
    relative violation, ``balance`` (n,) the largest equilibrium residual (N·m);
    ``phi`` (n, 6) each muscle's reduced cost φ_i(x_i) by the exact inversion (the
    posture's cost is its row sum); ``activation`` (n, 6) that inversion's activations
    (NaN beyond a muscle's capacity; ``eps`` holds its strains where they are finite)."""

    x: np.ndarray
    beta: np.ndarray
    lam: np.ndarray
    eps: np.ndarray
    kkt: np.ndarray
    violation: np.ndarray
    balance: np.ndarray
    newton_iterations: int
    phi: np.ndarray
    activation: np.ndarray | None = None


def kkt_violation(block: PostureBlock, params: Parameters, x, beta, lam, dphi, *, cap=None, d2phi=None):
    """Worst violation of the lifted problem's KKT conditions at (x, β, λ), relative to
    the largest |φ'| of the posture; 0 at an exact KKT point. Shapes (n, …). With
    ``d2phi``, stationarity is judged only to the resolution of x itself: φ' moves by
    φ'' · 16 ulp(x) when x moves by its last bits, which near a muscle's capacity (φ''
    up to 1e11 at 1e-10 from it) is more than 1e-7 of φ'.

    In the lifted variables w_j = β_j F_j: stationarity in x_i for the muscles with
    force; for a muscle without force the reduced gradient must be ≥ 0 for every β_j
    in its box (the lifted cone allows any w_j ∈ [0, β_max F_j]); for β_j at 0 the
    derivative λᵀ A_w[:, j] F_j ≥ 0, at β_max ≤ 0, and = 0 inside."""
    fmax, beta_max, sel = params.fmax, params.beta_max, BETA_COLUMNS
    M = equilibrium_matrix(block.AF, block.Aw, beta)
    grad = dphi + fmax * np.einsum("pjm,pj->pm", M, lam)
    on = x > 0
    viol = np.abs(grad)
    if d2phi is not None:
        viol = np.maximum(viol - 16 * np.finfo(float).eps * x * np.abs(d2phi), 0.0)
    viol = np.where(on, viol, 0.0)
    if cap is not None:
        # Above capacity the point is not admissible. At or near it stationarity must
        # hold as anywhere: φ' grows without bound towards the capacity, so a cheaper
        # point lies between a force held at a hair below it and the capacity whenever
        # the gradient there is negative.
        viol = np.where(x > cap * (1 + POLISH_CAPACITY_MARGIN), np.inf, viol)
    # Muscles without force: the column at its best β against λ.
    g0 = dphi + fmax * np.einsum("pjm,pj->pm", block.AF, lam)
    awl = np.einsum("pjb,pj->pb", block.Aw, lam)  # (n, 4)
    g0[:, sel] += fmax[sel] * np.minimum(0.0, beta_max * awl)
    viol = np.maximum(viol, np.where(on, 0.0, np.maximum(-g0, 0.0)))
    d = awl * fmax[sel] * x[:, sel]
    lo = beta <= 0
    hi = beta >= beta_max
    vb = np.where(lo, np.maximum(-d, 0.0), np.where(hi, np.maximum(d, 0.0), np.abs(d)))
    vb = np.where(on[:, sel], vb, 0.0)
    scale = np.max(np.abs(dphi), axis=1)
    worst = np.maximum(viol.max(axis=1), vb.max(axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(scale > 0, worst / scale, np.where(worst > 0, np.inf, 0.0))


@dataclass
class _Scaled:
    """The polish's fixed data of n postures, per unit force ratio: ``AFd`` (n, 3, 6),
    ``Awd`` (n, 3, 4), ``mext`` (n, 3), ``bmax`` (n, 4), ``cap`` (n, 6) the capacities,
    ``xs`` (n,) the start's largest force ratio, ``balance_tol`` (n,) N·m."""

    AFd: np.ndarray
    Awd: np.ndarray
    mext: np.ndarray
    bmax: np.ndarray
    cap: np.ndarray
    xs: np.ndarray
    balance_tol: np.ndarray

    def rows(self, index) -> _Scaled:
        return posture_rows(self, index)


@dataclass
class _WorkingSet:
    """The polish's iterate of n postures: ``x`` (n, 6), ``om`` (n, 4) ω = β x, ``lam``
    (n, 3), ``eps`` (n, 6) the strains that start the Hill inversion, and the working set:
    forces at 0 (``zero``) or at capacity (``top``), ω at 0 (``w_lo``) or at β_max x
    (``w_hi``)."""

    x: np.ndarray
    om: np.ndarray
    lam: np.ndarray
    eps: np.ndarray
    zero: np.ndarray
    top: np.ndarray
    w_lo: np.ndarray
    w_hi: np.ndarray

    def rows(self, index) -> _WorkingSet:
        return posture_rows(self, index)

    def put(self, index, part: _WorkingSet) -> None:
        """Write ``part`` into the postures ``index``."""
        for f in fields(self):
            getattr(self, f.name)[index] = getattr(part, f.name)


def _lifted_system(data: _Scaled, ws: _WorkingSet, dphi, d2phi):
    """The KKT residual R and Jacobian K of the lifted problem in (x, ω, λ), ω_j = β_j x_j,
    for the current working set: forces at 0 or at capacity (``top``), ω_j at 0 (β_j = 0) or at β_max x_j
    (β_j = β_max, substituted into x_j's column). Rows of fixed variables are
    identities (their steps are 0). Shapes (n, 13) and (n, 13, 13)."""
    AFd, Awd, bmax, sel = data.AFd, data.Awd, data.bmax, BETA_COLUMNS
    n = ws.x.shape[0]
    idx6, idx4 = np.arange(6), np.arange(4)
    c = np.einsum("pjm,pm->pj", AFd, ws.x) + np.einsum("pjb,pb->pj", Awd, ws.om) + data.mext
    # Effective columns of x: with ω_j at its upper bound, x_j also moves ω_j.
    Gx = AFd.copy()
    Gx[:, :, sel] += np.where(ws.w_hi[:, None, :], bmax[:, None, :] * Awd, 0.0)
    free_w = ~(ws.w_lo | ws.w_hi | ws.zero[:, sel])
    K = np.zeros((n, 13, 13))
    R = np.zeros((n, 13))
    fixed = ws.zero | ws.top
    K[:, idx6, idx6] = np.where(fixed, 1.0, d2phi)
    K[:, :6, 10:] = np.where(fixed[:, :, None], 0.0, np.swapaxes(Gx, 1, 2))
    R[:, :6] = np.where(fixed, 0.0, dphi + np.einsum("pjm,pj->pm", Gx, ws.lam))
    awl = np.einsum("pjb,pj->pb", Awd, ws.lam)
    # ω has no curvature: a tiny proximal term keeps K regular where β is not
    # identifiable; along such a direction the step is long and the ratio test stops
    # it at the first bound, as in the simplex method.
    # (The scale of the moment arms, not of φ'', which grows without bound near a
    # muscle's capacity and would make the proximal term slow Newton down.)
    scale = np.maximum(np.abs(Gx).max(axis=(1, 2)), 4.0)[:, None]
    K[:, 6 + idx4, 6 + idx4] = np.where(free_w, 1e-12 * scale, 1.0)
    K[:, 6:10, 10:] = np.where(free_w[:, :, None], np.swapaxes(Awd, 1, 2), 0.0)
    R[:, 6:10] = np.where(free_w, awl, 0.0)
    K[:, 10:, :6] = np.where(fixed[:, None, :], 0.0, Gx)
    K[:, 10:, 6:10] = np.where(free_w[:, None, :], Awd, 0.0)
    R[:, 10:] = c
    # Where the free columns cannot span the three moments (a working set with too
    # many bounds, which a ratio test or a release then corrects), keep K regular.
    K[:, 10 + np.arange(3), 10 + np.arange(3)] = -1e-14 * scale
    return R, K, c, awl, free_w, Gx


def _ratio_step(data: _Scaled, ws: _WorkingSet, step, free_w):
    """Take the Newton ``step`` in (x, ω, λ) as far as the ratio test allows (the largest
    t ≤ 1 keeping 0 ≤ x ≤ capacity and 0 ≤ ω ≤ β_max x); the bound that stops it joins
    the working set. Updates ``ws``; returns where a bound stopped the step and where
    the step was negligible."""
    bmax, cap, sel = data.bmax, data.cap, BETA_COLUMNS
    x, om = ws.x, ws.om
    rows = np.arange(x.shape[0])
    fixed = ws.zero | ws.top
    dx, dw = step[:, :6], step[:, 6:10]
    dw = np.where(ws.w_hi, bmax * dx[:, sel], dw)  # substituted ω follow their x
    slack_hi = bmax * x[:, sel] - om
    dslack = bmax * dx[:, sel] - dw
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(~fixed & (dx < 0), -x / dx, np.inf)
        tlo = np.where(free_w & (dw < 0), -om / dw, np.inf)
        thi = np.where(free_w & (dslack < 0), -slack_hi / dslack, np.inf)
        tup = np.where(~fixed & (dx > 0), (cap - x) / dx, np.inf)
    ratios = np.maximum(np.concatenate([tx, tlo, thi, tup], axis=1), 0.0)
    k = np.argmin(ratios, axis=1)
    t = np.minimum(1.0, ratios[rows, k])
    blocked = t < 1.0
    x = x + t[:, None] * dx
    om = om + t[:, None] * dw
    ws.lam = ws.lam + t[:, None] * step[:, 10:]
    zero, top, w_lo, w_hi = ws.zero, ws.top, ws.w_lo, ws.w_hi
    for p in np.flatnonzero(blocked):
        kk = k[p]
        if kk < 6:
            zero[p, kk] = True
            x[p, kk] = 0.0
            if kk in BETA_INDEX:
                j = BETA_INDEX.index(kk)
                w_lo[p, j] = w_hi[p, j] = False
                om[p, j] = 0.0
        elif kk < 10:
            w_lo[p, kk - 6] = True
            om[p, kk - 6] = 0.0
        elif kk < 14:
            w_hi[p, kk - 10] = True
        else:
            top[p, kk - 14] = True
            x[p, kk - 14] = cap[p, kk - 14]
    x = np.where(zero, 0.0, np.where(top, cap, np.clip(x, 0.0, cap)))
    ws.x = x
    ws.om = np.where(w_hi, bmax * x[:, sel], np.where(w_lo | zero[:, sel], 0.0, np.clip(om, 0.0, bmax * x[:, sel])))
    small = ~blocked & (np.abs(dx).max(axis=1) <= 1e-14 * data.xs) & (np.abs(dw).max(axis=1) <= 1e-14 * data.xs)
    return blocked, small


def _release_or_finish(data: _Scaled, ws: _WorkingSet, at_fixed_point, dphi, awl, Gx):
    """At a Newton fixed point: release the bound whose multiplier is most wrong, or
    finish. Updates ``ws``; returns where the polish is done."""
    bmax, xs, sel = data.bmax, data.xs, BETA_COLUMNS
    x, om, lam = ws.x, ws.om, ws.lam
    zero, top, w_lo, w_hi = ws.zero, ws.top, ws.w_lo, ws.w_hi
    rows = np.arange(x.shape[0])
    scale = np.maximum(np.abs(dphi).max(axis=1), 1e-300)[:, None]
    g0 = dphi + np.einsum("pjm,pj->pm", data.AFd, lam)
    g0[:, sel] += np.minimum(0.0, bmax * awl)
    with np.errstate(over="ignore", invalid="ignore"):
        # At capacity the cost must not fall by lowering the force.
        g_top = dphi + np.einsum("pjm,pj->pm", Gx, lam)
        wrong = np.concatenate([np.where(zero, -g0, 0.0),
                                np.where(w_lo, -awl * x[:, sel], 0.0),
                                np.where(w_hi, awl * x[:, sel], 0.0),
                                np.where(top, g_top, 0.0)], axis=1) / scale
    worst = np.argmax(wrong, axis=1)
    release = at_fixed_point & (wrong[rows, worst] > 1e-10)
    for p in np.flatnonzero(release):
        kk = worst[p]
        if kk < 6:
            zero[p, kk] = False
            x[p, kk] = 1e-9 * xs[p]
            if kk in BETA_INDEX:
                j = BETA_INDEX.index(kk)
                # A muscle back in play takes the β bound that suits it.
                w_hi[p, j] = bool(awl[p, j] < 0)
                w_lo[p, j] = not w_hi[p, j]
                om[p, j] = bmax[p, j] * x[p, kk] if w_hi[p, j] else 0.0
        elif kk < 10:
            w_lo[p, kk - 6] = False
        elif kk < 14:
            w_hi[p, kk - 10] = False
        else:
            top[p, kk - 14] = False
    return at_fixed_point & ~release


def _polish_step(data: _Scaled, params: Parameters, ws: _WorkingSet):
    """One iteration of :func:`polish` on the open postures: a Newton step with ratio
    test, then at a Newton fixed point either a release or the end. Updates ``ws``
    (its own arrays); returns which postures are done."""
    e, a, phi, dphi, d2phi = local_inversion(ws.x, ws.eps, params)
    ws.eps = e
    R, K, c, awl, free_w, Gx = _lifted_system(data, ws, dphi, d2phi)
    step = -np.linalg.solve(K, R[..., None])[..., 0]
    _, small = _ratio_step(data, ws, step, free_w)
    at_fixed_point = small & (np.abs(c).max(axis=1) <= data.balance_tol)
    return _release_or_finish(data, ws, at_fixed_point, dphi, awl, Gx)


#: Postures polished at once (the Newton systems of a block are (POLISH_BLOCK, 13, 13)).
POLISH_BLOCK = 4096


def polish(block: PostureBlock, params: Parameters, x, beta, eps, *, tol_active: float = 1e-7,
           max_iterations: int = 100, lam=None) -> PolishResult:
    """Polish the n postures of ``block`` from approximate solutions ``x`` (n, 6)
    (F/Fmax) and ``beta`` (n, 4); ``eps`` (n, 6) starts the Hill inversion; ``lam``
    (n, 3), if given, the multipliers (else the least-squares ones of the muscles with
    force).

    A primal active-set Newton method on the lifted problem, where the constraints are
    linear and the cost convex wherever φ is: the working set (forces at 0, β at a
    bound) starts from the input's near-active bounds; a step that would cross a bound
    is shortened to it (ratio test) and that bound joins the working set; at a Newton
    fixed point the bound whose multiplier has the wrong sign by the most leaves it.

    Each posture is polished on its own (no step depends on the others), in blocks of
    :data:`POLISH_BLOCK` postures, so that the working memory stays bounded."""
    n = np.shape(x)[0]
    if n > POLISH_BLOCK:
        parts = []
        for k in range(0, n, POLISH_BLOCK):
            part = slice(k, k + POLISH_BLOCK)
            parts.append(polish(block.rows(part), params, x[part], beta[part], eps[part], tol_active=tol_active,
                                max_iterations=max_iterations, lam=None if lam is None else lam[part]))
        joined = {f: np.concatenate([getattr(q, f) for q in parts])
                  for f in ("x", "beta", "lam", "eps", "kkt", "violation", "balance", "phi", "activation")}
        return PolishResult(newton_iterations=max(q.newton_iterations for q in parts), **joined)
    data, ws, beta = _start(block, params, (x, beta, eps), lam, tol_active)
    done = np.zeros(n, dtype=bool)
    total = 0  # the iterations begun (the last one may find every posture done)
    while total < max_iterations:
        total += 1
        open_rows = np.flatnonzero(~done)
        if open_rows.size == 0:
            break
        # Work on the postures still open only.
        part = ws.rows(open_rows)
        done[open_rows] = _polish_step(data.rows(open_rows), params, part)
        ws.put(open_rows, part)
    return _certified(block, params, data, ws, beta, done, total)


def _start(block: PostureBlock, params: Parameters, start, lam, tol_active: float):
    """The polish's fixed data, its first iterate and working set from the ``start``
    (x, β, ε) and ``lam`` of :func:`polish`, and the start's β with the bounds in the
    working set made exact."""
    x, beta, eps = start
    bmax = np.broadcast_to(params.beta_max, beta.shape)
    sel = BETA_COLUMNS
    x = np.maximum(np.array(x, dtype=float), 0.0)
    beta = np.clip(np.array(beta, dtype=float), 0.0, bmax)
    eps = np.array(eps, dtype=float)
    xs = np.maximum(x.max(axis=1), 1e-300)
    # Capacity: the largest force ratio the Hill curve reaches, less a hair; the optimum
    # may lie within 1e-9 of it.
    cap = np.broadcast_to(max_force_ratio(params) * (1 - POLISH_CAPACITY_MARGIN), x.shape)
    x = np.minimum(x, cap)
    zero = x <= tol_active * xs[:, None]
    top = ~zero & (x >= cap * (1 - tol_active))
    x = np.where(top, cap, x)
    w_lo = (beta <= tol_active * bmax) & ~zero[:, sel]
    w_hi = (beta >= bmax * (1 - tol_active)) & ~zero[:, sel]
    x = np.where(zero, 0.0, x)
    beta = np.where(w_lo, 0.0, np.where(w_hi, bmax, beta))
    om = beta * x[:, sel]
    balance_tol = 1e-13 * np.maximum(np.abs(block.mext).max(axis=1), 1e-300)
    data = _Scaled(AFd=block.AFd, Awd=block.Awd, mext=block.mext, bmax=bmax, cap=cap, xs=xs,
                   balance_tol=balance_tol)
    # Least-squares multipliers from stationarity on the muscles with force.
    e, a, phi, dphi, d2phi = local_inversion(x, eps, params)
    if lam is None:
        G = np.where(~zero[:, None, :], equilibrium_matrix(data.AFd, data.Awd, beta), 0.0)
        lam = np.einsum("pij,pj->pi", np.linalg.pinv(np.swapaxes(G, 1, 2), rcond=1e-13), np.where(~zero, -dphi, 0.0))
    else:
        lam = np.array(lam, dtype=float)
    return data, _WorkingSet(x=x, om=om, lam=lam, eps=e, zero=zero, top=top, w_lo=w_lo, w_hi=w_hi), beta


def _certified(block: PostureBlock, params: Parameters, data: _Scaled, ws: _WorkingSet, beta, done, total: int):
    """The polish's answer at its last iterate ``ws`` (``beta``: the start's β, kept for
    the muscles left without force), with its KKT certificate."""
    x, sel, bmax = ws.x, BETA_COLUMNS, data.bmax
    with np.errstate(divide="ignore", invalid="ignore"):
        beta_new = np.where(x[:, sel] > 0, ws.om / x[:, sel], beta)
    beta = np.clip(np.where(ws.w_hi, bmax, np.where(ws.w_lo, 0.0, beta_new)), 0.0, bmax)
    # The certificate is checked against the model itself: the Newton's φ and φ' must be
    # those of the exact (global) inversion at every force, not of another local branch
    # of the inner problem. φ' to 1e-3 only: near the peak of f + fp it is the slope of
    # an ill-conditioned root (two evaluations agree to about 1e-6 at 1e-10 from the
    # capacity); a wrong branch differs at first order.
    e_loc, _, phi_loc, dphi_loc, d2phi_loc = local_inversion(x, ws.eps, params)
    exact = invert_force(x, params)
    same = np.all((np.abs(phi_loc - exact.phi) <= 1e-12 * np.maximum(1.0, exact.phi))
                  & (np.abs(dphi_loc - exact.dphi) <= 1e-3 * np.maximum(1.0, np.abs(exact.dphi))), axis=1)
    viol = kkt_violation(block, params, x, beta, ws.lam, dphi_loc, cap=max_force_ratio(params), d2phi=d2phi_loc)
    bal = np.abs(np.einsum("pjm,pm->pj", equilibrium_matrix(data.AFd, data.Awd, beta), x) + block.mext).max(axis=1)
    kkt = done & same & (viol <= 1e-7) & (bal <= 1e3 * data.balance_tol)
    e = np.where(exact.feasible, exact.strain, e_loc)
    return PolishResult(x=x, beta=beta, lam=ws.lam, eps=e, kkt=kkt, violation=viol, balance=bal,
                        newton_iterations=total, phi=exact.phi, activation=exact.activation)
