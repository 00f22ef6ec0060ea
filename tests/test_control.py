"""Controllers (dynamics.control): gain rules against simulated plant behaviour, the sampled
phase-lag filter against its continuous step response, valve saturation, the seed 001
feedforward alone, and the tool-force feedforward rejection of the milling vibration."""
import math

import casadi as ca
import numpy as np
import pytest

from dynamics.control.base import MEAS_N, REF_N
from dynamics.control.gains import kp_desired, velocity_gain
from dynamics.control.linear import LinearLegController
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
    stiff modes run faster than the per-leg design, which must respect the lowest mode (Eq. 14);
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
        res = simulate(plant, make_controller(name, ctx, ref.packed()[:, 0]), ref, settings=S)
        assert res.success
        e = res.leg_error
        err[name] = (np.sum(np.abs(e)) * 0.002, np.abs(e[-1]).max())
    assert err["decoupled"][0] < 0.5 * err["phase-lag"][0]
    assert err["decoupled"][1] < err["phase-lag"][1] < 2e-5
