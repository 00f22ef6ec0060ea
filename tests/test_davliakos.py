"""The seed 001 electrohydraulic Stewart platform (dynamics/robots/davliakos_stewart.toml) and the
published outcomes of its simulated cases (seed 001 Fig. 10-13), in the closed-loop simulation."""
import numpy as np
import pytest

from dynamics.control.model_based import ModelBasedController, pd_controller
from dynamics.disturbances import MeasurementNoise
from dynamics.mechanics.stewart_dynamics import StewartModel
from dynamics.simulate import SimSettings, Wall, initial_state, reference_from_legs, simulate
from dynamics.stewart import forward_kinematics, inverse_kinematics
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


def _bounces(force, t):
    """(time, peak force) of each contact interval (force > 0)."""
    on = force > 0
    edges = np.flatnonzero(np.diff(on.astype(int)))
    starts = list(edges[~on[edges]] + 1) if len(edges) else []
    out = []
    for a in starts:
        b = a
        while b < len(on) and on[b]:
            b += 1
        k = a + int(np.argmax(force[a:b]))
        out.append((t[k], force[k]))
    return np.array(out)


def test_fig10_wall_contact_pure_spring(rob):
    """Seed 001 Fig. 10: raised along z towards z_d = 0.30 m against a wall at z_env = 0.27 m,
    Eq. 19 as printed (a pure spring, K_env,j = 5e4 N/m on each leg: no damper added), seen by the
    platform along z as K_z = sum_j K_env,j s_z,j^2 (s_z,j the z component of leg j's unit
    vector at the wall), and the impedance filter of Eq. 18 (M_des = 100 kg, B_des = 20 N s/m,
    K_des = 1e3 N/m). The seed's claims that hold: the platform is stopped short of z_d ("an
    expected steady-state error due to the wall") and the contact force stays low (below K_z
    (z_d - z_env), what the wall would push against a position controller holding z_d). The claim
    that does NOT: "the force, after a short transient, settles". With the printed parameters
    Eq. 18 is a mass-spring-damper of damping ratio B_des / (2 sqrt(M_des (K_des + K_env))) =
    0.004 in contact, and in and out of contact its oscillation decays as exp(-B_des t / (2 M_des))
    = exp(-0.1 t / s): the platform bounces off the wall for tens of seconds; the simulated decay
    rate of the bounces is that closed form."""
    z_env, z_d, k_env = 0.27, 0.30, 5.0e4
    Md, Bd, Kd = 100.0, 20.0, 1.0e3
    a, b = rob.joints()
    r = np.array([0.0, 0.0, z_env]) + b - a
    k_z = k_env * float(np.sum((r[:, 2] / np.linalg.norm(r, axis=1)) ** 2))
    plant = rob.plant(wall=Wall((0.0, 0.0, 1.0), z_env, k_z))

    def z_of_t(t):
        s = np.clip(t / 1.0, 0, 1)
        return 0.20 + (z_d - 0.20) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)

    ref = _reference(rob, plant.model, z_of_t, 7.0)
    res = simulate(plant, ModelBasedController(impedance=(Md, Bd, Kd)), ref, settings=S)
    assert res.success, res.message
    assert np.max(res.wall_force) > 0  # there was contact
    # stopped short of the target: the wall, not z_d, bounds the motion
    assert np.max(res.p[:, 2]) < z_d - 0.01
    assert np.mean(res.leg_error[-1000:, 0]) > 0.01
    # a low contact force
    assert np.max(res.wall_force) < 0.7 * k_z * (z_d - z_env)
    # it bounces (leaves the wall again and again) and the bounces decay at B_des / (2 M_des)
    hits = _bounces(res.wall_force, res.t)
    late = hits[hits[:, 0] > 1.5]
    assert len(late) >= 4 and late[-1, 0] > 5.0  # still leaving the wall after 5 s: not settled
    rate = -np.polyfit(late[:, 0], np.log(late[:, 1]), 1)[0]
    assert rate == pytest.approx(Bd / (2 * Md), rel=0.5)


def test_fig11_payload_30_percent_model_based_beats_pd(rob):
    """Seed 001 Fig. 11, the ramp with the payload 30 % heavier than the controllers' model: the
    PD (K_p = 100 pi^2, K_v = 20 pi) "results in undesirable oscillations while a significant
    steady-state position error remains"; the model-based controller gives "a very good system
    tracking performance"."""
    plant_true = rob.plant(body=rob.body().scaled(1.3))
    model = rob.model()
    ref = _reference(rob, model, _ramp, 4.0)
    mb = simulate(plant_true, ModelBasedController(), ref, settings=S, controller_model=model)
    pd = simulate(plant_true, pd_controller(), ref, settings=S, controller_model=model)
    assert mb.success and pd.success
    e_mb = np.abs(mb.leg_error).max()
    e_pd = np.abs(pd.leg_error).max()
    assert e_mb < 0.7 * e_pd
    # a steady-state error remains with the PD, far larger than the model-based one's
    assert np.abs(pd.leg_error[-250:]).mean() > 3 * np.abs(mb.leg_error[-250:]).max()
    assert np.abs(pd.leg_error[-250:]).min() > 1e-4
    # oscillations: at rest after the ramp the PD's legs keep moving, the model-based ones stand
    assert np.ptp(pd.leg_rates[-500:, 0]) > 0.05
    assert np.ptp(mb.leg_rates[-500:, 0]) < 0.005


def test_fig12_joint_locations_15_percent_off(rob):
    """Seed 001 Fig. 12: all joint locations of the base and the platform 15 % off (radially) in
    the controllers' model. The error enters the inverse kinematics (the controllers compute their
    leg commands from the wrong locations, ModelBasedController's ``commanded_legs``) and the
    feedforward; the plant keeps the true ones and starts at rest where the wrong legs put it.
    Seed: the PD gives "a poor position tracking"; the model-based controller "leads the system to
    the desired location in a well-behaved transient ... similar to that in which all parameters
    are known". Reproduced in leg space (against each controller's own leg commands): the
    model-based transient within 2x of the exact case's and settled at the end. In the platform's
    pose no leg-space controller can reach the desired location with wrong joint locations: both
    end at the kinematic error of the wrong inverse kinematics (90 mm here), the PD's pose error
    far larger than without the error; the seed's robustness claim holds in leg space only."""
    plant = rob.plant()
    m = plant.model
    a, b = m.a.copy(), m.b.copy()
    a[:, :2] *= 1.15
    b[:, :2] *= 1.15
    wrong = StewartModel(a=a, b=b, body=m.body, tool=m.tool)
    ref = _reference(rob, m, _ramp, 4.0)
    # at rest where the controllers' wrong leg commands of the start pose put the true platform
    L0 = inverse_kinematics(a, b, ref.R[:1], ref.p[:1])[0]
    x0 = initial_state(plant, reference_from_legs(m, ref.t[:1], L0, 0 * L0, 0 * L0, rob.gravity))
    out = {}
    for name, ctrl in (("mb", ModelBasedController()), ("pd", pd_controller())):
        for case, cm, xx in (("exact", m, None), ("wrong", wrong, x0)):
            res = simulate(plant, ctrl, ref, settings=S, controller_model=cm, x0=xx)
            assert res.success, res.message
            L_cmd = inverse_kinematics(cm.a, cm.b, ref.R, ref.p)[0]
            e_leg = L_cmd[1:] - res.legs[:-1]  # against the controller's own commands
            e_z = ref.p[1:, 2] - res.p[:-1, 2]  # against the desired platform height
            out[name, case] = (e_leg, e_z)
    e_exact, e_wrong = out["mb", "exact"][0], out["mb", "wrong"][0]
    assert np.abs(e_wrong).max() < 2.0 * np.abs(e_exact).max()  # a similar, well-behaved transient
    assert np.abs(e_wrong[-100:]).max() < 1e-4  # at its commanded legs within 0.1 mm at the end
    # pose: the kinematic error of the wrong IK, FK_true(IK_wrong(x_d)) - x_d, for both controllers
    fk = forward_kinematics(m.a, m.b, inverse_kinematics(a, b, ref.R[-1], ref.p[-1])[0])
    z_kin = ref.p[-1, 2] - fk.p[2]
    assert abs(z_kin) > 0.05
    assert out["mb", "wrong"][1][-1] == pytest.approx(z_kin, abs=1e-3)
    assert np.abs(out["pd", "wrong"][1]).max() > 10 * np.abs(out["pd", "exact"][1]).max()
    assert np.abs(out["pd", "wrong"][1][-1]) > 0.9 * abs(z_kin)


def test_fig13_pressure_noise_leaves_position_response(rob):
    """Seed 001 Fig. 13: noise of amplitude 15 % of the initial chamber pressures on the pressure
    measurements that the feedforward uses (``load_force="measured"``): "the position response
    remains unaffected in the presence of noise"."""
    plant = rob.plant()
    ref = _reference(rob, plant.model, _ramp, 4.0)
    c = ModelBasedController(load_force="measured")
    clean = simulate(plant, c, ref, settings=S)
    noise = MeasurementNoise(pressure_fraction=0.15, seed=5, kind="uniform")
    noisy = simulate(plant, c, ref, settings=S, noise=noise)
    assert noisy.success
    # the noise is really there: amplitude 15 % of the initial chamber pressures (Fig. 13(a))
    p0 = initial_state(plant, ref)[13:25]  # [p1; p2] at the start, the noise's reference
    _, n_p = noise.sample(ref.n, p0)
    np.testing.assert_allclose(np.abs(n_p).max(axis=0), 0.15 * p0, rtol=0.02)
    assert np.all(0.15 * p0 > 1e5)  # at least 1 bar of noise on every chamber
    # ... and the leg positions differ from the noise-free run by a fraction of the tracking error
    diff = np.abs(noisy.legs - clean.legs).max()
    assert diff < 0.3 * np.abs(clean.leg_error).max()
    assert np.abs(noisy.leg_error).max() < 1.2 * np.abs(clean.leg_error).max()
