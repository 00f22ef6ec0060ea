"""Translational stiffness: the least eigenvalue of the Schur complement of K's rotations."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from stiffness.indices.base import EigenvalueIndex

if TYPE_CHECKING:
    from dynamics.expr import Expr


def translational_stiffness(K: np.ndarray | Expr) -> np.ndarray | Expr:
    """Schur complement K_tt - K_tr K_rr^-1 K_rt [N/m]: (..., 3, 3) for an array, 3x3 for CasADi.

    Equal to the inverse of the translational block of the compliance C = K^-1: the stiffness
    of the TCP position with the rotations free (dimensionally consistent)."""
    if not type(K).__module__.startswith("casadi"):
        K = np.asarray(K, float)
        Ktt, Ktr, Krr = K[..., :3, :3], K[..., :3, 3:], K[..., 3:, 3:]
        return Ktt - Ktr @ np.linalg.solve(Krr, np.swapaxes(Ktr, -1, -2))
    import casadi as ca
    return K[:3, :3] - K[:3, 3:] @ ca.solve(K[3:, 3:], K[3:, :3])


class TranslationalIndex(EigenvalueIndex):
    """Least eigenvalue [N/m] of the translational Schur complement."""

    name = "translational"
    display_name = "least translational stiffness (Schur complement)"
    unit = "N/m"

    def matrix(self, K: np.ndarray | Expr) -> np.ndarray | Expr:
        return translational_stiffness(K)
