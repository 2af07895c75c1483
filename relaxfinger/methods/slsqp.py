"""The paper's approach: the direct NLP of docs/model.md §8
(:mod:`relaxfinger.formulation.direct_nlp`), posture by posture, with SciPy's SLSQP (the
baseline the convex pipeline is measured against).

The problem, its scaling (in which SLSQP's ``ftol`` is a relative accuracy of the cost
and of the balance) and the starts are those of :mod:`relaxfinger.formulation.direct_nlp`.

Options read
------------
``tolerance`` → ``ftol``: the shared default 1e-12 works with that scaling (it is a
relative accuracy there), so no per-method default is needed; values below
:data:`FTOL_FLOOR` are raised to it. ``max_iterations`` → ``maxiter =
max(max_iterations, 200)`` (:data:`~relaxfinger.formulation.direct_nlp.MIN_ITERATIONS`;
that option counts sweeps for the default method), at most
:data:`~relaxfinger.methods.base.MAX_ITERATIONS`. ``starts``, ``seed``, ``warm_start``,
``progress``. With ``starts`` > 1 every run is listed in ``raw.multistart``.

SLSQP proves nothing about optimality, so ``kkt_point`` is all False.
"""

from __future__ import annotations

import time

import numpy as np

from ..formulation.block import PostureBlock
from ..formulation.direct_nlp import MIN_ITERATIONS, solve_postures
from ..model.params import Parameters
from .base import MAX_ITERATIONS, MultistartSolution, NlpOptions, progress
from .workspace import Workspace

__all__ = ["solve_slsqp", "FTOL_FLOOR"]

#: ``ftol`` below this is raised to it (it is already below the rounding of the scaled
#: objective, where SLSQP can only end with "Positive directional derivative").
FTOL_FLOOR = 1e-14


def solve_slsqp(block: PostureBlock, params: Parameters, options: NlpOptions,
                workspace: Workspace) -> MultistartSolution:
    """Solve every posture's direct NLP with SLSQP (see the module doc for the options).
    ``block`` the postures (:class:`~relaxfinger.formulation.block.PostureBlock`);
    ``workspace`` is not used (SLSQP builds nothing worth keeping).

    Returns a :class:`~relaxfinger.methods.base.MultistartSolution` (with ``multistart``): forces
    N (= ``hill_force(activation, strain)``, possibly −1e-9 √c_s Fmax at worst), activations,
    strains, β; ``iterations`` the SLSQP iterations (of the kept run with multistart, of
    all runs of the posture on a trajectory), ``messages`` "" on success and the reason
    otherwise, ``time_s`` the total and ``posture_time_s`` per posture, ``kkt_point`` all
    False, ``trace`` None."""
    t0 = time.perf_counter()
    ftol = max(float(options.tolerance), FTOL_FLOOR)
    maxiter = min(max(int(options.max_iterations), MIN_ITERATIONS), MAX_ITERATIONS)  # the solver takes a C int
    n = block.mext.shape[0]
    bar = progress(n, "slsqp", options.progress and n > 1)
    solution = solve_postures(block, params, lambda nlp, z0: nlp.solve(z0, ftol, maxiter),
                              starts=options.starts, seed=options.seed, warm_start=options.warm_start,
                              on_posture=lambda done, m: bar.update(done, done, m))
    bar.close()
    return MultistartSolution(**solution.fields(params), kkt_point=np.zeros(n, dtype=bool), trace=None,
                         time_s=time.perf_counter() - t0)
