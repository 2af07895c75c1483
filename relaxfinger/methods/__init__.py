"""The methods of this version, one :class:`Method` each, and the QP solvers the
alternating method takes.

A method's module is imported only when the method runs (:meth:`Method.solve_function`),
so that the command line starts without CVXPY or CasADi. Every method's solve function
has the signature ``solve_<name>(theta, mext, params, options, workspace, arms=None) ->
RawSolution`` (:data:`SOLVE_SIGNATURE`): ``theta`` (n, 3) rad, ``mext`` (n, 3) N·m,
``arms`` (n, 13) m the tabulated moment arms or None for the law of ``params``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["Method", "METHODS", "SOLVE_SIGNATURE", "PLANNED_METHODS", "QP_SOLVERS", "MAX_COUNT", "MAX_ITERATIONS",
           "MAX_SEED", "installed_qp_solvers"]

#: The largest iteration or start count an option may give: the solvers count in 32-bit
#: integers.
MAX_COUNT = 2**31 - 1
#: The most iterations (alternation sweeps, SLSQP or IPOPT iterations) a solve may be
#: given: far more than any posture needs (a few to a few hundred), and within the C
#: int that SciPy's SLSQP and IPOPT take.
MAX_ITERATIONS = 1_000_000
#: The largest seed of the random starts (64 bits, as a problem file's integers).
MAX_SEED = 2**63 - 1


@dataclass(frozen=True)
class Method:
    """One method: its ``name`` (``--method``, ``[solver] method``), the module and
    function that solve with it, the group of :class:`~relaxfinger.methods.base.Options`
    it reads (``options_group``: "alternating", "nlp", or None for none of its own),
    whether the certificate's cheaper point replaces its answer (``adopts_better``: the
    convex pipeline's answers are relaxfinger's; a baseline keeps its own answer and its
    own gap), whether it takes a QP solver (``qp_solver``), and the packages beyond
    relaxfinger's own dependencies that it needs (``requires``, with ``extra`` the
    optional dependency that installs them)."""

    name: str
    module: str
    function: str
    options_group: str | None
    adopts_better: bool
    qp_solver: bool = False
    requires: tuple[str, ...] = ()
    extra: str = ""

    def solve_function(self) -> Callable[..., Any]:
        """The method's solve function, its module imported now (raises ImportError
        where a package it requires is missing)."""
        return getattr(importlib.import_module(f"{__name__}.{self.module}"), self.function)


#: The arguments the pipeline gives every method's solve function, in order (``arms`` by
#: keyword).
SOLVE_SIGNATURE: tuple[str, ...] = ("theta", "mext", "params", "options", "workspace", "arms")

#: The methods of this version, by name (the first is the default).
METHODS: dict[str, Method] = {m.name: m for m in (
    Method("alternating", "alternating", "solve_alternating", "alternating", adopts_better=True, qp_solver=True),
    Method("lifted", "lifted", "solve_lifted", None, adopts_better=True),
    Method("slsqp", "slsqp", "solve_slsqp", "nlp", adopts_better=False),
    Method("ipopt", "ipopt", "solve_ipopt", "nlp", adopts_better=False, requires=("casadi",), extra="ipopt"),
)}

#: Methods of the contract that this version does not provide yet.
PLANNED_METHODS: tuple[str, ...] = ()

#: The QP solver names CVXPY knows; the alternating method takes any installed one.
QP_SOLVERS: tuple[str, ...] = ("CLARABEL", "OSQP", "SCS", "ECOS", "PIQP", "PROXQP", "HIGHS", "CVXOPT", "GUROBI",
                               "MOSEK", "CPLEX", "DAQP", "QOCO")


def installed_qp_solvers() -> list[str]:
    """The QP solvers of :data:`QP_SOLVERS` installed here, sorted (CVXPY imported now)."""
    import cvxpy as cp

    return sorted(s for s in cp.installed_solvers() if s in QP_SOLVERS)
