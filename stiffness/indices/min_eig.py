"""The thesis's index: the least eigenvalue of K (thesis Eq. 56-58)."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from stiffness.indices.base import EigenvalueIndex

if TYPE_CHECKING:
    from dynamics.expr import Expr


class MinEigIndex(EigenvalueIndex):
    """Least eigenvalue of the 6x6 K (thesis Eq. 57).

    It mixes N/m with N m/rad (its value depends on the length unit); kept for fidelity with the
    thesis, labelled as its mixed-unit eigenvalue.
    """

    name = "min-eig"
    display_name = "least eigenvalue of K (thesis Eq. 57, mixed units)"
    unit = "N/m | N m/rad"

    def matrix(self, K: np.ndarray | Expr) -> np.ndarray | Expr:
        return K
