"""Numerical system-wide 6x6 Cartesian stiffness of the hybrid robot (thesis Eq. 37-55), batched
over configurations: :class:`StiffnessModel` evaluates the named Functions of the robot's
:class:`stiffness.symbolic.SymbolicModel`, built from the expressions of
:mod:`stiffness.expressions`.

Reference point and axes: K maps the small twist [d (3), theta (3)] of the tool centre point
(TCP), in global axes, to the wrench [f (3), m (3)] applied at the TCP: w = K [d; theta].
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from dynamics.batch import Batched
from dynamics.description import RobotDescription
from dynamics.spatial import rot_cols
from stiffness.foot import FootConstants
from stiffness.symbolic import SymbolicModel


@dataclass(frozen=True)
class StiffnessBatch:
    """Batched numerical results; leading dimension N configurations."""

    K: np.ndarray  # (N, 6, 6) system-wide stiffness at the TCP [N/m, N/rad, N m/rad]
    K_stewart: np.ndarray  # (N, 6, 6) Stewart only (serial part rigid)
    legs: np.ndarray  # (N, 6) leg lengths [m]
    k_hy: np.ndarray  # (N, 6) hydraulic leg stiffness [N/m]
    k_joint: np.ndarray  # (N, n) serial joint springs


class StiffnessModel:
    """Numerical system-wide stiffness of a robot, batched over configurations.

    Evaluates the named Functions of a :class:`stiffness.symbolic.SymbolicModel` (built here if
    not given). Not thread-safe (its batch maps are cached per size): one per thread.
    """

    def __init__(self, robot: RobotDescription, symbolic: SymbolicModel | None = None):
        self.robot = robot
        self.symbolic = symbolic if symbolic is not None else SymbolicModel(robot)
        self._batched = Batched(self.symbolic.compiled("stiffness"))
        self._K_only = Batched(self.symbolic.compiled("stiffness_K"))

    @property
    def foot(self) -> FootConstants:
        """The foot's constants of the symbolic model (stiffness.foot, thesis Eq. 18-29)."""
        return self.symbolic.foot

    def evaluate(self, q: ArrayLike, p_tool: ArrayLike, R_tool: ArrayLike) -> StiffnessBatch:
        """All quantities for serial joints q (N, n) and tool poses p (N, 3), R (N, 3, 3)."""
        Rv = rot_cols(R_tool)
        K, Ks, L, khy, kj = self._batched(q, p_tool, Rv)
        return StiffnessBatch(K=K, K_stewart=Ks, legs=L, k_hy=khy, k_joint=kj)

    def stiffness(self, q: ArrayLike, p_tool: ArrayLike, R_tool: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Only (K (N,6,6), legs (N,6)): the planner's hot path."""
        K, legs = self._K_only(q, p_tool, rot_cols(R_tool))
        return K, legs
