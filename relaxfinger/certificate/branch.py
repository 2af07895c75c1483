"""Branch and bound over force ratios, where the dual bound alone leaves a gap.

φ_i is not convex near a muscle's capacity (docs/model.md §8), so at the optimum's
multipliers the dual bound of :mod:`relaxfinger.certificate.bounds` can stay below the optimum — the
duality gap of the convex envelope. Splitting the force-ratio interval [lo_i, hi_i] of
such a muscle shrinks the envelope's error there. Each node (a box of force ratios) is

- relaxed by the LP of :mod:`relaxfinger.formulation.relaxation` (a point and multipliers),
- bounded by the exact dual function restricted to the node at the LP's multipliers and
  at the incumbent's (:func:`~relaxfinger.certificate.bounds.exact_dual_bound`; either is a proven
  bound, the better is kept),
- used as a start: the active-set polish from the LP's point may find a better KKT point,
  which becomes the incumbent (the upper bound),

and dropped once its bound is within the tolerance of the incumbent; otherwise it is
split in the muscle whose cost the relaxation underestimates most, at the relaxation's
force. The nodes of one round are relaxed and bounded together. The search stops when no
node is left (the gap is within tolerance) or at the node limit, and says which.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..formulation.block import PostureBlock
from ..formulation.relaxation import polish_from_relaxation
from ..model.muscle import _peaks, _peaks_and_troughs, invert_force, max_force_ratio
from ..model.params import Parameters
from .bounds import Box, exact_dual_bound


@dataclass
class BranchResult:
    """One posture's search: the proven ``lower`` bound, the incumbent (``x`` force
    ratios, ``beta``, ``eps``, ``cost``, ``lam``), whether it ``improved`` on the start,
    ``nodes`` bounded, ``closed`` (the gap reached the tolerance before the node limit),
    and ``starts``: the LP points (x, β) of the open nodes of least bound, for a local
    method to try where the search stopped early. ``unresolved`` counts the nodes whose
    LP HiGHS did not solve (an iteration limit, numerical trouble: such a node keeps its
    parent's bound and stays open), ``lp_message`` says why for the last of them."""

    lower: float
    cost: float
    x: np.ndarray
    beta: np.ndarray
    eps: np.ndarray
    lam: np.ndarray
    improved: bool
    nodes: int
    closed: bool
    starts: list
    unresolved: int = 0
    lp_message: str | None = None


def root_box(params: Parameters):
    """The branch and bound's root box (lo, hi), each (6,): the whole domain
    0 ≤ x_i ≤ cap_i, the capacity included (a point at capacity is feasible: a = 1 at the
    peak of f + fp), so that the nodes' bounds together bound every feasible point."""
    return np.zeros(6), np.array(max_force_ratio(params))


def root_boxes(params: Parameters):
    """The root nodes: force-ratio boxes (lo, hi) and strain ranges (e_lo, e_hi), each
    (k, 6). A muscle whose f + fp has a peak x_p below its capacity makes forces above
    x_p only on its passive branch (a long stretch, beyond the trough ε_t of f + fp), so
    φ_i jumps up at x_p and no convex under-estimator is tight on both sides; splitting
    its force anywhere leaves the jump, or the single point x_p, inside a box. Such a
    muscle's strain is split at the trough instead: ε ≤ ε_t (where the force is at most
    x_p, kept with a relative margin of 1e-12) and ε ≥ ε_t. The nodes together hold
    every feasible point."""
    lo, hi = root_box(params)
    em = params.strain_max
    crit = _peaks_and_troughs(params, 101)
    peak, peak_force = _peaks(params)
    nodes = [(lo, hi, np.full(6, -em), np.full(6, em))]
    for i in range(6):
        inner = np.isfinite(peak[i]) & (peak_force[i] < hi[i] * (1 - 1e-9))
        if not inner.any():
            continue
        points = np.sort(crit[i][np.isfinite(crit[i])])
        if points.size != 2 or points[0] != peak[i][inner].max():
            continue          # a shape other than rise, peak, trough, rise: left to the search
        # f + fp rises to the peak, falls to the trough ε_t and rises again: for ε ≤ ε_t
        # the largest force is the peak's.
        troughs = points[1:]
        xp = peak_force[i][inner].max()
        split = []
        for a, b, ea, eb in nodes:
            b1, ea2, eb1 = b.copy(), ea.copy(), eb.copy()
            b1[i] = min(b[i], xp * (1 + 1e-12))
            eb1[i], ea2[i] = troughs[0], troughs[0]
            split += [(a, b1, ea, eb1), (a, b, ea2, eb)]
        nodes = split
    return tuple(np.array([n[k] for n in nodes]) for k in range(4))


#: The default relative gap the certificate aims for (1e-6 relative).
GAP_TOLERANCE = 1e-6
#: Nodes the branch and bound may bound per posture before it reports the gap it has.
MAX_NODES = 200


@dataclass(frozen=True)
class SearchLimits:
    """When the search stops: at a relative gap of ``rtol`` or once ``max_nodes`` nodes
    have been bounded; ``K`` samples of φ per muscle in each node's LP; ``lp_options`` go
    to HiGHS (scipy's linprog ``options``, e.g. ``maxiter``)."""

    rtol: float = GAP_TOLERANCE
    max_nodes: int = MAX_NODES
    K: int = 17
    lp_options: dict | None = None


@dataclass(frozen=True)
class KKTPoint:
    """A point of the lifted problem at one posture with its multipliers: force ratios
    ``x`` (6,), ``beta`` (4,), strains ``eps`` (6,), ``lam`` (3,)."""

    x: np.ndarray
    beta: np.ndarray
    eps: np.ndarray
    lam: np.ndarray


def _bound_nodes(one: PostureBlock, params: Parameters, box: Box, parent_lb, lam_best, limits: SearchLimits):
    """The nodes' LPs (and the polish from their relaxed points) and their bounds: the
    exact dual bound at the LP's multipliers and at the incumbent's ``lam_best``, never
    below the parents' ``parent_lb`` (a child's box is smaller); +inf where the LP proved
    the node empty. ``one`` is the posture (a block without posture axis). Returns (Relaxation,
    PolishResult or None, bounds)."""
    m = parent_lb.shape[0]
    nodes = one.repeated(m)
    AFm, Awm, mm = nodes.AF, nodes.Aw, nodes.mext
    rl, pol = polish_from_relaxation(nodes, params, box.lo, box.hi, K=limits.K, max_iterations=40,
                                     lp_options=limits.lp_options)
    lb = parent_lb.copy()
    for lam_try in (rl.lam, np.broadcast_to(lam_best, (m, 3))):
        if np.all(np.isnan(lam_try)):
            continue
        lb = np.fmax(lb, exact_dual_bound(AFm, Awm, mm, params, np.nan_to_num(lam_try, nan=np.inf), box=box)[0])
    # Only an LP proven infeasible shows a node empty; one HiGHS stopped early (an
    # iteration limit, numerical trouble) stays open with the bounds it has.
    lb[rl.empty] = np.inf
    return rl, pol, lb


def _split(lo, hi, err, xr, cap):
    """Each open node split in the muscle whose cost the LP underestimates most (``err``
    (m, 6)), at the LP's force ``xr`` (or the middle of the interval when that is near an
    end): the children's (lo, hi), first halves then second halves."""
    width = hi - lo
    err = np.where(width > 1e-12 * cap, err, -np.inf)
    i = np.argmax(err + 1e-12 * width / cap, axis=1)
    rows = np.arange(lo.shape[0])
    s = np.nan_to_num(xr[rows, i], nan=0.0)
    a, b = lo[rows, i], hi[rows, i]
    s = np.where((s - a > 0.05 * (b - a)) & (b - s > 0.05 * (b - a)), s, 0.5 * (a + b))
    lo1, hi1, lo2, hi2 = lo.copy(), hi.copy(), lo.copy(), hi.copy()
    hi1[rows, i] = s
    lo2[rows, i] = s
    return np.concatenate([lo1, lo2]), np.concatenate([hi1, hi2])


def branch_and_bound(one: PostureBlock, params: Parameters, start: KKTPoint,
                     limits: SearchLimits = SearchLimits()) -> BranchResult:
    """Search one posture (``one``, a block without posture axis) from the
    incumbent KKT point ``start`` until the relative gap is at most ``limits.rtol`` or
    ``limits.max_nodes`` nodes have been bounded. The root box is the whole domain,
    0 ≤ x_i ≤ cap_i (the capacity itself included)."""
    lo, hi, elo, ehi = root_boxes(params)
    cap = root_box(params)[1]
    rtol, max_nodes = limits.rtol, limits.max_nodes
    best: dict[str, Any] = dict(x=np.array(start.x, float), beta=np.array(start.beta, float),
                                eps=np.array(start.eps, float), lam=np.array(start.lam, float))
    best["cost"] = float(invert_force(best["x"][None], params).phi.sum())
    improved = False
    settled = np.inf          # least bound of the nodes dropped
    nodes = 0
    open_lb = np.full(lo.shape[0], -np.inf)
    parent_lb = np.full(lo.shape[0], -np.inf)
    starts: list = []
    unresolved = 0
    lp_message = None
    while lo.shape[0] and nodes < max_nodes:
        nodes += lo.shape[0]
        # The LP and, for a better incumbent, the polish from each node's relaxed point.
        rl, pol, lb = _bound_nodes(one, params, Box(lo, hi, elo, ehi), parent_lb, best["lam"], limits)
        failed = ~rl.feasible & ~rl.empty
        if failed.any():
            unresolved += int(failed.sum())
            lp_message = str(rl.message[int(np.flatnonzero(failed)[-1])])
        if pol is not None:
            costs = np.where(pol.kkt, pol.phi.sum(axis=1), np.inf)
            k = int(np.argmin(costs))
            if costs[k] < best["cost"] * (1 - 1e-13):
                best = dict(x=pol.x[k], beta=pol.beta[k], eps=pol.eps[k], lam=pol.lam[k], cost=float(costs[k]))
                improved = True
        tol = 0.5 * rtol * abs(best["cost"])
        drop = lb >= best["cost"] - tol
        if drop.any():
            settled = min(settled, float(lb[drop].min()))
        keep = ~drop
        open_lb = lb[keep]
        if not keep.any() or nodes >= max_nodes:
            order = np.argsort(lb[keep])[:8]
            xk, bk = rl.x[keep][order], rl.beta[keep][order]
            starts = [(xk[j], bk[j]) for j in range(len(order)) if np.all(np.isfinite(xk[j]))]
            lo, hi, elo, ehi = lo[keep], hi[keep], elo[keep], ehi[keep]
            break
        err = np.nan_to_num(rl.envelope_error[keep], nan=0.0)
        # A node without an LP answer is split in its widest interval, at the middle.
        err = np.where(failed[keep][:, None], 0.0, err)
        lo, hi = _split(lo[keep], hi[keep], err, rl.x[keep], cap)
        elo, ehi = np.concatenate([elo[keep], elo[keep]]), np.concatenate([ehi[keep], ehi[keep]])
        parent_lb = np.concatenate([open_lb, open_lb])
    lower = float(min(settled, float(open_lb.min()) if open_lb.size else np.inf, best["cost"]))
    closed = not open_lb.size or bool(np.all(open_lb >= best["cost"] - 0.5 * rtol * abs(best["cost"])))
    return BranchResult(lower=lower, cost=best["cost"], x=best["x"], beta=best["beta"], eps=best["eps"],
                        lam=best["lam"], improved=improved, nodes=nodes, closed=closed, starts=starts,
                        unresolved=unresolved, lp_message=lp_message)
