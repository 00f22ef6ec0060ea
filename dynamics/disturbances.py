"""Disturbances of the closed-loop simulation: the milling force at the tool (publication I
Eq. 4), constant tool loads and measurement noise on positions and pressures.

The tool loads are written with CasADi operations of the time t (floats or SX/MX), so the
simulation evaluates them inside its integrator; the noise is pre-sampled per control period
from a seeded generator.

Tool frame: the force and moment are given in the tool frame (TCP frame, rigid with the
platform). The milling cutter frame used below: x = feed direction, z = tool axis pointing out
of the work (towards the spindle), the cutter turning about y (a disc milling cutter, as in
publication I section 3).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from dynamics.mechanics.stewart_dynamics import wrench_at_origin

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from dynamics.expr import ArrayOrExpr, Expr


@dataclass(frozen=True)
class MillingForce:
    """Disc milling cutter (publication I section 3: R = 100 mm, 51 teeth, 85 mm/min feed, 10 mm
    cutting depth, 60 rpm, "about 51 Hz").

    k_c_pa: specific cutting force [N/m^2]. ASSUMPTION: 2.0e9 (2000 N/mm^2, a typical k_c for
    austenitic stainless steel at chip thicknesses of a few hundredths of a millimetre);
    publication I names k_c but gives no value.
    radial_ratio: radial / tangential force ratio. ASSUMPTION: 0.3 (typical for milling;
    publication I's Eq. 4 is a scalar force, it gives no direction).
    radial_depth_m: radial immersion a_e of the cutter; None = the cutting depth a_p.
    ASSUMPTION: Eq. 4 has a single depth a_p, used both as the chip width factor and (here) as
    the radial immersion that sets the engagement arc.
    """

    radius_m: float = 0.100
    teeth: int = 51
    feed_m_s: float = 85e-3 / 60.0
    depth_m: float = 0.010
    spindle_rpm: float = 60.0
    k_c_pa: float = 2.0e9
    radial_ratio: float = 0.3
    radial_depth_m: float | None = None
    phase_rad: float = 0.0

    def __post_init__(self):
        for k in ("radius_m", "feed_m_s", "depth_m", "spindle_rpm", "k_c_pa"):
            if not getattr(self, k) > 0:
                raise ValueError(f"MillingForce.{k} must be positive, got {getattr(self, k)!r}")
        if self.teeth < 1:
            raise ValueError(f"MillingForce.teeth must be >= 1, got {self.teeth}")
        if not 0 < self.engagement_depth_m <= 2 * self.radius_m:
            raise ValueError("MillingForce radial depth must lie in (0, 2 R]")

    @property
    def spindle_rad_s(self) -> float:
        return self.spindle_rpm * 2.0 * math.pi / 60.0

    @property
    def tooth_frequency_hz(self) -> float:
        """Tooth-passing frequency z n / 60 [Hz] (publication I: "about 51 Hz")."""
        return self.teeth * self.spindle_rpm / 60.0

    @property
    def feed_per_tooth_m(self) -> float:
        """f_z = v_f / (z n) [m]."""
        return self.feed_m_s / (self.teeth * self.spindle_rpm / 60.0)

    @property
    def engagement_depth_m(self) -> float:
        return self.depth_m if self.radial_depth_m is None else self.radial_depth_m

    @property
    def engagement_angle_rad(self) -> float:
        """Arc of contact phi_e = arccos(1 - a_e / R) of an up-milling cut from the bottom."""
        return math.acos(1.0 - self.engagement_depth_m / self.radius_m)


def chip_thickness(m: MillingForce, phi: ArrayOrExpr) -> ArrayOrExpr:
    """Chip thickness [m] of a tooth at angle phi in its arc of contact (publication I Eq. 4).

    DERIVED AGAIN (Eq. 4 is garbled in the seed): the tooth of the cutter whose centre has moved
    by f_z since the previous tooth cuts between two circles of radius R; along the ray at angle
    phi from the current centre the distance between them is
        h = R + f_z sin(phi) - sqrt(R^2 - f_z^2 cos^2(phi))  (~ f_z sin(phi) for f_z << R),
    which has the terms of the seed's Eq. 4 (f_x sin(wt + dtheta_i), a square root with R^2 and
    f_z^2, and -R).
    """
    fz = m.feed_per_tooth_m
    R = m.radius_m
    return R + fz * ca.sin(phi) - ca.sqrt(R * R - fz * fz * ca.cos(phi) ** 2)


def milling_force(m: MillingForce, t: ArrayOrExpr) -> Expr:
    """Cutting force on the tool [N] (3,) in the cutter frame at time t [s] (publication I Eq. 4).

    F = sum over the teeth in contact of k_c a_p h_i (-t_i - k_r r_i), tooth i at angle
    phi_i = w t + phase + 2 pi i / z (mod 2 pi), in contact for 0 <= phi_i <= phi_e; its radial
    unit vector r_i = (sin phi, 0, -cos phi) (phi = 0: straight into the work), its cutting
    direction t_i = (cos phi, 0, sin phi). The tangential force opposes the tooth's motion and the
    radial force pushes the cutter back towards its centre.
    """
    w = m.spindle_rad_s
    pe = m.engagement_angle_rad
    pitch = 2.0 * math.pi / m.teeth
    # The teeth in contact are the ones at theta0 + k pitch <= phi_e, theta0 = (w t + phase) mod
    # pitch the angle of the tooth that passed phi = 0 last: at most floor(phi_e / pitch) + 1.
    th = ca.fmod(w * t + m.phase_rad, pitch)
    th = ca.if_else(th < 0, th + pitch, th)
    fx = 0.0
    fz = 0.0
    for k in range(int(math.floor(pe / pitch)) + 1):
        phi = th + k * pitch
        on = phi <= pe
        ft = ca.if_else(on, m.k_c_pa * m.depth_m * ca.fmax(chip_thickness(m, phi), 0.0), 0.0)
        fr = m.radial_ratio * ft
        fx = fx - ft * ca.cos(phi) - fr * ca.sin(phi)
        fz = fz - ft * ca.sin(phi) + fr * ca.cos(phi)
    return ca.vertcat(fx, 0.0, fz)


def milling_force_mean(m: MillingForce) -> np.ndarray:
    """Mean of the cutting force over a tooth period [N] (3,) in the cutter frame: the force's
    slowly varying part (publication I Eq. 4 averaged; what a quasi-static deflection
    compensation offsets, planner.compensation).

    Every tooth sweeps its arc of contact 0..phi_e once per revolution and z teeth pass per
    revolution, so the mean over a tooth period 2 pi / (z w) is
        F_mean = z / (2 pi) * integral_0^phi_e k_c a_p h(phi) (-t(phi) - k_r r(phi)) dphi
    (the terms of :func:`milling_force`, h from :func:`chip_thickness`), integrated by adaptive
    quadrature (scipy.integrate.quad) over the smooth integrand of one tooth.
    """
    from scipy.integrate import quad

    def h(phi: float) -> float:
        return max(float(chip_thickness(m, phi)), 0.0)

    kc = m.k_c_pa * m.depth_m
    pe = m.engagement_angle_rad
    ix = quad(lambda p: -kc * h(p) * (math.cos(p) + m.radial_ratio * math.sin(p)), 0.0, pe, epsabs=0, epsrel=1e-12)[0]
    iz = quad(lambda p: -kc * h(p) * (math.sin(p) - m.radial_ratio * math.cos(p)), 0.0, pe, epsabs=0, epsrel=1e-12)[0]
    return m.teeth / (2.0 * math.pi) * np.array([ix, 0.0, iz])


@dataclass(frozen=True)
class ToolLoad:
    """What acts on the tool: an optional milling force plus a constant force and moment, all in
    the tool frame [N, N m]. ``milling_window_s`` (t0, t1): the cutter is in the work only then
    (None = always), e.g. the path segment of a planned trajectory."""

    milling: MillingForce | None = None
    force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    moment_n_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    milling_window_s: tuple[float, float] | None = None

    @property
    def is_zero(self) -> bool:
        return self.milling is None and not any(self.force_n) and not any(self.moment_n_m)


def tool_wrench(load: ToolLoad, t: ArrayOrExpr) -> tuple[Expr, Expr]:
    """(force (3,), moment (3,)) on the tool at time t in the tool frame."""
    f = ca.DM(np.asarray(load.force_n, float))
    if load.milling is not None:
        fm = milling_force(load.milling, t)
        if load.milling_window_s is not None:
            t0, t1 = load.milling_window_s
            fm = ca.if_else(ca.logic_and(t >= t0, t <= t1), fm, ca.DM.zeros(3))
        f = f + fm
    return f, ca.DM(np.asarray(load.moment_n_m, float)) + 0 * t


def tool_wrench_x4(load: ToolLoad, R: Expr, tool_point: ArrayLike, tool_rotation: ArrayLike, t: ArrayOrExpr) -> Expr:
    """The tool load as a wrench (6,) [N, N m] about the X5 origin in X4 axes: the tool-frame
    force and moment turned by R R_tool and applied at ``tool_point`` (3,) of X5."""
    f, n = tool_wrench(load, t)
    Rt = R @ ca.DM(np.asarray(tool_rotation, float))
    return wrench_at_origin(R, tool_point, Rt @ f, Rt @ n)


def tool_force_numeric(load: ToolLoad, t: ArrayLike) -> np.ndarray:
    """Tool force of ``load`` over a time array t (K,) -> (K, 3) [N] in the tool frame (numpy)."""
    t = np.atleast_1d(np.asarray(t, float))
    f = np.tile(np.asarray(load.force_n, float), (len(t), 1))
    if load.milling is not None:
        fm = milling_force_numeric(load.milling, t)
        if load.milling_window_s is not None:
            t0, t1 = load.milling_window_s
            fm = fm * ((t >= t0) & (t <= t1))[:, None]
        f = f + fm
    return f


def milling_force_numeric(m: MillingForce, t: ArrayLike) -> np.ndarray:
    """milling_force over a time array t (K,) -> (K, 3) [N] (numpy)."""
    ts = ca.SX.sym("t")
    fn = ca.Function("milling", [ts], [milling_force(m, ts)])
    return np.asarray(fn.map(len(np.atleast_1d(t)))(np.atleast_1d(t).reshape(1, -1))).T


@dataclass(frozen=True)
class MeasurementNoise:
    """Noise on the sampled measurements (per control period, seeded).

    position_m: amplitude on the leg positions [m]; pressure_pa: amplitude on the chamber
    pressures [Pa]; pressure_fraction: amplitude as a fraction of each chamber's initial
    pressure (seed 001 Fig. 13: "amplitude equal to 15 % of the initial chamber pressure
    values"), added to pressure_pa. kind: "uniform" (within +- amplitude) or "gaussian"
    (amplitude = standard deviation).
    """

    position_m: float = 0.0
    pressure_pa: float = 0.0
    pressure_fraction: float = 0.0
    kind: str = "uniform"
    seed: int = 0

    def __post_init__(self):
        if self.kind not in ("uniform", "gaussian"):
            raise ValueError(f"MeasurementNoise.kind must be 'uniform' or 'gaussian', got {self.kind!r}")
        for k in ("position_m", "pressure_pa", "pressure_fraction"):
            if not getattr(self, k) >= 0:
                raise ValueError(f"MeasurementNoise.{k} must be >= 0")

    @property
    def is_zero(self) -> bool:
        return self.position_m == 0 and self.pressure_pa == 0 and self.pressure_fraction == 0

    def sample(self, n_periods: int, p_initial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Noise arrays (n_periods, 6) on the leg positions and (n_periods, 12) on [p1; p2]."""
        rng = np.random.default_rng(self.seed)
        amp_p = self.pressure_pa + self.pressure_fraction * np.abs(np.asarray(p_initial, float).reshape(12))

        def draw(shape):
            if self.kind == "uniform":
                return rng.uniform(-1.0, 1.0, shape)
            return rng.standard_normal(shape)

        return self.position_m * draw((n_periods, 6)), amp_p * draw((n_periods, 12))
