"""Proven lower bounds on a posture's global optimum (docs/model.md §3 and §8).

The posture problem in the lifted variables (x = F/Fmax, ω_j = β_j x_j) is

    minimise Σ_i φ_i(x_i)  subject to  A_F D x + A_w D ω + M_ext = 0,
                                        0 ≤ ω_j ≤ β_max,j x_j,  0 ≤ x_i ≤ cap_i

(D = diag(Fmax)). Weak duality needs no convexity: for any multipliers λ (N·m⁻¹ per unit
cost) and any under-estimator φ̌_i ≤ φ_i,

    LB(λ) = λᵀ M_ext + Σ_i min_{0 ≤ x ≤ cap_i} [ φ̌_i(x) + c_i(λ) x ],
    c_i = Fmax_i (A_Fᵀλ)_i + [i a β muscle] Fmax_i β_max,j min(0, (A_wᵀλ)_j),

is at most the global optimum (the ω part of the Lagrangian is minimised over its
interval in closed form). Here φ̌_i(x) = (1 + κ_i) x², with κ_i a proven lower bound on
ψ_i(r)/r² = min {a² + (ε/ε_max)²}/r² over every point of the Hill curve
(:func:`quadratic_floor`); then each 1-D minimum is in closed form and the bound is
exact arithmetic on a few numbers per posture. Evaluated at the multipliers of a
(near-)optimal point it is tight to O(r) where the muscles are far from capacity: a cheap
first bound.

:func:`exact_dual_bound` uses φ_i itself: each 1-D minimum is bounded from below by a
branch and bound over the strain (:func:`inner_minimum`), so at the optimum's
multipliers the bound meets the optimum (to 1e-10 relative) wherever the muscles' costs
agree with their convex envelopes at the optimal forces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.extensor import equilibrium_matrix
from ..model.muscle import RATIO_LIMIT, _z_derivatives, active_force_length, max_force_ratio, passive_force_length
from ..model.params import BETA_COLUMNS, Parameters
from .check import equilibrium_tolerance, hill_tolerance

#: Where a stiff passive law's force overflows, the interval arithmetic meets inf and NaN;
#: a NaN bound counts as none (−inf) and a NaN cell is never dropped, so no bound is
#: wrong, and the floating-point warnings say nothing to the user.
_QUIET = np.errstate(over="ignore", invalid="ignore")


def quadratic_floor(params: Parameters, ratio: float = 1.0 + 3e-4, smallest: float = 1e-10) -> np.ndarray:
    """κ_i (shape (6,)): a proven lower bound of (a² + (ε/ε_max)²) / (a f(ε) + fp(ε))² over
    all a ∈ [0, 1], |ε| ≤ ε_max with a f + fp > 0, so that φ_i(r) ≥ (1 + κ_i) r².

    For fixed ε the ratio is least at a* = f e²/fp (e = ε/ε_max) when 0 < a* ≤ 1, where it
    equals 1/(f² + (fp/e)²), and at a = 1 otherwise, where it is (1 + e²)/(f + fp)². On a
    cell [ε1, ε2] of a grid these are bounded below using that f falls away from ε = 0
    and fp(ε)/ε rises (fp is convex with fp(0) = 0) — so every cell gives a valid bound
    and the minimum over cells is one. The grid is geometric in |ε| (``ratio``), so the
    bound is within about 2(ratio − 1) of the true infimum. Computed once per parameter
    set (:meth:`~relaxfinger.model.params.Parameters.derived`; read-only)."""
    return params.derived(_quadratic_floor, ratio, smallest)


@_QUIET
def _quadratic_floor(params: Parameters, ratio: float, smallest: float) -> np.ndarray:
    em, b1, b2 = params.strain_max, params.passive_b1, params.passive_b2
    n = max(int(np.ceil(np.log(em / smallest) / np.log(ratio))), 1)  # (a strain range below smallest: one cell)
    pos = em * ratio ** -np.arange(n + 1)[::-1]          # smallest … ε_max
    edges = np.concatenate([[0.0], pos])                # cells [edges[k], edges[k+1]]
    lo, hi = edges[:-1], edges[1:]
    ia = params.ia[:, None]
    f_lo = active_force_length(lo, ia)                  # f is largest at the cell's inner end
    p_hi = passive_force_length(hi, b1, b2)             # fp is largest at the outer end
    e_lo, e_hi = lo / em, hi / em
    with np.errstate(over="ignore"):  # a stiff passive law: fp² overflows, the bound is 0
        # Branch a* ≤ 1: 1/(f² + (fp/e)²) with f ≤ f(ε1) and fp/e ≤ fp(ε2)/e2.
        bound_a = 1.0 / (f_lo**2 + (p_hi / e_hi) ** 2)
        # Branch a = 1: (1 + e²)/(f + fp)² with e ≥ e1, f ≤ f(ε1), fp ≤ fp(ε2).
        bound_b = (1.0 + e_lo**2) / (f_lo + p_hi) ** 2
    kappa = np.minimum(bound_a, bound_b).min(axis=1)
    # Negative strains (fp < 0): only a = 1 is relevant, (1 + e²)/(f + fp)² ≥ 1/(max f)² ≥ 1.
    kappa = np.minimum(kappa, 1.0)
    # Rounding of the few operations above: keep a relative margin.
    return kappa * (1.0 - 1e-12)


@_QUIET
def acceptance_slack(AF, Aw, mext, params: Parameters, lam, c, box: Box | None = None,
                     cost_bound=None) -> np.ndarray:
    """How far below LB(λ) the cost of a point the checks accept can lie (n,).

    The checks pass a point within its bounds exactly, whose joint moments balance the load to τ
    (:func:`~relaxfinger.certificate.check.equilibrium_tolerance`) and whose forces lie
    within η_i = :func:`~relaxfinger.certificate.check.hill_tolerance` / Fmax_i of the
    Hill curve (docs/model.md §8). For such a point

        cost ≥ LB(λ) − τ Σ_j |λ_j| − Σ_i η_i w_i,

    where muscle i's window holds x = 0 at ε = 0 (the root, and the nodes at the foot of
    a muscle's force range) w_i = 0 for c_i ≥ 0 and |c_i| + 4η_i for c_i < 0, elsewhere
    the largest |2x + c_i| over its window [lo_i, hi_i]. τ carries a margin for the
    rounding of the checks' moments at forces up to the capacity, or, given
    ``cost_bound`` (n,), the cost of a point the checks accept, up to R = max(√cost_bound,
    2) Fmax: a point with a force ratio above R costs more than that point, so the
    optimum lies below (2 is above the capacities of the published Hill constants,
    whose bounds stay as they are; a stiff passive law's capacity may be 1e100).
    ``c`` (n, 6) the prices c_i(λ); ``box`` as in :func:`exact_dual_bound`."""
    lam = np.abs(np.asarray(lam, dtype=float))
    cap = max_force_ratio(params)
    fmax = params.fmax
    eta = hill_tolerance(params) / fmax
    box = Box() if box is None else box
    lo = np.zeros_like(c) if box.lo is None else np.broadcast_to(np.asarray(box.lo, dtype=float), c.shape)
    hi = np.broadcast_to(cap, c.shape) if box.hi is None else np.broadcast_to(np.asarray(box.hi, dtype=float), c.shape)
    foot = lo <= 0.0
    if box.eps_lo is not None:
        foot = foot & (np.asarray(box.eps_lo, dtype=float) <= 0.0) & (np.asarray(box.eps_hi, dtype=float) >= 0.0)
    w = np.where(foot, np.where(c >= 0.0, 0.0, 4.0 * eta - c),
                 np.maximum(np.abs(2.0 * lo + c), np.abs(2.0 * hi + c)))
    # The largest sum of moment magnitudes at a joint: the scale of the checks' rounding.
    top = np.broadcast_to(cap, c.shape)
    if cost_bound is not None:
        top = np.minimum(top, np.maximum(np.sqrt(np.asarray(cost_bound, dtype=float)), 2.0)[:, None])
    reach = (np.einsum("pjm,pm->pj", np.abs(AF), fmax * top)
             + np.einsum("pjb,pb->pj", np.abs(Aw), fmax[BETA_COLUMNS] * params.beta_max * top[:, BETA_COLUMNS]))
    tau = equilibrium_tolerance(mext) * (1.0 + 1e-9) + 64.0 * _ULP * reach.max(axis=1)
    return tau * lam.sum(axis=1) + (eta * w).sum(axis=1)


def acceptance_slack_at(AF, Aw, mext, params: Parameters, lam, cost_bound=None) -> np.ndarray:
    """:func:`acceptance_slack` at the multipliers ``lam`` (n, 3), over the whole box:
    about how much less than the optimum a point the checks accept may cost (n,), to
    first order where ``lam`` are the optimum's multipliers."""
    lam = np.nan_to_num(np.asarray(lam, dtype=float))
    return acceptance_slack(AF, Aw, mext, params, lam, _costs(AF, Aw, params, lam), cost_bound=cost_bound)


@_QUIET
def dual_lower_bound(AF, Aw, mext, params: Parameters, lam, kappa=None, cost_bound=None) -> np.ndarray:
    """LB(λ) of the module doc for n postures: ``AF`` (n, 3, 6) and ``Aw`` (n, 3, 4) the
    lifted matrices (N·m per N), ``mext`` (n, 3) N·m, ``lam`` (n, 3) multipliers per unit
    cost (the polish's λ). Returns (n,) lower bounds of the paper's cost; valid for any
    finite λ (NaN λ gives −inf)."""
    kappa = quadratic_floor(params) if kappa is None else kappa
    cap = max_force_ratio(params)
    lam = np.asarray(lam, dtype=float)
    c = _costs(AF, Aw, params, lam)
    q = 1.0 + kappa
    x = np.clip(-c / (2.0 * q), 0.0, cap)
    inner = q * x * x + c * x
    lb = np.einsum("pj,pj->p", lam, np.asarray(mext, dtype=float)) + inner.sum(axis=1)
    lb = lb - acceptance_slack(AF, Aw, mext, params, lam, c, cost_bound=cost_bound)
    return np.where(np.all(np.isfinite(lam), axis=1), lb, -np.inf)


def stationarity_multipliers(AF, Aw, params: Parameters, force, beta, dphi) -> np.ndarray:
    """Multipliers λ (n, 3) that best satisfy stationarity, φ_i'(x_i) + Fmax_i (M(β)ᵀλ)_i
    = 0, on the muscles with force (least squares): the multipliers of an optimal point,
    where a point is optimal. ``dphi`` (n, 6) is φ' at the forces (from
    :func:`~relaxfinger.model.muscle.invert_force`); ``force`` (n, 6) N, ``beta`` (n, 4)."""
    x = np.asarray(force, dtype=float) / params.fmax
    b = np.nan_to_num(np.asarray(beta, dtype=float), nan=0.0)
    G = equilibrium_matrix(AF, Aw, b) * params.fmax  # (n, 3, 6)
    # Forces and β within a hair of their bounds count as at them: a local NLP solver
    # leaves silent muscles at 1e-12 rather than 0.
    on = x > 1e-7 * np.maximum(x.max(axis=-1, keepdims=True), 1e-300)
    rows_x = np.where(on[:, :, None], np.swapaxes(G, 1, 2), 0.0)  # (n, 6, 3)
    rhs_x = np.where(on, -np.nan_to_num(dphi), 0.0)
    # A β strictly inside its box with its muscle pulling: (A_wᵀλ)_j = 0.
    bmax = params.beta_max
    inside = on[:, BETA_COLUMNS] & (b > 1e-6 * bmax) & (b < bmax * (1 - 1e-6))
    scale = (np.abs(rows_x).max(axis=(1, 2), keepdims=True)
             / np.maximum(np.abs(Aw).max(axis=(1, 2), keepdims=True), 1e-300))
    rows_b = np.where(inside[:, :, None], np.swapaxes(Aw, 1, 2) * scale, 0.0)  # (n, 4, 3)
    rows = np.concatenate([rows_x, rows_b], axis=1)
    rhs = np.concatenate([rhs_x, np.zeros(inside.shape)], axis=1)
    return np.einsum("pij,pj->pi", np.linalg.pinv(rows, rcond=1e-13), rhs)


# --------------------------------------------------------------------------------------
# The exact dual function: each muscle's 1-D minimum bounded by branch and bound in ε
# --------------------------------------------------------------------------------------

_ULP = np.finfo(float).eps


def _span(v0, v1):
    return np.minimum(v0, v1), np.maximum(v0, v1)


def _mul(alo, ahi, blo, bhi):
    p1, p2, p3, p4 = alo * blo, alo * bhi, ahi * blo, ahi * bhi
    return (np.minimum(np.minimum(p1, p2), np.minimum(p3, p4)),
            np.maximum(np.maximum(p1, p2), np.maximum(p3, p4)))


def _mul_pos(alo, ahi, blo, bhi):
    """[alo, ahi] · [blo, bhi] for a nonnegative first interval."""
    return np.minimum(alo * blo, ahi * blo), np.maximum(alo * bhi, ahi * bhi)


def _end_values(e, ia, b1, b2):
    """What the cell bounds need at a strain ε (one cell end), as rows of one array
    (7, ...): z, z', z'' of f = exp(−z²), f itself, and fp, fp', fp''. Cells share their
    ends, so each end is evaluated once."""
    z = _z_derivatives(e, ia, 2)
    d = b1 * b2 * np.exp(b2 * e)
    return np.stack([z[0], z[1], z[2], np.exp(-z[0] * z[0]), b1 * np.expm1(b2 * e), d, b2 * d])


def _cell_enclosures(V0, V1):
    """Enclosures over a cell [e0, e1] of f, f', f'' and fp, fp', fp'' (each a (lo, hi)
    pair), from the monotone pieces: z, z', z'' of f = exp(−z²) and fp, fp', fp'' are
    each monotone in ε, so their ranges are spanned by the cell's ends (``V0``, ``V1``
    from :func:`_end_values`); f' = −2 z z' f and f'' = f (4z²z'² − 2z'² − 2 z z'') are
    then enclosed by interval arithmetic."""
    zl, zh = _span(V0[0], V1[0])
    dl, dh = _span(V0[1], V1[1])
    sl, sh = _span(V0[2], V1[2])
    z2l, z2h = _sq(zl, zh)
    fl, fh = np.exp(-z2h), np.exp(-z2l)
    d2l, d2h = _sq(dl, dh)
    tl, th = z2l * d2l, z2h * d2h                   # z² z'² (both ≥ 0)
    ul, uh = _mul(zl, zh, sl, sh)                   # z z''
    gl = 4.0 * tl - 2.0 * d2h - 2.0 * uh
    gh = 4.0 * th - 2.0 * d2l - 2.0 * ul
    f2l, f2h = _mul_pos(fl, fh, gl, gh)
    vl, vh = _mul(zl, zh, dl, dh)                   # z z'
    f1l, f1h = _mul_pos(fl, fh, -2.0 * vh, -2.0 * vl)
    return (fl, fh), (f1l, f1h), (f2l, f2h), (V0[4], V1[4]), (V0[5], V1[5]), (V0[6], V1[6])


def _div(nl, nh, dl, dh):
    """[nl, nh] / [dl, dh] for a positive denominator interval."""
    dl = np.maximum(dl, 1e-300)
    with np.errstate(over="ignore", invalid="ignore"):
        q1, q2, q3, q4 = nl / dl, nl / dh, nh / dl, nh / dh
    return (np.minimum(np.minimum(q1, q2), np.minimum(q3, q4)),
            np.maximum(np.maximum(q1, q2), np.maximum(q3, q4)))


def _sq(lo, hi):
    a, b = lo * lo, hi * hi
    return np.where((lo <= 0) & (hi >= 0), 0.0, np.minimum(a, b)), np.maximum(a, b)


def _ends(e, V, c, em):
    """At a cell end: G = qa a² + qb a + qc as a quadratic in a, and its minimiser over
    every real a."""
    f, fp = V[3], V[4]
    qa = f * f + 1.0
    qb = (2.0 * fp + c) * f
    qc = fp * fp + c * fp + (e / em) ** 2
    return f, fp, qa, qb, qc, -qb / (2.0 * qa)


def _valley_slope(e, V, c, em):
    """h'(ε) at a cell end (h of :func:`_reduced_curvature`), h' = 2ε/ε_max² + u u'/(2v)
    − u² v'/(4v²), and the sum of its terms' sizes (for its rounding margin)."""
    f = V[3]
    u, u1 = 2.0 * V[4] + c, 2.0 * V[5]
    v = 1.0 + f * f
    v1 = -4.0 * V[0] * V[1] * f * f                       # 2 f f', f' = −2 z z' f
    t0, t1, t2 = 2.0 * e / em**2, u * u1 / (2.0 * v), u * u * v1 / (4.0 * v * v)
    return t0 + t1 - t2, np.abs(t0) + np.abs(t1) + np.abs(t2)


def _tangent_bound(h0, s0, d, d_size, m, w):
    """The minimum over t ∈ [0, w] of h0 + d t + m t²/2: a lower bound of h on a cell of width w
    from one end (value h0, slope d into the cell) when m ≤ h'' on the cell; as computed,
    and less the rounding margin of the candidate it comes from (relative to the sizes
    of its terms: ``s0`` those of h0, ``d_size`` those of d). The minimum is at an end,
    or inside at t* = −d/m (where it is h0 − d²/(2m)); a margin only as large as the
    candidate's own terms keeps the bound tight at the hint, where t* ≈ 0."""
    marg = 1e3 * _ULP
    at_w = h0 + (d + 0.5 * m * w) * w
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        pos = m > 0.0
        t_in = np.where(pos, -d / np.where(pos, m, 1.0), -1.0)
        inside = pos & (t_in > 0.0) & (t_in < w)
        at_in = np.where(inside, h0 + 0.5 * d * t_in, np.inf)          # h0 − d²/(2m)
        raw = np.minimum(np.minimum(h0, at_w), at_in)
        proven = np.minimum(np.minimum(h0 - marg * s0, at_w - marg * (s0 + d_size * w + np.abs(m) * w * w)),
                            at_in - marg * (s0 + np.abs(d * t_in) + t_in * d_size))
    return np.where(np.isnan(raw), -np.inf, raw), np.where(np.isnan(proven), -np.inf, proven)


def _end_data(e, V, c, lo, hi, em):
    """What :func:`_reduced_bound` needs at a cell end for the price ``c`` and the force
    window [lo, hi], as rows (6, ...) to append to its :func:`_end_values`: the valley
    h(ε) (G at the best real a) and the sizes of its terms, its slope h'(ε) and that of
    its terms (:func:`_valley_slope`), and the least G at a feasible point of this ε (its
    own a-range; +inf if none) with that point's X. Cells share their ends, so each is
    computed once."""
    f, fp, qa, qb, qc, a_free = _ends(e, V, c, em)
    h = (qa * a_free + qb) * a_free + qc
    size = qa * a_free * a_free + np.abs(qb * a_free) + fp * fp + np.abs(c * fp) + (e / em) ** 2
    d, d_size = _valley_slope(e, V, c, em)
    with np.errstate(divide="ignore", invalid="ignore"):
        lo_e = np.clip((lo - fp) / f, 0.0, 1.0)
        hi_e = np.clip((hi - fp) / f, 0.0, 1.0)
    ae = np.clip(a_free, lo_e, hi_e)
    xe = ae * f + fp
    ok = (lo_e <= hi_e) & (xe >= lo) & (xe <= hi)
    ge = np.where(ok, (qa * ae + qb) * ae + qc, np.inf)
    return np.stack([h, size, d, d_size, ge, xe])


def _with_end_data(e, V, c, lo, hi, em):
    """:func:`_end_values` rows ``V`` (7, ...) with the :func:`_end_data` rows below (13, ...)."""
    return np.concatenate([V, _end_data(e, V, c, lo, hi, em)])


@dataclass(frozen=True)
class _Cells:
    """Cells [e0, e1] of the strain, one per element: their ends' :func:`_end_values`
    ``V0``, ``V1`` (rows × cells; with their :func:`_end_data` rows where computed), the
    :func:`_cell_enclosures` ``enc``, and the price ``c`` and force window [lo, hi] of
    the minimum each cell belongs to."""

    e0: np.ndarray
    e1: np.ndarray
    V0: np.ndarray
    V1: np.ndarray
    enc: tuple
    c: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def __getitem__(self, k) -> "_Cells":
        return _Cells(self.e0[k], self.e1[k], self.V0[:, k], self.V1[:, k], tuple((u[k], v[k]) for u, v in self.enc),
                      self.c[k], self.lo[k], self.hi[k])


def _reduced_bound(cells: _Cells, em):
    """The cheap first bound of a cell, along the valley of G in a (every real a, so it
    needs no enclosure of the feasible a; :func:`_reduced_curvature`): (as computed, less
    its rounding margin); and the least G found at a feasible point of the cell's ends
    (with its X). Two bounds on the valley h, the larger kept: the secant one,
    min(h(e0), h(e1)) − μ_h w²/8, and the tangent one from each end with a lower bound on
    h'' (:func:`_tangent_bound`), which is tight on a wide cell where h is convex and
    its minimiser lies at an end or inside (a hair from the hint). Tight where a is free
    at the minimiser, which is where most cells are dropped; :func:`_cell_bound` adds the
    bounds that see a's and the force's limits. The cells' ``V0``, ``V1`` may carry the
    ends' :func:`_end_data` (13 rows; else it is computed here)."""
    e0, e1, V0, V1, enc, c, lo, hi = (cells.e0, cells.e1, cells.V0, cells.V1, cells.enc, cells.c, cells.lo, cells.hi)
    D0 = V0[7:] if V0.shape[0] > 7 else _end_data(e0, V0, c, lo, hi, em)
    D1 = V1[7:] if V1.shape[0] > 7 else _end_data(e1, V1, c, lo, hi, em)
    mu_h, mu_l = _reduced_curvature(c, enc, em, lower=True)
    w = e1 - e0
    t0 = _tangent_bound(D0[0], D0[1], D0[2], D0[3], mu_l, w)
    t1 = _tangent_bound(D1[0], D1[1], -D1[2], D1[3], mu_l, w)
    raw = np.minimum(D0[0], D1[0]) - mu_h * (w * w / 8.0)
    proven = raw - 1e3 * _ULP * np.maximum(D0[1], D1[1])
    second = D1[4] < D0[4]
    best_ub = np.where(second, D1[4], D0[4])
    best_x = np.where(second, D1[5], np.where(np.isfinite(D0[4]), D0[5], np.nan))
    return (np.maximum(raw, np.maximum(t0[0], t1[0])), np.maximum(proven, np.maximum(t0[1], t1[1])),
            best_ub, best_x)


def _cell_bound(cells: _Cells, em):
    """Lower bounds of G = X² + cX + a² + (ε/ε_max)², X = a f(ε) + fp(ε), over the cell
    ε ∈ [e0, e1] and the a ∈ [0, 1] with lo ≤ X ≤ hi, as computed and less their
    rounding margin (the proven one), +inf where the cell holds no feasible point
    (``cells`` a :class:`_Cells`).

    Two bounds, the larger kept. In (a, ε): the a of the cell's feasible points lie in
    an enclosure [a_min, a_max]; for each such a, ∂²G/∂ε² ≤ μ on the cell, so G(a, ε) ≥
    min(G(a, e0), G(a, e1)) − μ w²/8 (w = e1 − e0), and each end's minimum over a is that
    of a convex quadratic. In (X, ε), with a = (X − fp)/f: the same argument at fixed X
    over an enclosure of the cell's X — tight where the force bounds lo, hi are the
    active constraints (a silent muscle), as the first is where a's bounds are."""
    e0, e1, V0, V1, c, lo, hi = cells.e0, cells.e1, cells.V0, cells.V1, cells.c, cells.lo, cells.hi
    (fl, fh), (f1l, f1h), (f2l, f2h), (pl, ph), (dl, dh), (ql, qh) = cells.enc
    w2 = (e1 - e0) ** 2 / 8.0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        nlo = lo - ph
        a_min = np.where(nlo >= 0, nlo / fh, nlo / np.maximum(fl, 1e-300))
        nhi = hi - pl
        a_max = np.where(nhi >= 0, nhi / np.maximum(fl, 1e-300), nhi / fh)
    a_min = np.clip(np.nan_to_num(a_min, nan=0.0), 0.0, 1.0)
    a_max = np.clip(np.nan_to_num(a_max, nan=1.0), 0.0, 1.0)
    empty = a_min > a_max
    x_lo = np.maximum(a_min * fl + pl, lo)
    x_hi = np.minimum(a_max * fh + ph, hi)
    empty |= x_lo > x_hi
    # (a, ε): curvature of G along ε at fixed a ∈ [a_min, a_max].
    ax_lo, ax_hi = a_min * fl + pl, a_max * fh + ph          # X along such segments
    xl2 = np.minimum(a_min * f2l, a_max * f2l) + ql
    xh2 = np.maximum(a_min * f2h, a_max * f2h) + qh
    _, th = _mul(2.0 * ax_lo + c, 2.0 * ax_hi + c, xl2, xh2)
    x1l = np.minimum(a_min * f1l, a_max * f1l) + dl
    x1h = np.maximum(a_min * f1h, a_max * f1h) + dh
    mu_a = np.maximum(0.0, 2.0 * _sq(x1l, x1h)[1] + th + 2.0 / em**2)
    # (X, ε): A = (X − fp)/f, A' = −(fp' + A f')/f, A'' = −(fp'' + 2A' f' + A f'')/f and
    # ∂²G/∂ε² = 2A'² + 2A A'' + 2/ε_max² at fixed X ∈ [x_lo, x_hi].
    Al, Ah = _div(x_lo - ph, x_hi - pl, fl, fh)
    t1 = _mul(Al, Ah, f1l, f1h)
    A1l, A1h = _div(-(dh + t1[1]), -(dl + t1[0]), fl, fh)
    t2 = _mul(A1l, A1h, f1l, f1h)
    t3 = _mul(Al, Ah, f2l, f2h)
    A2l, A2h = _div(-(qh + 2.0 * t2[1] + t3[1]), -(ql + 2.0 * t2[0] + t3[0]), fl, fh)
    mu_x = np.maximum(0.0, 2.0 * _sq(A1l, A1h)[1] + 2.0 * _mul(Al, Ah, A2l, A2h)[1] + 2.0 / em**2)
    lb_a = lb_x = np.inf
    scale_a = scale_x = 0.0
    for e, V in ((e0, V0), (e1, V1)):
        f, fp, qa, qb, qc, a_free = _ends(e, V, c, em)
        e2 = (e / em) ** 2
        a = np.clip(a_free, a_min, a_max)
        lb_a = np.minimum(lb_a, (qa * a + qb) * a + qc)
        scale_a = np.maximum(scale_a, qa * a * a + np.abs(qb * a) + fp * fp + np.abs(c * fp) + e2)
        # In X: G = X² + cX + ((X − fp)/f)² + (ε/ε_max)², convex in X.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv_f2 = 1.0 / (f * f)
            X = np.clip((2.0 * fp * inv_f2 - c) / (2.0 * (1.0 + inv_f2)), x_lo, x_hi)
            gx = X * X + c * X + (X - fp) ** 2 * inv_f2 + e2
            scale_x = np.maximum(scale_x, np.nan_to_num(X * X + np.abs(c * X) + (np.abs(X) + np.abs(fp)) ** 2 * inv_f2
                                                        + e2, nan=np.inf))
        lb_x = np.minimum(lb_x, np.nan_to_num(gx, nan=-np.inf))
    # Each bound less the rounding in the few operations above (relative to the size of
    # the terms summed): a margin no refinement can remove. The drop test uses the bounds
    # without it (a dropped cell's proven bound still enters the result).
    raw_a = lb_a - mu_a * w2
    raw_x = np.nan_to_num(lb_x - mu_x * w2, nan=-np.inf)
    raw = np.maximum(raw_a, raw_x)
    proven = np.maximum(raw_a - 1e3 * _ULP * scale_a, raw_x - 1e3 * _ULP * scale_x)
    return np.where(empty, np.inf, raw), np.where(empty, np.inf, proven)


def _reduced_curvature(c, enc, em, lower: bool = False):
    """An upper bound μ_h on h''(ε) over a cell, h(ε) = min over every real a of G(a, ε)
    = (ε/ε_max)² − c²/4 + u²/(4v) with u = 2fp + c, v = 1 + f² (G is a convex quadratic
    in a). So G(a, ε) ≥ h(ε) ≥ min(h(e0), h(e1)) − μ_h w²/8 on the cell for every a: the
    curvature along the valley of G, not across it, which is what makes a cell near the
    minimiser drop at once where a is free there. ``enc`` holds (lo, hi) enclosures of
    f, f', f'', fp, fp', fp'' (:func:`_cell_enclosures`); by interval arithmetic on
    h'' = 2/ε_max² + (u'² + u u'')/(2v) − u u' v'/v² − u² v''/(4v²) + u² v'²/(2v³).
    With ``lower`` also a lower bound on h'' over the cell (for :func:`_tangent_bound`)."""
    f, f1, f2, p, p1, p2 = enc
    u = (2.0 * p[0] + c, 2.0 * p[1] + c)
    u1 = (2.0 * p1[0], 2.0 * p1[1])
    u2 = (2.0 * p2[0], 2.0 * p2[1])
    v = (1.0 + f[0] * f[0], 1.0 + f[1] * f[1])              # f > 0
    ff1 = _mul_pos(*f, *f1)
    v1 = (2.0 * ff1[0], 2.0 * ff1[1])
    sf1, ff2 = _sq(*f1), _mul_pos(*f, *f2)
    v2 = (2.0 * (sf1[0] + ff2[0]), 2.0 * (sf1[1] + ff2[1]))
    su, su1 = _sq(*u), _sq(*u1)
    uu2 = _mul(*u, *u2)
    t1 = _div(su1[0] + uu2[0], su1[1] + uu2[1], 2.0 * v[0], 2.0 * v[1])
    uu1 = _mul(*u, *u1)
    w = _mul(uu1[0], uu1[1], v1[0], v1[1])
    vv = (v[0] * v[0], v[1] * v[1])
    t2 = _div(-w[1], -w[0], *vv)
    q = _mul_pos(su[0], su[1], v2[0], v2[1])
    t3 = _div(-q[1], -q[0], 4.0 * vv[0], 4.0 * vv[1])
    sv1 = _sq(*v1)
    t4 = _div(su[0] * sv1[0], su[1] * sv1[1], 2.0 * vv[0] * v[0], 2.0 * vv[1] * v[1])
    hi = np.maximum(0.0, 2.0 / em**2 + t1[1] + t2[1] + t3[1] + t4[1])
    if not lower:
        return hi
    # The lower end less the rounding of the sum (relative to its terms' sizes).
    terms = (t1, t2, t3, t4)
    size = 2.0 / em**2 + sum(np.maximum(np.abs(t[0]), np.abs(t[1])) for t in terms)
    low = 2.0 / em**2 + sum(t[0] for t in terms) - 1e3 * _ULP * size
    return hi, np.where(np.isfinite(low), low, -np.inf)


def _initial_edges(e_lo, e_hi, em, cells, eps_hint, graded: int, coarse: int, ratio: float):
    """The first partition of each minimum's strain range [e_lo, e_hi] (m,), as sorted
    edges (m, E) (repeated edges make empty cells, which are skipped): ``cells``
    uniform cells; or, where ``eps_hint`` (m,) is finite, a partition graded around it —
    ε* and ε* ± ε_max ``ratio``^−k down to ε_max 2^−``graded``, over ``coarse`` uniform
    cells — so that beside the hint (where the minimiser lies at the answer's
    multipliers) the tangent bound of :func:`_reduced_bound` settles the cells, and far
    from it they are few. Any partition gives a valid bound; this one needs few
    halvings."""
    m = e_lo.size
    span = (e_hi - e_lo)[:, None]
    known = np.zeros(m, dtype=bool) if eps_hint is None else np.isfinite(np.asarray(eps_hint, dtype=float))
    width = cells + 1 if not known.all() else 0
    if known.any():
        h = np.asarray(eps_hint, dtype=float)[known]
        steps = em * ratio ** -np.arange(1, int(np.ceil(graded * np.log(2.0) / np.log(ratio))) + 1)
        near = np.clip(h[:, None] + np.concatenate([[0.0], steps, -steps])[None, :], e_lo[known, None],
                       e_hi[known, None])
        grid = np.concatenate([e_lo[known, None] + span[known] * np.linspace(0.0, 1.0, coarse + 1), near], axis=1)
        grid.sort(axis=1)
        width = max(width, grid.shape[1])
    out = np.broadcast_to(e_hi[:, None], (m, width)).copy()
    if not known.all():
        out[~known, :cells + 1] = e_lo[~known, None] + span[~known] * np.linspace(0.0, 1.0, cells + 1)
    if known.any():
        out[known, :grid.shape[1]] = grid
    return out


def _segments(owner):
    """Starts of the runs of equal owners (cells of one minimum are contiguous)."""
    return np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])


@dataclass(frozen=True)
class Box:
    """Where a bound looks: force ratios lo ≤ x ≤ hi and strains eps_lo ≤ ε ≤ eps_hi,
    each broadcasting against the prices (None: the whole range, 0 ≤ x ≤ cap and
    |ε| ≤ ε_max). A node of the branch and bound over forces is one; a node that
    separates a muscle's active branch from its passive one also restricts the strain."""

    lo: np.ndarray | None = None
    hi: np.ndarray | None = None
    eps_lo: np.ndarray | None = None
    eps_hi: np.ndarray | None = None


@dataclass(frozen=True)
class StrainSearch:
    """How :func:`inner_minimum` searches over ε: at most ``max_rounds`` rounds of
    halving and ``max_cells`` live cells per minimum; a first partition of ``cells``
    uniform cells, or where a hint is given one graded around it (``graded``, ``coarse``,
    ``ratio`` of :func:`_initial_edges`); ``chunk`` minima at a time."""

    max_rounds: int = 48
    cells: int = 64
    max_cells: int = 48
    chunk: int = 1024
    graded: int = 3
    coarse: int = 1
    ratio: float = 1.7


@dataclass(frozen=True)
class _Minima:
    """m minima of :func:`inner_minimum` as flat arrays: prices, muscles, force windows,
    tolerances, strain hints (or None) and strain ranges."""

    c: np.ndarray
    muscle: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    tol: np.ndarray
    hint: np.ndarray | None
    e_lo: np.ndarray
    e_hi: np.ndarray

    def take(self, k) -> "_Minima":
        return _Minima(self.c[k], self.muscle[k], self.lo[k], self.hi[k], self.tol[k],
                       None if self.hint is None else self.hint[k], self.e_lo[k], self.e_hi[k])


@_QUIET
def inner_minimum(c, muscle, params: Parameters, box: Box | None = None, tol=1e-12, eps_hint=None,
                  search: StrainSearch = StrainSearch()):
    """Proven bounds on q(c) = min over the Hill curve of r² + cr + a² + (ε/ε_max)² with
    lo ≤ r ≤ hi (r = a f + fp the force ratio; the ``box``'s, default the whole range
    [0, cap]), for arrays ``c`` and ``muscle`` (muscle indices) of one shape.

    Where c ≥ 0 and lo = 0 the minimum is 0 exactly (r ≥ 0 makes every term ≥ 0, and
    a = ε = 0 attains it). Elsewhere, branch and bound over ε: cells are bounded by
    :func:`_cell_bound`, those that cannot hold a value below the best found minus
    ``tol`` are dropped, the others halved, for at most ``search.max_rounds`` rounds (and
    at most ``search.max_cells`` live cells per minimum; a bound within its rounding
    margin of the best value is not refined). The first partition is uniform
    (``search.cells`` cells), or graded around ``eps_hint`` (same shape as ``c``, NaN for
    none) where it is given: the strain of the answer, where the minimiser lies at the
    answer's multipliers; a wrong hint costs rounds, never validity. The box's
    ``eps_lo``, ``eps_hi``, each of c's shape, restrict the strain (default
    |ε| ≤ ε_max): a node of the branch and bound that separates a muscle's active branch
    from its passive one. Minima are processed ``search.chunk`` at a time.
    Returns (lower, upper, r_at_upper): lower ≤ q(c) ≤ upper, and upper − lower ≤ tol
    unless the rounds ran out."""
    box = Box() if box is None else box
    c = np.asarray(c, dtype=float)
    shape = c.shape
    c = c.ravel()
    muscle = np.broadcast_to(np.asarray(muscle), shape).ravel()
    m = c.size
    cap = max_force_ratio(params)
    lo = np.zeros(m) if box.lo is None else np.broadcast_to(np.asarray(box.lo, dtype=float), shape).ravel()
    hi = cap[muscle] if box.hi is None else np.broadcast_to(np.asarray(box.hi, dtype=float), shape).ravel()
    tol = np.broadcast_to(np.asarray(tol, dtype=float), shape).ravel()
    hint = None if eps_hint is None else np.broadcast_to(np.asarray(eps_hint, dtype=float), shape).ravel()
    em = params.strain_max
    e_lo, e_hi = (np.full(m, v) for v in (-em, em)) if box.eps_lo is None else (
        np.clip(np.broadcast_to(np.asarray(v, dtype=float), shape).ravel(), -em, em) for v in (box.eps_lo, box.eps_hi))
    # Beyond the strain where fp reaches RATIO_LIMIT ≥ hi no point is feasible (X ≥ fp):
    # a stiff passive law's force there would only overflow.
    e_hi = np.minimum(e_hi, _strain_of_ratio_limit(params))
    lower = np.zeros(m)
    upper = np.zeros(m)
    x_up = np.zeros(m)
    # c ≥ 0 with lo = 0: G ≥ 0 on the feasible set, and G(a = 0, ε = 0) = 0 with r = 0.
    trivial = (c >= 0.0) & (lo == 0.0) & (hi >= 0.0) & (e_lo <= 0.0) & (e_hi >= 0.0)
    # An empty strain range holds no point.
    empty = e_lo > e_hi
    lower[empty] = upper[empty] = np.inf
    x_up[empty] = np.nan
    rest = np.flatnonzero(~trivial & ~empty)
    if hint is not None:
        # Hinted minima first, so that a chunk's partitions have one width.
        rest = rest[np.argsort(~np.isfinite(hint[rest]), kind="stable")]
    minima = _Minima(c, muscle, lo, hi, tol, hint, e_lo, e_hi)
    for s in range(0, rest.size, search.chunk):
        k = rest[s:s + search.chunk]
        lower[k], upper[k], x_up[k] = _branch_in_strain(minima.take(k), params, search)
    return lower.reshape(shape), upper.reshape(shape), x_up.reshape(shape)


def _strain_of_ratio_limit(params: Parameters) -> float:
    """A strain beyond which fp(ε) > RATIO_LIMIT (above any capacity, so no feasible
    point lies there): fp⁻¹(RATIO_LIMIT) with a margin for its rounding; far beyond
    ε_max unless the passive law is extremely stiff."""
    b1, b2 = params.passive_b1, params.passive_b2
    with np.errstate(over="ignore", divide="ignore"):
        return float(np.log1p(RATIO_LIMIT / b1) / b2 * (1.0 + 1e-9))


def _branch_in_strain(minima: _Minima, params: Parameters, search: StrainSearch):
    """The branch and bound over ε of :func:`inner_minimum` for m minima (flat arrays)."""
    c, muscle, lo, hi, tol = minima.c, minima.muscle, minima.lo, minima.hi, minima.tol
    m = c.size
    em, b1, b2 = params.strain_max, params.passive_b1, params.passive_b2
    ia = params.ia[muscle]
    edges = _initial_edges(minima.e_lo, minima.e_hi, em, search.cells, minima.hint, search.graded, search.coarse,
                           search.ratio)
    V = _with_end_data(edges, _end_values(edges, ia[:, None], b1, b2), c[:, None], lo[:, None], hi[:, None], em)
    rows = V.shape[0]
    real = edges[:, 1:] > edges[:, :-1]
    owner = np.broadcast_to(np.arange(m)[:, None], real.shape)[real]
    e0, e1 = edges[:, :-1][real], edges[:, 1:][real]
    V0, V1 = V[:, :, :-1][:, real], V[:, :, 1:][:, real]
    upper = np.full(m, np.inf)
    x_up = np.full(m, np.nan)
    settled = np.full(m, np.inf)   # least bound of the cells dropped so far
    lower = np.full(m, -np.inf)
    for rnd in range(search.max_rounds + 1):
        co, lo_o, hi_o = c[owner], lo[owner], hi[owner]
        cells = _Cells(e0, e1, V0, V1, _cell_enclosures(V0, V1), co, lo_o, hi_o)
        lb_raw, lb, ub, xb = _reduced_bound(cells, em)
        starts = _segments(owner)
        seg = np.cumsum(np.r_[True, owner[1:] != owner[:-1]]) - 1
        so = owner[starts]
        ub_seg = np.minimum.reduceat(ub, starts)
        better = ub_seg < upper[so]
        upper[so] = np.where(better, ub_seg, upper[so])
        at = (ub == ub_seg[seg]) & better[seg]
        x_up[owner[at]] = xb[at]
        # The cells the first bound leaves get the other two.
        more = np.flatnonzero(lb_raw < upper[owner] - tol[owner])
        if more.size:
            raw2, proven2 = _cell_bound(cells[more], em)
            lb_raw[more] = np.maximum(lb_raw[more], raw2)
            lb[more] = np.maximum(lb[more], proven2)
        drop = lb_raw >= upper[owner] - tol[owner]
        settled[so] = np.minimum(settled[so], np.minimum.reduceat(np.where(drop, lb, np.inf), starts))
        live = ~drop
        lower = settled.copy()
        lower[so] = np.minimum(lower[so], np.minimum.reduceat(np.where(live, lb, np.inf), starts))
        if not live.any() or rnd == search.max_rounds:
            break
        # Owners with too many live cells stop refining (their bound stands as is).
        count = np.add.reduceat(live.astype(np.int64), starts)
        crowded = (count > search.max_cells)[seg]
        if np.any(live & crowded):
            settled[so] = np.minimum(settled[so], np.minimum.reduceat(np.where(live & crowded, lb, np.inf), starts))
            live &= ~crowded
            if not live.any():
                break
        a0, a1 = e0[live], e1[live]
        mid = 0.5 * (a0 + a1)
        ol = owner[live]
        Vm = _with_end_data(mid, _end_values(mid, ia[ol], b1, b2), c[ol], lo[ol], hi[ol], em)
        owner = np.repeat(ol, 2)
        e0 = np.stack([a0, mid], axis=1).ravel()
        e1 = np.stack([mid, a1], axis=1).ravel()
        V0 = np.stack([V0[:, live], Vm], axis=2).reshape(rows, -1)
        V1 = np.stack([Vm, V1[:, live]], axis=2).reshape(rows, -1)
    lower = np.minimum(lower, upper)
    return lower, upper, x_up


def _costs(AF, Aw, params: Parameters, lam):
    """c_i(λ) of the module doc, (n, 6): the price of muscle i's force ratio."""
    fmax = params.fmax
    c = fmax * np.einsum("pjm,pj->pm", AF, lam)
    awl = np.einsum("pjb,pj->pb", Aw, lam)
    c[:, BETA_COLUMNS] += fmax[BETA_COLUMNS] * params.beta_max * np.minimum(0.0, awl)
    return c


#: The strain search of :func:`exact_dual_bound`'s inner minima.
DUAL_SEARCH = StrainSearch(max_rounds=40)


@_QUIET
# long: the posture's data, the multipliers, and what narrows the search (box, hint, tolerance, a cost)
def exact_dual_bound(AF, Aw, mext, params: Parameters, lam, box: Box | None = None, eps_hint=None,
                     rtol: float = 1e-10, cost_bound=None):
    """The dual function LB(λ) of the module doc with φ itself (not an under-estimator):
    each muscle's minimum bounded from below by :func:`inner_minimum`. An optional
    ``box`` (:class:`Box`, arrays (n, 6)) restricts the force ratios (a node of the
    branch and bound over forces) and the strains (a node that separates the branches).
    Returns (lower bound (n,), the dual value's upper end (n,), the inner minimisers (n, 6));
    the lower bound is at most the global optimum of the posture (restricted to the
    node) for any finite λ, and at the optimum's multipliers equals it to ``rtol``
    wherever the muscles' costs are convex near their forces. ``eps_hint`` (n, 6),
    optional: the strains of the point whose multipliers λ are, where the inner minima
    lie (it only speeds the search; any hint gives a valid bound). ``cost_bound`` (n,),
    optional: the cost of a point the checks accept (:func:`acceptance_slack`)."""
    lam = np.asarray(lam, dtype=float)
    good = np.all(np.isfinite(lam), axis=1)
    lam = np.where(good[:, None], lam, 0.0)
    c = _costs(AF, Aw, params, lam)
    n = c.shape[0]
    base = np.einsum("pj,pj->p", lam, np.asarray(mext, dtype=float))
    # The tolerance per muscle: a share of the posture's cost scale (the quadratic floor
    # bound, cheap and close) so that the whole bound is tight to rtol.
    rough = np.abs(dual_lower_bound(AF, Aw, mext, params, lam, cost_bound=cost_bound))
    tol = np.maximum(rtol * rough / 6.0, 1e-300)[:, None] * np.ones((1, 6))
    q_lo, q_hi, x = inner_minimum(c, np.arange(6)[None, :] * np.ones((n, 1), dtype=int), params, box,
                                  tol=tol, eps_hint=eps_hint, search=DUAL_SEARCH)
    lower = base + q_lo.sum(axis=1) - acceptance_slack(AF, Aw, mext, params, lam, c, box, cost_bound)
    upper = base + q_hi.sum(axis=1)
    return np.where(good, lower, -np.inf), np.where(good, upper, np.inf), x
