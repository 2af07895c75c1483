"""The ``lifted`` method: the lifted problem's convex relaxation, then the exact polish.

With w_j = β_j F_j (docs/model.md §3) the extensor mechanism is linear, so the posture problem
is min Σ φ_i(F_i/Fmax_i) under linear constraints. This method

1. solves its convex relaxation — every φ_i replaced by the piecewise-linear interpolant
   of its values at ``LP_SAMPLES`` force ratios, one LP for all postures
   (:mod:`relaxfinger.formulation.relaxation`) — which lands in the global optimum's basin without a
   start;
2. polishes that point by the active-set Newton method on the exact lifted problem
   (:mod:`relaxfinger.formulation.polish`), whose KKT certificate marks the posture a KKT point;
3. inverts the Hill relation exactly at the polished forces.

The proven lower bound that certifies global optimality is computed afterwards for every
method alike (:mod:`relaxfinger.certificate.certify`). Options read: ``progress`` only; the LP is
solved by HiGHS. A posture whose LP HiGHS proves infeasible is reported so (the muscles
cannot balance its load); one whose LP HiGHS stops early (an iteration limit, numerical
trouble) proves nothing and is reported with HiGHS's message.
"""

from __future__ import annotations

import time

import numpy as np

from ..formulation import feasibility
from ..formulation.block import PostureBlock
from ..formulation.feasibility import negligible_load, negligible_load_message
from ..formulation.relaxation import polish_from_relaxation
from ..model.muscle import invert_force
from ..model.params import Parameters
from ..model.point import MusclePoint
from .base import Options, RawSolution
from .workspace import Workspace

#: Force ratios per muscle at which φ is sampled for the LP (the polish does the rest).
LP_SAMPLES = 17


def _lp_failure(empty: bool, highs_message: str) -> str:
    """What an unsolved LP says about its posture: only a proof of infeasibility says the
    load cannot be balanced; an LP stopped early says nothing about the posture."""
    if empty:
        return "the lifted relaxation is infeasible: the muscles cannot balance the load"
    return f"the LP relaxation stopped: {highs_message}"


def solve_lifted(block: PostureBlock, params: Parameters, options: Options, workspace: Workspace,
                 lp_options: dict | None = None) -> RawSolution:
    """Solve every posture of ``block`` by relaxation and polish. ``workspace`` is
    not used (the LP is built afresh per solve); ``lp_options`` go
    to HiGHS (scipy's linprog ``options``, e.g. ``maxiter``). Returns a
    :class:`RawSolution`: ``kkt_point`` where the polish's KKT certificate holds,
    ``timings`` the seconds of the LPs ("lp"), the polishes ("polish") and the whole
    ("total")."""
    t0 = time.perf_counter()
    mext = block.mext
    n = mext.shape[0]
    # A load below the checks' resolution has the zero-load answer (zero forces).
    zero_load = negligible_load(mext)
    x = np.zeros((n, 6))
    beta = np.broadcast_to(0.5 * params.beta_max, (n, 4)).copy()
    kkt_point = zero_load & ~np.any(mext, axis=1)
    messages = [negligible_load_message(m) if z and np.any(m) else "" for m, z in zip(mext, zero_load, strict=True)]
    iterations = np.zeros(n, dtype=int)
    timings: dict[str, float] = {}
    todo = np.flatnonzero(~zero_load)
    lam = np.where(zero_load[:, None], 0.0, np.full((n, 3), np.nan))
    activation, strain = np.full((n, 6), np.nan), np.full((n, 6), np.nan)
    inverted = np.zeros(n, dtype=bool)  # by the polish, exactly, at the returned forces
    # One LP per chunk (the chunks follow from the postures alone).
    chunk = feasibility.LP_CHUNK
    for part in np.array_split(todo, -(-todo.size // chunk)) if todo.size else []:
        rl, pr = polish_from_relaxation(block.rows(part), params, K=LP_SAMPLES,
                                        timings=timings, lp_options=lp_options)
        for k in np.flatnonzero(~rl.feasible):
            messages[part[k]] = _lp_failure(bool(rl.empty[k]), str(rl.message[k]))
        rows = part[rl.feasible]
        if pr is not None:
            x[rows], beta[rows] = pr.x, pr.beta
            lam[rows] = np.where(pr.kkt[:, None], pr.lam, np.nan)
            kkt_point[rows] = pr.kkt
            iterations[rows] = pr.newton_iterations
            activation[rows] = pr.activation
            strain[rows] = np.where(np.isfinite(pr.activation), pr.eps, np.nan)
            inverted[rows] = True
            for j, p in enumerate(rows):
                if not pr.kkt[j]:
                    messages[p] = f"polished without a KKT certificate (violation {pr.violation[j]:.2e})"
    if not inverted.all():
        inv = invert_force(x[~inverted], params)
        activation[~inverted], strain[~inverted] = inv.activation, inv.strain
    raw = RawSolution(point=MusclePoint(x * params.fmax, activation, strain, beta), iterations=iterations,
                      messages=messages, time_s=time.perf_counter() - t0, kkt_point=kkt_point, lam=lam,
                      timings=timings)
    timings["total"] = raw.time_s
    return raw
