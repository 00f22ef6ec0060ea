"""Mechanics and hydraulic linearisation of the CMM/SCEE's two 2-DOF systems (seed 000 section 3).

A :class:`JointPair` is one closed-chain 2-DOF system: its two joints (lift-tilt or CRO-HRO), the
joint-to-actuator map z = h_2(theta) and A_h (dynamics.cmm.kinematics), the inertia matrix
M(theta) and the gravity torque G(theta) (Eq. 7-9 with point masses, the appendix's Eq. 26-32).
Centrifugal and Coriolis terms are neglected as in the seed (Eq. 7: the rates are below 1 deg/s).

- ``static_forces``: the cylinder forces that hold the gravity torque, F = A_h^-T G (Eq. 7 at
  rest; seed 000 Figs 3-4, per cylinder of the joint's ``count``);
- ``stiffness_matrix``: K_0 = A_h^T diag(K_hj) A_h (Eq. 11), K_hj the oil-column stiffness
  n (A1^2/C1 + A2^2/C2) of the joint's n cylinders at their stroke (thesis Eq. 36);
- ``vibration_modes``: omega_k = sqrt(lambda_k(M_0^-1 K_0)) (Eq. 10, 12) and the mode shapes;
- ``velocity_gains``: K_qa_cyl [m/s per unit command] extending and retracting against the static
  cylinder force (seed 001 Eq. 25, dynamics.control.gains.velocity_gain, section 3.2 of seed
  000: "K_qa_cyl in retraction direction is around 1.4 times bigger than that of extension"),
  and in joint space K_qa = K_qa_cyl / A_h,jj [rad/s per unit command].

Stroke positions: x = z - z0 + stroke / 2 with z0 the cylinder length at the system's test pose
(ASSUMPTION, cmm.toml [poses]: the cylinders are at mid-stroke there).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, cast

import casadi as ca
import numpy as np

from dynamics.cmm.kinematics import cro_hro_jacobian, cro_hro_lengths, lift_tilt_jacobian, lift_tilt_lengths
from dynamics.control.gains import hydraulic_stiffness, velocity_gain

if TYPE_CHECKING:
    from dynamics.cmm.description import CmmDescription
    from dynamics.hydraulics import HydraulicCylinder


Num = Any  # a float, a numpy array or a CasADi expression (the formulas use CasADi operations)
PairName = Literal["lift-tilt", "cro-hro"]


def lift_tilt_inertia(desc: CmmDescription, lift: Num, tilt: Num) -> list[list]:
    """Seed 000 Eq. 26-27: M_LT [kg m^2] (point masses m1 at r1, m2 at r2, the cassette M at R1)."""
    g, m = desc.geometry, desc.masses
    a2 = desc.dh[2].a_m
    p5, p6 = g.phi(5), g.phi(6)
    c2 = ca.cos(tilt - p6)
    cM = ca.cos(tilt + p5)
    M11 = (m.m1_kg * g.r1_m ** 2 + m.m2_kg * (a2 ** 2 + 2 * a2 * g.r2_m * c2 + g.r2_m ** 2)
           + m.cassette_kg * (a2 ** 2 + 2 * a2 * g.R1_m * cM + g.R1_m ** 2))
    M12 = m.m2_kg * (a2 * g.r2_m * c2 + g.r2_m ** 2) + m.cassette_kg * (a2 * g.R1_m * cM + g.R1_m ** 2)
    M22 = m.m2_kg * g.r2_m ** 2 + m.cassette_kg * g.R1_m ** 2
    return [[M11, M12], [M12, M22]]


def lift_tilt_gravity(desc: CmmDescription, lift: Num, tilt: Num) -> list:
    """Seed 000 Eq. 28-29: G_LT [N m]. DERIVED AGAIN: Eq. 29 prints m1 g r1 sin(theta2); with Eq. 9
    for a point mass at r1 along the lift link, whose other terms use cos(theta2), it is
    m1 g r1 cos(theta2)."""
    g, m = desc.geometry, desc.masses
    a2, gr = desc.dh[2].a_m, m.gravity_m_s2
    p5, p6 = g.phi(5), g.phi(6)
    c2 = ca.cos(lift + tilt - p6)
    cM = ca.cos(lift + tilt + p5)
    G1 = (m.m1_kg * gr * g.r1_m * ca.cos(lift) + m.m2_kg * gr * (a2 * ca.cos(lift) + g.r2_m * c2)
          + m.cassette_kg * gr * (a2 * ca.cos(lift) + g.R1_m * cM))
    G2 = m.m2_kg * g.r2_m * gr * c2 + m.cassette_kg * g.R1_m * gr * cM
    return [G1, G2]


def cro_hro_inertia(desc: CmmDescription, cro: Num, hro: Num) -> list[list]:
    """Seed 000 Eq. 30-31: M_CH [kg m^2] (m3 at r3, m4 at r4, the cassette at R2)."""
    g, m = desc.geometry, desc.masses
    a4 = desc.dh[4].a_m
    c4 = ca.cos(hro - g.phi(10))
    cM = ca.cos(hro - g.phi(11))
    M11 = (m.m3_kg * g.r3_m ** 2 + m.m4_kg * (a4 ** 2 + 2 * a4 * g.r4_m * c4 + g.r4_m ** 2)
           + m.cassette_kg * (a4 ** 2 + 2 * a4 * g.R2_m * cM + g.R2_m ** 2))
    M12 = m.m4_kg * (a4 * g.r4_m * c4 + g.r4_m ** 2) + m.cassette_kg * (a4 * g.R2_m * cM + g.R2_m ** 2)
    M22 = m.m4_kg * g.r4_m ** 2 + m.cassette_kg * g.R2_m ** 2
    return [[M11, M12], [M12, M22]]


@dataclass(frozen=True, eq=False)
class JointPair:
    """One 2-DOF system of the CMM. ``joints`` (2 names), ``pose`` (2,) [rad] the open-loop test
    pose; ``funcs``: CasADi Functions of theta (2,): ``z`` (2,) cylinder lengths [m], ``Ah`` (2, 2)
    [m/rad], ``M`` (2, 2) [kg m^2], ``G`` (2,) [N m]."""

    desc: CmmDescription
    name: PairName
    joints: tuple[str, str]
    pose: np.ndarray
    z_fun: ca.Function
    ah_fun: ca.Function
    m_fun: ca.Function
    g_fun: ca.Function

    def cylinder(self, k: int) -> HydraulicCylinder:
        return self.desc.hydraulic_cylinder(self.joints[k])

    def counts(self) -> np.ndarray:
        return np.array([self.desc.cylinder_spec(j).count for j in self.joints], float)

    def lengths(self, q: Num) -> np.ndarray:
        return np.asarray(self.z_fun(q)).ravel()

    def jacobian(self, q: Num) -> np.ndarray:
        return np.asarray(self.ah_fun(q))

    def inertia(self, q: Num) -> np.ndarray:
        return np.asarray(self.m_fun(q))

    def gravity(self, q: Num) -> np.ndarray:
        return np.asarray(self.g_fun(q)).ravel()

    def z0(self) -> np.ndarray:
        """Cylinder lengths at the test pose [m] (there at mid-stroke, module doc)."""
        return self.lengths(self.pose)

    def stroke_position(self, q: Num) -> Num:
        """x (2,) [m] from the retracted end: z - z0 + stroke / 2 (module doc). CasADi in, CasADi out."""
        half = ca.DM([self.cylinder(k).stroke_m / 2 for k in range(2)])
        out = self.z_fun(q) - ca.DM(self.z0()) + half
        return out if isinstance(q, (ca.SX, ca.MX)) else np.asarray(out).ravel()


def joint_pair(desc: CmmDescription, name: PairName) -> JointPair:
    """The lift-tilt or the CRO-HRO system of the description, its Functions built once."""
    q = ca.SX.sym("q", 2)
    if name == "lift-tilt":
        z = ca.vertcat(*lift_tilt_lengths(desc, q[0], q[1]))
        Ah = lift_tilt_jacobian(desc, q[0], q[1])
        M = lift_tilt_inertia(desc, q[0], q[1])
        G = ca.vertcat(*lift_tilt_gravity(desc, q[0], q[1]))
        joints, pose = ("lift", "tilt"), desc.poses.lift_tilt_deg
    else:
        z = ca.vertcat(*cro_hro_lengths(desc, q[0], q[1]))
        Ah = cro_hro_jacobian(desc, q[0], q[1])
        M = cro_hro_inertia(desc, q[0], q[1])
        G = ca.SX.zeros(2)  # Eq. 32: the CRO-HRO plane is horizontal
        joints, pose = ("cro", "hro"), desc.poses.cro_hro_deg
    Mx = ca.vertcat(*[ca.horzcat(*r) for r in M])
    fn = name.replace("-", "_")
    return JointPair(desc, name, joints, np.radians(np.asarray(pose, float)),
                     ca.Function(f"{fn}_z", [q], [z]), ca.Function(f"{fn}_Ah", [q], [Ah]),
                     ca.Function(f"{fn}_M", [q], [Mx]), ca.Function(f"{fn}_G", [q], [G]))


def static_forces(pair: JointPair, q: Num) -> np.ndarray:
    """F (2,) [N] per cylinder that holds G(theta) at rest: A_h^T (n F) = G (Eq. 7, V = 0, theta'' = 0),
    n the joint's number of cylinders; positive = the cylinder pushes (seed 000 Figs 3-4)."""
    return np.linalg.solve(pair.jacobian(q).T, pair.gravity(q)) / pair.counts()


def oil_stiffness(pair: JointPair, q: Num) -> np.ndarray:
    """K_hj (2,) [N/m]: n (A1^2/C1 + A2^2/C2) of each joint's n cylinders at their stroke position."""
    x = pair.stroke_position(q)
    return np.array([cast(float, hydraulic_stiffness(pair.cylinder(k), float(x[k]))) for k in range(2)]) * pair.counts()


def stiffness_matrix(pair: JointPair, q: Num) -> np.ndarray:
    """Seed 000 Eq. 11: K_0 = A_h0^T diag(K_hj) A_h0 [N m/rad]."""
    A = pair.jacobian(q)
    return A.T @ np.diag(oil_stiffness(pair, q)) @ A


@dataclass(frozen=True)
class Modes:
    """Natural frequencies omega (2,) [rad/s] sorted ascending and mode shapes (columns, 2 x 2,
    each of unit largest entry) of M_0 theta'' + K_0 theta = 0."""

    omega: np.ndarray
    shapes: np.ndarray

    @property
    def hz(self) -> np.ndarray:
        return self.omega / (2 * math.pi)

    def dominant(self, k: int) -> int:
        """The mode whose shape moves joint k the most relative to the other joint."""
        ratio = np.abs(self.shapes[k]) / np.maximum(np.abs(self.shapes).max(axis=0), 1e-300)
        other = np.abs(self.shapes[1 - k]) / np.maximum(np.abs(self.shapes).max(axis=0), 1e-300)
        return int(np.argmax(ratio - other))


def vibration_modes(pair: JointPair, q: Num) -> Modes:
    """Seed 000 Eq. 10-12: omega_k = sqrt(lambda_k(M_0^-1 K_0)) at the pose q."""
    lam, vec = np.linalg.eig(np.linalg.solve(pair.inertia(q), stiffness_matrix(pair, q)))
    order = np.argsort(lam.real)
    vec = vec[:, order].real
    vec = vec / vec[np.argmax(np.abs(vec), axis=0), range(2)]
    return Modes(np.sqrt(np.abs(lam.real[order])), vec)


@dataclass(frozen=True)
class VelocityGains:
    """K_qa_cyl (2,) [m/s per unit command] extending (``out``) and retracting (``in``) of each
    joint's cylinders against their static force, and the joint-space K_qa = K_qa_cyl / A_h,jj
    [rad/s per unit command] (one joint moving, the other held)."""

    cyl_out: np.ndarray
    cyl_in: np.ndarray
    joint_out: np.ndarray
    joint_in: np.ndarray

    @property
    def retract_over_extend(self) -> np.ndarray:
        return self.cyl_in / self.cyl_out


def velocity_gains(pair: JointPair, q: Num) -> VelocityGains:
    """Seed 001 Eq. 25 (dynamics.control.gains.velocity_gain) per cylinder at its static force;
    joint space through the diagonal of A_h (seed 000 Eq. 15-16)."""
    desc = pair.desc
    valve, supply = desc.servo_valve(), desc.hydraulic_supply()
    F = static_forces(pair, q)
    out = np.array([cast(float, velocity_gain(pair.cylinder(k), valve, supply, F[k], True)) for k in range(2)])
    inn = np.array([cast(float, velocity_gain(pair.cylinder(k), valve, supply, F[k], False)) for k in range(2)])
    d = np.abs(np.diag(pair.jacobian(q)))
    return VelocityGains(out, inn, out / d, inn / d)
