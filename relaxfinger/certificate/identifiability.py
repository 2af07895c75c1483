"""How well the extensor-mechanism coefficients β are determined (docs/model.md §2-3).

The optimal forces F are unique (the cost depends on F only and is strictly convex in
the lifted variables), but β need not be: at fixed F every β with

    0 ≤ β ≤ β_max   and   A_F F + A_w (β ∘ F[BETA_INDEX]) + M_ext = 0

is optimal. The MCP row of A_w is zero, so only the DIP and PIP rows constrain β: the
set is the polytope {β in the box : B β = b}, with B (2×4) the DIP and PIP rows of
A_w diag(F[BETA_INDEX]) (N·m per unit β) and b = −(A_F F + M_ext)[DIP, PIP] (N·m).
:func:`beta_intervals` gives, per posture and per β_j, the range of β_j over that set;
:func:`beta_identified` says which β are pinned down.

Method (pure numpy, vectorised over postures, no solver): the extremes of a linear
function over a bounded polytope are attained at its vertices. At a vertex the
coordinates that are not at a bound form a set K whose columns B_K are linearly
independent, so |K| ≤ rank B ≤ 2, and β_K is the unique solution of
B_K β_K = b − B β_fixed. All 11 choices of K with |K| ≤ 2 and all bound combinations of
the other coordinates (72 candidates) are solved by pseudo-inverse and kept if they
satisfy the equations and the box within ``tol``; a superset of the vertices is
enumerated, which does not change the extremes. Rank-deficient B needs no special
case: a β muscle with zero force has a zero column, its β is never constrained and its
interval is exactly [0, β_max]; with no force in any β muscle every β gets [0, β_max].

Unbalanced forces. If F does not balance the load exactly, the set can be empty. Then
the function *projects*: it uses the set of β of least residual,
{β in the box : B β = p}, with p the point of the zonotope B·box nearest b in the
Euclidean norm of the (DIP, PIP) moments in N·m (p is unique, so this set is again a
polytope of the same kind; it is found from the 32 edges of the box, whose images cover
the zonotope's boundary). Such postures are flagged: ``balanced`` is False in the
:class:`BalanceInfo` returned with ``return_info=True``, and a :class:`RuntimeWarning`
is issued when ``return_info`` is False. With ``unbalanced="nan"`` their intervals are
NaN instead. The MCP row does not involve β; its imbalance is reported, not used.

Tolerances are relative: the equations are divided by the posture's moment scale
s = max over DIP, PIP of (Σ_m |A_F F|_m + Σ_j |B_j| β_max,j + |M_ext|) (N·m), and a
candidate is kept when its scaled residual is ≤ ``tol`` and it lies within
``tol``·β_max of the box (then it is clipped into the box).
"""

from __future__ import annotations

import warnings
from itertools import combinations, product
from typing import NamedTuple

import numpy as np

from ..formulation.block import PostureBlock
from ..model.params import BETA_COLUMNS, BETA_INDEX, DEFAULT, Parameters

__all__ = ["BalanceInfo", "beta_intervals", "beta_identified"]

_NB = len(BETA_INDEX)


class BalanceInfo(NamedTuple):
    """Per-posture balance diagnostics of :func:`beta_intervals` (shapes (...,))."""

    #: True where the β set is non-empty (F balances the load within ``tol``).
    balanced: np.ndarray
    #: Least Euclidean norm of the DIP, PIP moment imbalance over the β box, N·m (0 when balanced).
    residual: np.ndarray
    #: |MCP moment imbalance| (A_F F + M_ext)_MCP, N·m; β cannot change it.
    mcp_residual: np.ndarray
    #: The moment scale s that ``tol`` is relative to, N·m.
    scale: np.ndarray


def _vertex_combos():
    """For each free set K (|K| ≤ 2): the bound fractions (0 or 1) of all combinations of
    the fixed coordinates, shape (2^(4-|K|), 4), zero in the free columns."""
    out = []
    for k in range(3):
        for K in combinations(range(_NB), k):
            fixed = [j for j in range(_NB) if j not in K]
            rows = []
            for bits in product((0.0, 1.0), repeat=len(fixed)):
                v = np.zeros(_NB)
                v[fixed] = bits
                rows.append(v)
            out.append((list(K), np.array(rows)))
    return out


def _box_edges():
    """The 32 edges of the 4-box as bound fractions of their two ends, each (32, 4)."""
    v0, v1 = [], []
    for j in range(_NB):
        others = [i for i in range(_NB) if i != j]
        for bits in product((0.0, 1.0), repeat=_NB - 1):
            a = np.zeros(_NB)
            a[others] = bits
            b = a.copy()
            b[j] = 1.0
            v0.append(a)
            v1.append(b)
    return np.array(v0), np.array(v1)


_COMBOS = _vertex_combos()
_EDGE0, _EDGE1 = _box_edges()


def _pinv_small(M):
    """The pseudo-inverse (rcond 1e-12) of each (2, k) matrix of ``M`` (n, 2, k), k ≤ 2, in
    closed form: a column's is its transpose over its squared norm, a well-conditioned
    2×2's its inverse (σ_min > 1e-9 σ_max), a rank-one one's its transpose over its
    squared Frobenius norm; the few between by SVD."""
    if M.shape[2] == 1:
        nn = np.einsum("nik,nik->nk", M, M)[:, :, None]
        return np.where(nn > 0, np.swapaxes(M, 1, 2) / np.where(nn > 0, nn, 1.0), 0.0)
    a, b, c, d = M[:, 0, 0], M[:, 0, 1], M[:, 1, 0], M[:, 1, 1]
    det = a * d - b * c
    fro = a * a + b * b + c * c + d * d
    # σ_min/σ_max from det = σ1 σ2 and fro = σ1² + σ2²: well conditioned when det² is not
    # small against fro² (σ2/σ1 > 1e-9 ⇔ det²/fro² > about 1e-18).
    good = det * det > 1e-18 * fro * fro
    inv = np.stack([np.stack([d, -b], axis=-1), np.stack([-c, a], axis=-1)], axis=1)
    P = inv / np.where(good, det, 1.0)[:, None, None]
    # Rank one to rounding (σ2/σ1 ≈ |det|/fro below 1e-14, so pinv drops σ2): M = σ1 u vᵀ
    # and its pseudo-inverse v uᵀ/σ1 = Mᵀ/fro (to σ2/σ1 relative); a zero matrix's is zero.
    # This is the common case (a β muscle without force has a zero column).
    rank_one = ~good & (det * det <= 1e-28 * fro * fro)
    if rank_one.any():
        P[rank_one] = np.swapaxes(M[rank_one], 1, 2) / np.where(fro[rank_one] > 0, fro[rank_one], 1.0)[:, None, None]
    rest = ~good & ~rank_one
    if rest.any():
        P[rest] = np.linalg.pinv(M[rest], rcond=1e-12)
    return P


def _extremes(B, b, u, tol, chunk: int = 2048):
    """:func:`_extremes_chunk` ``chunk`` postures at a time (its temporaries stay in cache)."""
    parts = [_extremes_chunk(B[s:s + chunk], b[s:s + chunk], u, tol) for s in range(0, B.shape[0], chunk)]
    if not parts:
        return np.full((0, _NB), np.inf), np.full((0, _NB), -np.inf), np.zeros(0, dtype=bool)
    return tuple(np.concatenate(v) for v in zip(*parts, strict=True))


def _extremes_chunk(B, b, u, tol):
    """Min and max of each β_j over {β in [0, u] : B β = b} by vertex enumeration.

    B (n, 2, 4), b (n, 2), u (4,). Returns lo, hi (n, 4) (inf / -inf where no candidate
    is feasible) and ``found`` (n,). The fixed coordinates of a candidate are at a bound
    (0 or u_j), so they enter the extremes through counts of the feasible candidates;
    only the free ones (at most two) are reduced over."""
    n = B.shape[0]
    lo = np.full((n, _NB), np.inf)
    hi = np.full((n, _NB), -np.inf)
    rows = [np.ascontiguousarray(B[:, i, :]) for i in range(2)]
    for K, frac in _COMBOS:
        # Residual rows (n, m) of the candidates with the free coordinates at zero …
        V = (frac * u).T
        r = [b[:, i, None] - rows[i] @ V for i in range(2)]
        if K:
            # … their free coordinates by the pseudo-inverse, and the residual after them.
            P = _pinv_small(B[:, :, K])
            free = [P[:, a, 0, None] * r[0] + P[:, a, 1, None] * r[1] for a in range(len(K))]
            r = [r[i] - sum(B[:, i, j, None] * free[a] for a, j in enumerate(K)) for i in range(2)]
        ok = np.maximum(np.abs(r[0]), np.abs(r[1])) <= tol
        for a, j in enumerate(K):
            ok &= (free[a] >= -tol * u[j]) & (free[a] <= u[j] * (1 + tol))
        for a, j in enumerate(K):
            v = np.clip(free[a], 0.0, u[j])
            lo[:, j] = np.minimum(lo[:, j], np.where(ok, v, np.inf).min(axis=1))
            hi[:, j] = np.maximum(hi[:, j], np.where(ok, v, -np.inf).max(axis=1))
        fixed = [j for j in range(_NB) if j not in K]
        okf = ok.astype(float)
        at_top = (okf @ frac[:, fixed]) > 0                          # a feasible one with β_j = u_j
        at_zero = (okf @ (1.0 - frac[:, fixed])) > 0                 # … with β_j = 0
        uf = u[fixed]
        lo[:, fixed] = np.minimum(lo[:, fixed], np.where(at_zero, 0.0, np.where(at_top, uf, np.inf)))
        hi[:, fixed] = np.maximum(hi[:, fixed], np.where(at_top, uf, np.where(at_zero, 0.0, -np.inf)))
    return lo, hi, np.isfinite(lo[:, 0])


def _project(B, b, u):
    """The point of the zonotope {B β : 0 ≤ β ≤ u} nearest b (Euclidean), for b outside it:
    the nearest point over the images of the box's 32 edges. Returns p (n, 2), dist (n,)."""
    P0 = np.einsum("nij,ej->nei", B, _EDGE0 * u)  # (n, 32, 2)
    D = np.einsum("nij,ej->nei", B, (_EDGE1 - _EDGE0) * u)
    dd = np.einsum("nei,nei->ne", D, D)
    t = np.einsum("nei,nei->ne", b[:, None, :] - P0, D) / np.where(dd > 0, dd, 1.0)
    t = np.clip(np.where(dd > 0, t, 0.0), 0.0, 1.0)
    pts = P0 + t[..., None] * D
    dist = np.linalg.norm(b[:, None, :] - pts, axis=-1)
    k = np.argmin(dist, axis=1)
    idx = np.arange(B.shape[0])
    return pts[idx, k], dist[idx, k]


def beta_intervals(block: PostureBlock, force, params: Parameters = DEFAULT, tol: float = 1e-9,
                   *, unbalanced: str = "project", return_info: bool = False):
    """Range of each β over the optimal set at fixed forces, per posture.

    Parameters
    ----------
    block : PostureBlock
        The postures: their lifted matrices ``AF`` (..., 3, 6), ``Aw`` (..., 3, 4), N·m
        per N, and external moments ``mext`` (..., 3) at [DIP, PIP, MCP], N·m, flexing
        positive (equilibrium is M(θ, β) F + M_ext = 0).
    force : array (..., 6)
        Muscle forces in :data:`~relaxfinger.model.params.MUSCLES` order, N (the optimum's F).
    params : Parameters
        Model parameters (``beta_max``; those the block was built with).
    tol : float
        Relative tolerance on the scaled equations and on the box (see module docstring).
    unbalanced : {"project", "nan"}
        What to do where no β balances F exactly (within ``tol``): use the β set of least
        residual (default), or return NaN intervals there.
    return_info : bool
        Also return a :class:`BalanceInfo`; otherwise projected postures raise a
        :class:`RuntimeWarning`.

    Returns
    -------
    intervals : array (..., 4, 2)
        ``[min, max]`` of β_j (dimensionless) for j in
        :data:`~relaxfinger.model.params.BETA_MUSCLES` order (EDC, LU, RI, UI); leading shape
        is the broadcast of the block's and the forces' leading shapes, e.g. (n, 4, 2) for n
        postures.
    info : BalanceInfo, only with ``return_info=True``.
    """
    if unbalanced not in ("project", "nan"):
        raise ValueError(f"unbalanced must be 'project' or 'nan', not {unbalanced!r}")
    AF, Aw = np.asarray(block.AF, dtype=float), np.asarray(block.Aw, dtype=float)
    F = np.asarray(force, dtype=float)
    mext = np.asarray(block.mext, dtype=float)
    if AF.shape[-2:] != (3, 6) or Aw.shape[-2:] != (3, 4) or F.shape[-1:] != (6,) or mext.shape[-1:] != (3,):
        raise ValueError("block.AF, block.Aw, force, block.mext must have shapes (..., 3, 6), (..., 3, 4), (..., 6), "
                         "(..., 3)")
    lead = np.broadcast_shapes(AF.shape[:-2], Aw.shape[:-2], F.shape[:-1], mext.shape[:-1])
    AF = np.broadcast_to(AF, lead + (3, 6)).reshape(-1, 3, 6)
    Aw = np.broadcast_to(Aw, lead + (3, 4)).reshape(-1, 3, 4)
    F = np.broadcast_to(F, lead + (6,)).reshape(-1, 6)
    mext = np.broadcast_to(mext, lead + (3,)).reshape(-1, 3)
    u = np.asarray(params.beta_max, dtype=float)
    Fsel = F[:, BETA_COLUMNS]
    B = Aw[:, :2, :] * Fsel[:, None, :]  # (n, 2, 4), N·m per unit β
    known = np.einsum("nij,nj->ni", AF, F) + mext  # (n, 3), N·m
    b = -known[:, :2]
    scale = np.max(np.abs(AF[:, :2] * F[:, None, :]).sum(-1) + np.abs(B) @ u + np.abs(mext[:, :2]), axis=1)
    scale = np.where(scale > 0, scale, 1.0)
    Bn, bn = B / scale[:, None, None], b / scale[:, None]

    lo, hi, found = _extremes(Bn, bn, u, tol)
    residual = np.zeros(len(F))
    bad = ~found
    if np.any(bad):
        p, dist = _project(Bn[bad], bn[bad], u)
        residual[bad] = dist * scale[bad]
        if unbalanced == "project":
            lo2, hi2, _ = _extremes(Bn[bad], p, u, max(tol, 1e-12))
            lo[bad], hi[bad] = lo2, hi2
        if not return_info:
            warnings.warn(
                f"beta_intervals: {int(bad.sum())} posture(s) not balanced by the forces "
                f"(largest DIP/PIP residual {residual.max():.3g} N·m); "
                + ("using the β of least residual" if unbalanced == "project" else "returning NaN"),
                RuntimeWarning, stacklevel=2)
    out = np.stack([lo, hi], axis=-1)
    out[~np.isfinite(out)] = np.nan
    if unbalanced == "nan":
        out[bad] = np.nan
    out = out.reshape(lead + (_NB, 2))
    if not return_info:
        return out
    info = BalanceInfo(found.reshape(lead), residual.reshape(lead),
                       np.abs(known[:, 2]).reshape(lead), scale.reshape(lead))
    return out, info


def beta_identified(intervals, atol: float) -> np.ndarray:
    """True where β_j is pinned down: interval width ``max − min`` below ``atol``
    (dimensionless, like β). ``intervals`` (..., 4, 2) from :func:`beta_intervals`;
    returns bool (..., 4); NaN intervals give False."""
    iv = np.asarray(intervals, dtype=float)
    width = iv[..., 1] - iv[..., 0]
    with np.errstate(invalid="ignore"):
        return np.asarray(width < atol)
