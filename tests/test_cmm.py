"""Seed 000's CMM/SCEE (dynamics/cmm/): kinematics against finite differences and the DH chain,
the vibration modes against a second eigen-solver, the simulation's integrator against CVODES,
the controller's decoupling term against Eq. 6, and the commands that refuse the robot. The
seed's published numbers are the cases ``cmm-*`` of service/reproductions/seed000.py
(tests/test_reproductions.py runs them)."""
from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import eigh
from typer.testing import CliRunner

from dynamics.cmm.description import load_cmm
from dynamics.cmm.kinematics import forward_kinematics, tilt_coupling
from dynamics.cmm.mechanics import joint_pair, static_forces, stiffness_matrix, vibration_modes
from dynamics.description import RobotDescriptionError
from service.cli import app


@pytest.fixture(scope="module")
def desc():
    return load_cmm()


@pytest.mark.parametrize("name", ["lift-tilt", "cro-hro"])
def test_actuator_jacobian_is_the_derivative_of_the_lengths(desc, name):
    """Eq. 22 and 25 (closed forms) against central differences of Eq. 20 and 23."""
    p = joint_pair(desc, name)
    rng = np.random.default_rng(0)
    h = 1e-6
    for q in p.pose + rng.uniform(-0.2, 0.2, (5, 2)):
        fd = np.column_stack([(p.lengths(q + h * e) - p.lengths(q - h * e)) / (2 * h) for e in np.eye(2)])
        assert np.allclose(p.jacobian(q), fd, atol=1e-8)


def test_cro_hro_has_no_kinematic_coupling_and_lift_tilt_has(desc):
    """Section 2: A_hCH is diagonal; the tilt cylinder's length depends on the lift (Eq. 6)."""
    ch, lt = joint_pair(desc, "cro-hro"), joint_pair(desc, "lift-tilt")
    assert abs(ch.jacobian(ch.pose)[0, 1]) == 0 and abs(ch.jacobian(ch.pose)[1, 0]) == 0
    c = tilt_coupling(desc, *lt.pose)
    # holding the tilt cylinder, moving the lift turns the tilt by -A21/A22 (finite difference of z3)
    z3 = lambda q: lt.lengths(q)[1]  # noqa: E731
    from scipy.optimize import brentq
    dl = 1e-4
    t1 = brentq(lambda t: z3([lt.pose[0] + dl, t]) - z3(lt.pose), lt.pose[1] - 0.1, lt.pose[1] + 0.1, xtol=1e-14)
    assert (t1 - lt.pose[1]) / dl == pytest.approx(c, rel=1e-4)
    assert -1.2 < c < -0.8


def test_dh_chain_is_a_rigid_motion_and_travel_translates(desc):
    """Eq. 1-2 (Table 1): orthonormal rotation, the prismatic travel moves the end along z0, the
    symbolic chain equals the numeric one."""
    q = np.array([0.3, 0.2, -0.3, 0.5, -0.4])
    T = forward_kinematics(desc, q)
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    T2 = forward_kinematics(desc, q + np.array([0.25, 0, 0, 0, 0]))
    assert np.allclose(T2[:3, 3] - T[:3, 3], [0, 0, 0.25], atol=1e-12)
    s = ca.SX.sym("q", 5)
    f = ca.Function("fk", [s], [forward_kinematics(desc, s)])
    assert np.allclose(np.asarray(f(q)), T, atol=1e-12)


def test_cartesian_jacobian_against_finite_differences(desc):
    """Eq. 3: J(theta) of the DH chain against central differences of Eq. 1's position; the
    travel's column is the base z axis."""
    from dynamics.cmm.kinematics import cartesian_jacobian
    q = np.array([0.1, 0.17, -0.26, 0.7, -0.35])
    h = 1e-6
    fd = np.column_stack([(forward_kinematics(desc, q + h * e)[:3, 3] - forward_kinematics(desc, q - h * e)[:3, 3])
                          / (2 * h) for e in np.eye(5)])
    J = cartesian_jacobian(desc, q)
    assert np.allclose(J, fd, atol=1e-8) and np.allclose(J[:, 0], [0, 0, 1])


def test_modes_by_a_second_solver(desc):
    """Eq. 12 (eig of M^-1 K) against scipy's generalised symmetric solver of Eq. 10."""
    for name in ("lift-tilt", "cro-hro"):
        p = joint_pair(desc, name)
        w2 = eigh(stiffness_matrix(p, p.pose), p.inertia(p.pose), eigvals_only=True)
        assert np.allclose(vibration_modes(p, p.pose).omega, np.sqrt(w2), rtol=1e-10)


def test_static_forces_balance_gravity_by_virtual_work(desc):
    """F = A_h^-T G / n: the cylinders' power n F . z' equals the gravity torque's G . theta'."""
    p = joint_pair(desc, "lift-tilt")
    q, qd = p.pose, np.array([0.01, -0.02])
    assert np.dot(p.counts() * static_forces(p, q), p.jacobian(q) @ qd) == pytest.approx(np.dot(p.gravity(q), qd),
                                                                                         rel=1e-12)


def test_trapezoid_simulation_against_cvodes(desc):
    """The plant integrated as the experiments do (trapezoid, 4 steps per 2 ms) against CVODES at
    1e-10 over 0.5 s of a held valve opening: the joint angles agree within 1e-4 deg."""
    from dynamics.cmm.simulate import plant_rhs, rest_state
    from dynamics.integrate import Cvodes, Trapezoid, run_segments
    p = joint_pair(desc, "cro-hro")
    rhs = plant_rhs(p)
    x0 = rest_state(p, p.pose)
    segs = [(250, [0.05, -0.03])]
    Xt, _ = run_segments(rhs, x0, segs, 0.002, Trapezoid(substeps=4))
    Xc, _ = run_segments(rhs, x0, segs, 0.002, Cvodes(1e-10, 1e-10))
    assert np.abs(Xt[0:2] - Xc[0:2]).max() < 1e-4 * math.pi / 180
    assert np.abs(Xc[0:2, -1] - p.pose).max() > 0.1 * math.pi / 180  # it did move


def test_decoupling_term_cancels_the_coupling_of_eq6(desc):
    """Eq. 18's term A21 / K_qa_cyl3 theta2' commands the tilt cylinder rate A21 theta2' that keeps
    the tilt still while the lift moves (Eq. 17 with the P term zero)."""
    from dynamics.cmm.simulate import pair_controller, PlantContext
    p = joint_pair(desc, "lift-tilt")
    c = pair_controller(desc, p, ("table2", "table2"), decouple=True)
    q = ca.DM(p.pose)
    meas = ca.vertcat(q, ca.DM.zeros(2))
    ref = ca.vertcat(q, ca.DM([0.001, 0.0]))
    u, _ = c.law(PlantContext(0.002), ca.DM.zeros(4), meas, ref)
    A = p.jacobian(p.pose)
    assert float(u[1]) * c.k_qa_cyl == pytest.approx(A[1, 0] * 0.001, rel=1e-12)  # no tilt error, no tilt rate


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def test_tune_prints_the_seeds_values_beside_the_rules():
    r = run("tune", "cmm", "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    kp = {j["joint"]: (j["kp_rule_ma_deg"], j["seed_kp_rule_ma_deg"]) for j in out["joints"]}
    assert {k: v[1] for k, v in kp.items()} == {"lift": 18.0, "tilt": 13.0, "cro": 1.6, "hro": 15.0}
    # section 4.1: K_pg = 0.4 p_s / (1.2 % u_max) = 0.4 * 140 bar / 0.12 mA
    assert out["pressure_gain_bar_ma"] == pytest.approx(0.4 * 140 / 0.12, rel=1e-12) and out["rated_current_ma"] == 10
    text = run("tune", "cmm")
    assert text.exit_code == 0 and "KP_des (Eq. 13)" in text.stdout and "ASSUMPTION" in text.stdout


def test_commands_refuse_the_cmm_and_tune_refuses_the_iwr(tmp_path):
    path = tmp_path / "line.csv"
    path.write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n1495,1000,0,150,0,-150,10\n"
                    "1505,1000,0,150,0,-150,10\n")
    r = run("plan", path, "--robot", "cmm", "--out", tmp_path / "out.csv")
    assert r.exit_code == 2 and "not a planning robot" in r.output and not (tmp_path / "out.csv").exists()
    r = run("check-robot", "cmm")
    assert r.exit_code == 2 and "not a planning robot" in r.output and "stiffplan tune cmm" in r.output
    r = run("tune", "iwr")
    assert r.exit_code == 2 and "not a joint-controlled CMM" in r.output
    with pytest.raises(RobotDescriptionError):
        from dynamics.description import load_robot
        load_robot("cmm")


def test_a_bad_cmm_file_names_the_field(tmp_path):
    from importlib import resources
    text = resources.files("dynamics.robots").joinpath("cmm.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("bore_m = 0.125", "bore_m = -0.125", 1))
    r = run("tune", bad)
    assert r.exit_code == 2 and "bore_m" in r.output and "-0.125" in r.output


def test_validate_only_cmm_selects_the_seed000_cases():
    """``stiffplan validate --only cmm`` runs the eight seed 000 cases (the registry's cmm-*)."""
    from service.reproductions import select
    cases = select("cmm")
    assert [c.name for c in cases] == ["cmm-kp-rule", "cmm-modes", "cmm-static-forces", "cmm-velocity-gain-ratio",
                                       "cmm-decoupling", "cmm-cro-acc-feedback", "cmm-step-tilt", "cmm-step-lift"]
    assert all(c.source.startswith("seed 000") for c in cases)
    assert {c.figure for c in cases if c.figure} == {"Figs 3-4", "Figs 5, 7", "Fig. 14", "Fig. 15", "Fig. 20", "Fig. 22"}
