"""The common controller interface.

A controller runs once per control period T (default 2 ms): it reads the sampled measurements
and the reference of that sample, updates its own discrete state and returns the six valve
commands (fractions of the rated current, positive = extend), which the simulation saturates
to [-1, 1] and holds over the period (zero-order hold).

Controllers are written with CasADi operations so the simulation can put them inside its
compiled loop: ``law`` receives CasADi vectors and returns CasADi expressions.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from dynamics.hydraulics import HydraulicCylinder, ServoValve, Supply
from dynamics.mechanics.stewart_dynamics import StewartModel

if TYPE_CHECKING:
    from dynamics.expr import ArrayOrExpr, Expr

# Layout of the sampled measurement vector (``Measurement.pack``) and of the reference vector.
MEAS_SIZES = (("l", 6), ("ld", 6), ("p1", 6), ("p2", 6), ("w_env", 6), ("w_tool", 6))
REF_SIZES = (("l", 6), ("ld", 6), ("ldd", 6), ("R", 9), ("p", 3), ("xd", 6), ("xdd", 6), ("g", 3), ("t", 1))


def _offsets(sizes):
    out, k = {}, 0
    for name, n in sizes:
        out[name] = (k, k + n)
        k += n
    return out, k


MEAS_INDEX, MEAS_N = _offsets(MEAS_SIZES)
REF_INDEX, REF_N = _offsets(REF_SIZES)


class _View:
    """Named slices of a packed CasADi (or numpy) vector."""

    def __init__(self, vec, index):
        self._v = vec
        self._i = index

    def __getattr__(self, name):
        i = object.__getattribute__(self, "_i")
        if name not in i:
            raise AttributeError(name)
        a, b = i[name]
        v = object.__getattribute__(self, "_v")[a:b]
        return ca.reshape(v, 3, 3) if name == "R" else v


def measurement_view(vec: ArrayOrExpr) -> _View:
    """Fields: l, ld [m, m/s] leg lengths and rates; p1, p2 [Pa] chamber pressures; w_env, w_tool
    (6,) [N, N m] measured environment and tool wrenches about the X5 origin, X4 axes."""
    return _View(vec, MEAS_INDEX)


def reference_view(vec: ArrayOrExpr) -> _View:
    """Fields: l, ld, ldd desired legs; R (3x3), p (3,) desired platform pose in X4; xd, xdd its
    twist and twist rate; g (3,) gravity in X4 axes; t (1,) [s] the sample time."""
    return _View(vec, REF_INDEX)


@dataclass(frozen=True, eq=False)
class ControlContext:
    """What a controller knows of the plant: its (possibly wrong) model of the platform, of the
    legs' cylinders, valves and supply, the leg length at zero stroke and the control period."""

    model: StewartModel
    cylinder: HydraulicCylinder
    valve: ServoValve
    supply: Supply
    length_min: float
    period: float = 0.002
    tool_rotation: np.ndarray = None  # tool frame in X5 (3x3); None = identity

    @property
    def R_tool(self) -> np.ndarray:
        return np.eye(3) if self.tool_rotation is None else np.asarray(self.tool_rotation, float)


class Controller(ABC):
    """Base class: ``n_state``, ``initial_state`` and ``law`` (see module doc)."""

    name = "controller"

    def n_state(self) -> int:
        return 0

    def initial_state(self, ctx: ControlContext, ref0: np.ndarray, meas0: np.ndarray) -> np.ndarray:
        return np.zeros(self.n_state())

    @abstractmethod
    def law(self, ctx: ControlContext, z: Expr, meas: Expr, ref: Expr) -> tuple[Expr, Expr]:
        """(u (6,), z_next) from the controller state z, the packed measurement and reference."""

    def gain_vector(self, ctx: ControlContext) -> np.ndarray | None:
        """The controller's numbers that depend on the trajectory (gain rules at its first sample)
        for the plant context ``ctx``, as one vector, for a closed loop that takes them as an input
        (dynamics.simulate: its compiled library then serves every trajectory); None: not offered
        (the loop is built with them as constants, the controller on the virtual machine)."""
        return None

    def with_gain_vector(self, g: Expr) -> Controller:
        """A copy whose ``law`` reads the numbers of :meth:`gain_vector` from the vector ``g`` (same
        layout, e.g. a CasADi symbol); the same law otherwise, the same operations. Only for a
        controller whose :meth:`gain_vector` is not None: calling it on another is a programming error."""
        raise TypeError(f"controller {self.name!r} offers no gains vector (gain_vector() is None): "
                        "build its loop with the gains as constants")
