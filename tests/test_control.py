"""Controllers (dynamics.control): gain rules against simulated plant behaviour, the sampled
phase-lag filter against its continuous step response, valve saturation, the seed 001
feedforward alone, and the tool-force feedforward rejection of the milling vibration."""
import math

import casadi as ca
import numpy as np
import pytest

from dynamics.control.base import MEAS_N, REF_N
from dynamics.control.gains import kp_desired, velocity_gain
from dynamics.control.gains import steady_command
from dynamics.control.linear import LinearLegController, phase_lag_controller
from dynamics.control.model_based import ModelBasedController
from dynamics.control.registry import make_controller
from dynamics.description import load_robot
from dynamics.disturbances import MillingForce, ToolLoad
from dynamics.hydraulics import HydraulicCylinder, Supply, friction_force
from dynamics.hybrid_plant import base_poses, iwr_plant, load_platform_dynamics, tool_poses
from dynamics.simulate import SimSettings, reference_from_legs, simulate
from dynamics.stewart_robot import load_stewart_robot

S = SimSettings(substeps=4, chunk=250, jacobian="chunk")


class OpenLoop(LinearLegController):
    """A constant valve command (test helper)."""

    def __init__(self, u):
        super().__init__("open", 0.0, 0.0, 0.0, 0.0, 0.0)
        self.u = np.asarray(u, float)

    def law(self, ctx, z, meas, ref):
        return ca.DM(self.u), z


def test_velocity_gain_matches_simulated_steady_speed():
    """Seed 001 Eq. 25 (and its retraction counterpart) predicts the steady leg speed of the
    simulated platform under a constant valve opening (all legs alike, pure z motion)."""
    rob = load_stewart_robot()
    plant = rob.plant()
    t = np.arange(0, 0.8, 0.002)
    L = np.repeat(rob.legs_at([0, 0, 0.2])[None], len(t), 0)
    ref = reference_from_legs(plant.model, t, L, 0 * L, 0 * L, rob.gravity)
    cyl = plant.cylinder
    for u in (0.1, -0.1):
        res = simulate(plant, OpenLoop(np.full(6, u)), ref, settings=S)
        v_sim = res.leg_rates[-1, 0]
        assert abs(res.leg_rates[-25, 0] - v_sim) < 0.01 * abs(v_sim)  # steady
        # the force the cylinder delivers, from the simulated chamber pressures
        F = cyl.piston_area_m2 * res.p1[-1, 0] - cyl.rod_side_area_m2 * res.p2[-1, 0]
        v_model = u * float(velocity_gain(cyl, plant.valve, plant.supply, F, u > 0))
        assert abs(v_sim - v_model) < 0.02 * abs(v_model), (u, v_sim, v_model)
        # and that force carries the leg's share of the weight, m g / (6 s_z), plus the friction
        r = plant.model.b[0] - plant.model.a[0] + np.array([0.0, 0.0, res.p[-1, 2]])
        W = rob.body().mass * 9.80665 / (6 * r[2] / np.linalg.norm(r)) + float(friction_force(cyl.friction, v_sim))
        assert abs(F - W) < 0.02 * W


def test_phase_lag_discretisation_is_exact_step_response():
    """C(s) = KP / (tau s + 1) on a held constant error: y_k = KP e (1 - exp(-k T / tau))."""
    rob = load_stewart_robot()
    plant = rob.plant()
    ctx = plant.context(0.002)
    c = LinearLegController("phase-lag", 100.0, 100.0, 0.01, 0.0, 0.0)
    z = ca.DM.zeros(12)
    meas = np.zeros(MEAS_N)
    ref = np.zeros(REF_N)
    ref[0:6] = 1e-3  # 1 mm error
    ref[18:27] = np.eye(3).ravel()
    ys = []
    for _k in range(30):
        u, z = c.law(ctx, z, ca.DM(meas), ca.DM(ref))
        ys.append(float(u[0]))
    k = np.arange(1, 31)
    np.testing.assert_allclose(ys, 100.0 * 1e-3 * (1 - np.exp(-k * 0.002 / 0.01)), rtol=1e-12)


def test_kp_desired_seed000_value():
    """Seed 000 Eq. 13 with its test system: H = 3 %, dy = 0.05 deg... here per metre of a
    cylinder: KP_des = u_max (H/(100 dy) + F_L/(20 (A1 + A2) p_s dy)), checked by hand."""
    cyl = HydraulicCylinder(piston_area_m2=1e-3, rod_side_area_m2=5e-4, stroke_m=0.3)
    sup = Supply(1.4e7)
    kp = kp_desired(3.0, 1e-4, 1000.0, cyl, sup)
    assert kp == pytest.approx(3.0 / (100 * 1e-4) + 1000.0 / (20 * 1.5e-3 * 1.4e7 * 1e-4))


def test_valve_saturation_is_applied_and_reported():
    rob = load_stewart_robot()
    plant = rob.plant()
    t = np.arange(0, 0.1, 0.002)
    L = np.repeat(rob.legs_at([0, 0, 0.2])[None], len(t), 0)
    ref = reference_from_legs(plant.model, t, L, 0 * L, 0 * L, rob.gravity)
    res = simulate(plant, OpenLoop(np.full(6, 3.0)), ref, settings=S)
    assert np.all(res.u_raw == 3.0) and np.all(res.u == 1.0)
    # at full opening the legs run at the velocity gain of a unit command (within friction)
    v = res.leg_rates[-5:, 0].mean()
    assert 0.2 < v < 0.6


def test_model_based_feedforward_alone_tracks_a_ramp():
    """Seed 001 Eq. 25-26 without any feedback (K_p = K_v = 0) moves the legs along a 70 mm ramp
    to within 2 % of the motion: the inverse valve model is right."""
    rob = load_stewart_robot()
    plant = rob.plant()
    t = np.arange(0, 2.5, 0.002)
    z = np.interp(t, [0, 0.25, 2.25, 2.5], [0.2, 0.2, 0.3, 0.3])
    L = np.array([rob.legs_at([0, 0, zz]) for zz in z])
    ld = np.gradient(L, 0.002, axis=0)
    ref = reference_from_legs(plant.model, t, L, ld, np.gradient(ld, 0.002, axis=0), rob.gravity)
    res = simulate(plant, ModelBasedController(kp=0.0, kv=0.0), ref, settings=S)
    motion = L[-1, 0] - L[0, 0]
    assert abs(res.leg_error).max() < 0.02 * motion


def _held_pose_case(n_periods=600):
    robot = load_robot("iwr")
    plant = iwr_plant(robot, load_platform_dynamics("iwr"))
    q = np.array(robot.home)
    q[:4] = [1.75, 0.356, math.radians(28.8), math.radians(-77.1)]
    L = np.repeat(np.array([0.70, 0.71, 0.69, 0.70, 0.70, 0.71])[None], n_periods, 0)
    R4, p4 = base_poses(robot, q[None, :4])
    g4 = R4[0].T @ np.array([0, 0, -9.80665])
    ref = reference_from_legs(plant.model, np.arange(n_periods) * 0.002, L, 0 * L, 0 * L, g4)
    return robot, plant, ref, R4, p4


def _tooth_harmonics(x, dt, f0, n_harm=4):
    """Amplitude [m] of the tool motion at the tooth frequency and its harmonics (below Nyquist),
    from a DFT over an integer number of tooth periods."""
    sp = np.fft.rfft(x - x.mean(0), axis=0) * 2 / len(x)
    f = np.fft.rfftfreq(len(x), dt)
    amps = []
    for k in range(1, n_harm + 1):
        i = int(np.argmin(np.abs(f - k * f0)))
        if k * f0 < 0.5 / dt:
            amps.append(np.linalg.norm(np.abs(sp[i])))
    return np.array(amps)


def test_feedforward_rejection_of_milling_vibration():
    """Thesis Eq. 78-80: the tool-force feedforward through the inverse dynamics (mechanism and
    hydraulics) removes the milling vibration at the tooth frequency at least tenfold against
    feedback alone when its model is exact, and still most of it with a 10 % model error."""
    robot, plant, ref, R4, p4 = _held_pose_case()
    mill = MillingForce()
    load = ToolLoad(milling=mill)
    ctx = plant.context(0.002)
    out = {}
    for key, name, gain in (("fb", "phase-lag", 1.0), ("ff", "phase-lag+ff", 1.0), ("ff+10", "phase-lag+ff", 1.1),
                            ("ff-10", "phase-lag+ff", 0.9)):
        c = make_controller(name, ctx, ref.packed()[:, 0], load_model=load, ff_gain=gain)
        res = simulate(plant, c, ref, load=load, settings=S)
        assert res.success
        pos, _ = tool_poses(plant.model, plant.tool_rotation, np.repeat(R4, len(res.p), 0),
                            np.repeat(p4, len(res.p), 0), res.R, res.p)
        # last 0.98 s = 50 tooth periods
        out[key] = _tooth_harmonics(pos[-490:], 0.002, mill.tooth_frequency_hz)
    assert out["fb"][0] > 5e-7  # there is a vibration of about a micrometre at 51 Hz to reject
    assert out["ff"][0] < out["fb"][0] / 10
    assert np.linalg.norm(out["ff"]) < np.linalg.norm(out["fb"]) / 5  # all tooth harmonics together
    # a 10 % error of the compensation either way leaves at most a fifth of the vibration
    assert max(out["ff+10"][0], out["ff-10"][0]) < out["fb"][0] / 5


def test_modal_decoupling_settles_faster_than_per_leg_phase_lag():
    """Seed 000 Eq. 10-18 generalised: tuning each oil-column mode to its own frequency lets the
    stiff modes run faster than the per-leg design (both with seed 000's velocity feedforward), which must respect the lowest mode (Eq. 14);
    on a 0.1 mm ramp of one leg the decoupled loop has less than half the integrated absolute
    error and a smaller residual error (the seal friction leaves a few micrometres in both)."""
    robot, plant, ref0, R4, p4 = _held_pose_case(200)
    t = ref0.t
    L = ref0.l.copy()
    ramp = np.clip((t - 0.05) / 0.05, 0, 1) * 1e-4
    L[:, 0] += ramp
    ld = np.gradient(L, 0.002, axis=0)
    ref = reference_from_legs(plant.model, t, L, ld, np.gradient(ld, 0.002, axis=0), ref0.g[0])
    ctx = plant.context(0.002)
    err = {}
    for name in ("phase-lag", "decoupled"):
        # the per-leg design of seed 000 with its own velocity feedforward (as the decoupled loop's)
        c = (phase_lag_controller(ctx, ref.packed()[:, 0], load_ff=False) if name == "phase-lag"
             else make_controller(name, ctx, ref.packed()[:, 0]))
        res = simulate(plant, c, ref, settings=S)
        assert res.success
        e = res.leg_error
        err[name] = (np.sum(np.abs(e)) * 0.002, np.abs(e[-1]).max())
    assert err["decoupled"][0] < 0.5 * err["phase-lag"][0]
    assert err["decoupled"][1] < err["phase-lag"][1] < 2e-5


def _home_hold_case(n_periods, friction=True):
    """The IWR at its home pose (the approach's start: legs at mid stroke 0.705 m), held."""
    from dataclasses import replace
    robot = load_robot("iwr")
    plant = iwr_plant(robot, load_platform_dynamics("iwr"))
    if not friction:  # viscous seal friction only: the linear model's plant
        f = plant.cylinder.friction
        plant = replace(plant, cylinder=replace(plant.cylinder, friction=replace(f, coulomb_n=0.0, static_n=0.0)))
    q = np.array(robot.home, float)
    R4, _ = base_poses(robot, q[None, :4])
    g4 = R4[0].T @ np.array([0, 0, -9.80665])
    L = np.repeat(q[4:10][None], n_periods, 0)
    t = np.arange(n_periods) * 0.002
    return plant, g4, t, L


def _matrix_pencil_poles(y, dt, order):
    """Poles s [1/s] of a sum of damped exponentials fitted to the samples y (matrix pencil)."""
    n = len(y)
    m = n // 2
    Y = np.array([y[i:i + m + 1] for i in range(n - m)])
    V = np.linalg.svd(Y, full_matrices=False)[2][:order].T
    z = np.linalg.eigvals(np.linalg.pinv(V[:-1]) @ V[1:])
    return np.log(z.astype(complex)) / dt


def test_acc_fb_damps_the_lowest_oil_column_mode_as_the_sampled_loop_model_predicts():
    """Seed 000 Eq. 19 (acceleration feedback raises the damping, the loop gain then raised):
    a 0.1 mm step along the lowest oil-column mode (40 Hz) at the IWR's home pose, simulated on
    the nonlinear plant (viscous seal friction only, as the linear model). The ringing's
    pole, fitted to the simulated modal velocity (matrix pencil), has 3x the phase-lag loop's
    damping ratio, and matches the linearised sampled closed loop's eigenvalue
    (gains.sampled_mode_poles, its delta_n taken from the phase-lag simulation): frequency
    within 5 %, damping within 25 %. The step's integrated and final errors are not worse."""
    from dynamics.control.gains import pole_damping, sampled_mode_poles
    from dynamics.control.linear import acc_fb_design, estimate_leg_plant, phase_lag_controller
    plant, g4, t, L0 = _home_hold_case(100, friction=False)
    ctx = plant.context(0.002)
    r0 = reference_from_legs(plant.model, t[:1], L0[:1], 0 * L0[:1], 0 * L0[:1], g4).packed()[:, 0]
    est = estimate_leg_plant(ctx, r0)
    pl = phase_lag_controller(ctx, r0)
    d = acc_fb_design(ctx, est, pl.tau)
    assert d.ka[0] > 0 and np.all(d.ka[2:] == 0)  # only the 40 Hz pair is fed back; above 70 Hz it would undamp
    phi = d.Phi[:, 0] / np.abs(d.Phi[:, 0]).max()
    L = L0 + np.outer((t >= 0.01) * 1e-4, phi)
    ref = reference_from_legs(plant.model, t, L, 0 * L, 0 * L, g4)
    Pinv = np.linalg.inv(d.Phi)
    fit, err = {}, {}
    for name in ("phase-lag", "acc-fb"):
        res = simulate(plant, make_controller(name, ctx, ref.packed()[:, 0]), ref, settings=S)
        assert res.success
        v0 = (Pinv @ res.leg_rates.T)[0, 6:]  # modal velocity after the step
        s = _matrix_pencil_poles(v0, 0.002, 8)
        s = s[(np.abs(s.imag) > 2 * np.pi * 30) & (np.abs(s.imag) < 2 * np.pi * 60)]
        k = int(np.argmin(pole_damping(s)))  # the least damped pole near the mode
        fit[name] = (abs(s[k].imag) / (2 * np.pi), float(pole_damping(s[k:k + 1])[0]))
        err[name] = (np.sum(np.abs(res.leg_error)) * 0.002, np.abs(res.leg_error[-1]).max())
    assert fit["acc-fb"][1] > 3 * fit["phase-lag"][1], fit
    assert err["acc-fb"][0] <= err["phase-lag"][0] and err["acc-fb"][1] <= err["phase-lag"][1], err
    kqa = float(np.mean(0.5 * (est.k_qa_out + est.k_qa_in)))
    kp = 1.0 / (kqa * 5.0 * pl.tau)
    dn = fit["phase-lag"][1]
    for name, ka, g in (("phase-lag", 0.0, 1.0), ("acc-fb", d.ka[0], d.kp_factor)):
        s = sampled_mode_poles(d.omega[0], dn, kqa, g * kp, pl.tau, ka, 0.002, plant.valve.spool_frequency_hz,
                               plant.valve.spool_damping)
        s = s[np.abs(s.imag) > 2 * np.pi * 20]
        k = int(np.argmin(pole_damping(s)))
        f_model, z_model = abs(s[k].imag) / (2 * np.pi), float(pole_damping(s[k:k + 1])[0])
        assert abs(fit[name][0] - f_model) < 0.05 * f_model, (name, fit[name], f_model)
        if name == "acc-fb":
            assert abs(fit[name][1] - z_model) < 0.25 * z_model, (name, fit[name], z_model)


def test_per_leg_eq19_gain_is_unstable_on_the_iwr_and_the_modal_design_holds():
    """The defect: K_a of Eq. 19 for delta = 0.5 at the lowest mode, fed back on every leg, acts
    on the 150 Hz platform modes too; sampled at 2 ms it drives them unstable (the approach of
    examples/paths/thesis_line.csv failed with 10 mm and the valves saturated). The linear
    sampled loop predicts it (an unstable pole at 150 Hz), the simulation shows it (saturated
    oscillation after a 0.1 mm step at the home pose), and ``acc-fb`` as built settles, its
    integrated and final errors not worse than phase-lag's."""
    from dynamics.control.gains import acceleration_gain, pole_damping, sampled_mode_poles
    from dynamics.control.linear import estimate_leg_plant, phase_lag_controller
    plant, g4, t, L = _home_hold_case(150)
    L = L + (t[:, None] >= 0.01) * 1e-4
    ctx = plant.context(0.002)
    ref = reference_from_legs(plant.model, t, L, 0 * L, 0 * L, g4)
    r0 = ref.packed()[:, 0]
    est = estimate_leg_plant(ctx, r0)
    pl = phase_lag_controller(ctx, r0)
    kqa = 0.5 * (est.k_qa_out + est.k_qa_in)
    ka_leg = np.array([acceleration_gain(0.5, 0.05, kqa[i], est.omega_n[0]) for i in range(6)])
    s = sampled_mode_poles(est.omega_n[-1], 0.05, float(kqa.mean()), 2 / (float(kqa.mean()) * 5 * pl.tau), pl.tau,
                           float(ka_leg.mean()), 0.002, plant.valve.spool_frequency_hz, plant.valve.spool_damping)
    assert np.min(pole_damping(s)) < 0
    old = LinearLegController("acc-fb-per-leg", 2 * pl.kp_out, 2 * pl.kp_in, pl.tau, pl.kff_out, pl.kff_in, ka_leg)
    res_old = simulate(plant, old, ref, settings=S)
    assert np.mean(np.abs(res_old.u_raw[-50:]) >= 1.0) > 0.3  # saturated oscillation
    res = simulate(plant, make_controller("acc-fb", ctx, r0), ref, settings=S)
    assert res.success and np.abs(res.u_raw).max() < 1.0
    assert np.abs(res.leg_error[-1]).max() < 1e-5
    # with the seal friction, against phase-lag: integrated and final step error not worse
    res_pl = simulate(plant, make_controller("phase-lag", ctx, r0), ref, settings=S)
    assert np.sum(np.abs(res.leg_error)) <= np.sum(np.abs(res_pl.leg_error))
    # final error: with the load feedforward's holding command both settle within the seal
    # friction's stiction band, well below 1 um (0.2 and 0.1 um); seed 000's velocity feedforward
    # left 4 and 8 um (the leaking valve's holding offset over KP)
    assert np.abs(res.leg_error[-1]).max() < 1e-6 and np.abs(res_pl.leg_error[-1]).max() < 1e-6


def test_pd_velocity_gain_drives_a_saturated_oscillation_on_a_10_mm_s_move():
    """docs/validation.md: seed 001's comparison PD (K_p = 100 pi^2 mA/m, K_v = 20 pi mA s/m) oscillates on
    the IWR. Why, in one line: its velocity term has a loop gain K_qa K_v / (2 delta_n) of about 6
    at each oil-column resonance, and the hold, the spool and the resonance together lag it past
    180 deg, so the linearised sampled loop (gains.sampled_mode_poles) has negative damping at
    the 40 Hz mode with K_v and positive without. Simulated: the legs moving at 10 mm/s from the
    home pose saturate the valves most of the time with K_v, never without (|u| < 0.2)."""
    from dynamics.control.gains import pole_damping, sampled_mode_poles
    from dynamics.control.linear import estimate_leg_plant
    from dynamics.control.model_based import pd_controller
    plant, g4, t, L = _home_hold_case(250)
    L = L + np.clip(t - 0.05, 0.0, None)[:, None] * 0.01
    ld = np.gradient(L, 0.002, axis=0)
    ref = reference_from_legs(plant.model, t, L, ld, np.gradient(ld, 0.002, axis=0), g4)
    est = estimate_leg_plant(plant.context(0.002), ref.packed()[:, 0])
    pd = pd_controller()
    to_unit = pd.current_unit / plant.valve.rated_current_a
    kqa = float(np.mean(0.5 * (est.k_qa_out + est.k_qa_in)))
    v = plant.valve
    for kv, unstable in ((pd.kv * to_unit, True), (0.0, False)):
        s = sampled_mode_poles(est.omega_n[0], 0.05, kqa, pd.kp * to_unit, 0.0, 0.0, 0.002, v.spool_frequency_hz,
                               v.spool_damping, kv=kv)
        assert (np.min(pole_damping(s)) < 0) == unstable
    res = simulate(plant, pd, ref, settings=S)
    assert np.mean(np.abs(res.u_raw[125:]) >= 1.0) > 0.5
    res0 = simulate(plant, pd_controller(kv=0.0), ref, settings=S)
    assert np.abs(res0.u_raw).max() < 0.2


def test_load_feedforward_removes_the_steady_error_of_the_leaking_valve():
    """A phase-lag P loop holding the platform at rest with seed 000's velocity feedforward settles
    where KP e supplies the holding command of the leaking valve: e = s_hold(F) / KP, s_hold from
    control.gains.steady_command at the leg's static load F = G* (seed 001 Eq. 5c); the load
    feedforward (control.linear ``load_ff``) supplies s_hold itself and leaves a small fraction."""
    from dynamics.mechanics.stewart_dynamics import leg_space_terms
    from dynamics.control.base import reference_view
    robot, plant, ref, R4, p4 = _held_pose_case(1000)
    ctx = plant.context(0.002)
    r0 = ref.packed()[:, 0]
    rv = reference_view(ca.DM(r0))
    G = np.asarray(leg_space_terms(plant.model, rv.R, rv.p, ca.DM.zeros(6), rv.g)[2]).ravel()
    s_hold = steady_command(plant.cylinder, plant.valve, plant.supply, np.zeros(6), G)
    err = {}
    for ff in (False, True):
        c = phase_lag_controller(ctx, r0, load_ff=ff)
        res = simulate(plant, c, ref, settings=S)
        assert res.success
        err[ff] = res.leg_error[-50:].mean(axis=0)
    kp = np.where(s_hold >= 0, c.kp_out, c.kp_in)
    predicted = s_hold / kp
    assert np.abs(predicted).max() > 2e-6  # a steady error worth removing
    np.testing.assert_allclose(err[False], predicted, rtol=0.3, atol=0.3e-6)
    assert np.abs(err[True]).max() < 0.2 * np.abs(predicted).max()
