"""The extensor mechanism and the equilibrium matrix (docs/model.md §2-3, paper Eqs. 1-3, Table 1).

Forces in N in :data:`~relaxfinger.model.params.MUSCLES` order, β in
:data:`~relaxfinger.model.params.BETA_MUSCLES` order (EDC, LU, RI, UI), moment arms in m as
returned by :func:`~relaxfinger.model.geometry.moment_arms`, moments in N·m (flexing positive).
Equilibrium is ``M(θ, β) F + M_ext = 0``.
"""

from __future__ import annotations

import numpy as np

from .params import BETA_COLUMNS, DEFAULT, MOMENT_ARMS, Parameters

_I = {name: k for k, name in enumerate(MOMENT_ARMS)}
FDP, FDS, LU, RI, UI, EDC = range(6)
B_EDC, B_LU, B_RI, B_UI = range(4)


def band_tensions(force, beta, params: Parameters = DEFAULT):
    """Tensions (N) of the radial band, ulnar band, terminal extensor and extensor slip:
    ``(F_RB, F_UB, F_TE, F_ES)``, each of shape (...)."""
    F = np.asarray(force, dtype=float)
    b = np.asarray(beta, dtype=float)
    c_rb, c_ub = params.band_fractions
    rb = b[..., B_EDC] * F[..., EDC] + b[..., B_LU] * F[..., LU] + b[..., B_RI] * F[..., RI]
    ub = b[..., B_EDC] * F[..., EDC] + b[..., B_UI] * F[..., UI]
    te = c_rb * rb + c_ub * ub
    es = (1 - b[..., B_UI]) * F[..., UI] + (1 - b[..., B_LU]) * F[..., LU] + (1 - 2 * b[..., B_EDC]) * F[..., EDC]
    return rb, ub, te, es


def lifted_matrices(arms, params: Parameters = DEFAULT):
    """The lifted equilibrium matrices ``(A_F, A_w)``, shapes (..., 3, 6) and (..., 3, 4).

    With w = β ∘ F[BETA_INDEX] (w_j = β_j F_j), ``M(θ, β) F = A_F F + A_w w`` exactly: each
    β_j multiplies only its own muscle's force, so the bilinear extensor mechanism is
    linear in (F, w)."""
    r = np.asarray(arms, dtype=float)
    c_rb, c_ub = params.band_fractions
    te, es, rb, ub = (r[..., _I[n]] for n in ("TE/DIP", "ES/PIP", "RB/PIP", "UB/PIP"))
    shape = r.shape[:-1]
    AF = np.zeros(shape + (3, 6))
    Aw = np.zeros(shape + (3, 4))
    # DIP: the flexor FDP against the terminal extensor TE = c_rb RB + c_ub UB.
    AF[..., 0, FDP] = r[..., _I["FDP/DIP"]]
    Aw[..., 0, B_EDC] = -(c_rb + c_ub) * te
    Aw[..., 0, B_LU] = -c_rb * te
    Aw[..., 0, B_RI] = -c_rb * te
    Aw[..., 0, B_UI] = -c_ub * te
    # PIP: the flexors against the bands and the extensor slip ES.
    AF[..., 1, FDP] = r[..., _I["FDP/PIP"]]
    AF[..., 1, FDS] = r[..., _I["FDS/PIP"]]
    AF[..., 1, LU] = -es
    AF[..., 1, UI] = -es
    AF[..., 1, EDC] = -es
    Aw[..., 1, B_EDC] = 2 * es - rb - ub
    Aw[..., 1, B_LU] = es - rb
    Aw[..., 1, B_RI] = -rb
    Aw[..., 1, B_UI] = es - ub
    # MCP: no band; the intrinsics flex, EDC extends.
    AF[..., 2, FDP] = r[..., _I["FDP/MCP"]]
    AF[..., 2, FDS] = r[..., _I["FDS/MCP"]]
    AF[..., 2, LU] = r[..., _I["LU/MCP"]]
    AF[..., 2, RI] = r[..., _I["RI/MCP"]]
    AF[..., 2, UI] = r[..., _I["UI/MCP"]]
    AF[..., 2, EDC] = -r[..., _I["EDC/MCP"]]
    return AF, Aw


def extensor_matrix(arms, beta, params: Parameters = DEFAULT) -> np.ndarray:
    """The equilibrium matrix M(θ, β) of paper Table 1, shape (..., 3, 6) (rows DIP, PIP,
    MCP; columns FDP … EDC; entries in m)."""
    AF, Aw = lifted_matrices(arms, params)
    return equilibrium_matrix(AF, Aw, beta)


def equilibrium_matrix(AF, Aw, beta) -> np.ndarray:
    """M(β) = A_F + A_w β (each β_j scaling its own muscle's column) from the lifted
    matrices of :func:`lifted_matrices`, shape (..., 3, 6): :func:`extensor_matrix` for
    callers that hold (A_F, A_w) already."""
    b = np.asarray(beta, dtype=float)
    M = np.array(AF, dtype=float)
    M[..., BETA_COLUMNS] += Aw * b[..., None, :]
    return M


def muscle_moments(force, beta, arms, params: Parameters = DEFAULT) -> np.ndarray:
    """Joint moments (N·m) that the muscles make, ``M(θ, β) F``, shape (..., 3)."""
    return np.einsum("...jm,...m->...j", extensor_matrix(arms, beta, params), np.asarray(force, dtype=float))
