"""One symbolic model of a robot, built once and shared by every numerical consumer.

In the manner of pinocchio's CasADi examples: the configuration is a set of named CasADi
symbols (``q`` serial joints [m, rad], ``p_tool`` [m], ``R_tool`` the tool rotation as 9
column-major entries), the expressions of the hybrid IK and of the system-wide stiffness are
built once over them (:func:`stiffness.expressions.stiffness_expressions`, thesis Eq. 36-55), and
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
from the same instance, so no consumer rebuilds the graph.

Lazy graph: constructing a ``SymbolicModel`` builds nothing. The symbols and expressions (~50 ms
for the IWR, the singularity determinant alone ~16 ms) are created on first access to any of
them, and :meth:`SymbolicModel.compiled` asks the on-disk cache (dynamics.function_source) by
:attr:`SymbolicModel.key` -- the SHA-256 of the description's content (:func:`description_digest`),
the fingerprint of the source of :data:`SOURCE_PACKAGES` and the versions -- so a process that
finds every library compiled never builds a graph. A ``SymbolicModel`` is immutable once built;
the graph and its Functions are created once, under a lock, so sharing one instance between
threads is safe.
"""
from __future__ import annotations

import hashlib
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar, overload

import casadi as ca
import numpy as np

from dynamics.description import RobotDescription
from dynamics.hybrid import stewart_singularity_measure_casadi
from dynamics.stewart import length_scale, nominal_pose, singularity_measure
from stiffness.foot import FootConstants, foot_constants
from stiffness.expressions import StiffnessExpressions, stiffness_expressions

T = TypeVar("T")
INPUT_NAMES = ("q", "p_tool", "R_tool")
FUNCTION_OUTPUTS = {
    "stiffness": ("K", "K_stw", "L", "k_hy", "k_joint"),
    "stiffness_K": ("K", "L"),
    "legs": ("L",),
    "legs_jacobian": ("L", "dL_dq"),
    "singularity": ("det_ratio",),
}


SOURCE_PACKAGES = ("dynamics", "stiffness")  # the packages whose code builds this model's graphs


def description_digest(robot: RobotDescription) -> str:
    """SHA-256 of a robot description's content (its validated model as JSON): equal for equal
    descriptions however they were made (a file, a dict, a copy with changes), unlike the
    provenance hash of the file's text."""
    return hashlib.sha256(robot.model_dump_json().encode()).hexdigest()


@dataclass(frozen=True, eq=False)
class _Graph:
    """The symbols and expressions of a SymbolicModel (built together, on first need)."""

    q: ca.SX
    p_tool: ca.SX
    R_tool: ca.SX
    R: ca.SX
    expr: StiffnessExpressions


class _GraphPart(Generic[T]):
    """A read-only attribute of a SymbolicModel's graph (:class:`_Graph`), built on first access."""

    def __init__(self, doc: str):
        self.__doc__ = doc

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, model: None, owner: type | None = None) -> _GraphPart[T]: ...

    @overload
    def __get__(self, model: SymbolicModel, owner: type | None = None) -> T: ...

    def __get__(self, model: SymbolicModel | None, owner: type | None = None) -> T | _GraphPart[T]:
        return self if model is None else getattr(model._built(), self.name)


class SymbolicModel:
    """CasADi symbols, expressions and named Functions of one robot description (built lazily)."""

    q = _GraphPart[ca.SX]("Serial joints (n x 1) [m, rad].")
    p_tool = _GraphPart[ca.SX]("Tool position (3 x 1) [m].")
    R_tool = _GraphPart[ca.SX]("Tool rotation, 9 column-major entries.")
    R = _GraphPart[ca.SX]("Tool rotation as a 3 x 3 expression of R_tool.")
    expr = _GraphPart[StiffnessExpressions](
        "The stiffness expressions over (q, p_tool, R) (stiffness.expressions, thesis Eq. 36-55).")

    def __init__(self, robot: RobotDescription):
        self.robot = robot
        # built on first use, under the lock (_once): None until then
        self._graph: _Graph | None = None
        self._det_ratio: ca.SX | None = None
        self._foot: FootConstants | None = None
        self._key_box: tuple[str | None] | None = None  # (key,): the key itself may be None
        self._functions: dict[str, ca.Function] = {}
        self._lock = threading.RLock()

    def _once(self, attr: str, build: Callable[[], T]) -> T:
        """The attribute ``attr``, set to ``build()`` under the lock when it is still None."""
        with self._lock:
            if getattr(self, attr) is None:
                setattr(self, attr, build())
            return getattr(self, attr)

    @property
    def key(self) -> str | None:
        """Base key of this model's compiled Functions (dynamics.function_keys.model_key over
        the description's digest and the source of SOURCE_PACKAGES); None when the source cannot
        be fingerprinted (then nothing is cached)."""
        def build() -> tuple[str | None]:
            from dynamics.function_keys import model_key
            return (model_key("symbolic", "SymbolicModel", [description_digest(self.robot)], SOURCE_PACKAGES),)
        return self._once("_key_box", build)[0]

    @property
    def foot(self) -> FootConstants:
        """The foot's constants (stiffness.foot, thesis Eq. 18-29), computed on first use."""
        ft = self.robot.stewart.foot
        return self._once("_foot", lambda: foot_constants(ft.bearing_house, ft.ujoint))

    def _built(self) -> _Graph:
        def build() -> _Graph:
            q = ca.SX.sym("q", self.robot.n_serial)
            p_tool = ca.SX.sym("p_tool", 3)
            R_tool = ca.SX.sym("R_tool", 9)
            R = ca.reshape(R_tool, 3, 3)
            expr = stiffness_expressions(self.robot, self.foot, q, p_tool, R)
            return _Graph(q=q, p_tool=p_tool, R_tool=R_tool, R=R, expr=expr)
        return self._once("_graph", build)

    @property
    def det_ratio(self) -> ca.SX:
        """det J_x (rotation columns scaled by the platform radius) over its value at the nominal
        pose (dynamics.hybrid.stewart_singularity_measure_casadi); 0 at a singularity."""
        def build() -> ca.SX:
            st = self.robot.stewart
            nominal = float(singularity_measure(st.a, st.b, np.eye(3),
                                                nominal_pose(st.a, st.b, st.leg.length_min + st.leg.stroke / 2)))
            return stewart_singularity_measure_casadi(self.expr.ik, length_scale(st.b)) / nominal
        return self._once("_det_ratio", build)

    @property
    def inputs(self) -> list:
        """The input symbols [q, p_tool, R_tool] shared by every Function of this model."""
        g = self._built()
        return [g.q, g.p_tool, g.R_tool]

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
        """The named Function as compiled C from the on-disk cache when there (dynamics.function_source;
        the graph is not built then), else the SX Function (same inputs, outputs and values)."""
        if name not in FUNCTION_OUTPUTS:
            raise KeyError(f"no function {name!r}; available: {', '.join(FUNCTION_OUTPUTS)}")
        from dynamics.function_source import function_source
        cache = function_source()
        return cache.derived(name, self.key if cache.enabled else None, lambda: self.function(name))

    def function(self, name: str) -> ca.Function:
        """The named SX Function (see the module docstring), created on first use."""
        if name not in FUNCTION_OUTPUTS:
            raise KeyError(f"no function {name!r}; available: {', '.join(FUNCTION_OUTPUTS)}")
        with self._lock:
            if name not in self._functions:
                self._functions[name] = ca.Function(name, self.inputs, self._outputs(name), list(INPUT_NAMES),
                                                    list(FUNCTION_OUTPUTS[name]))
            return self._functions[name]
