"""relaxfinger: muscle forces of the middle finger by certified convex optimisation.

    >>> import relaxfinger
    >>> problem = relaxfinger.load_problem("problems/table2.toml")    # doctest: +SKIP
    >>> result = relaxfinger.solve(problem)                           # doctest: +SKIP

The names below are imported when first used, so that ``import relaxfinger`` (and the
command line) starts without the numerical libraries; the root package imports none of
its layers itself (``from relaxfinger import __version__`` stays allowed in each).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: The public names, each with the module that defines it.
_WHERE = {
    "solve": "relaxfinger.pipeline",
    "load_problem": "relaxfinger.io.problem",
    "problem_from_arrays": "relaxfinger.io.problem",
    "Problem": "relaxfinger.model.problem",
    "ProblemError": "relaxfinger.io.problem",
    "Options": "relaxfinger.methods.base",
    "AlternatingOptions": "relaxfinger.methods.base",
    "NlpOptions": "relaxfinger.methods.base",
    "Status": "relaxfinger.results",
    "PostureResult": "relaxfinger.results",
    "SolveResult": "relaxfinger.results",
    "Workspace": "relaxfinger.methods.workspace",
    "UsageError": "relaxfinger.methods.base",
}

__all__ = ["__version__", "solve", "load_problem", "problem_from_arrays", "Problem", "ProblemError", "Options",
           "AlternatingOptions", "NlpOptions", "Status", "PostureResult", "SolveResult", "Workspace", "UsageError"]

def __getattr__(name: str) -> Any:
    """The public name ``name``, its module imported on first use."""
    if name not in _WHERE:
        raise AttributeError(f"module 'relaxfinger' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value  # the next use finds it without this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
