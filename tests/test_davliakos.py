"""The seed 001 electrohydraulic Stewart platform (dynamics/robots/davliakos_stewart.toml) and the
published outcomes of its simulated cases (seed 001 Fig. 10-13), in the closed-loop simulation."""
import numpy as np
import pytest
from scipy.optimize import brentq

from dynamics.control.model_based import ModelBasedController, pd_controller
from dynamics.disturbances import MeasurementNoise
from dynamics.mechanics.stewart_dynamics import StewartModel
from dynamics.simulate import SimSettings, Wall, reference_from_legs, simulate
from dynamics.stewart_robot import load_stewart_robot

T = 0.002
S = SimSettings(period=T, substeps=4, chunk=500)


@pytest.fixture(scope="module")
def rob():
    return load_stewart_robot("davliakos")


def _reference(rob, model, z_of_t, dur):
    t = np.arange(0.0, dur, T)
    z = z_of_t(t)
    L = np.array([rob.legs_at([0.0, 0.0, zz]) for zz in z])
    ld = np.gradient(L, T, axis=0)
    ldd = np.gradient(ld, T, axis=0)
    return reference_from_legs(model, t, L, ld, ldd, rob.gravity)


def _ramp(t):  # the "ramp response" of Fig. 11-13: z 0.20 -> 0.30 m between 0.5 s and 2.5 s
    return np.interp(t, [0.0, 0.5, 2.5, 4.0], [0.20, 0.20, 0.30, 0.30])


def test_table2_values_and_geometry(rob):
    m = rob.model()
    assert m.body.mass == 300.0
    np.testing.assert_allclose(np.diag(m.body.inertia), [25.0, 25.0, 50.0])
    np.testing.assert_allclose(np.linalg.norm(m.a[:, :2], axis=1), 1.0)
    np.testing.assert_allclose(np.linalg.norm(m.b[:, :2], axis=1), 0.5)
    np.testing.assert_allclose(np.linalg.norm(m.a[0, :2] - m.a[1, :2]), 0.3, rtol=1e-12)
    assert rob.supply.pressure_pa == 110e5 and rob.supply.tank_pressure_pa == 1e5
    # symmetric platform: a pure z motion moves the six legs equally (the seed's "same trajectories")
    L = rob.legs_at([0, 0, 0.25])
    assert np.ptp(L) < 1e-12


def test_fig10_wall_contact_force_settles_low(rob):
    """Raised along z against a wall at 0.27 m (K_env = 5e4 N/m), impedance K_des = 1e3 N/m,
    B_des = 20 N s/m, M_des = 100 kg: the contact force settles to the impedance's static value,
    far below what the wall would push against a stiff position controller."""
    z_env, z_d, k_env = 0.27, 0.30, 5.0e4
    wall = Wall((0.0, 0.0, 1.0), z_env, k_env, damping_n_s_m=2 * 0.5 * np.sqrt(k_env * 300.0))
    plant = rob.plant(wall=wall)

    def z_of_t(t):
        s = np.clip(t / 1.0, 0, 1)
        return 0.20 + (z_d - 0.20) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)

    ref = _reference(rob, plant.model, z_of_t, 5.0)
    res = simulate(plant, ModelBasedController(impedance=(100.0, 20.0, 1.0e3)), ref, settings=S)
    assert res.success, res.message
    # static equilibrium of Eq. 18-19 with perfect inner tracking (l = l_e), by symmetry per leg:
    # K_des (l(z) - l_d) = -F_z / (6 s_z(z)),  F_z = K_env (z - z_env)
    l_d = rob.legs_at([0, 0, z_d])[0]

    def s_z(z):
        a, b = rob.joints()
        r = np.array([0, 0, z]) + b[0] - a[0]
        return r[2] / np.linalg.norm(r)

    z_eq = brentq(lambda z: 1e3 * (rob.legs_at([0, 0, z])[0] - l_d) + k_env * (z - z_env) / (6 * s_z(z)),
                  z_env, z_d)
    f_static = k_env * (z_eq - z_env)
    f_last = res.wall_force[-500:]
    assert np.ptp(f_last) < 0.05 * f_static  # settled
    assert abs(np.mean(f_last) - f_static) < 0.1 * f_static
    assert f_static < 0.1 * k_env * (z_d - z_env)  # "a low contact force"
    assert np.max(res.wall_force) > 0  # there was contact


def test_fig11_payload_30_percent_model_based_beats_pd(rob):
    plant_true = rob.plant(body=rob.body().scaled(1.3))
    model = rob.model()
    ref = _reference(rob, model, _ramp, 4.0)
    mb = simulate(plant_true, ModelBasedController(), ref, settings=S, controller_model=model)
    pd = simulate(plant_true, pd_controller(), ref, settings=S, controller_model=model)
    assert mb.success and pd.success
    e_mb = np.abs(mb.leg_error).max()
    e_pd = np.abs(pd.leg_error).max()
    assert e_mb < 0.7 * e_pd
    # PD keeps oscillating / a steady error at the end; the model-based one has settled
    assert np.abs(pd.leg_error[-250:]).max() > 3 * np.abs(mb.leg_error[-250:]).max()


def test_fig12_joint_locations_15_percent_off_still_settles(rob):
    plant = rob.plant()
    m = plant.model
    wrong = StewartModel(a=m.a * 1.15, b=m.b * 1.15, body=m.body, tool=m.tool)
    ref = _reference(rob, m, _ramp, 4.0)
    res = simulate(plant, ModelBasedController(), ref, settings=S, controller_model=wrong)
    exact = simulate(plant, ModelBasedController(), ref, settings=S)
    final = np.abs(res.leg_error[-100:]).max()
    assert final < 5e-5  # at the target within 50 um, 0.07 % of the 70 mm leg motion
    assert np.abs(res.leg_error).max() < 1.5 * np.abs(exact.leg_error).max()  # "similar" transient


def test_fig13_pressure_noise_leaves_position_response(rob):
    plant = rob.plant()
    ref = _reference(rob, plant.model, _ramp, 4.0)
    c = ModelBasedController(load_force="measured")
    clean = simulate(plant, c, ref, settings=S)
    noisy = simulate(plant, c, ref, settings=S, noise=MeasurementNoise(pressure_fraction=0.15, seed=5))
    assert noisy.success
    # the noise is really there (pressure measurement amplitude 15 % of the initial values) ...
    p0 = np.concatenate([clean.p1[0], clean.p2[0]])
    assert np.min(0.15 * p0) > 1e5
    # ... and the leg positions differ from the noise-free run by a fraction of the tracking error
    diff = np.abs(noisy.legs - clean.legs).max()
    assert diff < 0.3 * np.abs(clean.leg_error).max()
    assert np.abs(noisy.leg_error).max() < 1.2 * np.abs(clean.leg_error).max()
