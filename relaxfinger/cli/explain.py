"""``relaxfinger explain``: one posture step by step."""

from __future__ import annotations

import argparse
import sys

from ..io.problem import load_problem
from .common import (
    EXIT_INCOMPLETE,
    EXIT_OK,
    CLIError,
    Command,
    check_qp_solver,
    problem_argument,
    solver_output_to_stderr,
)

_EXPLAIN_DESCRIPTION = """\
For one posture, the alternating pipeline made visible: why the lifted formulation is
exact (A_F, A_w), each convex subproblem as last solved written out with its numbers
(variables, objective, constraints, sizes, DPP status, parameter values and CVXPY's
canonical QP data P, q, A, b and cones), the iteration trace (merit, cost, coupling
residual, beta per sweep), the multipliers of the equilibrium as joint-moment prices,
the active constraints and the certificate. --html FILE writes a page with the same text
and plots: phi_i(r) with its convex under-estimator, the merit falling, and the local
optima of 20-start SLSQP.

examples:
  relaxfinger explain problems/table2.toml
  relaxfinger explain problems/closing_opening.toml --posture 150 --html explain.html
"""


def _explain_arguments(p: argparse.ArgumentParser) -> None:
    problem_argument(p)
    p.add_argument("--posture", type=int, default=0, metavar="K", help="posture index (default 0)")
    p.add_argument("--qp-solver", default="CLARABEL", metavar="S", help="QP solver (default CLARABEL)")
    p.add_argument("--html", default=None, metavar="FILE", help="also write an HTML page with plots")


def _run_explain(args: argparse.Namespace) -> int:
    from ..studies.explain import explain, explain_html

    problem = load_problem(args.problem)
    if not 0 <= args.posture < problem.n:
        raise CLIError(f"--posture {args.posture}: the problem has postures 0 … {problem.n - 1}")
    check_qp_solver(args.qp_solver)
    with solver_output_to_stderr():
        text, facts = explain(problem, args.posture, args.qp_solver.upper())
        if args.html:
            explain_html(problem, args.posture, text, facts, args.html)
    sys.stdout.write(text)
    return EXIT_OK if facts["result"].all_optimal else EXIT_INCOMPLETE


COMMAND = Command(
    help="one posture step by step: the subproblems with their numbers, the trace, prices, certificate",
    description=_EXPLAIN_DESCRIPTION,
    add_arguments=_explain_arguments,
    run=_run_explain,
    outputs=(("html", "--html", "file"),),
)
