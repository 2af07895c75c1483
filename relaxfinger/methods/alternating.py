"""The alternating convex pipeline (the default method).

For all open postures at once (their QPs stacked in chunks of at most 256 postures, each
on a stack of a power-of-two size built once per process in CVXPY with Parameters, so
that CVXPY canonicalises it once and every later solve only maps new parameter values;
the size and padding of a chunk's stack follow from the chunk alone, so an answer does
not depend on what the process solved before), block coordinate descent on the
augmented-Lagrangian merit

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

import clarabel  # noqa: F401  (imported here, not at the first solve: a solve measures solving)
import cvxpy as cp
import numpy as np
import osqp  # noqa: F401

from ..model.extensor import lifted_matrices
from ..formulation.feasibility import balanced, feasibility_gaps
from ..model.geometry import moment_arms
from ..model.muscle import invert_force, local_inversion, max_force_ratio
from ..formulation.relaxation import polish_from_relaxation
from ..model.params import BETA_INDEX
from ..formulation.polish import polish
from .base import RawSolution, SolverOptions, progress

_SEL = list(BETA_INDEX)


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
        cons += [res[:, j] == sum(cp.multiply(self.jac[j][i], d[:, i]) for i in range(6)) + self.c0[:, j] for j in range(3)]
        obj = 0.5 * cp.sum_squares(z) + cp.sum(cp.multiply(self.grad, d)) + 0.5 * cp.sum_squares(res)
        self.forces = cp.Problem(cp.Minimize(obj), cons)
        self.d = d
        b = cp.Variable((n, 4), name="beta")
        rb = cp.Variable((n, 3), name="cb")
        self.bjac = [[cp.Parameter(n, name=f"B{j}{i}") for i in range(4)] for j in range(3)]
        self.b0 = cp.Parameter((n, 3), name="b0")
        self.bmax = cp.Parameter((n, 4), nonneg=True, name="beta_max")
        consb = [rb[:, j] == sum(cp.multiply(self.bjac[j][i], b[:, i]) for i in range(4)) + self.b0[:, j] for j in range(3)]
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
        self.betas = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(rb)), [rb == self.B @ b + self.b0, b >= 0, b <= self.bmax])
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
        self.J.value = self._block_diagonal(J)
        self.c0.value = c0.ravel()
        self.sqrt_h.value, self.grad.value = sqrt_h.ravel(), grad.ravel()
        self.lower.value, self.upper.value = lower.ravel(), upper.ravel()
        status = self._solve("forces", options)
        return (None if self.d.value is None else self.d.value.reshape(self.n, 6)), status

    def solve_betas(self, B, b0, bmax, options):
        self.B.value = self._block_diagonal(B)
        self.b0.value, self.bmax.value = b0.ravel(), np.array(bmax).ravel()
        self._solve("betas", options)
        return None if self.b.value is None else self.b.value.reshape(self.n, 4)


#: Up to this many postures a stack uses the dense form.
SMALL_STACK = 16


def _solve(problem: cp.Problem, options: SolverOptions, warm: bool):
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

_CACHE: dict[int, StackedSubproblems] = {}


def stack_size(real: int) -> int:
    """The stack that solves ``real`` open postures (1 ≤ real ≤ MAX_STACK)."""
    return next(k for k in STACK_SIZES if k >= real)


def chunks(rows: np.ndarray) -> list[np.ndarray]:
    """``rows`` split into consecutive chunks of near-equal length, at most MAX_STACK each."""
    return np.array_split(rows, -(-rows.size // MAX_STACK)) if rows.size else []


def stacked_subproblems(n: int) -> StackedSubproblems:
    """The stacked QPs for n postures, built once per size and process (CVXPY then
    reuses its canonicalisation: later solves only map new parameter values). The solves
    use sizes of :data:`STACK_SIZES` only, so at most that many are built."""
    if n not in _CACHE:
        _CACHE[n] = SmallStackedSubproblems(n) if n <= SMALL_STACK else StackedSubproblems(n)
    return _CACHE[n]


def built_stack(workspace, n: int) -> StackedSubproblems:
    """The stacked QPs for n postures kept in ``workspace`` (built if absent)."""
    return workspace.get(("alternating", n), lambda: stacked_subproblems(n))


def forget_stacks() -> None:
    """Drop the built stacks (their memory; the next solve builds and canonicalises them
    again, and times that). Answers do not depend on it: a chunk's stack size and padding
    follow from the chunk alone, and each solve starts the QP solvers afresh."""
    _CACHE.clear()


def solve_alternating(theta, mext, params, options: SolverOptions) -> RawSolution:
    """Solve every posture with the alternating pipeline. ``theta`` (n, 3) rad, ``mext``
    (n, 3) N·m. Returns a :class:`RawSolution` (forces N, activations, strains, β).

    Every sweep works on the postures still open, its QPs in chunks (:func:`chunks`,
    :func:`stack_size`). On a trajectory (``SolverOptions.warm_start``) the sweeps first
    run on a few evenly spaced postures and the others start from the nearest certified
    one. The postures still open after the first sweep (or the first round of seeds) are
    screened by the stacked feasibility LP, and dropped if the muscles cannot balance
    their load; those still open after ``feasibility_check_after`` sweeps are polished
    from the LP relaxation's point."""
    t0 = time.perf_counter()
    timings = {"build": 0.0, "qp": 0.0, "polish": 0.0}
    for sub in _CACHE.values():
        sub.cold()  # this call's answer must not depend on the ones before it
    theta = np.atleast_2d(theta)
    mext = np.atleast_2d(mext)
    n = theta.shape[0]
    AF, Aw = lifted_matrices(moment_arms(theta, params), params)  # N·m per N
    fmax = params.fmax
    bmax_all = np.broadcast_to(params.beta_max, (n, 4))
    cap = max_force_ratio(params) * (1 - 1e-9)
    AFd_all = AF * fmax  # per unit force ratio
    Awd_all = Aw * fmax[_SEL]

    # Per-posture scales: force ratios of the least-norm balance at mid-box β, and the
    # moment those ratios make, so that scaled forces, cost and residual are all O(1).
    beta0 = np.broadcast_to(0.5 * params.beta_max, (n, 4)).copy()
    M0 = AFd_all.copy()
    M0[:, :, _SEL] += Awd_all * beta0[:, None, :]
    xln = np.einsum("pij,pj->pi", np.linalg.pinv(M0), -mext)
    s_all = np.maximum(np.max(np.abs(xln), axis=1), 1e-12)
    ms_all = np.maximum(np.sqrt(np.einsum("pij,pij->p", M0, M0)) * s_all, 1e-300)  # Frobenius norm
    zero_load = np.max(np.abs(mext), axis=1) == 0.0

    # The state of every posture.
    X = np.zeros((n, 6))
    BETA = beta0.copy()
    EPS = np.zeros((n, 6))
    LAM = np.zeros((n, 3))
    RHO = np.full(n, float(options.rho0))
    done = zero_load.copy()
    infeasible = np.zeros(n, dtype=bool)
    # The kept answers (x, β, λ, and the exact inversion's activation and strain at x).
    has_answer = np.zeros(n, dtype=bool)
    PX, PB, PL = np.zeros((n, 6)), np.zeros((n, 4)), np.full((n, 3), np.nan)
    PA, PE = np.full((n, 6), np.nan), np.full((n, 6), np.nan)
    iterations = np.zeros(n, dtype=int)
    messages = [""] * n
    per_posture_trace = [[] for _ in range(n)] if options.trace else None

    bar = progress(options.max_iterations, "alternating", options.progress and n > 1)
    sweep = 0

    def keep(rows, pr, ks, certify=True):
        """Keep rows ``ks`` of a polish as the answers of postures ``rows`` (distinct);
        ``certify``: they are KKT points (done, with their multipliers)."""
        has_answer[rows] = True
        PX[rows], PB[rows], PA[rows] = pr.x[ks], pr.beta[ks], pr.activation[ks]
        PE[rows] = np.where(np.isfinite(pr.activation[ks]), pr.eps[ks], np.nan)
        PL[rows] = pr.lam[ks] if certify else np.nan
        if certify:
            done[rows] = True

    def polish_budget(sweep):
        # Most postures certify within a few Newton steps of the polish; the few whose
        # working set needs many changes get more steps in later sweeps.
        return options.polish_iterations if sweep <= 3 else 4 * options.polish_iterations if sweep <= 6 else 100

    def screen(rows):
        """Drop the postures ``rows`` whose load the muscles cannot balance (one stacked
        feasibility LP per chunk): they never certify, and sweeping them costs the most."""
        if rows.size == 0:
            return rows
        gap, _ = feasibility_gaps(theta[rows], mext[rows], params)
        bad = rows[~balanced(gap, mext[rows])]
        done[bad] = infeasible[bad] = True
        for p in bad:
            messages[p] = "the muscles cannot balance the load (feasibility LP)"
        return rows[~done[rows]]

    def stacked(solve, data, width):
        """Solve one step's QP for every open posture, chunk by chunk, each chunk on the
        smallest stack that holds it, padded with copies of its first posture. ``data``
        holds the step's arrays (one row per posture); returns the solutions (one row of
        ``width`` per posture, NaN where the QP failed) and each failed posture's status."""
        out, failed = np.full((data[0].shape[0], width), np.nan), {}
        for part in chunks(np.arange(data[0].shape[0])):
            size = stack_size(part.size)
            rows = np.r_[part, np.full(size - part.size, part[0])]
            tb = time.perf_counter()
            sub = stacked_subproblems(size)
            tq = time.perf_counter()
            timings["build"] += tq - tb
            sol, status = solve(sub, *(v[rows] for v in data))
            timings["qp"] += time.perf_counter() - tq
            if sol is None:
                failed.update((int(k), status) for k in part)
            else:
                out[part] = sol[:part.size]
        return out, failed

    def solve_forces(sub, *data):
        return sub.solve_forces(*data, options)

    def solve_betas(sub, *data):
        b = sub.solve_betas(*data, options)
        return b, sub.betas.status

    def run_sweeps(open_idx):
        """Alternate on the postures ``open_idx`` until each is certified or the sweeps
        run out; the state arrays are updated in place. Every sweep works on the
        postures still open, its QPs in bounded chunks."""
        nonlocal sweep
        sweep = 0
        idx = open_idx
        while idx.size and sweep < options.max_iterations:
            m = idx.size
            AFd, Awd, mx = AFd_all[idx], Awd_all[idx], mext[idx]
            s, ms, bmax = s_all[idx], ms_all[idx], bmax_all[idx]
            x, beta, eps, lam, rho = X[idx], BETA[idx], EPS[idx], LAM[idx], RHO[idx]
            active = np.ones(m, dtype=bool)

            def matrix(beta):
                M = AFd.copy()
                M[:, :, _SEL] += Awd * beta[:, None, :]
                return M

            def residual(x, beta):
                return (np.einsum("pjm,pm->pj", matrix(beta), x) + mx) / ms[:, None]

            def merit(x, beta, eps, lam, rho):
                e, a, phi, dphi, d2phi = local_inversion(x, eps, params)
                c = residual(x, beta)
                r = np.sqrt(rho)[:, None]
                return phi.sum(1) / s**2 + 0.5 * np.sum((r * c + lam / r) ** 2, axis=1), e, phi.sum(1)

            sweep += 1
            iterations[idx] += 1
            # 1. β fixed: forces (and through the Hill inversion, activations, strains).
            e, a, phi, dphi, d2phi = local_inversion(x, eps, params)
            eps = e
            sr = np.sqrt(rho)
            J = matrix(beta) * (s[:, None, None] / ms[:, None, None]) * sr[:, None, None]
            c = residual(x, beta)
            y = x / s[:, None]
            d_step, failed = stacked(solve_forces, (
                J, sr[:, None] * c + lam / sr[:, None], np.sqrt(np.clip(d2phi, options.min_curvature, None)),
                dphi / s[:, None], -y, np.maximum(cap / s[:, None] - y, 0.0)), 6)
            for k, status in failed.items():
                messages[idx[k]] = f"QP solver {options.qp_solver} failed on the forces step: {status}"
                active[k] = False
            step = np.where(active[:, None], np.nan_to_num(d_step), 0.0) * s[:, None]
            m0, _, _ = merit(x, beta, eps, lam, rho)
            t = np.ones(m)
            for _ in range(40):
                xt = np.clip(x + t[:, None] * step, 0.0, cap)
                m1, _, _ = merit(xt, beta, eps, lam, rho)
                worse = m1 > m0 + 1e-13 * np.abs(m0)
                if not worse.any():
                    break
                t[worse] *= 0.5
            t[worse] = 0.0
            x = np.where(active[:, None], np.clip(x + t[:, None] * step, 0.0, cap), x)
            m_mid, eps, _ = merit(x, beta, eps, lam, rho)
            # 2. Forces fixed: β.
            B = Awd * x[:, None, _SEL] / ms[:, None, None] * sr[:, None, None]
            base = (np.einsum("pjm,pm->pj", AFd, x) + mx) / ms[:, None]
            b_new, _ = stacked(solve_betas, (B, sr[:, None] * base + lam / sr[:, None], bmax), 4)
            solved = np.all(np.isfinite(b_new), axis=1)
            cand = np.clip(np.where(solved[:, None], b_new, beta), 0.0, bmax)
            m_new, _, _ = merit(x, cand, eps, lam, rho)
            # Keep the new β only where it does not raise the merit (solver tolerance).
            better = (m_new <= m_mid) & active & solved
            beta = np.where(better[:, None], cand, beta)
            m_end, _, cost = merit(x, beta, eps, lam, rho)
            c = residual(x, beta)
            if options.trace:
                for k in np.flatnonzero(active):
                    per_posture_trace[idx[k]].append({
                        "merit": float(m_end[k]), "cost": float(cost[k]), "residual": float(np.abs(c[k]).max() * ms[k]),
                        "beta": [float(v) for v in beta[k]], "merit_before": float(m0[k]),
                        "merit_after_forces": float(m_mid[k]), "rho": float(rho[k])})
            # 3. Multipliers and penalty.
            lam = np.where(active[:, None], lam + rho[:, None] * c, lam)
            rho = np.where(active, np.minimum(rho * options.rho_growth, options.rho_max), rho)
            X[idx], BETA[idx], EPS[idx], LAM[idx], RHO[idx] = x, beta, eps, lam, rho
            # The polish, where the coupling residual is small enough to trust the
            # active set; it certifies or the sweeps go on.
            if sweep >= options.min_iterations:
                try_now = np.flatnonzero(active & (np.abs(c).max(1) <= options.polish_threshold))
                if try_now.size:
                    tp = time.perf_counter()
                    g = idx[try_now]
                    pr = polish(AF[g], Aw[g], mext[g], params, x[try_now], beta[try_now], eps[try_now],
                                max_iterations=polish_budget(sweep))
                    timings["polish"] += time.perf_counter() - tp
                    keep(g[pr.kkt], pr, np.flatnonzero(pr.kkt))
                    active &= ~done[idx]
                # Warm start from a neighbour: on a trajectory the posture next to a
                # certified one usually shares its active set, so polish from there too.
                open_rows = np.flatnonzero(active)
                ks, qs = [], []
                for side in (-1, 1):
                    q = idx[open_rows] + side
                    ok = (q >= 0) & (q < n)
                    ok[ok] = has_answer[q[ok]]
                    ks.append(open_rows[ok])
                    qs.append(q[ok])
                # (each posture's left neighbour first)
                order = np.argsort(np.concatenate(ks), kind="stable")
                ks, qs = np.concatenate(ks)[order], np.concatenate(qs)[order]
                if ks.size:
                    polish_from_certified(idx[ks], qs, eps[ks], polish_budget(sweep))
                    active &= ~done[idx]
            # The postures still open by now stall in the alternation (the loads
            # the muscles cannot balance were screened out): try the relaxation's start.
            if sweep == options.feasibility_check_after:
                rescue_from_relaxation(idx[active])
                active &= ~done[idx]
            bar.update(sweep, int(done.sum()), n)
            idx = idx[active]
            if sweep == 1:
                # Most feasible postures certify in the first sweep; of the others,
                # those the muscles cannot balance never will.
                idx = screen(idx)

    def rescue_from_relaxation(rows):
        """Polish postures ``rows`` from the lifted problem's LP relaxation, a start in
        the global optimum's basin: for the few postures that stall in the alternation
        (near the muscles' capacity the penalty schedule shared by a stack suits them
        badly). The certified ones are done."""
        tp = time.perf_counter()
        for part in chunks(rows):
            rl, pr = polish_from_relaxation(AF[part], Aw[part], mext[part], params)
            if pr is not None:
                ks = np.flatnonzero(pr.kkt)
                rows = part[rl.feasible][ks]
                X[rows], BETA[rows], EPS[rows], LAM[rows] = pr.x[ks], pr.beta[ks], pr.eps[ks], pr.lam[ks]
                keep(rows, pr, ks)
                for p in rows:
                    messages[p] = ""
        timings["polish"] += time.perf_counter() - tp

    def polish_from_certified(rows, sources, eps0, budget):
        """Polish postures ``rows`` starting from the certified answers of ``sources``
        (one each; a posture may appear more than once) and keep those that certify."""
        tp = time.perf_counter()
        # The neighbour's multipliers start the Newton iteration (closer than least squares).
        lam0 = PL[sources] if np.isfinite(PL[sources]).all() else None
        pr = polish(AF[rows], Aw[rows], mext[rows], params, PX[sources], PB[sources], eps0, max_iterations=budget,
                    lam=lam0)
        timings["polish"] += time.perf_counter() - tp
        # Each posture's first polish that certifies.
        ks = np.flatnonzero(pr.kkt & ~done[rows])
        firsts, at = np.unique(rows[ks], return_index=True)
        keep(firsts, pr, ks[at])
        return pr

    def seed_from_neighbours(targets, both_sides=False):
        """Polish each posture of ``targets`` from the certified posture nearest to it
        in the sequence (a warm start along a trajectory), or from the nearest on
        either side (at a change of active set one side shares the posture's); keep
        what certifies."""
        # The postures with a polished answer (not those done for want of a load, nor
        # those the feasibility LP ruled out).
        certified_idx = np.flatnonzero(has_answer)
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
        pr = polish_from_certified(rows, near, EPS[near], options.polish_iterations)
        # The neighbour's point still starts the sweeps better than zero (for a posture
        # polished twice, its last polish).
        last = rows.size - 1 - np.unique(rows[::-1], return_index=True)[1]
        last = last[~done[rows[last]]]
        X[rows[last]], BETA[rows[last]], EPS[rows[last]] = pr.x[last], pr.beta[last], pr.eps[last]

    # A trajectory (consecutive postures close together): alternate on every
    # ``stride``-th posture, warm-start the others from those, then alternate on what
    # is left. Otherwise every posture is alternated on at once.
    smooth = n >= 16 and np.max(np.abs(np.diff(theta, axis=0))) <= options.trajectory_step
    if options.warm_start and smooth:
        coarse = np.unique(np.round(np.linspace(0, n - 1, max(2, n // options.trajectory_stride))).astype(int))
        coarse = coarse[~done[coarse]]
        run_sweeps(coarse)
        # Seed from the nearest certified posture; what certifies seeds its neighbours
        # in the next round.
        for round_ in range(options.seed_rounds):
            before = int(done.sum())
            seed_from_neighbours(np.flatnonzero(~done), both_sides=round_ > 0)
            if round_ == 0:
                # Most postures certify from their neighbour; of the others, those the
                # muscles cannot balance never will.
                screen(np.flatnonzero(~done))
            if done.sum() == before or done.all():
                break
    run_sweeps(np.flatnonzero(~done))
    rescue_from_relaxation(np.flatnonzero(~done & ~infeasible))
    bar.update(sweep, int(done.sum()), n, final=True)
    bar.close()
    certified = done & ~infeasible
    # Postures that never certified: polish what there is, keep it if it balances (not
    # those the feasibility LP ruled out: no point balances their load, and the polish
    # would spend all its steps finding that out).
    rest = np.flatnonzero(~done)
    if rest.size:
        tp = time.perf_counter()
        pr = polish(AF[rest], Aw[rest], mext[rest], params, X[rest], BETA[rest], EPS[rest])
        timings["polish"] += time.perf_counter() - tp
        bal = np.isfinite(pr.balance) & (pr.balance <= 1e-10 * np.maximum(np.abs(mext[rest]).max(axis=1), 1e-300))
        # Balanced but not a KKT point: its multipliers are not the certificate's.
        keep(rest[bal], pr, np.flatnonzero(bal), certify=False)
        for k, p in enumerate(rest):
            if bal[k]:
                messages[p] = messages[p] or f"balanced, but without a KKT certificate (violation {pr.violation[k]:.2e})"
            else:
                messages[p] = messages[p] or f"did not converge in {options.max_iterations} sweeps"
    x = np.where(has_answer[:, None], PX, X)
    beta = np.where(has_answer[:, None], PB, BETA)
    lam, activation, strain = PL.copy(), PA.copy(), PE.copy()
    x[zero_load] = 0.0
    # The polished points carry their exact inversion already.
    uninverted = ~has_answer
    if uninverted.any():
        inv = invert_force(x[uninverted], params)
        activation[uninverted], strain[uninverted] = inv.activation, inv.strain
    raw = RawSolution(
        force=x * fmax, activation=activation, strain=strain, beta=beta,
        iterations=iterations, messages=messages, time_s=time.perf_counter() - t0,
        certified=certified | zero_load, trace=per_posture_trace, lam=np.where(certified[:, None], lam, np.nan),
    )
    timings["total"] = raw.time_s
    raw.timings = timings
    return raw
