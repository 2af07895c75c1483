"""Proven lower bounds on a posture's global optimum (MODEL.md §3 and §8).

The posture problem in the lifted variables (x = F/Fmax, ω_j = β_j x_j) is

    minimise Σ_i φ_i(x_i)  subject to  A_F D x + A_w D ω + M_ext = 0,
                                        0 ≤ ω_j ≤ β_max,j x_j,  0 ≤ x_i ≤ cap_i

(D = diag(Fmax)). Weak duality needs no convexity: for any multipliers λ (N·m⁻¹ per unit
cost) and any under-estimator φ̌_i ≤ φ_i,

    LB(λ) = λᵀ M_ext + Σ_i min_{0 ≤ x ≤ cap_i} [ φ̌_i(x) + c_i(λ) x ],
    c_i = Fmax_i (A_Fᵀλ)_i + [i a β muscle] Fmax_i β_max,j min(0, (A_wᵀλ)_j),

is at most the global optimum (the ω part of the Lagrangian is minimised over its
interval in closed form). Here φ̌_i(x) = (1 + κ_i) x², with κ_i a proven lower bound on
ψ_i(r)/r² = min {a² + (ε/ε_max)²}/r² over every point of the Hill curve
(:func:`quadratic_floor`); then each 1-D minimum is in closed form and the bound is
exact arithmetic on a few numbers per posture. Evaluated at the multipliers of a
(near-)optimal point it is tight to O(r) where the muscles are far from capacity.
"""

from __future__ import annotations

import numpy as np

from .muscle import active_force_length, max_force_ratio, passive_force_length
from .params import BETA_INDEX, Parameters

_SEL = list(BETA_INDEX)
_FLOOR: dict = {}


def quadratic_floor(params: Parameters, ratio: float = 1.0 + 3e-4, smallest: float = 1e-10) -> np.ndarray:
    """κ_i (shape (6,)): a proven lower bound of (a² + (ε/ε_max)²) / (a f(ε) + fp(ε))² over
    all a ∈ [0, 1], |ε| ≤ ε_max with a f + fp > 0, so that φ_i(r) ≥ (1 + κ_i) r².

    For fixed ε the ratio is least at a* = f e²/fp (e = ε/ε_max) when 0 < a* ≤ 1, where it
    equals 1/(f² + (fp/e)²), and at a = 1 otherwise, where it is (1 + e²)/(f + fp)². On a
    cell [ε1, ε2] of a grid these are bounded below using that f falls away from ε = 0
    and fp(ε)/ε rises (fp is convex with fp(0) = 0) — so every cell gives a valid bound
    and the minimum over cells is one. The grid is geometric in |ε| (``ratio``), so the
    bound is within about 2(ratio − 1) of the true infimum. Cached per parameter set."""
    key = (tuple(params.ia), params.passive_b1, params.passive_b2, params.strain_max, ratio, smallest)
    if key in _FLOOR:
        return _FLOOR[key]
    em, b1, b2 = params.strain_max, params.passive_b1, params.passive_b2
    n = int(np.ceil(np.log(em / smallest) / np.log(ratio)))
    pos = em * ratio ** -np.arange(n + 1)[::-1]          # smallest … ε_max
    edges = np.concatenate([[0.0], pos])                # cells [edges[k], edges[k+1]]
    lo, hi = edges[:-1], edges[1:]
    ia = params.ia[:, None]
    f_lo = active_force_length(lo, ia)                  # f is largest at the cell's inner end
    p_hi = passive_force_length(hi, b1, b2)             # fp is largest at the outer end
    e_lo, e_hi = lo / em, hi / em
    # Branch a* ≤ 1: 1/(f² + (fp/e)²) with f ≤ f(ε1) and fp/e ≤ fp(ε2)/e2.
    bound_a = 1.0 / (f_lo**2 + (p_hi / e_hi) ** 2)
    # Branch a = 1: (1 + e²)/(f + fp)² with e ≥ e1, f ≤ f(ε1), fp ≤ fp(ε2).
    bound_b = (1.0 + e_lo**2) / (f_lo + p_hi) ** 2
    kappa = np.minimum(bound_a, bound_b).min(axis=1)
    # Negative strains (fp < 0): only a = 1 is relevant, (1 + e²)/(f + fp)² ≥ 1/(max f)² ≥ 1.
    kappa = np.minimum(kappa, 1.0)
    # Rounding of the few operations above: keep a relative margin.
    kappa = kappa * (1.0 - 1e-12)
    kappa.setflags(write=False)
    if len(_FLOOR) > 64:
        _FLOOR.clear()
    _FLOOR[key] = kappa
    return kappa


def dual_lower_bound(AF, Aw, mext, params: Parameters, lam, kappa=None) -> np.ndarray:
    """LB(λ) of the module doc for n postures: ``AF`` (n, 3, 6) and ``Aw`` (n, 3, 4) the
    lifted matrices (N·m per N), ``mext`` (n, 3) N·m, ``lam`` (n, 3) multipliers per unit
    cost (the polish's λ). Returns (n,) lower bounds of the paper's cost; valid for any
    finite λ (NaN λ gives −inf)."""
    kappa = quadratic_floor(params) if kappa is None else kappa
    fmax = params.fmax
    cap = max_force_ratio(params)
    lam = np.asarray(lam, dtype=float)
    c = fmax * np.einsum("pjm,pj->pm", AF, lam)
    awl = np.einsum("pjb,pj->pb", Aw, lam)
    c[:, _SEL] += fmax[_SEL] * params.beta_max * np.minimum(0.0, awl)
    q = 1.0 + kappa
    x = np.clip(-c / (2.0 * q), 0.0, cap)
    inner = q * x * x + c * x
    lb = np.einsum("pj,pj->p", lam, np.asarray(mext, dtype=float)) + inner.sum(axis=1)
    return np.where(np.all(np.isfinite(lam), axis=1), lb, -np.inf)


def stationarity_multipliers(AF, Aw, params: Parameters, force, beta, dphi) -> np.ndarray:
    """Multipliers λ (n, 3) that best satisfy stationarity, φ_i'(x_i) + Fmax_i (M(β)ᵀλ)_i
    = 0, on the muscles with force (least squares): the multipliers of an optimal point,
    where a point is optimal. ``dphi`` (n, 6) is φ' at the forces (from
    :func:`~relaxfinger.muscle.invert_force`); ``force`` (n, 6) N, ``beta`` (n, 4)."""
    x = np.asarray(force, dtype=float) / params.fmax
    b = np.nan_to_num(np.asarray(beta, dtype=float), nan=0.0)
    M = AF.copy()
    M[..., _SEL] += Aw * b[..., None, :]
    G = M * params.fmax  # (n, 3, 6)
    # Forces and β within a hair of their bounds count as at them: a local NLP solver
    # leaves silent muscles at 1e-12 rather than 0.
    on = x > 1e-7 * np.maximum(x.max(axis=-1, keepdims=True), 1e-300)
    rows_x = np.where(on[:, :, None], np.swapaxes(G, 1, 2), 0.0)  # (n, 6, 3)
    rhs_x = np.where(on, -np.nan_to_num(dphi), 0.0)
    # A β strictly inside its box with its muscle pulling: (A_wᵀλ)_j = 0.
    bmax = params.beta_max
    inside = on[:, _SEL] & (b > 1e-6 * bmax) & (b < bmax * (1 - 1e-6))
    scale = np.abs(rows_x).max(axis=(1, 2), keepdims=True) / np.maximum(np.abs(Aw).max(axis=(1, 2), keepdims=True), 1e-300)
    rows_b = np.where(inside[:, :, None], np.swapaxes(Aw, 1, 2) * scale, 0.0)  # (n, 4, 3)
    rows = np.concatenate([rows_x, rows_b], axis=1)
    rhs = np.concatenate([rhs_x, np.zeros(inside.shape)], axis=1)
    return np.einsum("pij,pj->pi", np.linalg.pinv(rows, rcond=1e-13), rhs)
