"""Accuracy of the closed-loop simulation's integration (issue 16, item 2) and the cavitation check
on every integration step (item 3): the default fixed-step trapezoid against CVODES (a second
method, error-controlled), step halving, volume and energy balances of a leg move (state
functions against the integrated flows and powers), the stick-slip detector on a known signal,
and cavitation between the 2 ms samples."""
import dataclasses

import casadi as ca
import numpy as np
import pytest

from dynamics.description import load_robot
from dynamics.hybrid_plant import iwr_plant, load_platform_dynamics
from dynamics.hydraulics import (chamber_compliances, chamber_volumes, edge_flows, friction_force, piston_force,
                                 pressure_rates)
from dynamics.hydraulics.supply import cavitation
from dynamics.mechanics.rigid_body import RigidBody
from dynamics.oscillation import sustained_oscillation
from dynamics.simulate import SimSettings, spool_transition, trapezoid_period, trapezoid_period_frozen
from dynamics.trajectory import leg_move as home_leg_move
from planner.validate import ValidationSettings, validate_trajectory

T = 0.002
FORMER_DEFAULT = SimSettings(substeps=4, newton_iterations=2, jacobian="chunk")  # before issue 16


@pytest.fixture(scope="module")
def robot():
    return load_robot("iwr")


def leg_move(robot, K=400, dl=0.01, dur=0.6, payload_kg=0.0):
    """A Trajectory from the robot's home (serial joints fixed): the six legs move by
    dl * (1, -0.5, 0.8, -1, 0.3, 0.6) [m] along a quintic in ``dur`` [s], then hold; K samples
    at 2 ms. Slow legs (a few mm/s) cross the friction's falling branch: stick-slip."""
    t = np.arange(K) * T
    s = np.clip(t / dur, 0, 1)
    sh, shd = s ** 3 * (10 - 15 * s + 6 * s ** 2), 30 * s ** 2 * (1 - s) ** 2 / dur
    shdd = 60 * s * (1 - s) * (1 - 2 * s) / dur ** 2
    return home_leg_move(robot.home, robot.n_serial, robot.full_joint_names, t, sh, shd, shdd,
                    np.array([1.0, -0.5, 0.8, -1.0, 0.3, 0.6]) * dl, T)


@pytest.fixture(scope="module")
def runs(robot):
    """The leg move validated with CVODES, the default, the default at half the step, the former
    default."""
    tr = leg_move(robot)
    out = {}
    for name, sim in (("cvodes", SimSettings(integrator="cvodes")), ("default", SimSettings()),
                      ("half", SimSettings(substeps=2 * SimSettings().substeps)), ("former", FORMER_DEFAULT)):
        # the quintic's jerk (2.8 m/s^3) is beyond the legs' limit: the integration is the subject here
        out[name] = validate_trajectory(robot, tr, ValidationSettings(sim=sim, check_input=False))
    return out


def _figures(rep):
    return np.array([rep.max_leg_error_m, rep.max_tool_error_m, rep.p_min_pa, rep.p_max_pa])


def test_default_scheme_within_5_percent_of_cvodes(runs):
    """Max leg error, max tool error, pressure extremes of the default trapezoid within 5 % of
    CVODES (reltol 1e-8); the stick-slip ripple at CVODES' frequency within 5 %. The former
    default (4 substeps, Newton matrix held over 250 periods) missed the leg error by 28 % and
    put the ripple at 99 Hz instead of about 159 Hz."""
    ref, new, old = runs["cvodes"], runs["default"], runs["former"]
    assert ref.sim.success and new.sim.success
    assert ref.sim.settings.integrator == "cvodes" and new.sim.settings.integrator == "trapezoid"
    rel = np.abs(_figures(new) / _figures(ref) - 1)
    assert np.all(rel < 0.05), rel
    assert ref.max_leg_error_m > 1e-5  # a real tracking error, not a trivial comparison
    assert ref.stick_slip.occurred and new.stick_slip.occurred
    assert abs(new.stick_slip.frequency_hz / ref.stick_slip.frequency_hz - 1) < 0.05
    assert new.warnings and "stick-slip" in new.warnings[0]
    # the test would have caught the defect of issue 16
    assert old.max_leg_error_m / ref.max_leg_error_m - 1 > 0.05
    assert abs(old.stick_slip.frequency_hz / ref.stick_slip.frequency_hz - 1) > 0.2


def test_halving_the_step_changes_the_tool_error_by_less_than_2_percent(runs):
    a, b = runs["default"], runs["half"]
    assert b.sim.settings.step_s == pytest.approx(a.sim.settings.step_s / 2)
    assert abs(b.max_tool_error_m / a.max_tool_error_m - 1) < 0.02
    assert abs(b.max_leg_error_m / a.max_leg_error_m - 1) < 0.05


# ---------------------------------------------------------------------------------------------
# One leg: volume and energy balances
# ---------------------------------------------------------------------------------------------
M_LEG = 20.0  # kg moved by the leg (a sixth of the IWR platform), against gravity along the leg
G = 9.80665


def _leg_rhs(plant):
    """One valve + cylinder + mass (seed 001 Eq. 9-10 through dynamics.hydraulics) with the
    integrals the balances need as extra states: [x, v, p1, p2, int Q1, int Q2, E_in, E_orifice,
    E_friction, E_leak, E_compression, int p1 C1', int p2 C2'] (SI). u = [spool opening (6, the
    first used); gravity (3, unused)] as dynamics.simulate's period functions pass it."""
    cyl, valve, sup = plant.cylinder, plant.valve, plant.supply
    x = ca.SX.sym("x", 13)
    u = ca.SX.sym("u", 9)
    xs, v, p1, p2 = x[0], x[1], x[2], x[3]
    ps, pt = sup.pressure_pa, sup.tank_pressure_pa
    qpa, qat, qpb, qbt = edge_flows(valve, u[0], ps, pt, p1, p2)
    q1, q2 = qpa - qat, qpb - qbt
    d1, d2 = pressure_rates(cyl, xs, v, p1, p2, q1, q2)
    acc = (piston_force(cyl, xs, v, p1, p2) - M_LEG * G) / M_LEG
    c1, c2 = chamber_compliances(cyl, xs)
    p_in = ps * (qpa + qpb) - pt * (qat + qbt)  # hydraulic power from the supply, minus the return's
    orifice = qpa * (ps - p1) + qat * (p1 - pt) + qpb * (ps - p2) + qbt * (p2 - pt)
    xdot = ca.vertcat(v, acc, d1, d2, q1, q2, p_in, orifice, friction_force(cyl.friction, v) * v,
                      cyl.leakage_m3_s_pa * (p1 - p2) ** 2, p1 * c1 * d1 + p2 * c2 * d2,
                      p1 * ca.jacobian(c1, xs) * v, p2 * ca.jacobian(c2, xs) * v)
    return ca.Function("leg", [x, u, ca.SX.sym("p", 0)], [xdot])


def _leg_balances(plant, sim: SimSettings, move=0.01, dur=1.5, n=900, kp=60.0):
    """A 10 mm move of one leg under P control (quintic reference in ``dur``), ``n`` periods with
    the scheme of ``sim``. Returns (energy residual / the energy turned over by the actuator,
    volume residual of each chamber / its compression term, the compression term / the flow)."""
    cyl, sup = plant.cylinder, plant.supply
    rhs = _leg_rhs(plant)
    spool = spool_transition(plant.valve, T / sim.substeps)
    A1, A2 = cyl.piston_area_m2, cyl.rod_side_area_m2
    dn = (A1 * sup.pressure_pa - A2 * sup.tank_pressure_pa - M_LEG * G) / (A1 + A2)
    x = np.zeros(13)
    x[0], x[2], x[3] = 0.1, sup.pressure_pa - dn, sup.tank_pressure_pa + dn  # at rest, forces balanced
    x0, y, g = x.copy(), np.zeros(12), np.zeros(3)
    if sim.jacobian == "period":
        step = trapezoid_period(rhs, T, sim.substeps, sim.newton_iterations, False, spool)
    else:
        frozen, jac = trapezoid_period_frozen(rhs, T, sim.substeps, sim.newton_iterations, spool)
        Winv = np.linalg.inv(np.eye(13) - 0.5 * T / sim.substeps * np.asarray(jac(x, np.zeros(9))))
    for k in range(n):
        if sim.jacobian == "chunk" and k and k % sim.chunk == 0:  # renewed per chunk, as dynamics.simulate
            Winv = np.linalg.inv(np.eye(13) - 0.5 * T / sim.substeps * np.asarray(jac(x, np.concatenate([y[:6], g]))))
        r = min(k * T / dur, 1.0)
        c = np.zeros(6)
        c[0] = np.clip(kp * (x0[0] + move * r ** 3 * (10 - 15 * r + 6 * r * r) - x[0]), -1, 1)
        a, b, _ = step(x, y, c, g) if sim.jacobian == "period" else frozen(x, y, c, g, Winv)
        x, y = np.asarray(a).ravel(), np.asarray(b).ravel()
    assert abs(x[0] - x0[0] - move) < 1e-4  # the move happened
    d_mech = 0.5 * M_LEG * (x[1] ** 2 - x0[1] ** 2) + M_LEG * G * (x[0] - x0[0])
    # hydraulic power in = kinetic + potential + friction + orifice + leakage + compressed fluid
    res_e = x[6] - (d_mech + x[7] + x[8] + x[9] + x[10])
    scale = abs(d_mech) + x[8] + x[9] + abs(x[10])  # what the actuator turns over (orifices aside)
    (V10, V20), (V1, V2) = chamber_volumes(cyl, x0[0]), chamber_volumes(cyl, x[0])
    (C10, C20), (C1, C2) = chamber_compliances(cyl, x0[0]), chamber_compliances(cyl, x[0])
    # int Q dt = chamber volume change + compressed volume change (d(C p) - p dC) (+ leakage, 0 here)
    comp1 = C1 * x[2] - C10 * x0[2] - x[11]
    comp2 = C2 * x[3] - C20 * x0[3] - x[12]
    res1 = x[4] - (V1 - V10 + comp1)
    res2 = x[5] - (V2 - V20 + comp2)
    return res_e / scale, (res1 / comp1, res2 / comp2), abs(comp1 / x[4])


def test_leg_move_volume_and_energy_balances_close_within_1_percent(robot):
    """A slow 10 mm move of one IWR leg (seconds of creeping through the friction's falling
    branch): with the default scheme the energy and both chambers' volume balances close within
    1 % (the volume residual against the compressibility term itself, which is over 1 % of the
    flow, so the balance needs it); the former default left 5 % of the energy unexplained."""
    plant = iwr_plant(robot, load_platform_dynamics("iwr"))
    assert plant.cylinder.leakage_m3_s_pa == 0.0  # the leakage term is then zero (its integral is kept)
    e, (v1, v2), comp = _leg_balances(plant, SimSettings())
    assert abs(e) < 0.01 and abs(v1) < 0.01 and abs(v2) < 0.01, (e, v1, v2)
    assert comp > 0.01
    e_old, _, _ = _leg_balances(plant, FORMER_DEFAULT)
    assert abs(e_old) > 0.02


# ---------------------------------------------------------------------------------------------
# Stick-slip detector
# ---------------------------------------------------------------------------------------------
def test_sustained_oscillation_detector_on_known_signals():
    t = np.arange(0, 2, T)
    rng = np.random.default_rng(7)
    ramp = 1e-4 * t
    burst = ((t > 0.5) & (t < 1.2)) * 3e-6 * np.sin(2 * np.pi * 131.0 * t)
    x = np.column_stack([ramp, ramp + burst + 2e-7 * rng.standard_normal(len(t))])
    o = sustained_oscillation(t, x, 1e-6)
    assert o.occurred and o.channel == 1
    assert o.frequency_hz == pytest.approx(131.0, rel=0.01)
    assert 0.4 <= o.start_s <= 0.55 and 1.15 <= o.end_s <= 1.3
    assert 2e-6 < o.amplitude < 3.2e-6
    assert not sustained_oscillation(t, x, 5e-6).occurred  # below the amplitude threshold
    short = np.column_stack([ramp + ((t > 0.5) & (t < 0.6)) * 3e-6 * np.sin(2 * np.pi * 131.0 * t)])
    assert not sustained_oscillation(t, short, 1e-6).occurred  # 0.1 s is not sustained
    assert not sustained_oscillation(t, np.column_stack([1e-5 * rng.standard_normal(len(t))]), 1e-6).occurred


# ---------------------------------------------------------------------------------------------
# Cavitation
# ---------------------------------------------------------------------------------------------
def test_cavitation_below_vapour_pressure_between_samples_is_caught(robot):
    """The check runs on the minimum over every integration step: with the scale's datum set so
    that the vapour pressure lies between the lowest sampled chamber pressure and the lowest
    step's, it is caught, although no 2 ms sample is below; the step minimum agrees with a CVODES
    run's pressures at 16 points per period."""
    from dynamics.control.linear import phase_lag_controller
    from dynamics.hybrid_plant import hybrid_reference
    from dynamics.simulate import simulate
    plant = iwr_plant(robot, load_platform_dynamics("iwr"))
    tr = leg_move(robot, K=150, dl=0.02, dur=0.15)
    ref, _, _ = hybrid_reference(robot, plant.model, tr)
    # seed 000's phase-lag with its velocity feedforward: its pressures dip between the samples
    # (the load feedforward's force-rate term leaves a dip of only tens of Pa)
    ctrl = phase_lag_controller(plant.context(T), ref.packed()[:, 0], load_ff=False)
    res = simulate(plant, ctrl, ref, settings=SimSettings())
    sampled = np.hstack([res.p1, res.p2])
    step_min = res.p_step_min
    assert np.all(step_min <= sampled + 1e-6)
    k = int(np.argmin(step_min.min(axis=1)))
    assert sampled.min() - step_min.min() > 1e3  # a dip between samples (Pa)
    cv = simulate(plant, ctrl, ref, settings=SimSettings(integrator="cvodes"))
    assert abs(cv.p_step_min.min() - step_min.min()) < 0.05 * (sampled.min() - step_min.min()) + 2e3
    threshold = 0.5 * (sampled.min() + step_min.min())  # model-scale pressure of the vapour pressure
    sup = dataclasses.replace(plant.supply, datum_pa=plant.supply.vapour_pressure_pa - threshold)
    assert sup.cavitation_threshold_pa == pytest.approx(threshold)
    on_steps = cavitation(sup, res.t, step_min)
    assert on_steps.occurred and not cavitation(sup, res.t, sampled).occurred
    assert on_steps.first_time_s <= res.t[k]
    assert on_steps.p_min_abs_pa < sup.vapour_pressure_pa


def test_cavitating_validation_fails_with_the_time(robot):
    """A 2 t payload stopped within 0.1 s from a 20 mm leg move pulls piston-side chambers far
    below vapour pressure (the chamber pressures are gauge: absolute = + 101.325 kPa): the
    validation fails, naming the time, the chamber and the vapour pressure."""
    tr = leg_move(robot, K=120, dl=0.02, dur=0.1)
    pl = RigidBody(2000.0, np.array([0.0, 0.0, 0.1]), np.eye(3) * 100.0)
    rep = validate_trajectory(robot, tr, ValidationSettings(payload=pl, check_input=False))  # beyond the limits
    assert rep.cavitation and not rep.passed
    t_cav = rep.cavitation_report.first_time_s
    assert 0.0 < t_cav < 0.1
    assert f"cavitation at t = {t_cav:.4f} s" in rep.message and "2.339 kPa" in rep.message
    p_abs = rep.sim.p_step_min + 101325.0
    k = int(np.searchsorted(rep.t, t_cav))
    assert p_abs[k].min() < 2339.0 and np.all(p_abs[:k] >= 2339.0)
    d = rep.to_dict()
    assert d["cavitation_time_s"] == t_cav and d["vapour_pressure_pa"] == 2339.0
