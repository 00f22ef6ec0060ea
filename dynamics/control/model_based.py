"""Model-based feedforward + PD control with an impedance filter (seed 001 section 3).

Impedance filter (Eq. 18-19), per leg, discretised with semi-implicit Euler at the period T:
    M_des (l''_e - l''_d) + B_des (l'_e - l'_d) + K_des (l_e - l_d) = F_env,
F_env the measured environment wrench mapped to the legs, J^-T w_env (Eq. 19's K_env (l_env -
l) for a wall that is measured by a force sensor).

Feedforward (Eq. 20-27): the leg forces the desired motion needs,
    F_p = M* l''_e + V* + G* + F_fr*(l'_e)                                (Eq. 4, 24)
evaluated on the controller's model at the reference pose (ASSUMPTION, the thesis' Eq. 75
simplification M(Theta_d) ~ M(Theta): no forward kinematics in the loop), and the valve command
that delivers l'_e against F_p through a critically centred valve without leakage:
    u_ff = l'_e / K_qa(F_p)   (Eq. 25-26 with the linear valve opening C_G = K_v u, i.e. the
    K_1,main branch with K_0,main = 0; retraction derived again, see control.gains).
``load_force="measured"`` takes F_p from the measured chamber pressures, A1 p1 - A2 p2
(Eq. 9c), low-pass filtered (first order, ``load_filter_hz``, default 5 Hz; ASSUMPTION: the seed
names the pressure sensors but not their filtering), instead: the controller then needs the
pressure sensors (seed 001 section 3.1) and their noise reaches the command (Fig. 13).

Feedback (Eq. 28): u_fb = K_v (l'_e - l') + K_p (l_e - l); total (Eq. 29) u = u_ff + u_fb.
Gains: seed 001 section 4, K_p = 4 pi^2, K_v = 4 pi (printed in A/m and A s/m) and the PD's
K_p = 100 pi^2, K_v = 20 pi. ASSUMPTION: read as mA/m and mA s/m (``current_unit`` = 1e-3 A):
taken literally in A/m a 1 mm error would ask for 40 mA, beyond any servovalve coil rating
(the seed's Table 1 valve data are unreadable); the current is divided by the valve's rated
current to give the command.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from dynamics.control.base import ControlContext, Controller, measurement_view, reference_view
from dynamics.control.gains import velocity_gain
from dynamics.hydraulics import friction_force
from dynamics.mechanics.stewart_dynamics import inverse_dynamics_legs, leg_acceleration_bias, leg_kinematics

if TYPE_CHECKING:
    from dynamics.control.base import _View
    from dynamics.expr import Expr


class ModelBasedController(Controller):
    """Seed 001 Eq. 18-29. ``impedance``: (M_des [kg], B_des [N s/m], K_des [N/m]) or None."""

    def __init__(self, kp: float = 4 * math.pi ** 2, kv: float = 4 * math.pi,
                 impedance: tuple[float, float, float] | None = None,
                 feedforward: bool = True, load_force: str = "model", name: str = "model-based",
                 current_unit: float = 1e-3, load_filter_hz: float = 5.0):
        if load_force not in ("model", "measured"):
            raise ValueError(f"load_force must be 'model' or 'measured', got {load_force!r}")
        self.name = name
        self.kp, self.kv = float(kp), float(kv)
        self.impedance = impedance
        self.feedforward = feedforward
        self.load_force = load_force
        self.current_unit = float(current_unit)
        self.load_filter_hz = float(load_filter_hz)

    def n_state(self) -> int:
        return (12 if self.impedance is not None else 0) + (6 if self.load_force == "measured" else 0)

    def initial_state(self, ctx: ControlContext, ref0: np.ndarray, meas0: np.ndarray) -> np.ndarray:
        r = reference_view(np.asarray(ref0, float))
        m = measurement_view(np.asarray(meas0, float))
        z = [np.concatenate([r.l, r.ld])] if self.impedance is not None else []
        if self.load_force == "measured":
            z.append(ctx.cylinder.piston_area_m2 * m.p1 - ctx.cylinder.rod_side_area_m2 * m.p2)
        return np.concatenate(z) if z else np.zeros(0)

    def feedforward_force(self, ctx: ControlContext, r: _View, le_d: Expr, le_dd: Expr, meas: _View) -> Expr:
        """F_p (6,) [N] of Eq. 24-25 (model or measured, see module doc)."""
        model = ctx.model
        _, _, _, J = leg_kinematics(model, r.R, r.p)
        xd = ca.solve(J, le_d)
        xdd = ca.solve(J, le_dd - leg_acceleration_bias(model, r.R, r.p, xd))
        F = inverse_dynamics_legs(model, r.R, r.p, xd, xdd, r.g, ca.DM.zeros(6))
        return F + friction_force(ctx.cylinder.friction, le_d)

    def law(self, ctx: ControlContext, z: Expr, meas: Expr, ref: Expr) -> tuple[Expr, Expr]:
        m, r = measurement_view(meas), reference_view(ref)
        T = ctx.period
        ni = 12 if self.impedance is not None else 0
        if self.impedance is not None:
            Md, Bd, Kd = self.impedance
            _, _, _, J = leg_kinematics(ctx.model, r.R, r.p)
            F_env = ca.solve(J.T, m.w_env)
            le, led = z[0:6], z[6:12]
            ledd = r.ldd + (Bd * (r.ld - led) + Kd * (r.l - le) + F_env) / Md
            led_n = led + T * ledd
            le_n = le + T * led_n
            z_next = ca.vertcat(le_n, led_n)
            # the filter's value at this sample drives the loop (no extra delay)
            le, led = le_n, led_n
        else:
            le, led, ledd = r.l, r.ld, r.ldd
            z_next = ca.DM.zeros(0)
        u = (self.kv * (led - m.ld) + self.kp * (le - m.l)) * (self.current_unit / ctx.valve.rated_current_a)
        if self.load_force == "measured":
            cyl = ctx.cylinder
            a = float(np.exp(-2.0 * np.pi * self.load_filter_hz * T))
            Fm = a * z[ni:ni + 6] + (1 - a) * (cyl.piston_area_m2 * m.p1 - cyl.rod_side_area_m2 * m.p2)
            z_next = ca.vertcat(z_next, Fm)
        if self.feedforward:
            F = Fm if self.load_force == "measured" else self.feedforward_force(ctx, r, led, ledd, m)
            cyl, valve, supply = ctx.cylinder, ctx.valve, ctx.supply
            k_out = velocity_gain(cyl, valve, supply, F, True)
            k_in = velocity_gain(cyl, valve, supply, F, False)
            u = u + ca.if_else(led >= 0, led / k_out, led / k_in)
        return u, z_next


def pd_controller(kp: float = 100 * math.pi ** 2, kv: float = 20 * math.pi) -> ModelBasedController:
    """The PD of seed 001 Fig. 11-12 (K_p = 100 pi^2, K_v = 20 pi, Eq. 28 alone, no feedforward)."""
    return ModelBasedController(kp=kp, kv=kv, impedance=None, feedforward=False, name="pd")
