"""Deflection under the tool load: the effective stiffness |f| / |d| along the load."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from stiffness.indices.base import SmoothIndex

if TYPE_CHECKING:
    from dynamics.expr import Expr


def deflection(K: ArrayLike, wrench: ArrayLike) -> np.ndarray:
    """TCP translational deflection |d| [m] under the wrench: [d; theta] = K^-1 w."""
    u = np.linalg.solve(np.asarray(K, float), np.asarray(wrench, float)[..., None])[..., 0]
    return np.linalg.norm(u[..., :3], axis=-1)


def deflection_index(K: ArrayLike, wrench: ArrayLike) -> np.ndarray:
    """Effective stiffness along the load, |f| / |d| [N/m] (larger is stiffer)."""
    f = np.linalg.norm(np.asarray(wrench, float)[..., :3], axis=-1)
    return f / deflection(K, wrench)


class DeflectionIndex(SmoothIndex):
    """|f| / |d| [N/m] under the tool load along the tool axis; printed also as |d| [um]."""

    name = "deflection"
    display_name = "stiffness along the tool load |f|/|d|"
    unit = "N/m"
    uses_load = True

    def value(self, K: np.ndarray, wrench: np.ndarray | None = None) -> np.ndarray:
        if wrench is None:
            raise ValueError("the deflection index needs the tool wrench")
        return deflection_index(K, wrench)

    def nlp_objective(self, K: Expr, wrench: Expr) -> Expr:
        import casadi as ca
        u = ca.solve(K, wrench)
        return ca.sumsqr(u[:3])  # |d|^2 [m^2]

    def index_from_objective(self, objective: float, load: float) -> float:
        return load / float(np.sqrt(max(objective, 1e-300)))
