"""The certificate of every answer: a proven lower bound on each posture's global optimum.

For the postures whose answer passed relaxfinger's checks:

1. the exact dual bound (:func:`relaxfinger.certificate.bounds.exact_dual_bound`) at the multipliers
   of the KKT point nearest the answer (the method's, or the active-set polish's from
   it), for all postures at once; where it leaves a gap, the cheap quadratic-floor bound
   at the answer's least-squares multipliers and the polish again (stacked); the larger
   stands;
2. where the gap is still above the tolerance: a local refinement in the paper's own
   variables (SLSQP on (ε, a, β) from the answer, and from the relaxed points of the
   branch and bound's root nodes, which keep a muscle's active and passive branches
   apart). Near a muscle's capacity φ' grows without bound, and a method working in
   force ratios stops a hair above the optimum; the direct NLP is smooth there. Its
   point's multipliers give another bound;
3. where it is still above: branch and bound over force ratios
   (:mod:`relaxfinger.certificate.branch`), which may also find a better point.

Every bound holds for the posture whatever point produced the multipliers, so the best
one is kept. A better point found on the way is returned with the bound; whether it
replaces the method's answer is the caller's choice (the convex pipeline adopts it; a
baseline keeps its own answer and reports its own gap).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..formulation.block import PostureBlock
from ..formulation.polish import polish
from ..formulation.relaxation import SAMPLES, default_samples, relax
from ..model.muscle import RATIO_LIMIT, hill_force, invert_force
from ..model.params import BETA_COLUMNS
from ..model.point import MusclePoint
from .bounds import acceptance_slack_at, dual_lower_bound, exact_dual_bound, quadratic_floor, stationarity_multipliers
from .branch import GAP_TOLERANCE, MAX_NODES, KKTPoint, SearchLimits, branch_and_bound, root_boxes
from .check import equilibrium_tolerance, hill_tolerance, onto_bounds, paper_cost, residuals

__all__ = ["GAP_TOLERANCE", "MAX_NODES", "CheckedAnswer", "LowerBounds", "Refined", "SearchLimits", "certify",
           "derive_once"]


@dataclass
class LowerBounds:
    """Per posture (n,): ``lower`` the proven lower bound (NaN where not computed);
    ``better`` a dict posture → one posture's
    :class:`~relaxfinger.model.point.MusclePoint`, a point cheaper than the answer that
    passed the checks; ``stage`` what closed the gap ("dual", "refinement", "branch and
    bound") or None; ``nodes`` branch-and-bound nodes; ``reason`` why a gap above the
    tolerance remains, or None."""

    lower: np.ndarray
    better: dict = field(default_factory=dict)
    stage: list = field(default_factory=list)
    nodes: np.ndarray | None = None
    reason: list = field(default_factory=list)


@dataclass(frozen=True)
class Refined:
    """What the refinement reached at one posture: its ``point`` (which passed the
    checks), its ``cost``, the ``bound`` its multipliers ``lam`` (3,) prove."""

    point: MusclePoint
    cost: float
    bound: float
    lam: np.ndarray


@dataclass(frozen=True)
class CheckedAnswer:
    """A method's answer for n postures: ``point`` its muscle point; ``ok`` (n,) the
    postures whose answer passed the checks (only those are certified); ``lam`` (n, 3),
    optional, the method's equilibrium multipliers at its KKT points (NaN rows where it
    has none)."""

    point: MusclePoint
    ok: np.ndarray
    lam: np.ndarray | None = None


def derive_once(params) -> None:
    """Compute what a solve and its certificate derive from the Hill constants
    (:meth:`~relaxfinger.model.params.Parameters.derived`: the capacities, the critical
    points of f + fp, the LP's samples of φ, the quadratic floor), so that the copies of
    ``params`` made after it carry them: a sweep's tasks, each of which unpickles its own
    copy, and its samples (:meth:`~relaxfinger.model.params.Parameters.replace`)."""
    default_samples(params, SAMPLES)  # at the LP's default number of samples
    quadratic_floor(params)


def _silent_beta_at_zero(x, beta):
    """β with the coefficients of silent muscles (force ratio ≤ 1e-9) at 0, and whether
    there are any: at such a degenerate point a free β steers where a local method goes."""
    silent = np.asarray(x)[BETA_COLUMNS] <= 1e-9
    return np.where(silent, 0.0, beta), bool(silent.any())


def _reason(bb, gap: float) -> str:
    """Why the branch and bound ``bb`` left the relative ``gap``."""
    if bb.unresolved:
        return (f"branch and bound stopped at {bb.nodes} nodes with a relative gap of {gap:.1e}: HiGHS did not "
                f"solve the LP relaxation of {bb.unresolved} nodes ({bb.lp_message}), which stay open with their "
                "parents' bounds")
    return (f"branch and bound stopped at its node limit ({bb.nodes} nodes) with a relative gap of {gap:.1e}: "
            "a muscle's cost is not convex near its force (close to its capacity)")


def _root_starts(one: PostureBlock, params, cost: float, lp_options=None) -> list:
    """Starts (x, β) for a local method at one posture (``one``, a block without posture
    axis): the LP points of the branch and
    bound's root nodes (:func:`~relaxfinger.certificate.branch.root_boxes`; none where there is one
    root node) whose LP value is below ``cost``, least first."""
    lo, hi, _, _ = root_boxes(params)
    if lo.shape[0] < 2:
        return []
    m = lo.shape[0]
    rl = relax(one.repeated(m), params, lo, hi, lp_options=lp_options)
    order = [j for j in np.argsort(rl.value) if rl.feasible[j] and rl.value[j] < cost]
    return [(rl.x[j], rl.beta[j]) for j in order]


def _gap(cost, lower):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(cost > 0, (cost - lower) / cost, np.where(lower >= cost, 0.0, np.inf))


def certify(block: PostureBlock, params, answer: CheckedAnswer, limits: SearchLimits | None = None) -> LowerBounds:
    """Lower bounds for the postures ``answer.ok`` of an answer (:class:`CheckedAnswer`)
    at the n postures of ``block`` (its lifted matrices and loads for the bounds, its
    moment arms for the checks of the points the refinement finds); ``limits`` the gap
    aimed for and the branch and bound's limits (default
    :class:`~relaxfinger.certificate.branch.SearchLimits`; its ``lp_options`` go to
    HiGHS). The dual bound starts from the method's multipliers ``answer.lam``, and only
    the other postures are polished for theirs."""
    limits = SearchLimits() if limits is None else limits
    run = _Certification(block, params, answer, limits)
    idx = run.idx
    if idx.size == 0:
        return run.result()
    hard = run.open_postures()
    if hard.size:
        # The polish from the answer, for all of them at once.
        v, lam_v = run.bound_from_polish(idx[hard], run.x[hard], run.b[hard], run.e[hard])
        up = v > run.lower[idx[hard]]
        run.lower[idx[hard[up]]], run.lam_best[hard[up]] = v[up], lam_v[up]
        for k in hard:
            if run.closed(k) or run.beyond_the_checks(k):
                continue
            run.refine_locally(k)
            if not run.closed(k):
                run.branch(k)
    # A bound never exceeds a feasible point's cost (rounding aside), nor the cost of a
    # force ratio beyond the capacity the model represents (RATIO_LIMIT).
    run.lower[idx] = np.minimum(np.minimum(run.lower[idx], run.best_cost), RATIO_LIMIT**2)
    run.settle()
    return run.result()


class _Certification:
    """One batch's certificate in the making: the postures, and per posture the best
    bound, multipliers and point found so far (``k`` indexes the certified postures
    ``idx``, ``p = idx[k]`` the batch). Made with the dual bounds of every certified
    posture (:meth:`_dual_bounds`); each later stage improves on them."""

    def __init__(self, block: PostureBlock, params, answer: CheckedAnswer, limits: SearchLimits):
        self.block, self.params = block, params
        self.theta, self.mext, self.AF, self.Aw = block.theta, block.mext, block.AF, block.Aw
        self.answer, self.limits, self.tol = answer, limits, limits.rtol
        n = len(answer.point)
        # The certified postures and their answer in force ratios (NaN strain and β at 0).
        self.idx = idx = np.flatnonzero(answer.ok)
        self.F = answer.point.force[idx]
        self.x = self.F / params.fmax
        self.b = np.nan_to_num(answer.point.beta[idx], nan=0.0)
        self.e = np.nan_to_num(answer.point.strain[idx])
        self.lower = np.full(n, np.nan)
        self.reason: list = [None] * n
        self.nodes = np.zeros(n, dtype=int)
        self.better: dict[int, MusclePoint] = {}
        self.stage: list = ["dual" if k else None for k in np.isin(np.arange(n), idx)]
        # The cost of the best point known and the multipliers of the best bound, per k.
        self.best_cost, self.lam_best = np.zeros(0), np.zeros((0, 3))
        if idx.size:
            self.lower[idx], self.lam_best, cost = self._dual_bounds()
            self.best_cost = cost.copy()

    def result(self) -> LowerBounds:
        return LowerBounds(self.lower, self.better, self.stage, self.nodes, self.reason)

    def beyond_the_checks(self, k) -> bool:
        """Whether what the checks accept is itself worth more than the gap aimed for at
        posture k (a load close to the checks' absolute floor of 1e-12 N·m): a bound
        that covers every accepted point then stays that far below the cost, and no
        stage can close the gap; the reason is recorded."""
        p = self.idx[k]
        cost = self.best_cost[k]
        slack = float(acceptance_slack_at(self.AF[p:p + 1], self.Aw[p:p + 1], self.mext[p:p + 1], self.params,
                                          self.lam_best[k:k + 1], cost_bound=np.array([cost]))[0])
        if not (cost > 0 and slack > self.tol * cost):
            return False
        self.stage[p] = None
        tau = float(equilibrium_tolerance(self.mext[p]))
        self.reason[p] = (f"the checks accept an equilibrium residual of {tau:.1e} N·m (and the rounding of "
                          f"their moments) and a Hill residual of {hill_tolerance(self.params):.1e} N, worth about "
                          f"{slack / cost:.1e} of the cost at this load: no bound that covers every accepted point "
                          f"comes within {self.tol:.0e} of it")
        return True

    def settle(self) -> None:
        """A stage only where the gap is closed by the final numbers, and a reason
        wherever it is not (whatever stopped the stages on the way)."""
        for k, p in enumerate(self.idx):
            if self.closed(k):
                continue
            self.stage[p] = None
            if not self.reason[p]:
                gap = float(_gap(self.best_cost[k], self.lower[p]))
                self.reason[p] = (f"the bounds leave a relative gap of {gap:.1e}" if np.isfinite(gap) else
                                  "no finite lower bound could be proven at this posture")

    def closed(self, k) -> bool:
        return bool(_gap(self.best_cost[k], self.lower[self.idx[k]]) <= self.tol)

    def open(self, k) -> bool:
        # Not `not closed`: an undefined (NaN) gap is neither.
        return bool(_gap(self.best_cost[k], self.lower[self.idx[k]]) > self.tol)

    def open_postures(self) -> np.ndarray:
        """The k whose gap is still above the tolerance."""
        return np.flatnonzero(_gap(self.best_cost, self.lower[self.idx]) > self.tol)

    def _dual_bounds(self):
        """The exact dual bound at the KKT multipliers of the certified postures and,
        where it leaves a gap, the quadratic floor bound at the answer's least-squares
        multipliers: (bound (m,), the KKT multipliers (m, 3), the answer's cost (m,)).
        Reads the answer only."""
        AF, Aw, mext, params, answer = self.AF, self.Aw, self.mext, self.params, self.answer
        idx, F, x, b, e = self.idx, self.F, self.x, self.b, self.e
        lam_kkt = np.full((idx.size, 3), np.nan) if answer.lam is None else np.array(answer.lam, dtype=float)[idx]
        need = ~np.all(np.isfinite(lam_kkt), axis=1)
        if need.any():
            block = self.block.rows(idx[need])
            lam_kkt[need] = polish(block, params, x[need], b[need], e[need], max_iterations=25).lam
        cost = paper_cost(F, answer.point.activation[idx], answer.point.strain[idx], params)
        lb = exact_dual_bound(AF[idx], Aw[idx], mext[idx], params, lam_kkt, eps_hint=e, cost_bound=cost)[0]
        # The dual bound at λ = 0 is 0 exactly (every cost is a sum of squares): it
        # closes the gap of a zero-force answer to a load below the checks' resolution.
        lb = np.fmax(lb, 0.0)
        # Where that leaves a gap: the quadratic floor bound at the answer's least-squares
        # multipliers too.
        rest = np.flatnonzero(_gap(cost, lb) > self.tol)
        if rest.size:
            sub = idx[rest]
            lam_ls = stationarity_multipliers(AF[sub], Aw[sub], params, F[rest], answer.point.beta[sub],
                                              invert_force(x[rest], params).dphi)
            lb[rest] = np.fmax(lb[rest], dual_lower_bound(AF[sub], Aw[sub], mext[sub], params, lam_ls,
                                                          cost_bound=cost[rest]))
        return lb, lam_kkt.copy(), cost

    def refine(self, p, act, eps, bet) -> Refined | None:
        """SLSQP from (a, ε, β) at posture p: what it reaches if that passes the checks,
        else None."""
        from ..formulation.direct_nlp import PostureNLP  # the direct NLP, for the refinement only
        AF, Aw, mext, params, theta = self.AF, self.Aw, self.mext, self.params, self.theta
        nlp = PostureNLP(AF[p], Aw[p], mext[p], params)
        z, _ = nlp.solve(np.r_[np.nan_to_num(eps), np.nan_to_num(act), np.nan_to_num(bet)], 1e-14, 500)
        eps_r, act_r, beta_r = z[:6], z[6:12], z[12:]
        point = onto_bounds(MusclePoint(hill_force(act_r, eps_r, params), act_r, eps_r, beta_r), params)
        one = point.as_batch()
        # The independent check, with the arms (not the matrices the bounds use).
        if not residuals(theta[p:p + 1], mext[p:p + 1], one, params, self.block.arms[p:p + 1]).passed()[0]:
            return None
        c_r = float(paper_cost(one.force, one.activation, one.strain, params)[0])
        inv_r = invert_force(one.force / params.fmax, params)
        lam_r = stationarity_multipliers(AF[p:p + 1], Aw[p:p + 1], params, one.force, one.beta, inv_r.dphi)
        lb_r = float(exact_dual_bound(AF[p:p + 1], Aw[p:p + 1], mext[p:p + 1], params, lam_r,
                                      eps_hint=one.strain, cost_bound=np.array([c_r]))[0][0])
        lb_p, lam_p = self.bound_from_polish(p, point.force / params.fmax, point.beta, point.strain)
        if lb_p[0] > lb_r:
            lb_r, lam_r = float(lb_p[0]), lam_p
        return Refined(point, c_r, lb_r, lam_r[0])

    def bound_from_polish(self, p, x_p, beta_p, eps_p):
        """The best exact dual bound at the multipliers of the KKT points the polish
        reaches from (x, β): as given, and with the β of silent muscles at 0 (where
        the point is degenerate its multipliers are not unique, and the start picks
        them). ``p`` (m,) postures, the others (m, ·); returns (bound (m,), λ (m, 3)).
        All in one polish and one bound."""
        AF, Aw, mext, params = self.AF, self.Aw, self.mext, self.params
        p = np.atleast_1d(p)
        x_p, beta_p, eps_p = (np.atleast_2d(np.nan_to_num(v)) for v in (x_p, beta_p, eps_p))
        b_zero = np.where(x_p[:, BETA_COLUMNS] <= 1e-9, 0.0, beta_p)
        other = np.flatnonzero(np.any(b_zero != beta_p, axis=1))   # where the variant differs
        rows = np.r_[np.arange(p.size), other]
        q = p[rows]
        pr = polish(self.block.rows(q), params, x_p[rows], np.concatenate([beta_p, b_zero[other]]),
                    eps_p[rows], max_iterations=25)
        # (the cost of the best point known at each: the answer's, or a cheaper one's)
        cost = self.best_cost[np.searchsorted(self.idx, q)]
        v = exact_dual_bound(AF[q], Aw[q], mext[q], params, pr.lam, eps_hint=pr.eps, cost_bound=cost)[0]
        best, lam_b = v[:p.size].copy(), pr.lam[:p.size].copy()
        second = v[p.size:] > best[other]
        best[other[second]] = v[p.size:][second]
        lam_b[other[second]] = pr.lam[p.size:][second]
        return best, lam_b

    def take(self, k, found: Refined | None, label):
        """Keep a refined point and its bound where they improve on what is known."""
        if found is None:
            return
        p = self.idx[k]
        if found.bound > self.lower[p]:
            self.lower[p] = found.bound
            self.lam_best[k] = found.lam
        if found.cost < self.best_cost[k]:
            self.best_cost[k] = found.cost
            self.better[p] = found.point
        if self.closed(k):
            self.stage[p] = label

    def refine_from(self, k, x_s, beta_s, label):
        """The refinement from the force ratios ``x_s`` (6,) and β ``beta_s``."""
        inv_s = invert_force(x_s[None], self.params)
        self.take(k, self.refine(self.idx[k], inv_s.activation[0], inv_s.strain[0], beta_s), label)

    def refine_locally(self, k):
        """The refinement in the paper's variables for posture k: from the answer, with
        the β of its silent muscles at 0 (a free β steers where SLSQP goes from there),
        and from the relaxed points of the root nodes that separate a muscle's active
        branch from its passive one (the direct NLP stays on a branch)."""
        p, activation, strain = self.idx[k], self.answer.point.activation, self.answer.point.strain
        self.take(k, self.refine(p, activation[p], strain[p], self.b[k]), "refinement")
        b_zero, any_silent = _silent_beta_at_zero(self.x[k], self.b[k])
        if any_silent and self.open(k):
            self.take(k, self.refine(p, activation[p], strain[p], b_zero), "refinement")
        if self.open(k):
            for xs, bs in _root_starts(self.block.rows(p), self.params, self.best_cost[k], self.limits.lp_options):
                self.refine_from(k, xs, bs, "refinement")
                if self.closed(k):
                    break

    def branch(self, k):
        """The branch and bound for posture k from the best point known, then the
        refinement from its point and, where it stopped early, from its open nodes'
        relaxed points (which may still find a cheaper point; the bound stands)."""
        p, params = self.idx[k], self.params
        start = self.better.get(p)
        x_s, b_s, e_s = ((self.x[k], self.b[k], self.e[k]) if start is None else
                         (start.force / params.fmax, start.beta, start.strain))
        bb = branch_and_bound(self.block.rows(p), params,
                              KKTPoint(x_s, b_s, e_s, self.lam_best[k]), self.limits)
        self.nodes[p] = bb.nodes
        self.lower[p] = max(self.lower[p], bb.lower)
        if bb.improved:
            # The branch and bound's point, refined in the paper's variables too.
            self.refine_from(k, bb.x, bb.beta, "branch and bound")
        if self.open(k):
            for xs, bs in bb.starts:
                self.refine_from(k, xs, bs, "branch and bound")
        if self.closed(k):
            self.stage[p] = "branch and bound"
        else:
            self.stage[p] = None
            self.reason[p] = _reason(bb, float(_gap(self.best_cost[k], self.lower[p])))
