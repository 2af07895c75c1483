"""Solve a problem with any method and validate every answer.

    >>> from relaxfinger.io.problem import load_problem
    >>> from relaxfinger.pipeline import solve
    >>> result = solve(load_problem("problems/table2.toml"))      # doctest: +SKIP
    >>> result.postures[0].status                                 # doctest: +SKIP
    'optimal'

Every method has the signature ``method(theta, mext, params, options) -> RawSolution``;
:func:`solve` then checks each returned point independently (:mod:`relaxfinger.certificate.check`),
computes the neural activations, and for a point that fails the checks asks the
feasibility LPs whether the load can be balanced at all.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from typing import Any, Callable, Iterator

import cvxpy as cp
import numpy as np

from .model.activation import neural_from_activation
from .certificate.certify import GAP_TOLERANCE, Certificate, certify as certify_answer
from .certificate.check import BOUNDS_TOL, HILL_TOL_N, paper_cost, residuals
from .model.extensor import lifted_matrices
from .formulation.feasibility import diagnose_all
from .certificate.identifiability import beta_intervals
from .model.params import BETA_INDEX
from .results import STATUSES, PostureColumns, Postures, SolveResult, length_change_m
from .methods.base import RawSolution, SolverOptions, progress


def _alternating(*args):
    from .methods.alternating import solve_alternating
    return solve_alternating(*args)


def _slsqp(*args):
    from .methods.slsqp import solve_slsqp
    return solve_slsqp(*args)


def _lifted(*args):
    from .methods.lifted import solve_lifted
    return solve_lifted(*args)


def _ipopt(*args):
    try:
        from .methods.ipopt import solve_ipopt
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


#: Postures per chunk of a long trial: each chunk is solved, checked, certified and
#: written before the next, so memory stays bounded; a problem of up to this many
#: postures is one chunk. A chunk's answer depends on the chunk only.
CHUNK_SIZE = 10_000


def chunk_bounds(n: int, size: int = CHUNK_SIZE) -> list[tuple[int, int]]:
    """The chunks of ``n`` postures, (start, stop) each: as few as hold at most ``size``
    postures, of sizes that differ by one at most (no short last chunk)."""
    if size < 1:
        raise UsageError(f"the chunk size must be at least 1, got {size}")
    k = max(1, -(-n // size))
    edges = [n * i // k for i in range(k + 1)]
    return list(zip(edges[:-1], edges[1:]))


def sub_problem(problem, start: int, stop: int):
    """The postures ``start`` … ``stop − 1`` of ``problem`` as a problem of their own."""
    if start == 0 and stop == problem.n:
        return problem
    sl = slice(start, stop)
    return dataclasses.replace(
        problem, theta=problem.theta[sl], mext=problem.mext[sl],
        fingertip_force=None if problem.fingertip_force is None else problem.fingertip_force[sl],
        times=None if problem.times is None else problem.times[sl])


@dataclasses.dataclass
class ChunkResult:
    """One chunk's validated answers (its rows start at ``columns.start``) and what the
    run's document sums or lists over chunks."""

    columns: PostureColumns
    solve_time_s: float
    certificate_time_s: float
    validation_time_s: float | None = None
    trace: list | None = None
    multistart: list | None = None
    multistart_summary: list | None = None


def solve_chunk(problem, start: int, method: str, options: SolverOptions, certify: bool = True) -> ChunkResult:
    """Solve, check and certify every posture of ``problem`` (a chunk whose first
    posture is posture ``start`` of the run). The answer depends on the chunk only, not
    on what ran before it in the process (the alternation's stacks are chosen from the
    chunk's postures alone), so a Dask worker gives the same bits as this process."""
    t0 = time.perf_counter()
    raw = METHODS[method](problem.theta, problem.mext, problem.params, options)
    out = assemble_chunk(problem, method, options, raw, certify, start)
    out.validation_time_s = time.perf_counter() - t0 - raw.time_s
    return out


def iter_chunks(problem, method: str, options: SolverOptions, certify: bool = True, chunk_size: int = CHUNK_SIZE,
                client=None, bar=None, task=None) -> Iterator[ChunkResult]:
    """The chunks of ``problem``'s answer (:func:`chunk_bounds`) in order, each as soon
    as it and those before it are done. With a ``dask.distributed`` client the chunks
    run as tasks on its workers (a task whose worker dies runs again elsewhere, so no
    posture is lost), else here one after the other; both give the same numbers.
    ``task`` replaces :func:`solve_chunk` (same signature)."""
    task = task or solve_chunk
    bounds = chunk_bounds(problem.n, chunk_size)
    if client is None:
        for start, stop in bounds:
            with bar.solving(start) if bar else contextlib.nullcontext():
                chunk = task(sub_problem(problem, start, stop), start, method, options, certify)
            if bar:
                bar.advance(solved=len(chunk.columns), certified=len(chunk.columns))
            yield chunk
        return
    yield from _chunks_on_dask(client, problem, method, options, certify, bounds, bar, task)


def _chunks_on_dask(client, problem, method, options, certify, bounds, bar, task) -> Iterator[ChunkResult]:
    from distributed import as_completed

    quiet = dataclasses.replace(options, progress=False)  # a worker's stderr is nobody's terminal
    # Each task carries its postures: a task's arguments survive the death of a worker.
    futures = [client.submit(task, sub_problem(problem, a, b), a, method, quiet, certify,
                             pure=False, retries=3) for a, b in bounds]
    order = {f.key: i for i, f in enumerate(futures)}
    if bar:
        bar.doing("on the Dask workers")
    arrived: dict[int, ChunkResult] = {}
    following = 0
    for future in as_completed(futures):
        i = order[future.key]
        arrived[i] = future.result()
        future.release()
        if bar:
            n = len(arrived[i].columns)
            bar.advance(solved=n, certified=n)
            bar.doing("on the Dask workers")
        while following in arrived:  # written in chunk order
            yield arrived.pop(following)
            following += 1


def solve(problem, method: str = "alternating", options: SolverOptions | None = None,
          certify: bool = True, *, workspace=None, chunk_size: int = CHUNK_SIZE, client=None,
          on_chunk=None) -> SolveResult:
    """Solve every posture of ``problem`` (a :class:`~relaxfinger.io.problem.Problem`) with
    ``method`` and validate the answers; with ``certify`` (the default) every optimal
    posture also gets a proven lower bound on its global optimum. Raises
    :class:`UsageError` for unknown names.

    The postures are solved in chunks of at most ``chunk_size`` (:func:`iter_chunks`;
    on the Dask ``client``'s workers if given); ``on_chunk(columns)`` receives each
    chunk's :class:`~relaxfinger.results.PostureColumns` in order, e.g. to write it."""
    options = options or SolverOptions()
    check_names(method, options.qp_solver)
    options = dataclasses.replace(options, qp_solver=options.qp_solver.upper())
    chunk_bounds(problem.n, chunk_size)  # a bad size before any work
    stages = ("solved",) + (("certified",) if certify else ()) + (("written",) if on_chunk else ())
    chunks = []
    with progress.pipeline(problem.n, problem.name, options.progress and problem.n > 1, stages) as bar:
        for chunk in iter_chunks(problem, method, options, certify, chunk_size, client, bar):
            chunks.append(chunk)
            if on_chunk:
                bar.doing("writing")
                on_chunk(chunk.columns)
                chunk.columns.release_text()
                bar.advance(written=len(chunk.columns))
    return _result(problem, method, options, chunks)


def _result(problem, method: str, options: SolverOptions, chunks: list[ChunkResult]) -> SolveResult:
    """The run's result from its chunks: answers by column, times summed."""
    opts = {k: v for k, v in dataclasses.asdict(options).items() if k not in ("progress",)}
    traces = [c.trace for c in chunks]
    result = SolveResult(problem=problem.name, method=method,
                         qp_solver=options.qp_solver if method == "alternating" else None,
                         postures=Postures([c.columns for c in chunks]),
                         time_s=sum(c.solve_time_s for c in chunks), options=opts,
                         warnings=list(problem.warnings),
                         trace=None if any(t is None for t in traces) else [r for t in traces for r in t])
    result.extra["certificate_time_s"] = sum(c.certificate_time_s for c in chunks)
    if all(c.multistart is not None for c in chunks):
        result.extra["multistart"] = [r for c in chunks for r in c.multistart]
        result.extra["multistart_summary"] = [r for c in chunks for r in c.multistart_summary]
    if all(c.validation_time_s is not None for c in chunks):  # the document's last key, as before
        result.extra["validation_time_s"] = sum(c.validation_time_s for c in chunks)
    return result


def assemble(problem, method: str, options: SolverOptions, raw: RawSolution, certify: bool = True) -> SolveResult:
    """Validate a method's raw answer for every posture of ``problem`` and build the
    result (one chunk)."""
    chunk = assemble_chunk(problem, method, options, raw, certify, 0)
    return _result(problem, method, options, [chunk])


#: Postures certified at a time within a chunk: the certificate's work arrays grow with
#: the postures it is given (about 0.2 MB each), and it treats each posture on its own.
CERTIFY_BLOCK = 1_000


def _certificate(problem, arms, F, a, e, beta, ok, raw):
    """The certificate of the answers ``ok`` (relaxfinger.certificate.certify), ``CERTIFY_BLOCK``
    postures at a time."""
    n = problem.n
    lam = raw.lam if raw.lam is not None else np.full((n, 3), np.nan)
    parts = []
    for b0 in range(0, n, CERTIFY_BLOCK):
        b = slice(b0, min(n, b0 + CERTIFY_BLOCK))
        AF, Aw = lifted_matrices(arms[b], problem.params)
        parts.append(certify_answer(problem.theta[b], problem.mext[b], AF, Aw, problem.params, F[b], a[b], e[b],
                                    beta[b], ok[b], lam=lam[b]))
        progress.passed("certified", b.stop - b.start)
    if len(parts) == 1:
        return parts[0]
    return Certificate(
        lower=np.concatenate([c.lower for c in parts]),
        better={b0 + p: v for b0, c in zip(range(0, n, CERTIFY_BLOCK), parts) for p, v in c.better.items()},
        stage=[s for c in parts for s in c.stage], nodes=np.concatenate([c.nodes for c in parts]),
        reason=[r for c in parts for r in c.reason])


def _no_answer(k: int, diagnosis: dict | None, res, message: str) -> tuple[int, dict, str]:
    """Status (index into STATUSES), diagnosis and message of posture ``k``, whose
    answer failed the checks: infeasible where the feasibility LPs (``diagnosis``, from
    :func:`~relaxfinger.formulation.feasibility.diagnose_all`) say the load cannot be balanced, else
    failed, naming the checks."""
    if diagnosis is not None:
        return STATUSES.index("infeasible"), diagnosis, diagnosis["message"]
    failed = [name for name, v, tol in (("equilibrium", res.equilibrium_Nm[k], res.equilibrium_tol_Nm[k]),
                                        ("Hill relation", res.hill_N[k], HILL_TOL_N),
                                        ("bounds", res.bounds[k], BOUNDS_TOL)) if not (v <= tol)]
    diagnosis = {"kind": "failed", "message": f"the returned point fails relaxfinger's checks: {', '.join(failed)}"
                 + (f" ({message})" if message else ""), "checks_failed": failed}
    return STATUSES.index("failed"), diagnosis, diagnosis["message"]


def assemble_chunk(problem, method: str, options: SolverOptions, raw: RawSolution, certify: bool = True,
                   start: int = 0) -> ChunkResult:
    """Validate a method's raw answer for the postures of ``problem`` (posture ``start``
    of the run onwards) and keep them by column."""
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
    # (relaxfinger.certificate.certify). A cheaper point found on the way replaces the answer of the
    # convex pipeline; a baseline keeps its own answer and its own gap.
    lower = np.full(n, np.nan)
    t_cert = time.perf_counter()
    cert = None
    method_cost = {}
    if ok.any() and certify:
        cert = _certificate(problem, arms, F, a, e, beta, ok, raw)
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
    status = np.zeros(n, dtype=np.int8)
    messages = list(raw.messages) if raw.messages else [""] * n
    diagnoses = {}
    failed_rows = np.flatnonzero(~ok)
    found = diagnose_all(problem.theta[failed_rows], problem.mext[failed_rows], params)
    for k, diagnosis in zip(failed_rows.tolist(), found):
        status[k], diagnoses[k], messages[k] = _no_answer(k, diagnosis, res, messages[k])
    certified = raw.certified if raw.certified is not None else np.zeros(n, dtype=bool)
    columns = PostureColumns(
        start=start, angles_rad=problem.theta, mext_Nm=problem.mext, moment_arms_m=arms, force_N=F, activation=a,
        strain=e, length_change_m=length_change_m(e, params), neural_activation=u, beta=beta_rep, cost=cost,
        residuals={"equilibrium_Nm": np.asarray(res.equilibrium_Nm, dtype=float),
                   "hill_N": np.asarray(res.hill_N, dtype=float), "bounds": np.asarray(res.bounds, dtype=float)},
        iterations=np.asarray(raw.iterations, dtype=np.int64),
        time_s=None if raw.posture_time_s is None else np.asarray(raw.posture_time_s, dtype=float),
        status=status, certified=np.asarray(certified, dtype=bool) & ok,
        lower_bound=np.where(ok & np.isfinite(lower), lower, np.nan), beta_interval=intervals, message=messages,
        diagnosis=diagnoses)
    if cert is not None:
        columns.tolerance, columns.closed_by, columns.reason = GAP_TOLERANCE, list(cert.stage), list(cert.reason)
        columns.nodes, columns.method_cost = np.asarray(cert.nodes, dtype=np.int64), method_cost
    chunk = ChunkResult(columns, raw.time_s, certificate_time, trace=raw.trace)
    multistart = getattr(raw, "multistart", None)
    if multistart is not None and options.starts > 1:
        chunk.multistart = multistart
        chunk.multistart_summary = [
            multistart_summary(runs, float(lb) if np.isfinite(lb) else None)
            for runs, lb in zip(multistart, columns.lower_bound)]
    return chunk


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
