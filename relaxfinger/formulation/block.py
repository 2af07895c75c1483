"""The postures of a chunk as the solving, checking and bounding stages take them.

A :class:`PostureBlock` holds a chunk's angles, loads and moment arms, and what follows
from the arms and the parameters alone: the lifted equilibrium matrices (docs/model.md §3)
and the same per unit force ratio. The pipeline makes one per chunk from the chunk's
problem (:meth:`PostureBlock.of`) and hands it to the method, the certificate, the β
intervals and the feasibility LPs, so that none of them recomputes it; the independent
checks (:mod:`relaxfinger.certificate.check`) take the arms instead.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..model.extensor import lifted_matrices
from ..model.geometry import moment_arms
from ..model.params import BETA_COLUMNS, Parameters
from ..model.point import posture_rows
from ..model.problem import Problem

__all__ = ["PostureBlock"]


@dataclass(frozen=True)
class PostureBlock:
    """n postures (a leading axis of n on every array; none for one posture taken by an
    integer :meth:`rows`): ``theta`` (n, 3) rad, ``mext`` (n, 3) N·m the external
    moments, ``arms`` (n, 13) m the moment arms they are solved with, ``AF`` (n, 3, 6)
    and ``Aw`` (n, 3, 4) the lifted matrices in N·m per N, and ``AFd`` = A_F diag(Fmax),
    ``Awd`` = A_w diag(Fmax of the β muscles), the same in N·m per unit force ratio."""

    theta: np.ndarray
    mext: np.ndarray
    arms: np.ndarray
    AF: np.ndarray
    Aw: np.ndarray
    AFd: np.ndarray
    Awd: np.ndarray

    @classmethod
    def build(cls, theta, mext, arms, params: Parameters) -> PostureBlock:
        """The block of the postures ``theta`` (n, 3) rad under ``mext`` (n, 3) N·m with
        the moment arms ``arms`` (n, 13) m and the parameters ``params``."""
        AF, Aw = lifted_matrices(arms, params)
        return cls(theta, mext, arms, AF, Aw, AF * params.fmax, Aw * params.fmax[BETA_COLUMNS])

    @classmethod
    def of(cls, problem: Problem) -> PostureBlock:
        """The block of every posture of ``problem``, with the arms it keeps."""
        return cls.build(problem.theta, problem.mext, problem.moment_arms_m, problem.params)

    @classmethod
    def law(cls, theta, mext, params: Parameters) -> PostureBlock:
        """The block of the postures ``theta`` (rad) under ``mext`` (N·m) with the moment
        arms of the law of ``params`` (docs/model.md §4)."""
        theta = np.asarray(theta, dtype=float)
        return cls.build(theta, np.asarray(mext, dtype=float), moment_arms(theta, params), params)

    def rows(self, index) -> PostureBlock:
        """The postures ``index`` (an index array, a mask or a slice; an integer drops the
        posture axis) of the block."""
        return posture_rows(self, index)

    def repeated(self, m: int) -> PostureBlock:
        """A one-posture block (no posture axis) as m copies of itself (read-only views),
        e.g. one per node of a branch and bound."""
        return type(self)(*(np.broadcast_to(getattr(self, f.name), (m,) + np.shape(getattr(self, f.name)))
                            for f in fields(self)))
