"""The alternating convex pipeline (the default method).

For all postures at once (one stacked problem each, built once in CVXPY with Parameters
so that CVXPY canonicalises it once and every later solve only maps new parameter
values), block coordinate descent on the augmented-Lagrangian merit

    L(x, β; λ, ρ) = Σ_i φ_i(x_i) + λᵀ c + (ρ/2) ‖c‖²,   c = M(θ, β) diag(Fmax) x + M_ext

in scaled units (x = F/Fmax, MODEL.md §8: φ is the least cost of (a, ε) on the Hill curve
for the force ratio x):

1. **β fixed — forces and activations.** A convex QP for the step in x with φ replaced by
   its second-order model (φ'' > 0 on the submaximal branch), bounds 0 ≤ x ≤ capacity;
   then a backtracking line search on the true merit, so L decreases. The activations
   and strains follow from the exact Hill inversion of the new forces, so the strains
   move with the forces (with ε frozen they could not: MODEL.md §8).
2. **Forces fixed — β.** A convex QP (box-constrained least squares) in β; L decreases.
3. λ ← λ + ρ c, ρ raised by continuation. The penalty carries the equilibrium as a
   slack, so every QP is feasible from any start, and β moves even where the
   equilibrium holds exactly (imposed exactly in both steps, the alternation stalls:
   MODEL.md §8).

It stops when the active-set Newton polish (:mod:`relaxfinger.polish`) from the current
point converges to a point whose KKT conditions of the lifted problem hold, for every
posture, or after ``max_iterations`` sweeps. The polished forces are then inverted
exactly through the Hill relation.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np

from ..extensor import lifted_matrices
from ..geometry import moment_arms
from ..muscle import invert_force, local_inversion, max_force_ratio
from ..params import BETA_INDEX
from ..polish import polish
from .base import RawSolution, SolverOptions, progress

_SEL = list(BETA_INDEX)


class StackedSubproblems:
    """The two convex QPs of one alternation sweep, stacked over ``n`` postures and
    built once with CVXPY Parameters (both are DPP: parameters enter linearly)."""

    def __init__(self, n: int):
        self.n = n
        # Forces-and-activations step in the step variable d = x_new − x (scaled units).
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
        # β step.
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


def _solve(problem: cp.Problem, options: SolverOptions):
    kwargs = dict(options.qp_solver_options)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        problem.solve(solver=options.qp_solver, warm_start=True, **kwargs)
    return problem.status


@dataclass
class _State:
    x: np.ndarray
    beta: np.ndarray
    eps: np.ndarray
    lam: np.ndarray
    rho: np.ndarray
    trace: list = field(default_factory=list)


def solve_alternating(theta, mext, params, options: SolverOptions) -> RawSolution:
    """Solve every posture with the alternating pipeline. ``theta`` (n, 3) rad, ``mext``
    (n, 3) N·m. Returns a :class:`RawSolution` (forces N, activations, strains, β)."""
    t0 = time.perf_counter()
    theta = np.atleast_2d(theta)
    mext = np.atleast_2d(mext)
    n = theta.shape[0]
    AF, Aw = lifted_matrices(moment_arms(theta, params), params)  # N·m per N
    fmax = params.fmax
    bmax = np.broadcast_to(params.beta_max, (n, 4))
    cap = max_force_ratio(params) * (1 - 1e-9)
    AFd = AF * fmax  # per unit force ratio
    Awd = Aw * fmax[_SEL]

    def matrix(beta):
        M = AFd.copy()
        M[:, :, _SEL] += Awd * beta[:, None, :]
        return M

    # Per-posture scales: force ratios of the least-norm balance at mid-box β, and the
    # moment those ratios make, so that scaled forces, cost and residual are all O(1).
    beta = np.broadcast_to(0.5 * params.beta_max, (n, 4)).copy()
    M0 = matrix(beta)
    xln = np.stack([np.linalg.lstsq(M0[p], -mext[p], rcond=None)[0] for p in range(n)])
    s = np.maximum(np.max(np.abs(xln), axis=1), 1e-12)
    ms = np.maximum(np.linalg.norm(M0, ord=2, axis=(1, 2)) * s, 1e-300)
    zero_load = np.max(np.abs(mext), axis=1) == 0.0

    sub = StackedSubproblems(n)
    st = _State(x=np.zeros((n, 6)), beta=beta, eps=np.zeros((n, 6)), lam=np.zeros((n, 3)),
                rho=np.full(n, options.rho0))

    def residual(x, beta):
        return (np.einsum("pjm,pm->pj", matrix(beta), x) + mext) / ms[:, None]

    def merit(x, beta, eps):
        e, a, phi, dphi, d2phi = local_inversion(x, eps, params)
        c = residual(x, beta)
        r = np.sqrt(st.rho)[:, None]
        return phi.sum(1) / s**2 + 0.5 * np.sum((r * c + st.lam / r) ** 2, axis=1), e, phi.sum(1)

    done = zero_load.copy()
    polished = [None] * n
    iterations = np.zeros(n, dtype=int)
    messages = [""] * n
    sweep = 0
    bar = progress(options.max_iterations, "alternating", options.progress and n > 1)
    for sweep in range(1, options.max_iterations + 1):
        active = ~done
        iterations[active] += 1
        # 1. β fixed: forces (and through the Hill inversion, activations and strains).
        e, a, phi, dphi, d2phi = local_inversion(st.x, st.eps, params)
        st.eps = e
        y = st.x / s[:, None]
        sr = np.sqrt(st.rho)
        J = matrix(st.beta) * (s[:, None, None] / ms[:, None, None]) * sr[:, None, None]
        c = residual(st.x, st.beta)
        for j in range(3):
            for i in range(6):
                sub.jac[j][i].value = J[:, j, i]
        sub.c0.value = sr[:, None] * c + st.lam / sr[:, None]
        sub.sqrt_h.value = np.sqrt(np.clip(d2phi, options.min_curvature, None))
        sub.grad.value = dphi / s[:, None]
        sub.lower.value = -y
        sub.upper.value = np.maximum(cap / s[:, None] - y, 0.0)
        status = _solve(sub.forces, options)
        if sub.d.value is None:
            messages = [f"QP solver {options.qp_solver} failed on the forces step: {status}"] * n
            break
        step = sub.d.value * s[:, None]
        m0, _, _ = merit(st.x, st.beta, st.eps)
        t = np.ones(n)
        for _ in range(40):
            xt = np.clip(st.x + t[:, None] * step, 0.0, cap)
            m1, e1, _ = merit(xt, st.beta, st.eps)
            worse = m1 > m0 + 1e-13 * np.abs(m0)
            if not worse.any():
                break
            t[worse] *= 0.5
        t[worse] = 0.0
        st.x = np.where(active[:, None], np.clip(st.x + t[:, None] * step, 0.0, cap), st.x)
        m_mid, st.eps, _ = merit(st.x, st.beta, st.eps)
        # 2. Forces fixed: β.
        F = st.x
        B = Awd * F[:, None, _SEL] / ms[:, None, None] * sr[:, None, None]
        base = (np.einsum("pjm,pm->pj", AFd, F) + mext) / ms[:, None]
        for j in range(3):
            for i in range(4):
                sub.bjac[j][i].value = B[:, j, i]
        sub.b0.value = sr[:, None] * base + st.lam / sr[:, None]
        sub.bmax.value = np.array(bmax)
        status_b = _solve(sub.betas, options)
        if sub.b.value is not None:
            cand = np.clip(sub.b.value, 0.0, bmax)
            m_new, _, _ = merit(st.x, cand, st.eps)
            # Keep the new β only where it does not raise the merit (solver tolerance).
            better = (m_new <= m_mid) & active
            st.beta = np.where(better[:, None], cand, st.beta)
        m_end, _, cost = merit(st.x, st.beta, st.eps)
        c = residual(st.x, st.beta)
        if options.trace:
            st.trace.append({"merit": m_end.copy(), "cost": cost.copy(), "residual": np.abs(c).max(1) * ms,
                             "beta": st.beta.copy(), "merit_after_forces": m_mid.copy(), "merit_before": m0.copy()})
        # 3. Multipliers and penalty.
        st.lam = np.where(active[:, None], st.lam + st.rho[:, None] * c, st.lam)
        st.rho = np.where(active, np.minimum(st.rho * options.rho_growth, options.rho_max), st.rho)
        # Try the polish where the coupling residual is small.
        if sweep >= options.min_iterations:
            try_now = np.flatnonzero(active & (np.abs(c).max(1) <= options.polish_threshold))
            if try_now.size:
                pr = polish(AF[try_now], Aw[try_now], mext[try_now], params, st.x[try_now], st.beta[try_now], st.eps[try_now])
                for k, p in enumerate(try_now):
                    if pr.kkt[k]:
                        polished[p] = (pr.x[k], pr.beta[k], pr.violation[k])
                        done[p] = True
        bar.update(sweep, int(done.sum()), n)
        if done.all():
            break
    bar.close()
    certified = done.copy()
    # Postures that never certified: polish what there is, keep it if it balances.
    rest = np.flatnonzero(~done)
    if rest.size:
        pr = polish(AF[rest], Aw[rest], mext[rest], params, st.x[rest], st.beta[rest], st.eps[rest])
        for k, p in enumerate(rest):
            if np.isfinite(pr.balance[k]) and pr.balance[k] <= 1e-10 * max(np.abs(mext[p]).max(), 1e-300):
                polished[p] = (pr.x[k], pr.beta[k], pr.violation[k])
                messages[p] = messages[p] or f"balanced, but without a KKT certificate (violation {pr.violation[k]:.2e})"
            else:
                messages[p] = messages[p] or f"did not converge in {options.max_iterations} sweeps"
    x = st.x.copy()
    beta = st.beta.copy()
    for p, pol in enumerate(polished):
        if pol is not None:
            x[p], beta[p] = pol[0], pol[1]
    x[zero_load] = 0.0
    inv = invert_force(x, params)
    return RawSolution(
        force=x * fmax, activation=inv.activation, strain=inv.strain, beta=beta,
        iterations=iterations, messages=messages, time_s=time.perf_counter() - t0,
        certified=certified | zero_load,
        trace=_trace_per_posture(st.trace, n) if options.trace else None,
    )


def _trace_per_posture(trace, n):
    out = []
    for p in range(n):
        out.append([{"merit": float(t["merit"][p]), "cost": float(t["cost"][p]),
                     "residual": float(t["residual"][p]), "beta": [float(v) for v in t["beta"][p]],
                     "merit_before": float(t["merit_before"][p]), "merit_after_forces": float(t["merit_after_forces"][p])}
                    for t in trace])
    return out
