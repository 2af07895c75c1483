"""What every method shares: its options, its raw answer, and a progress bar."""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class SolverOptions:
    """Options of the methods; each method reads the ones that concern it.

    ``qp_solver``: a CVXPY solver name (CLARABEL, OSQP, …) for the alternating QPs;
    ``canon_backend`` the CVXPY canonicalisation backend they are built with.
    ``max_iterations``: alternation sweeps (alternating) or SLSQP iterations.
    ``tolerance``: SLSQP's ``ftol``. ``starts``/``seed``: seeded multistart of the
    direct NLP. ``rho0``, ``rho_growth``, ``rho_max``: the penalty continuation of the
    alternation (scaled units). ``polish_threshold``: the scaled coupling residual below
    which the alternation tries its active-set polish, for at most ``polish_iterations``
    Newton steps (the last polish after the sweeps takes up to 100). ``trace``: keep the per-sweep
    merit, cost, residual and β.
    ``warm_start``: the direct NLP methods start each posture from the previous one's
    solution (off: from the neutral start); on a trajectory (at least 16 postures whose consecutive angles
    differ by at most ``trajectory_step`` rad) the alternation first runs on one posture
    in ``trajectory_stride`` (evenly spaced, the first and last included) and the others
    start from the nearest certified one, in up to ``seed_rounds`` rounds."""

    qp_solver: str = "CLARABEL"
    qp_solver_options: dict[str, Any] = field(default_factory=dict)
    canon_backend: str | None = "COO"
    max_iterations: int = 200
    min_iterations: int = 1
    tolerance: float = 1e-12
    starts: int = 1
    seed: int = 0
    rho0: float = 2000.0
    rho_growth: float = 5.0
    rho_max: float = 1e6
    min_curvature: float = 1e-2
    polish_threshold: float = float("inf")
    polish_iterations: int = 8
    trace: bool = False
    progress: bool = False
    warm_start: bool = True
    trajectory_stride: int = 40
    feasibility_check_after: int = 8
    seed_rounds: int = 6
    trajectory_step: float = 0.1


@dataclass
class RawSolution:
    """A method's answer for all postures, before relaxfinger's own checks.

    Arrays have one row per posture: ``force`` (n, 6) N, ``activation`` and ``strain``
    (n, 6), ``beta`` (n, 4). ``iterations`` (n,), ``messages`` one string per posture
    (empty when the method has nothing to say), ``time_s`` the in-process solve time
    (total), ``certified`` (n,) where the method proved the point a KKT point of the
    lifted problem, ``trace`` optional per-posture iteration records; ``lam`` (n, 3) the
    equilibrium multipliers (per unit cost, the sign convention of
    :mod:`relaxfinger.bounds`) of the postures ``certified`` as KKT points, NaN elsewhere:
    the certificate's dual bound starts from them instead of polishing again."""

    force: np.ndarray
    activation: np.ndarray
    strain: np.ndarray
    beta: np.ndarray
    iterations: np.ndarray
    messages: list[str]
    time_s: float
    certified: np.ndarray | None = None
    trace: list | None = None
    posture_time_s: np.ndarray | None = None
    lam: np.ndarray | None = None


class progress:
    """A minimal progress bar on stderr (only when ``enabled`` and stderr is a terminal,
    or RELAXFINGER_PROGRESS=1); ``update(i, done, n)`` redraws it (step ``i``, or no step
    when None; ``done`` of ``n`` ``unit``)."""

    def __init__(self, total: int, label: str, enabled: bool, unit: str = "postures"):
        self.total = max(int(total), 1)
        self.label = label
        self.unit = unit
        # Only for a person watching: a terminal on stderr, or RELAXFINGER_PROGRESS=1.
        forced = os.environ.get("RELAXFINGER_PROGRESS", "") == "1"
        self.enabled = enabled and (forced or sys.stderr.isatty())
        self.t0 = time.perf_counter()
        self._last = 0.0

    def update(self, i: int, done: int, n: int, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.1 and done < n and not final:
            return
        self._last = now
        width = 30
        frac = done / max(n, 1)
        bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
        step = "" if i is None else f"  step {i}"
        sys.stderr.write(f"\r{self.label} [{bar}] {done}/{n} {self.unit}{step}  {now - self.t0:6.2f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()
