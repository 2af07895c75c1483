"""One honest result type for every method: what was found, whether relaxfinger's own
checks passed, and why not where they did not (docs/contract.md, result JSON)."""

from __future__ import annotations

import csv
import io
import platform
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import numpy as np

from . import __version__
from .params import BETA_MUSCLES, JOINTS, MOMENT_ARMS, MUSCLES

STATUSES = ("optimal", "infeasible", "failed")


def length_change_m(strain, params) -> np.ndarray:
    """Δl = ε · l0/ia (m): ε is a strain of the muscle belly, whose optimal length is the
    fibre length l0 over the index of architecture ia (Maurel's force-length law narrows
    with ia in ε, as a belly strain does; docs/model.md §5)."""
    return np.asarray(strain, dtype=float) * params.muscle_length


def environment() -> dict[str, str]:
    """Versions of Python and of the numerical packages the answer depends on."""
    env = {"python": platform.python_version()}
    for pkg in ("numpy", "scipy", "cvxpy", "clarabel", "osqp", "casadi"):
        try:
            env[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    env["machine"] = platform.machine()
    return env


@dataclass
class PostureResult:
    """The answer at one posture. Arrays in MUSCLES order (β in BETA_MUSCLES order, NaN
    where unidentified: the muscle has no force). ``cost`` is the paper's cost;
    ``lower_bound`` a proven lower bound on the posture's optimum, or None."""

    index: int
    status: str
    angles_rad: np.ndarray
    mext_Nm: np.ndarray
    moment_arms_m: np.ndarray
    force_N: np.ndarray
    activation: np.ndarray
    strain: np.ndarray
    length_change_m: np.ndarray
    neural_activation: np.ndarray
    beta: np.ndarray
    cost: float
    residuals: dict[str, float]
    iterations: int
    time_s: float | None
    lower_bound: float | None = None
    certified: bool = False
    diagnosis: dict | None = None
    message: str = ""
    #: (4, 2): [min, max] of each β over all optimal solutions (the β that balance the
    #: load at the optimal forces), or None where the posture is not optimal.
    beta_interval: np.ndarray | None = None
    #: How the lower bound was reached (relaxfinger.certify): the gap tolerance, the
    #: stage that closed it, branch-and-bound nodes, the reason a larger gap remains, and
    #: the method's own cost where the certificate found a cheaper point that replaced it.
    certificate: dict | None = None

    @property
    def gap(self) -> float | None:
        """(cost − lower bound) / cost, the proven relative distance to the global
        optimum; None without a bound or a positive finite cost."""
        if self.lower_bound is None or not np.isfinite(self.cost) or self.cost <= 0:
            return None
        return float((self.cost - self.lower_bound) / self.cost)

    def to_json(self) -> dict[str, Any]:
        def by(names, values):
            return {n: (None if not np.isfinite(v) else float(v)) for n, v in zip(names, values)}

        return {
            "index": self.index,
            "status": self.status,
            "angles_rad": by(JOINTS, self.angles_rad),
            "mext_Nm": by(JOINTS, self.mext_Nm),
            "moment_arms_m": by(MOMENT_ARMS, self.moment_arms_m),
            "beta": by(BETA_MUSCLES, self.beta),
            "beta_interval": None if self.beta_interval is None else
            {m: [float(lo), float(hi)] for m, (lo, hi) in zip(BETA_MUSCLES, self.beta_interval)},
            "force_N": by(MUSCLES, self.force_N),
            "activation": by(MUSCLES, self.activation),
            "strain": by(MUSCLES, self.strain),
            "length_change_m": by(MUSCLES, self.length_change_m),
            "neural_activation": by(MUSCLES, self.neural_activation),
            "cost": None if not np.isfinite(self.cost) else float(self.cost),
            "lower_bound": self.lower_bound,
            "gap": self.gap,
            "certified_kkt": bool(self.certified),
            "certificate": self.certificate,
            "residuals": {k: (None if not np.isfinite(v) else float(v)) for k, v in self.residuals.items()},
            "iterations": int(self.iterations),
            "time_s": self.time_s,
            "diagnosis": self.diagnosis,
            "message": self.message,
        }


@dataclass
class SolveResult:
    """A method's validated answers for every posture of a problem, like
    ``scipy.optimize.OptimizeResult`` but per posture: ``status`` and ``message`` come
    from relaxfinger's own checks, not from the solver."""

    problem: str
    method: str
    qp_solver: str | None
    postures: list[PostureResult]
    time_s: float
    options: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    trace: list | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def counts(self) -> dict[str, int]:
        return {s: sum(p.status == s for p in self.postures) for s in STATUSES}

    @property
    def all_optimal(self) -> bool:
        return all(p.status == "optimal" for p in self.postures)

    def array(self, name: str) -> np.ndarray:
        """Stack a per-posture quantity, e.g. ``array("force_N")`` → (n, 6)."""
        return np.array([getattr(p, name) for p in self.postures])

    def to_json(self) -> dict[str, Any]:
        c = self.counts
        doc = {
            "problem": self.problem,
            "method": self.method,
            "qp_solver": self.qp_solver,
            "relaxfinger_version": __version__,
            "postures": [p.to_json() for p in self.postures],
            "summary": {"n": len(self.postures), **c, "time_s": self.time_s},
            "environment": environment(),
            "options": {k: _json_value(v) for k, v in self.options.items()},
            "warnings": list(self.warnings),
        }
        doc.update(self.extra)
        return doc

    def to_csv(self) -> str:
        """Tidy CSV: one row per (posture, muscle, quantity) with its value; posture-wide
        quantities (cost, residuals) have an empty muscle."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["posture", "muscle", "quantity", "value"])
        for p in self.postures:
            for q in ("force_N", "activation", "strain", "length_change_m", "neural_activation"):
                for m, v in zip(MUSCLES, getattr(p, q)):
                    w.writerow([p.index, m, q, _fmt(v)])
            for m, v in zip(BETA_MUSCLES, p.beta):
                w.writerow([p.index, m, "beta", _fmt(v)])
            w.writerow([p.index, "", "cost", _fmt(p.cost)])
            for k, v in p.residuals.items():
                w.writerow([p.index, "", f"residual_{k}", _fmt(v)])
            w.writerow([p.index, "", "status", p.status])
        return buf.getvalue()


def _json_value(v):
    """Options as JSON allows them: non-finite numbers as strings ("inf")."""
    if isinstance(v, float) and not np.isfinite(v):
        return str(v)
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    return v


def _fmt(v) -> str:
    v = float(v)
    return "" if not np.isfinite(v) else repr(v)
