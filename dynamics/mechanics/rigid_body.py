"""Rigid bodies: mass, centre of mass and inertia, and how a payload adds to a platform.

All SI: mass [kg], centre of mass [m] and inertia [kg m^2] about the centre of mass, both in
the body's own frame (for the Stewart platform: the end-effector frame X5).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


@dataclass(frozen=True, eq=False)
class RigidBody:
    """Mass [kg], centre of mass ``com`` (3,) [m] and inertia (3, 3) [kg m^2] about the centre of
    mass, expressed in the body frame."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "com", np.asarray(self.com, float).reshape(3))
        inertia = np.asarray(self.inertia, float).reshape(3, 3)
        object.__setattr__(self, "inertia", 0.5 * (inertia + inertia.T))
        if not self.mass > 0:
            raise ValueError(f"RigidBody.mass must be > 0, got {self.mass}")
        if np.min(np.linalg.eigvalsh(self.inertia)) < -1e-12:
            raise ValueError("RigidBody.inertia must be positive semi-definite")

    @staticmethod
    def box(mass: float, size: ArrayLike, com: ArrayLike = (0.0, 0.0, 0.0)) -> RigidBody:
        """Solid box of edge lengths ``size`` (3,) [m] centred at ``com``."""
        a, b, c = (float(v) for v in np.asarray(size, float).reshape(3))
        inertia = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
        return RigidBody(mass, np.asarray(com, float), inertia)

    def inertia_about(self, point: ArrayLike) -> np.ndarray:
        """Inertia about ``point`` (body frame) by the parallel-axis theorem."""
        d = self.com - np.asarray(point, float)
        return self.inertia + self.mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))

    def scaled(self, factor: float) -> RigidBody:
        """The same body with mass and inertia multiplied by ``factor`` (a model error)."""
        return RigidBody(self.mass * factor, self.com, self.inertia * factor)


def combine(*bodies: RigidBody) -> RigidBody:
    """One rigid body equivalent to several bodies fixed together (e.g. platform + payload)."""
    m = sum(b.mass for b in bodies)
    com = np.sum([b.mass * b.com for b in bodies], axis=0) / m
    inertia = np.sum([b.inertia_about(com) for b in bodies], axis=0)
    return RigidBody(m, com, inertia)
