"""dynamics.identification (thesis Eq. 81-92) against independent routes: the network's
Jacobians against finite differences, the modified LM's chain rule (Eq. 89) against the plain LM
on the same problem, the damping's 1e15 stop; and ``stiffplan identify``. The thesis's case
studies themselves are cases of the validation suite (tests/test_reproductions.py)."""
from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from dynamics.identification.lm import LMSettings, train_indirect
from dynamics.identification.network import (Network, NetworkShape, forward, initial_weights, input_jacobian,
                                             output_jacobian)
from service.cli import app

SHAPE = NetworkShape(3, 5, 2)


def test_output_jacobian_is_the_finite_difference_of_the_outputs():
    rng = np.random.default_rng(0)
    w = initial_weights(SHAPE, 4)
    xs = rng.uniform(-1, 1, (7, 3))
    J = output_jacobian(SHAPE, w, xs)
    h = 1e-6
    fd = np.stack([(forward(SHAPE, w + h * e, xs) - forward(SHAPE, w - h * e, xs)) / (2 * h)
                   for e in np.eye(SHAPE.n_weights)], axis=-1)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-9)
    assert J.shape == (7, 2, SHAPE.n_weights) and SHAPE.n_weights == 5 * 4 + 2 * 6


def test_input_jacobian_is_the_finite_difference_in_raw_units():
    net = Network(SHAPE, initial_weights(SHAPE, 1), np.array([2.0, 0.5, 10.0]))
    x = np.random.default_rng(2).uniform(-1, 1, (4, 3)) * net.x_scale
    h = 1e-6 * net.x_scale
    fd = np.stack([(net(x + h[i] * e) - net(x - h[i] * e)) / (2 * h[i]) for i, e in enumerate(np.eye(3))], axis=-1)
    np.testing.assert_allclose(input_jacobian(net, x), fd, rtol=1e-6, atol=1e-9)


def test_chain_rule_through_a_linear_known_part_is_the_plain_lm():
    """Known part o = 2 y + c (dy/do = 2): training on o^t = 2 g(x) + c must give the same weights
    as the plain LM on y^t = g(x) (its errors are half, its Jacobian half, Eq. 85 vs Eq. 88: the
    step (4 J^T J + mu I)^-1 2 J^T E differs only by the damping's scale; with mu scaled by 4 the
    two runs are the same), and the central-difference M (no analytic derivative) the same again."""
    x = np.linspace(-1, 1, 40)[:, None]
    g = np.sin(2 * x)
    shape = NetworkShape(1, 6, 1)
    plain = train_indirect(shape, x, g, lambda y: y, lambda y: np.ones((len(y), 1, 1)), seed=3,
                           settings=LMSettings(mu0=1e-3, max_iter=15))
    chain = train_indirect(shape, x, 2 * g + 0.7, lambda y: 2 * y + 0.7, lambda y: np.full((len(y), 1, 1), 2.0),
                           seed=3, settings=LMSettings(mu0=4e-3, max_iter=15))
    fd = train_indirect(shape, x, 2 * g + 0.7, lambda y: 2 * y + 0.7, None, seed=3,
                        settings=LMSettings(mu0=4e-3, max_iter=15))
    np.testing.assert_allclose(chain.network.weights, plain.network.weights, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(fd.network.weights, chain.network.weights, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(chain.rms, 2 * plain.rms, rtol=1e-6)
    assert plain.rms[-1] < 1e-2 * plain.rms[0] and np.all(np.diff(plain.rms) < 0)  # each taken step lowers it


def test_damping_stops_at_1e15_when_no_step_lowers_the_error():
    """A known part that ignores the network (do/dy = 0): J_o = 0, no step helps, mu grows by 10
    from 1e-3 until it passes the thesis's maximum 1e15 and training stops there."""
    x = np.linspace(0, 1, 10)[:, None]
    r = train_indirect(NetworkShape(1, 3, 1), x, np.ones((10, 1)), lambda y: 0.0 * y, None, seed=0)
    assert r.nit == 0 and "1e+15" in r.message and r.success
    assert r.rms[0] == pytest.approx(1.0)


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def test_identify_cli_json_plots_and_bad_case(tmp_path):
    r = run("identify", "second-order", "--json", "--plots", tmp_path / "p")
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["case"] == "second-order" and d["network"] == {"inputs": 2, "hidden": 10, "outputs": 1}
    assert d["c_estimate_n_s_m"] == pytest.approx(5.0, rel=1e-3) and d["k_estimate_n_m"] == pytest.approx(10, rel=1e-3)
    assert len(d["rms_per_iteration"]) == d["iterations"] + 1
    assert d["written"] == [str(tmp_path / "p" / "second-order.png")]
    assert (tmp_path / "p" / "second-order.png").read_bytes()[:4] == b"\x89PNG"
    r = run("identify", "sine")
    assert r.exit_code == 0 and "rms_validation" in r.output, r.output
    r = run("identify", "capaman-2", "--json")
    assert r.exit_code == 2 and json.loads(r.stdout)["error"]["field"] == "CASE"


# --- CaPaMan (thesis sec. 4.2.1, 4.3.3 C) -------------------------------------------------------

def _cranks(t):
    from dynamics.identification.cases import capaman_cranks
    return capaman_cranks()(t)


def test_capaman_kinematics_close_every_loop_and_invert():
    """Forward kinematics satisfies Eq. 62-67, and the crank angles read back from the pose by the
    closed-form inverse (theta_i = atan2(z.(C_i - O_i) - bar, t_i.(C_i - O_i))) are the inputs."""
    from dynamics.identification.capaman import CaPaMan, constraints, forward_kinematics
    from dynamics.spatial import rpy_to_matrix
    cp = CaPaMan()
    th = _cranks(np.linspace(0.0, 4.0, 9))
    pose = forward_kinematics(cp, th)
    assert np.abs(constraints(cp, pose, th)).max() < 1e-12
    O, r, t, A = cp.frames()
    C = pose[:, None, :3] + np.einsum("nij,kj->nki", rpy_to_matrix(pose[:, 3:]), A)
    back = np.arctan2((C - O)[..., 2] - cp.bar, np.einsum("nki,ki->nk", C - O, t))
    np.testing.assert_allclose(back, th, atol=1e-12)
    assert np.ptp(pose[:, 1]) > 0.05 and np.ptp(pose[:, 0]) < 1e-12  # legs 1, 2 move the platform along y


def test_capaman_inverse_dynamics_balances_power():
    """Independent of the Jacobian transposes: tau . theta' = dE/dt - F_e . v_P + F_f . s' with the
    energy E from every body's own velocity and height (dE/dt by central differences in time)."""
    from dynamics.identification.capaman import (CaPaMan, energy, friction_forces, friction_torques, motion,
                                                 rigid_torques, slider_normal_forces)
    cp = CaPaMan()
    t = np.linspace(0.1, 3.9, 12)
    d = 1e-3
    m, mp, mm = (motion(cp, _cranks, t + k) for k in (0.0, d, -d))
    f = friction_forces(cp, slider_normal_forces(cp, m), m.vel.s)
    tau = rigid_torques(cp, m) + friction_torques(m, f)
    p_in = np.sum(tau * m.theta_d, axis=1)
    p_out = (energy(cp, mp) - energy(cp, mm)) / (2 * d) - m.vel.P @ np.asarray(cp.payload_n) + np.sum(f * m.vel.s, 1)
    np.testing.assert_allclose(p_in, p_out, atol=1e-4 * np.abs(p_in).max())
    assert np.abs(p_in).max() > 0.1  # a real load, not a trivial balance


def test_capaman_slider_forces_carry_the_load():
    """A vertical payload on the level symmetric platform: each leg carries a third of payload plus
    platform weight."""
    from dynamics.identification.capaman import G, CaPaMan, motion, slider_normal_forces
    cp = CaPaMan()
    m = motion(cp, lambda t: np.full((len(np.atleast_1d(t)), 3), np.pi / 2), np.array([0.0]))
    N = slider_normal_forces(cp, m)
    np.testing.assert_allclose(N, (50.0 + cp.platform_mass * G) / 3, rtol=1e-12)


# ---------------------------------------------- the identified friction as the IWR feedforward's term
def test_network_expr_is_the_numpy_network_and_clips_to_the_domain():
    """dynamics.identification.leg_friction.network_expr (CasADi, inside the controller) gives the
    numpy network's outputs (network.forward, a second implementation) and clips its input."""
    import casadi as ca

    from dynamics.identification.leg_friction import IdentifiedFriction, network_expr
    shape = NetworkShape(1, 10, 1)
    net = Network(shape, initial_weights(shape, 3), np.array([0.02]))
    v = np.linspace(-0.05, 0.05, 13)
    got = np.asarray(ca.evalf(network_expr(net, ca.DM(v)))).ravel()
    np.testing.assert_allclose(got, net(v[:, None])[:, 0], rtol=1e-12, atol=1e-12)
    term = IdentifiedFriction(net, 0.03)
    clipped = np.asarray(ca.evalf(term(ca.DM(v)))).ravel()
    np.testing.assert_allclose(clipped, net(np.clip(v, -0.03, 0.03)[:, None])[:, 0], rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="1-input"):
        network_expr(Network(SHAPE, initial_weights(SHAPE, 0), np.ones(3)), ca.DM(v))


def test_nn_controllers_add_the_term_to_the_load_feedforward():
    """``phase-lag+nn``: the load feedforward F_d is the plain controller's plus the term at the
    desired leg speeds, nothing else changes; the names are registered, a ``+nn`` without a term
    or on a controller without the load feedforward is refused."""
    import casadi as ca

    from dynamics.control.base import reference_view
    from dynamics.control.registry import UnknownControllerError, controller_names, make_controller
    from dynamics.description import load_robot
    from dynamics.hybrid_plant import hybrid_reference, iwr_plant, load_platform_dynamics
    from dynamics.identification.leg_friction import IdentifiedFriction
    from service.reproductions.identification import short_leg_path
    robot = load_robot("iwr")
    plant = iwr_plant(robot, load_platform_dynamics(robot.origin))
    ref, _, _ = hybrid_reference(robot, plant.model, short_leg_path(robot))
    ctx = plant.context(0.002)
    r0 = ref.packed()[:, 250]  # legs moving (t = 0.5 s)
    shape = NetworkShape(1, 10, 1)
    term = IdentifiedFriction(Network(shape, initial_weights(shape, 1), np.array([0.02])), 0.04)
    plain = make_controller("phase-lag", ctx, ref.packed()[:, 0])
    nn = make_controller("phase-lag+nn", ctx, ref.packed()[:, 0], unknown_force=term)
    assert nn.name == "phase-lag+nn" and {"phase-lag+nn", "acc-fb+nn+ff"} <= set(controller_names())
    r = reference_view(ca.DM(r0))
    diff = np.asarray(ca.evalf(nn.load_force(ctx, r) - plain.load_force(ctx, r))).ravel()
    ld = np.asarray(ref.ld[250])
    assert np.max(np.abs(ld)) > 1e-3
    np.testing.assert_allclose(diff, term.network(ld[:, None])[:, 0], rtol=1e-9, atol=1e-9)
    assert np.array_equal(nn.kp_out, plain.kp_out) and nn.tau == plain.tau
    assert make_controller("phase-lag+nn+ff", ctx, ref.packed()[:, 0], unknown_force=term).name == "phase-lag+nn+ff"
    with pytest.raises(ValueError, match="unknown-dynamics term"):
        make_controller("phase-lag+nn", ctx, ref.packed()[:, 0])
    with pytest.raises(UnknownControllerError):
        make_controller("model-based+nn", ctx, ref.packed()[:, 0], unknown_force=term)
