"""The stiffness-index interface: one class per index, each in its own module.

An index maps the 6x6 Cartesian stiffness K at the TCP (and, for some, the tool wrench) to one
number, "larger is stiffer". Each class gives:

- ``name`` (the CLI/HTTP value), ``display_name``, ``unit`` (for printing and plot axes) and
  ``uses_load`` (whether the tool load changes it);
- ``value(K, wrench)``: the numeric index, batched over leading dimensions (numpy);
- its CasADi form for the NLP, in one of two shapes (the planner's NLP picks the formulation by
  the class's base, never by name):
  * :class:`EigenvalueIndex` -- the index is the least eigenvalue of a symmetric matrix M(K)
    (``matrix``), which the NLP maximises through the epigraph K/k_ref - t I = L L^T;
  * :class:`SmoothIndex` -- the index is a smooth function of K; ``nlp_objective`` gives the
    quantity the NLP minimises and ``index_from_objective`` turns its optimum back into the index.

A new index is one new module with one subclass, listed in ``stiffness/indices/__init__.py``.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from dynamics.expr import Expr

DEFAULT_TOOL_LOAD = 5000.0  # N along the tool axis, as in the thesis's numerical example


def tool_wrench(R_tool: ArrayLike, load: float = DEFAULT_TOOL_LOAD) -> np.ndarray:
    """Wrench (..., 6) at the TCP: a force of ``load`` N along the tool axis pressing the tool
    back into the robot (-z of the tool frame, as a workpiece reacts on a pressed tool;
    thesis section 3.2.3), no moment. The model is linear, so only the sign depends on this."""
    R = np.asarray(R_tool, float)
    w = np.zeros(R.shape[:-2] + (6,))
    w[..., :3] = -load * R[..., :, 2]
    return w


def tool_wrench_casadi(R_tool: Expr, load: float) -> Expr:
    """CasADi form of :func:`tool_wrench` for one 3x3 rotation."""
    import casadi as ca
    return ca.vertcat(-load * R_tool[:, 2], ca.DM.zeros(3, 1))


class StiffnessIndex(ABC):
    """Base of every stiffness index (see the module docstring)."""

    name: ClassVar[str]
    display_name: ClassVar[str]
    unit: ClassVar[str]
    uses_load: ClassVar[bool] = False

    @abstractmethod
    def value(self, K: np.ndarray, wrench: np.ndarray | None = None) -> np.ndarray:
        """Index of K (..., 6, 6) [its unit]; ``wrench`` (..., 6) when ``uses_load``."""

    def label(self) -> str:
        """'display name [unit]' for printing and plot axes."""
        return f"{self.display_name} [{self.unit}]"

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other)

    def __hash__(self) -> int:
        return hash(type(self))


class EigenvalueIndex(StiffnessIndex):
    """An index that is the least eigenvalue of a symmetric matrix M(K)."""

    @abstractmethod
    def matrix(self, K: np.ndarray | Expr) -> np.ndarray | Expr:
        """M(K): numpy (..., m, m) for an array K, or a CasADi m x m expression for a CasADi K."""

    def value(self, K: np.ndarray, wrench: np.ndarray | None = None) -> np.ndarray:
        return np.linalg.eigvalsh(self.matrix(np.asarray(K, float)))[..., 0]


class SmoothIndex(StiffnessIndex):
    """An index that is a smooth function of K (and the wrench); the NLP minimises
    ``nlp_objective`` and converts its optimum with ``index_from_objective``."""

    @abstractmethod
    def nlp_objective(self, K: Expr, wrench: Expr) -> Expr:
        """CasADi expression minimised by the NLP (a positive quantity, e.g. |d|^2)."""

    @abstractmethod
    def index_from_objective(self, objective: float, load: float) -> float:
        """The index value from the NLP objective at the optimum."""
