"""Forward kinematics of whole trajectories (HybridKinematics.tool_poses, dynamics.stewart_path,
dynamics.kinematics.serial_fk_cols) against independent routes: per-sample Newton Stewart FK
(dynamics.stewart.forward_kinematics) + pinocchio serial FK, scipy's rotation-vector exponential,
the direct loop closure (thesis Eq. 37)."""
import os
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dynamics import stewart
from dynamics.kinematics import build_model, serial_fk, serial_fk_casadi, serial_fk_cols
from dynamics.spatial import rpy_to_matrix
from dynamics.stewart_path import LegGeometry, forward_kinematics_path, leg_lengths_cols, rotate_left_cols
from planner.paths import thesis_line
from planner.plan import PlanSettings, plan_path

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-10  # m and rad: the tool poses of two routes agree to this


def reference_tool_poses(robot, kin, q_full):
    """Tool poses (K, 3), (K, 3, 3) and leg residuals sample by sample: Newton from the default
    start (unrotated, centred) for the Stewart, pinocchio for the serial chain."""
    n = robot.n_serial
    st = robot.stewart
    Rt, pt = rpy_to_matrix(robot.tool.rpy), np.asarray(robot.tool.origin)
    P, R, res = [], [], []
    for qk in q_full:
        R4, p4 = serial_fk(kin.serial, qk[:n])
        fk = stewart.forward_kinematics(st.a, st.b, qk[n:])
        R5, p5 = R4 @ fk.R, p4 + R4 @ fk.p
        P.append(p5 + R5 @ pt)
        R.append(R5 @ Rt)
        res.append(fk.residual)
    return np.array(P), np.array(R), np.array(res)


def assert_same_poses(P, R, Pr, Rr):
    assert np.max(np.abs(P - Pr)) < TOL, np.max(np.abs(P - Pr))
    assert np.max(np.abs(R - Rr)) < TOL, np.max(np.abs(R - Rr))


@pytest.fixture(scope="module")
def planned_q(robot):
    res = plan_path(thesis_line(), robot, PlanSettings(seed=3, verify=False))
    assert res.success, res.message
    return res.trajectory.q


def test_tool_poses_of_a_planned_trajectory_match_per_sample_fk(robot, kin, planned_q):
    P, R, res = kin.tool_poses(planned_q)
    K = len(planned_q)
    assert P.shape == (K, 3) and R.shape == (K, 3, 3) and res.shape == (K,)
    assert np.max(res) < 1e-11
    rng = np.random.default_rng(7)
    idx = np.unique(np.concatenate([[0, 1, K - 2, K - 1], np.linspace(0, K - 1, 150).astype(int),
                                    rng.integers(0, K, 150)]))
    Pr, Rr, rr = reference_tool_poses(robot, kin, planned_q[idx])
    assert np.max(rr) < 1e-11
    assert_same_poses(P[idx], R[idx], Pr, Rr)


def synthetic_jumps(robot, seed=11):
    """~2000 samples of smooth motion with jumps between far-apart poses: at group boundaries,
    inside groups, a one-sample spike and a held pose (the cases where a warm start is poor)."""
    st = robot.stewart
    rng = np.random.default_rng(seed)
    K = 2000
    t = np.linspace(0.0, 1.0, K)
    n_seg = 9
    cuts = np.sort(np.concatenate([[0, 64, 96, 640, 651, 1300], rng.integers(1, K, n_seg - 6)]))
    cuts = np.unique(np.append(cuts, K))
    p = np.empty((K, 3))
    rpy = np.empty((K, 3))
    for a, b in zip(cuts[:-1], cuts[1:]):
        p0 = np.array([0, 0, 0.55]) + rng.uniform(-0.08, 0.08, 3)
        r0 = rng.uniform(-0.12, 0.12, 3)
        v, w = rng.uniform(-0.02, 0.02, 3), rng.uniform(-0.05, 0.05, 3)
        p[a:b] = p0 + (t[a:b, None] - t[a]) * v
        rpy[a:b] = r0 + (t[a:b, None] - t[a]) * w
    p[1000] += [0.05, -0.05, 0.04]  # a spike in the middle of a group
    p[1500:1700] = p[1500]  # held still
    L, _ = stewart.inverse_kinematics(st.a, st.b, rpy_to_matrix(rpy), p)
    qs = robot.lower + rng.random((K, robot.n_serial)) * (robot.upper - robot.lower)
    qs[:1200] = qs[0] + np.linspace(0, 1, 1200)[:, None] * (qs[1] - qs[0])  # smooth, then jumping
    return np.hstack([qs, L])


def test_tool_poses_through_jumps_match_per_sample_fk(robot, kin):
    q = synthetic_jumps(robot)
    P, R, res = kin.tool_poses(q)
    assert np.max(res) < 1e-11
    Pr, Rr, rr = reference_tool_poses(robot, kin, q)
    assert np.max(rr) < 1e-11
    assert_same_poses(P, R, Pr, Rr)


def test_stewart_path_fk_falls_back_on_jumps_and_matches_newton(robot):
    st = robot.stewart
    legs = synthetic_jumps(robot)[:, robot.n_serial:]
    fk = forward_kinematics_path(st.a, st.b, legs)
    assert fk.success, fk.message
    assert fk.n_fallback > 0  # the jumps defeat the chord steps somewhere: Newton took over
    for k in range(0, len(legs), 7):
        ref = stewart.forward_kinematics(st.a, st.b, legs[k])
        assert np.max(np.abs(fk.p[k] - ref.p)) < TOL and np.max(np.abs(fk.R[k] - ref.R)) < TOL
    # rotations stay orthonormal
    RtR = np.einsum("kji,kjl->kil", fk.R, fk.R)
    assert np.max(np.abs(RtR - np.eye(3))) < 1e-14


def test_unsolvable_samples_are_reported_by_the_residual(robot, kin, planned_q):
    """Legs no platform pose can have (one leg 2.5 m longer: further than the other legs and the
    two joint circles can reach) give a large residual at those samples only, also where the
    sample is a coarse one (672, the middle of its group): nothing wrong is returned silently."""
    q = planned_q[:3000].copy()
    bad = [5, 672, 1500, 1501, 2999]
    q[bad, robot.n_serial] += 2.5
    P, R, res = kin.tool_poses(q)
    assert np.all(res[bad] > 1e-3)
    good = np.setdiff1d(np.arange(len(q)), bad)
    assert np.max(res[good]) < 1e-11
    Pr, Rr, _ = reference_tool_poses(robot, kin, q[good[::50]])
    assert_same_poses(P[good[::50]], R[good[::50]], Pr, Rr)


def test_tool_poses_of_one_and_few_samples(robot, kin, planned_q):
    for q in (planned_q[:1], planned_q[100:103], planned_q[:70]):
        P, R, res = kin.tool_poses(q)
        Pr, Rr, _ = reference_tool_poses(robot, kin, q)
        assert_same_poses(P, R, Pr, Rr)
        assert np.max(res) < 1e-11


def test_serial_fk_cols_matches_pinocchio(robot, kin):
    rng = np.random.default_rng(4)
    q = robot.lower + rng.random((40, robot.n_serial)) * (robot.upper - robot.lower)
    R9, p3 = serial_fk_cols(robot, q)
    Rj9, pj3 = serial_fk_cols(robot, q, mount=False)
    mount = robot.serial.stewart_base
    Rm, pm = rpy_to_matrix(mount.rpy), np.asarray(mount.origin)
    for k in range(len(q)):
        Rp, pp = serial_fk(kin.serial, q[k])
        np.testing.assert_allclose(R9[:, k].reshape(3, 3), Rp, rtol=0, atol=1e-14)
        np.testing.assert_allclose(p3[:, k], pp, rtol=0, atol=1e-14)
        RJ = Rj9[:, k].reshape(3, 3)  # the last joint's frame, then the fixed mount gives X4
        np.testing.assert_allclose(RJ @ Rm, Rp, rtol=0, atol=1e-14)
        np.testing.assert_allclose(pj3[:, k] + RJ @ pm, pp, rtol=0, atol=1e-14)


def test_serial_fk_cols_with_oblique_axes_and_tilted_frames(robot):
    """A variant of the chain with axes off x, y, z and rotated joint placements (the general
    Rodrigues branch): serial_fk_cols against pinocchio and the CasADi chain."""
    axes = [(0.6, 0.8, 0.0), (0.0, 0.6, -0.8), (0.48, 0.6, 0.64), (0.8, 0.0, 0.6)]
    rpys = [(10.0, -20.0, 30.0), (0.0, 0.0, 0.0), (-15.0, 5.0, 90.0), (0.0, 40.0, 0.0)]
    joints = [j.model_copy(update={"axis": ax, "rpy_deg": rp}) for j, ax, rp in zip(robot.serial.joints, axes, rpys)]
    oblique = robot.model_copy(update={"serial": robot.serial.model_copy(update={"joints": joints})})
    sm = build_model(oblique)
    q = oblique.lower + np.random.default_rng(8).random((25, 4)) * (oblique.upper - oblique.lower)
    R9, p3 = serial_fk_cols(oblique, q)
    qs = ca.SX.sym("q", 4)
    R4, p4, _, _ = serial_fk_casadi(oblique, qs)
    f = ca.Function("fk", [qs], [R4, p4])
    for k in range(len(q)):
        Rp, pp = serial_fk(sm, q[k])
        Rc, pc = (np.asarray(v) for v in f(q[k]))
        np.testing.assert_allclose(Rp, Rc, rtol=0, atol=1e-13)  # the two references agree
        np.testing.assert_allclose(R9[:, k].reshape(3, 3), Rp, rtol=0, atol=1e-14)
        np.testing.assert_allclose(p3[:, k], pp, rtol=0, atol=1e-14)


@pytest.mark.parametrize("scale", [1e-9, 1e-6, 1e-3, 8e-3, 0.05, 1.5])
def test_rotate_left_cols_is_the_rotation_vector_exponential(scale):
    rng = np.random.default_rng(int(-np.log10(scale) * 10) + 3)
    R = Rotation.random(30, random_state=5).as_matrix()
    w = rng.normal(size=(30, 3)) * scale
    R9 = np.ascontiguousarray(R.reshape(30, 9).T)
    rotate_left_cols(R9, np.ascontiguousarray(w.T))
    Rn = R9.T.reshape(30, 3, 3)
    ref = Rotation.from_rotvec(w).as_matrix() @ R
    err = 5e-15 if scale < 1e-7 else 1e-15  # first-order update below |w| = 1e-7 (docstring)
    assert np.max(np.abs(Rn - ref)) < err
    assert np.max(np.abs(np.einsum("kji,kjl->kil", Rn, Rn) - np.eye(3))) < err


@pytest.mark.parametrize("scale", [1e-9, 1e-3, 0.5])
def test_rotate_left_cols_from_group_rotations(scale):
    """With ``base`` (one rotation per group of 7 columns) the result is exp([w]x) base."""
    rng = np.random.default_rng(2)
    base = Rotation.random(5, random_state=6).as_matrix()
    w = rng.normal(size=(35, 3)) * scale
    R9 = np.full((9, 35), np.nan)  # only written
    rotate_left_cols(R9, np.ascontiguousarray(w.T), base=np.ascontiguousarray(base.reshape(5, 9).T))
    ref = Rotation.from_rotvec(w).as_matrix() @ np.repeat(base, 7, axis=0)
    assert np.max(np.abs(R9.T.reshape(35, 3, 3) - ref)) < 2e-15


def test_leg_lengths_cols_is_the_loop_closure(robot):
    st = robot.stewart
    rng = np.random.default_rng(9)
    R = Rotation.from_rotvec(rng.normal(size=(50, 3)) * 0.2).as_matrix()
    p = np.array([0, 0, 0.55]) + rng.uniform(-0.1, 0.1, (50, 3))
    X = np.empty((15, 50))
    X[0:3], X[3:12] = p.T, R.reshape(50, 9).T
    L = leg_lengths_cols(LegGeometry.of(st.a, st.b), X)
    r = p[:, None, :] + np.einsum("kij,nj->kni", R, st.b) - st.a  # Eq. 37 directly
    np.testing.assert_allclose(L.T, np.linalg.norm(r, axis=2), rtol=0, atol=1e-14)


def test_hybrid_kinematics_and_a_plan_do_not_import_pinocchio():
    code = ("import sys\n"
            "from dynamics.description import load_robot\n"
            "from dynamics.hybrid import HybridKinematics\n"
            "robot = load_robot('iwr')\n"
            "kin = HybridKinematics(robot)\n"
            "P, R, res = kin.tool_poses([robot.home])\n"
            "from dynamics.kinematics import reach_radius\n"
            "reach_radius(robot)\n"
            "assert 'pinocchio' not in sys.modules, 'pinocchio imported'\n"
            "kin.serial\n"
            "assert 'pinocchio' in sys.modules\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
