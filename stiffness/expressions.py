"""System-wide 6x6 Cartesian stiffness of the hybrid robot as CasADi expressions (thesis Eq. 37-55).

Written once as expressions of the configuration (serial joints q and tool pose), so the planner's
NLP differentiates it exactly (:func:`stiffness_expressions`, gathered with the symbols and named
Functions of one robot in :class:`stiffness.symbolic.SymbolicModel`); evaluated numerically in
batches by :class:`stiffness.model.StiffnessModel`. The configuration-independent parts (the MSA
foot structures, Eq. 18-29) are computed once by ``stiffness.foot``.

Reference point and axes: K maps the small twist [d (3), theta (3)] of the tool centre point
(TCP), in global axes, to the wrench [f (3), m (3)] applied at the TCP: w = K [d; theta].
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from dynamics.description import (BallScrewStiffness, ConstantStiffness, CrankCylinderStiffness,
                                  RobotDescription)
from dynamics.expr import Expr
from dynamics.hybrid import HybridIKExpressions, hybrid_ik_casadi
from stiffness.foot import FootConstants, ujoint_frame
from stiffness.limb import ball_screw_stiffness, crank_joint_stiffness, cylinder_stiffness


def foot_frames(a: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Bearing-house frame axes (x_b radial, y_b tangential = shaft axis, z_b = base normal)
    of each foot in X4, from the base anchor positions (6, 3)."""
    z = np.array([0.0, 0.0, 1.0])
    out = []
    for ai in a:
        u = ai - np.dot(ai, z) * z
        u = u / np.linalg.norm(u)
        y = np.cross(z, u)
        out.append((u, y, z))
    return out


def foot_compliance_casadi(fc: FootConstants, frame: Sequence[ArrayLike], s: Expr) -> Expr:
    """3x3 compliance of one foot at the U-joint centre, in X4 (thesis Eq. 30-35).

    Virtual joints: the U-joint (2 DOF: [dx_u, dz_u] at node 6, Eq. 29) and the bearing house
    at m (4 DOF: [dy_b, dz_b, thx_b, thz_b], Eq. 25), in series; Eq. 30:
        Delta_ft = Delta_6 + Theta_m x r_u + Delta_m,   r_u = h_u x_u (m -> node 6 on the shaft).
    Frame u is ``stiffness.foot.ujoint_frame`` (the one definition, shared with the foot's MSA
    data): x_u = y_b the shaft, z_u the leg direction s normal to the shaft, so frame u turns
    about the shaft with the leg; this is the configuration dependence of the foot (publication
    II: "a function of the orientation of the limb").
    C_ft = J_ft blockdiag(k_u^-1, k_m^-1) J_ft^T (Eq. 34-35 as a compliance).
    """
    xb, yb, zb = (ca.DM(v) for v in frame)
    xu, _, zu = ujoint_frame(frame, s)
    ru = fc.h_u * xu
    J = ca.horzcat(xu, zu, yb, zb, ca.cross(xb, ru), ca.cross(zb, ru))
    Cloc = ca.DM(np.block([[np.linalg.inv(fc.k_u), np.zeros((2, 4))],
                           [np.zeros((4, 2)), np.linalg.inv(fc.k_m)]]))
    return J @ Cloc @ J.T


def joint_stiffness_casadi(robot: RobotDescription, q: Expr) -> list:
    """Stiffness of each serial joint spring [N/m or N m/rad] as expressions of q."""
    out = []
    for k, j in enumerate(robot.serial.joints):
        st = j.stiffness
        if isinstance(st, ConstantStiffness):
            out.append(ca.SX(st.k) if isinstance(q, ca.SX) else st.k)
        elif isinstance(st, BallScrewStiffness):
            out.append(ball_screw_stiffness(st, q[k]))
        elif isinstance(st, CrankCylinderStiffness):
            out.append(crank_joint_stiffness(st, j.axis, q[k], ca.sin, ca.cos, ca.sqrt))
        else:  # pragma: no cover - the description's union is closed
            raise TypeError(type(st))
    return out


@dataclass(frozen=True)
class StiffnessExpressions:
    """CasADi expressions of every stiffness quantity of one configuration.

    ik           the hybrid IK (legs, directions, serial frames; dynamics.hybrid)
    k_hy (6x1)   hydraulic leg stiffness at the current strokes [N/m] (Eq. 36)
    c_leg (6x1)  axial compliance of each leg: 1/k_hy + s^T C_ft s (feet in series, Eq. 44-45) [m/N]
    Jx (6x6)     Stewart kinematic Jacobian rows [s^T, (b x s)^T] about the TCP (Eq. 39-40)
    K_stw (6x6)  Stewart stiffness at the TCP, global axes (Eq. 41-46)
    k_joint (nx1) serial joint springs; J_joint (6xn) their twists at the TCP (Eq. 51-53)
    K (6x6)      system-wide stiffness at the TCP, global axes (Eq. 55)
    """

    ik: HybridIKExpressions
    k_hy: object
    c_leg: object
    Jx: object
    K_stw: object
    k_joint: object
    J_joint: object
    K: object

    @property
    def L(self) -> Expr:
        """Leg lengths (6x1) [m]."""
        return self.ik.L


def stiffness_expressions(robot: RobotDescription, fc: FootConstants, q: Expr, p_tool: Expr,
                          R_tool: Expr) -> StiffnessExpressions:
    """All stiffness quantities for one configuration as CasADi expressions (thesis Eq. 36-55)."""
    ik = hybrid_ik_casadi(robot, q, p_tool, R_tool)
    st = robot.stewart
    frames = foot_frames(st.a)
    k_hy, c_leg, rows = [], [], []
    for i in range(6):
        si = ik.s[:, i]
        khy = cylinder_stiffness(st.leg, ik.L[i] - st.leg.length_min)
        cft = foot_compliance_casadi(fc, frames[i], si)
        ci = 1.0 / khy + ca.dot(si, cft @ si)
        k_hy.append(khy)
        c_leg.append(ci)
        # J_x row (Eq. 39-40) with the moment arm from the TCP: [s^T, (b x s)^T]
        rows.append(ca.horzcat(si.T, ca.cross(ik.rb_tool[:, i], si).T))
    Jx = ca.vertcat(*rows)
    kleg = ca.vertcat(*[1.0 / c for c in c_leg])
    # Eq. 46, K = (J_stw diag(K_l)^-1 J_stw^T)^-1 with J_stw = J_x^-1 diag(J_q): since
    # J_q,i K_l,i^-1 J_q,i^T = 1/k_hy,i + s_i^T C_ft,i s_i this is J_x^T diag(1/c_i) J_x,
    # which needs no inverse and stays finite at a singular J_x.
    K4 = Jx.T @ ca.diag(kleg) @ Jx
    Rb = ca.diagcat(ik.R4, ik.R4)
    Kstw = Rb @ K4 @ Rb.T
    # Serial virtual joints (Eq. 51-53): unit deformation of joint j moves the TCP by
    # [axis; 0] (prismatic) or [axis x (p_tool - origin); axis] (revolute).
    cols = []
    for j, ax, org in zip(robot.serial.joints, ik.axes, ik.origins):
        if j.type == "prismatic":
            cols.append(ca.vertcat(ax, ca.DM.zeros(3, 1)))
        else:
            cols.append(ca.vertcat(ca.cross(ax, p_tool - org), ax))
    Js = ca.horzcat(*cols)
    kj = joint_stiffness_casadi(robot, q)
    D = ca.diag(ca.vertcat(*kj))
    # Eq. 55, K = (C_stw + J_s D^-1 J_s^T)^-1, evaluated with the Woodbury identity
    # K = K_stw - K_stw J_s (D + J_s^T K_stw J_s)^-1 J_s^T K_stw: one n x n solve, no 6x6 inverse.
    KJ = Kstw @ Js
    K = Kstw - KJ @ ca.solve(D + Js.T @ KJ, KJ.T)
    K = 0.5 * (K + K.T)
    return StiffnessExpressions(ik=ik, k_hy=ca.vertcat(*k_hy), c_leg=ca.vertcat(*c_leg), Jx=Jx, K_stw=Kstw,
                                k_joint=ca.vertcat(*kj), J_joint=Js, K=K)
