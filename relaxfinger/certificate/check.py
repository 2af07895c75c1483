"""Independent validation of an answer, whatever method produced it.

The checks recompute everything from the model's first principles — moment arms, band
tensions of the extensor mechanism (paper Eqs. 1-2) and the Hill relation (Eq. 4) — and
share no code with any solver's formulation (not the lifted matrices, not the reduced
cost). A point is ``optimal`` only when all of them pass, whatever the solver said.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.extensor import band_tensions
from ..model.geometry import posture_arms
from ..model.muscle import active_force_length, passive_force_length
from ..model.params import BETA_COLUMNS, MOMENT_ARMS, Parameters
from ..model.point import MusclePoint

_I = {name: k for k, name in enumerate(MOMENT_ARMS)}

#: Acceptance thresholds of the checks (SI units). The equilibrium residual must be at
#: most max(EQUILIBRIUM_TOL_NM, EQUILIBRIUM_RTOL · max |M_ext|): relative to the load
#: (1e-9, a thousand times tighter than the 1e-6 gap the certificate aims for, so that a
#: point it certifies balances its load to far better than its gap), with an absolute
#: floor for loads near zero. For Table 2 (5e-4 N·m) that is 1e-12 N·m where an
#: absolute 1e-9 N·m alone would have allowed 2e-6 relative.
EQUILIBRIUM_TOL_NM = 1e-12
EQUILIBRIUM_RTOL = 1e-9
#: The Hill relation must hold to HILL_RTOL · min Fmax (N): relative to the muscles'
#: strength, and tight, because a force the relation does not pay for in activation
#: lowers the cost. The certificate's bound covers every point the checks accept, so
#: this slack widens its gap by about HILL_RTOL · Σ|c_i| (docs/model.md §8): 1e-12 keeps
#: that below 1e-8 of Table 2's cost, and is still 2,000 times what rounding leaves
#: (every method's answer on the shipped problems is within 4e-15 N).
HILL_RTOL = 1e-12
#: How far outside its bounds (F ≥ 0 relative to Fmax, 0 ≤ a ≤ 1, |ε| ≤ ε_max, 0 ≤ β ≤
#: β_max) a method's answer may come back: :func:`onto_bounds` moves such a coordinate onto
#: its bound, and the checks then ask for the bounds exactly. So every point the checks
#: pass lies in the model's box, which the certificate's bounds rely on (docs/model.md §8).
BOUNDS_TOL = 1e-9


def hill_tolerance(params: Parameters) -> float:
    """The Hill residual (N) an answer may have: HILL_RTOL · min Fmax."""
    return HILL_RTOL * float(np.min(params.fmax))


def equilibrium_tolerance(mext) -> np.ndarray:
    """The equilibrium residual (N·m) each posture may have, from its load ``mext``
    (..., 3) N·m: max(EQUILIBRIUM_TOL_NM, EQUILIBRIUM_RTOL · max |M_ext|)."""
    scale = np.max(np.abs(np.asarray(mext, dtype=float)), axis=-1)
    return np.maximum(EQUILIBRIUM_TOL_NM, EQUILIBRIUM_RTOL * scale)


@dataclass
class Residuals:
    """Per-posture residuals (n,): ``equilibrium_Nm`` the largest |joint moment of the
    muscles + M_ext| (N·m), ``hill_N`` the largest |F − Fmax (a f(ε) + fp(ε))| (N),
    ``bounds`` the largest violation of 0 ≤ a ≤ 1, |ε| ≤ ε_max, 0 ≤ β ≤ β_max
    (dimensionless) and F ≥ 0 (relative to Fmax); ``equilibrium_tol_Nm`` what the
    equilibrium residual may be (:func:`equilibrium_tolerance`), ``hill_tol_N`` what the
    Hill residual may be (:func:`hill_tolerance`); the bounds must hold exactly."""

    equilibrium_Nm: np.ndarray
    hill_N: np.ndarray
    bounds: np.ndarray
    equilibrium_tol_Nm: np.ndarray | float
    hill_tol_N: float

    def passed(self) -> np.ndarray:
        """Where every check holds, per posture (n,)."""
        ok = (self.equilibrium_Nm <= self.equilibrium_tol_Nm) & (self.hill_N <= self.hill_tol_N) & (self.bounds <= 0.0)
        return ok & np.isfinite(self.equilibrium_Nm) & np.isfinite(self.hill_N) & np.isfinite(self.bounds)


def onto_bounds(point: MusclePoint, params: Parameters, within: float = BOUNDS_TOL) -> MusclePoint:
    """The point an answer stands for: each force, activation, strain and β that lies
    outside its bound by at most ``within`` (a force relative to its Fmax) moved onto the
    bound; a larger violation is left for the checks to reject. A force a hair below 0
    that the Hill relation gives (a slightly compressed passive muscle, a f(ε) + fp(ε) < 0)
    becomes 0 with the activation that makes the relation give 0, so that the relation
    still holds. Returns a new point, NaN kept."""
    fmax, em, bmax = params.fmax, params.strain_max, params.beta_max
    F = np.asarray(point.force, dtype=float)
    a = _onto(np.asarray(point.activation, dtype=float), 0.0, 1.0, within)
    e = _onto(np.asarray(point.strain, dtype=float), -em, em, within)
    b = _onto(np.asarray(point.beta, dtype=float), 0.0, bmax, within)
    up = (F < 0) & (F >= -within * fmax)
    if np.any(up):
        f, fp = active_force_length(e, params.ia), passive_force_length(e, params.passive_b1, params.passive_b2)
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.where(up & (a * f + fp < 0), np.clip(-fp / f, 0.0, 1.0), a)
        F = np.where(up, 0.0, F)
    return MusclePoint(F, a, e, b)


def _onto(v, lo, hi, within):
    """``v`` with the values within ``within`` below ``lo`` or above ``hi`` moved onto them."""
    v = np.where((v < lo) & (v >= lo - within), lo, v)
    return np.where((v > hi) & (v <= hi + within), hi, v)


def joint_moments(theta, force, beta, params: Parameters, arms=None) -> np.ndarray:
    """Joint moments (N·m) the muscles make, from the band tensions and the moment arms
    (the tabulated ``arms`` (..., 13) m where given, else the law).

    DIP = FDP r − TE r_TE;  PIP = FDP r + FDS r − RB r_RB − UB r_UB − ES r_ES;
    MCP = FDP r + FDS r + LU r + RI r + UI r − EDC r_EDC."""
    r = posture_arms(theta, params, arms)
    F = np.asarray(force, dtype=float)
    rb, ub, te, es = band_tensions(F, beta, params)
    dip = F[..., 0] * r[..., _I["FDP/DIP"]] - te * r[..., _I["TE/DIP"]]
    pip = (F[..., 0] * r[..., _I["FDP/PIP"]] + F[..., 1] * r[..., _I["FDS/PIP"]]
           - rb * r[..., _I["RB/PIP"]] - ub * r[..., _I["UB/PIP"]] - es * r[..., _I["ES/PIP"]])
    mcp = (F[..., 0] * r[..., _I["FDP/MCP"]] + F[..., 1] * r[..., _I["FDS/MCP"]] + F[..., 2] * r[..., _I["LU/MCP"]]
           + F[..., 3] * r[..., _I["RI/MCP"]] + F[..., 4] * r[..., _I["UI/MCP"]] - F[..., 5] * r[..., _I["EDC/MCP"]])
    return np.stack([dip, pip, mcp], axis=-1)


def residuals(theta, mext, point: MusclePoint, params: Parameters, arms=None) -> Residuals:
    """Residuals of n answers (a point whose arrays have a leading posture axis), with
    the moment arms ``arms`` (n, 13) m where the geometry is tabulated. β of a muscle without force does
    not matter; NaN there is allowed. The bounds are measured exactly: an answer a hair
    outside them is first moved onto them (:func:`onto_bounds`)."""
    F = np.asarray(point.force, dtype=float)
    a = np.asarray(point.activation, dtype=float)
    e = np.asarray(point.strain, dtype=float)
    b = np.nan_to_num(np.asarray(point.beta, dtype=float), nan=0.0)
    eq = np.max(np.abs(joint_moments(theta, F, b, params, arms) + mext), axis=-1)
    hill_F = params.fmax * (a * active_force_length(e, params.ia)
                            + passive_force_length(e, params.passive_b1, params.passive_b2))
    hill = np.max(np.abs(F - hill_F), axis=-1)
    viol = np.zeros(F.shape[:-1])
    for v in (-a, a - 1, np.abs(e) - params.strain_max, -F / params.fmax):
        viol = np.maximum(viol, np.max(np.where(np.isnan(v), np.inf, v), axis=-1))
    with_force = F[..., BETA_COLUMNS] > 0
    bv = np.maximum(-b, b - params.beta_max)
    viol = np.maximum(viol, np.max(np.where(with_force, bv, 0.0), axis=-1))
    return Residuals(equilibrium_Nm=eq, hill_N=hill, bounds=np.maximum(viol, 0.0),
                     equilibrium_tol_Nm=np.broadcast_to(equilibrium_tolerance(mext), eq.shape),
                     hill_tol_N=hill_tolerance(params))


def paper_cost(force, activation, strain, params: Parameters) -> np.ndarray:
    """The paper's cost Σ (F/Fmax)² + a² + (ε/ε_max)² of each posture (docs/model.md §8)."""
    r = np.asarray(force) / params.fmax
    return np.sum(r * r + np.asarray(activation) ** 2 + (np.asarray(strain) / params.strain_max) ** 2, axis=-1)
