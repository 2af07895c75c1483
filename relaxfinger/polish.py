"""Active-set Newton polish of the posture problem in (F, β), and its KKT certificate.

At a point (x, β) near the optimum (x = F/Fmax), the muscles at zero force and the β at
their bounds are held fixed; Newton's method on the remaining KKT equations

    φ_i'(x_i) + Fmax_i (M(β)ᵀ λ)_i = 0          (x_i > 0)
    λᵀ A_w[:, j] F_j = 0                        (β_j strictly inside its box, F_j > 0)
    M(β) diag(Fmax) x + M_ext = 0

converges quadratically, so the returned point balances the external moment to
rounding. Variables that leave their bounds are fixed there and Newton restarts (a
primal active-set method). :func:`kkt_violation` then checks the multiplier signs of
the fixed bounds against the lifted problem (MODEL.md §3): where they hold, the point is
a KKT point of the lifted problem, which is convex wherever φ is, so the point is its
global optimum. Everything is vectorised over postures; no solver calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .muscle import local_inversion
from .params import BETA_INDEX, Parameters

_SEL = np.array(BETA_INDEX)


@dataclass
class PolishResult:
    """Polished points for n postures: ``x`` (n, 6) force ratios, ``beta`` (n, 4),
    ``lam`` (n, 3) multipliers of the equilibrium (per unit cost), ``eps`` (n, 6)
    strains; ``kkt`` (n,) where the certificate holds, ``violation`` (n,) its worst
    relative violation, ``balance`` (n,) the largest equilibrium residual (N·m)."""

    x: np.ndarray
    beta: np.ndarray
    lam: np.ndarray
    eps: np.ndarray
    kkt: np.ndarray
    violation: np.ndarray
    balance: np.ndarray
    newton_iterations: int


def _matrix(AF, Aw, beta):
    M = AF.copy()
    M[..., _SEL] += Aw * beta[..., None, :]
    return M


def kkt_violation(AF, Aw, mext, fmax, beta_max, x, beta, lam, dphi):
    """Worst violation of the lifted problem's KKT conditions at (x, β, λ), relative to
    the largest |φ'| of the posture; 0 at an exact KKT point. Shapes (n, …).

    In the lifted variables w_j = β_j F_j: stationarity in x_i for the muscles with
    force; for a muscle without force the reduced gradient must be ≥ 0 for every β_j
    in its box (the lifted cone allows any w_j ∈ [0, β_max F_j]); for β_j at 0 the
    derivative λᵀ A_w[:, j] F_j ≥ 0, at β_max ≤ 0, and = 0 inside."""
    M = _matrix(AF, Aw, beta)
    grad = dphi + fmax * np.einsum("pjm,pj->pm", M, lam)
    on = x > 0
    viol = np.where(on, np.abs(grad), 0.0)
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


def polish(AF, Aw, mext, params: Parameters, x, beta, eps, *, tol_active: float = 1e-7,
           max_newton: int = 25, max_rounds: int = 8) -> PolishResult:
    """Polish n postures from approximate solutions ``x`` (n, 6) (F/Fmax) and ``beta``
    (n, 4); ``eps`` (n, 6) starts the Hill inversion. ``AF`` (n, 3, 6) and ``Aw``
    (n, 3, 4) are the lifted matrices in N·m per N, ``mext`` (n, 3) N·m."""
    fmax = params.fmax
    bmax = np.broadcast_to(params.beta_max, beta.shape)
    n = x.shape[0]
    x = np.maximum(np.array(x, dtype=float), 0.0)
    beta = np.clip(np.array(beta, dtype=float), 0.0, bmax)
    eps = np.array(eps, dtype=float)
    xs = np.maximum(x.max(axis=1), 1e-300)
    zero = x <= tol_active * xs[:, None]
    at_lo = beta <= tol_active * bmax
    at_hi = beta >= bmax * (1 - tol_active)
    balance_tol = 1e-13 * np.maximum(np.abs(mext).max(axis=1), 1e-300)
    AFd = AF * fmax
    Awd = Aw * fmax[_SEL]
    lam = np.zeros((n, 3))
    total = 0
    idx6 = np.arange(6)
    idx4 = np.arange(4)
    for _round in range(max_rounds):
        x = np.where(zero, 0.0, x)
        beta = np.where(at_lo, 0.0, np.where(at_hi, bmax, beta))
        e, a, phi, dphi, d2phi = local_inversion(x, eps, params)
        eps = e
        # Least-squares multipliers from stationarity on the muscles with force.
        M = _matrix(AFd, Awd, beta)
        G = np.where(~zero[:, None, :], M, 0.0)  # (n, 3, 6)
        rhs = np.where(~zero, -dphi, 0.0)
        lam = np.einsum("pij,pj->pi", np.linalg.pinv(np.swapaxes(G, 1, 2), rcond=1e-13), rhs)
        fixed_b = at_lo | at_hi | zero[:, _SEL]
        converged = np.zeros(n, dtype=bool)
        for _ in range(max_newton):
            total += 1
            e, a, phi, dphi, d2phi = local_inversion(x, eps, params)
            eps = e
            M = _matrix(AFd, Awd, beta)
            c = np.einsum("pjm,pm->pj", M, x) + mext
            gx = dphi + np.einsum("pjm,pj->pm", M, lam)
            awl = np.einsum("pjb,pj->pb", Awd, lam)
            gb = awl * x[:, _SEL]
            K = np.zeros((n, 13, 13))
            R = np.zeros((n, 13))
            # x rows
            K[:, idx6, idx6] = np.where(zero, 1.0, d2phi)
            K[:, :6, 10:] = np.where(zero[:, :, None], 0.0, np.swapaxes(M, 1, 2))
            R[:, :6] = np.where(zero, 0.0, gx)
            # β rows
            colb = Awd * x[:, None, _SEL]  # (n, 3, 4): d c / d β_j
            K[:, 6 + idx4, 6 + idx4] = np.where(fixed_b, 1.0, 0.0)
            K[:, 6:10, 10:] = np.where(fixed_b[:, :, None], 0.0, np.swapaxes(colb, 1, 2))
            cross = np.where(fixed_b | zero[:, _SEL], 0.0, awl)
            K[:, _SEL, 6 + idx4] = cross
            K[:, 6 + idx4, _SEL] = cross
            R[:, 6:10] = np.where(fixed_b, 0.0, gb)
            # equilibrium rows
            K[:, 10:, :6] = np.where(zero[:, None, :], 0.0, M)
            K[:, 10:, 6:10] = np.where(fixed_b[:, None, :], 0.0, colb)
            R[:, 10:] = c
            # A tiny proximal term on the free β keeps K regular where β is not
            # identifiable (several β moving the same moments); it costs no accuracy
            # since those directions leave the cost unchanged.
            K[:, 6 + idx4, 6 + idx4] -= np.where(fixed_b, 0.0, 1e-13 * np.abs(K).max(axis=(1, 2))[:, None])
            # Likewise on λ where the muscles left free cannot span the three moments
            # (a wrong active set, corrected by the next round).
            K[:, 10 + np.arange(3), 10 + np.arange(3)] -= 1e-13 * np.abs(K).max(axis=(1, 2))[:, None]
            step = -np.linalg.solve(K, R[..., None])[..., 0]
            step = np.where(converged[:, None], 0.0, step)
            x = x + step[:, :6]
            beta = beta + step[:, 6:10]
            lam = lam + step[:, 10:]
            small = (np.abs(step[:, :6]).max(axis=1) <= 1e-15 * xs) & (np.abs(step[:, 6:10]).max(axis=1) <= 1e-13)
            converged |= small & (np.abs(c).max(axis=1) <= balance_tol)
            stuck = small & ~converged
            if np.all(converged | stuck):
                break
        # Active set: fix what left its bounds, release what has a wrong-signed multiplier.
        neg = ~zero & (x < 0)
        blo = ~fixed_b & (beta < 0)
        bhi = ~fixed_b & (beta > bmax)
        left = neg.any(axis=1) | blo.any(axis=1) | bhi.any(axis=1)
        zero |= neg
        at_lo |= blo
        at_hi |= bhi
        x = np.maximum(x, 0.0)
        beta = np.clip(beta, 0.0, bmax)
        e, a, phi, dphi, d2phi = local_inversion(x, eps, params)
        M = _matrix(AFd, Awd, beta)
        grad = dphi + np.einsum("pjm,pj->pm", M, lam)
        scale = np.maximum(np.abs(dphi).max(axis=1), 1e-300)[:, None]
        g0 = dphi + np.einsum("pjm,pj->pm", AFd, lam)
        awl = np.einsum("pjb,pj->pb", Awd, lam)
        g0[:, _SEL] += np.minimum(0.0, bmax * awl)
        release_x = zero & (g0 < -1e-9 * scale) & ~left[:, None]
        d = awl * x[:, _SEL]
        release_lo = at_lo & ~zero[:, _SEL] & (d < -1e-9 * scale) & ~left[:, None]
        release_hi = at_hi & ~zero[:, _SEL] & (d > 1e-9 * scale) & ~left[:, None]
        if not (left.any() or release_x.any() or release_lo.any() or release_hi.any()) and np.all(converged):
            break
        x = np.where(release_x, 1e-3 * xs[:, None], x)
        zero &= ~release_x
        at_lo &= ~release_lo
        at_hi &= ~release_hi
        # A released zero-force muscle takes its best β.
        if release_x.any():
            want_hi = (bmax * awl) < 0
            rel_b = release_x[:, _SEL]
            at_hi = np.where(rel_b, want_hi, at_hi)
            at_lo = np.where(rel_b, ~want_hi, at_lo)
        if np.all(converged) and not (left.any() or release_x.any() or release_lo.any() or release_hi.any()):
            break
    x = np.where(zero, 0.0, np.maximum(x, 0.0))
    beta = np.clip(beta, 0.0, bmax)
    e, a, phi, dphi, d2phi = local_inversion(x, eps, params)
    viol = kkt_violation(AFd / fmax, Awd / fmax[_SEL], mext, fmax, bmax, x, beta, lam, dphi)
    bal = np.abs(np.einsum("pjm,pm->pj", _matrix(AFd, Awd, beta), x) + mext).max(axis=1)
    kkt = converged & (viol <= 1e-7) & (bal <= 1e3 * balance_tol)
    return PolishResult(x=x, beta=beta, lam=lam, eps=e, kkt=kkt, violation=viol, balance=bal, newton_iterations=total)
