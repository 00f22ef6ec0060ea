"""Stewart platform rigid-body dynamics (dynamics.mechanics) against independent routes:
pinocchio's RNEA of a free-flyer body, an energy balance, finite differences of the leg
kinematics and the leg-space form of seed 001 Eq. 4-5."""
import casadi as ca
import numpy as np
import pinocchio as pin
from scipy.integrate import solve_ivp

from dynamics.mechanics.rigid_body import RigidBody, combine
from dynamics.mechanics.stewart_dynamics import (StewartModel, bias_forces, forward_dynamics, gravity_wrench,
                                                 inverse_dynamics_legs, kinetic_energy, leg_acceleration_bias,
                                                 leg_kinematics, leg_space_terms, mass_matrix, matrix_to_quat,
                                                 potential_energy, quat_rate, quat_to_matrix)
from dynamics.spatial import rpy_to_matrix
from dynamics.stewart import kinematic_jacobian

RNG = np.random.default_rng(7)


def _model():
    ang_a = np.radians([-10, 10, 110, 130, 230, 250])
    ang_b = np.radians([-50, 50, 70, 170, 190, 290])
    a = np.column_stack([0.6 * np.cos(ang_a), 0.6 * np.sin(ang_a), np.zeros(6)])
    b = np.column_stack([0.3 * np.cos(ang_b), 0.3 * np.sin(ang_b), np.zeros(6)])
    body = RigidBody(120.0, [0.02, -0.01, 0.08], np.array([[6.0, 0.3, -0.2], [0.3, 7.0, 0.1], [-0.2, 0.1, 9.0]]))
    return StewartModel(a=a, b=b, body=body, tool=np.array([0.0, 0.0, 0.15]))


def _np(x):
    return np.asarray(ca.DM(x)).squeeze()


def test_mass_matrix_and_bias_match_pinocchio_rnea():
    m = _model()
    model = pin.Model()
    jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "ff")
    model.appendBodyToJoint(jid, pin.Inertia(m.body.mass, m.body.com, m.body.inertia), pin.SE3.Identity())
    g = np.array([0.3, -2.0, -9.5])
    model.gravity = pin.Motion(np.concatenate([g, np.zeros(3)]))
    data = model.createData()
    for _ in range(5):
        R = rpy_to_matrix(RNG.uniform(-0.4, 0.4, 3))
        p = np.array([0.05, -0.02, 0.6]) + RNG.uniform(-0.05, 0.05, 3)
        xd = RNG.normal(size=6)
        xdd = RNG.normal(size=6)
        qw = matrix_to_quat(R)
        q = np.concatenate([p, qw[1:], qw[:1]])  # pinocchio: x, y, z, qx, qy, qz, qw
        v_loc = np.concatenate([R.T @ xd[:3], R.T @ xd[3:]])
        # d/dt of the local coordinates: R^T (pdd - w x pd), R^T wd
        a_loc = np.concatenate([R.T @ (xdd[:3] - np.cross(xd[3:], xd[:3])), R.T @ xdd[3:]])
        tau = pin.rnea(model, data, q, v_loc, a_loc)
        w_ref = np.concatenate([R @ tau[:3], R @ tau[3:]])
        Rd = ca.DM(R)
        ours = _np(mass_matrix(m.body, Rd) @ xdd + bias_forces(m.body, Rd, xd[3:]) - gravity_wrench(m.body, Rd, g))
        np.testing.assert_allclose(ours, w_ref, rtol=1e-10, atol=1e-9)


def test_leg_jacobian_and_acceleration_bias_by_finite_differences():
    m = _model()
    R0 = rpy_to_matrix([0.1, -0.2, 0.3])
    p0 = np.array([0.02, 0.03, 0.55])
    xd = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2])
    L0, _, _, J = leg_kinematics(m, ca.DM(R0), ca.DM(p0))
    np.testing.assert_allclose(_np(J), kinematic_jacobian(m.a, m.b, R0, p0), atol=1e-14)

    def legs_at(t):  # constant twist motion: p = p0 + v t, R = exp(w t) R0
        w = xd[3:]
        th = np.linalg.norm(w) * t
        k = w / np.linalg.norm(w)
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        Rt = (np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K) @ R0
        return _np(leg_kinematics(m, ca.DM(Rt), ca.DM(p0 + xd[:3] * t))[0])

    h = 1e-4
    ld = (legs_at(h) - legs_at(-h)) / (2 * h)
    ldd = (legs_at(h) - 2 * legs_at(0) + legs_at(-h)) / h**2
    np.testing.assert_allclose(ld, _np(J) @ xd, atol=1e-7)
    np.testing.assert_allclose(ldd, _np(leg_acceleration_bias(m, ca.DM(R0), ca.DM(p0), ca.DM(xd))), atol=1e-5)


def _rhs_factory(m, g, k_leg, L_rest):
    def rhs(t, y):
        p, q, xd = y[:3], y[3:7], y[7:13]
        R = quat_to_matrix(ca.DM(q))
        L = leg_kinematics(m, R, ca.DM(p))[0]
        F = -k_leg * (L - ca.DM(L_rest))
        xdd = forward_dynamics(m, R, ca.DM(p), ca.DM(xd), F, ca.DM(g), ca.DM.zeros(6))
        return np.concatenate([xd[:3], _np(quat_rate(ca.DM(q), ca.DM(xd[3:]))), _np(xdd)])
    return rhs


def test_energy_balance_of_platform_on_spring_legs_under_gravity():
    """Legs as linear springs: kinetic + gravity + spring energy stays constant (tilted gravity)."""
    m = _model()
    g = np.array([1.0, -3.0, -9.2])
    k_leg = 2.0e4
    R0 = rpy_to_matrix([0.05, -0.03, 0.02])
    p0 = np.array([0.0, 0.0, 0.55])
    L_rest = _np(leg_kinematics(m, ca.DM(np.eye(3)), ca.DM(p0))[0])
    y0 = np.concatenate([p0, matrix_to_quat(R0), [0.05, 0.0, -0.02, 0.2, -0.1, 0.3]])

    def energy(y):
        R = quat_to_matrix(ca.DM(y[3:7]))
        L = _np(leg_kinematics(m, R, ca.DM(y[:3]))[0])
        return float(kinetic_energy(m.body, R, ca.DM(y[7:13])) + potential_energy(m.body, R, ca.DM(y[:3]), ca.DM(g))
                     ) + 0.5 * k_leg * float(np.sum((L - L_rest) ** 2))

    sol = solve_ivp(_rhs_factory(m, g, k_leg, L_rest), (0, 0.6), y0, rtol=1e-10, atol=1e-12, method="DOP853")
    E = np.array([energy(sol.y[:, k]) for k in range(sol.y.shape[1])])
    assert np.ptp(E) < 1e-6 * (np.max(np.abs(E)) + 1.0)
    # the motion is not trivial: the platform sags and swings by centimetres
    assert np.ptp(sol.y[2]) > 0.005


def test_leg_space_form_equals_cartesian_inverse_dynamics():
    """Seed 001 Eq. 4-5: M* lddot + V* + G* equals J^-T (M xdd + h - w_g)."""
    m = _model()
    R = ca.DM(rpy_to_matrix([0.1, 0.05, -0.2]))
    p = ca.DM([0.01, -0.02, 0.58])
    xd = ca.DM([0.1, 0.0, -0.1, 0.2, 0.3, -0.1])
    xdd = ca.DM([0.5, -0.3, 1.0, -2.0, 0.4, 1.5])
    g = ca.DM([0.0, 0.0, -9.81])
    _, _, _, J = leg_kinematics(m, R, p)
    ldd = J @ xdd + leg_acceleration_bias(m, R, p, xd)
    Ms, Vs, Gs = leg_space_terms(m, R, p, xd, g)
    F1 = _np(Ms @ ldd + Vs + Gs)
    F2 = _np(inverse_dynamics_legs(m, R, p, xd, xdd, g, ca.DM.zeros(6)))
    np.testing.assert_allclose(F1, F2, rtol=1e-10, atol=1e-8)
    # M* symmetric positive definite
    Msn = _np(Ms)
    np.testing.assert_allclose(Msn, Msn.T, atol=1e-9)
    assert np.min(np.linalg.eigvalsh(Msn)) > 0


def test_payload_combination_parallel_axis():
    a = RigidBody.box(10.0, (0.2, 0.4, 0.1), com=(0.0, 0.0, 0.0))
    b = RigidBody.box(10.0, (0.2, 0.4, 0.1), com=(0.0, 0.0, 0.1))
    ab = combine(a, b)
    ref = RigidBody.box(20.0, (0.2, 0.4, 0.2), com=(0.0, 0.0, 0.05))  # the same two boxes, stacked
    np.testing.assert_allclose(ab.com, ref.com)
    np.testing.assert_allclose(ab.inertia, ref.inertia, rtol=1e-12)


def test_forward_dynamics_inverts_the_mass_matrix():
    """The closed-form block solve of forward_dynamics equals M^-1 (J^T F + w_g + w_ext - h)."""
    m = _model()
    R = ca.DM(rpy_to_matrix([0.2, -0.1, 0.4]))
    p = ca.DM([0.02, 0.01, 0.57])
    xd = ca.DM([0.1, -0.2, 0.3, 0.5, -0.4, 0.2])
    F = ca.DM([100.0, -50.0, 300.0, 20.0, -10.0, 80.0])
    g = ca.DM([0.5, -1.0, -9.7])
    w = ca.DM([3.0, -2.0, 1.0, 0.5, 0.2, -0.3])
    _, _, _, J = leg_kinematics(m, R, p)
    ref = np.linalg.solve(_np(mass_matrix(m.body, R)),
                          _np(J.T @ F + gravity_wrench(m.body, R, g) + w - bias_forces(m.body, R, xd[3:])))
    np.testing.assert_allclose(_np(forward_dynamics(m, R, p, xd, F, g, w)), ref, rtol=1e-11, atol=1e-11)
