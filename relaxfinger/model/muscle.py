"""The Hill muscle model and its exact inversions (docs/model.md §5 and §8, paper Eqs. 4-6).

    F = Fmax [ a f(ε) + fp(ε) ],  a ∈ [0, 1],  |ε| ≤ ε_max,  F ≥ 0

Forces in N; ``r = F / Fmax`` is the dimensionless force ratio; activation ``a`` and
strain ``ε`` are dimensionless. Every function broadcasts: per-muscle parameters of shape
(6,) against arrays of shape (..., 6), or scalars.

The cost of one muscle is ``r² + a² + (ε/ε_max)²``; for a given ratio r the best (a, ε) on
the Hill curve gives the reduced cost φ(r) (:func:`reduced_cost`), which the optimisation
works with, and :func:`invert_force` returns that (a, ε) to machine precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import DEFAULT, Parameters

#: Maurel's constants (paper Eq. 5 as reconstructed in docs/model.md §5).
MAUREL_P = 0.96343
MAUREL_W = 0.35327
MAUREL_K = 2.727277  # the ia = 1 limit: 0.96343 / 0.35327 = 2.7272


def _z_derivatives(eps, ia, order: int = 2):
    """z(ε) and its first ``order`` derivatives (a tuple), with f = exp(−z²); ia = 1
    uses the logarithmic limit. Only the branches present are computed (this is the
    innermost loop of the inversions)."""
    eps = np.asarray(eps, dtype=float)
    ia = np.asarray(ia, dtype=float)
    unit = ia >= 1.0 - 1e-12
    any_unit, all_unit = bool(np.any(unit)), bool(np.all(unit))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        lg = np.log1p(eps)
        out_unit = out_gen = None
        if any_unit:
            inv1 = 1.0 / (1.0 + eps)
            out_unit = [MAUREL_K * lg]
            if order >= 1:
                out_unit.append(MAUREL_K * inv1)
            if order >= 2:
                out_unit.append(-MAUREL_K * inv1 * inv1)
        if not all_unit:
            ia_safe = np.where(unit, 0.5, ia)
            p = MAUREL_P * (1.0 - 1.0 / ia_safe)
            w = MAUREL_W * (1.0 - ia_safe)
            pl = p * lg
            # expm1 keeps (1 + ε)^p − 1 accurate as ia → 1, where p → 0.
            out_gen = [np.expm1(pl) / w]
            if order >= 1:
                q = p * np.exp(pl) / (w * (1.0 + eps))  # p (1+ε)^(p−1) / w
                out_gen.append(q)
            if order >= 2:
                out_gen.append(q * (p - 1.0) / (1.0 + eps))
    if out_gen is None:
        assert out_unit is not None  # all_unit implies any_unit
        shape = np.broadcast_shapes(eps.shape, ia.shape)
        return tuple(np.broadcast_to(v, shape) for v in out_unit)
    if out_unit is None:
        return tuple(out_gen)
    return tuple(np.where(unit, u, g) for u, g in zip(out_unit, out_gen, strict=True))


def active_force_length(eps, ia, derivatives: int = 0):
    """Maurel active force-length factor f(ε) ∈ (0, 1], f(0) = 1 (dimensionless).

    ``ia`` is the index of architecture in (0, 1]. With ``derivatives = 1`` or ``2``
    returns the tuple (f, f') or (f, f', f'') with respect to ε."""
    zs = _z_derivatives(eps, ia, derivatives)
    z = zs[0]
    f = np.exp(-z * z)
    if derivatives == 0:
        return f
    z1 = zs[1]
    with np.errstate(invalid="ignore"):
        # Where f underflows to 0 (ε → −1 for ia < 1) its derivatives vanish too.
        f1 = np.where(f > 0, -2.0 * z * z1 * f, 0.0)
        if derivatives == 1:
            return f, f1
        z2 = zs[2]
        f2 = np.where(f > 0, f * (4.0 * z * z * z1 * z1 - 2.0 * z1 * z1 - 2.0 * z * z2), 0.0)
    return f, f1, f2


def passive_force_length(eps, b1: float = DEFAULT.passive_b1, b2: float = DEFAULT.passive_b2, derivatives: int = 0):
    """Passive force factor fp(ε) = b1 (exp(b2 ε) − 1), in units of Fmax (negative for
    ε < 0; the constraint F ≥ 0 keeps forces physical). ``derivatives`` as for
    :func:`active_force_length`. Where it overflows (a stiff law at a large strain) it
    is +inf, and so are its derivatives: a force no muscle can reach, so every search
    over ε leaves such strains out; never NaN."""
    with np.errstate(over="ignore", invalid="ignore"):
        be = b2 * np.asarray(eps, dtype=float)
        fp = b1 * np.expm1(be)
        if derivatives == 0:
            return fp
        e = np.exp(be)
        d1 = _times_exp((b1, b2), be, e)
        if derivatives == 1:
            return fp, d1
        return fp, d1, _times_exp((b1, b2, b2), be, e)


def _times_exp(factors, be, e):
    """The product of the positive constants ``factors`` times exp(be), given e =
    exp(be), where the constants' product may itself overflow (then by logarithms, so
    that a tiny exp(be) still gives a finite product, and 0 stays 0)."""
    with np.errstate(over="ignore", invalid="ignore"):
        k = factors[0]
        for f in factors[1:]:
            k = k * f
        if np.all(np.isfinite(k)):
            return k * e
        return np.exp(be + sum(np.log(f) for f in factors))


def force_ratio(a, eps, params: Parameters = DEFAULT):
    """The force ratio r = a f(ε) + fp(ε) = F / Fmax (dimensionless), per muscle along the last axis."""
    return (np.asarray(a) * active_force_length(eps, params.ia)
            + passive_force_length(eps, params.passive_b1, params.passive_b2))


def hill_force(a, eps, params: Parameters = DEFAULT):
    """Muscle force F = Fmax [a f(ε) + fp(ε)] in N (paper Eq. 4), last axis = muscles."""
    return params.fmax * force_ratio(a, eps, params)


def hill_force_derivatives(a, eps, params: Parameters = DEFAULT):
    """(∂F/∂a, ∂F/∂ε) in N of :func:`hill_force`."""
    f, f1 = active_force_length(eps, params.ia, derivatives=1)
    _, fp1 = passive_force_length(eps, params.passive_b1, params.passive_b2, derivatives=1)
    return params.fmax * f, params.fmax * (np.asarray(a) * f1 + fp1)


def muscle_cost(force, a, eps, params: Parameters = DEFAULT):
    """The paper's cost Σ_i (F_i/Fmax_i)² + a_i² + (ε_i/ε_max)² over the last axis."""
    r = np.asarray(force) / params.fmax
    return np.sum(r * r + np.asarray(a) ** 2 + (np.asarray(eps) / params.strain_max) ** 2, axis=-1)


# --------------------------------------------------------------------------------------
# Exact inversions
# --------------------------------------------------------------------------------------

_ULP = np.finfo(float).eps


def _bisect(fun, lo, hi, iterations: int = 200, keep_lo: bool = False):
    """Vectorised bisection for a sign change of ``fun`` on [lo, hi] (arrays), to the
    last bit: stops when the midpoint equals an end point. Returns the midpoint, or
    with ``keep_lo`` the end point on ``lo``'s side of the sign change."""
    lo = np.array(lo, dtype=float)
    hi = np.array(hi, dtype=float)
    flo = fun(lo)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        done = (mid == lo) | (mid == hi)
        if np.all(done):
            break
        fm = fun(mid)
        left = np.signbit(fm) == np.signbit(flo)
        lo = np.where(left & ~done, mid, lo)
        flo = np.where(left & ~done, fm, flo)
        hi = np.where(~left & ~done, mid, hi)
    return lo if keep_lo else 0.5 * (lo + hi)


def _newton_bracketed(fun, lo, hi, iterations: int = 100, start=None, ftol=None):
    """Vectorised safeguarded Newton for a root of ``fun`` (returning value and slope) in
    [lo, hi] where ``fun(lo)`` and ``fun(hi)`` differ in sign: a Newton step when it
    stays inside the bracket, bisection otherwise; ends on a zero step or bracket width
    of a few ulps. Starts at the midpoint, or at ``start`` where that lies strictly
    inside the bracket; with ``ftol``, also ends where |fun| ≤ ftol (a root known only to
    rounding, whose steps would otherwise wander by rounding over a small slope).
    Elements without a valid bracket are left at the midpoint at once (their callers
    discard them)."""
    lo = np.array(lo, dtype=float)
    hi = np.array(hi, dtype=float)
    flo = fun(lo)[0]
    fhi = fun(hi)[0]
    done = ~(np.isfinite(flo) & np.isfinite(fhi) & (np.signbit(flo) != np.signbit(fhi)))
    x = 0.5 * (lo + hi)
    if start is not None:
        start = np.asarray(start, dtype=float)
        inside = (start > np.minimum(lo, hi)) & (start < np.maximum(lo, hi))
        x = np.where(inside & ~done, start, x)
    for _ in range(iterations):
        if np.all(done):
            break
        fx, dx = fun(x)
        same = np.signbit(fx) == np.signbit(flo)
        lo, flo = np.where(same, x, lo), np.where(same, fx, flo)
        hi = np.where(same, hi, x)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            xn = x - fx / dx
        converged = (fx == 0) | (np.abs(xn - x) <= 4e-16 * np.maximum(1.0, np.abs(x)))
        if ftol is not None:
            converged |= np.abs(fx) <= ftol
        bad = ~np.isfinite(xn) | (xn <= np.minimum(lo, hi)) | (xn >= np.maximum(lo, hi))
        xn = np.where(converged, x, np.where(bad, 0.5 * (lo + hi), xn))
        x = np.where(done, x, xn)
        done |= converged | (np.abs(hi - lo) <= 4e-16 * np.maximum(1.0, np.abs(x)))
    return x


def _critical_points(dfun, g, kmax: int = 3, d2fun=None):
    """Up to ``kmax`` zeros of ``dfun`` (a derivative, broadcasting with a trailing grid
    axis) between the points of the 1-D grid ``g``, refined by bisection (or by
    safeguarded Newton when ``d2fun``, its derivative, is given); NaN where there are
    fewer. Shape (..., kmax). Adding them to a grid makes sure that two roots of the
    function falling in one grid cell are still bracketed."""
    d = dfun(g)
    change = np.signbit(d[..., :-1]) != np.signbit(d[..., 1:])
    idx = np.argsort(~change, axis=-1, kind="stable")[..., :kmax]
    have = np.take_along_axis(change, idx, -1)
    lo, hi = np.where(have, g[idx], g[0]), np.where(have, g[idx + 1], g[1])
    if d2fun is None:
        root = _bisect(dfun, lo, hi)
    else:
        root = _newton_bracketed(lambda e: (dfun(e), d2fun(e)), lo, hi)
    return np.where(have, root, np.nan)


def _sorted_grid(g, extra):
    """The 1-D grid ``g`` with the points ``extra`` (..., k) added (NaN ignored), sorted
    along the last axis: shape (..., len(g) + k)."""
    extra = np.where(np.isfinite(extra), extra, g[0])
    full = np.concatenate([np.broadcast_to(g, extra.shape[:-1] + g.shape), extra], axis=-1)
    return np.sort(full, axis=-1)


def strain_for_activation(force, a, params: Parameters = DEFAULT, grid: int = 801):
    """Given force F (N) and activation a, the strain ε with a f(ε) + fp(ε) = F/Fmax of
    least cost, i.e. least |ε| (the Hill curve is not monotone in ε, so several roots
    may exist). Returns NaN where no |ε| ≤ ε_max satisfies the relation."""
    r = np.asarray(force, dtype=float) / params.fmax
    a = np.broadcast_to(np.asarray(a, dtype=float), r.shape)
    ia = np.broadcast_to(params.ia, r.shape)
    b1, b2, em = params.passive_b1, params.passive_b2, params.strain_max
    g = np.linspace(-em, em, grid)

    def value(e, aa, ii, rr):
        return aa * active_force_length(e, ii) + passive_force_length(e, b1, b2) - rr

    def slope(e, aa=a[..., None], ii=ia[..., None]):
        return aa * active_force_length(e, ii, derivatives=1)[1] + passive_force_length(e, b1, b2, derivatives=1)[1]

    G = _sorted_grid(g, _critical_points(slope, g))
    vals = value(G, a[..., None], ia[..., None], r[..., None])
    change = np.signbit(vals[..., :-1]) != np.signbit(vals[..., 1:])
    # A grid point that satisfies the relation to rounding is a root (ε = ±ε_max, say).
    exact = np.abs(vals) <= 4e-16 * np.maximum(1.0, np.abs(r[..., None]))
    # Brackets of every sign change; keep the root of least |ε|.
    near = np.minimum(np.abs(G[..., :-1]), np.abs(G[..., 1:]))
    score = np.where(change, near, np.inf)
    k = np.argmin(score, axis=-1)[..., None]
    found = np.isfinite(np.take_along_axis(score, k, -1)[..., 0])
    lo = np.take_along_axis(G, k, -1)[..., 0]
    hi = np.take_along_axis(G, k + 1, -1)[..., 0]
    root = _bisect(lambda e: value(e, a, ia, r), np.where(found, lo, 0.0), np.where(found, hi, 1.0))
    root = np.where(found, root, np.nan)
    exact_abs = np.where(exact, np.abs(G), np.inf)
    ke = np.argmin(exact_abs, axis=-1)[..., None]
    e_exact = np.take_along_axis(G, ke, -1)[..., 0]
    has_exact = np.isfinite(np.take_along_axis(exact_abs, ke, -1)[..., 0])
    use_exact = has_exact & (~found | (np.abs(e_exact) <= np.abs(np.where(found, root, np.inf))))
    return np.where(use_exact, e_exact, root)


@dataclass(frozen=True)
class HillInversion:
    """The (a, ε) of least cost that produce force ratio r, and the reduced cost.

    ``phi`` = r² + a² + (ε/ε_max)² (φ of docs/model.md §8); ``dphi`` = dφ/dr, ``d2phi`` =
    d²φ/dr² (on the branch the optimum lies on; NaN where r is beyond the muscle's
    capacity); ``branch`` says which constraint is active: 0 interior, 1 a = 0 (purely
    passive force), 2 a = 1 (full activation), 3 ε at a bound."""

    r: np.ndarray
    activation: np.ndarray
    strain: np.ndarray
    phi: np.ndarray
    dphi: np.ndarray
    d2phi: np.ndarray
    branch: np.ndarray
    feasible: np.ndarray


#: How far below a muscle's capacity (relative) the active-set polish holds a force at
#: its upper bound: a hair, since φ' is infinite at the capacity itself; its KKT check
#: (:func:`~relaxfinger.formulation.polish.kkt_violation`) admits the same hair above it.
POLISH_CAPACITY_MARGIN = 1e-12
#: How far below capacity (relative) the alternation's force steps stop: further in than
#: :data:`POLISH_CAPACITY_MARGIN`, so that every iterate of the alternation lies within the
#: polish's bounds, and the polish, whose inversion is exact, takes a force there to
#: its bound (the local inversion of the steps runs past a = 1 this close to capacity:
#: :func:`local_inversion`).
STEP_CAPACITY_MARGIN = 1e-9


def max_force_ratio(params: Parameters = DEFAULT, grid: int = 4001) -> np.ndarray:
    """Largest force ratio each muscle can make, max over |ε| ≤ ε_max of f(ε) + fp(ε)
    (about 1.25 for ia = 1, reached by passive stretch at ε = ε_max). Shape (6,).

    The maximum lies at an end of the strain range or at a peak of f + fp; the peaks
    are located on a ``grid``-point grid and refined to the last bit. Computed once per
    parameter set (:meth:`~relaxfinger.model.params.Parameters.derived`; read-only)."""
    return params.derived(_capacity, grid)


#: The largest force ratio F/Fmax the model represents: a muscle's capacity is at most
#: this. It binds only for a passive law so stiff that its force exceeds it within the
#: strain range (its squares, the cost, would overflow); the Hill curve, continuous,
#: still reaches it, and a force ratio beyond it would cost more than 1e200.
RATIO_LIMIT = 1e100


def _capacity(params: Parameters, grid: int) -> np.ndarray:
    em = params.strain_max
    pts = np.concatenate([np.broadcast_to([-em, em], (6, 2)), _peaks_and_troughs(params, grid)], axis=1)
    pts = np.where(np.isfinite(pts), pts, em)
    vals = (active_force_length(pts, params.ia[:, None])
            + passive_force_length(pts, params.passive_b1, params.passive_b2))
    return np.minimum(vals.max(axis=1), RATIO_LIMIT)


def _h_parts(eps, r, ia, b1, b2, em):
    """a(ε) = (r − fp)/f and h = a² + (ε/ε_max)² with their ε- and r-derivatives."""
    f, f1, f2 = active_force_length(eps, ia, derivatives=2)
    fp, fp1, fp2 = passive_force_length(eps, b1, b2, derivatives=2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        a = (r - fp) / f
        N = fp1 + a * f1
        a_e = -N / f
        N1 = fp2 + a_e * f1 + a * f2
        a_ee = -N1 / f - a_e * f1 / f
        h_e = 2.0 * a * a_e + 2.0 * eps / em**2
        h_ee = 2.0 * a_e**2 + 2.0 * a * a_ee + 2.0 / em**2
        h_er = 2.0 * a_e / f + 2.0 * a * (-f1 / f**2)
        h_rr = 2.0 / f**2
    return a, f, f1, fp, fp1, h_e, h_ee, h_er, h_rr


def _peaks_and_troughs(params: Parameters, grid: int) -> np.ndarray:
    """Up to three zeros of d(f + fp)/dε per muscle, shape (6, 3) (NaN where fewer):
    the peaks and troughs of the full-activation force, which do not depend on r.
    Computed once per parameter set (read-only)."""
    return params.derived(_full_activation_critical_points, grid)


def _full_activation_critical_points(params: Parameters, grid: int) -> np.ndarray:
    b1, b2, em = params.passive_b1, params.passive_b2, params.strain_max
    ia = params.ia[:, None]

    def slope(e):
        return active_force_length(e, ia, derivatives=1)[1] + passive_force_length(e, b1, b2, derivatives=1)[1]

    def curvature(e):
        return active_force_length(e, ia, derivatives=2)[2] + passive_force_length(e, b1, b2, derivatives=2)[2]

    return _critical_points(slope, np.linspace(-em, em, grid), d2fun=curvature)


def invert_force(r, params: Parameters = DEFAULT, grid: int = 101) -> HillInversion:
    """Exact Hill inversion: for force ratios ``r`` (shape (..., 6) or broadcastable to the
    muscles) the (a, ε) of least a² + (ε/ε_max)² with a f(ε) + fp(ε) = r, 0 ≤ a ≤ 1,
    |ε| ≤ ε_max, found globally (a grid over ε locates every branch, then each candidate
    is refined to the last bit by safeguarded Newton).

    Candidates: the interior minimum of h(ε) = a(ε)² + (ε/ε_max)² with
    a(ε) = (r − fp(ε))/f(ε); the purely passive point a = 0 (fp(ε) = r); the full-activation
    points a = 1 (f + fp = r) of least |ε| on either side of 0. The reported point satisfies
    the Hill relation to rounding: a is computed from ε.

    Every element is inverted on its own (no step depends on the others), so each
    distinct (muscle, r) is inverted once, in blocks of :data:`INVERT_BLOCK` (silent
    muscles, r = 0, are common; the grid's memory stays bounded)."""
    r = np.asarray(r, dtype=float)
    r = np.array(np.broadcast_to(r, np.broadcast_shapes(r.shape, params.ia.shape)))
    cols = r.reshape(-1, params.ia.shape[-1]).T
    distinct = [np.unique(col, return_inverse=True) for col in cols]
    values = np.concatenate([v for v, _ in distinct])
    muscles = np.concatenate([np.full(v.size, m) for m, (v, _) in enumerate(distinct)])
    offsets = np.cumsum([0] + [v.size for v, _ in distinct])
    where = np.stack([offsets[m] + inv.ravel() for m, (_, inv) in enumerate(distinct)], axis=1).ravel()
    parts = [_invert_distinct(values[k:k + INVERT_BLOCK], muscles[k:k + INVERT_BLOCK], params, grid)
             for k in range(0, values.size, INVERT_BLOCK)]
    if not parts:  # no force ratios at all
        empty = np.full(r.shape, np.nan)
        return HillInversion(r=r, activation=empty, strain=empty, phi=empty, dphi=empty, d2phi=empty,
                             branch=np.full(r.shape, -1), feasible=np.zeros(r.shape, dtype=bool))
    act, eps, phi, dphi, d2phi, branch, feasible = (np.concatenate(v)[where].reshape(r.shape)
                                                    for v in zip(*parts, strict=True))
    return HillInversion(r=r, activation=act, strain=eps, phi=phi, dphi=dphi, d2phi=d2phi, branch=branch,
                         feasible=feasible)


#: Distinct force ratios inverted at once by :func:`invert_force`.
INVERT_BLOCK = 16384


class _StrainGrid:
    """The grid over ε on which :func:`_invert_distinct` locates every branch for force
    ratios ``r`` of muscles ``muscle`` (1-D arrays): the fixed grid with, per element,
    the peaks and troughs of f + fp and the purely passive point added (``g``), f and fp
    there, and h = a² + (ε/ε_max)² at its feasible points (+inf elsewhere)."""

    def __init__(self, r, muscle, params: Parameters, grid: int):
        self.r = r
        self.ia = ia = params.ia[muscle]
        self.b1, self.b2, self.em = b1, b2, em = params.passive_b1, params.passive_b2, params.strain_max
        rr, ii = r[..., None], ia[..., None]
        # The grid, with the peaks and troughs of f + fp added: near a muscle's capacity
        # the feasible set is a narrow interval around a peak, narrower than any grid cell.
        # The purely passive point a = 0 joins the grid too: beside it a steep passive
        # curve can leave a feasible strip narrower than a cell.
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            e0 = np.log1p(r / b1) / b2
        self.e0 = e0 = np.where(np.abs(e0) <= em, e0, np.nan)
        # (a hair below ε0, so that rounding cannot make the point itself infeasible)
        self.e0_in = e0_in = e0 - 1e-12 * np.abs(e0)
        crit = _peaks_and_troughs(params, grid)[muscle]
        # f and fp on the fixed grid are the same for every r of a muscle: evaluated once per
        # muscle, only the added points per element, merged into the grid's order.
        lin = np.linspace(-em, em, grid)
        extra = np.concatenate([crit, e0_in[..., None]], axis=-1)
        extra = np.sort(np.where(np.isfinite(extra), extra, lin[0]), axis=-1)
        at_x = np.zeros(r.shape + (grid + extra.shape[-1],), dtype=bool)
        pos = np.searchsorted(lin, extra, side="right") + np.arange(extra.shape[-1])
        np.put_along_axis(at_x, pos, True, axis=-1)

        def merged(on_lin, on_extra):
            out = np.empty(at_x.shape)
            out[at_x] = on_extra.ravel()
            out[~at_x] = np.broadcast_to(on_lin, r.shape + lin.shape).ravel()
            return out

        self.g = g = merged(lin, extra)
        self.f_g = f_g = merged(active_force_length(lin, params.ia[:, None])[muscle], active_force_length(extra, ii))
        self.fp_g = fp_g = merged(passive_force_length(lin, b1, b2), passive_force_length(extra, b1, b2))
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            a_g = (rr - fp_g) / f_g
            feas_g = (a_g >= 0.0) & (a_g <= 1.0)
            self.h_g = np.where(feas_g, a_g**2 + (g / em) ** 2, np.inf)
        self.last = g.shape[-1] - 1

    def full(self, e, ia=None, r=None):
        """g(ε) = f(ε) + fp(ε) − r and its slope (the a = 1 relation)."""
        ia = self.ia if ia is None else ia
        r = self.r if r is None else r
        f, f1 = active_force_length(e, ia, derivatives=1)
        fp, fp1 = passive_force_length(e, self.b1, self.b2, derivatives=1)
        return f + fp - r, f1 + fp1

    def at(self, k):
        return np.take_along_axis(self.g, np.clip(k, 0, self.last)[..., None], -1)[..., 0]

    def h_e(self, e):
        parts = _h_parts(e, self.r, self.ia, self.b1, self.b2, self.em)
        return parts[5], parts[6]

    def slack(self, e):
        # ≥ 0 exactly where 0 ≤ a(ε) ≤ 1.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            a = (self.r - passive_force_length(e, self.b1, self.b2)) / active_force_length(e, self.ia)
        return np.where(np.isfinite(a), np.minimum(a, 1.0 - a), -1.0)


def _invert_distinct(r, muscle, params: Parameters, grid: int):
    """:func:`invert_force` of the force ratios ``r`` of muscles ``muscle`` (1-D arrays):
    the fields of :class:`HillInversion` after r, in its order."""
    G = _StrainGrid(np.array(r, dtype=float), muscle, params, grid)
    cands_e, cands_a, cands_b = _interior_candidates(G)
    # (ii) a = 0: fp(ε) = r, ε = ln(1 + r/b1)/b2 (fp is increasing).
    ok0 = np.isfinite(G.e0)
    cands_e.append(np.where(ok0, G.e0, np.nan))
    cands_a.append(np.where(ok0, 0.0, np.nan))
    cands_b.append(np.full(G.r.shape, 1))
    _full_activation_candidates(G, cands_e, cands_a, cands_b)
    return _least_cost_candidate(G, np.stack(cands_e, axis=-1), np.stack(cands_a, axis=-1),
                                 np.stack(cands_b, axis=-1))


def _interior_candidates(G: _StrainGrid):
    """(i) The interior minimum next to the best feasible grid point: h is least there on
    the grid, so the local minimum lies between it and a neighbour, where h_ε changes
    sign; a neighbour that is infeasible is replaced by the feasibility boundary
    (bisection on 0 ≤ a ≤ 1), and those ends are candidates too. Returns lists of the
    candidates' ε, a and branch."""
    r, ia, b1, b2, em = G.r, G.ia, G.b1, G.b2, G.em
    h_g, last, at, slack, h_e, full, e0_in = G.h_g, G.last, G.at, G.slack, G.h_e, G.full, G.e0_in
    cands_e, cands_a, cands_b = [], [], []
    k = np.argmin(h_g, axis=-1)
    any_feasible = np.isfinite(np.take_along_axis(h_g, k[..., None], -1)[..., 0])
    mid = at(k)
    ends = []
    for nb in (k - 1, k + 1):
        e_nb = at(nb)
        inside = (nb >= 0) & (nb <= last)
        ok_nb = inside & (slack(e_nb) >= 0)
        # Past the neighbour's boundary either a < 0 (ε beyond the passive point ε0,
        # known in closed form) or a > 1 (past a root of f + fp = r, by safeguarded
        # Newton, then moved onto the feasible side if rounding left it outside).
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            a_nb = (r - passive_force_length(e_nb, b1, b2)) / active_force_length(e_nb, ia)
        root = _newton_bracketed(full, mid, np.where(inside & ~ok_nb & (a_nb > 1), e_nb, mid))
        # Where rounding leaves the root just outside (a = 1 + 1e-16), step back towards
        # the feasible point by ever larger fractions of the way.
        fixed_root = root
        for t in (1e-12, 1e-9, 1e-6, 1e-3):
            fixed_root = np.where(slack(fixed_root) >= 0, fixed_root, root + t * (mid - root))
        root = fixed_root
        edge = np.where(a_nb > 1, root, np.where(np.isfinite(e0_in), e0_in, mid))
        edge = np.where(slack(edge) >= 0, edge, mid)
        ends.append(np.where(ok_nb, e_nb, np.where(inside, edge, mid)))
    lo_end, hi_end = ends
    he_mid = h_e(mid)[0]
    b_lo = np.where(he_mid < 0, mid, lo_end)
    b_hi = np.where(he_mid < 0, hi_end, mid)
    bracket = any_feasible & (h_e(b_lo)[0] < 0) & (h_e(b_hi)[0] > 0) & (b_hi > b_lo)
    e_int = _newton_bracketed(h_e, np.where(bracket, b_lo, np.nan), np.where(bracket, b_hi, np.nan))
    for e_c in (np.where(bracket, e_int, mid), lo_end, hi_end):
        a_c = _h_parts(e_c, r, ia, b1, b2, em)[0]
        ok = any_feasible & (a_c >= 0) & (a_c <= 1)
        cands_e.append(np.where(ok, e_c, np.nan))
        cands_a.append(np.where(ok, np.clip(a_c, 0.0, 1.0), np.nan))
        # An end on the feasibility boundary lies on the a = 0 or the a = 1 branch.
        cands_b.append(np.select([np.abs(e_c) >= em, a_c >= 1 - 1e-9, a_c <= 1e-9 * r], [3, 2, 1], 0))
    return cands_e, cands_a, cands_b


def _full_activation_candidates(G: _StrainGrid, cands_e, cands_a, cands_b):
    """(iii) Appends the a = 1 candidates to the lists: the roots of f + fp = r of least
    |ε| on either side of 0, where nothing cheaper than 1 has been found."""
    r, ia, em, g, f_g, fp_g, full = G.r, G.ia, G.em, G.g, G.f_g, G.fp_g, G.full
    # (iii) a = 1: f(ε) + fp(ε) = r; the roots of least |ε| on either side of 0. An
    # a = 1 point costs at least 1, so only where nothing cheaper has been found.
    best_so_far = np.fmin.reduce([a_ * a_ + (e_ / em) ** 2 for a_, e_ in zip(cands_a, cands_e, strict=True)])
    need = np.nonzero(~(best_so_far < 1.0))
    for side in (0, 1):
        e1 = np.full(r.shape, np.nan)
        if need[0].size:
            gs = g[need]
            g1 = f_g[need] + fp_g[need] - r[need][..., None]
            change = np.signbit(g1[..., :-1]) != np.signbit(g1[..., 1:])
            near = np.minimum(np.abs(gs[..., :-1]), np.abs(gs[..., 1:]))
            this_side = gs[..., 1:] <= 0 if side == 0 else gs[..., :-1] >= 0
            sc = np.where(change & this_side, near, np.inf)
            j = np.argmin(sc, axis=-1)[..., None]
            have = np.isfinite(np.take_along_axis(sc, j, -1)[..., 0])
            lo = np.where(have, np.take_along_axis(gs, j, -1)[..., 0], np.nan)
            hi = np.where(have, np.take_along_axis(gs, j + 1, -1)[..., 0], np.nan)
            ia_n, r_n = ia[need], r[need]
            e1[need] = _newton_bracketed(lambda e, ia_n=ia_n, r_n=r_n: full(e, ia_n, r_n), lo, hi)
        cands_e.append(e1)
        cands_a.append(np.where(np.isfinite(e1), 1.0, np.nan))
        cands_b.append(np.full(r.shape, 2))


def _least_cost_candidate(G: _StrainGrid, E, Aa, B):
    """The candidate (ε ``E``, a ``Aa``, branch ``B``, each (m, k)) of least cost per
    element, with φ and its derivatives on that branch: the fields of
    :class:`HillInversion` after r."""
    r, ia, b1, b2, em = G.r, G.ia, G.b1, G.b2, G.em
    H = np.where(np.isfinite(E), Aa**2 + (E / em) ** 2, np.inf)
    best = np.argmin(H, axis=-1)[..., None]
    eps = np.take_along_axis(E, best, -1)[..., 0]
    act = np.take_along_axis(Aa, best, -1)[..., 0]
    branch = np.take_along_axis(B, best, -1)[..., 0]
    feasible = np.isfinite(eps)
    e_safe = np.where(feasible, eps, 0.0)
    a_exact, f, f1, fp, fp1, he, hee, her, hrr = _h_parts(e_safe, r, ia, b1, b2, em)
    act = np.where(branch == 0, a_exact, act)
    phi = np.where(feasible, r**2 + act**2 + (eps / em) ** 2, np.nan)
    # Derivatives of φ on the active branch: the envelope theorem on the interior
    # branch, the implicit function theorem on the boundary branches.
    _, _, fp2 = passive_force_length(e_safe, b1, b2, derivatives=2)
    _, _, f2 = active_force_length(e_safe, ia, derivatives=2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        de1 = 1.0 / fp1             # a = 0 branch: dε/dr from fp(ε) = r
        de2 = 1.0 / (f1 + fp1)      # a = 1 branch: dε/dr from f + fp = r
        e_rr1 = -fp2 * de1**3
        e_rr2 = -(f2 + fp2) * de2**3
        # At ε = ±ε_max (branch 3) only a moves with r: ψ = a² + 1, a = (r − fp)/f.
        dpsi = np.select([(branch == 0) | (branch == 3), branch == 1, branch == 2],
                         [2.0 * act / f, 2 * eps / em**2 * de1, 2 * eps / em**2 * de2], np.nan)
        d2psi = np.select([branch == 0, branch == 3, branch == 1, branch == 2],
                          [hrr - her**2 / hee, hrr, 2 / em**2 * (de1**2 + eps * e_rr1),
                           2 / em**2 * (de2**2 + eps * e_rr2)], np.nan)
    return (np.where(feasible, act, np.nan), np.where(feasible, eps, np.nan), phi,
            np.where(feasible, 2 * r + dpsi, np.nan), np.where(feasible, 2 + d2psi, np.nan),
            np.where(feasible, branch, -1), feasible)


def reduced_cost(r, params: Parameters = DEFAULT) -> np.ndarray:
    """φ(r) = r² + min {a² + (ε/ε_max)² : a f(ε) + fp(ε) = r, 0 ≤ a ≤ 1, |ε| ≤ ε_max}
    (docs/model.md §8); NaN beyond the muscle's capacity."""
    return invert_force(r, params).phi


def _full_activation_point(r, e, muscle, params: Parameters):
    """Where the interior branch runs past a = 1 (a muscle near its capacity): the a = 1
    point next to it, the root of g(ε) = f(ε) + fp(ε) − r between ``e`` (the interior
    point, or the last a = 1 point) and the nearest peak of f + fp above r. 1-D arrays of
    one length; ``muscle`` the muscles' indices. Returns (ε, ok): ok where the root is a
    local minimum of a² + (ε/ε_max)² on 0 ≤ a ≤ 1, i.e. h_ε points into the feasible side
    (where g ≥ 0)."""
    ia = params.ia[muscle]
    b1, b2, em = params.passive_b1, params.passive_b2, params.strain_max
    pk_all, top_all = _peaks(params)
    pk, top = pk_all[muscle], top_all[muscle]                   # (m, 3)
    pk_safe = np.nan_to_num(pk)
    dist = np.where(top > r[:, None], np.abs(pk_safe - e[:, None]), np.inf)
    j = np.argmin(dist, axis=1)
    have = np.isfinite(dist[np.arange(r.size), j])
    peak = pk_safe[np.arange(r.size), j]

    def full(x):
        fx, f1x = active_force_length(x, ia, derivatives=1)
        px, p1x = passive_force_length(x, b1, b2, derivatives=1)
        return fx + px - r, f1x + p1x

    # g is concave beside the peak, so a Newton step from e falls short of the root when
    # g(e) < 0 (a start) and lands beyond it, on the far side from the peak, when
    # g(e) ≥ 0 (a bracket end; twice the step and a few ulps more, against rounding).
    g, g1 = full(e)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        step = -g / g1
    outside = g < 0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        away = np.sign(e - peak) * 4 * _ULP * np.maximum(1.0, np.abs(r)) / np.abs(g1)
    lo = np.where(have, np.where(outside, e, e + 2 * step + away), np.nan)
    root = _newton_bracketed(full, lo, np.where(have, peak, np.nan), start=np.where(outside, e + step, e),
                             ftol=2 * _ULP * np.maximum(1.0, np.abs(r)))
    a, _, f1, _, fp1, he = _h_parts(root, r, ia, b1, b2, em)[:6]
    ok = have & (np.abs(root) <= em) & (np.abs(a - 1.0) <= 1e-12) & ((f1 + fp1) * he >= 0)
    return root, ok


def _peaks(params: Parameters):
    """The peaks of f + fp (the critical points where it is concave), shape (6, 3) with
    NaN elsewhere, and the value of f + fp there (−inf elsewhere). Derived from the
    cached critical points of :func:`_peaks_and_troughs` (18 evaluations)."""
    pk = _peaks_and_troughs(params, 101)
    safe = np.nan_to_num(pk)
    f, _, f2 = active_force_length(safe, params.ia[:, None], derivatives=2)
    fp, _, fp2 = passive_force_length(safe, params.passive_b1, params.passive_b2, derivatives=2)
    peak = np.isfinite(pk) & (f2 + fp2 < 0)
    return np.where(peak, pk, np.nan), np.where(peak, f + fp, -np.inf)


def _branch_derivatives(r, e, muscle, params: Parameters):
    """φ' and φ'' on the a = 1 branch at force ratios r and strains e (1-D arrays):
    dε/dr from f + fp = r (the implicit function theorem)."""
    ia = params.ia[muscle]
    em = params.strain_max
    _, f1, f2 = active_force_length(e, ia, derivatives=2)
    _, fp1, fp2 = passive_force_length(e, params.passive_b1, params.passive_b2, derivatives=2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        de = 1.0 / (f1 + fp1)
        e_rr = -(f2 + fp2) * de**3
    return 2 * r + 2 * e / em**2 * de, 2 + 2 / em**2 * (de**2 + e * e_rr)


@np.errstate(over="ignore", invalid="ignore")  # a stiff passive law: inf there is "not on this branch"
def local_inversion(r, eps0, params: Parameters = DEFAULT, iterations: int = 30):
    """Fast local Hill inversion for the optimisation's inner loop: Newton on h_ε = 0 from
    the strains ``eps0`` (shape (..., 6)) on the interior branch (no global branch
    search). Returns (ε, a, φ, φ', φ'') of the model: 0 ≤ a ≤ 1, |ε| ≤ ε_max.

    Near a muscle's capacity the interior branch continues smoothly to a > 1 (at
    r = cap (1 − 1e-9) it gives a ≈ 1.000002 and φ' ≈ 4 where the model's φ' is 26–89;
    for LU, a up to 1.2): there the answer is the a = 1 point next to it (its φ' grows
    without bound towards the capacity), or, where that is not a local optimum or the
    interior point leaves the bounds otherwise, the exact inversion's
    (:func:`invert_force`). At ε = ±ε_max only a moves with r, and φ'' is that branch's."""
    r = np.asarray(r, dtype=float)
    ia = np.broadcast_to(params.ia, r.shape)
    b1, b2, em = params.passive_b1, params.passive_b2, params.strain_max
    e = np.clip(np.array(eps0, dtype=float), -em, em)
    # A start on the a = 1 branch (the last answer near capacity) stays on it: the
    # interior Newton would only run past a = 1 again.
    a, f, f1, fp, fp1, he, hee, her, hrr = _h_parts(e, r, ia, b1, b2, em)
    pinned = (a >= 1.0 - 1e-9) & (he * (f1 + fp1) >= 0)
    converged = False
    for _ in range(iterations):
        a, f, f1, fp, fp1, he, hee, her, hrr = _h_parts(e, r, ia, b1, b2, em)
        e_new = np.clip(e - np.where(hee > 0, he / hee, 0.0), -em, em)
        e_new = np.where(pinned, e, e_new)
        # An element whose step is this small stays put (each element converges on its
        # own, whatever else is inverted with it).
        still = np.abs(e_new - e) <= 1e-15 * (1 + np.abs(e))
        if np.all(still):
            converged = True
            break  # converged: the parts at e are those of the answer
        e = np.where(still, e, e_new)
    else:
        a, f, f1, fp, fp1, he, hee, her, hrr = _h_parts(e, r, ia, b1, b2, em)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        # ε held at ±ε_max by h_ε pushing outwards: only a moves with r.
        at_bound = (np.abs(e) >= em) & (np.sign(e) * he < 0)
        d2phi = 2 + np.where(at_bound, hrr, hrr - her**2 / hee)
        dphi = 2 * r + 2 * a / f
    # Rounding may leave a a few ulps outside [0, 1]; more is another branch.
    ok = (a >= -1e-13) & (a <= 1 + 1e-13) & np.isfinite(dphi) & np.isfinite(d2phi) & ((hee > 0) | at_bound)
    if not converged:
        ok &= np.abs(he) <= 1e-9 * np.maximum(1.0, np.abs(hee))
    ok &= ~pinned
    e, a, dphi, d2phi = (np.array(np.broadcast_to(v, r.shape), dtype=float) for v in (e, a, dphi, d2phi))
    a = np.clip(a, 0.0, 1.0)
    over = ~ok & ((a >= 1.0) | pinned) & np.isfinite(e)
    if np.any(over):
        muscle = np.broadcast_to(np.arange(6), r.shape)[over]
        e_full, full_ok = _full_activation_point(r[over], e[over], muscle, params)
        d1, d2 = _branch_derivatives(r[over], e_full, muscle, params)
        full_ok &= np.isfinite(d1) & np.isfinite(d2)
        for mine, theirs in ((e, e_full), (a, 1.0), (dphi, d1), (d2phi, d2)):
            mine[over] = np.where(full_ok, theirs, mine[over])
        ok[over] = full_ok
    phi = r**2 + a**2 + (e / em) ** 2
    off = ~ok
    if np.any(off):
        # The postures (rows of six muscles) that still need it go to the exact inversion.
        flat_off = off.reshape(-1, 6)
        rows = np.flatnonzero(flat_off.any(axis=1))
        exact = invert_force(r.reshape(-1, 6)[rows], params)
        out = []
        for mine, theirs in zip((e, a, phi, dphi, d2phi),
                                (exact.strain, exact.activation, exact.phi, exact.dphi, exact.d2phi), strict=True):
            view = mine.reshape(-1, 6)
            view[rows] = np.where(flat_off[rows], theirs, view[rows])
            out.append(view.reshape(r.shape))
        e, a, phi, dphi, d2phi = out
    return e, a, phi, dphi, d2phi
