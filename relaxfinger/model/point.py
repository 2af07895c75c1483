"""The muscle point: what every method finds and the checks and the certificate judge.

>>> p = MusclePoint.nan(2)
>>> len(p), p.rows([1]).force.shape
(2, (1, 6))
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, TypeVar

import numpy as np

_R = TypeVar("_R")


def posture_rows(record: _R, index: Any) -> _R:
    """The postures ``index`` (an index array, a mask, a slice, or an integer that drops
    the posture axis) of a dataclass whose fields are all per-posture arrays, as one of
    its kind: a point, a block of postures, the polish's data."""
    return type(record)(*(getattr(record, f.name)[index] for f in fields(record)))  # type: ignore[arg-type]


@dataclass(frozen=True)
class MusclePoint:
    """The muscles' state at n postures: ``force`` (n, 6) N, ``activation`` (n, 6),
    ``strain`` (n, 6), ``beta`` (n, 4) the extensor mechanism's coefficients. One
    posture's point has the posture axis dropped: (6,), (6,), (6,), (4,)."""

    force: np.ndarray
    activation: np.ndarray
    strain: np.ndarray
    beta: np.ndarray

    @classmethod
    def nan(cls, n: int) -> MusclePoint:
        """No point at ``n`` postures (NaN throughout)."""
        nan6 = np.full((n, 6), np.nan)
        return cls(nan6, nan6.copy(), nan6.copy(), np.full((n, 4), np.nan))

    @classmethod
    def join(cls, parts: list[MusclePoint]) -> MusclePoint:
        """The points of consecutive groups of postures as one, in order."""
        return cls(np.concatenate([p.force for p in parts]), np.concatenate([p.activation for p in parts]),
                   np.concatenate([p.strain for p in parts]), np.concatenate([p.beta for p in parts]))

    def __len__(self) -> int:
        return int(self.force.shape[0])

    def rows(self, rows) -> MusclePoint:
        """The point at the postures ``rows`` (an index array or a slice)."""
        return posture_rows(self, rows)

    def as_batch(self) -> MusclePoint:
        """One posture's point with a posture axis of length 1."""
        return self.rows(np.newaxis)

    def replaced(self, points: Mapping[int, MusclePoint]) -> MusclePoint:
        """A copy with posture p's point replaced by ``points[p]`` (one posture's each)."""
        force, activation, strain = self.force.copy(), self.activation.copy(), self.strain.copy()
        beta = self.beta.copy()
        for p, q in points.items():
            force[p], activation[p], strain[p], beta[p] = q.force, q.activation, q.strain, q.beta
        return MusclePoint(force, activation, strain, beta)
