"""What a caller keeps between solves so that later solves skip the building.

The alternating method's stacked QPs are canonicalised by CVXPY once per stack size, and
IPOPT's NLP is built by CasADi once per parameter set; both are expensive next to a
solve of a few postures. A :class:`Workspace` holds them for as long as its caller keeps
it: ``relaxfinger.pipeline.solve`` makes a new one per call unless it is given one, a
comparison or a sweep worker passes the same one to every solve. An answer never depends
on the workspace it was solved in: each solve starts the QP and NLP solvers afresh.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any, TypeVar

from .base import check_count

__all__ = ["Workspace"]

T = TypeVar("T")


class Workspace:
    """Built objects by key, each built on first use by ``get(key, build)``.

    Keys name their owner first (``("alternating", n)``, ``("ipopt", ...)``); at most
    ``max_items`` are kept, the oldest dropped first (a sweep over many parameter sets
    must not grow without bound)."""

    def __init__(self, max_items: int = 64) -> None:
        self.max_items = check_count("Workspace.max_items", max_items)
        self._built: dict[Hashable, Any] = {}

    def get(self, key: Hashable, build: Callable[[], T]) -> T:
        """The object kept under ``key``, built by ``build()`` the first time."""
        if key not in self._built:
            while len(self._built) >= self.max_items:
                self._built.pop(next(iter(self._built)))
            self._built[key] = build()
        return self._built[key]

    def items(self, owner: str) -> list[Any]:
        """The objects whose key starts with ``owner``, oldest first."""
        return [v for k, v in self._built.items() if isinstance(k, tuple) and k and k[0] == owner]

    def __len__(self) -> int:
        return len(self._built)

    def clear(self) -> None:
        """Drop everything built (its memory); the next solves build again."""
        self._built.clear()
