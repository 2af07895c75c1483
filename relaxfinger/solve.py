"""Solve a problem with any method and validate every answer.

    >>> from relaxfinger.problem import load_problem
    >>> from relaxfinger.solve import solve
    >>> result = solve(load_problem("problems/table2.toml"))      # doctest: +SKIP
    >>> result.postures[0].status                                 # doctest: +SKIP
    'optimal'

Every method has the signature ``method(theta, mext, params, options) -> RawSolution``;
:func:`solve` then checks each returned point independently (:mod:`relaxfinger.check`),
computes the neural activations, and for a point that fails the checks asks the
feasibility LPs whether the load can be balanced at all.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable

import cvxpy as cp
import numpy as np

from .activation import neural_from_activation
from .certify import GAP_TOLERANCE, certify as certify_answer
from .check import BOUNDS_TOL, HILL_TOL_N, paper_cost, residuals
from .extensor import lifted_matrices
from .feasibility import diagnose_all
from .identifiability import beta_intervals
from .params import BETA_INDEX
from .results import PostureResult, SolveResult, length_change_m
from .solvers.base import RawSolution, SolverOptions


def _alternating(*args):
    from .solvers.alternating import solve_alternating
    return solve_alternating(*args)


def _slsqp(*args):
    from .solvers.slsqp import solve_slsqp
    return solve_slsqp(*args)


def _lifted(*args):
    from .solvers.lifted import solve_lifted
    return solve_lifted(*args)


def _ipopt(*args):
    try:
        from .solvers.ipopt import solve_ipopt
    except ImportError as exc:
        raise UsageError(str(exc)) from None
    return solve_ipopt(*args)


#: The methods of this version, by name.
METHODS: dict[str, Callable[..., RawSolution]] = {"alternating": _alternating, "lifted": _lifted, "slsqp": _slsqp,
                                                  "ipopt": _ipopt}
#: Methods of the contract that this version does not provide yet.
PLANNED_METHODS: tuple[str, ...] = ()


#: Methods whose answer is replaced by a cheaper point the certificate finds.
ADOPT_BETTER = ("alternating", "lifted")


def _certificate_record(cert, k: int, method_cost: float | None) -> dict:
    """The JSON record of posture ``k``'s certificate."""
    out = {"tolerance": GAP_TOLERANCE, "closed_by": cert.stage[k], "nodes": int(cert.nodes[k])}
    if cert.reason[k]:
        out["reason"] = cert.reason[k]
    if method_cost is not None:
        out["method_cost"] = method_cost
        out["improved"] = True
    return out


class UsageError(ValueError):
    """An unknown method or QP solver: the message lists the valid names."""


def qp_solvers() -> list[str]:
    """CVXPY QP solvers installed here (the alternating method accepts any of them)."""
    qp = {"CLARABEL", "OSQP", "SCS", "ECOS", "PIQP", "PROXQP", "HIGHS", "CVXOPT", "GUROBI", "MOSEK", "CPLEX", "DAQP", "QOCO"}
    return sorted(s for s in cp.installed_solvers() if s in qp)


def check_names(method: str, qp_solver: str | None) -> None:
    if method not in METHODS:
        extra = f" ('{method}' is planned, not in this version)" if method in PLANNED_METHODS else ""
        raise UsageError(f"unknown method '{method}'{extra}; valid methods: {', '.join(METHODS)}")
    if qp_solver is not None and method == "alternating" and qp_solver.upper() not in qp_solvers():
        raise UsageError(f"QP solver '{qp_solver}' is not installed; installed QP solvers: {', '.join(qp_solvers())}")


def solve(problem, method: str = "alternating", options: SolverOptions | None = None,
          certify: bool = True) -> SolveResult:
    """Solve every posture of ``problem`` (a :class:`~relaxfinger.problem.Problem`) with
    ``method`` and validate the answers; with ``certify`` (the default) every optimal
    posture also gets a proven lower bound on its global optimum. Raises
    :class:`UsageError` for unknown names."""
    options = options or SolverOptions()
    check_names(method, options.qp_solver)
    options = dataclasses.replace(options, qp_solver=options.qp_solver.upper())
    params = problem.params
    t0 = time.perf_counter()
    raw = METHODS[method](problem.theta, problem.mext, params, options)
    solve_time = raw.time_s
    result = assemble(problem, method, options, raw, certify=certify)
    result.time_s = solve_time
    result.extra["validation_time_s"] = time.perf_counter() - t0 - solve_time
    return result


def assemble(problem, method: str, options: SolverOptions, raw: RawSolution, certify: bool = True) -> SolveResult:
    """Validate a method's raw answer and build the result."""
    params = problem.params
    n = problem.n
    F = np.asarray(raw.force, dtype=float)
    a = np.asarray(raw.activation, dtype=float)
    e = np.asarray(raw.strain, dtype=float)
    beta = np.asarray(raw.beta, dtype=float)
    res = residuals(problem.theta, problem.mext, F, a, e, beta, params)
    ok = res.passed()
    arms = problem.moment_arms_m
    # Where the answer is optimal: a proven lower bound on the posture's global optimum
    # (relaxfinger.certify). A cheaper point found on the way replaces the answer of the
    # convex pipeline; a baseline keeps its own answer and its own gap.
    lower = np.full(n, np.nan)
    t_cert = time.perf_counter()
    cert = None
    method_cost = {}
    if ok.any() and certify:
        AF, Aw = lifted_matrices(arms, params)
        cert = certify_answer(problem.theta, problem.mext, AF, Aw, params, F, a, e, beta, ok, lam=raw.lam)
        lower = cert.lower
        if method in ADOPT_BETTER and cert.better:
            F, a, e, beta = F.copy(), a.copy(), e.copy(), beta.copy()
            old_cost = paper_cost(F, a, e, params)
            for p, (Fp, ap, ep, bp) in cert.better.items():
                method_cost[p] = float(old_cost[p])
                F[p], a[p], e[p], beta[p] = Fp, ap, ep, bp
            res = residuals(problem.theta, problem.mext, F, a, e, beta, params)
            ok = res.passed()
    cost = paper_cost(F, a, e, params)
    with np.errstate(invalid="ignore"):
        u = neural_from_activation(np.clip(np.nan_to_num(a), 0.0, 1.0), params.shape_A)
    # β of a muscle without force is not identified by the answer.
    identified = F[:, list(BETA_INDEX)] > 1e-9 * params.fmax[list(BETA_INDEX)]
    beta_rep = np.where(identified, beta, np.nan)
    # Where the answer is optimal, how far each β can move without changing it.
    intervals = np.full((n, 4, 2), np.nan)
    if ok.any():
        intervals[ok] = beta_intervals(problem.theta[ok], F[ok], problem.mext[ok], params, unbalanced="nan")
    certificate_time = time.perf_counter() - t_cert
    postures = []
    certified = raw.certified if raw.certified is not None else np.zeros(n, dtype=bool)
    failed_rows = np.flatnonzero(~ok)
    diagnoses = dict(zip(failed_rows, diagnose_all(problem.theta[failed_rows], problem.mext[failed_rows], params)))
    for k in range(n):
        status = "optimal" if ok[k] else "failed"
        diagnosis = None
        message = raw.messages[k] if raw.messages else ""
        if not ok[k]:
            diagnosis = diagnoses[k]
            if diagnosis is not None:
                status = "infeasible"
                message = diagnosis["message"]
            else:
                failed = [name for name, v, tol in (("equilibrium", res.equilibrium_Nm[k], res.equilibrium_tol_Nm[k]),
                                                    ("Hill relation", res.hill_N[k], HILL_TOL_N),
                                                    ("bounds", res.bounds[k], BOUNDS_TOL)) if not (v <= tol)]
                diagnosis = {"kind": "failed", "message": f"the returned point fails relaxfinger's checks: {', '.join(failed)}"
                             + (f" ({message})" if message else ""), "checks_failed": failed}
                message = diagnosis["message"]
        postures.append(PostureResult(
            index=k, status=status, angles_rad=problem.theta[k], mext_Nm=problem.mext[k], moment_arms_m=arms[k],
            force_N=F[k], activation=a[k], strain=e[k], length_change_m=length_change_m(e[k], params),
            neural_activation=u[k], beta=beta_rep[k], cost=float(cost[k]),
            residuals={"equilibrium_Nm": float(res.equilibrium_Nm[k]), "hill_N": float(res.hill_N[k]),
                       "bounds": float(res.bounds[k])},
            iterations=int(raw.iterations[k]),
            time_s=None if raw.posture_time_s is None else float(raw.posture_time_s[k]),
            certified=bool(certified[k]) and bool(ok[k]), diagnosis=diagnosis, message=message,
            beta_interval=intervals[k] if ok[k] and np.all(np.isfinite(intervals[k])) else None,
            lower_bound=float(lower[k]) if ok[k] and np.isfinite(lower[k]) else None,
            certificate=None if cert is None or not ok[k] else _certificate_record(cert, k, method_cost.get(k)),
        ))
    opts = {k: v for k, v in dataclasses.asdict(options).items() if k not in ("progress",)}
    result = SolveResult(problem=problem.name, method=method,
                         qp_solver=options.qp_solver if method == "alternating" else None,
                         postures=postures, time_s=raw.time_s, options=opts, warnings=list(problem.warnings),
                         trace=raw.trace)
    result.extra["certificate_time_s"] = certificate_time
    multistart = getattr(raw, "multistart", None)
    if multistart is not None and options.starts > 1:
        result.extra["multistart"] = multistart
        result.extra["multistart_summary"] = [
            multistart_summary(runs, p.lower_bound) for runs, p in zip(multistart, postures)]
    return result


def solver_options_from(problem, overrides: dict[str, Any]) -> SolverOptions:
    """SolverOptions from a problem's ``[solver]`` table, then the given overrides
    (None values are ignored): what the CLI uses."""
    table = dict(problem.solver)
    table.pop("method", None)
    kw: dict[str, Any] = {}
    for key in ("qp_solver", "tolerance", "max_iterations", "starts", "seed"):
        if key in table:
            kw[key] = table[key]
    kw.update({k: v for k, v in overrides.items() if v is not None})
    return SolverOptions(**kw)


def multistart_summary(runs: list[dict], lower_bound: float | None, rtol: float = 1e-7) -> dict:
    """The spread of one posture's local optima from random starts: how many runs ended
    at a feasible point, how many distinct costs they reached (equal to ``rtol``), the
    best and worst, the share of runs within ``rtol`` of the best, and — against the
    posture's proven lower bound — how far the best and the worst can be from the
    global optimum at most."""
    costs = np.array(sorted(r["cost"] for r in runs if r.get("success") and np.isfinite(r["cost"])))
    out: dict[str, Any] = {"runs": len(runs), "succeeded": int(costs.size)}
    if costs.size == 0:
        return out
    distinct = 1 + int(np.sum(np.diff(costs) > rtol * np.maximum(np.abs(costs[1:]), 1e-300)))
    best, worst = float(costs[0]), float(costs[-1])
    out.update({"distinct_optima": distinct, "best_cost": best, "worst_cost": worst,
                "share_at_best": float(np.mean(costs <= best * (1 + rtol)))})
    if lower_bound is not None and lower_bound > 0:
        out["best_gap_to_bound"] = (best - lower_bound) / best
        out["worst_gap_to_bound"] = (worst - lower_bound) / worst
    return out
