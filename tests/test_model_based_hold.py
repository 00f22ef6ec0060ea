"""Issue 15 item 8: the ``model-based`` and ``pd`` controllers on the IWR hold a slow, undisturbed
path. The cause of the 0.5 mm drift was the valve's null leakage (iwr_dynamics.toml: 2 % of the
rated flow): a leaking, critically centred valve at null holds p1 = p2 = (ps + pt)/2, not the
leg's load; holding the load takes a steady spool offset that seed 001's leakage-free Eq. 25 does
not give, and the seed's K_p = 4 pi^2 mA/m (loop time constant about 3 s on the IWR) let the legs
drift until K_p e supplied it. The steady valve command is checked against the plant's own valve
law, the PD's steady following error against its closed form."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from dynamics.control.gains import steady_command, velocity_gain
from dynamics.control.linear import estimate_leg_plant
from dynamics.control.model_based import model_based_controller, pd_controller
from dynamics.description import load_robot
from dynamics.hydraulics import ServoValve, friction_force, valve_flows
from dynamics.hybrid_plant import base_poses, iwr_plant, load_platform_dynamics
from dynamics.mechanics.stewart_dynamics import leg_space_terms
from dynamics.simulate import SimSettings, initial_state, reference_from_legs, simulate
from dynamics.stewart import forward_kinematics, inverse_kinematics

import casadi as ca

S = SimSettings(substeps=4, chunk=250, jacobian="chunk")
T = 0.002


@pytest.fixture(scope="module")
def iwr():
    robot = load_robot("iwr")
    return robot, iwr_plant(robot, load_platform_dynamics("iwr"))


def _port_pressure(valve, s, ps, pt, flow, port):
    """The chamber pressure at which the plant's valve law (dynamics.hydraulics.valve_flows)
    passes ``flow`` into ``port`` (0 = A, 1 = B) at the spool opening s (bisection)."""
    def res(p):
        q = valve_flows(valve, s, ps, pt, p, p)[port]
        return float(q) - flow
    return brentq(res, pt, ps, xtol=1e-3)


def test_steady_command_against_the_plants_valve_law(iwr):
    """At the returned opening the plant's valve passes Q_A = A1 v, Q_B = -A2 v at chamber
    pressures whose force A1 p1 - A2 p2 is the load (within 0.05 N): resting, slow and fast,
    both directions. Without leakage it is seed 001 Eq. 25 (``velocity_gain``)."""
    _, plant = iwr
    cyl, valve, sup = plant.cylinder, plant.valve, plant.supply
    A1, A2 = cyl.piston_area_m2, cyl.rod_side_area_m2
    assert valve.leakage > 0
    for v, F in [(0.0, 200.0), (0.0, -500.0), (2e-4, 300.0), (-5e-3, 300.0), (0.01, 2000.0), (-0.01, -1000.0)]:
        s = float(steady_command(cyl, valve, sup, v, F))
        p1 = _port_pressure(valve, s, sup.pressure_pa, sup.tank_pressure_pa, A1 * v, 0)
        p2 = _port_pressure(valve, s, sup.pressure_pa, sup.tank_pressure_pa, -A2 * v, 1)
        assert abs(A1 * p1 - A2 * p2 - F) < 0.05, (v, F, s)
    # resting: the leaking bridge needs a spool offset of the order of the leak opening
    s0 = float(steady_command(cyl, valve, sup, 0.0, 200.0))
    assert 0.05 * valve.leakage < abs(s0) < valve.leakage
    tight = ServoValve(rated_flow_m3_s=valve.rated_flow_m3_s, rated_pressure_drop_pa=valve.rated_pressure_drop_pa)
    for v, F in [(3e-3, 400.0), (-3e-3, 400.0)]:
        s = float(steady_command(cyl, tight, sup, v, F))
        assert s == pytest.approx(v / float(velocity_gain(cyl, tight, sup, F, v > 0)), rel=1e-9)


def _slow_path(robot, plant, hold=1.5, move=2.0, rest=1.5, dz=4e-4):
    """The IWR's platform at its home legs, resting ``hold`` s, then 0.4 mm up its z axis in
    ``move`` s (a smoothstep, at most 0.3 mm/s), then resting ``rest`` s: a slow, short path."""
    q = np.array(robot.home, float)
    R4, _ = base_poses(robot, q[None, :4])
    g4 = R4[0].T @ np.array([0.0, 0.0, -9.80665])
    m = plant.model
    fk = forward_kinematics(m.a, m.b, q[4:])
    t = np.arange(0.0, hold + move + rest, T)
    s = np.clip((t - hold) / move, 0.0, 1.0)
    z = dz * (3 * s ** 2 - 2 * s ** 3)
    p = fk.p[None, :] + z[:, None] * fk.R[:, 2][None, :]
    L, _ = inverse_kinematics(m.a, m.b, np.repeat(fk.R[None], len(t), 0), p)
    ld = np.gradient(L, T, axis=0)
    return reference_from_legs(m, t, L, ld, np.gradient(ld, T, axis=0), g4)


def _static_leg_forces(plant, ref, k, v):
    """Leg forces [N] the pressures must give at sample k moving at leg speeds v: G* of seed 001
    Eq. 5c (the model's gravity load) plus the seal friction (Eq. 6-8)."""
    _, _, G = leg_space_terms(plant.model, ca.DM(ref.R[k]), ca.DM(ref.p[k]), ca.DM.zeros(6), ca.DM(ref.g[k]))
    return np.asarray(G).ravel() + np.asarray(friction_force(plant.cylinder.friction, v), float).ravel()


def test_model_based_and_pd_hold_a_slow_path(iwr):
    """Undisturbed slow short path: ``model-based`` (the CLI's: Eq. 20-29 with the leaking
    valve's steady command and K_p for a 1 s settling time) holds the legs within 5 um at rest
    and 20 um while moving (it drifted 0.5 mm); ``pd`` (seed 001's comparison PD, no
    feedforward) stands off by its closed-form steady error e = s(v, F) / K_p, s the steady valve
    command of the leg's load and speed: within 30 um at rest, and the simulated figure within
    10 % of the closed form at rest and during the motion."""
    robot, plant = iwr
    ref = _slow_path(robot, plant)
    ctx = plant.context(T)
    mb = simulate(plant, model_based_controller(ctx, ref.packed()[:, 0]), ref, settings=S)
    assert mb.success, mb.message
    e = np.abs(mb.leg_error)
    n_hold, n_move = int(1.5 / T), int(2.0 / T)
    assert e[n_hold - 250:n_hold].max() < 5e-6  # at rest, after 1 s
    assert e[n_hold:n_hold + n_move].max() < 20e-6  # moving
    assert e[-250:].max() < 5e-6  # at rest again

    pd = pd_controller()
    res = simulate(plant, pd, ref, settings=S)
    assert res.success, res.message
    kp_unit = pd.kp * pd.current_unit / plant.valve.rated_current_a
    cyl, valve, sup = plant.cylinder, plant.valve, plant.supply
    for k in (n_hold - 1, n_hold + n_move // 2, len(ref.t) - 2):
        v = ref.ld[k]
        e_cf = np.asarray(steady_command(cyl, valve, sup, v, _static_leg_forces(plant, ref, k, v))) / kp_unit
        e_sim = res.leg_error[k - 1]
        np.testing.assert_allclose(e_sim, e_cf, rtol=0.10, atol=1e-6)
        if abs(v).max() == 0:
            assert np.abs(e_sim).max() < 30e-6  # 18..26 um: s_hold / K_p, the load held by a P term
    # the model-based loop's gain is designed, not the seed's literal 4 pi^2 mA/m
    c = model_based_controller(ctx, ref.packed()[:, 0])
    assert c.kp > 5 * 4 * math.pi ** 2


def test_model_based_gain_gives_the_designed_settling(iwr):
    """``settling_gain``: with an exact feedforward the leg error of Eq. 28 decays as a first-order
    lag of time constant tau = (1 + K_qa K_v) / (K_qa K_p) = t_s / 4 (t_s = 1 s, the seed's target).
    A 0.2 mm step of the commanded platform height at rest: each leg's simulated error falls to
    1/e of its start within 25 % of tau."""
    robot, plant = iwr
    q = np.array(robot.home, float)
    R4, _ = base_poses(robot, q[None, :4])
    g4 = R4[0].T @ np.array([0.0, 0.0, -9.80665])
    m = plant.model
    fk = forward_kinematics(m.a, m.b, q[4:])
    t = np.arange(0.0, 1.2, T)
    p = np.repeat((fk.p + 2e-4 * fk.R[:, 2])[None], len(t), 0)
    L, _ = inverse_kinematics(m.a, m.b, np.repeat(fk.R[None], len(t), 0), p)
    ref = reference_from_legs(m, t, L, 0 * L, 0 * L, g4)
    start = reference_from_legs(m, t[:1], q[None, 4:], np.zeros((1, 6)), np.zeros((1, 6)), g4)
    ctx = plant.context(T)
    c = model_based_controller(ctx, ref.packed()[:, 0])
    res = simulate(plant, c, ref, settings=S, x0=initial_state(plant, start))
    assert res.success, res.message
    e = res.leg_error
    e0 = L[0] - q[4:]
    assert np.all(np.abs(e0) > 5e-5)
    to_unit = c.current_unit / plant.valve.rated_current_a
    est = estimate_leg_plant(ctx, ref.packed()[:, 0])
    for i in range(6):
        k_qa = est.k_qa_out[i] if e0[i] > 0 else est.k_qa_in[i]
        tau = (1 + k_qa * c.kv * to_unit) / (k_qa * c.kp * to_unit)
        k = int(np.argmax(e[:, i] / e0[i] < math.exp(-1.0)))
        assert k > 0
        assert res.t[k] - t[0] == pytest.approx(tau, rel=0.25), (i, res.t[k], tau)
    assert abs(tau - 0.25) < 0.1  # t_s / 4 for the mean K_qa
