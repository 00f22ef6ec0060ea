"""CaPaMan (Cassino Parallel Manipulator), the thesis's third identification case (sec. 4.2.1,
4.3.3 C): kinematics (the closure of Eq. 61-67), inverse dynamics by virtual power (the same
generalised forces as the Lagrangian Eq. 70-73), and the sliding-joint friction that the network
identifies.

Geometry (thesis Fig. 28; its dimensions are not printed: ASSUMPTION values below): leg i's base
joint O_i on a circle of radius ``base_radius`` at angle phi_i; its parallelogram lies in the
vertical plane spanned by the tangent t_i and z (x_i = r_i radial, perpendicular to the plane);
the crank of length ``crank`` turns by theta_i about r_i, so the coupler's middle E_i = O_i + crank
(cos theta_i t_i + sin theta_i z) translates on a circle; the vertical bar D_i C_i (``bar``) slides
along r_i on the coupler (the passive sliding joint, stroke s_i = r_i . (D_i - E_i)), and its top
C_i is the spherical joint at the platform point P + R A_i (A_i on a circle of ``platform_radius``).
Eq. 62-63: t_i . (C_i - O_i) = crank cos theta_i and z . (C_i - O_i) - bar = crank sin theta_i, six
constraints on the platform's pose (P, roll-pitch-yaw) for the three crank angles.

Inverse dynamics: with the generalised coordinates theta, each body's velocity is J_b theta' (J_b by
central differences of the forward kinematics), and the actuator torques are
tau = sum_b J_b^T (m_b (a_b - g)) + J_w^T (I w' + w x I w) + J_crank theta'' - J_P^T F_e + J_s^T F_f,
the inertial, gravity, payload and slider-friction forces F_f (along each slider's motion) mapped
by virtual power. Accelerations by central differences in time of the forward kinematics.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dynamics.spatial import rpy_to_matrix

G = 9.80665  # m/s^2


@dataclass(frozen=True)
class CaPaMan:
    """CaPaMan's geometry [m] and inertia [kg, kg m^2] (all ASSUMPTION: the seed prints none; of the
    size of the Cassino prototype), the payload [N] on the platform and the sliders' friction."""

    base_radius: float = 0.20
    platform_radius: float = 0.10
    crank: float = 0.10
    bar: float = 0.05
    leg_angles_deg: tuple[float, float, float] = (210.0, 330.0, 90.0)  # leg 3 along +y
    platform_mass: float = 2.0
    platform_inertia: tuple[float, float, float] = (0.005, 0.005, 0.01)
    coupler_mass: float = 0.5  # coupler and slider base, translating with E_i
    crank_inertia: float = 0.002  # both cranks about the crank axis
    bar_mass: float = 0.3  # vertical bar and slider, translating with its centre
    payload_n: tuple[float, float, float] = (0.0, 0.0, -50.0)
    friction_coulomb: float = 0.15  # friction coefficient on the slider's normal force (ASSUMPTION)
    friction_viscous: float = 20.0  # N s/m (ASSUMPTION)
    friction_v0: float = 0.002  # m/s: the tanh regularisation of the Coulomb term
    friction_legs: tuple[bool, bool, bool] = (True, True, False)  # leg 3 held: its slider is left frictionless

    def frames(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(O (3, 3) base joints, r (3, 3) radial = slider axes, t (3, 3) tangents, A (3, 3) platform
        points in the platform frame), one row per leg."""
        phi = np.radians(self.leg_angles_deg)
        r = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(3)])
        t = np.column_stack([-np.sin(phi), np.cos(phi), np.zeros(3)])
        return self.base_radius * r, r, t, self.platform_radius * r


Z = np.array([0.0, 0.0, 1.0])


def _rotations(rpy: np.ndarray) -> np.ndarray:
    return rpy_to_matrix(np.atleast_2d(rpy))


def constraints(cp: CaPaMan, pose: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Eq. 62-67 (N, 6) for poses (N, 6) [x, y, z m, roll, pitch, yaw rad] and crank angles (N, 3)."""
    base, _, t, A = cp.frames()
    pose, theta = np.atleast_2d(pose), np.atleast_2d(theta)
    C = pose[:, None, :3] + np.einsum("nij,kj->nki", _rotations(pose[:, 3:]), A)  # (N, 3 legs, 3)
    d = C - base[None]
    c1 = np.einsum("nki,ki->nk", d, t) - cp.crank * np.cos(theta)
    c2 = d[..., 2] - cp.bar - cp.crank * np.sin(theta)
    return np.concatenate([c1, c2], axis=1)


def home_pose(cp: CaPaMan, theta0: float = np.pi / 2) -> np.ndarray:
    """The symmetric pose of cranks all at theta0 (platform level, centred) [m, rad]."""
    return np.array([0.0, 0.0, cp.bar + cp.crank * np.sin(theta0), 0.0, 0.0, 0.0])


def forward_kinematics(cp: CaPaMan, theta: np.ndarray, guess: np.ndarray | None = None,
                       tol: float = 1e-13, max_iter: int = 30) -> np.ndarray:
    """Platform poses (N, 6) for crank angles (N, 3) by Newton on Eq. 62-67 (Jacobian by central
    differences), from ``guess`` (N, 6) or the home pose; raises if a pose does not converge."""
    theta = np.atleast_2d(np.asarray(theta, float))
    x = np.tile(home_pose(cp), (len(theta), 1)) if guess is None else np.array(guess, float).reshape(-1, 6)
    h = 1e-7
    for _ in range(max_iter):
        g = constraints(cp, x, theta)
        if np.max(np.abs(g)) < tol:
            return x
        J = np.stack([(constraints(cp, x + h * e, theta) - constraints(cp, x - h * e, theta)) / (2 * h)
                      for e in np.eye(6)], axis=-1)
        x = x - np.linalg.solve(J, g[..., None])[..., 0]
    if np.max(np.abs(constraints(cp, x, theta))) > 1e-9:
        raise ValueError("CaPaMan forward kinematics did not converge (a singular or unreachable pose)")
    return x


@dataclass(frozen=True)
class BodyState:
    """Positions at poses (N, ...): platform centre P (N, 3) and rotation R (N, 3, 3), couplers E
    (N, 3, 3), bar centres (N, 3, 3), slider strokes s (N, 3) [m]."""

    P: np.ndarray
    R: np.ndarray
    E: np.ndarray
    bars: np.ndarray
    s: np.ndarray


def bodies(cp: CaPaMan, pose: np.ndarray, theta: np.ndarray) -> BodyState:
    """Every body's position for poses (N, 6) and crank angles (N, 3)."""
    base, r, t, A = cp.frames()
    pose, theta = np.atleast_2d(pose), np.atleast_2d(theta)
    R = _rotations(pose[:, 3:])
    E = base[None] + cp.crank * (np.cos(theta)[..., None] * t[None] + np.sin(theta)[..., None] * Z)
    C = pose[:, None, :3] + np.einsum("nij,kj->nki", R, A)
    D = C - cp.bar * Z
    s = np.einsum("nki,ki->nk", D - E, r)
    return BodyState(pose[:, :3], R, E, D + 0.5 * cp.bar * Z, s)


@dataclass(frozen=True)
class Motion:
    """A crank trajectory evaluated at sample times: theta and its rates (N, 3), platform poses
    (N, 6), the body positions, their velocities and accelerations, the platform's angular
    velocity and acceleration (N, 3) [rad/s, rad/s^2] and the Jacobians d(body)/d theta."""

    t: np.ndarray
    theta: np.ndarray
    theta_d: np.ndarray
    theta_dd: np.ndarray
    pose: np.ndarray
    state: BodyState
    vel: BodyState
    acc: BodyState
    omega: np.ndarray
    alpha: np.ndarray
    jac: BodyState  # each field with a trailing axis of 3 (d/d theta_k); R holds J_omega (N, 3, 3)


def _omega(R0: np.ndarray, R1: np.ndarray, h: float) -> np.ndarray:
    """Angular velocity (N, 3) [rad per unit of h] taking R0 to R1 over h (small rotations)."""
    W = (R1 - R0) @ np.swapaxes(R0, 1, 2) / h
    W = 0.5 * (W - np.swapaxes(W, 1, 2))
    return np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=1)


def motion(cp: CaPaMan, theta_of_t: Callable[[np.ndarray], np.ndarray], t: np.ndarray, h: float = 1e-3) -> Motion:
    """The motion at times t (N,) [s] of a crank trajectory theta_of_t (t (N,) -> (N, 3) rad):
    time derivatives by central differences of step h [s], Jacobians by central differences of
    1e-6 rad in each crank angle."""
    t = np.asarray(t, float)
    th = [theta_of_t(t + k * h) for k in (-1, 0, 1)]
    pose0 = forward_kinematics(cp, th[1])
    poses = [forward_kinematics(cp, x, pose0) for x in (th[0], th[1], th[2])]
    st = [bodies(cp, p, x) for p, x in zip(poses, th)]

    def d1(f):
        return (getattr(st[2], f) - getattr(st[0], f)) / (2 * h)

    def d2(f):
        return (getattr(st[2], f) - 2 * getattr(st[1], f) + getattr(st[0], f)) / h**2

    vel = BodyState(d1("P"), d1("R"), d1("E"), d1("bars"), d1("s"))
    acc = BodyState(d2("P"), d2("R"), d2("E"), d2("bars"), d2("s"))
    w_m, w_p = _omega(st[1].R, st[0].R, -h), _omega(st[1].R, st[2].R, h)
    omega = 0.5 * (w_m + w_p)
    alpha = (w_p - w_m) / h
    e = 1e-6
    cols = []
    for k in range(3):
        dth = np.zeros(3)
        dth[k] = e
        bp = bodies(cp, forward_kinematics(cp, th[1] + dth, pose0), th[1] + dth)
        bm = bodies(cp, forward_kinematics(cp, th[1] - dth, pose0), th[1] - dth)
        cols.append(BodyState((bp.P - bm.P) / (2 * e), _omega(bm.R, bp.R, 2 * e), (bp.E - bm.E) / (2 * e),
                              (bp.bars - bm.bars) / (2 * e), (bp.s - bm.s) / (2 * e)))
    jac = BodyState(*(np.stack([getattr(c, f) for c in cols], axis=-1) for f in ("P", "R", "E", "bars", "s")))
    return Motion(t, th[1], (th[2] - th[0]) / (2 * h), (th[2] - 2 * th[1] + th[0]) / h**2, poses[1], st[1],
                  vel, acc, omega, alpha, jac)


def slider_normal_forces(cp: CaPaMan, m: Motion) -> np.ndarray:
    """Force on each sliding joint (N, 3) [N], computed inversely from the payload (thesis sec. 4.3.3
    C): the quasi-static leg forces f_i in the plane (t_i, z) that each bar can carry, at C_i,
    holding the payload and the platform's weight (sum f_i = -(F_e + m_p g), sum (C_i - P) x f_i =
    0); the magnitude of f_i."""
    base, _, t, A = cp.frames()
    W = -(np.asarray(cp.payload_n) - cp.platform_mass * G * Z)
    out = np.empty((len(m.t), 3))
    for n in range(len(m.t)):
        arm = np.einsum("ij,kj->ki", m.state.R[n], A)
        cols = []
        for k in range(3):
            for u in (t[k], Z):
                cols.append(np.concatenate([u, np.cross(arm[k], u)]))
        ab = np.linalg.solve(np.column_stack(cols), np.concatenate([W, np.zeros(3)]))
        out[n] = np.hypot(ab[0::2], ab[1::2])
    return out


def friction_forces(cp: CaPaMan, normal: np.ndarray, s_d: np.ndarray) -> np.ndarray:
    """The true sliding-joint friction (N, 3) [N] along each slider's motion (ASSUMPTION: Coulomb on
    the normal force, regularised by tanh, plus viscous), zero on the legs not in friction_legs."""
    f = cp.friction_coulomb * normal * np.tanh(s_d / cp.friction_v0) + cp.friction_viscous * s_d
    return f * np.asarray(cp.friction_legs, float)


def rigid_torques(cp: CaPaMan, m: Motion) -> np.ndarray:
    """Actuator torques (N, 3) [N m] of the frictionless inverse dynamics (virtual power)."""
    gz = G * Z
    tau = np.einsum("nik,ni->nk", m.jac.P, cp.platform_mass * (m.acc.P + gz))
    tau -= np.einsum("nik,i->nk", m.jac.P, np.asarray(cp.payload_n))
    Ib = np.diag(cp.platform_inertia)
    Iw = m.state.R @ Ib @ np.swapaxes(m.state.R, 1, 2)
    Iw_w = np.einsum("nij,nj->ni", Iw, m.omega)
    moment = np.einsum("nij,nj->ni", Iw, m.alpha) + np.cross(m.omega, Iw_w)
    tau += np.einsum("nik,ni->nk", m.jac.R, moment)
    tau += np.einsum("nlik,nli->nk", m.jac.E, cp.coupler_mass * (m.acc.E + gz))
    tau += np.einsum("nlik,nli->nk", m.jac.bars, cp.bar_mass * (m.acc.bars + gz))
    tau += cp.crank_inertia * m.theta_dd
    return tau


def friction_torques(m: Motion, f: np.ndarray) -> np.ndarray:
    """Actuator torques (N, 3) [N m] that overcome slider friction forces f (N, 3) [N]: J_s^T f."""
    return np.einsum("nlk,nl->nk", m.jac.s, f)


def energy(cp: CaPaMan, m: Motion) -> np.ndarray:
    """Kinetic plus potential energy (N,) [J] of every body, from the bodies' own velocities (for
    the power balance that checks the inverse dynamics independently of its Jacobians)."""
    Ib = np.diag(cp.platform_inertia)
    Iw = m.state.R @ Ib @ np.swapaxes(m.state.R, 1, 2)
    kin = 0.5 * cp.platform_mass * np.sum(m.vel.P**2, axis=1) + 0.5 * np.einsum("ni,nij,nj->n", m.omega, Iw, m.omega)
    kin += 0.5 * cp.coupler_mass * np.sum(m.vel.E**2, axis=(1, 2))
    kin += 0.5 * cp.bar_mass * np.sum(m.vel.bars**2, axis=(1, 2))
    kin += 0.5 * cp.crank_inertia * np.sum(m.theta_d**2, axis=1)
    pot = G * (cp.platform_mass * m.state.P[:, 2] + cp.coupler_mass * m.state.E[..., 2].sum(1)
               + cp.bar_mass * m.state.bars[..., 2].sum(1))
    return kin + pot
