"""Rigid-body dynamics of a Stewart platform, in platform and in leg coordinates.

Seed 001 Eq. 1-5 with Appendix A and D, written once with CasADi operations (the functions take
floats / numpy arrays, which CasADi turns into DM, or SX/MX expressions).

Coordinates. The platform pose is (R, p): the end-effector frame X5 in the Stewart base frame X4.
The generalised velocity is the twist xdot = [v; w] (6,): v [m/s] the velocity of the origin of
X5, w [rad/s] the angular velocity, both in X4 axes. CHOICE: seed 001 Eq. 1 uses Euler-angle
rates and its Appendix D is garbled in the seed text (G carries m g in its 4th, rotational,
entry); the twist form used here is the same physics, singularity free, and the leg Jacobian is
the one of dynamics.stewart (Eq. 39-40 of the thesis): ldot = J xdot with rows [s_i^T, ((R b_i) x
s_i)^T] (seed 001 Eq. A1).

Newton-Euler about the origin of X5 (centre of mass c = R com away from it), X4 axes:
    M(R) xddot + h(R, w) = J^T F + w_g + w_ext                                (seed 001 Eq. 1-2)
    M = [[m I, -m [c]x], [m [c]x, I_c - m [c]x [c]x]],   I_c = R I_com R^T
    h = [m w x (w x c); w x (I_c w) + m c x (w x (w x c))]
    w_g = [m g; c x m g]   (g (3,) gravity in X4 axes: any base orientation, e.g. the IWR's a4)
Leg masses are neglected, as in seed 001 section 4 (ASSUMPTION for the IWR too: the platform,
spindle and payload dominate).

Leg space (seed 001 Eq. 4-5, Appendix A): with lddot = J xddot + Jdot xdot,
    M* lddot + V* + G* = F,  M* = J^-T M J^-1,  V* = J^-T (h - M J^-1 Jdot xdot),
    G* = -J^-T w_g  (and an external wrench enters as -J^-T w_ext).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from dynamics.mechanics.rigid_body import RigidBody

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from dynamics.expr import Expr, VectorOrExpr

GRAVITY = 9.80665  # m/s^2


@dataclass(frozen=True, eq=False)
class StewartModel:
    """What the platform dynamics needs: joints a (6, 3) in X4, b (6, 3) in X5, the moving body
    (platform + payload, in X5) and the tool point (3,) in X5 where the tool wrench acts."""

    a: np.ndarray
    b: np.ndarray
    body: RigidBody
    tool: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        for k, shape in (("a", (6, 3)), ("b", (6, 3)), ("tool", (3,))):
            v = np.asarray(getattr(self, k), float)
            if v.shape != shape:
                raise ValueError(f"StewartModel.{k} has shape {v.shape}, expected {shape}")
            object.__setattr__(self, k, v)

    def with_body(self, body: RigidBody) -> StewartModel:
        return replace(self, body=body)


# ---------------------------------------------------------------------------------------------
# Kinematics (casadi)
# ---------------------------------------------------------------------------------------------
def quat_to_matrix(q: VectorOrExpr) -> Expr:
    """Rotation matrix of a unit quaternion q = [w, x, y, z] (normalised here)."""
    q = q / ca.norm_2(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def matrix_to_quat(R: ArrayLike) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of a rotation matrix (numpy, Shepperd's method)."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.zeros(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q, float)
    return q / np.linalg.norm(q)


def quat_rate(q: VectorOrExpr, w: VectorOrExpr) -> Expr:
    """dq/dt for the angular velocity w (3,) given in the base frame: qdot = 1/2 [0; w] (x) q."""
    qw, qv = q[0], q[1:4]
    return 0.5 * ca.vertcat(-ca.dot(w, qv), qw * w + ca.cross(w, qv))


def leg_kinematics(model: StewartModel, R: VectorOrExpr, p: VectorOrExpr) -> tuple[Expr, Expr, Expr, Expr]:
    """Leg lengths L (6,), unit vectors s (3, 6), upper-joint arms R b_i (3, 6) and the Jacobian
    J (6, 6) of ldot = J xdot (thesis Eq. 37-40, seed 001 Eq. A1, C1)."""
    A = ca.DM(model.a.T)
    RB = R @ ca.DM(model.b.T)
    r = ca.repmat(p, 1, 6) + RB - A
    L = ca.sqrt(ca.sum1(r * r)).T
    s = r / ca.repmat(L.T, 3, 1)
    J = ca.vertcat(*[ca.horzcat(s[:, i].T, ca.cross(RB[:, i], s[:, i]).T) for i in range(6)])
    return L, s, RB, J


def leg_acceleration_bias(model: StewartModel, R: VectorOrExpr, p: VectorOrExpr, xdot: VectorOrExpr) -> Expr:
    """Jdot xdot (6,): the leg accelerations at zero platform acceleration (seed 001 Eq. A2b).

    For l = |r|, r = p + R b - a: ldd = s . rdd + (|rd|^2 - ld^2) / l with
    rd = v + w x Rb and, at xddot = 0, rdd = w x (w x Rb).
    """
    L, s, RB, _ = leg_kinematics(model, R, p)
    v, w = xdot[0:3], xdot[3:6]
    out = []
    for i in range(6):
        rd = v + ca.cross(w, RB[:, i])
        ld = ca.dot(s[:, i], rd)
        out.append(ca.dot(s[:, i], ca.cross(w, ca.cross(w, RB[:, i]))) + (ca.dot(rd, rd) - ld * ld) / L[i])
    return ca.vertcat(*out)


# ---------------------------------------------------------------------------------------------
# Platform dynamics (casadi)
# ---------------------------------------------------------------------------------------------
def mass_matrix(body: RigidBody, R: VectorOrExpr) -> Expr:
    """6x6 mass matrix M(R) about the origin of X5, X4 axes (seed 001 Eq. 1, D1 in twist form)."""
    c = R @ ca.DM(body.com)
    C = ca.skew(c)
    Ic = R @ ca.DM(body.inertia) @ R.T
    m = body.mass
    return ca.vertcat(ca.horzcat(m * ca.DM.eye(3), -m * C), ca.horzcat(m * C, Ic - m * (C @ C)))


def bias_forces(body: RigidBody, R: VectorOrExpr, w: VectorOrExpr) -> Expr:
    """Centrifugal and Coriolis wrench h(R, w) (6,) (seed 001 Eq. 1 V, D3 in twist form)."""
    c = R @ ca.DM(body.com)
    Ic = R @ ca.DM(body.inertia) @ R.T
    wwc = ca.cross(w, ca.cross(w, c))
    return ca.vertcat(body.mass * wwc, ca.cross(w, Ic @ w) + body.mass * ca.cross(c, wwc))


def gravity_wrench(body: RigidBody, R: VectorOrExpr, g: VectorOrExpr) -> Expr:
    """Gravity wrench [f; n about the X5 origin] (6,) for gravity g (3,) [m/s^2] in X4 axes."""
    c = R @ ca.DM(body.com)
    f = body.mass * g
    return ca.vertcat(f, ca.cross(c, f))


def wrench_at_origin(R: VectorOrExpr, point: ArrayLike, f: VectorOrExpr, n: VectorOrExpr) -> Expr:
    """A force f and moment n applied at ``point`` (3,) of X5, as a wrench about the X5 origin."""
    r = R @ ca.DM(np.asarray(point, float))
    return ca.vertcat(f, n + ca.cross(r, f))


def forward_dynamics(model: StewartModel, R: VectorOrExpr, p: VectorOrExpr, xdot: VectorOrExpr, F: VectorOrExpr,
                     g: VectorOrExpr, w_ext: VectorOrExpr) -> Expr:
    """Platform acceleration xddot (6,) from the leg forces F (6,) [N, + pushes the platform away
    from the base], gravity g (3,) in X4 and an external wrench w_ext (6,) about the X5 origin.

    M xddot = r (r = J^T F + w_g + w_ext - h) solved in closed form by the block structure of M:
    the force rows give vdot = r_f / m + c x wdot, and substituted into the moment rows
    I_c wdot = r_n - c x r_f, so wdot = R I_com^-1 R^T (r_n - c x r_f): no 6x6 solve."""
    _, _, _, J = leg_kinematics(model, R, p)
    body = model.body
    r = J.T @ F + gravity_wrench(body, R, g) + w_ext - bias_forces(body, R, xdot[3:6])
    c = R @ ca.DM(body.com)
    wd = R @ (ca.DM(np.linalg.inv(body.inertia)) @ (R.T @ (r[3:6] - ca.cross(c, r[0:3]))))
    vd = r[0:3] / body.mass + ca.cross(c, wd)
    return ca.vertcat(vd, wd)


def inverse_dynamics_legs(model: StewartModel, R: VectorOrExpr, p: VectorOrExpr, xdot: VectorOrExpr,
                          xddot: VectorOrExpr,
                          g: VectorOrExpr, w_ext: VectorOrExpr) -> Expr:
    """Leg forces F (6,) that produce xddot against gravity and w_ext (seed 001 Eq. 4, thesis
    Eq. 74): J^T F = M xddot + h - w_g - w_ext."""
    _, _, _, J = leg_kinematics(model, R, p)
    body = model.body
    wr = mass_matrix(body, R) @ xddot + bias_forces(body, R, xdot[3:6]) - gravity_wrench(body, R, g) - w_ext
    return ca.solve(J.T, wr)


def leg_space_terms(model: StewartModel, R: VectorOrExpr, p: VectorOrExpr, xdot: VectorOrExpr,
                    g: VectorOrExpr) -> tuple[Expr, Expr, Expr]:
    """Seed 001 Eq. 5a-c: M* (6x6), V* (6,), G* (6,) of M* lddot + V* + G* = F."""
    _, _, _, J = leg_kinematics(model, R, p)
    body = model.body
    M = mass_matrix(body, R)
    bias = leg_acceleration_bias(model, R, p, xdot)
    Ms = ca.solve(J.T, ca.solve(J.T, M).T).T  # J^-T M J^-1 (M symmetric)
    Vs = ca.solve(J.T, bias_forces(body, R, xdot[3:6]) - M @ ca.solve(J, bias))
    Gs = -ca.solve(J.T, gravity_wrench(body, R, g))
    return Ms, Vs, Gs


def kinetic_energy(body: RigidBody, R: VectorOrExpr, xdot: VectorOrExpr) -> Expr:
    """1/2 xdot^T M xdot [J]."""
    return 0.5 * ca.dot(xdot, mass_matrix(body, R) @ xdot)


def potential_energy(body: RigidBody, R: VectorOrExpr, p: VectorOrExpr, g: VectorOrExpr) -> Expr:
    """-m g . (p + R com) [J] (zero at the X4 origin)."""
    return -body.mass * ca.dot(g, p + R @ ca.DM(body.com))
