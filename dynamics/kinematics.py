"""Serial-chain kinematics of the carriage, built from the robot description.

One forward kinematics, written once as CasADi operations (:func:`serial_chain_function`, an SX
Function of the joints), evaluated for CasADi (:func:`serial_fk_casadi`: the Function called on
SX/MX joints, so the planner's NLP gets exact derivatives; pinocchio's wheel here has no CasADi
bindings) and for numpy (:func:`serial_fk_cols`, :func:`chain_frame_cols`: the same Function
mapped over many configurations, dynamics.batch.Batched) -- one model for many scalar types, as
pinocchio keeps one model templated on the scalar.

The reference it is tested against (to 1e-12, tests/test_kinematics.py): pinocchio,
:func:`build_model` / :func:`serial_fk` / :func:`serial_jacobian`, algorithms as free functions
over Model and Data. pinocchio is imported by these functions only (about 0.2 s), so that
planning, which does not need it, does not import it.

Frames: joint k's frame is placed in joint k-1's frame by (origin, rpy) at q = 0 and then moves
along/about its axis; the Stewart base frame X4 is a fixed frame on the last joint.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import product
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    import pinocchio as pin

from dynamics.batch import Batched
from dynamics.description import RobotDescription
from dynamics.expr import Expr
from dynamics.spatial import rpy_to_matrix

BASE_FRAME = "stewart_base"


@dataclass(frozen=True)
class SerialModel:
    """A pinocchio model of the serial chain and the id of the Stewart base frame."""

    model: pin.Model
    base_frame_id: int
    joint_ids: tuple[int, ...]


def _joint_model(jtype: str, axis: ArrayLike) -> pin.JointModel:
    import pinocchio as pin
    axis = np.asarray(axis, dtype=float)
    aligned = {0: "X", 1: "Y", 2: "Z"}
    k = int(np.argmax(np.abs(axis)))
    if np.isclose(abs(axis[k]), 1.0) and axis[k] > 0:
        return getattr(pin, f"JointModel{'P' if jtype == 'prismatic' else 'R'}{aligned[k]}")()
    if jtype == "prismatic":
        return pin.JointModelPrismaticUnaligned(axis)
    return pin.JointModelRevoluteUnaligned(axis)


def build_model(robot: RobotDescription) -> SerialModel:
    """Build the pinocchio model of the serial chain (joints in description order)."""
    import pinocchio as pin
    model = pin.Model()
    model.name = robot.name
    parent = 0
    ids = []
    for j in robot.serial.joints:
        placement = pin.SE3(rpy_to_matrix(j.rpy), np.asarray(j.origin, dtype=float))
        jid = model.addJoint(parent, _joint_model(j.type, j.axis), placement, j.name,
                             max_effort=np.array([1e9]), max_velocity=np.array([j.vmax]),
                             min_config=np.array([j.lower]), max_config=np.array([j.upper]))
        # Inertia is irrelevant to kinematics and stiffness; a unit body keeps pinocchio happy.
        model.appendBodyToJoint(jid, pin.Inertia.FromSphere(1.0, 0.1), pin.SE3.Identity())
        ids.append(jid)
        parent = jid
    mount = robot.serial.stewart_base
    fid = model.addFrame(pin.Frame(BASE_FRAME, parent, 0,
                                   pin.SE3(rpy_to_matrix(mount.rpy), np.asarray(mount.origin, float)),
                                   pin.FrameType.OP_FRAME))
    return SerialModel(model=model, base_frame_id=fid, joint_ids=tuple(ids))


def serial_fk(sm: SerialModel, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Pose of the Stewart base frame X4 in the global frame: (R (...,3,3), p (...,3)).

    ``q`` (..., n) serial joints [m, rad]; loops over the batch (pinocchio is per-configuration).
    """
    import pinocchio as pin
    q = np.asarray(q, dtype=float)
    flat = q.reshape(-1, q.shape[-1])
    data = sm.model.createData()
    R = np.empty((len(flat), 3, 3))
    p = np.empty((len(flat), 3))
    for k, qk in enumerate(flat):
        pin.forwardKinematics(sm.model, data, qk)
        M = pin.updateFramePlacement(sm.model, data, sm.base_frame_id)
        R[k], p[k] = M.rotation, M.translation
    return R.reshape(q.shape[:-1] + (3, 3)), p.reshape(q.shape[:-1] + (3,))


def serial_jacobian(sm: SerialModel, q: ArrayLike) -> np.ndarray:
    """6xn frame Jacobian of X4, LOCAL_WORLD_ALIGNED: [v of X4's origin; omega], global axes."""
    import pinocchio as pin
    data = sm.model.createData()
    return pin.computeFrameJacobian(sm.model, data, np.asarray(q, float), sm.base_frame_id,
                                    pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)


# ---------------------------------------------------------------------------------------------
# The one forward kinematics: a CasADi Function, evaluated symbolically or on numpy arrays
# ---------------------------------------------------------------------------------------------
def _rot_axis_casadi(axis: ArrayLike, angle: ca.SX) -> ca.SX:
    """Rodrigues rotation about a fixed unit axis by a symbolic angle,
    R(u, q) = I + sin q [u]x + (1 - cos q) [u]x^2."""
    K = ca.DM(ca.skew(ca.DM(np.asarray(axis, float))))
    return ca.SX.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def _chain_expressions(robot: RobotDescription, q: ca.SX, mount: bool) -> tuple[ca.SX, ca.SX, list, list]:
    """The chain's frame (R, p) at its end (X4 with ``mount``, else the last joint's frame) and
    each joint's world axis and origin, as SX expressions of the joints q."""
    R = ca.SX.eye(3)
    p = ca.SX.zeros(3, 1)
    axes, origins = [], []
    for k, j in enumerate(robot.serial.joints):
        p = p + R @ ca.DM(np.asarray(j.origin, float))
        R = R @ ca.DM(rpy_to_matrix(j.rpy))
        a = ca.DM(np.asarray(j.axis, float))
        axes.append(R @ a)
        origins.append(p)
        if j.type == "prismatic":
            p = p + R @ (a * q[k])
        else:
            R = R @ _rot_axis_casadi(j.axis, q[k])
    if mount:
        m_ = robot.serial.stewart_base
        p = p + R @ ca.DM(np.asarray(m_.origin, float))
        R = R @ ca.DM(rpy_to_matrix(m_.rpy))
    return R, p, axes, origins


_CHAINS: dict = {}  # (id(robot), mount) -> (robot, Function, Batched | None): one per description


def serial_chain_function(robot: RobotDescription, mount: bool = True) -> ca.Function:
    """The serial forward kinematics as one SX Function ``serial_fk(q) -> (R (3x3), p (3),
    axes (3 x n), origins (3 x n))``: the frame at the chain's end in the global frame (X4 with
    ``mount``, else the last joint's frame before the fixed Stewart mount) and each joint's world
    axis and origin. Joint k is placed by (origin, rpy) in frame k-1, then moves along its axis
    by q_k (prismatic) or rotates about it by q_k (revolute, Rodrigues). Built once per
    description and kept."""
    key = (id(robot), bool(mount))
    hit = _CHAINS.get(key)
    if hit is not None and hit[0] is robot:
        return hit[1]
    q = ca.SX.sym("q", robot.n_serial)
    R, p, axes, origins = _chain_expressions(robot, q, mount)
    f = ca.Function("serial_fk", [q], [R, p, ca.horzcat(*axes), ca.horzcat(*origins)],
                    ["q"], ["R", "p", "axes", "origins"])
    if len(_CHAINS) > 64:
        _CHAINS.clear()
    _CHAINS[key] = (robot, f, None)  # keeps robot alive, so its id is not reused while cached
    return f


def _pose_batch(robot: RobotDescription, mount: bool) -> Batched:
    """:func:`serial_chain_function`'s pose (R as 9 row-major entries, p) mapped over numpy rows."""
    key = (id(robot), bool(mount))
    f = serial_chain_function(robot, mount)
    robot_, f_, batch = _CHAINS[key]
    if batch is None:
        q = ca.SX.sym("q", robot.n_serial)
        R, p, _, _ = f(q)
        batch = Batched(ca.Function("serial_pose", [q], [ca.reshape(R.T, 9, 1), p]), chunk=4096)
        _CHAINS[key] = (robot_, f_, batch)
    return batch


def serial_fk_casadi(robot: RobotDescription, q: Expr) -> tuple[Expr, Expr, list[Expr], list[Expr]]:
    """CasADi forward kinematics of the serial chain: :func:`serial_chain_function` called on q
    (an SX/MX vector of the n serial joints; SX gives the expressions themselves).

    Returns (R4, p4, axes, origins): the Stewart base frame's rotation (3x3) and position (3)
    in the global frame, and for each joint its world axis and world origin (lists of 3x1
    expressions).
    """
    R4, p4, axes, origins = serial_chain_function(robot)(q)
    n = robot.n_serial
    return R4, p4, [axes[:, k] for k in range(n)], [origins[:, k] for k in range(n)]


def serial_fk_cols(robot: RobotDescription, q: ArrayLike, *, mount: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Pose of the Stewart base frame X4 in the global frame for many configurations at once:
    (R4 (9, m) row-major entries R_rc at 3 r + c, p4 (3, m) [m]) from the serial joints q (m, n):
    :func:`serial_chain_function` evaluated numerically over the rows. With ``mount=False`` the
    pose of the last joint's frame instead (X4 without the fixed Stewart mount,
    ``robot.serial.stewart_base``)."""
    q = np.atleast_2d(np.asarray(q, float))
    R9, p3 = _pose_batch(robot, mount)(q)
    return np.ascontiguousarray(R9.T), np.ascontiguousarray(p3.T)


def chain_frame_cols(robot: RobotDescription, q: ArrayLike, R_rel: np.ndarray, p_rel: np.ndarray,
                     R_out: np.ndarray, p_out: np.ndarray, *, mount: bool = False) -> None:
    """Global pose of a frame given relative to the end of the serial chain, for many
    configurations: (R, p) = (R_c R_rel, p_c + R_c p_rel) with (R_c, p_c) of
    :func:`serial_fk_cols` (``mount`` as there), written into R_out (9, m) and p_out (3, m);
    R_rel (9, m), p_rel (3, m) as columns (row-major rotation entries)."""
    Rc, pc = serial_fk_cols(robot, q, mount=mount)
    for r in range(3):
        for c in range(3):
            R_out[3 * r + c] = Rc[3 * r] * R_rel[c] + Rc[3 * r + 1] * R_rel[3 + c] + Rc[3 * r + 2] * R_rel[6 + c]
        p_out[r] = pc[r] + Rc[3 * r] * p_rel[0] + Rc[3 * r + 1] * p_rel[1] + Rc[3 * r + 2] * p_rel[2]


def reach_radius(robot: RobotDescription) -> tuple[np.ndarray, float]:
    """(centre [m], radius [m]) of a ball that contains every tool position the robot can take:
    the serial chain's base-frame origins over the corners of the joint ranges, plus the
    longest leg, the platform radius and the tool offset (a coarse bound for input checks)."""
    pts = serial_fk_cols(robot, np.array(list(product(*zip(robot.lower, robot.upper)))))[1].T
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    arm = robot.stewart.leg.length_max + float(np.max(np.linalg.norm(robot.stewart.b, axis=1))) \
        + float(np.linalg.norm(robot.tool.origin))
    return centre, float(np.max(np.linalg.norm(pts - centre, axis=1)) + arm)
