"""Serial-chain kinematics of the carriage, built from the robot description.

Two implementations of the same chain:
- :func:`build_model` / :func:`serial_fk` / :func:`serial_jacobian`: pinocchio (numeric, the
  reference), algorithms as free functions over Model and Data.
- :func:`serial_fk_casadi`: the same chain written with CasADi expressions, so that the
  planner's NLP gets exact derivatives (pinocchio's wheel here has no CasADi bindings). The two
  are tested against each other.

Frames: joint k's frame is placed in joint k-1's frame by (origin, rpy) at q = 0 and then moves
along/about its axis; the Stewart base frame X4 is a fixed frame on the last joint.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike
import pinocchio as pin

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
    data = sm.model.createData()
    return pin.computeFrameJacobian(sm.model, data, np.asarray(q, float), sm.base_frame_id,
                                    pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)


# ---------------------------------------------------------------------------------------------
# CasADi version
# ---------------------------------------------------------------------------------------------
def _rot_axis_casadi(axis: ArrayLike, angle: Expr) -> ca.DM | ca.SX | ca.MX:
    """Rodrigues rotation about a fixed unit axis by a symbolic angle."""
    k = ca.DM(np.asarray(axis, float))
    K = ca.skew(k)
    return ca.DM.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def serial_fk_casadi(robot: RobotDescription, q: Expr) -> tuple[Expr, Expr, list[Expr], list[Expr]]:
    """CasADi forward kinematics of the serial chain.

    Returns (R4, p4, axes, origins): the Stewart base frame's rotation (3x3) and position (3)
    in the global frame, and for each joint its world axis and world origin (lists of 3x1
    expressions), all as functions of q (an SX/MX vector of the n serial joints).
    """
    R = ca.DM.eye(3)
    p = ca.DM.zeros(3, 1)
    axes, origins = [], []
    for k, j in enumerate(robot.serial.joints):
        Rp = ca.DM(rpy_to_matrix(j.rpy))
        p = p + R @ ca.DM(np.asarray(j.origin, float))
        R = R @ Rp
        a = ca.DM(np.asarray(j.axis, float))
        axes.append(R @ a)
        origins.append(p)
        if j.type == "prismatic":
            p = p + R @ (a * q[k])
        else:
            R = R @ _rot_axis_casadi(j.axis, q[k])
    mount = robot.serial.stewart_base
    p4 = p + R @ ca.DM(np.asarray(mount.origin, float))
    R4 = R @ ca.DM(rpy_to_matrix(mount.rpy))
    return R4, p4, axes, origins
