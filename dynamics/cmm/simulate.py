"""Closed-loop simulation of one CMM 2-DOF system and seed 000's experiments (section 5).

Plant (12 states: theta (2), theta' (2), p1 (2), p2 (2), spool (2), spool rate (2)), per joint
one valve command driving the joint's ``count`` cylinders (each with its own valve, same
command):
- valve: dynamics.hydraulics.valve_flows (orifice law, critically centred Moog 30-417 of
  cmm.toml) and spool_rhs (second-order spool);
- cylinders: pressure_rates (seed 001 Eq. 9) at the stroke x(theta) and rate A_h theta',
  piston_force plus a viscous friction b = 2 delta_n K_h / omega_n (ASSUMPTION: the damping of
  the seed's identified third-order model, cmm.toml [identified], put into the plant as the
  damper of a one-mass oscillator on the joint's oil column);
- mechanism: M(theta) theta'' = A_h^T (n F) - G(theta) (seed 000 Eq. 7, no Coriolis terms);
- the valve's hysteresis as a play (backlash) of full width H (cmm.toml) between the held
  command and the spool's command, updated once per period;
- the resolver: theta rounded to 0.0055 deg (16 bit).
Integration: dynamics.integrate's implicit trapezoid, 4 steps per 2 ms period, the periods run by
``Function.mapaccum`` (no Python loop); tests/test_cmm.py compares it with CVODES.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np

from dynamics.cmm.control import JointGainSet, JointPairController
from dynamics.cmm.description import CmmDescription
from dynamics.cmm.mechanics import JointPair, joint_pair, oil_stiffness, static_forces
from dynamics.hydraulics import piston_force, pressure_rates, spool_rhs, valve_flows
from dynamics.integrate import Trapezoid, period_step

DEG = math.pi / 180.0


@dataclass(frozen=True)
class PlantContext:
    """What the controller is told: the control period [s]."""

    period: float


def plant_rhs(pair: JointPair) -> ca.Function:
    """rhs(x, u, p) -> x' of the module doc's plant (p empty)."""
    desc = pair.desc
    valve, supply = desc.servo_valve(), desc.hydraulic_supply()
    x = ca.SX.sym("x", 12)
    u = ca.SX.sym("u", 2)
    q, qd, p1, p2, s, sd = x[0:2], x[2:4], x[4:6], x[6:8], x[8:10], x[10:12]
    xs = pair.stroke_position(q)
    A = pair.ah_fun(q)
    vs = A @ qd
    damping = plant_damping(pair)
    out_p1: list[Any] = []
    out_p2: list[Any] = []
    out_s: list[Any] = []
    out_sd: list[Any] = []
    force: list[Any] = []
    for k in range(2):
        cyl = pair.cylinder(k)
        qa, qb = valve_flows(valve, s[k], supply.pressure_pa, supply.tank_pressure_pa, p1[k], p2[k])
        r1, r2 = pressure_rates(cyl, xs[k], vs[k], p1[k], p2[k], qa, qb)
        ds, dsd = spool_rhs(valve, s[k], sd[k], u[k])
        out_p1.append(r1)
        out_p2.append(r2)
        out_s.append(ds)
        out_sd.append(dsd)
        force.append(pair.counts()[k] * (piston_force(cyl, xs[k], vs[k], p1[k], p2[k]) - damping[k] * vs[k]))
    tau = A.T @ ca.vertcat(*force) - pair.g_fun(q)
    qdd = ca.solve(pair.m_fun(q), tau)
    xdot = ca.vertcat(qd, qdd, *out_p1, *out_p2, *out_s, *out_sd)
    return ca.Function("cmm_plant", [x, u, ca.SX.sym("p", 0)], [xdot])


def plant_damping(pair: JointPair) -> np.ndarray:
    """Viscous friction b (2,) [N s/m] per cylinder: 2 delta_n K_h / (n omega_n) (module doc)."""
    from dynamics.cmm.gains import joint_plant
    kh = oil_stiffness(pair, pair.pose)
    out = []
    for k, j in enumerate(pair.joints):
        w, dn, _, _ = joint_plant(pair.desc, j)
        out.append(2 * dn * kh[k] / (pair.counts()[k] * w))
    return np.array(out)


def rest_state(pair: JointPair, q: np.ndarray) -> np.ndarray:
    """The plant at rest at q: pressures that hold the static forces with p1 + p2 at the null of a
    critically centred valve (p1 A1 - p2 A2 = F, p1 + p2 = p_s + p_t), spools centred."""
    supply = pair.desc.hydraulic_supply()
    F = static_forces(pair, q)
    p1, p2 = np.zeros(2), np.zeros(2)
    for k in range(2):
        cyl = pair.cylinder(k)
        a1, a2 = cyl.piston_area_m2, cyl.rod_side_area_m2
        tot = supply.pressure_pa + supply.tank_pressure_pa
        p1[k] = (F[k] + a2 * tot) / (a1 + a2)
        p2[k] = tot - p1[k]
    return np.concatenate([q, np.zeros(2), p1, p2, np.zeros(4)])


@dataclass(frozen=True)
class Run:
    """A simulated run: t (K,) [s] at the periods' ends; theta, theta_ref (K, 2) [rad]; error
    theta_ref - theta as the resolver reads it (K, 2) [rad]; command (K, 2) (fraction of the
    rated current, after the play)."""

    t: np.ndarray
    theta: np.ndarray
    theta_ref: np.ndarray
    error: np.ndarray
    command: np.ndarray

    def error_deg(self) -> np.ndarray:
        return self.error / DEG

    def peak_error_deg(self, joint: int, t0: float, t1: float = math.inf) -> float:
        """max |error| [deg] of a joint over t0 <= t <= t1."""
        m = (self.t >= t0) & (self.t <= t1)
        return float(np.abs(self.error[m, joint]).max() / DEG)


@lru_cache(maxsize=8)
def _loop(pair: JointPair, controller: JointPairController, n: int, period: float, substeps: int) -> ca.Function:
    """(x0, z0, w0, R) -> (X, E, W): n periods by mapaccum (module doc)."""
    res = pair.desc.control.resolver_resolution_deg * DEG
    play = pair.desc.valve.hysteresis_percent / 100.0
    step = period_step(plant_rhs(pair), period, 1, Trapezoid(substeps=substeps))
    ctx = PlantContext(period)
    x: Any = ca.MX.sym("x", 12)
    z: Any = ca.MX.sym("z", controller.n_state())
    w: Any = ca.MX.sym("w", 2)
    r: Any = ca.MX.sym("r", 4)
    q_meas = ca.floor(x[0:2] / res + 0.5) * res
    meas = ca.vertcat(q_meas, x[2:4])
    law: tuple[Any, Any] = controller.law(ctx, z, meas, r)
    u, z_next = law
    w_next = ca.fmin(ca.fmax(w, u - play / 2), u + play / 2)  # the play of the module doc
    cmd = ca.fmin(ca.fmax(w_next, -1.0), 1.0)
    xf, _ = step(x, cmd, ca.MX(0, 1))
    one = ca.Function("cmm_period", [ca.vertcat(x, z, w), r], [ca.vertcat(xf, z_next, w_next), r[0:2] - q_meas, cmd])
    return one.mapaccum("cmm_loop", n)


def simulate(pair: JointPair, controller: JointPairController, t: np.ndarray, q_ref: np.ndarray,
             qd_ref: np.ndarray, substeps: int = 4) -> Run:
    """Run the closed loop along the reference (K, 2) [rad, rad/s] sampled at t (K,) [s], uniform
    steps of the control period, starting at rest on q_ref[0]."""
    period = float(t[1] - t[0])
    K = len(t)
    x0 = rest_state(pair, np.asarray(q_ref[0], float))
    z0 = controller.initial_state(PlantContext(period), np.concatenate([q_ref[0], qd_ref[0]]), x0[0:4])
    loop = _loop(pair, controller, K, period, substeps)
    R = np.vstack([np.asarray(q_ref, float).T, np.asarray(qd_ref, float).T])
    S, E, U = loop(np.concatenate([x0, z0, np.zeros(2)]), R)
    S, E, U = np.asarray(S), np.asarray(E), np.asarray(U)
    return Run(t + period, S[0:2].T, np.asarray(q_ref, float), E.T, U.T)


def joint_gains(desc: CmmDescription, joint: str, kind: str) -> JointGainSet:
    """Gains in model units from cmm.toml: ``table2`` (the phase-lag P of Eq. 14 with Table 2's
    KP_p, KP_n, the design frequency's tau, P_d and K_a), ``acc-fb`` (P with Table 2's KP_p, KP_n
    and the K_a of ``acc_fb_gain``, Fig. 21) or ``p`` (plain P at the rule-of-thumb gain of
    section 5.1, P_d, no K_a)."""
    c, u_max = desc.control, desc.valve.rated_current_ma
    per_rad = 1.0 / (u_max * DEG)  # mA/deg -> unit command per rad
    kd = c.pd_ma_s_deg[joint] * per_rad
    if kind == "p":
        kp = c.kp_rule_ma_deg[joint] * per_rad
        return JointGainSet(kp, kp, 0.0, kd)
    if kind == "acc-fb":  # Fig. 21: the P loop with acceleration feedback at Table 2's KP_p, KP_n
        return JointGainSet(c.kp_p_ma_deg[joint] * per_rad, c.kp_n_ma_deg[joint] * per_rad, 0.0, kd,
                            acc_fb_gain(desc, joint))
    tau = 2.0 / (2 * math.pi * c.phase_lag_design_hz[joint])
    return JointGainSet(c.kp_p_ma_deg[joint] * per_rad, c.kp_n_ma_deg[joint] * per_rad, tau, kd,
                        c.ka_ma_s2_deg[joint] * per_rad)


def acc_fb_gain(desc: CmmDescription, joint: str) -> float:
    """K_a [unit command per rad/s^2] of seed 000 Eq. 19 for the effective damping at which the rule
    of thumb KP = 2 delta omega_n / (3 K_qa) gives Table 2's KP_p: delta = delta_n KP_p / KP_rule
    (section 5.4: "the corresponding position loop gain is increased twice"). DEPARTURE: Table 2
    prints K_a = 0.013 mA s^2/deg for the CRO; on this model (K_qa about 1 deg/s/mA, delta_n 0.39)
    Eq. 19 gives that gain only 0.04 of damping and the loop at KP = 3.2 mA/deg rings (docs/
    validation.md); this gain is 0.13 mA s^2/deg."""
    from dynamics.cmm.gains import joint_plant
    from dynamics.control.gains import acceleration_gain
    w, dn, kqa, _ = joint_plant(desc, joint)
    c = desc.control
    target = dn * c.kp_p_ma_deg[joint] / c.kp_rule_ma_deg[joint]
    return acceleration_gain(target, dn, kqa, w)


def pair_controller(desc: CmmDescription, pair: JointPair, kinds: tuple[str, str], decouple: bool = False,
                    name: str = "") -> JointPairController:
    """The controller of a pair with the gain kinds of ``joint_gains`` per joint; ``decouple``
    adds Eq. 18 on the tilt with K_qa_cyl3 the mean of the tilt cylinder's gains at the test pose."""
    from dynamics.cmm.mechanics import velocity_gains
    g = (joint_gains(desc, pair.joints[0], kinds[0]), joint_gains(desc, pair.joints[1], kinds[1]))
    if not decouple:
        return JointPairController(name or "phase-lag", g)
    vg = velocity_gains(pair, pair.pose)
    return JointPairController(name or "decoupled", g, pair, 0.5 * float(vg.cyl_out[1] + vg.cyl_in[1]))


def _ramp_profile(t: np.ndarray, rate: float, t_start: float, t_turn: float,
                  t_stop: float) -> tuple[np.ndarray, np.ndarray]:
    """Position offset and rate of a +rate / -rate triangle: up from t_start to t_turn, down to t_stop."""
    v = np.where((t >= t_start) & (t < t_turn), rate, np.where((t >= t_turn) & (t < t_stop), -rate, 0.0))
    x = np.concatenate([[0.0], np.cumsum(v[:-1]) * (t[1] - t[0])])
    return x, v


@dataclass(frozen=True)
class Experiment:
    """One of seed 000's experiments' runs, labelled."""

    label: str
    run: Run


def step_response(desc: CmmDescription, pair_name: str, joint: str, kinds: tuple[str, str], step_deg: float = 0.2,
                  duration: float = 5.0, t_step: float = 0.5) -> Run:
    """A step of ``step_deg`` in one joint at t_step, the other held (sections 5.2, 5.4: Figs 14, 15,
    22, 23; ASSUMPTION: the step size, the seed's figures being missing)."""
    pair = joint_pair(desc, pair_name)  # type: ignore[arg-type]
    T = desc.control.period_s
    t = np.arange(0.0, duration, T)
    k = pair.joints.index(joint)
    q = np.tile(pair.pose, (len(t), 1))
    q[t >= t_step, k] += step_deg * DEG
    return simulate(pair, pair_controller(desc, pair, kinds), t, q, np.zeros_like(q))


def coupled_tracking(desc: CmmDescription, decouple: bool, rate_deg_s: float = 0.1, duration: float = 9.0) -> Run:
    """Sections 5.2-5.3 (Figs 17-20): the lift at +/- rate (up 1-5 s, down 5-9 s... as a triangle),
    the tilt reference held; with ``decouple`` the tilt gets Eq. 18's term."""
    pair = joint_pair(desc, "lift-tilt")
    T = desc.control.period_s
    t = np.arange(0.0, duration, T)
    x, v = _ramp_profile(t, rate_deg_s * DEG, 0.5, 0.5 + (duration - 1.0) / 2, duration - 0.5)
    q = np.tile(pair.pose, (len(t), 1))
    qd = np.zeros_like(q)
    q[:, 0] += x
    qd[:, 0] = v
    return simulate(pair, pair_controller(desc, pair, ("table2", "table2"), decouple), t, q, qd)
