"""Kinematics: CasADi chain vs pinocchio, Stewart IK/FK, hybrid IK, workspace (thesis Fig. 17)."""
import casadi as ca
import numpy as np
import pytest

from dynamics import stewart
from dynamics.hybrid import UnreachableError
from dynamics.kinematics import serial_chain_function, serial_fk, serial_fk_casadi, serial_fk_cols, serial_jacobian
from dynamics.spatial import matrix_to_rpy, rpy_to_matrix, skew
from dynamics.reference import POINT_A_P, POINT_A_R, Q_A


def random_q(robot, n, seed=0):
    rng = np.random.default_rng(seed)
    return robot.lower + rng.random((n, robot.n_serial)) * (robot.upper - robot.lower)


def test_rpy_round_trip():
    rng = np.random.default_rng(3)
    rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3], (50, 3))
    np.testing.assert_allclose(matrix_to_rpy(rpy_to_matrix(rpy)), rpy, atol=1e-12)
    R = rpy_to_matrix(rpy)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)


def test_casadi_chain_matches_pinocchio(robot, kin):
    q = ca.SX.sym("q", robot.n_serial)
    R4, p4, _, _ = serial_fk_casadi(robot, q)
    f = ca.Function("fk", [q], [R4, p4, ca.jacobian(p4, q)])
    for qk in random_q(robot, 20):
        Rp, pp = serial_fk(kin.serial, qk)
        Rc, pc, Jp = (np.asarray(v) for v in f(qk))
        np.testing.assert_allclose(Rc, Rp, atol=1e-12)
        np.testing.assert_allclose(pc.ravel(), pp, atol=1e-12)
        # linear part of pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian = d p4 / dq
        J = serial_jacobian(kin.serial, qk)
        np.testing.assert_allclose(Jp, J[:3], atol=1e-12)


def test_one_serial_fk_for_numpy_and_casadi_matches_pinocchio(robot, kin):
    """Issue 17 item 3: one forward kinematics (the SX Function serial_chain_function), evaluated
    on numpy rows (serial_fk_cols, the batched map), as SX expressions (serial_fk_casadi) and as
    an MX call, all within 1e-12 of pinocchio (the serial-kinematics reference) on 200 random
    configurations over the joint ranges; the world axes and origins it returns against
    pinocchio's joint placements (oMi)."""
    import pinocchio as pin
    f = serial_chain_function(robot)
    assert serial_chain_function(robot) is f  # one per description
    q = random_q(robot, 200, seed=11)
    R9, p3 = serial_fk_cols(robot, q)
    qs, qm = ca.SX.sym("q", robot.n_serial), ca.MX.sym("q", robot.n_serial)
    Rs, ps, axes, origins = serial_fk_casadi(robot, qs)
    g_sx = ca.Function("g_sx", [qs], [Rs, ps, ca.horzcat(*axes), ca.horzcat(*origins)])
    Rm, pm, _, _ = serial_fk_casadi(robot, qm)
    g_mx = ca.Function("g_mx", [qm], [Rm, pm])
    data = kin.serial.model.createData()
    for k, qk in enumerate(q):
        Rp, pp = serial_fk(kin.serial, qk)
        np.testing.assert_allclose(R9[:, k].reshape(3, 3), Rp, rtol=0, atol=1e-12)
        np.testing.assert_allclose(p3[:, k], pp, rtol=0, atol=1e-12)
        Rc, pc, A, O = (np.asarray(v) for v in g_sx(qk))
        np.testing.assert_allclose(Rc, Rp, rtol=0, atol=1e-12)
        np.testing.assert_allclose(pc.ravel(), pp, rtol=0, atol=1e-12)
        Rx, px = (np.asarray(v) for v in g_mx(qk))
        np.testing.assert_allclose(Rx, Rp, rtol=0, atol=1e-12)
        np.testing.assert_allclose(px.ravel(), pp, rtol=0, atol=1e-12)
        pin.forwardKinematics(kin.serial.model, data, qk)
        for j, (jid, jd) in enumerate(zip(kin.serial.joint_ids, robot.serial.joints)):
            M = data.oMi[jid]
            ax = np.asarray(jd.axis, float)
            np.testing.assert_allclose(A[:, j], M.rotation @ ax, rtol=0, atol=1e-12)
            # the joint's origin before its own motion: oMi moved back along the axis (prismatic)
            o = M.translation - (M.rotation @ ax) * qk[j] if jd.type == "prismatic" else M.translation
            np.testing.assert_allclose(O[:, j], o, rtol=0, atol=1e-12)


def test_pinocchio_jacobian_finite_differences(robot, kin):
    qk = random_q(robot, 1, seed=5)[0]
    J = serial_jacobian(kin.serial, qk)
    R0, p0 = serial_fk(kin.serial, qk)
    h = 1e-7
    for j in range(robot.n_serial):
        dq = np.zeros(robot.n_serial)
        dq[j] = h
        Rp, pp = serial_fk(kin.serial, qk + dq)
        Rm, pm = serial_fk(kin.serial, qk - dq)
        np.testing.assert_allclose((pp - pm) / (2 * h), J[:3, j], atol=1e-7)
        W = (Rp - Rm) / (2 * h) @ R0.T  # = [omega]x
        np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], J[3:, j], atol=1e-7)


def test_stewart_ik_fk_round_trip(robot):
    st = robot.stewart
    rng = np.random.default_rng(1)
    for _ in range(20):
        p = np.array([0, 0, 0.55]) + rng.uniform(-0.08, 0.08, 3)
        R = rpy_to_matrix(rng.uniform(-0.15, 0.15, 3))
        L, s = stewart.inverse_kinematics(st.a, st.b, R, p)
        np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1.0, atol=1e-14)
        res = stewart.forward_kinematics(st.a, st.b, L)
        assert res.success, res.message
        np.testing.assert_allclose(res.p, p, atol=1e-10)
        np.testing.assert_allclose(res.R, R, atol=1e-10)


def test_stewart_jacobian_finite_differences(robot):
    st = robot.stewart
    R = rpy_to_matrix([0.05, -0.03, 0.1])
    p = np.array([0.02, -0.01, 0.56])
    J = stewart.kinematic_jacobian(st.a, st.b, R, p)
    h = 1e-7
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        Rp = (np.eye(3) + skew(e[3:]) + skew(e[3:]) @ skew(e[3:]) / 2) @ R
        Rm = (np.eye(3) - skew(e[3:]) + skew(e[3:]) @ skew(e[3:]) / 2) @ R
        Lp, _ = stewart.inverse_kinematics(st.a, st.b, Rp, p + e[:3])
        Lm, _ = stewart.inverse_kinematics(st.a, st.b, Rm, p - e[:3])
        np.testing.assert_allclose((Lp - Lm) / (2 * h), J[:, k], atol=1e-7)


def test_hybrid_ik_matches_pinocchio_and_stewart(robot, kin):
    """Batched CasADi hybrid IK vs pinocchio serial FK + numpy Stewart IK (an independent route)."""
    q = Q_A + np.random.default_rng(2).normal(0, 0.02, (30, 4))
    L = kin.legs(q, POINT_A_P, POINT_A_R)
    Rt = rpy_to_matrix(robot.tool.rpy)
    for k in range(len(q)):
        R4, p4 = serial_fk(kin.serial, q[k])
        R5 = POINT_A_R @ Rt.T
        p5 = POINT_A_P - R5 @ np.asarray(robot.tool.origin)
        Lk, _ = stewart.inverse_kinematics(robot.stewart.a, robot.stewart.b, R4.T @ R5, R4.T @ (p5 - p4))
        np.testing.assert_allclose(L[k], Lk, atol=1e-12)


def test_point_a_reachable(robot, kin):
    legs = kin.check(Q_A, POINT_A_P, POINT_A_R, margin=robot.stewart.stroke_margin - 1e-6)
    assert legs.shape == (6,)


def test_unreachable_reports_leg_and_joint(robot, kin):
    q = Q_A.copy()
    q[0] += 0.6  # carriage 0.6 m away: legs cannot stretch that far
    with pytest.raises(UnreachableError, match=r"leg \d length"):
        kin.check(q, POINT_A_P, POINT_A_R)
    q = Q_A.copy()
    q[3] = np.radians(-30)  # outside a4's range [-88, -42] deg
    with pytest.raises(UnreachableError, match="joint a4"):
        kin.check(q, POINT_A_P, POINT_A_R)


def test_cube_workspace_reachable_by_stewart(robot):
    """Thesis Fig. 17: the 200 mm cube 450..650 mm above the base, platform unrotated, within strokes."""
    st = robot.stewart
    g = np.linspace(-0.1, 0.1, 9)
    pts = np.array([[x, y, z] for x in g for y in g for z in np.linspace(0.45, 0.65, 9)])
    L, _ = stewart.inverse_kinematics(st.a, st.b, np.eye(3), pts)
    assert L.min() >= st.leg.length_min + st.stroke_margin
    assert L.max() <= st.leg.length_max - st.stroke_margin
