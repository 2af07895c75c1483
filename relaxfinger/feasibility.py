"""Can the muscles balance a load at all? Linear programs over the force capacities.

In the lifted variables (F, w = β∘F) the moments the muscles can make at a posture form a
polytope: A_F F + A_w w with 0 ≤ F ≤ capacity and 0 ≤ w ≤ β_max F (docs/model.md §3). A load
outside it cannot be balanced by any method; :func:`diagnose` says which joint's moment
is out of reach and the range the muscles can make there.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog

from .extensor import lifted_matrices
from .geometry import moment_arms
from .muscle import max_force_ratio
from .params import BETA_INDEX, JOINTS, Parameters


def _lp_data(theta, params: Parameters):
    AF, Aw = lifted_matrices(moment_arms(theta, params), params)
    A = np.hstack([AF, Aw])  # (3, 10)
    cap = params.fmax * max_force_ratio(params)
    # w_j − β_max_j F_j ≤ 0
    G = np.zeros((4, 10))
    for j, i in enumerate(BETA_INDEX):
        G[j, 6 + j] = 1.0
        G[j, i] = -params.beta_max[j]
    bounds = [(0.0, c) for c in cap] + [(0.0, None)] * 4
    return A, G, bounds


def joint_ranges(theta, params: Parameters) -> np.ndarray:
    """The least and largest moment (N·m) the muscles can make at each joint of one
    posture, each joint on its own: shape (3, 2)."""
    A, G, bounds = _lp_data(theta, params)
    out = np.zeros((3, 2))
    for j in range(3):
        for k, sign in enumerate((1.0, -1.0)):
            res = linprog(sign * A[j], A_ub=G, b_ub=np.zeros(4), bounds=bounds, method="highs")
            out[j, k] = sign * res.fun if res.status == 0 else np.nan
    return out


def feasibility_gap(theta, mext, params: Parameters):
    """The least total moment (N·m, summed over the joints) that must be added for the
    muscles to balance ``mext``, and that slack per joint. 0 where the load is feasible."""
    A, G, bounds = _lp_data(theta, params)
    # A x + s⁺ − s⁻ = −mext, minimise Σ s⁺ + s⁻
    A_eq = np.hstack([A, np.eye(3), -np.eye(3)])
    G_ub = np.hstack([G, np.zeros((4, 6))])
    c = np.concatenate([np.zeros(10), np.ones(6)])
    res = linprog(c, A_ub=G_ub, b_ub=np.zeros(4), A_eq=A_eq, b_eq=-np.asarray(mext, dtype=float),
                  bounds=bounds + [(0.0, None)] * 6, method="highs")
    if res.status != 0:
        return np.nan, np.full(3, np.nan)
    s = res.x[10:13] - res.x[13:16]
    return float(res.fun), s


def diagnose(theta, mext, params: Parameters) -> dict | None:
    """None where the muscles can balance ``mext`` (N·m) at posture ``theta`` (rad);
    otherwise a JSON-ready diagnosis naming the joints whose moment is out of reach."""
    gap, slack = feasibility_gap(theta, mext, params)
    scale = max(float(np.max(np.abs(mext))), 1e-300)
    if np.isfinite(gap) and gap <= 1e-9 * scale:
        return None
    ranges = joint_ranges(theta, params)
    need = -np.asarray(mext, dtype=float)
    joints = []
    for j, name in enumerate(JOINTS):
        lo, hi = ranges[j]
        joints.append({"joint": name, "required_Nm": float(need[j]), "range_Nm": [float(lo), float(hi)],
                       "within_range": bool(lo - 1e-12 <= need[j] <= hi + 1e-12),
                       "shortfall_Nm": float(abs(slack[j])) if np.isfinite(slack[j]) else None})
    out_of_range = [d["joint"] for d in joints if not d["within_range"]]
    if out_of_range:
        parts = [f"{d['joint']} needs {d['required_Nm']:.4g} N·m, the muscles make {d['range_Nm'][0]:.4g} to {d['range_Nm'][1]:.4g} N·m"
                 for d in joints if not d["within_range"]]
        message = "the muscles cannot balance the load: " + "; ".join(parts)
    else:
        worst = JOINTS[int(np.nanargmax(np.abs(slack)))]
        message = (f"the muscles cannot balance the three moments together (each joint alone is within range); "
                   f"the largest shortfall is at the {worst}, {float(np.nanmax(np.abs(slack))):.4g} N·m")
    return {"kind": "infeasible", "message": message, "joints": joints, "shortfall_Nm": gap}


def largest_load(theta, direction, params: Parameters) -> float:
    """The largest s such that the muscles can balance the external moment −s·d at
    posture ``theta`` (rad) for the direction ``d`` (3,): the size of the load they can
    hold that way (N·m per unit of d). An LP over (F, w, s)."""
    A, G, bounds = _lp_data(theta, params)
    d = np.asarray(direction, dtype=float)
    res = linprog(np.r_[np.zeros(10), -1.0], A_ub=np.hstack([G, np.zeros((4, 1))]), b_ub=np.zeros(4),
                  A_eq=np.hstack([A, -d[:, None]]), b_eq=np.zeros(3), bounds=bounds + [(0.0, None)], method="highs")
    return float(-res.fun) if res.status == 0 else float("nan")
