"""``relaxfinger explain``: one posture step by step."""

from __future__ import annotations

import argparse

from ..io.problem import load_problem
from .common import (
    EXIT_INCOMPLETE,
    EXIT_OK,
    PROBLEM_INPUT,
    CLIError,
    Command,
    check_qp_solver,
    human_stream,
    problem_argument,
    solver_output_to_stderr,
    write_text,
)

_EXPLAIN_DESCRIPTION = """\
For one posture, the alternating pipeline made visible: why the lifted formulation is
exact (A_F, A_w), each convex subproblem as last solved written out with its numbers
(variables, objective, constraints, sizes, DPP status, parameter values and CVXPY's
canonical QP data P, q, A, b and cones), the iteration trace (merit, cost, coupling
residual, beta per sweep), the multipliers of the equilibrium as joint-moment prices,
the active constraints and the certificate. --html FILE writes one self-contained HTML
page (it opens offline; nothing beside it is needed) with the same text and three
captioned figures, each embedded as PNG with its SVG and PDF as downloads: phi_i(r) with
its convex under-estimator, the merit and the residual per sweep, and the local optima
of 20-start SLSQP relative to the certified optimum.

examples:
  relaxfinger explain problems/table2.toml
  relaxfinger explain problems/closing_opening.toml --posture 150 --html explain.html
"""


def _explain_arguments(p: argparse.ArgumentParser) -> None:
    problem_argument(p)
    p.add_argument("--posture", type=int, default=0, metavar="K", help="posture index (default 0)")
    p.add_argument("--qp-solver", default="CLARABEL", metavar="S", help="QP solver (default CLARABEL)")
    p.add_argument("--html", default=None, metavar="FILE",
                   help="also write one self-contained HTML page (opens offline) with the text and captioned "
                        "figures; '-' writes it to standard output (the text then goes to standard error)")


def _run_explain(args: argparse.Namespace) -> int:
    from ..render.explain_page import explain_html
    from ..studies.explain import explain

    problem = load_problem(args.problem)
    if not 0 <= args.posture < problem.n:
        raise CLIError(f"--posture {args.posture}: the problem has postures 0 … {problem.n - 1}")
    check_qp_solver(args.qp_solver)
    with solver_output_to_stderr():
        text, facts = explain(problem, args.posture, args.qp_solver.upper())
        page = explain_html(problem, args.posture, text, facts) if args.html else None
    if page is not None:  # after the numerical libraries' output is back on stderr: --html - is stdout
        write_text(page, args.html)
    human_stream(args).write(text)
    return EXIT_OK if facts["result"].all_optimal else EXIT_INCOMPLETE


COMMAND = Command(
    help="one posture step by step: the subproblems with their numbers, the trace, prices, certificate",
    description=_EXPLAIN_DESCRIPTION,
    add_arguments=_explain_arguments,
    run=_run_explain,
    outputs=(("html", "--html", "file"),),
    inputs=(PROBLEM_INPUT,),
)
