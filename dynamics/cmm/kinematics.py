"""Kinematics of the CMM/SCEE (seed 000 section 2 and the appendix).

- ``dh_transform``, ``forward_kinematics``: Eq. 2 and Eq. 1 over Table 1 (travel d1, lift,
  tilt, CRO, HRO); ``cartesian_jacobian``: Eq. 3's J(theta) of the end-effector's position.
- ``lift_tilt_lengths`` / ``cro_hro_lengths``: the joint-to-actuator maps z = h_2(theta)
  (Eq. 4; Eq. 20 and Eq. 23); ``actuator_jacobian``: A_h = dz/dtheta (Eq. 5), which reproduces
  the closed forms of Eq. 22 and 25 (tests/test_cmm.py checks both against each other and
  against finite differences). A_hLT is lower-triangular: the tilt cylinder's length depends on
  lift and tilt (the closed chain's kinematic coupling, Eq. 6); A_hCH is diagonal.

Angles in rad, lengths in m. The functions use CasADi operations, so they take floats (and
return floats) or CasADi expressions. Where the seed's text is garbled the equation is derived
again from Fig. 2's triangles and said so.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from dynamics.cmm.description import CmmDescription, Geometry


Num = Any  # a float, a numpy array or a CasADi expression (the formulas use CasADi operations)

def dh_transform(a: Num, alpha: float, d: Num, theta: Num) -> ca.SX | np.ndarray:
    """Seed 000 Eq. 2: the homogeneous transform A_i^{i-1} of one DH row (4x4)."""
    ct, st, ca_, sa = ca.cos(theta), ca.sin(theta), math.cos(alpha), math.sin(alpha)
    rows = [[ct, -st * ca_, st * sa, a * ct], [st, ct * ca_, -ct * sa, a * st], [0, sa, ca_, d], [0, 0, 0, 1]]
    if any(isinstance(v, (ca.SX, ca.MX)) for r in rows for v in r):
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def forward_kinematics(desc: CmmDescription, q: Num) -> ca.SX | np.ndarray:
    """Seed 000 Eq. 1: y = A_1^0(d1) A_2^1(theta2) ... A_5^4(theta5), the end-effector frame (4x4)
    for q = (d1 [m], lift, tilt, CRO, HRO [rad]); theta_i = offset_i + q_i, d_i = d_i + q_i for the
    prismatic travel."""
    numeric = not isinstance(q, (ca.SX, ca.MX))
    T = np.eye(4) if numeric else ca.SX.eye(4)
    for i, row in enumerate(desc.dh):
        d = row.d_m + q[i] if row.prismatic else row.d_m
        theta = row.theta_offset_rad + (0.0 if row.prismatic else q[i])
        A = dh_transform(row.a_m, row.alpha_rad, d, theta)
        T = T @ A if numeric else ca.mtimes(T, A)
    return T


def cartesian_jacobian(desc: CmmDescription, q: Num) -> np.ndarray:
    """Seed 000 Eq. 3: v = J(theta) theta' for the end-effector origin, J = d p / d q (3 x 5) [m/m,
    m/rad] at q = (d1, lift, tilt, CRO, HRO), by CasADi's differentiation of Eq. 1."""
    s = ca.SX.sym("q", 5)
    p = forward_kinematics(desc, s)[0:3, 3]
    return np.asarray(ca.Function("cmm_jacobian", [s], [ca.jacobian(p, s)])(np.asarray(q, float)))


def _a2(desc: CmmDescription) -> float:
    return desc.dh[2].a_m  # a_2 = 1.202 m (Table 1, link 3's length)


def _a4(desc: CmmDescription) -> float:
    return desc.dh[4].a_m  # a_4 = 0.950 m (Table 1, link 5's length)


def lift_tilt_lengths(desc: CmmDescription, lift: Num, tilt: Num) -> tuple[Num, Num]:
    """Seed 000 Eq. 20: (z2, z3) [m], the lift (EF) and tilt (DC) cylinder lengths:
        z2 = sqrt(a22^2 + a23^2 - 2 a22 a23 cos(theta2 - phi1 + phi4)),
        z3 = sqrt(L1^2 + a2^2 + a33^2 + 2 L1 a33 cos(phi2 - theta2 - theta3 + phi3)
                  + 2 a2 a33 cos(phi3 - theta3) + 2 L1 a2 cos(phi2 - theta2))."""
    g = desc.geometry
    a2 = _a2(desc)
    p1, p2, p3, p4 = g.phi(1), g.phi(2), g.phi(3), g.phi(4)
    z2 = ca.sqrt(g.a22_m ** 2 + g.a23_m ** 2 - 2 * g.a22_m * g.a23_m * ca.cos(lift - p1 + p4))
    z3 = ca.sqrt(g.L1_m ** 2 + a2 ** 2 + g.a33_m ** 2 + 2 * g.L1_m * g.a33_m * ca.cos(p2 - lift - tilt + p3)
                 + 2 * a2 * g.a33_m * ca.cos(p3 - tilt) + 2 * g.L1_m * a2 * ca.cos(p2 - lift))
    return z2, z3


def _cro_angle(g: Geometry, cro: Num) -> Num:
    return math.pi / 2 - g.phi(8) + cro + g.phi(12) + g.phi(13)


def cro_hro_lengths(desc: CmmDescription, cro: Num, hro: Num) -> tuple[Num, Num]:
    """Seed 000 Eq. 23: (z4, z5) [m], the CRO (KL) and HRO (JI) cylinder lengths:
        z4 = sqrt(a44^2 + a45^2 - 2 a44 a45 cos(pi/2 - phi8 + theta4 + phi12 + phi13)),
        z5 = sqrt(L2^2 - 2 L2 a4 cos(phi8) + a4^2 + a55^2 + 2 a4 a55 cos(phi7 - theta5)
                  - 2 L2 a55 cos(phi8 - phi7 + theta5)).
    DERIVED AGAIN: the text's ``a5`` in Eq. 23 and 25 is HI = a55 (no a5 is defined; Table 1's
    a_4 = GH is the CRO link, and z5 closes the quadrilateral J-G-H-I)."""
    g = desc.geometry
    a4 = _a4(desc)
    z4 = ca.sqrt(g.a44_m ** 2 + g.a45_m ** 2 - 2 * g.a44_m * g.a45_m * ca.cos(_cro_angle(g, cro)))
    z5 = ca.sqrt(g.L2_m ** 2 - 2 * g.L2_m * a4 * math.cos(g.phi(8)) + a4 ** 2 + g.a55_m ** 2
                 + 2 * a4 * g.a55_m * ca.cos(g.phi(7) - hro) - 2 * g.L2_m * g.a55_m * ca.cos(g.phi(8) - g.phi(7) + hro))
    return z4, z5


def lift_tilt_jacobian(desc: CmmDescription, lift: Num, tilt: Num) -> np.ndarray | ca.SX:
    """Seed 000 Eq. 21-22: A_hLT = [[A11, 0], [A21, A22]] [m/rad] with
        A11 = a22 a23 sin(theta2 - phi1 + phi4) / z2,
        A21 = (L1 a2 sin(phi2 - theta2) + L1 a33 sin(phi2 - theta2 - theta3 + phi3)) / z3,
        A22 = (L1 a33 sin(phi2 - theta2 - theta3 + phi3) + a2 a33 sin(phi3 - theta3)) / z3."""
    g = desc.geometry
    a2 = _a2(desc)
    p1, p2, p3, p4 = g.phi(1), g.phi(2), g.phi(3), g.phi(4)
    z2, z3 = lift_tilt_lengths(desc, lift, tilt)
    s = ca.sin(p2 - lift - tilt + p3)
    A11 = g.a22_m * g.a23_m * ca.sin(lift - p1 + p4) / z2
    A21 = (g.L1_m * a2 * ca.sin(p2 - lift) + g.L1_m * g.a33_m * s) / z3
    A22 = (g.L1_m * g.a33_m * s + a2 * g.a33_m * ca.sin(p3 - tilt)) / z3
    return _matrix([[A11, 0.0], [A21, A22]])


def cro_hro_jacobian(desc: CmmDescription, cro: Num, hro: Num) -> np.ndarray | ca.SX:
    """Seed 000 Eq. 24-25: A_hCH = diag(A11, A22) [m/rad] with
        A11 = a44 a45 sin(pi/2 - phi8 + theta4 + phi12 + phi13) / z4,
        A22 = (L2 a55 sin(phi8 - phi7 + theta5) + a4 a55 sin(phi7 - theta5)) / z5
    (Eq. 25's garbled second line DERIVED AGAIN as dz5/dtheta5 of Eq. 23)."""
    g = desc.geometry
    a4 = _a4(desc)
    z4, z5 = cro_hro_lengths(desc, cro, hro)
    A11 = g.a44_m * g.a45_m * ca.sin(_cro_angle(g, cro)) / z4
    A22 = (g.L2_m * g.a55_m * ca.sin(g.phi(8) - g.phi(7) + hro) + a4 * g.a55_m * ca.sin(g.phi(7) - hro)) / z5
    return _matrix([[A11, 0.0], [0.0, A22]])


def _matrix(rows: list[list]) -> np.ndarray | ca.SX:
    if any(isinstance(v, (ca.SX, ca.MX)) for r in rows for v in r):
        return ca.vertcat(*[ca.horzcat(*r) for r in rows])
    return np.array(rows, dtype=float)


def tilt_coupling(desc: CmmDescription, lift: float, tilt: float) -> float:
    """Seed 000 Eq. 6: the tilt rate per lift rate with the tilt cylinder held,
    d theta3 / d theta2 = -A_hLT21 / A_hLT22 [-] (Eq. 6's second term over theta2' = z2'/A_hLT11)."""
    A = np.asarray(lift_tilt_jacobian(desc, lift, tilt))
    return float(-A[1, 0] / A[1, 1])
