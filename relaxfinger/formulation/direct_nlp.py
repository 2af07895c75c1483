"""The direct NLP of the posture problem (docs/model.md §8), in the paper's own variables.

Per posture the variables are z = (ε (6), a (6), β (4)) and the problem is

    minimise   J(z) = Σ_i r_i² + a_i² + (ε_i/ε_max)²,   r = F/Fmax = a f(ε) + fp(ε)
    subject to M(θ, β) F + M_ext = 0          (3 equalities)
               F ≥ 0                          (6 inequalities, written r ≥ 0)
               0 ≤ a ≤ 1,  |ε| ≤ ε_max,  0 ≤ β ≤ β_max   (bounds)

with the gradient of J and the Jacobians of both constraint blocks in closed form
(:class:`PostureNLP`; ``tests/test_slsqp.py`` checks them against finite differences).
The ``slsqp`` and ``ipopt`` methods solve it posture by posture (:func:`solve_postures`),
and the certificate's local refinement runs SLSQP on it (:meth:`PostureNLP.solve`).

Scaling
-------
SLSQP's ``ftol`` is an *absolute* test on the change of the objective and on the
constraint violation, and its quasi-Newton matrix starts from the identity, so the
problem is posed in units where all of these are O(1). Two per-posture scales
(:func:`scales`):

- the **moment scale** ``m_s = max(max_j |M_ext,j|, 1e-9 · max_ij |A_F,ij| Fmax_j)``
  (N·m; the floor, about 2e-9 N·m with the default parameters, only matters for a
  vanishing load);
- the **cost scale** ``c_s = 2 ‖x₀‖²``, with x₀ the non-negative force ratios of least
  norm that balance the load at mid-box β (a small penalised NNLS; φ_i(r) ≈ 2 r² for
  small r, docs/model.md §8). It estimates the optimal cost: within a factor 0.3–1 on the
  gravity-loaded trajectory and on random submaximal loads. (The *unconstrained*
  least-norm ratios are a poor estimate — 50× too small on the gravity trajectory, where
  the answer is an FDP–EDC co-contraction.)

A local solver then sees

    objective  J(z) / c_s,   equalities (M(β) F + M_ext) / m_s,   inequalities r / √c_s,
    variables  u = z / D,    D = (ε_max √c_s (6), √c_s (6), 1 (4)),

so the scaled Hessian of the objective is O(1) in u (J ≈ Σ 2a² + (ε/ε_max)², a ~ √c_s),
``ftol`` acts as a *relative* accuracy of the cost and of the balance, and the method is
invariant to the size of the load. Scaling the objective without the variables is worse
than no scaling at all (SLSQP stalls with "Positive directional derivative for
linesearch" on every gravity posture); no scaling at all is fine for loads of ~0.1 N·m
but loses 1–20 % of the cost at 1e-3 of that, because ``ftol`` is then absolute.

Starts
------
``starts == 1``: a trajectory. The first posture starts from the neutral point
(a = 0.05, ε = 0, β mid-box); each later posture is warm-started from the previous
posture's solution. If the previous posture failed, or the warm-started run fails, the
posture is (also) solved from the neutral point and the better run is kept.
``starts = N > 1``: per posture N starts drawn uniformly in the bounds from
``numpy.random.default_rng(seed + posture index)``; the best *successful* local optimum
(the solver reports success and the point is feasible to 1e-9 relative,
:data:`FEASIBILITY_TOL`) is kept, and every run is recorded.

A posture whose external moment is exactly zero has the exact answer a = ε = 0 (cost 0,
β unidentified, reported mid-box) and is not handed to a solver.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize, nnls

from ..model.extensor import equilibrium_matrix
from ..model.muscle import active_force_length, hill_force, passive_force_length
from ..model.params import BETA_COLUMNS, Parameters
from ..model.point import MusclePoint
from .block import PostureBlock
from .feasibility import negligible_load, negligible_load_message

__all__ = ["PostureNLP", "posture_nlp", "scales", "DirectSolution", "solve_postures", "FEASIBILITY_TOL",
           "MIN_ITERATIONS", "NEUTRAL_ACTIVATION"]

#: A returned point is feasible when its equilibrium residual is at most this times the
#: moment scale, no force ratio is below −this × √c_s and the bounds hold.
FEASIBILITY_TOL = 1e-9
#: A local solver of the direct NLP gets at least this many iterations, whatever
#: ``options.max_iterations`` says (that option counts sweeps for the default method).
MIN_ITERATIONS = 200
#: Activation of the neutral start.
NEUTRAL_ACTIVATION = 0.05
#: Relative floor of the moment scale (times the largest |A_F| Fmax entry).
_MOMENT_FLOOR = 1e-9

#: One local solve of a posture's NLP from a start: ``(nlp, z0) -> (z, record)``.
LocalSolve = Callable[["PostureNLP", np.ndarray], tuple[np.ndarray, dict]]


def scales(AF, Aw, mext, params: Parameters) -> tuple[float, float]:
    """(moment scale m_s in N·m, cost scale c_s) of one posture; see the module doc.

    The alternating method scales its force ratios by the *unconstrained* least-norm
    balance instead: it needs only their order of magnitude, while c_s must estimate the
    optimal cost itself (``ftol`` is a relative accuracy of it), which only the
    non-negative balance does."""
    fmax = np.asarray(params.fmax, dtype=float)
    # (Where every moment arm is zero nothing balances a load, and any scale will do.)
    capacity = float(np.abs(AF * fmax).max()) or 1.0
    ms = max(float(np.abs(mext).max()), _MOMENT_FLOOR * capacity, 1e-300)
    M0 = equilibrium_matrix(AF, Aw, 0.5 * np.asarray(params.beta_max)) * fmax
    # Non-negative least-norm balance by a penalised NNLS in y = x capacity / m_s (O(1)):
    # min ‖1e3 (M0 y / capacity + M_ext / m_s)‖² + ‖y‖², y ≥ 0.
    A = np.vstack([1e3 * M0 / capacity, np.eye(6)])
    mext = np.asarray(mext, dtype=float)  # divided first where 1e3 |M_ext| would overflow:
    b = np.concatenate([-1e3 * mext / ms if ms < 1e300 else -1e3 * (mext / ms), np.zeros(6)])
    try:
        y, _ = nnls(A, b)
    except RuntimeError:  # iteration limit: fall back on the unconstrained least norm
        y = np.linalg.lstsq(M0 / capacity, -np.asarray(mext) / ms, rcond=None)[0]
    with np.errstate(over="ignore"):  # a load far beyond any muscle: cs at the largest float
        x0 = y * ms / capacity
        cs = 2.0 * float(x0 @ x0)
        # Never below the cost of the smallest balance the scale floor allows.
        cs = max(cs, 2.0 * float(np.float64(ms / capacity) ** 2))
    return ms, min(cs, sys.float_info.max)


class PostureNLP:
    """The NLP of one posture in z = (ε (6), a (6), β (4)), with analytic derivatives.

    ``AF`` (3, 6) and ``Aw`` (3, 4) are the lifted matrices (m), ``mext`` (3,) N·m.
    Unscaled: :meth:`cost` (the paper's J), :meth:`residual` (N·m). Scaled, in z:
    :meth:`objective` = J/c_s, :meth:`equality` = (M(β) F + M_ext)/m_s,
    :meth:`inequality` = r/√c_s, with their derivatives. :meth:`slsqp_functions` wraps
    them in the SLSQP variables u = z / D."""

    def __init__(self, AF, Aw, mext, params: Parameters):
        self.AF = np.asarray(AF, dtype=float)
        self.Aw = np.asarray(Aw, dtype=float)
        self.mext = np.asarray(mext, dtype=float)
        self.params = params
        self.fmax = np.asarray(params.fmax, dtype=float)
        self.ia = np.asarray(params.ia, dtype=float)
        self.em = float(params.strain_max)
        self.bmax = np.asarray(params.beta_max, dtype=float)
        #: m_s (N·m) and c_s (dimensionless), see the module doc.
        self.moment_scale, self.cost_scale = scales(self.AF, self.Aw, self.mext, params)
        #: Force-ratio scale √c_s.
        self.ratio_scale = float(np.sqrt(self.cost_scale))
        #: Variable scale D: SLSQP works in u = z / D.
        self.var_scale = np.concatenate([np.full(6, self.em * self.ratio_scale), np.full(6, self.ratio_scale),
                                         np.ones(4)])
        self.lower = np.concatenate([np.full(6, -self.em), np.zeros(6), np.zeros(4)])
        self.upper = np.concatenate([np.full(6, self.em), np.ones(6), self.bmax])
        self._key: bytes | None = None
        self._cache: tuple | None = None

    # ---------------------------------------------------------------- pieces
    def matrix(self, beta) -> np.ndarray:
        """M(θ, β), (3, 6) in m."""
        return equilibrium_matrix(self.AF, self.Aw, beta)

    def _parts(self, z) -> tuple:
        z = np.asarray(z, dtype=float)
        key = z.tobytes()
        if key != self._key or self._cache is None:
            eps, a, beta = z[:6], z[6:12], z[12:]
            f, f1 = active_force_length(eps, self.ia, derivatives=1)
            fp, fp1 = passive_force_length(eps, self.params.passive_b1, self.params.passive_b2, derivatives=1)
            # r = a f + fp and its derivatives ∂r/∂a = f, ∂r/∂ε = a f' + fp'.
            self._cache = (eps, a, beta, a * f + fp, f, a * f1 + fp1)
            self._key = key
        return self._cache

    # ---------------------------------------------------------------- unscaled
    def cost(self, z) -> float:
        """The paper's cost J(z) = Σ r² + a² + (ε/ε_max)² (unscaled)."""
        eps, a, _, r, _, _ = self._parts(z)
        return float(r @ r + a @ a + (eps @ eps) / self.em**2)

    def residual(self, z) -> np.ndarray:
        """M(θ, β) F + M_ext in N·m (unscaled), F = Fmax r."""
        _, _, beta, r, _, _ = self._parts(z)
        return self.matrix(beta) @ (self.fmax * r) + self.mext

    # ---------------------------------------------------------------- scaled, in z
    def objective(self, z) -> float:
        """J(z) / c_s."""
        return self.cost(z) / self.cost_scale

    def objective_grad(self, z) -> np.ndarray:
        """The gradient of :meth:`objective` in z."""
        eps, a, _, r, f, r_e = self._parts(z)
        g = np.zeros(16)
        g[:6] = 2.0 * r * r_e + 2.0 * eps / self.em**2
        g[6:12] = 2.0 * r * f + 2.0 * a
        return g / self.cost_scale  # J does not depend on β

    def equality(self, z) -> np.ndarray:
        """(M(θ, β) F + M_ext) / m_s."""
        return self.residual(z) / self.moment_scale

    def equality_jac(self, z) -> np.ndarray:
        """The Jacobian (3, 16) of :meth:`equality` in z."""
        _, _, beta, r, f, r_e = self._parts(z)
        M = self.matrix(beta)
        J = np.empty((3, 16))
        J[:, :6] = M * (self.fmax * r_e)
        J[:, 6:12] = M * (self.fmax * f)
        J[:, 12:] = self.Aw * (self.fmax * r)[BETA_COLUMNS]  # β_j multiplies only F_j
        return J / self.moment_scale

    def inequality(self, z) -> np.ndarray:
        """The force ratios r / √c_s (non-negative where feasible)."""
        return self._parts(z)[3] / self.ratio_scale

    def inequality_jac(self, z) -> np.ndarray:
        """The Jacobian (6, 16) of :meth:`inequality` in z."""
        _, _, _, _, f, r_e = self._parts(z)
        J = np.zeros((6, 16))
        J[:, :6] = np.diag(r_e)
        J[:, 6:12] = np.diag(f)
        return J / self.ratio_scale

    # ---------------------------------------------------------------- SLSQP
    def slsqp_functions(self) -> tuple:
        """``(fun, jac, constraints, bounds)`` in u = z / D, as passed to
        :func:`scipy.optimize.minimize`."""
        D = self.var_scale
        cons = [
            {"type": "eq", "fun": lambda u: self.equality(D * u), "jac": lambda u: self.equality_jac(D * u) * D},
            {"type": "ineq", "fun": lambda u: self.inequality(D * u),
             "jac": lambda u: self.inequality_jac(D * u) * D},
        ]
        bounds = list(zip(self.lower / D, self.upper / D, strict=True))
        return (lambda u: self.objective(D * u)), (lambda u: self.objective_grad(D * u) * D), cons, bounds

    def neutral_start(self) -> np.ndarray:
        """The neutral start: a = 0.05, ε = 0, β mid-box."""
        return np.concatenate([np.zeros(6), np.full(6, NEUTRAL_ACTIVATION), 0.5 * self.bmax])

    def random_start(self, rng) -> np.ndarray:
        """Uniform in the bounds."""
        return rng.uniform(self.lower, self.upper)

    def feasibility(self, z) -> tuple[bool, float]:
        """(feasible, residual N·m); see :data:`FEASIBILITY_TOL`."""
        res = float(np.abs(self.residual(z)).max())
        r = self._parts(z)[3]
        inside = bool(np.all(z >= self.lower) and np.all(z <= self.upper))
        ok = (res <= FEASIBILITY_TOL * self.moment_scale
              and bool(r.min() >= -FEASIBILITY_TOL * self.ratio_scale) and inside)
        return ok, res

    def solve(self, z0, ftol: float, maxiter: int) -> tuple[np.ndarray, dict]:
        """One SLSQP run from ``z0`` (clipped to the bounds). Returns (z, record), the
        record as in :attr:`DirectSolution.multistart` (without ``start``)."""
        D = self.var_scale
        z0 = np.clip(np.asarray(z0, dtype=float), self.lower, self.upper)
        fun, jac, cons, bounds = self.slsqp_functions()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(fun, z0 / D, jac=jac, method="SLSQP", bounds=bounds, constraints=cons,
                           options={"ftol": ftol, "maxiter": maxiter})
        z = np.clip(D * res.x, self.lower, self.upper)
        return z, self.run_record(z, bool(res.success), f"SLSQP: {res.message}", int(res.nit), "SLSQP")

    def run_record(self, z, converged: bool, failure: str, iterations: int, solver: str) -> dict:
        """The record of one local solve ending at ``z``: cost, whether the solver
        converged and the point is feasible (``success`` needs both), the equilibrium
        residual, the iterations and a message ("" on success, else ``failure`` or the
        infeasibility)."""
        finite = bool(np.all(np.isfinite(z)))
        converged = converged and finite
        feasible, resid = self.feasibility(z) if finite else (False, float("nan"))
        if converged and feasible:
            message = ""
        elif not converged:
            message = failure
        else:
            message = f"{solver} converged to an infeasible point (equilibrium residual {resid:.3e} N*m)"
        return {"cost": self.cost(z) if finite else float("nan"), "success": converged and feasible,
                "converged": converged, "feasible": feasible, "residual_Nm": resid,
                "iterations": iterations, "message": message}

    def zero_load_run(self) -> tuple[np.ndarray, dict]:
        """The exact answer of a posture without external moment (a = ε = 0, β mid-box)
        and its record; also the answer of a load below the checks' resolution
        (:func:`~relaxfinger.formulation.feasibility.negligible_load`), which says so."""
        z = self.neutral_start()
        z[6:12] = 0.0
        return z, {"cost": 0.0, "success": True, "converged": True, "feasible": True,
                   "residual_Nm": float(np.abs(self.residual(z)).max()), "iterations": 0,
                   "message": negligible_load_message(self.mext) if np.any(self.mext) else "", "start": "zero load"}


def posture_nlp(one: PostureBlock, params: Parameters) -> PostureNLP:
    """The NLP of one posture (a block without posture axis: its lifted matrices and
    its load ``one.mext`` (3,) N·m)."""
    return PostureNLP(one.AF, one.Aw, one.mext, params)


@dataclass
class DirectSolution:
    """A solution of the direct NLP for n postures, whatever local solver produced it.

    ``z`` (n, 16) the kept point of each posture (NaN where a solver broke down);
    ``iterations`` (n,) the solver's iterations (of the kept run with multistart, of all
    runs of the posture on a trajectory); ``messages`` "" on success and the reason
    otherwise; ``posture_time_s`` (n,); ``multistart[p]`` lists, for posture p, one dict
    per run: ``cost`` (the paper's cost at the returned point), ``success`` (the solver
    converged *and* the point is feasible), ``converged`` (the solver's own flag),
    ``feasible``, ``residual_Nm`` (largest |M F + M_ext|), ``iterations``, ``message``
    ("" on success) and ``start`` ("neutral", "warm", "random" or "zero load")."""

    z: np.ndarray
    iterations: np.ndarray
    messages: list[str]
    posture_time_s: np.ndarray
    multistart: list[list[dict]]

    def fields(self, params: Parameters) -> dict:
        """Every posture's answer in the paper's variables — ``point``, whose force N is
        ``hill_force(activation, strain)`` (possibly −1e-9 √c_s Fmax at worst) — with
        ``iterations``, ``messages``, ``posture_time_s`` and ``multistart``: the
        per-posture fields of a method's raw answer."""
        eps, act, beta = self.z[:, :6].copy(), self.z[:, 6:12].copy(), self.z[:, 12:].copy()
        return {"point": MusclePoint(hill_force(act, eps, params), act, eps, beta),
                "iterations": self.iterations, "messages": self.messages, "posture_time_s": self.posture_time_s,
                "multistart": self.multistart}


def _rank(rec: dict) -> tuple:
    cost = rec["cost"] if np.isfinite(rec["cost"]) else np.inf
    resid = rec["residual_Nm"] if np.isfinite(rec["residual_Nm"]) else np.inf
    return (not rec["success"], not rec["feasible"], cost, resid)


def _runs(nlp: PostureNLP, solve_one: LocalSolve, starts: int, rng_seed: int, previous) -> list:
    """Every run at one posture (see the module doc): ``previous`` is the warm start, or
    None; ``rng_seed`` seeds the random starts when ``starts`` > 1."""
    runs: list[tuple[np.ndarray, dict]] = []
    if negligible_load(nlp.mext):
        return [nlp.zero_load_run()]
    if starts == 1:
        if previous is not None:
            runs.append(_guarded(solve_one, nlp, previous, "warm"))
        if not runs or not runs[-1][1]["success"]:
            runs.append(_guarded(solve_one, nlp, nlp.neutral_start(), "neutral"))
        return runs
    rng = np.random.default_rng(rng_seed)
    for _ in range(starts):
        runs.append(_guarded(solve_one, nlp, nlp.random_start(rng), "random"))
    return runs


def _guarded(solve_one: LocalSolve, nlp: PostureNLP, z0, start: str) -> tuple[np.ndarray, dict]:
    """One local solve from ``z0`` with its ``start`` recorded; a solver that raises ends
    the run without a point, its error the run's message (one posture's error costs that
    run only)."""
    try:
        z, record = solve_one(nlp, z0)
    except Exception as exc:  # the local solver's error, whatever its kind
        first = next((line.strip() for line in str(exc).splitlines() if line.strip()), "")
        z = np.full(16, np.nan)
        record = nlp.run_record(z, False, f"the local solver stopped with an error: {type(exc).__name__}: {first}",
                                0, "")
    record["start"] = start
    return z, record


def solve_postures(block: PostureBlock, params: Parameters, solve_one: LocalSolve, starts: int = 1, seed: int = 0,
                   warm_start: bool = True, on_posture: Callable[[int, int], None] | None = None) -> DirectSolution:
    """Solve the direct NLP of every posture of ``block`` (its lifted matrices and loads)
    with ``solve_one(nlp, z0)``, one local solve of a :class:`PostureNLP` from ``z0``
    returning ``(z, record)``.

    A posture with no external moment has the exact answer a = ε = 0. With one start,
    each posture starts from the previous posture's solution when that succeeded (and
    ``warm_start``), and from the neutral start otherwise (or when the warm run fails);
    with N starts, from N seeded random points (``default_rng(seed + posture)``), keeping
    the best successful run. ``on_posture(done, n)`` is called after each posture."""
    AF, Aw = block.AF, block.Aw
    mext = np.atleast_2d(np.asarray(block.mext, dtype=float))
    n = AF.shape[0]
    starts = max(int(starts), 1)
    Z = np.full((n, 16), np.nan)
    iterations = np.zeros(n, dtype=int)
    messages = [""] * n
    posture_time = np.zeros(n)
    record: list[list[dict]] = []
    previous = None  # the previous posture's solution, when it succeeded
    for p in range(n):
        tp = time.perf_counter()
        nlp = PostureNLP(AF[p], Aw[p], mext[p], params)
        runs = _runs(nlp, solve_one, starts, int(seed) + p, previous if warm_start else None)
        k = min(range(len(runs)), key=lambda i: _rank(runs[i][1]))
        z, best = runs[k]
        Z[p] = z
        messages[p] = best["message"]
        iterations[p] = best["iterations"] if starts > 1 else sum(r["iterations"] for _, r in runs)
        previous = z if best["success"] else None
        record.append([r for _, r in runs])
        posture_time[p] = time.perf_counter() - tp
        if on_posture is not None:
            on_posture(p + 1, n)
    return DirectSolution(z=Z, iterations=iterations, messages=messages, posture_time_s=posture_time,
                          multistart=record)
