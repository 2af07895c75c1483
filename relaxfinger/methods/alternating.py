"""The alternating convex pipeline (the default method).

For all open postures at once (their QPs stacked in chunks of at most 256 postures, each
on a stack of a power-of-two size built in CVXPY with Parameters once per
:class:`~relaxfinger.methods.workspace.Workspace` its caller keeps, so that CVXPY
canonicalises it once and every later solve only maps new parameter values; the size and
padding of a chunk's stack follow from the chunk alone, so an answer does not depend on
what the workspace solved before), block coordinate descent on the augmented-Lagrangian
merit

    L(x, β; λ, ρ) = Σ_i φ_i(x_i) + λᵀ c + (ρ/2) ‖c‖²,   c = M(θ, β) diag(Fmax) x + M_ext

in scaled units (x = F/Fmax, docs/model.md §8: φ is the least cost of (a, ε) on the Hill curve
for the force ratio x):

1. **β fixed — forces and activations.** A convex QP for the step in x with φ replaced by
   its second-order model (φ'' > 0 on the submaximal branch), bounds 0 ≤ x ≤ capacity;
   then a backtracking line search on the true merit, so L decreases. The activations
   and strains follow from the exact Hill inversion of the new forces, so the strains
   move with the forces (with ε frozen they could not: docs/model.md §8).
2. **Forces fixed — β.** A convex QP (box-constrained least squares) in β; L decreases.
3. λ ← λ + ρ c, ρ raised by continuation. The penalty carries the equilibrium as a
   slack, so every QP is feasible from any start, and β moves even where the
   equilibrium holds exactly (imposed exactly in both steps, the alternation stalls:
   docs/model.md §8).

It stops when the active-set Newton polish (:mod:`relaxfinger.formulation.polish`) from the current
point converges to a point whose KKT conditions of the lifted problem hold, for every
posture, or after ``max_iterations`` sweeps. The polished forces are then inverted
exactly through the Hill relation.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import clarabel  # noqa: F401  (imported here, not at the first solve: a solve measures solving)
import cvxpy as cp
import numpy as np
import osqp  # noqa: F401

from ..formulation.block import PostureBlock
from ..formulation.feasibility import feasibility_gaps, negligible_load, negligible_load_message, unbalanced
from ..formulation.polish import polish
from ..formulation.relaxation import polish_from_relaxation
from ..model.extensor import equilibrium_matrix
from ..model.muscle import STEP_CAPACITY_MARGIN, invert_force, local_inversion, max_force_ratio
from ..model.params import BETA_COLUMNS
from ..model.point import MusclePoint
from .base import AlternatingOptions, RawSolution, progress
from .workspace import Workspace


class StackedSubproblems:
    """The two convex QPs of one alternation sweep, stacked over ``n`` postures and
    built once with CVXPY Parameters (both are DPP: parameters enter linearly).

    The forces step, in the step d = x_new − x of the scaled force ratios:

        minimise  ½ Σ h d² + gᵀd + ½ ‖J d + c0‖²   subject to  lower ≤ d ≤ upper

    (h, g: the second-order model of φ; J d + c0: the scaled, √ρ-weighted residual of
    the equilibrium plus λ/√ρ). The β step:

        minimise  ½ ‖B β + b0‖²   subject to  0 ≤ β ≤ β_max.

    Each posture's J (3 × 6) and B (3 × 4) enter elementwise (18 and 12 parameter
    vectors of length n), which keeps CVXPY's parameter map sparse for large n."""

    def __init__(self, n: int):
        self.n = n
        d = cp.Variable((n, 6), name="d")
        z = cp.Variable((n, 6), name="z")
        res = cp.Variable((n, 3), name="c")
        self.sqrt_h = cp.Parameter((n, 6), nonneg=True, name="sqrt_hessian")
        self.grad = cp.Parameter((n, 6), name="gradient")
        self.lower = cp.Parameter((n, 6), name="lower")
        self.upper = cp.Parameter((n, 6), name="upper")
        self.jac = [[cp.Parameter(n, name=f"J{j}{i}") for i in range(6)] for j in range(3)]
        self.c0 = cp.Parameter((n, 3), name="c0")
        cons = [z == cp.multiply(self.sqrt_h, d), d >= self.lower, d <= self.upper]
        cons += [res[:, j] == sum(cp.multiply(self.jac[j][i], d[:, i]) for i in range(6)) + self.c0[:, j]
                 for j in range(3)]
        obj = 0.5 * cp.sum_squares(z) + cp.sum(cp.multiply(self.grad, d)) + 0.5 * cp.sum_squares(res)
        self.forces = cp.Problem(cp.Minimize(obj), cons)
        self.d = d
        b = cp.Variable((n, 4), name="beta")
        rb = cp.Variable((n, 3), name="cb")
        self.bjac = [[cp.Parameter(n, name=f"B{j}{i}") for i in range(4)] for j in range(3)]
        self.b0 = cp.Parameter((n, 3), name="b0")
        self.bmax = cp.Parameter((n, 4), nonneg=True, name="beta_max")
        consb = [rb[:, j] == sum(cp.multiply(self.bjac[j][i], b[:, i]) for i in range(4)) + self.b0[:, j]
                 for j in range(3)]
        consb += [b >= 0, b <= self.bmax]
        self.betas = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(rb)), consb)
        self.b = b
        assert self.forces.is_dpp() and self.betas.is_dpp()
        self.cold()

    def cold(self) -> None:
        """The next solve of each QP starts the solver afresh; later ones warm-start from
        the one before. CVXPY keeps the solver's state with the problem, so without
        this an answer would depend on what an earlier call solved last."""
        self._warm = {"forces": False, "betas": False}

    def _solve(self, which: str, options):
        status = _solve(self.forces if which == "forces" else self.betas, options, self._warm[which])
        self._warm[which] = True
        return status

    def solve_forces(self, J, c0, sqrt_h, grad, lower, upper, options):
        """Set the forces step's data (J (n, 3, 6), the others (n, ·)) and solve it;
        returns (d (n, 6) or None, status)."""
        for j in range(3):
            for i in range(6):
                self.jac[j][i].value = J[:, j, i]
        self.c0.value, self.sqrt_h.value, self.grad.value = c0, sqrt_h, grad
        self.lower.value, self.upper.value = lower, upper
        status = self._solve("forces", options)
        return self.d.value, status

    def solve_betas(self, B, b0, bmax, options):
        """Set the β step's data (B (n, 3, 4), b0 (n, 3), bmax (n, 4)) and solve it;
        returns β (n, 4) or None."""
        for j in range(3):
            for i in range(4):
                self.bjac[j][i].value = B[:, j, i]
        self.b0.value, self.bmax.value = b0, np.array(bmax)
        self._solve("betas", options)
        return self.b.value


class SmallStackedSubproblems(StackedSubproblems):
    """The same two QPs for a few postures, with each step's block-diagonal J and B as
    one dense Parameter matrix: for small n CVXPY builds and canonicalises this form
    several times faster, and its dense parameter map stays small."""

    def __init__(self, n: int):
        self.n = n
        d = cp.Variable(6 * n, name="d")
        z = cp.Variable(6 * n, name="z")
        res = cp.Variable(3 * n, name="c")
        self.sqrt_h = cp.Parameter(6 * n, nonneg=True, name="sqrt_hessian")
        self.grad = cp.Parameter(6 * n, name="gradient")
        self.lower = cp.Parameter(6 * n, name="lower")
        self.upper = cp.Parameter(6 * n, name="upper")
        self.J = cp.Parameter((3 * n, 6 * n), name="J")
        self.c0 = cp.Parameter(3 * n, name="c0")
        cons = [z == cp.multiply(self.sqrt_h, d), d >= self.lower, d <= self.upper, res == self.J @ d + self.c0]
        obj = 0.5 * cp.sum_squares(z) + self.grad @ d + 0.5 * cp.sum_squares(res)
        self.forces = cp.Problem(cp.Minimize(obj), cons)
        self.d = d
        b = cp.Variable(4 * n, name="beta")
        rb = cp.Variable(3 * n, name="cb")
        self.B = cp.Parameter((3 * n, 4 * n), name="B")
        self.b0 = cp.Parameter(3 * n, name="b0")
        self.bmax = cp.Parameter(4 * n, nonneg=True, name="beta_max")
        self.betas = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(rb)),
                                [rb == self.B @ b + self.b0, b >= 0, b <= self.bmax])
        self.b = b
        self._rows = np.arange(n)
        assert self.forces.is_dpp() and self.betas.is_dpp()
        self.cold()

    def _block_diagonal(self, blocks):
        n, r, c = blocks.shape
        out = np.zeros((n, r, n, c))
        out[self._rows, :, self._rows, :] = blocks
        return out.reshape(n * r, n * c)

    def solve_forces(self, J, c0, sqrt_h, grad, lower, upper, options):
        """As :meth:`StackedSubproblems.solve_forces`, the data in one block-diagonal matrix."""
        self.J.value = self._block_diagonal(J)
        self.c0.value = c0.ravel()
        self.sqrt_h.value, self.grad.value = sqrt_h.ravel(), grad.ravel()
        self.lower.value, self.upper.value = lower.ravel(), upper.ravel()
        status = self._solve("forces", options)
        return (None if self.d.value is None else self.d.value.reshape(self.n, 6)), status

    def solve_betas(self, B, b0, bmax, options):
        """As :meth:`StackedSubproblems.solve_betas`, the data in one block-diagonal matrix."""
        self.B.value = self._block_diagonal(B)
        self.b0.value, self.bmax.value = b0.ravel(), np.array(bmax).ravel()
        self._solve("betas", options)
        return None if self.b.value is None else self.b.value.reshape(self.n, 4)


#: Up to this many postures a stack uses the dense form.
SMALL_STACK = 16


def _solve(problem: cp.Problem, options: AlternatingOptions, warm: bool):
    kwargs = dict(options.qp_solver_options)
    if options.canon_backend:
        # CVXPY's COO backend canonicalises these parameter-heavy problems several
        # times faster than its default on the first solve.
        kwargs.setdefault("canon_backend", options.canon_backend)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        problem.solve(solver=options.qp_solver, warm_start=warm, **kwargs)
    return problem.status


#: The stack sizes: a chunk of open postures is solved on the smallest that holds it,
#: padded with copies of its first posture, so that the size and the padding follow from
#: the chunk alone (the same bits in any process, after any earlier solve).
STACK_SIZES: tuple[int, ...] = tuple(2**k for k in range(9))
#: The largest stack: more postures are split into chunks of at most this many.
MAX_STACK = STACK_SIZES[-1]


def stack_size(real: int) -> int:
    """The stack that solves ``real`` open postures (1 ≤ real ≤ MAX_STACK)."""
    return next(k for k in STACK_SIZES if k >= real)


def chunks(rows: np.ndarray) -> list[np.ndarray]:
    """``rows`` split into consecutive chunks of near-equal length, at most MAX_STACK each."""
    return np.array_split(rows, -(-rows.size // MAX_STACK)) if rows.size else []


def built_stack(workspace: Workspace, n: int) -> StackedSubproblems:
    """The stacked QPs for n postures kept in ``workspace`` under ``("alternating", n)``,
    built there on first use (CVXPY then reuses its canonicalisation: later solves only
    map new parameter values). The solves use sizes of :data:`STACK_SIZES` only, so at
    most that many are built."""
    return workspace.get(("alternating", n), lambda: SmallStackedSubproblems(n) if n <= SMALL_STACK
                         else StackedSubproblems(n))


def solve_alternating(block: PostureBlock, params, options: AlternatingOptions, workspace: Workspace) -> RawSolution:
    """Solve every posture of ``block`` with the alternating pipeline; the stacked QPs are
    those of ``workspace`` (:func:`built_stack`).
    Returns a :class:`RawSolution` (forces N, activations, strains, β).

    Every sweep works on the postures still open, its QPs in chunks (:func:`chunks`,
    :func:`stack_size`). On a trajectory (``AlternatingOptions.warm_start``) the sweeps first
    run on a few evenly spaced postures and the others start from the nearest certified
    one. The postures still open after the first sweep (or the first round of seeds) are
    screened by the stacked feasibility LP, and dropped if the muscles cannot balance
    their load; those still open after ``feasibility_check_after`` sweeps are polished
    from the LP relaxation's point."""
    t0 = time.perf_counter()
    for sub in workspace.items("alternating"):
        sub.cold()  # this call's answer must not depend on the ones before it
    run = _Alternation(block, params, options, workspace)
    if options.warm_start and run.smooth():
        run.seed_trajectory()
    run.run_sweeps(np.flatnonzero(~run.done))
    run.rescue_from_relaxation(np.flatnonzero(~run.done & ~run.infeasible))
    run.bar.update(run.sweep, int(run.done.sum()), run.n, final=True)
    run.bar.close()
    return run.finish(t0)


def polish_budget(sweep: int, options: AlternatingOptions) -> int:
    """The polish's Newton steps in sweep ``sweep``: most postures certify within a few
    steps; the few whose working set needs many changes get more in later sweeps."""
    return options.polish_iterations if sweep <= 3 else 4 * options.polish_iterations if sweep <= 6 else 100


class _Open:
    """The postures ``idx`` open in one sweep: their data per unit force ratio (``AFd``,
    ``Awd``, the load ``mx``, the scales ``s`` and ``ms``, ``bmax``), their iterate
    (``x``, ``beta``, ``eps``, ``lam``, ``rho``) and which are still ``active``."""

    def __init__(self, run: _Alternation, idx: np.ndarray):
        self.idx = idx
        self.params = run.params
        self.AFd, self.Awd, self.mx = run.AFd_all[idx], run.Awd_all[idx], run.mext[idx]
        self.s, self.ms, self.bmax = run.s_all[idx], run.ms_all[idx], run.bmax_all[idx]
        self.x, self.beta, self.eps = run.iterate.x[idx], run.iterate.beta[idx], run.iterate.eps[idx]
        self.lam, self.rho = run.iterate.lam[idx], run.iterate.rho[idx]
        self.active = np.ones(idx.size, dtype=bool)

    def matrix(self, beta):
        """M(β) diag(Fmax) of the open postures."""
        return equilibrium_matrix(self.AFd, self.Awd, beta)

    def residual(self, x, beta):
        """The scaled equilibrium residual c."""
        return (np.einsum("pjm,pm->pj", self.matrix(beta), x) + self.mx) / self.ms[:, None]

    def merit(self, x, beta, eps, lam, rho):
        """The scaled augmented-Lagrangian merit L, the strains and the cost at (x, β)."""
        e, a, phi, dphi, d2phi = local_inversion(x, eps, self.params)
        c = self.residual(x, beta)
        r = np.sqrt(rho)[:, None]
        return phi.sum(1) / self.s**2 + 0.5 * np.sum((r * c + lam / r) ** 2, axis=1), e, phi.sum(1)


@dataclass
class _Iterate:
    """The alternation's iterate at every posture: the force ratios ``x`` (n, 6), ``beta``
    (n, 4), the strains ``eps`` (n, 6) that start the next Hill inversion, the
    multipliers ``lam`` (n, 3) and the penalties ``rho`` (n,) of the merit."""

    x: np.ndarray
    beta: np.ndarray
    eps: np.ndarray
    lam: np.ndarray
    rho: np.ndarray

    def put(self, rows, x, beta, eps, lam=None, rho=None) -> None:
        """The iterate of the postures ``rows`` set (λ and ρ where given)."""
        self.x[rows], self.beta[rows], self.eps[rows] = x, beta, eps
        if lam is not None:
            self.lam[rows] = lam
        if rho is not None:
            self.rho[rows] = rho


@dataclass
class _Kept:
    """The answers kept from the polish: ``has`` (n,) where one is kept; its force ratios
    ``x`` (n, 6) and ``beta`` (n, 4), the exact inversion's ``activation`` and ``strain``
    (n, 6) at x, and ``lam`` (n, 3) its multipliers where it is a KKT point (NaN
    elsewhere)."""

    has: np.ndarray
    x: np.ndarray
    beta: np.ndarray
    activation: np.ndarray
    strain: np.ndarray
    lam: np.ndarray


class _Alternation:
    """One call of :func:`solve_alternating`: the postures' data and scales, the state of
    every posture (the ``iterate``; ``done``, ``infeasible``), the answers kept from the
    polish (``kept``), and the messages, traces and timings."""

    def __init__(self, block: PostureBlock, params, options: AlternatingOptions, workspace: Workspace):
        self.block, self.params, self.options, self.workspace = block, params, options, workspace
        self.theta, self.mext = block.theta, block.mext
        self.timings = {"build": 0.0, "qp": 0.0, "polish": 0.0}
        n = self.n = self.theta.shape[0]
        self.bmax_all = np.broadcast_to(params.beta_max, (n, 4))
        self.cap = max_force_ratio(params) * (1 - STEP_CAPACITY_MARGIN)
        self.AFd_all, self.Awd_all = block.AFd, block.Awd  # per unit force ratio
        mext = self.mext
        # Per-posture scales: force ratios of the least-norm balance at mid-box β, and the
        # moment those ratios make, so that scaled forces, cost and residual are all O(1).
        # (Only orders of magnitude are needed here; the direct NLP's cost scale,
        # formulation.direct_nlp.scales, must estimate the optimal cost, which takes the non-negative balance.)
        beta0 = np.broadcast_to(0.5 * params.beta_max, (n, 4)).copy()
        M0 = equilibrium_matrix(self.AFd_all, self.Awd_all, beta0)
        xln = np.einsum("pij,pj->pi", np.linalg.pinv(M0), -mext)
        norm = np.sqrt(np.einsum("pij,pij->p", M0, M0))  # Frobenius norm
        # (at most 1e300 N·m in ms: a load near the largest float is out of reach anyway)
        self.s_all = np.clip(np.max(np.abs(xln), axis=1), 1e-12, 1e300 / np.maximum(norm, 1.0))
        # (never below a thousandth of the load, which it is not where the least-norm
        # ratios balance it, and is where the moment arms vanish.)
        self.ms_all = np.maximum(norm * self.s_all, np.maximum(1e-3 * np.max(np.abs(mext), axis=1), 1e-300))
        # A load below the checks' resolution has the zero-load answer (zero forces).
        self.zero_load = negligible_load(mext)
        self.iterate = _Iterate(x=np.zeros((n, 6)), beta=beta0.copy(), eps=np.zeros((n, 6)), lam=np.zeros((n, 3)),
                                rho=np.full(n, float(options.rho0)))
        self.done = self.zero_load.copy()
        self.infeasible = np.zeros(n, dtype=bool)
        self.kept = _Kept(has=np.zeros(n, dtype=bool), x=np.zeros((n, 6)), beta=np.zeros((n, 4)),
                          activation=np.full((n, 6), np.nan), strain=np.full((n, 6), np.nan),
                          lam=np.full((n, 3), np.nan))
        self.iterations = np.zeros(n, dtype=int)
        self.messages = [negligible_load_message(m) if z and np.any(m) else "" for m, z in zip(mext, self.zero_load,
                                                                                              strict=True)]
        self.trace: list[list[dict]] | None = [[] for _ in range(n)] if options.trace else None
        self.bar = progress(options.max_iterations, "alternating", options.progress and n > 1)
        self.sweep = 0

    def smooth(self) -> bool:
        """Whether the postures are a trajectory (consecutive postures close together)."""
        return bool(self.n >= 16 and np.max(np.abs(np.diff(self.theta, axis=0))) <= self.options.trajectory_step)

    def keep(self, rows, pr, ks, certify=True):
        """Keep rows ``ks`` of a polish as the answers of postures ``rows`` (distinct);
        ``certify``: they are KKT points (done, with their multipliers)."""
        kept = self.kept
        kept.has[rows] = True
        kept.x[rows], kept.beta[rows], kept.activation[rows] = pr.x[ks], pr.beta[ks], pr.activation[ks]
        kept.strain[rows] = np.where(np.isfinite(pr.activation[ks]), pr.eps[ks], np.nan)
        kept.lam[rows] = pr.lam[ks] if certify else np.nan
        if certify:
            self.done[rows] = True

    def polish_rows(self, rows, x, beta, eps, max_iterations: int = 100, lam=None):
        """The polish of postures ``rows`` from (x, β, ε), its time counted."""
        tp = time.perf_counter()
        pr = polish(self.block.rows(rows), self.params, x, beta, eps, max_iterations=max_iterations, lam=lam)
        self.timings["polish"] += time.perf_counter() - tp
        return pr

    def screen(self, rows):
        """Drop the postures ``rows`` whose load the muscles cannot balance (one stacked
        feasibility LP per chunk): they never certify, and sweeping them costs the most."""
        if rows.size == 0:
            return rows
        gap, _ = feasibility_gaps(self.block.rows(rows), self.params)
        bad = rows[unbalanced(gap, self.mext[rows])]
        self.done[bad] = self.infeasible[bad] = True
        for p in bad:
            self.messages[p] = "the muscles cannot balance the load (feasibility LP)"
        return rows[~self.done[rows]]

    def stacked(self, step: str, data, width: int):
        """Solve one step's QP (``step`` "forces" or "betas") for every open posture, chunk
        by chunk, each chunk on the smallest stack that holds it, padded with copies of
        its first posture. ``data`` holds the step's arrays (one row per posture); returns
        the solutions (one row of ``width`` per posture, NaN where the QP failed) and each
        failed posture's status. A stack the QP solver fails on (or raises on) is solved
        again posture by posture, so that a posture it cannot solve costs only itself."""
        out = np.full((data[0].shape[0], width), np.nan)
        failed: dict[int, str] = {}
        for part in chunks(np.arange(data[0].shape[0])):
            sol, status = self._solve_stack(step, data, part)
            if sol is not None:
                out[part] = sol[:part.size]
                continue
            if part.size == 1:
                failed[int(part[0])] = status
                continue
            for k in part:
                one, status = self._solve_stack(step, data, np.array([k]))
                if one is None:
                    failed[int(k)] = status
                else:
                    out[k] = one[0]
        return out, failed

    def _solve_stack(self, step: str, data, part):
        """One stack's QP for the postures ``part``: (solution rows or None, status), the
        status a solver's error where it raised one."""
        size = stack_size(part.size)
        rows = np.r_[part, np.full(size - part.size, part[0])]
        tb = time.perf_counter()
        sub = built_stack(self.workspace, size)
        tq = time.perf_counter()
        self.timings["build"] += tq - tb
        parts = [v[rows] for v in data]
        try:
            if step == "forces":
                J, c0, sqrt_h, grad, lower, upper = parts
                sol, status = sub.solve_forces(J, c0, sqrt_h, grad, lower, upper, self.options)
            else:
                B, b0, bmax = parts
                sol = sub.solve_betas(B, b0, bmax, self.options)
                status = sub.betas.status
        except Exception as exc:  # the QP solver's error, whatever its kind: the stack has no answer
            first = next((line for line in str(exc).splitlines() if line.strip()), "")
            sol, status = None, f"{type(exc).__name__}: {first}".strip()
        self.timings["qp"] += time.perf_counter() - tq
        return sol, status

    def run_sweeps(self, open_idx):
        """Alternate on the postures ``open_idx`` until each is certified or the sweeps
        run out; the state arrays are updated in place. Every sweep works on the
        postures still open, its QPs in bounded chunks."""
        self.sweep = 0
        idx = open_idx
        while idx.size and self.sweep < self.options.max_iterations:
            idx = self.one_sweep(idx)

    def one_sweep(self, idx):
        """One sweep on the open postures ``idx``; returns those still open after it."""
        options = self.options
        o = _Open(self, idx)
        self.sweep += 1
        self.iterations[idx] += 1
        m0, m_mid = self.forces_step(o)
        c = self.beta_step(o, m0, m_mid)
        # 3. Multipliers and penalty.
        o.lam = np.where(o.active[:, None], o.lam + o.rho[:, None] * c, o.lam)
        o.rho = np.where(o.active, np.minimum(o.rho * options.rho_growth, options.rho_max), o.rho)
        self.iterate.put(idx, o.x, o.beta, o.eps, o.lam, o.rho)
        # The polish, where the coupling residual is small enough to trust the
        # active set; it certifies or the sweeps go on.
        if self.sweep >= options.min_iterations:
            self.polish_open(o, c)
        # The postures still open by now stall in the alternation (the loads
        # the muscles cannot balance were screened out): try the relaxation's start.
        if self.sweep == options.feasibility_check_after:
            self.rescue_from_relaxation(idx[o.active])
            o.active &= ~self.done[idx]
        self.bar.update(self.sweep, int(self.done.sum()), self.n)
        idx = idx[o.active]
        if self.sweep == 1:
            # Most feasible postures certify in the first sweep; of the others,
            # those the muscles cannot balance never will.
            idx = self.screen(idx)
        return idx

    def forces_step(self, o: _Open):
        """1. β fixed: the forces (and through the Hill inversion, activations, strains)
        of the open postures, by the forces QP and a backtracking line search on the
        merit. Returns the merit before and after."""
        options, s = self.options, o.s
        e, a, phi, dphi, d2phi = local_inversion(o.x, o.eps, self.params)
        o.eps = e
        sr = np.sqrt(o.rho)
        J = o.matrix(o.beta) * (s[:, None, None] / o.ms[:, None, None]) * sr[:, None, None]
        c = o.residual(o.x, o.beta)
        y = o.x / s[:, None]
        d_step, failed = self.stacked("forces", (
            J, sr[:, None] * c + o.lam / sr[:, None], np.sqrt(np.clip(d2phi, options.min_curvature, None)),
            dphi / s[:, None], -y, np.maximum(self.cap / s[:, None] - y, 0.0)), 6)
        for k, status in failed.items():
            self.messages[o.idx[k]] = f"QP solver {options.qp_solver} failed on the forces step: {status}"
            o.active[k] = False
        step = np.where(o.active[:, None], np.nan_to_num(d_step), 0.0) * s[:, None]
        x, beta, eps, lam, rho = o.x, o.beta, o.eps, o.lam, o.rho
        m0, _, _ = o.merit(x, beta, eps, lam, rho)
        t = np.ones(x.shape[0])
        for _ in range(40):
            xt = np.clip(x + t[:, None] * step, 0.0, self.cap)
            m1, _, _ = o.merit(xt, beta, eps, lam, rho)
            worse = m1 > m0 + 1e-13 * np.abs(m0)
            if not worse.any():
                break
            t[worse] *= 0.5
        t[worse] = 0.0
        o.x = np.where(o.active[:, None], np.clip(x + t[:, None] * step, 0.0, self.cap), x)
        m_mid, o.eps, _ = o.merit(o.x, beta, eps, lam, rho)
        return m0, m_mid

    def beta_step(self, o: _Open, m0, m_mid):
        """2. Forces fixed: β of the open postures by the β QP, kept where it does not
        raise the merit. Returns the scaled equilibrium residual after it."""
        x, eps, lam, rho, ms = o.x, o.eps, o.lam, o.rho, o.ms
        sr = np.sqrt(rho)
        B = o.Awd * x[:, None, BETA_COLUMNS] / ms[:, None, None] * sr[:, None, None]
        base = (np.einsum("pjm,pm->pj", o.AFd, x) + o.mx) / ms[:, None]
        b_new, _ = self.stacked("betas", (B, sr[:, None] * base + lam / sr[:, None], o.bmax), 4)
        solved = np.all(np.isfinite(b_new), axis=1)
        cand = np.clip(np.where(solved[:, None], b_new, o.beta), 0.0, o.bmax)
        m_new, _, _ = o.merit(x, cand, eps, lam, rho)
        # Keep the new β only where it does not raise the merit (solver tolerance).
        better = (m_new <= m_mid) & o.active & solved
        o.beta = np.where(better[:, None], cand, o.beta)
        m_end, _, cost = o.merit(x, o.beta, eps, lam, rho)
        c = o.residual(x, o.beta)
        if self.trace is not None:
            for k in np.flatnonzero(o.active):
                self.trace[o.idx[k]].append({
                    "merit": float(m_end[k]), "cost": float(cost[k]), "residual": float(np.abs(c[k]).max() * ms[k]),
                    "beta": [float(v) for v in o.beta[k]], "merit_before": float(m0[k]),
                    "merit_after_forces": float(m_mid[k]), "rho": float(rho[k])})
        return c

    def polish_open(self, o: _Open, c):
        """Polish the open postures whose residual ``c`` is small, then those next to a
        certified posture from its answer; the certified ones are done."""
        idx, budget = o.idx, polish_budget(self.sweep, self.options)
        try_now = np.flatnonzero(o.active & (np.abs(c).max(1) <= self.options.polish_threshold))
        if try_now.size:
            g = idx[try_now]
            pr = self.polish_rows(g, o.x[try_now], o.beta[try_now], o.eps[try_now], max_iterations=budget)
            self.keep(g[pr.kkt], pr, np.flatnonzero(pr.kkt))
            o.active &= ~self.done[idx]
        # Warm start from a neighbour: on a trajectory the posture next to a
        # certified one usually shares its active set, so polish from there too.
        open_rows = np.flatnonzero(o.active)
        ks, qs = [], []
        for side in (-1, 1):
            q = idx[open_rows] + side
            ok = (q >= 0) & (q < self.n)
            ok[ok] = self.kept.has[q[ok]]
            ks.append(open_rows[ok])
            qs.append(q[ok])
        # (each posture's left neighbour first)
        order = np.argsort(np.concatenate(ks), kind="stable")
        k_all, q_all = np.concatenate(ks)[order], np.concatenate(qs)[order]
        if k_all.size:
            self.polish_from_certified(idx[k_all], q_all, o.eps[k_all], budget)
            o.active &= ~self.done[idx]

    def rescue_from_relaxation(self, rows):
        """Polish postures ``rows`` from the lifted problem's LP relaxation, a start in
        the global optimum's basin: for the few postures that stall in the alternation
        (near the muscles' capacity the penalty schedule shared by a stack suits them
        badly). The certified ones are done."""
        tp = time.perf_counter()
        for part in chunks(rows):
            rl, pr = polish_from_relaxation(self.block.rows(part), self.params)
            if pr is not None:
                ks = np.flatnonzero(pr.kkt)
                got = part[rl.feasible][ks]
                self.iterate.put(got, pr.x[ks], pr.beta[ks], pr.eps[ks], pr.lam[ks])
                self.keep(got, pr, ks)
                for p in got:
                    self.messages[p] = ""
        self.timings["polish"] += time.perf_counter() - tp

    def polish_from_certified(self, rows, sources, eps0, budget):
        """Polish postures ``rows`` starting from the certified answers of ``sources``
        (one each; a posture may appear more than once) and keep those that certify."""
        # The neighbour's multipliers start the Newton iteration (closer than least squares).
        lam0 = self.kept.lam[sources] if np.isfinite(self.kept.lam[sources]).all() else None
        pr = self.polish_rows(rows, self.kept.x[sources], self.kept.beta[sources], eps0, max_iterations=budget,
                              lam=lam0)
        # Each posture's first polish that certifies.
        ks = np.flatnonzero(pr.kkt & ~self.done[rows])
        firsts, at = np.unique(rows[ks], return_index=True)
        self.keep(firsts, pr, ks[at])
        return pr

    def seed_from_neighbours(self, targets, both_sides=False):
        """Polish each posture of ``targets`` from the certified posture nearest to it
        in the sequence (a warm start along a trajectory), or from the nearest on
        either side (at a change of active set one side shares the posture's); keep
        what certifies."""
        # The postures with a polished answer (not those done for want of a load, nor
        # those the feasibility LP ruled out).
        certified_idx = np.flatnonzero(self.kept.has)
        if certified_idx.size == 0 or targets.size == 0:
            return
        # The certified neighbours on either side (targets are not certified).
        pos = np.searchsorted(certified_idx, targets)
        has_l, has_r = pos > 0, pos < certified_idx.size
        left = certified_idx[np.maximum(pos - 1, 0)]
        right = certified_idx[np.minimum(pos, certified_idx.size - 1)]
        if both_sides:
            rows = np.r_[targets[has_l], targets[has_r]]
            near = np.r_[left[has_l], right[has_r]]
        else:
            rows = targets
            # The nearer one; the left one at equal distance.
            near = np.where(has_l & (~has_r | (targets - left <= right - targets)), left, right)
        pr = self.polish_from_certified(rows, near, self.iterate.eps[near], self.options.polish_iterations)
        # The neighbour's point still starts the sweeps better than zero (for a posture
        # polished twice, its last polish).
        last = rows.size - 1 - np.unique(rows[::-1], return_index=True)[1]
        last = last[~self.done[rows[last]]]
        self.iterate.put(rows[last], pr.x[last], pr.beta[last], pr.eps[last])

    def seed_trajectory(self):
        """On a trajectory: alternate on every ``trajectory_stride``-th posture, then
        warm-start the others from those (the sweeps then alternate on what is left)."""
        options, done = self.options, self.done
        stride = max(2, self.n // options.trajectory_stride)
        coarse = np.unique(np.round(np.linspace(0, self.n - 1, stride)).astype(int))
        coarse = coarse[~done[coarse]]
        self.run_sweeps(coarse)
        # Seed from the nearest certified posture; what certifies seeds its neighbours
        # in the next round.
        for round_ in range(options.seed_rounds):
            before = int(done.sum())
            self.seed_from_neighbours(np.flatnonzero(~done), both_sides=round_ > 0)
            if round_ == 0:
                # Most postures certify from their neighbour; of the others, those the
                # muscles cannot balance never will.
                self.screen(np.flatnonzero(~done))
            if done.sum() == before or done.all():
                break

    def finish(self, t0: float) -> RawSolution:
        """The answer of every posture: the kept polished ones, and for those that never
        certified the polish of their last point where it balances the load."""
        certified = self.done & ~self.infeasible
        # Postures that never certified: polish what there is, keep it if it balances (not
        # those the feasibility LP ruled out: no point balances their load, and the polish
        # would spend all its steps finding that out).
        rest = np.flatnonzero(~self.done)
        if rest.size:
            self.polish_uncertified(rest)
        has = self.kept.has
        x = np.where(has[:, None], self.kept.x, self.iterate.x)
        beta = np.where(has[:, None], self.kept.beta, self.iterate.beta)
        lam, activation, strain = self.kept.lam.copy(), self.kept.activation.copy(), self.kept.strain.copy()
        x[self.zero_load] = 0.0
        # The polished points carry their exact inversion already.
        uninverted = ~has
        if uninverted.any():
            inv = invert_force(x[uninverted], self.params)
            activation[uninverted], strain[uninverted] = inv.activation, inv.strain
        raw = RawSolution(
            point=MusclePoint(x * self.params.fmax, activation, strain, beta),
            iterations=self.iterations, messages=self.messages, time_s=time.perf_counter() - t0,
            kkt_point=certified | self.zero_load & ~np.any(self.mext, axis=1), trace=self.trace,
            lam=np.where(certified[:, None], lam, np.where(self.zero_load[:, None], 0.0, np.nan)),
            timings=self.timings,
        )
        self.timings["total"] = raw.time_s
        return raw

    def polish_uncertified(self, rest):
        """Polish the postures ``rest`` that never certified from their last point; keep
        the answer where it balances the load (not as a KKT point)."""
        options, messages = self.options, self.messages
        pr = self.polish_rows(rest, self.iterate.x[rest], self.iterate.beta[rest], self.iterate.eps[rest])
        bal = np.isfinite(pr.balance) & (pr.balance <= 1e-10 * np.maximum(np.abs(self.mext[rest]).max(axis=1), 1e-300))
        # Balanced but not a KKT point: its multipliers are not the certificate's.
        self.keep(rest[bal], pr, np.flatnonzero(bal), certify=False)
        for k, p in enumerate(rest):
            if bal[k]:
                messages[p] = messages[p] or (f"balanced, but without a KKT certificate "
                                              f"(violation {pr.violation[k]:.2e})")
            else:
                messages[p] = messages[p] or f"did not converge in {options.max_iterations} sweeps"
