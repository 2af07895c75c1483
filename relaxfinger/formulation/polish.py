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

from dataclasses import dataclass

import numpy as np

from ..model.muscle import invert_force, local_inversion, max_force_ratio
from ..model.params import BETA_INDEX, Parameters

_SEL = np.array(BETA_INDEX)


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


def _matrix(AF, Aw, beta):
    M = AF.copy()
    M[..., _SEL] += Aw * beta[..., None, :]
    return M


def kkt_violation(AF, Aw, mext, fmax, beta_max, x, beta, lam, dphi, cap=None, d2phi=None):
    """Worst violation of the lifted problem's KKT conditions at (x, β, λ), relative to
    the largest |φ'| of the posture; 0 at an exact KKT point. Shapes (n, …). With
    ``d2phi``, stationarity is judged only to the resolution of x itself: φ' moves by
    φ'' · 16 ulp(x) when x moves by its last bits, which near a muscle's capacity (φ''
    up to 1e11 at 1e-10 from it) is more than 1e-7 of φ'.

    In the lifted variables w_j = β_j F_j: stationarity in x_i for the muscles with
    force; for a muscle without force the reduced gradient must be ≥ 0 for every β_j
    in its box (the lifted cone allows any w_j ∈ [0, β_max F_j]); for β_j at 0 the
    derivative λᵀ A_w[:, j] F_j ≥ 0, at β_max ≤ 0, and = 0 inside."""
    M = _matrix(AF, Aw, beta)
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
        viol = np.where(x > cap * (1 + 1e-12), np.inf, viol)
    # Muscles without force: the column at its best β against λ.
    g0 = dphi + fmax * np.einsum("pjm,pj->pm", AF, lam)
    awl = np.einsum("pjb,pj->pb", Aw, lam)  # (n, 4)
    g0[:, _SEL] += fmax[_SEL] * np.minimum(0.0, beta_max * awl)
    viol = np.maximum(viol, np.where(on, 0.0, np.maximum(-g0, 0.0)))
    d = awl * fmax[_SEL] * x[:, _SEL]
    lo = beta <= 0
    hi = beta >= beta_max
    vb = np.where(lo, np.maximum(-d, 0.0), np.where(hi, np.maximum(d, 0.0), np.abs(d)))
    vb = np.where(on[:, _SEL], vb, 0.0)
    scale = np.max(np.abs(dphi), axis=1)
    worst = np.maximum(viol.max(axis=1), vb.max(axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(scale > 0, worst / scale, np.where(worst > 0, np.inf, 0.0))


def _lifted_system(AFd, Awd, mext, x, om, lam, dphi, d2phi, zero, top, w_lo, w_hi, bmax):
    """The KKT residual R and Jacobian K of the lifted problem in (x, ω, λ), ω_j = β_j x_j,
    for the current working set: forces at 0 or at capacity (``top``), ω_j at 0 (β_j = 0) or at β_max x_j
    (β_j = β_max, substituted into x_j's column). Rows of fixed variables are
    identities (their steps are 0). Shapes (n, 13) and (n, 13, 13)."""
    n = x.shape[0]
    idx6, idx4 = np.arange(6), np.arange(4)
    c = np.einsum("pjm,pm->pj", AFd, x) + np.einsum("pjb,pb->pj", Awd, om) + mext
    # Effective columns of x: with ω_j at its upper bound, x_j also moves ω_j.
    Gx = AFd.copy()
    Gx[:, :, _SEL] += np.where(w_hi[:, None, :], bmax[:, None, :] * Awd, 0.0)
    free_w = ~(w_lo | w_hi | zero[:, _SEL])
    K = np.zeros((n, 13, 13))
    R = np.zeros((n, 13))
    fixed = zero | top
    K[:, idx6, idx6] = np.where(fixed, 1.0, d2phi)
    K[:, :6, 10:] = np.where(fixed[:, :, None], 0.0, np.swapaxes(Gx, 1, 2))
    R[:, :6] = np.where(fixed, 0.0, dphi + np.einsum("pjm,pj->pm", Gx, lam))
    awl = np.einsum("pjb,pj->pb", Awd, lam)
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


def _polish_step(AFd, Awd, mext, params, bmax, cap, xs, balance_tol, x, om, lam, eps, zero, top, w_lo, w_hi):
    """One iteration of :func:`polish` on the open postures: a Newton step with ratio
    test, then at a Newton fixed point either a release or the end. Returns the new
    state and which postures are done."""
    n = x.shape[0]
    rows = np.arange(n)
    done = np.zeros(n, dtype=bool)
    x, om, lam, eps = x.copy(), om.copy(), lam.copy(), eps.copy()
    zero, top, w_lo, w_hi = zero.copy(), top.copy(), w_lo.copy(), w_hi.copy()
    fixed = zero | top
    e, a, phi, dphi, d2phi = local_inversion(x, eps, params)
    eps = e
    R, K, c, awl, free_w, Gx = _lifted_system(AFd, Awd, mext, x, om, lam, dphi, d2phi, zero, top, w_lo, w_hi, bmax)
    step = -np.linalg.solve(K, R[..., None])[..., 0]
    dx, dw = step[:, :6], step[:, 6:10]
    dw = np.where(w_hi, bmax * dx[:, _SEL], dw)  # substituted ω follow their x
    # Ratio test: the largest t ≤ 1 keeping x ≥ 0 and 0 ≤ ω ≤ β_max x.
    slack_hi = bmax * x[:, _SEL] - om
    dslack = bmax * dx[:, _SEL] - dw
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
    lam = lam + t[:, None] * step[:, 10:]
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
    om = np.where(w_hi, bmax * x[:, _SEL], np.where(w_lo | zero[:, _SEL], 0.0, np.clip(om, 0.0, bmax * x[:, _SEL])))
    small = ~blocked & (np.abs(dx).max(axis=1) <= 1e-14 * xs) & (np.abs(dw).max(axis=1) <= 1e-14 * xs)
    at_fixed_point = small & (np.abs(c).max(axis=1) <= balance_tol)
    # At a Newton fixed point: release the bound whose multiplier is most wrong, or
    # finish.
    scale = np.maximum(np.abs(dphi).max(axis=1), 1e-300)[:, None]
    g0 = dphi + np.einsum("pjm,pj->pm", AFd, lam)
    g0[:, _SEL] += np.minimum(0.0, bmax * awl)
    with np.errstate(over="ignore", invalid="ignore"):
        # At capacity the cost must not fall by lowering the force.
        g_top = dphi + np.einsum("pjm,pj->pm", Gx, lam)
        wrong = np.concatenate([np.where(zero, -g0, 0.0),
                                np.where(w_lo, -awl * x[:, _SEL], 0.0),
                                np.where(w_hi, awl * x[:, _SEL], 0.0),
                                np.where(top, g_top, 0.0)], axis=1) / scale
    worst = np.argmax(wrong, axis=1)
    release = at_fixed_point & (wrong[rows, worst] > 1e-10)
    done |= at_fixed_point & ~release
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
    return x, om, lam, eps, zero, top, w_lo, w_hi, done


#: Postures polished at once (the Newton systems of a block are (POLISH_BLOCK, 13, 13)).
POLISH_BLOCK = 4096


def polish(AF, Aw, mext, params: Parameters, x, beta, eps, *, tol_active: float = 1e-7,
           max_iterations: int = 100, lam=None) -> PolishResult:
    """Polish n postures from approximate solutions ``x`` (n, 6) (F/Fmax) and ``beta``
    (n, 4); ``eps`` (n, 6) starts the Hill inversion; ``lam`` (n, 3), if given, the
    multipliers (else the least-squares ones of the muscles with force). ``AF`` (n, 3, 6) and ``Aw``
    (n, 3, 4) are the lifted matrices in N·m per N, ``mext`` (n, 3) N·m.

    A primal active-set Newton method on the lifted problem, where the constraints are
    linear and the cost convex wherever φ is: the working set (forces at 0, β at a
    bound) starts from the input's near-active bounds; a step that would cross a bound
    is shortened to it (ratio test) and that bound joins the working set; at a Newton
    fixed point the bound whose multiplier has the wrong sign by the most leaves it.

    Each posture is polished on its own (no step depends on the others), in blocks of
    :data:`POLISH_BLOCK` postures, so that the working memory stays bounded."""
    n = np.shape(x)[0]
    if n > POLISH_BLOCK:
        parts = [polish(AF[k:k + POLISH_BLOCK], Aw[k:k + POLISH_BLOCK], mext[k:k + POLISH_BLOCK], params,
                        x[k:k + POLISH_BLOCK], beta[k:k + POLISH_BLOCK], eps[k:k + POLISH_BLOCK],
                        tol_active=tol_active, max_iterations=max_iterations,
                        lam=None if lam is None else lam[k:k + POLISH_BLOCK]) for k in range(0, n, POLISH_BLOCK)]
        fields = {f: np.concatenate([getattr(q, f) for q in parts])
                  for f in ("x", "beta", "lam", "eps", "kkt", "violation", "balance", "phi", "activation")}
        return PolishResult(newton_iterations=max(q.newton_iterations for q in parts), **fields)
    fmax = params.fmax
    bmax = np.broadcast_to(params.beta_max, beta.shape)
    n = x.shape[0]
    x = np.maximum(np.array(x, dtype=float), 0.0)
    beta = np.clip(np.array(beta, dtype=float), 0.0, bmax)
    eps = np.array(eps, dtype=float)
    xs = np.maximum(x.max(axis=1), 1e-300)
    # Capacity: the largest force ratio the Hill curve reaches, less a hair (at the
    # capacity itself φ' is infinite); the optimum may lie within 1e-9 of it.
    cap = np.broadcast_to(max_force_ratio(params) * (1 - 1e-12), x.shape)
    x = np.minimum(x, cap)
    zero = x <= tol_active * xs[:, None]
    top = ~zero & (x >= cap * (1 - tol_active))
    x = np.where(top, cap, x)
    w_lo = (beta <= tol_active * bmax) & ~zero[:, _SEL]
    w_hi = (beta >= bmax * (1 - tol_active)) & ~zero[:, _SEL]
    x = np.where(zero, 0.0, x)
    beta = np.where(w_lo, 0.0, np.where(w_hi, bmax, beta))
    om = beta * x[:, _SEL]
    balance_tol = 1e-13 * np.maximum(np.abs(mext).max(axis=1), 1e-300)
    AFd = AF * fmax
    Awd = Aw * fmax[_SEL]
    # Least-squares multipliers from stationarity on the muscles with force.
    e, a, phi, dphi, d2phi = local_inversion(x, eps, params)
    eps = e
    if lam is None:
        G = np.where(~zero[:, None, :], _matrix(AFd, Awd, beta), 0.0)
        lam = np.einsum("pij,pj->pi", np.linalg.pinv(np.swapaxes(G, 1, 2), rcond=1e-13), np.where(~zero, -dphi, 0.0))
    else:
        lam = np.array(lam, dtype=float)
    done = np.zeros(n, dtype=bool)
    total = 0
    full = (x, om, lam, eps, zero, top, w_lo, w_hi)
    for total in range(1, max_iterations + 1):
        I = np.flatnonzero(~done)
        if I.size == 0:
            break
        # Work on the postures still open only.
        x, om, lam, eps, zero, top, w_lo, w_hi = (v[I] for v in full)
        res = _polish_step(AFd[I], Awd[I], mext[I], params, bmax[I], cap[I], xs[I], balance_tol[I],
                           x, om, lam, eps, zero, top, w_lo, w_hi)
        for whole, part in zip(full, res[:-1]):
            whole[I] = part
        done[I] = res[-1]
    x, om, lam, eps, zero, top, w_lo, w_hi = full
    with np.errstate(divide="ignore", invalid="ignore"):
        beta_new = np.where(x[:, _SEL] > 0, om / x[:, _SEL], beta)
    beta = np.clip(np.where(w_hi, bmax, np.where(w_lo, 0.0, beta_new)), 0.0, bmax)
    # The certificate is checked against the model itself: the Newton's φ and φ' must be
    # those of the exact (global) inversion at every force, not of another local branch
    # of the inner problem. φ' to 1e-3 only: near the peak of f + fp it is the slope of
    # an ill-conditioned root (two evaluations agree to about 1e-6 at 1e-10 from the
    # capacity); a wrong branch differs at first order.
    e_loc, _, phi_loc, dphi_loc, d2phi_loc = local_inversion(x, eps, params)
    exact = invert_force(x, params)
    same = np.all((np.abs(phi_loc - exact.phi) <= 1e-12 * np.maximum(1.0, exact.phi))
                  & (np.abs(dphi_loc - exact.dphi) <= 1e-3 * np.maximum(1.0, np.abs(exact.dphi))), axis=1)
    viol = kkt_violation(AF, Aw, mext, fmax, bmax, x, beta, lam, dphi_loc, cap=max_force_ratio(params),
                         d2phi=d2phi_loc)
    bal = np.abs(np.einsum("pjm,pm->pj", _matrix(AFd, Awd, beta), x) + mext).max(axis=1)
    kkt = done & same & (viol <= 1e-7) & (bal <= 1e3 * balance_tol)
    e = np.where(exact.feasible, exact.strain, e_loc)
    return PolishResult(x=x, beta=beta, lam=lam, eps=e, kkt=kkt, violation=viol, balance=bal, newton_iterations=total,
                        phi=exact.phi, activation=exact.activation)
