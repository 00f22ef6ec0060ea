"""Serial-chain kinematics of the carriage, built from the robot description.

Three implementations of the same chain:
- :func:`build_model` / :func:`serial_fk` / :func:`serial_jacobian`: pinocchio (numeric, the
  reference), algorithms as free functions over Model and Data. pinocchio is imported by these
  functions only (about 0.2 s), so that planning, which does not need it, does not import it.
- :func:`serial_fk_casadi`: the same chain written with CasADi expressions, so that the
  planner's NLP gets exact derivatives (pinocchio's wheel here has no CasADi bindings).
- :func:`serial_fk_cols`: numpy, vectorised over many configurations (component-first arrays),
  for the forward kinematics of whole sampled trajectories.
All three are tested against each other.

Frames: joint k's frame is placed in joint k-1's frame by (origin, rpy) at q = 0 and then moves
along/about its axis; the Stewart base frame X4 is a fixed frame on the last joint.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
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


# ---------------------------------------------------------------------------------------------
# numpy version, vectorised over configurations
# ---------------------------------------------------------------------------------------------
Entry = "float | np.ndarray"  # a constant, or one value per configuration (m,)


def _mul(x: Entry, y: Entry) -> Entry:
    """x * y for entries that are constants or (m,) arrays, skipping products by 0 and 1."""
    if isinstance(x, float) and isinstance(y, float):
        return x * y
    if isinstance(x, float) or isinstance(y, float):
        w, v = (x, y) if isinstance(x, float) else (y, x)
        return 0.0 if w == 0.0 else v if w == 1.0 else -v if w == -1.0 else v * w
    return x * y


def _sum(terms: list[Entry]) -> Entry:
    """Sum of entries (constants or (m,) arrays), skipping zeros."""
    out: Entry = 0.0
    for t in terms:
        if isinstance(t, float) and t == 0.0:
            continue
        out = t if isinstance(out, float) and out == 0.0 else out + t
    return out


def _matmul(A: list[list[Entry]], B: list[list[Entry]]) -> list[list[Entry]]:
    """3x3 product of matrices of entries."""
    return [[_sum([_mul(A[r][k], B[k][c]) for k in range(3)]) for c in range(3)] for r in range(3)]


def _matvec(A: list[list[Entry]], v: list[Entry]) -> list[Entry]:
    return [_sum([_mul(A[r][k], v[k]) for k in range(3)]) for r in range(3)]


def _const(M: ArrayLike) -> list:
    return [[float(x) for x in row] for row in np.asarray(M, float)] if np.ndim(M) == 2 else [float(x) for x in M]


def _axis_rotation(u: ArrayLike, c: np.ndarray, s: np.ndarray) -> list[list[Entry]]:
    """Rotation about the unit axis u by angles with cosines c and sines s (m,):
    R = c I + s [u]x + (1 - c) u u^T (Rodrigues); for u = +-e_k the familiar R_x, R_y, R_z."""
    u = [float(x) for x in u]
    k = next((i for i in range(3) if abs(u[i]) == 1.0), None)
    if k is not None:
        R: list[list[Entry]] = [[0.0] * 3 for _ in range(3)]
        i, j = (k + 1) % 3, (k + 2) % 3
        R[k][k], R[i][i], R[j][j] = 1.0, c, c
        R[j][i], R[i][j] = _mul(u[k], s), _mul(-u[k], s)
        return R
    omc = 1.0 - c
    sk = [[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]]
    return [[_sum([c if i == j else 0.0, _mul(sk[i][j], s), _mul(u[i] * u[j], omc)]) for j in range(3)]
            for i in range(3)]


def _cos_sin(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cos q, sin q) by the half-angle tangent t = tan(q / 2): cos q = (1 - t^2) / (1 + t^2),
    sin q = 2 t / (1 + t^2). numpy's tan is vectorised and here about 6x faster than its sin and
    cos together; the results differ from them by at most 1 ulp (2.2e-16 over [-7, 7] rad)."""
    t = np.tan(0.5 * q)
    t2 = t * t
    d = 1.0 / (1.0 + t2)
    np.subtract(1.0, t2, out=t2)
    t2 *= d
    d *= t
    d *= 2.0
    return t2, d


def _chain_steps(robot: RobotDescription, mount: bool) -> list[tuple]:
    """The chain as steps over constants (Python floats): ("place", origin, R) for a fixed
    placement, ("prismatic" | "revolute", joint index, axis) for a joint's motion."""
    steps: list[tuple] = []
    for k, j in enumerate(robot.serial.joints):
        steps.append(("place", _const(j.origin), _const(rpy_to_matrix(j.rpy))))
        steps.append((j.type, k, [float(x) for x in j.axis]))
    if mount:
        m_ = robot.serial.stewart_base
        steps.append(("place", _const(m_.origin), _const(rpy_to_matrix(m_.rpy))))
    return steps


def _serial_entries(steps: list[tuple], q: np.ndarray) -> tuple[list[list[Entry]], list[Entry]]:
    """(R, p) of :func:`serial_fk_cols` as 3x3 / 3 lists of entries (constants or (m,) arrays)."""
    R: list[list[Entry]] = _const(np.eye(3))
    p: list[Entry] = [0.0, 0.0, 0.0]
    for kind, x, y in steps:
        if kind == "place":
            p = [_sum([pi, oi]) for pi, oi in zip(p, _matvec(R, x))]
            R = _matmul(R, y)
        elif kind == "prismatic":
            p = [_sum([pi, _mul(ai, q[:, x])]) for pi, ai in zip(p, _matvec(R, y))]
        else:
            R = _matmul(R, _axis_rotation(y, *_cos_sin(q[:, x])))
    return R, p


def serial_fk_cols(robot: RobotDescription, q: ArrayLike, *, mount: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Pose of the Stewart base frame X4 in the global frame for many configurations at once:
    (R4 (9, m) row-major entries R_rc at 3 r + c, p4 (3, m) [m]) from the serial joints q (m, n).
    With ``mount=False`` the pose of the last joint's frame instead (X4 without the fixed
    Stewart mount, ``robot.serial.stewart_base``).

    The chain of :func:`serial_fk_casadi`: joint k is placed by (origin, rpy) in frame k-1, then
    moves along its axis by q_k (prismatic) or rotates about it by q_k (revolute, Rodrigues
    R(u, q) = cos q I + sin q [u]x + (1 - cos q) u u^T). Entries are carried as constants until
    a joint makes them vary, so the products skip what the fixed frames make zero.
    """
    q = np.atleast_2d(np.asarray(q, float))
    m = q.shape[0]
    R, p = _serial_entries(_chain_steps(robot, mount), q)
    R9 = np.empty((9, m))
    for r in range(3):
        for c in range(3):
            R9[3 * r + c] = R[r][c]
    p3 = np.empty((3, m))
    for r in range(3):
        p3[r] = p[r]
    return R9, p3


def _accumulate(out: np.ndarray, terms: list[tuple[Entry, np.ndarray]], tmp: np.ndarray) -> None:
    """out = sum of w * x over (w, x) in terms (w a constant or (m,) array), zeros skipped."""
    first = True
    for w, x in terms:
        if isinstance(w, float) and w == 0.0:
            continue
        if first:
            np.multiply(x, w, out=out) if not (isinstance(w, float) and w == 1.0) else np.copyto(out, x)
            first = False
        else:
            out += np.multiply(x, w, out=tmp)
    if first:
        out.fill(0.0)


def chain_frame_cols(robot: RobotDescription, q: ArrayLike, R_rel: np.ndarray, p_rel: np.ndarray,
                     R_out: np.ndarray, p_out: np.ndarray, *, mount: bool = False, chunk: int = 8192) -> None:
    """Global pose of a frame given relative to the end of the serial chain, for many
    configurations: (R, p) = (R_c R_rel, p_c + R_c p_rel) with (R_c, p_c) of
    :func:`serial_fk_cols` (``mount`` as there), written into R_out (9, m) and p_out (3, m);
    R_rel (9, m), p_rel (3, m) as columns (row-major rotation entries). Works on ``chunk``
    configurations at a time (cache-sized intermediates)."""
    q = np.atleast_2d(np.asarray(q, float))
    steps = _chain_steps(robot, mount)
    m = q.shape[0]
    tmp = np.empty(min(chunk, m))
    for k0 in range(0, m, chunk):
        sl = slice(k0, min(k0 + chunk, m))
        R, p = _serial_entries(steps, q[sl])
        t = tmp[:sl.stop - sl.start]
        for r in range(3):
            for c in range(3):
                _accumulate(R_out[3 * r + c, sl], [(R[r][k], R_rel[3 * k + c, sl]) for k in range(3)], t)
            _accumulate(p_out[r, sl], [(R[r][k], p_rel[k, sl]) for k in range(3)], t)
            if not (isinstance(p[r], float) and p[r] == 0.0):
                p_out[r, sl] += p[r]
