"""One symbolic model of a robot, built once and shared by every numerical consumer.

In the manner of pinocchio's CasADi examples: the configuration is a set of named CasADi
symbols (``q`` serial joints [m, rad], ``p_tool`` [m], ``R_tool`` the tool rotation as 9
column-major entries), the expressions of the hybrid IK and of the system-wide stiffness are
built once over them (:func:`stiffness.model.stiffness_expressions`, thesis Eq. 36-55), and
the quantities are exposed as named ``casadi.Function`` objects with named inputs and outputs:

=================  ==================================================================
``stiffness``      (q, p_tool, R_tool) -> (K, K_stw, L, k_hy, k_joint)
``stiffness_K``    (q, p_tool, R_tool) -> (K, L): the planner's hot path
``legs``           (q, p_tool, R_tool) -> (L)
``legs_jacobian``  (q, p_tool, R_tool) -> (L, dL_dq)
``singularity``    (q, p_tool, R_tool) -> (det_ratio): det J_x (rotation columns scaled by the
                   platform radius) over its value at the nominal pose; 0 at a singularity
=================  ==================================================================

The evaluator (:class:`stiffness.model.StiffnessModel`), the planner's NLP and its Newton
continuation step, and the smoothing QP's leg Jacobian all take their expressions or Functions
from the same instance, so no consumer rebuilds the graph. A ``SymbolicModel`` is immutable
after construction; its Functions are created once (on first use) under a lock, so sharing one
instance between threads is safe. Building costs ~50 ms for the IWR.
"""
from __future__ import annotations

import threading

import casadi as ca
import numpy as np

from dynamics.description import RobotDescription
from dynamics.hybrid import stewart_singularity_measure_casadi
from dynamics.stewart import length_scale, nominal_pose, singularity_measure
from stiffness.foot import foot_constants
from stiffness.model import StiffnessExpressions, stiffness_expressions

INPUT_NAMES = ("q", "p_tool", "R_tool")
FUNCTION_OUTPUTS = {
    "stiffness": ("K", "K_stw", "L", "k_hy", "k_joint"),
    "stiffness_K": ("K", "L"),
    "legs": ("L",),
    "legs_jacobian": ("L", "dL_dq"),
    "singularity": ("det_ratio",),
}


class SymbolicModel:
    """CasADi symbols, expressions and named Functions of one robot description."""

    def __init__(self, robot: RobotDescription):
        self.robot = robot
        self.foot = foot_constants(robot.stewart.foot.bearing_house, robot.stewart.foot.ujoint)
        n = robot.n_serial
        self.q = ca.SX.sym("q", n)
        self.p_tool = ca.SX.sym("p_tool", 3)
        self.R_tool = ca.SX.sym("R_tool", 9)
        self.R = ca.reshape(self.R_tool, 3, 3)
        self.expr: StiffnessExpressions = stiffness_expressions(robot, self.foot, self.q, self.p_tool, self.R)
        st = robot.stewart
        nominal = float(singularity_measure(st.a, st.b, np.eye(3),
                                            nominal_pose(st.a, st.b, st.leg.length_min + st.leg.stroke / 2)))
        self.det_ratio = stewart_singularity_measure_casadi(self.expr.ik, length_scale(st.b)) / nominal
        self._functions: dict[str, ca.Function] = {}
        self._lock = threading.Lock()

    @property
    def inputs(self) -> list:
        """The input symbols [q, p_tool, R_tool] shared by every Function of this model."""
        return [self.q, self.p_tool, self.R_tool]

    def _outputs(self, name: str) -> list:
        e = self.expr
        table = {
            "stiffness": lambda: [e.K, e.K_stw, e.L, e.k_hy, e.k_joint],
            "stiffness_K": lambda: [e.K, e.L],
            "legs": lambda: [e.L],
            "legs_jacobian": lambda: [e.L, ca.jacobian(e.L, self.q)],
            "singularity": lambda: [self.det_ratio],
        }
        return table[name]()

    def compiled(self, name: str) -> ca.Function:
        """The named Function as compiled C from the on-disk cache when there (dynamics.casadi_cache),
        else the SX Function (same inputs, outputs and values)."""
        from dynamics.casadi_cache import shared_cache
        return shared_cache().function(self.function(name))

    def function(self, name: str) -> ca.Function:
        """The named Function (see the module docstring), created on first use."""
        if name not in FUNCTION_OUTPUTS:
            raise KeyError(f"no function {name!r}; available: {', '.join(FUNCTION_OUTPUTS)}")
        with self._lock:
            if name not in self._functions:
                self._functions[name] = ca.Function(name, self.inputs, self._outputs(name), list(INPUT_NAMES),
                                                    list(FUNCTION_OUTPUTS[name]))
            return self._functions[name]
