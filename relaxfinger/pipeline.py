"""Solve a problem with any method and validate every answer.

    >>> from relaxfinger.io.problem import load_problem
    >>> from relaxfinger.pipeline import solve
    >>> result = solve(load_problem("problems/table2.toml"))      # doctest: +SKIP
    >>> result.postures[0].status == "optimal"                    # doctest: +SKIP
    True

Every method (:data:`relaxfinger.methods.METHODS`) has the signature
``method(block, params, options, workspace) -> RawSolution``
(:data:`relaxfinger.methods.SOLVE_SIGNATURE`), ``block`` the chunk's
:class:`~relaxfinger.formulation.block.PostureBlock`: its angles, loads, moment arms and
lifted matrices, made once per chunk (:func:`solve_chunk`) and handed to the method, the
certificate, the β intervals and the feasibility LPs. :func:`solve` then
checks each returned point independently (:mod:`relaxfinger.certificate.check`, from the
moment arms, not the block's matrices), computes the neural activations, and for a point
that fails the checks asks the feasibility LPs whether the load can be balanced at all.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from .certificate.certify import GAP_TOLERANCE, CheckedAnswer, LowerBounds
from .certificate.certify import certify as certify_answer
from .certificate.check import onto_bounds, paper_cost, residuals
from .certificate.identifiability import beta_intervals
from .formulation.block import PostureBlock
from .formulation.feasibility import diagnose_all
from .methods import METHODS, PLANNED_METHODS, installed_qp_solvers
from .methods.base import (
    AlternatingOptions,
    NlpOptions,
    Options,
    RawSolution,
    UsageError,
    check_flag,
    check_instance,
    iteration_limit_fault,
    join_solutions,
    progress,
)
from .methods.workspace import Workspace
from .model.activation import neural_from_activation
from .model.params import BETA_INDEX, Parameters, nearest, one_of
from .model.point import MusclePoint
from .model.problem import Problem
from .results import STATUSES, Diagnosis, PostureColumns, Postures, SolveResult, Status, length_change_m

#: The keys of :func:`solver_options_from`'s overrides: a problem file's ``[solver]``
#: settings (but the method) and the common options.
SOLVER_OPTIONS = ("qp_solver", "tolerance", "max_iterations", "starts", "seed", "trace", "progress", "warm_start")


def check_names(method: str, qp_solver: str | None) -> None:
    """Raise :class:`UsageError` unless ``method`` is a method of this version and
    ``qp_solver`` (for a method that takes one) is installed here."""
    if not isinstance(method, str):
        raise UsageError(f"method: expected a method name ({', '.join(METHODS)}), got a {type(method).__name__}")
    if qp_solver is not None and not isinstance(qp_solver, str):
        raise UsageError(f"qp_solver: expected a QP solver's name, got a {type(qp_solver).__name__}")
    if method not in METHODS:
        extra = f" ('{method}' is planned, not in this version)" if method in PLANNED_METHODS else ""
        raise UsageError(f"unknown method '{method}'{extra}; valid methods: {', '.join(METHODS)}"
                         + nearest(method, tuple(METHODS)))
    if qp_solver is not None and METHODS[method].qp_solver and qp_solver.upper() not in installed_qp_solvers():
        installed = installed_qp_solvers()
        raise UsageError(f"QP solver '{qp_solver}' is not installed; installed QP solvers: "
                         f"{', '.join(installed)}{nearest(qp_solver, installed)}")


def _check_solve_arguments(problem, options, certify, workspace, chunk_size, on_chunk) -> None:
    """The arguments of :func:`solve` of the right types (before any work)."""
    check_instance("problem", problem, Problem, "relaxfinger.load_problem(path) reads a problem file; "
                   "relaxfinger.problem_from_arrays builds one in code")
    if options is not None:
        check_instance("options", options, Options, "e.g. relaxfinger.Options(alternating="
                       "relaxfinger.AlternatingOptions(qp_solver='OSQP'))")
    check_flag("certify", certify)
    if workspace is not None:
        check_instance("workspace", workspace, Workspace)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int):
        raise UsageError(f"chunk_size: expected an integer ≥ 1, got a {type(chunk_size).__name__}")
    if on_chunk is not None and not callable(on_chunk):
        raise UsageError(f"on_chunk: expected a function of a chunk's columns, got a {type(on_chunk).__name__}")


def check_iterations(options: Options) -> None:
    """Raise :class:`UsageError` unless both ``max_iterations`` of ``options`` (the
    alternation's sweeps, the direct NLP's iterations) are integers from 1 to
    :data:`~relaxfinger.methods.base.MAX_ITERATIONS`."""
    for group in ("alternating", "nlp"):
        fault = iteration_limit_fault(getattr(options, group).max_iterations)
        if fault:
            raise UsageError(f"options.{group}.max_iterations: {fault}")


def run_method(method: str, block: PostureBlock, params: Parameters, options: Options,
               workspace: Workspace) -> RawSolution:
    """The raw answer of ``method`` for the postures of ``block`` with the parameters
    ``params``, the method given its own options (:meth:`Options.for_method`). A method
    whose packages are missing is a :class:`UsageError` saying how to install them."""
    spec = METHODS[method]
    try:
        solve_with = spec.solve_function()
    except ImportError as exc:
        if not spec.requires:
            raise
        raise UsageError(str(exc)) from None
    return solve_with(block, params, options.for_method(spec.options_group), workspace)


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
    return list(zip(edges[:-1], edges[1:], strict=True))


def sub_problem(problem, start: int, stop: int):
    """The postures ``start`` … ``stop − 1`` of ``problem`` as a problem of their own."""
    if start == 0 and stop == problem.n:
        return problem
    return problem.rows(start, stop)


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


def error_text(exc: BaseException, limit: int = 300) -> str:
    """A solver's error as one line: its type and the first line of its message (an
    option dump or a traceback below it is left out), at most ``limit`` characters."""
    first = next((line.strip() for line in str(exc).splitlines() if line.strip()), "")
    text = f"{type(exc).__name__}: {first}" if first else type(exc).__name__
    return text if len(text) <= limit else text[:limit - 1] + "…"


def in_pieces(run, start: int, stop: int, fail) -> list:
    """``[run(start, stop)]`` for the postures ``start`` … ``stop − 1``; where that raises
    (anything but a :class:`UsageError`), the pieces of its two halves in order, down to
    single postures, a posture that raises alone standing as ``fail(k, exc)``. So one
    posture's solver error costs that posture only, and a group that fails as a whole
    costs about twice its solves."""
    try:
        return [run(start, stop)]
    except UsageError:
        raise
    except Exception as exc:  # a solver's error, whatever its kind: it costs its posture only
        if stop - start <= 1:
            return [fail(start, exc)]
    mid = (start + stop) // 2
    return in_pieces(run, start, mid, fail) + in_pieces(run, mid, stop, fail)


def run_method_isolated(method: str, block: PostureBlock, params: Parameters, options: Options,
                        workspace: Workspace) -> RawSolution:
    """:func:`run_method`, where a method that raises is run again on each half of the
    postures (:func:`in_pieces`): a posture at which it still raises has no point, and
    the error as its message."""
    n = block.mext.shape[0]

    def run(a: int, b: int) -> RawSolution:
        return run_method(method, block if (a, b) == (0, n) else block.rows(slice(a, b)), params, options, workspace)

    def fail(k: int, exc: Exception) -> RawSolution:
        return RawSolution.without_point(1, f"{method} stopped with an error at this posture: {error_text(exc)}")

    return join_solutions(in_pieces(run, 0, n, fail))


def solve_chunk(problem: Problem, start: int, method: str, options: Options, certify: bool = True,
                workspace: Workspace | None = None) -> ChunkResult:
    """Solve, check and certify every posture of ``problem`` (a chunk whose first
    posture is posture ``start`` of the run), in ``workspace`` (a new one when None, as
    on a Dask worker). The answer depends on the chunk only, not on what ran before it
    in the process or the workspace (the alternation's stacks are chosen from the
    chunk's postures alone), so a Dask worker gives the same bits as this process. A
    solver error costs only the postures it happens at (:func:`run_method_isolated`).
    The chunk's :class:`PostureBlock` is made here, once, for the method and the
    validation alike."""
    t0 = time.perf_counter()
    block = PostureBlock.of(problem)
    raw = run_method_isolated(method, block, problem.params, options, Workspace() if workspace is None else workspace)
    out = assemble_chunk(problem, block, method, options, raw, certify, start)
    out.validation_time_s = time.perf_counter() - t0 - raw.time_s
    return out


def iter_chunks(problem: Problem, method: str, options: Options, certify: bool = True, chunk_size: int = CHUNK_SIZE,
                client=None, bar=None, workspace: Workspace | None = None) -> Iterator[ChunkResult]:
    """The chunks of ``problem``'s answer (:func:`chunk_bounds`) in order, each as soon
    as it and those before it are done (:func:`solve_chunk` each). With a
    ``dask.distributed`` client the chunks run as tasks on its workers (a task whose
    worker dies runs again elsewhere, so no posture is lost; each task has a workspace
    of its own), else here one after the other in ``workspace``; both give the same
    numbers."""
    bounds = chunk_bounds(problem.n, chunk_size)
    if client is not None:
        yield from _chunks_on_dask(client, problem, method, options, certify, bounds, bar)
        return
    workspace = Workspace() if workspace is None else workspace
    for start, stop in bounds:
        with bar.solving(start) if bar else contextlib.nullcontext():
            chunk = solve_chunk(sub_problem(problem, start, stop), start, method, options, certify, workspace)
        if bar:
            bar.advance(solved=len(chunk.columns), certified=len(chunk.columns))
        yield chunk


def _chunks_on_dask(client, problem, method, options, certify, bounds, bar) -> Iterator[ChunkResult]:
    from distributed import as_completed

    quiet = dataclasses.replace(options, progress=False)  # a worker's stderr is nobody's terminal
    # Each task carries its postures: a task's arguments survive the death of a worker.
    futures = [client.submit(solve_chunk, sub_problem(problem, a, b), a, method, quiet, certify, None,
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


def solve(problem: Problem, method: str = "alternating", options: Options | None = None, certify: bool = True, *,
          workspace: Workspace | None = None, chunk_size: int = CHUNK_SIZE, client=None, on_chunk=None) -> SolveResult:
    """Solve every posture of ``problem`` (a :class:`~relaxfinger.model.problem.Problem`)
    with ``method`` and validate the answers; with ``certify`` (the default) every
    optimal posture also gets a proven lower bound on its global optimum. Raises
    :class:`UsageError` for unknown names.

    The postures are solved in chunks of at most ``chunk_size`` (:func:`iter_chunks`;
    on the Dask ``client``'s workers if given); ``on_chunk(columns)`` receives each
    chunk's :class:`~relaxfinger.results.PostureColumns` in order, e.g. to write it.
    What the methods build (QP stacks, NLPs) is kept in ``workspace`` (a new one when
    None): a caller that solves again passes the same one to skip the building."""
    _check_solve_arguments(problem, options, certify, workspace, chunk_size, on_chunk)
    options = options or Options()
    check_names(method, options.qp_solver)
    check_iterations(options)
    options = dataclasses.replace(
        options, alternating=dataclasses.replace(options.alternating, qp_solver=options.qp_solver.upper()))
    chunk_bounds(problem.n, chunk_size)  # a bad size before any work
    workspace = Workspace() if workspace is None else workspace
    stages = ("solved",) + (("certified",) if certify else ()) + (("written",) if on_chunk else ())
    chunks = []
    with progress.pipeline(problem.n, problem.name, options.progress and problem.n > 1, stages) as bar:
        for chunk in iter_chunks(problem, method, options, certify, chunk_size, client, bar, workspace):
            chunks.append(chunk)
            if on_chunk:
                bar.doing("writing")
                on_chunk(chunk.columns)
                chunk.columns.release_text()
                bar.advance(written=len(chunk.columns))
    return _result(problem, method, options, chunks)


def _result(problem: Problem, method: str, options: Options, chunks: list[ChunkResult]) -> SolveResult:
    """The run's result from its chunks: answers by column, times summed."""
    traces = [c.trace for c in chunks]
    multistart = all(c.multistart is not None for c in chunks)
    validation = [c.validation_time_s for c in chunks]
    return SolveResult(
        problem=problem.name, method=method, qp_solver=METHODS[method].result_qp_solver(options.qp_solver),
        postures=Postures([c.columns for c in chunks]), time_s=sum(c.solve_time_s for c in chunks),
        options=options.to_json(METHODS[method].options_group), warnings=list(problem.warnings),
        trace=None if any(t is None for t in traces) else [r for t in traces for r in t or ()],
        certificate_time_s=sum(c.certificate_time_s for c in chunks),
        multistart=[r for c in chunks for r in c.multistart or ()] if multistart else None,
        multistart_summary=[r for c in chunks for r in c.multistart_summary or ()] if multistart else None,
        validation_time_s=sum(t for t in validation if t is not None) if None not in validation else None,
        geometry=problem.geometry.to_json())


def assemble(problem: Problem, method: str, options: Options, raw: RawSolution, certify: bool = True) -> SolveResult:
    """Validate a method's raw answer for every posture of ``problem`` and build the
    result (one chunk)."""
    chunk = assemble_chunk(problem, PostureBlock.of(problem), method, options, raw, certify, 0)
    return _result(problem, method, options, [chunk])


#: Postures certified at a time within a chunk: the certificate's work arrays grow with
#: the postures it is given (about 0.2 MB each), and it treats each posture on its own.
CERTIFY_BLOCK = 1_000


def _lower_bounds(problem: Problem, block: PostureBlock, point: MusclePoint, ok, raw: RawSolution) -> LowerBounds:
    """The certificate of the answers ``ok`` at ``point`` (relaxfinger.certificate.certify),
    ``CERTIFY_BLOCK`` postures of ``block`` at a time."""
    n = problem.n
    lam = raw.lam if raw.lam is not None else np.full((n, 3), np.nan)

    def run(b0: int, b1: int) -> tuple[int, LowerBounds]:
        b = slice(b0, b1)
        return b0, certify_answer(block.rows(b), problem.params, CheckedAnswer(point.rows(b), ok[b], lam=lam[b]))

    def fail(k: int, exc: Exception) -> tuple[int, LowerBounds]:
        return k, LowerBounds(lower=np.full(1, np.nan), stage=[None], nodes=np.zeros(1, dtype=np.int64),
                              reason=[f"the certificate stopped with an error: {error_text(exc)}"])

    parts = []
    for b0 in range(0, n, CERTIFY_BLOCK):
        parts += in_pieces(run, b0, min(n, b0 + CERTIFY_BLOCK), fail)
        progress.passed("certified", min(n, b0 + CERTIFY_BLOCK) - b0)
    if len(parts) == 1:
        return parts[0][1]
    return LowerBounds(
        lower=np.concatenate([c.lower for _, c in parts]),
        better={b0 + p: v for b0, c in parts for p, v in c.better.items()},
        stage=[s for _, c in parts for s in c.stage], nodes=np.concatenate([c.nodes for _, c in parts]),
        reason=[r for _, c in parts for r in c.reason])


def _no_answer(k: int, diagnosis: dict | None, res, message: str) -> tuple[int, Diagnosis]:
    """Status (index into STATUSES) and diagnosis of posture ``k``, whose answer failed
    the checks: infeasible where the feasibility LPs (``diagnosis``, from
    :func:`~relaxfinger.formulation.feasibility.diagnose_all`) say the load cannot be
    balanced, else failed, naming the checks (and the method's ``message``)."""
    if diagnosis is not None:
        return STATUSES.index(Status.INFEASIBLE), Diagnosis.from_json(diagnosis)
    failed = [name for name, v, tol in (("equilibrium", res.equilibrium_Nm[k], res.equilibrium_tol_Nm[k]),
                                        ("Hill relation", res.hill_N[k], res.hill_tol_N),
                                        ("bounds", res.bounds[k], 0.0)) if not (v <= tol)]
    if np.isnan(res.equilibrium_Nm[k]) and np.isnan(res.hill_N[k]):
        text = "the method returned no point" + (f": {message}" if message else "")
    else:
        text = (f"the returned point fails relaxfinger's checks: {', '.join(failed)}"
                + (f" ({message})" if message else ""))
    return STATUSES.index(Status.FAILED), Diagnosis(kind=Status.FAILED.value, message=text, checks_failed=failed)


@dataclasses.dataclass
class Checked:
    """A chunk's answers after the checks and the certificate: the point, the checks'
    residuals and verdict, the lower bounds (NaN where none), the certificate's record
    (None where it did not run) and the method's own cost of the postures whose answer
    the certificate's cheaper point replaced."""

    point: MusclePoint
    res: Any
    ok: np.ndarray
    lower: np.ndarray
    bounds: LowerBounds | None = None
    method_cost: dict[int, float] = dataclasses.field(default_factory=dict)


def check_and_certify(problem: Problem, block: PostureBlock, method: str, raw: RawSolution, certify: bool) -> Checked:
    """The first stage of :func:`assemble_chunk`: the checks of a method's raw answer
    (from the moment arms ``block.arms``) and, where it passes them, its certificate (on
    ``block``). A cheaper point the certificate finds
    replaces the answer of a method that adopts it
    (:attr:`~relaxfinger.methods.Method.adopts_better`); a baseline keeps its own answer
    and its own gap."""
    point = onto_bounds(raw.point, problem.params)
    res = residuals(problem.theta, problem.mext, point, problem.params, block.arms)
    out = Checked(point, res, res.passed(), np.full(problem.n, np.nan))
    if not (out.ok.any() and certify):
        return out
    out.bounds = _lower_bounds(problem, block, point, out.ok, raw)
    out.lower = out.bounds.lower
    if METHODS[method].adopts_better and out.bounds.better:
        old_cost = paper_cost(point.force, point.activation, point.strain, problem.params)
        out.method_cost = {p: float(old_cost[p]) for p in out.bounds.better}
        out.point = point.replaced(out.bounds.better)
        out.res = residuals(problem.theta, problem.mext, out.point, problem.params, block.arms)
        out.ok = out.res.passed()
    return out


def _kkt_point(raw: RawSolution, n: int) -> np.ndarray:
    """(n,) where the method proved its point a KKT point of the lifted problem."""
    flags = raw.kkt_point
    return np.asarray(flags if flags is not None else np.zeros(n, dtype=bool), dtype=bool)


def _beta_intervals(problem: Problem, F: np.ndarray, ok: np.ndarray, block: PostureBlock) -> np.ndarray:
    """(n, 4, 2): the β intervals of the postures ``ok`` at their forces ``F``, NaN at
    the others and at a posture whose intervals could not be computed."""
    intervals = np.full((problem.n, 4, 2), np.nan)
    rows = np.flatnonzero(ok)

    def run(a: int, b: int) -> tuple[int, np.ndarray]:
        r = rows[a:b]
        # (NaN where the forces balance the load only to the checks' tolerance; no warning.)
        return a, beta_intervals(block.rows(r), F[r], problem.params, unbalanced="nan", return_info=True)[0]

    for a, part in in_pieces(run, 0, rows.size, lambda k, exc: (k, np.full((1, 4, 2), np.nan))) if rows.size else []:
        intervals[rows[a:a + part.shape[0]]] = part
    return intervals


@dataclasses.dataclass(frozen=True)
class Identified:
    """What a checked point says beyond itself, per posture: the paper's ``cost``, the
    ``neural_activation`` (n, 6) behind its activations, ``beta`` (n, 4) where the answer
    identifies it (NaN elsewhere) and the ``beta_interval`` (n, 4, 2) of the optimal
    ones."""

    cost: np.ndarray
    neural_activation: np.ndarray
    beta: np.ndarray
    beta_interval: np.ndarray


def identify(problem: Problem, checked: Checked, block: PostureBlock) -> Identified:
    """The second stage of :func:`assemble_chunk`: the cost, neural activations and
    identified β of the checked point, and the β intervals where it passed the checks."""
    params, point = problem.params, checked.point
    cost = paper_cost(point.force, point.activation, point.strain, params)
    with np.errstate(invalid="ignore"):
        u = neural_from_activation(np.clip(np.nan_to_num(point.activation), 0.0, 1.0), params.shape_A)
    # β of a muscle without force is not identified by the answer.
    identified = point.force[:, list(BETA_INDEX)] > 1e-9 * params.fmax[list(BETA_INDEX)]
    # Where the answer is optimal, how far each β can move without changing it.
    intervals = _beta_intervals(problem, point.force, checked.ok, block)
    return Identified(cost, u, np.where(identified, point.beta, np.nan), intervals)


def _diagnoses(problem: Problem, rows: np.ndarray, block: PostureBlock) -> list[dict | None]:
    """The feasibility LPs' diagnoses of the postures ``rows`` (None where the load can
    be balanced, or where the LPs could not tell)."""
    def run(a: int, b: int) -> list[dict | None]:
        r = rows[a:b]
        return diagnose_all(block.rows(r), problem.params)

    pieces = in_pieces(run, 0, rows.size, lambda k, exc: [None]) if rows.size else []
    return [d for piece in pieces for d in piece]


@dataclasses.dataclass(frozen=True)
class Verdicts:
    """Per posture: its ``status`` (index into STATUSES; 0, optimal, where the answer
    passed the checks), its ``message``, and the ``diagnosis`` of each posture whose
    answer failed them."""

    status: np.ndarray
    message: list[str]
    diagnosis: dict[int, Diagnosis]


def diagnose(problem: Problem, checked: Checked, messages: list[str] | None, block: PostureBlock) -> Verdicts:
    """The third stage of :func:`assemble_chunk`: each posture's status and message (the
    method's ``messages``, or none), and for those whose answer failed the checks what
    the feasibility LPs say of their load (:func:`_no_answer`)."""
    status = np.zeros(problem.n, dtype=np.int8)
    message = list(messages) if messages else [""] * problem.n
    diagnosis = {}
    failed_rows = np.flatnonzero(~checked.ok)
    for k, found in zip(failed_rows.tolist(), _diagnoses(problem, failed_rows, block), strict=True):
        status[k], diagnosis[k] = _no_answer(k, found, checked.res, message[k])
        message[k] = diagnosis[k].message
    return Verdicts(status, message, diagnosis)


def posture_columns(problem: Problem, start: int, raw: RawSolution, checked: Checked, identified: Identified,
                    verdicts: Verdicts) -> PostureColumns:
    """The last stage of :func:`assemble_chunk`: the chunk's answers by column, its rows
    from posture ``start`` of the run."""
    point, res, ok = checked.point, checked.res, checked.ok
    columns = PostureColumns(
        start=start, angles_rad=problem.theta, mext_Nm=problem.mext, moment_arms_m=problem.moment_arms_m,
        force_N=point.force, activation=point.activation, strain=point.strain,
        length_change_m=length_change_m(point.strain, problem.params), neural_activation=identified.neural_activation,
        beta=identified.beta, cost=identified.cost,
        residuals={"equilibrium_Nm": np.asarray(res.equilibrium_Nm, dtype=float),
                   "hill_N": np.asarray(res.hill_N, dtype=float), "bounds": np.asarray(res.bounds, dtype=float)},
        iterations=np.asarray(raw.iterations, dtype=np.int64),
        time_s=None if raw.posture_time_s is None else np.asarray(raw.posture_time_s, dtype=float),
        status=verdicts.status, kkt_point=_kkt_point(raw, problem.n) & ok,
        lower_bound=np.where(ok & np.isfinite(checked.lower), checked.lower, np.nan),
        beta_interval=identified.beta_interval, message=verdicts.message, diagnosis=verdicts.diagnosis)
    if checked.bounds is not None:
        columns.tolerance, columns.closed_by = GAP_TOLERANCE, list(checked.bounds.stage)
        columns.reason = list(checked.bounds.reason)
        columns.nodes, columns.method_cost = np.asarray(checked.bounds.nodes, dtype=np.int64), checked.method_cost
    return columns


def assemble_chunk(problem: Problem, block: PostureBlock, method: str, options: Options, raw: RawSolution,
                   certify: bool = True, start: int = 0) -> ChunkResult:
    """Validate a method's raw answer for the postures of ``problem`` (posture ``start``
    of the run onwards; ``block`` its :class:`PostureBlock`) and keep them by column:
    :func:`check_and_certify`, then :func:`identify`, :func:`diagnose` and
    :func:`posture_columns`."""
    t_cert = time.perf_counter()
    checked = check_and_certify(problem, block, method, raw, certify)
    identified = identify(problem, checked, block)
    certificate_time = time.perf_counter() - t_cert
    verdicts = diagnose(problem, checked, raw.messages, block)
    columns = posture_columns(problem, start, raw, checked, identified, verdicts)
    chunk = ChunkResult(columns, raw.time_s, certificate_time, trace=raw.trace)
    multistart = getattr(raw, "multistart", None)  # the direct NLP's record of every run
    if multistart is not None and options.nlp.starts > 1:
        chunk.multistart = multistart
        chunk.multistart_summary = [
            multistart_summary(runs, float(lb) if np.isfinite(lb) else None)
            for runs, lb in zip(multistart, columns.lower_bound, strict=True)]
    return chunk


def solver_options_from(problem: Problem, overrides: dict[str, Any]) -> Options:
    """The options of a problem's ``[solver]`` table, then the given overrides (None
    values are ignored): what the CLI uses. ``qp_solver`` is the alternation's;
    ``tolerance``, ``starts`` and ``seed`` the direct NLP's; ``max_iterations`` both the
    alternation's sweeps and the direct NLP's iterations."""
    table = dict(problem.solver)
    table.pop("method", None)
    kw: dict[str, Any] = {key: table[key] for key in ("qp_solver", "tolerance", "max_iterations", "starts", "seed")
                          if key in table}
    given = {k: v for k, v in overrides.items() if v is not None}
    # Named as the user gave them: the file's key, or the command line's option.
    for where, value in ((f"{problem.path}: solver.max_iterations", table.get("max_iterations")),
                         ("--max-iterations", given.get("max_iterations"))):
        fault = None if value is None else iteration_limit_fault(value)
        if fault:
            raise UsageError(f"{where}: {fault}")
    kw.update(given)
    unknown = sorted(set(kw) - set(SOLVER_OPTIONS))
    if unknown:
        raise UsageError(f"unknown solver option {unknown[0]}; {one_of(unknown[0], SOLVER_OPTIONS)}")
    alternating = {k: kw[k] for k in ("qp_solver", "max_iterations") if k in kw}
    nlp = {k: kw[k] for k in ("tolerance", "max_iterations", "starts", "seed") if k in kw}
    common = {k: kw[k] for k in ("trace", "progress", "warm_start") if k in kw}
    try:
        return Options(alternating=AlternatingOptions(**alternating), nlp=NlpOptions(**nlp), **common)
    except UsageError as exc:  # named as given here, not by the class that holds it
        raise UsageError(f"solver option {str(exc).split('.', 1)[1]}") from None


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
