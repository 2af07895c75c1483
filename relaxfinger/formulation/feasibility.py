"""Can the muscles balance a load at all? Linear programs over the force capacities.

In the lifted variables (F, w = β∘F) the moments the muscles can make at a posture form a
polytope: A_F F + A_w w with 0 ≤ F ≤ capacity and 0 ≤ w ≤ β_max F (docs/model.md §3). A load
outside it cannot be balanced by any method; :func:`diagnose` says which joint's moment
is out of reach and the range the muscles can make there. :func:`feasibility_gaps` and
:func:`diagnose_all` do the same for many postures with one LP per chunk of postures
(the postures' LPs are independent, so their block-diagonal stack is solved at once).

The gap LPs see each posture's load at size 1: its moments, forces and slacks are
divided by its largest |moment| (:func:`load_scale`) and the gap multiplied back. The LP
is the same, but HiGHS's tolerances are absolute and it reads a number of 1e20 or more as
infinite, so a load of any finite size gets a finite gap with the same relative accuracy.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import sparse
from scipy.optimize import linprog

from ..model.muscle import max_force_ratio
from ..model.params import BETA_COLUMNS, BETA_INDEX, JOINTS, Parameters
from .block import PostureBlock

#: A load whose external moments are all at most this (N·m) is answered by zero forces:
#: it is the floor of the checks' equilibrium tolerance (certificate.check's
#: EQUILIBRIUM_TOL_NM), about 1e-12 of the moments the muscles can make (~1 N·m), so
#: zero forces balance it as well as the checks can tell, and no answer costs less than
#: their cost, 0. A solver given such a load would work on data twelve orders of
#: magnitude below its own tolerances (docs/method.md §7).
NEGLIGIBLE_LOAD_NM = 1e-12


def negligible_load(mext) -> np.ndarray:
    """Where a load ``mext`` (..., 3) N·m is at most :data:`NEGLIGIBLE_LOAD_NM` at every
    joint (zero included), shape (...)."""
    return np.max(np.abs(np.asarray(mext, dtype=float)), axis=-1) <= NEGLIGIBLE_LOAD_NM


def negligible_load_message(mext) -> str:
    """What a posture answered by zero forces for its negligible, nonzero load says."""
    return (f"the load (at most {float(np.max(np.abs(mext))):.1e} N·m) is below {NEGLIGIBLE_LOAD_NM:.0e} N·m, "
            "the resolution of the equilibrium check: zero forces balance it")


def _lp_data(one: PostureBlock, params: Parameters):
    A = np.hstack([one.AF, one.Aw])  # (3, 10)
    cap = params.fmax * max_force_ratio(params)
    # w_j − β_max_j F_j ≤ 0
    G = np.zeros((4, 10))
    for j, i in enumerate(BETA_INDEX):
        G[j, 6 + j] = 1.0
        G[j, i] = -params.beta_max[j]
    bounds = [(0.0, c) for c in cap] + [(0.0, None)] * 4
    return A, G, bounds


def joint_ranges(one: PostureBlock, params: Parameters) -> np.ndarray:
    """The least and largest moment (N·m) the muscles can make at each joint of one
    posture (a block without posture axis; so for every function here that takes
    ``one``), each joint on its own: shape (3, 2)."""
    A, G, bounds = _lp_data(one, params)
    out = np.zeros((3, 2))
    for j in range(3):
        for k, sign in enumerate((1.0, -1.0)):
            res = linprog(sign * A[j], A_ub=G, b_ub=np.zeros(4), bounds=bounds, method="highs")
            out[j, k] = sign * res.fun if res.status == 0 else np.nan
    return out


def load_scale(mext) -> np.ndarray:
    """What the gap LPs divide a posture's moments (N·m), forces and slacks by: its
    largest |moment|, 1 for no load; shape ``mext.shape[:-1]``."""
    size = np.max(np.abs(np.asarray(mext, dtype=float)), axis=-1)
    return np.where(size > 0, size, 1.0)


def _unscaled(scale, value):
    """A gap or slack of the scaled LP in N·m (inf past the largest float)."""
    with np.errstate(over="ignore"):
        return scale * value


def feasibility_gap(one: PostureBlock, params: Parameters):
    """The least total moment (N·m, summed over the joints) that must be added for the
    muscles to balance the posture's load ``one.mext``, and that slack per joint. 0 where
    the load is feasible."""
    A, G, bounds = _lp_data(one, params)
    mext = np.asarray(one.mext, dtype=float)
    scale = float(load_scale(mext))
    # A x + s⁺ − s⁻ = −mext, minimise Σ s⁺ + s⁻ (x and s in units of the load's size)
    A_eq = np.hstack([A, np.eye(3), -np.eye(3)])
    G_ub = np.hstack([G, np.zeros((4, 6))])
    c = np.concatenate([np.zeros(10), np.ones(6)])
    bounds = [(lo, hi if hi is None else hi / scale) for lo, hi in bounds]
    res = linprog(c, A_ub=G_ub, b_ub=np.zeros(4), A_eq=A_eq, b_eq=-mext / scale,
                  bounds=bounds + [(0.0, None)] * 6, method="highs")
    if res.status != 0:
        return np.nan, np.full(3, np.nan)
    s = res.x[10:13] - res.x[13:16]
    return float(_unscaled(scale, res.fun)), _unscaled(scale, s)


#: Postures per stacked LP, the feasibility LPs' and the lifted method's relaxation: the
#: LP's size, and HiGHS's memory, stay bounded for any number of postures, and HiGHS's
#: time per posture is flat from 256 postures to here and grows beyond (twice as long at
#: 1024 for the feasibility LP).
LP_CHUNK = 512


def joint_ranges_all(block: PostureBlock, params: Parameters) -> np.ndarray:
    """:func:`joint_ranges` of the n postures of ``block``, shape (n, 3, 2), in closed form:
    the polytope is a product over the muscles (F_i in [0, cap_i], its w_j in
    [0, β_max,j F_i]), so each joint's extreme moment takes every muscle at 0 or at its
    capacity, with its w at the end of its range that helps."""
    AF, Aw = block.AF, block.Aw
    cap = params.fmax * max_force_ratio(params)
    up, down = AF.copy(), AF.copy()  # (n, 3, 6): the best moment per newton of each muscle
    up[..., BETA_COLUMNS] += params.beta_max * np.maximum(Aw, 0.0)
    down[..., BETA_COLUMNS] += params.beta_max * np.minimum(Aw, 0.0)
    lo = np.einsum("pjm,m->pj", np.minimum(down, 0.0), cap)
    hi = np.einsum("pjm,m->pj", np.maximum(up, 0.0), cap)
    return np.stack([lo, hi], axis=-1)


def _stacked_gap_lp(block: PostureBlock, params: Parameters):
    """One LP for the feasibility gaps of n postures: the block-diagonal stack of
    :func:`feasibility_gap`'s LPs (variables F, w, s⁺, s⁻ per posture, each posture's in
    units of its load's size). Returns the (gap (n,), slack (n, 3)), or None if HiGHS did
    not solve it."""
    AF, Aw = block.AF, block.Aw
    n = AF.shape[0]
    mext = np.asarray(block.mext, dtype=float)
    scale = load_scale(mext)
    nv = 16
    block_eq = np.concatenate([AF, Aw, np.broadcast_to(np.eye(3), (n, 3, 3)),
                               np.broadcast_to(-np.eye(3), (n, 3, 3))], axis=2)  # (n, 3, 16)
    rows = np.arange(n)[:, None, None] * 3 + np.arange(3)[None, :, None]
    cols = np.arange(n)[:, None, None] * nv + np.arange(nv)[None, None, :]
    A_eq = sparse.csr_matrix((block_eq.ravel(), (np.broadcast_to(rows, block_eq.shape).ravel(),
                                                 np.broadcast_to(cols, block_eq.shape).ravel())), shape=(3 * n, nv * n))
    # w_j − β_max,j F_i ≤ 0 for the muscle i of each w_j.
    ub_rows = np.arange(4 * n).reshape(n, 4)
    base = np.arange(n)[:, None] * nv
    A_ub = sparse.csr_matrix(
        (np.r_[np.ones(4 * n), np.tile(-params.beta_max, n)],
         (np.r_[ub_rows.ravel(), ub_rows.ravel()],
          np.r_[(base + 6 + np.arange(4)).ravel(), (base + BETA_COLUMNS).ravel()])), shape=(4 * n, nv * n))
    cap = params.fmax * max_force_ratio(params)
    upper = np.concatenate([cap / scale[:, None], np.full((n, 10), np.inf)], axis=1).ravel()
    c = np.tile(np.r_[np.zeros(10), np.ones(6)], n)
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(4 * n), A_eq=A_eq, b_eq=-(mext / scale[:, None]).ravel(),
                  bounds=np.stack([np.zeros(nv * n), upper], axis=1), method="highs")
    if res.status != 0:
        return None
    z = res.x.reshape(n, nv)
    return _unscaled(scale, z[:, 10:].sum(axis=1)), _unscaled(scale[:, None], z[:, 10:13] - z[:, 13:16])


def feasibility_gaps(block: PostureBlock, params: Parameters, chunk: int = LP_CHUNK):
    """:func:`feasibility_gap` for the n postures of ``block``: (gap (n,), slack (n, 3)),
    one stacked LP per ``chunk`` postures (a chunk HiGHS does not solve falls back to one
    LP per posture)."""
    n = block.mext.shape[0]
    gap, slack = np.full(n, np.nan), np.full((n, 3), np.nan)
    for start in range(0, n, chunk):
        part = slice(start, min(start + chunk, n))
        out = _stacked_gap_lp(block.rows(part), params)
        if out is None:
            out = tuple(np.array(v) for v in zip(*(feasibility_gap(block.rows(k), params)
                                                    for k in range(part.start, part.stop)), strict=True))
        gap[part], slack[part] = out
    return gap, slack


def balanced(gap, mext) -> np.ndarray:
    """Where a feasibility gap (n,) says the muscles balance the load ``mext`` (n, 3):
    within 1e-9 of the load's size."""
    scale = np.maximum(np.max(np.abs(np.atleast_2d(mext)), axis=1), 1e-300)
    return np.isfinite(gap) & (gap <= 1e-9 * scale)


def unbalanced(gap, mext) -> np.ndarray:
    """Where a feasibility gap (n,) proves that the muscles cannot balance the load: a
    gap the LP found (not NaN, where HiGHS did not solve it) above 1e-9 of the load."""
    return ~np.isnan(gap) & ~balanced(gap, mext)


def diagnose(one: PostureBlock, params: Parameters) -> dict | None:
    """None where the muscles can balance the load ``one.mext`` (N·m) at the posture, or
    where the LP could not tell (only a solved LP proves a load out of reach);
    otherwise a JSON-ready diagnosis naming the joints whose moment is out of reach."""
    gap, slack = feasibility_gap(one, params)
    if not unbalanced(np.array([gap]), one.mext)[0]:
        return None
    return _diagnosis(one.mext, gap, slack, joint_ranges(one, params))


def diagnose_all(block: PostureBlock, params: Parameters) -> list[dict | None]:
    """:func:`diagnose` of the n postures of ``block``: one stacked LP per chunk for the
    gaps, the joint ranges in closed form."""
    mext = np.asarray(block.mext, dtype=float)
    out: list[dict | None] = [None] * mext.shape[0]
    if mext.shape[0] == 0:
        return out
    gap, slack = feasibility_gaps(block, params)
    bad = np.flatnonzero(unbalanced(gap, mext))
    if bad.size == 0:
        return out
    ranges = joint_ranges_all(block.rows(bad), params)
    for k, p in enumerate(bad):
        out[p] = _diagnosis(mext[p], float(gap[p]), slack[p], ranges[k])
    return out


def _diagnosis(mext, gap, slack, ranges) -> dict | None:
    """The JSON-ready diagnosis of a load the muscles cannot balance; None where that is
    not proven: HiGHS did not solve the gap LP and every joint alone is within range."""
    need = -np.asarray(mext, dtype=float)
    joints: list[dict[str, Any]] = []
    for j, name in enumerate(JOINTS):
        lo, hi = ranges[j]
        joints.append({"joint": name, "required_Nm": float(need[j]), "range_Nm": [float(lo), float(hi)],
                       "within_range": bool(lo - 1e-12 <= need[j] <= hi + 1e-12),
                       "shortfall_Nm": float(abs(slack[j])) if np.isfinite(slack[j]) else None})
    out_of_range = [d for d in joints if not d["within_range"]]
    if out_of_range:
        message = "the muscles cannot balance the load: " + "; ".join(
            f"{d['joint']} needs {d['required_Nm']:.4g} N·m, "
            f"the muscles make {d['range_Nm'][0]:.4g} to {d['range_Nm'][1]:.4g} N·m" for d in out_of_range)
    elif np.isfinite(slack).any():
        worst = JOINTS[int(np.nanargmax(np.abs(slack)))]
        message = (f"the muscles cannot balance the three moments together (each joint alone is within range); "
                   f"the largest shortfall is at the {worst}, {float(np.nanmax(np.abs(slack))):.4g} N·m")
    else:
        return None
    if gap == np.inf:  # each joint's shortfall is a float, their sum is not
        message += "; the total shortfall is beyond the largest floating-point number"
    return {"kind": "infeasible", "message": message, "joints": joints,
            "shortfall_Nm": float(gap) if np.isfinite(gap) else None}


def largest_load(one: PostureBlock, direction, params: Parameters) -> float:
    """The largest s such that the muscles can balance the external moment −s·d at the
    posture of ``one`` (its own load aside) for the direction ``d`` (3,): the size of the
    load they can hold that way (N·m per unit of d). An LP over (F, w, s)."""
    A, G, bounds = _lp_data(one, params)
    d = np.asarray(direction, dtype=float)
    res = linprog(np.r_[np.zeros(10), -1.0], A_ub=np.hstack([G, np.zeros((4, 1))]), b_ub=np.zeros(4),
                  A_eq=np.hstack([A, -d[:, None]]), b_eq=np.zeros(3), bounds=bounds + [(0.0, None)], method="highs")
    return float(-res.fun) if res.status == 0 else float("nan")
