"""Model-based feedforward + PD control with an impedance filter (seed 001 section 3).

Leg commands (``commanded_legs``): from the desired platform pose and twist of the reference by
the controller's own inverse kinematics (Eq. C1, A1), so that an error in the joint locations of
its model (Fig. 12) gives wrong leg commands, as on a real machine.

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
A valve with null leakage (or underlap) gets the steady command of its real edges instead,
control.gains.steady_command (Eq. 20-25 without the neglect of the leakage, Eq. 21): the
leakage-free u_ff has no term that holds a load at rest, and a leaking bridge at null holds
(A1 - A2)(ps + pt)/2, not the load (on the IWR the legs drifted 0.5 mm by it). With
``load_force="measured"`` the leakage-free form is kept (ASSUMPTION: a holding term computed from
the measured force would feed the pressures back on themselves; the seed-001 robot's valve has no
leakage).
``load_force="measured"`` takes F_p from the measured chamber pressures, A1 p1 - A2 p2
(Eq. 9c), low-pass filtered (first order, ``load_filter_hz``, default 5 Hz; ASSUMPTION: the seed
names the pressure sensors but not their filtering), instead: the controller then needs the
pressure sensors (seed 001 section 3.1) and their noise reaches the command (Fig. 13).

Feedback (Eq. 28): u_fb = K_v (l'_e - l') + K_p (l_e - l); total (Eq. 29) u = u_ff + u_fb.
Gains: seed 001 section 4, K_p = 4 pi^2, K_v = 4 pi (printed in A/m and A s/m) and the PD's
K_p = 100 pi^2, K_v = 20 pi. ASSUMPTION: read as mA/m and mA s/m (``current_unit`` = 1e-3 A):
taken literally in A/m a 1 mm error would ask for 40 mA, beyond any servovalve coil rating
(the seed's Table 1 valve data are unreadable); the current is divided by the valve's rated
current to give the command. These literal gains are ``ModelBasedController``'s defaults (the
seed-001 cases); ``model_based_controller`` (the ``model-based`` of the CLI) designs K_p for the
seed's 1 s settling time on the plant at hand (``settling_gain``).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from dynamics.control.base import ControlContext, Controller, measurement_view, reference_view
from dynamics.control.gains import kp_rule_of_thumb, steady_command, velocity_gain
from dynamics.control.linear import estimate_leg_plant
from dynamics.hydraulics import friction_force
from dynamics.mechanics.stewart_dynamics import inverse_dynamics_legs, leg_acceleration_bias, leg_kinematics

if TYPE_CHECKING:
    from dynamics.control.base import _View
    from dynamics.expr import Expr
    from dynamics.mechanics.stewart_dynamics import StewartModel


def commanded_legs(model: StewartModel, r: _View) -> tuple[Expr, Expr, Expr, Expr]:
    """The leg commands of the desired platform motion by the controller's own inverse kinematics
    (seed 001 section 3.1: "to compute desired actuator length trajectories from desired
    Cartesian trajectories of the moving platform, the feedforward controller uses the mechanism
    inverse kinematics", Appendix C Eq. C1, and Eq. A1): l_d = |p + R b - a|, l'_d = J x'_d,
    l''_d = J x''_d + J' x'_d, all on the controller's model (joint locations a, b). With the
    plant's own model these are the reference's legs (to the forward-kinematics tolerance); with
    wrong joint locations (Fig. 12) the legs are computed from the wrong locations. Returns
    (l_d, l'_d, l''_d, J) (6,), (6,), (6,), (6, 6)."""
    L, _, _, J = leg_kinematics(model, r.R, r.p)
    ld = J @ r.xd
    ldd = J @ r.xdd + leg_acceleration_bias(model, r.R, r.p, r.xd)
    return L, ld, ldd, J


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
        m = measurement_view(np.asarray(meas0, float))
        if self.impedance is not None:
            l0, ld0, _, _ = commanded_legs(ctx.model, reference_view(ca.DM(np.asarray(ref0, float))))
            z = [np.concatenate([np.asarray(l0).ravel(), np.asarray(ld0).ravel()])]
        else:
            z = []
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
        l_d, ld_d, ldd_d, J = commanded_legs(ctx.model, r)
        if self.impedance is not None:
            Md, Bd, Kd = self.impedance
            F_env = ca.solve(J.T, m.w_env)
            le, led = z[0:6], z[6:12]
            ledd = ldd_d + (Bd * (ld_d - led) + Kd * (l_d - le) + F_env) / Md
            led_n = led + T * ledd
            le_n = le + T * led_n
            z_next = ca.vertcat(le_n, led_n)
            # the filter's value at this sample drives the loop (no extra delay)
            le, led = le_n, led_n
        else:
            le, led, ledd = l_d, ld_d, ldd_d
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
            if self.load_force == "model" and (valve.leakage > 0 or valve.underlap > 0):
                # the valve's leakage (or underlap) edges kept: Eq. 20-25 solved by Newton
                u = u + steady_command(cyl, valve, supply, led, F)
            else:
                k_out = velocity_gain(cyl, valve, supply, F, True)
                k_in = velocity_gain(cyl, valve, supply, F, False)
                u = u + ca.if_else(led >= 0, led / k_out, led / k_in)
        return u, z_next


def pd_controller(kp: float = 100 * math.pi ** 2, kv: float = 20 * math.pi) -> ModelBasedController:
    """The PD of seed 001 Fig. 11-12 (K_p = 100 pi^2, K_v = 20 pi, Eq. 28 alone, no feedforward)."""
    return ModelBasedController(kp=kp, kv=kv, impedance=None, feedforward=False, name="pd")


def settling_gain(k_qa: float, kv_unit: float, settling_time_s: float = 1.0) -> float:
    """Position gain K_p [1/m of unit command] of Eq. 28 for seed 001 section 4's design target, a
    settling time t_s (2 %) of ``settling_time_s``, on a valve-controlled leg (a velocity source,
    l' = K_qa u) with the velocity gain K_v (``kv_unit`` [s/m of unit command]) and an exact
    feedforward: the error obeys e' = -K_qa (K_v e' + K_p e), a first-order lag of time constant
    tau = (1 + K_qa K_v) / (K_qa K_p), and t_s = 4 tau gives
        K_p = 4 (1 + K_qa K_v) / (K_qa t_s).
    DERIVED here: the seed's own numbers (K_p = 4 pi^2, K_v = 4 pi) are omega^2 and 2 zeta omega of
    a double integrator (an actuator that sets acceleration, which a valve does not)."""
    return 4.0 * (1.0 + k_qa * kv_unit) / (k_qa * settling_time_s)


def model_based_controller(ctx: ControlContext, ref0: np.ndarray, settling_time_s: float = 1.0,
                           damping: float = 0.05) -> ModelBasedController:
    """The ``model-based`` controller of ``stiffplan simulate``: Eq. 18-29 with the seed's K_v
    (4 pi mA s/m) and K_p designed for the plant at hand by ``settling_gain`` (t_s = 1 s, the
    seed's target) from the mean leg velocity gain K_qa at the start pose, capped at seed 000's
    rule of thumb 2 delta_n omega_n / (3 K_qa) (``p_controller``'s gain, a resonance margin).

    Why not the seed's K_p = 4 pi^2 mA/m: on the IWR (10 mA valve, K_qa about 0.09 m/s) it gives a
    loop time constant of about 3 s, so any feedforward error of 1e-4 of the rated current leaves
    25 um of leg error for seconds (issue 15: the legs drifted 0.5 mm on the example's slow line).
    The seed's literal gains stay the default of ``ModelBasedController`` (its Fig. 10-13 cases)."""
    est = estimate_leg_plant(ctx, ref0, damping)
    k_qa = float(np.mean(np.concatenate([est.k_qa_out, est.k_qa_in])))
    base = ModelBasedController()
    to_unit = base.current_unit / ctx.valve.rated_current_a
    kp_unit = settling_gain(k_qa, base.kv * to_unit, settling_time_s)
    cap = float(np.min(kp_rule_of_thumb(est.damping, est.omega_n[0], np.maximum(est.k_qa_out, est.k_qa_in))))
    kp_unit = min(kp_unit, cap)
    return ModelBasedController(kp=kp_unit / to_unit, kv=base.kv)
