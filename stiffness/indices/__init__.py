"""Stiffness performance indices of the 6x6 Cartesian stiffness K (one class per module).

- ``min-eig`` (:class:`MinEigIndex`): the thesis's least eigenvalue of K (Eq. 56-58).
- ``translational`` (:class:`TranslationalIndex`): least eigenvalue [N/m] of the translational
  Schur complement K_tt - K_tr K_rr^-1 K_rt.
- ``deflection`` (:class:`DeflectionIndex`): |f| / |d| [N/m] under the tool load.
All are "larger is stiffer". :func:`get_index` resolves a name; a new index is a new module
with one :class:`StiffnessIndex` subclass added to ``INDICES`` below.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from dynamics.errors import InputError
from stiffness.indices.base import (DEFAULT_TOOL_LOAD, EigenvalueIndex, SmoothIndex, StiffnessIndex, tool_wrench,
                                    tool_wrench_casadi)
from stiffness.indices.deflection import DeflectionIndex, deflection, deflection_index
from stiffness.indices.min_eig import MinEigIndex
from stiffness.indices.translational import TranslationalIndex, translational_stiffness

INDICES: dict[str, type[StiffnessIndex]] = {c.name: c for c in (MinEigIndex, TranslationalIndex, DeflectionIndex)}
INDEX_NAMES = tuple(INDICES)


def get_index(index: str | StiffnessIndex, field: str = "index") -> StiffnessIndex:
    """The index object for a name (or the object itself); InputError names the allowed ones."""
    if isinstance(index, StiffnessIndex):
        return index
    try:
        return INDICES[index]()
    except (KeyError, TypeError):
        raise InputError(f"{field}: {index!r} is not an index; allowed: {', '.join(INDEX_NAMES)}",
                         field=field) from None


def eigenvalues(K: ArrayLike) -> np.ndarray:
    """Ascending eigenvalues (..., 6) of symmetric K (..., 6, 6) (thesis Eq. 56)."""
    return np.linalg.eigvalsh(np.asarray(K, float))


def min_eig(K: ArrayLike) -> np.ndarray:
    """Least eigenvalue of K (thesis Eq. 57)."""
    return MinEigIndex().value(np.asarray(K, float))


def translational(K: ArrayLike) -> np.ndarray:
    """Least eigenvalue [N/m] of the translational Schur complement."""
    return TranslationalIndex().value(np.asarray(K, float))


__all__ = ["DEFAULT_TOOL_LOAD", "INDICES", "INDEX_NAMES", "StiffnessIndex", "EigenvalueIndex", "SmoothIndex",
           "MinEigIndex", "TranslationalIndex", "DeflectionIndex", "get_index", "tool_wrench", "tool_wrench_casadi",
           "eigenvalues", "min_eig", "translational", "translational_stiffness", "deflection", "deflection_index"]
