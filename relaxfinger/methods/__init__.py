"""The methods of this version, one :class:`Method` each, and the QP solvers the
alternating method takes.

A method's module is imported only when the method runs (:meth:`Method.solve_function`),
so that the command line starts without CVXPY or CasADi. Every method's solve function
has the signature ``solve_<name>(block, params, options, workspace) -> RawSolution``
(:data:`SOLVE_SIGNATURE`): ``block`` the chunk's
:class:`~relaxfinger.formulation.block.PostureBlock` (``theta`` (n, 3) rad, ``mext``
(n, 3) N·m, ``arms`` (n, 13) m the moment arms the postures are solved with, whichever
the geometry, and the lifted matrices built from them), ``params`` the
:class:`~relaxfinger.model.params.Parameters` the block was built with.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["Method", "METHODS", "DEFAULT_METHOD", "SOLVE_SIGNATURE", "PLANNED_METHODS", "QP_SOLVERS", "MAX_COUNT",
           "MAX_ITERATIONS", "MAX_SEED", "installed_qp_solvers", "method_list",
           "methods_with"]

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
    """One method, and everything the rest of relaxfinger knows of it (the command line,
    the comparison and the result derive what they need from here): its ``name``
    (``--method``, ``[solver] method``), the module and function that solve with it, the
    group of :class:`~relaxfinger.methods.base.Options` it reads (``options_group``:
    "alternating", "nlp", or None for none of its own), whether the certificate's
    cheaper point replaces its answer (``adopts_better``: the convex pipeline's answers
    are relaxfinger's; a baseline keeps its own answer and its own gap), whether it takes
    a QP solver (``qp_solver``), a tolerance (``tolerance``) and starts (``starts``) of
    its own (the dimensions a comparison runs it over), and the packages beyond
    relaxfinger's own dependencies that it needs (``requires``, ``needs`` their name in a
    message, ``extra`` the optional dependency that installs them)."""

    name: str
    module: str
    function: str
    options_group: str | None
    adopts_better: bool
    qp_solver: bool = False
    tolerance: bool = False
    starts: bool = False
    requires: tuple[str, ...] = ()
    needs: str = ""
    extra: str = ""

    def solve_function(self) -> Callable[..., Any]:
        """The method's solve function, its module imported now (raises ImportError
        where a package it requires is missing)."""
        return getattr(importlib.import_module(f"{__name__}.{self.module}"), self.function)

    def import_requirements(self) -> None:
        """Import the packages the method requires (ImportError where one is missing)."""
        for package in self.requires:
            importlib.import_module(package)

    @property
    def missing(self) -> str:
        """Why the method cannot run without its packages, and how to install them."""
        return f"{self.needs} not installed (pip install 'relaxfinger[{self.extra}]')"

    def result_qp_solver(self, qp_solver: str) -> str | None:
        """The ``qp_solver`` a result of this method records, the options' ``qp_solver``
        given: its name in capitals for a method that takes one, else None."""
        return qp_solver.upper() if self.qp_solver else None


#: The arguments the pipeline gives every method's solve function, in order.
SOLVE_SIGNATURE: tuple[str, ...] = ("block", "params", "options", "workspace")

#: The methods of this version, by name (the first is the default).
METHODS: dict[str, Method] = {m.name: m for m in (
    Method("alternating", "alternating", "solve_alternating", "alternating", adopts_better=True, qp_solver=True,
           starts=True),
    Method("lifted", "lifted", "solve_lifted", None, adopts_better=True),
    Method("slsqp", "slsqp", "solve_slsqp", "nlp", adopts_better=False, tolerance=True, starts=True),
    Method("ipopt", "ipopt", "solve_ipopt", "nlp", adopts_better=False, tolerance=True, starts=True,
           requires=("casadi",), needs="CasADi", extra="ipopt"),
)}
#: The method a solve runs when none is named.
DEFAULT_METHOD: str = next(iter(METHODS))


def methods_with(what: str) -> list[str]:
    """The names of the methods that take ``what`` ("qp_solver", "tolerance", "starts")."""
    return [m for m, spec in METHODS.items() if getattr(spec, what)]


def method_list() -> str:
    """The methods as a help text lists them: "alternating (default), lifted, …"."""
    return ", ".join(f"{m} (default)" if m == DEFAULT_METHOD else m for m in METHODS)


#: Methods of the contract that this version does not provide yet.
PLANNED_METHODS: tuple[str, ...] = ()

#: The QP solver names CVXPY knows; the alternating method takes any installed one.
QP_SOLVERS: tuple[str, ...] = ("CLARABEL", "OSQP", "SCS", "ECOS", "PIQP", "PROXQP", "HIGHS", "CVXOPT", "GUROBI",
                               "MOSEK", "CPLEX", "DAQP", "QOCO")


def installed_qp_solvers() -> list[str]:
    """The QP solvers of :data:`QP_SOLVERS` installed here, sorted (CVXPY imported now)."""
    import cvxpy as cp

    return sorted(s for s in cp.installed_solvers() if s in QP_SOLVERS)
