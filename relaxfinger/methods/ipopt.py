"""The direct NLP of docs/model.md §8 with IPOPT through CasADi, with exact second derivatives.

The problem per posture is the direct NLP of :mod:`relaxfinger.formulation.direct_nlp`,
z = (ε (6), a (6), β (4)):

    minimise   J(z) = Σ_i r_i² + a_i² + (ε_i/ε_max)²,   r = F/Fmax = a f(ε) + fp(ε)
    subject to M(θ, β) F + M_ext = 0,  r ≥ 0,  0 ≤ a ≤ 1,  |ε| ≤ ε_max,  0 ≤ β ≤ β_max

posed in the same scaled units (objective J/c_s, equalities /m_s, inequalities r/√c_s,
variables u = z/D; the scales come from :class:`~relaxfinger.formulation.direct_nlp.PostureNLP`,
which also supplies the bounds, the starts and the feasibility test). The NLP is written
once symbolically in CasADi (``SX``), so IPOPT gets the exact gradient, Jacobian and
Hessian of the Lagrangian by algorithmic differentiation. Everything that depends on the
posture — the lifted matrices A_F (3×6) and A_w (3×4), M_ext and the two scales — is a
CasADi *parameter* ``p`` (35 numbers), so the solver is built once per parameter set (and kept
in the caller's :class:`~relaxfinger.methods.workspace.Workspace`) and each posture costs
one IPOPT run (plus the small NNLS of the cost scale).

Options read
------------
``tolerance`` → IPOPT ``tol`` and ``constr_viol_tol`` (scaled units, i.e. relative),
raised to :data:`TOL_FLOOR` (1e-10; the shared default 1e-12 is SLSQP's ``ftol`` and is
below what an interior-point method reaches reliably). ``max_iterations`` → ``max_iter =
max(max_iterations, 200)``, at most :data:`~relaxfinger.methods.base.MAX_ITERATIONS`.
``starts``, ``seed``, ``progress``. IPOPT prints nothing
(``print_level`` 0, ``print_time`` off, no banner).

``bound_relax_factor`` is 0: IPOPT's default relaxes every bound by 1e-8, and projecting
the answer back into the bounds would cost ~1e-8 N·m of balance.

Starts
------
As in :mod:`~relaxfinger.formulation.direct_nlp`: ``starts == 1`` warm-starts each posture from the
previous posture's solution (primal point only; the first posture, and any posture after a
failure or whose warm run fails, from the neutral start); ``starts = N > 1`` draws N
uniform starts from ``numpy.random.default_rng(seed + posture)`` and keeps the best
successful run. ``raw.multistart`` records every run (the keys of
:attr:`~relaxfinger.formulation.direct_nlp.DirectSolution.multistart`; ``message`` is ""
on success, the IPOPT return status otherwise). A zero load is answered exactly (a = ε = 0) without IPOPT.

IPOPT finds a local KKT point of the non-convex NLP, not of the lifted problem;
``kkt_point`` is all False.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

try:
    import casadi as ca
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError(
        "the 'ipopt' method needs CasADi (which ships IPOPT): pip install 'relaxfinger[ipopt]'"
    ) from exc

from ..formulation.block import PostureBlock
from ..formulation.direct_nlp import MIN_ITERATIONS, PostureNLP, solve_postures
from ..model.muscle import MAUREL_K, MAUREL_P, MAUREL_W
from ..model.params import BETA_COLUMNS, Parameters
from .base import MAX_ITERATIONS, MultistartSolution, NlpOptions, progress
from .workspace import Workspace

__all__ = ["solve_ipopt", "IpoptNLP", "ipopt_nlp", "TOL_FLOOR"]

#: IPOPT's ``tol`` (and ``constr_viol_tol``) is at least this.
TOL_FLOOR = 1e-10
#: Number of CasADi parameters: A_F (18, row-major), A_w (12), M_ext (3), m_s, c_s.
N_PARAMS = 35


def _active_force_length_sx(eps, ia: float):
    """Maurel's f(ε) for one muscle, symbolically (docs/model.md §5)."""
    if ia >= 1.0 - 1e-12:
        z = MAUREL_K * ca.log1p(eps)
    else:
        p = MAUREL_P * (1.0 - 1.0 / ia)
        w = MAUREL_W * (1.0 - ia)
        z = ca.expm1(p * ca.log1p(eps)) / w
    return ca.exp(-z * z)


def _parameter_vector(AF, Aw, mext, ms: float, cs: float) -> np.ndarray:
    return np.concatenate([np.asarray(AF, float).ravel(), np.asarray(Aw, float).ravel(),
                           np.asarray(mext, float).ravel(), [ms, cs]])


class IpoptNLP:
    """The CasADi/IPOPT solver of the scaled posture NLP for one parameter set, built once.

    :meth:`solve` runs IPOPT for one posture (a :class:`PostureNLP`, which supplies the
    numbers) from a start ``z0``."""

    def __init__(self, params: Parameters, tol: float, max_iter: int):
        fmax = np.asarray(params.fmax, dtype=float)
        ia = np.asarray(params.ia, dtype=float)
        em = float(params.strain_max)
        b1, b2 = float(params.passive_b1), float(params.passive_b2)
        sel = BETA_COLUMNS.tolist()

        u = ca.SX.sym("u", 16)
        p = ca.SX.sym("p", N_PARAMS)
        AF = ca.reshape(p[0:18], 6, 3).T  # row-major (3, 6)
        Aw = ca.reshape(p[18:30], 4, 3).T  # row-major (3, 4)
        mext, ms, cs = p[30:33], p[33], p[34]
        rs = ca.sqrt(cs)
        eps = em * rs * u[0:6]
        act = rs * u[6:12]
        beta = u[12:16]
        r = ca.vertcat(*[act[i] * _active_force_length_sx(eps[i], float(ia[i])) + b1 * ca.expm1(b2 * eps[i])
                         for i in range(6)])
        force = ca.DM(fmax) * r
        # M(θ, β) F = A_F F + A_w (β ∘ F[BETA_COLUMNS]).
        w = beta * ca.vertcat(*[force[j] for j in sel])
        resid = ca.mtimes(AF, force) + ca.mtimes(Aw, w) + mext
        cost = ca.sumsqr(r) + ca.sumsqr(act) + ca.sumsqr(eps) / em**2
        nlp = {"x": u, "p": p, "f": cost / cs, "g": ca.vertcat(resid / ms, r / rs)}
        opts: dict[str, Any] = {
            "print_time": False,
            "verbose": False,
            "error_on_fail": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "tol": tol,
                "constr_viol_tol": tol,
                "max_iter": int(max_iter),
                "bound_relax_factor": 0.0,
                "hessian_approximation": "exact",
                "mu_strategy": "adaptive",
            },
        }
        self.solver = ca.nlpsol("relaxfinger_posture", "ipopt", nlp, opts)
        self.lbg = np.zeros(9)
        self.ubg = np.concatenate([np.zeros(3), np.full(6, np.inf)])

    def solve(self, nlp: PostureNLP, z0):
        """One IPOPT run from ``z0`` (clipped to the bounds). Returns (z, record) with the
        record keys of :attr:`~relaxfinger.formulation.direct_nlp.DirectSolution.multistart`
        (without ``start``)."""
        D = nlp.var_scale
        z0 = np.clip(np.asarray(z0, dtype=float), nlp.lower, nlp.upper)
        pv = _parameter_vector(nlp.AF, nlp.Aw, nlp.mext, nlp.moment_scale, nlp.cost_scale)
        try:
            sol = self.solver(x0=z0 / D, p=pv, lbx=nlp.lower / D, ubx=nlp.upper / D, lbg=self.lbg, ubg=self.ubg)
            stats = self.solver.stats()
            z = np.clip(D * np.asarray(sol["x"], dtype=float).ravel(), nlp.lower, nlp.upper)
            status = str(stats.get("return_status", ""))
            converged = bool(stats.get("success", False))
            iterations = int(stats.get("iter_count", 0))
        except RuntimeError as exc:  # an evaluation error CasADi could not recover from
            z, status, converged, iterations = np.full(16, np.nan), f"CasADi error: {exc}", False, 0
        return z, nlp.run_record(z, converged, f"IPOPT: {status}", iterations, "IPOPT")


def ipopt_nlp(workspace: Workspace, params: Parameters, tol: float, max_iter: int) -> IpoptNLP:
    """The :class:`IpoptNLP` of a parameter set and IPOPT settings, built the first time
    and kept in ``workspace`` (under a key starting with "ipopt")."""
    key = ("ipopt", tuple(np.asarray(params.fmax, float)), tuple(np.asarray(params.ia, float)),
           float(params.strain_max), float(params.passive_b1), float(params.passive_b2),
           float(tol), int(max_iter))
    return workspace.get(key, lambda: IpoptNLP(params, tol, max_iter))


def solve_ipopt(block: PostureBlock, params: Parameters, options: NlpOptions,
                workspace: Workspace) -> MultistartSolution:
    """Solve every posture's direct NLP with IPOPT (exact Hessian via CasADi); see the
    module doc. ``block`` the postures
    (:class:`~relaxfinger.formulation.block.PostureBlock`); the built solver is kept in
    ``workspace`` for later solves.

    Returns a :class:`~relaxfinger.methods.base.MultistartSolution`: forces N (= ``hill_force(activation, strain)``),
    activations, strains, β; ``iterations`` the IPOPT iterations (of the kept run with
    multistart, of all runs of the posture on a trajectory), ``messages`` "" on success and
    the reason otherwise, ``time_s`` the total (including building the solver when the
    workspace does not hold it yet) and ``posture_time_s`` per posture, ``kkt_point`` all
    False, ``trace`` None, ``multistart`` the record of every run."""
    t0 = time.perf_counter()
    tol = max(float(options.tolerance), TOL_FLOOR)
    max_iter = min(max(int(options.max_iterations), MIN_ITERATIONS), MAX_ITERATIONS)  # the solver takes a C int
    solver = ipopt_nlp(workspace, params, tol, max_iter)  # built once per parameter set (timed)
    n = block.mext.shape[0]
    bar = progress(n, "ipopt", options.progress and n > 1)
    solution = solve_postures(block, params, solver.solve, starts=options.starts, seed=options.seed,
                              warm_start=options.warm_start, on_posture=lambda done, m: bar.update(done, done, m))
    bar.close()
    return MultistartSolution(**solution.fields(params), kkt_point=np.zeros(n, dtype=bool), trace=None,
                         time_s=time.perf_counter() - t0)
