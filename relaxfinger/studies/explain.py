"""``relaxfinger explain``: the alternating pipeline made visible for one posture.

The posture is solved alone with the iteration trace on; then its two convex
subproblems (as last solved) are written out as mathematics with their numbers, with
CVXPY's canonical QP data (P, q, A, b and the cones, from ``get_problem_data``), the
trace of the alternation, the multipliers of the equilibrium read as joint-moment prices,
the active constraints, the certificate, and why the lifted formulation is exact.
"""

from __future__ import annotations

import dataclasses
import io

import numpy as np

from ..formulation.block import PostureBlock
from ..formulation.polish import polish
from ..io.problem import problem_from_arrays
from ..methods import alternating
from ..methods.base import AlternatingOptions, NlpOptions, Options
from ..methods.workspace import Workspace
from ..model.params import BETA_MUSCLES, JOINTS, MUSCLES
from ..pipeline import solve
from ..results import format_number


def trace_record(it: dict) -> dict:
    """One sweep of the trace with β by muscle name (the ``--trace`` JSON format)."""
    out = dict(it)
    out["beta"] = dict(zip(BETA_MUSCLES, it.get("beta", []), strict=False))  # no β in a sweep without one
    return out


def _mat(a, fmt="{:10.4g}") -> str:
    a = np.atleast_2d(np.asarray(a, dtype=float))
    return "\n".join("    [" + " ".join(fmt.format(v) for v in row) + " ]" for row in a)


#: The symbols of the subproblems' variables and parameters (their CVXPY names on the left).
SYMBOLS = {"beta": "β", "beta_max": "β_max", "gradient": "g", "sqrt_hessian": "√h", "cb": "r"}
#: What each symbol stands for, printed beside its value.
MEANINGS = {
    "d": "the step of the scaled force ratios y = x/s (x = F/Fmax, s a per-posture scale)",
    "z": "√h ∘ d, so that ½‖z‖² = ½ Σ h_i d_i²",
    "c": "the √ρ-weighted equilibrium residual after the step, plus λ/√ρ",
    "√h": "square root of the curvature of φ_i at the current point, clipped below",
    "g": "gradient of Σ φ_i at the current point, in the scaled units",
    "lower": "−y: keeps x ≥ 0",
    "upper": "cap/s − y: keeps x below the muscle's capacity",
    "J": "Jacobian of the weighted residual with respect to d",
    "c0": "the weighted residual at d = 0, plus λ/√ρ",
    "β": "the extensor-mechanism coefficients EDC, LU, RI, UI",
    "r": "the equilibrium residual at the forces of step 1",
    "B": "the residual's matrix in β",
    "b0": "the residual at β = 0",
    "β_max": "upper bounds of β",
}


def symbol(name: str) -> str:
    """The mathematical symbol of a subproblem's variable or parameter."""
    return SYMBOLS.get(name, name)


def _number(v) -> str:
    v = float(v)
    return {0.5: "½", 1.0: "1", 0.0: "0"}.get(v, f"{v:g}").replace("-", "−")


def math_form(e) -> str:
    """A CVXPY expression or constraint of the two subproblems as mathematics: ‖x‖² for a
    sum of squares, gᵀd for an inner product, J d for a matrix product, √h ∘ d for an
    elementwise product, = and ≤ for constraints."""
    import cvxpy as cp
    from cvxpy.atoms.affine.add_expr import AddExpression
    from cvxpy.atoms.affine.binary_operators import MulExpression, multiply
    from cvxpy.atoms.affine.unary_operators import NegExpression
    from cvxpy.atoms.quad_over_lin import quad_over_lin

    if isinstance(e, cp.constraints.Equality):
        return f"{math_form(e.args[0])} = {math_form(e.args[1])}"
    if isinstance(e, cp.constraints.Inequality):
        return f"{math_form(e.args[0])} ≤ {math_form(e.args[1])}"
    if isinstance(e, (cp.Variable, cp.Parameter)):
        return symbol(e.name())
    if isinstance(e, cp.Constant):
        if np.size(e.value) == 1:
            return _number(e.value)
        return "[" + " ".join(_number(v) for v in np.ravel(e.value)) + "]"
    if isinstance(e, AddExpression):
        return " + ".join(math_form(a) for a in e.args).replace("+ −", "− ")
    if isinstance(e, NegExpression):
        return "−" + math_form(e.args[0])
    if isinstance(e, quad_over_lin) and isinstance(e.args[1], cp.Constant) and float(e.args[1].value) == 1.0:
        return f"‖{math_form(e.args[0])}‖²"
    if isinstance(e, multiply):
        a, b = e.args
        if isinstance(a, cp.Constant) and np.size(a.value) == 1:
            return f"{_number(a.value)} {math_form(b)}"
        return f"{math_form(a)} ∘ {math_form(b)}"
    if isinstance(e, MulExpression):
        a, b = e.args
        if a.ndim == 1:  # vector @ vector: an inner product
            return f"{math_form(a)}ᵀ{math_form(b)}"
        return f"{math_form(a)} {math_form(b)}"
    raise ValueError(f"no mathematical form for {type(e).__name__}")


def _subproblem_text(prob) -> list[str]:
    """The subproblem as "minimise … subject to …", one constraint a line, in the subproblem's symbols."""
    lines = [f"minimise   {math_form(prob.objective.expr)}"]
    for i, c in enumerate(prob.constraints):
        lines.append(("subject to " if i == 0 else " " * 11) + math_form(c))
    return lines


def _cones(dims) -> str:
    parts = [f"{dims.zero} equalities (the zero cone)", f"{dims.nonneg} inequalities (the nonnegative orthant)"]
    if getattr(dims, "soc", None):
        parts.append(f"second-order cones of sizes {', '.join(map(str, dims.soc))}")
    return ", ".join(parts)


def _qp_data(prob, solver: str):
    data, _, _ = prob.get_problem_data(solver)
    return data


def _posture(problem, k: int, name: str):
    """Posture ``k`` of ``problem`` as a problem of its own, its load as moments: a
    tabulated geometry keeps its arms there (MyoHand's may be negative, which a geometry
    given as arrays may not)."""
    if problem.arms is None:
        return problem_from_arrays(name, problem.theta[k], problem.mext[k], problem.params)
    return dataclasses.replace(problem.rows(k, k + 1), name=name, load_kind="moments", fingertip_force=None,
                               warnings=())


def explain(problem, k: int = 0, qp_solver: str = "CLARABEL"):
    """Solve posture ``k`` of ``problem`` alone and return (text, facts): ``facts`` holds
    the numbers behind the text (trace, λ, the canonical data's sizes) for pages and
    tests."""
    if not 0 <= k < problem.n:
        raise IndexError(f"posture {k} is not in the problem (0 … {problem.n - 1})")
    one = _posture(problem, k, f"{problem.name}_posture{k}")
    workspace = Workspace()  # its own: the one-posture stack read below is the one this solve used
    result = solve(one, "alternating",
                   Options(trace=True, warm_start=False, alternating=AlternatingOptions(qp_solver=qp_solver)),
                   workspace=workspace)
    p = result.postures[0]
    stack = alternating.built_stack(workspace, 1)
    params = one.params
    block = PostureBlock.of(one)
    AF, Aw = block.AF, block.Aw
    out = io.StringIO()
    w = out.write
    w(f"relaxfinger explain: {problem.name}, posture {k}\n\n")
    w("1. The posture and its load\n")
    w("   angles (deg): " + ", ".join(f"{j} {v:.2f}" for j, v in zip(JOINTS, np.degrees(one.theta[0]), strict=True))
      + "\n")
    w("   external moments (N·mm): " + ", ".join(f"{j} {v * 1e3:.4g}" for j, v in zip(JOINTS, one.mext[0], strict=True))
      + "\n\n")
    _lifted_text(w, AF[0], Aw[0])
    facts: dict = {"result": result, "AF": AF[0], "Aw": Aw[0]}
    if stack.c0.value is not None:  # a zero load is answered without any QP
        for key, title, prob, names in (
                ("forces_qp", "3. Step 1, β fixed: the forces QP (in the step d of the scaled force ratios)",
                 stack.forces, ("sqrt_hessian", "gradient", "lower", "upper", "J", "c0")),
                ("beta_qp", "4. Step 2, forces fixed: the β QP", stack.betas, ("B", "b0", "beta_max"))):
            w(title + "\n")
            facts[key] = _subproblem_section(w, prob, names, qp_solver)
    trace = (result.trace or [[]])[0]
    facts["trace"] = [trace_record(it) for it in trace]
    w("5. The alternation (merit L = Σφ + λᵀc + ρ/2‖c‖², c the equilibrium residual)\n")
    w("   sweep      merit           cost       residual (N·m)   β " + " ".join(f"{m:>6}" for m in BETA_MUSCLES) + "\n")
    for i, it in enumerate(trace):
        w(f"   {i + 1:5d}  {it['merit']:13.6e}  {it['cost']:13.6e}  {it['residual']:13.3e}    "
          + " ".join(f"{v:6.3f}" for v in it["beta"]) + "\n")
    if p.status != "optimal":
        _no_answer(w, p, params)
        return out.getvalue(), facts
    w("   then the active-set polish: exact equilibrium and a KKT certificate"
      f" ({'certified' if p.kkt_point else 'not certified'}).\n\n")
    facts["lambda"] = _answer_sections(w, one, p, block)
    return out.getvalue(), facts


def _lifted_text(w, AF, Aw) -> None:
    """Section 2: why the lifted formulation is exact, with the posture's A_F and A_w."""
    w("2. Why the lifted formulation is exact\n")
    w("   The moments the muscles make are M(β) F = A_F F + A_w w with w_j = β_j F_j (docs/model.md §3):\n")
    w("   bilinear in (β, F), linear in (F, w). The box 0 ≤ β_j ≤ β_max,j becomes 0 ≤ w_j ≤ β_max,j F_j,\n")
    w("   also linear, and β_j = w_j / F_j maps any (F, w) back when F_j > 0 (a silent muscle leaves β_j\n")
    w("   free). So min Σ φ_i(F_i/Fmax_i) over (F, w) is the same problem with linear constraints.\n")
    w("   A_F (N·m per N, rows DIP PIP MCP; columns " + " ".join(MUSCLES) + "):\n" + _mat(AF) + "\n")
    w("   A_w (columns " + " ".join(BETA_MUSCLES) + "):\n" + _mat(Aw) + "\n\n")


def _subproblem_section(w, prob, names, qp_solver: str) -> dict:
    """One convex subproblem as last solved: its mathematics, variables, sizes, parameter
    values (those in ``names``) and CVXPY's canonical QP data for ``qp_solver``; returns
    the canonical data for the facts."""
    w("".join(f"   {line}\n" for line in _subproblem_text(prob)))
    w("   (‖v‖² = Σ v_i², the sum of squares; ∘ the elementwise product)\n")
    w("   variables:\n" + "".join(f"     {symbol(v.name())} ({v.size}): {MEANINGS.get(symbol(v.name()), '')}\n"
                                  for v in prob.variables()))
    w(f"   {sum(v.size for v in prob.variables())} unknowns, {len(prob.constraints)} constraints; "
      f"parameters enter affinely (DPP): {prob.is_dpp()}, convex (DCP): {prob.is_dcp()}\n")
    w("   parameter values (the last sweep):\n")
    for par in prob.parameters():
        if par.name() in names and par.value is not None:
            sym = symbol(par.name())
            w(f"   {sym} ({MEANINGS.get(sym, par.name())}) =\n" + _mat(par.value) + "\n")
    data = _qp_data(prob, qp_solver)
    P, A, b = data.get("P"), data["A"], data["b"]
    if "c" in data:  # a conic solver (CLARABEL, SCS): A x + s = b, s in cones
        q = data["c"]
        w(f"   canonical QP for {qp_solver}: minimise ½ xᵀPx + qᵀx subject to A x + s = b, s in the "
          f"cones: {_cones(data['dims'])}\n")
    else:  # a QP solver (OSQP, HiGHS): A x = b and F x ≤ g
        q = data["q"]
        w(f"   canonical QP for {qp_solver}: minimise ½ xᵀPx + qᵀx subject to A x = b "
          f"({data['n_eq']} equalities) and F x ≤ g ({data['n_ineq']} inequalities)\n")
    w(f"   P: {P.shape[0]}×{P.shape[1]}, {P.nnz} nonzeros; A: {A.shape[0]}×{A.shape[1]}, {A.nnz} nonzeros\n")
    w("   P (dense) =\n" + _mat(P.toarray()) + "\n   q =\n" + _mat(q) + "\n")
    w("   A (dense) =\n" + _mat(A.toarray()) + "\n   b =\n" + _mat(b) + "\n")
    if "F" in data:
        w("   F (dense) =\n" + _mat(data["F"].toarray()) + "\n   g =\n" + _mat(data["G"]) + "\n")
    w("\n")
    return {"P": P, "q": q, "A": A, "b": b, "dims": data["dims"], "dpp": prob.is_dpp()}


def _answer_sections(w, one, p, block: PostureBlock) -> np.ndarray:
    """Sections 6 to 8 of a posture with an answer: the equilibrium's multipliers as
    joint-moment prices, the active constraints and the certificate; returns λ."""
    params = one.params
    x = np.nan_to_num(p.force_N / params.fmax)
    pol = polish(block, params, x[None], np.nan_to_num(p.beta)[None],
                 np.nan_to_num(p.strain)[None], max_iterations=25)
    lam = pol.lam[0]
    w("6. Duals as joint-moment prices\n")
    w("   λ, the multipliers of M(β)F + M_ext = 0 (cost per N·m): raising the external moment at a joint by\n")
    w("   1 N·mm changes the optimal cost by about λ_j × 1e-3.\n")
    for j, name in enumerate(JOINTS):
        w(f"   {name}: λ = {lam[j]: .6g} per N·m\n")
    w("\n7. Active constraints at the answer\n")
    silent = [m for m, f in zip(MUSCLES, p.force_N, strict=True) if f <= 1e-9 * params.fmax.max()]
    w(f"   silent muscles (F = 0): {', '.join(silent) or 'none'}\n")
    for m, b, bmax in zip(BETA_MUSCLES, p.beta, params.beta_max, strict=True):
        if np.isfinite(b) and (b <= 1e-9 or b >= bmax * (1 - 1e-9)):
            w(f"   β_{m} at its bound {b:g}\n")
    w("   forces (N): " + ", ".join(f"{m} {f:.4g}" for m, f in zip(MUSCLES, p.force_N, strict=True)) + "\n\n")
    w("8. The certificate\n")
    if p.lower_bound is None:
        reason = p.certificate.reason if p.certificate else None
        w(f"   cost {p.cost:.10g}; no proven lower bound" + (f": {reason}" if reason else "") + "\n")
    else:
        w(f"   cost {p.cost:.10g}, proven lower bound {p.lower_bound:.10g}, relative gap "
          f"{(p.cost - p.lower_bound) / p.cost if p.cost > 0 else 0.0:.2e}\n")
    w("   (weak duality on the lifted problem with each muscle's exact cost φ_i bounded by branch and bound\n")
    w("   over its strain: docs/method.md §6.4)\n")
    return lam


def _no_answer(w, p, params) -> None:
    """Sections 6 on for a posture without an answer: the diagnosis instead of prices,
    active constraints and certificate (there is no optimum to price or certify)."""
    w(f"   then no answer: the posture is {p.status}.\n\n")
    w(f"6. Why there is no answer ({p.status})\n")
    w(f"   {p.message}\n")
    joints = (p.diagnosis.joints if p.diagnosis else None) or []
    if joints:
        w("   moment each joint needs from the muscles, and the range they can make there alone (N·mm):\n")
        for j in joints:
            lo, hi = j["range_Nm"]
            w(f"   {j['joint']}: needs {j['required_Nm'] * 1e3:.4g}, range [{lo * 1e3:.4g}, {hi * 1e3:.4g}]"
              f"{'' if j['within_range'] else '  (outside: no forces can make it)'}"
              + (f"; short by {j['shortfall_Nm'] * 1e3:.4g} at the closest point" if j.get("shortfall_Nm") else "")
              + "\n")
    last = (p.diagnosis.last_iterate if p.diagnosis else None) or {}
    if last.get("force_N"):
        w("   forces of the closest point found (N; not an answer): "
          + ", ".join(f"{m} {format_number(last['force_N'][m], 4, missing='-')}" for m in MUSCLES) + "\n")
    w("   No prices, active constraints or certificate: there is no optimum at this posture.\n")


def figure_data(problem, k: int, facts: dict, starts: int = 20) -> dict:
    """The numbers behind the figures of ``relaxfinger explain --html`` for posture ``k``
    (``facts`` from :func:`explain`): per muscle the force ratios ``r`` up to its
    capacity with φ_i(r) and the convex under-estimator (1 + κ_i) r² (``phi``), the
    trace's merit and residual per sweep (``trace``), the costs of the local optima of
    ``starts``-start SLSQP, sorted (``multistart``), and the certified answer's status
    and cost (``status``, ``optimum``: None without an answer)."""
    from ..certificate.bounds import quadratic_floor
    from ..model.muscle import invert_force, max_force_ratio

    params = problem.params
    cap = max_force_ratio(params)
    kappa = quadratic_floor(params)
    phi = {}
    for i, m in enumerate(MUSCLES):
        r = np.linspace(0, cap[i] * (1 - 1e-6), 400)
        phi[m] = {"r": r, "phi": invert_force(np.outer(r, np.ones(6)), params).phi[:, i],
                  "floor": (1 + kappa[i]) * r**2, "kappa": float(kappa[i])}
    one = _posture(problem, k, "one").with_params(params)
    multistart = solve(one, "slsqp", Options(nlp=NlpOptions(starts=starts, seed=0)), certify=False).multistart
    assert multistart is not None  # a multistart solve records every start
    answer = facts["result"].postures[0]
    return {"phi": phi,
            "trace": [{"merit": float(t["merit"]), "residual": float(t["residual"])} for t in facts["trace"]],
            "multistart": np.array(sorted(r["cost"] for r in multistart[0] if r["success"])),
            "starts": starts, "status": answer.status,
            "optimum": float(answer.cost) if answer.status == "optimal" else None}
