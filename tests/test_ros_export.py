"""URDF export and the ROS 2 JointTrajectory document (issue 21), checked by independent routes.

- The URDF (dynamics.urdf) loads in pinocchio (buildModelFromUrdf, its own URDF parser); its
  joints carry the description's types, axes and limits; its frame ``tool``, driven by a planned
  trajectory's serial joints and platform joints, lands on the planned tool pose (the planner's
  forward kinematics of the legs) to 1e-9 m / 1e-9 rad at every sample.
- The platform joints are the legs' platform pose: the Stewart inverse kinematics (thesis Eq. 37)
  at them returns the planned leg lengths to 1e-9 m, and their rates, mapped by the leg Jacobian
  (l_dot_i = s_i . (v + w x R b_i)), return the planned leg velocities.
- The YAML, read back by PyYAML, has the message's fields; the machine joints' positions,
  velocities and accelerations are the CSV's columns at the CSV's times.
"""
from __future__ import annotations

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from dynamics.description import load_robot
from dynamics.spatial import matrix_to_rpy, rotation_angle, rpy_to_matrix
from dynamics.urdf import PLATFORM_JOINTS, TOOL_LINK, platform_joint_values, platform_pose, urdf_text
from service.cli import app
from tests.service_support import LINE20

ROBOT = load_robot("iwr")
MACHINE = ["l1", "l2", "a3", "a4"] + [f"leg{i}" for i in range(1, 7)]


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def planned():
    """The 20 mm line with approach and retreat (all serial joints move), planned in this process."""
    from planner.warm import PlannerCache
    from service.usecases import PathInput, PlanOptions, PlanRequest, plan_job
    return plan_job(PlanRequest("iwr", PathInput.from_document(LINE20), PlanOptions(seed=0)), cache=PlannerCache())


@pytest.fixture(scope="module")
def urdf_model(tmp_path_factory):
    import pinocchio as pin
    out = tmp_path_factory.mktemp("urdf") / "iwr.urdf"
    r = run("export", "urdf", "--robot", "iwr", "--out", out)
    assert r.exit_code == 0, r.output
    return pin.buildModelFromUrdf(str(out))


def test_urdf_joints_are_the_description(urdf_model):
    m = urdf_model
    for j in ROBOT.serial.joints:
        jid = m.getJointId(j.name)
        assert jid < m.njoints, j.name
        k = m.joints[jid].idx_q
        assert m.lowerPositionLimit[k] == pytest.approx(j.lower, abs=1e-12)
        assert m.upperPositionLimit[k] == pytest.approx(j.upper, abs=1e-12)
        assert m.velocityLimit[m.joints[jid].idx_v] == pytest.approx(j.vmax, abs=1e-12)
    assert [m.names[i] for i in range(1, m.njoints)] == [j.name for j in ROBOT.serial.joints] + [
        "platform_x", "platform_y", "platform_z", "platform_yaw", "platform_pitch", "platform_roll"]
    assert m.existFrame(TOOL_LINK) and m.existFrame("stewart_base")


def _tool_frames(model, q_serial: np.ndarray, plat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import pinocchio as pin
    data = model.createData()
    fid = model.getFrameId(TOOL_LINK)
    names = [j.name for j in ROBOT.serial.joints] + list(PLATFORM_JOINTS)
    idx = [model.joints[model.getJointId(n)].idx_q for n in names]
    P, R = np.empty((len(q_serial), 3)), np.empty((len(q_serial), 3, 3))
    for k in range(len(q_serial)):
        q = np.zeros(model.nq)
        q[idx] = np.concatenate([q_serial[k], plat[k]])
        pin.framesForwardKinematics(model, data, q)
        P[k], R[k] = data.oMf[fid].translation, data.oMf[fid].rotation
    return P, R


def test_urdf_tool_frame_lands_on_the_planned_tool_pose(urdf_model, planned):
    res = planned.result
    q = res.trajectory.q
    n = ROBOT.n_serial
    assert np.ptp(q[:, :n], axis=0).min() > 1e-3  # every serial joint moves (approach and retreat)
    pick = np.unique(np.r_[np.arange(0, len(q), 25), len(q) - 1])
    plat = platform_joint_values(ROBOT, q[pick, :n], res.tool.positions[pick], res.tool.rotations[pick])
    P, R = _tool_frames(urdf_model, q[pick, :n], plat)
    assert np.abs(P - res.tool.positions[pick]).max() < 1e-9
    assert rotation_angle(R, res.tool.rotations[pick]).max() < 1e-9


def test_platform_joints_assemble_the_planned_legs(planned):
    res = planned.result
    tr, n = res.trajectory, ROBOT.n_serial
    p45, R45 = platform_pose(ROBOT, tr.q[:, :n], res.tool.positions, res.tool.rotations)
    st = ROBOT.stewart
    r = p45[:, None, :] + np.einsum("kij,lj->kli", R45, st.b) - st.a[None]
    assert np.abs(np.linalg.norm(r, axis=2) - tr.q[:, n:]).max() < 1e-9
    # the joint values are the pose: R45 = Rz(yaw) Ry(pitch) Rx(roll) (the path files' convention)
    vals = platform_joint_values(ROBOT, tr.q[:, :n], res.tool.positions, res.tool.rotations)
    assert np.abs(vals[:, :3] - p45).max() == 0.0
    assert rotation_angle(rpy_to_matrix(vals[:, 3:]), R45).max() < 1e-12


@pytest.fixture(scope="module")
def ros2_doc(tmp_path_factory):
    """plan --no-approach --ros2 on the 20 mm line: (the YAML read by PyYAML, the CSV's table)."""
    import polars as pl
    d = tmp_path_factory.mktemp("ros2")
    (d / "line.csv").write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n"
                                "1490,1000,0,150,0,-150,10\n1510,1000,0,150,0,-150,10\n")
    r = run("plan", d / "line.csv", "--out", d / "t.csv", "--ros2", d / "t.yaml", "--no-approach", "--spacing", "5")
    assert r.exit_code == 0, r.output
    return yaml.safe_load((d / "t.yaml").read_text()), pl.read_csv(d / "t.csv")


def test_ros2_document_is_the_csv(ros2_doc):
    doc, csv = ros2_doc
    assert doc["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "world"}
    assert doc["joint_names"] == MACHINE + list(PLATFORM_JOINTS)
    pts = doc["points"]
    assert len(pts) == csv.height
    t = np.array([p["time_from_start"]["sec"] + p["time_from_start"]["nanosec"] * 1e-9 for p in pts])
    assert np.abs(t - csv["t_s"].to_numpy()).max() < 1e-12
    assert all(0 <= p["time_from_start"]["nanosec"] < 10**9 and p["effort"] == [] for p in pts)
    cols = [f"{j}_{'rad' if j.startswith('a') else 'm'}" for j in MACHINE]
    for field, suffix in (("positions", ""), ("velocities", "_s"), ("accelerations", "_s2")):
        got = np.array([p[field] for p in pts])
        assert got.shape == (len(pts), 16) and all(isinstance(v, float) for v in pts[3][field])
        want = np.column_stack([csv[c + suffix].to_numpy() for c in cols])
        assert np.array_equal(got[:, :10], want), field  # the CSV's numbers, exactly


def test_ros2_platform_rates_map_to_the_leg_velocities(ros2_doc):
    """l_dot_i = s_i . (v + w x R b_i) (the Stewart's velocity Jacobian, thesis Eq. 40) with v, w
    from the platform joints' velocities (w by the roll-pitch-yaw rate map of R = Rz Ry Rx) gives the
    planner's leg velocities within the central differences' O(dt^2) error."""
    doc, csv = ros2_doc
    q = np.array([p["positions"] for p in doc["points"]])
    qd = np.array([p["velocities"] for p in doc["points"]])
    p, rpy, v, rate = q[:, 10:13], q[:, 13:16], qd[:, 10:13], qd[:, 13:16]
    r_, pch, y = rpy.T
    w = np.column_stack([np.cos(y) * np.cos(pch) * rate[:, 0] - np.sin(y) * rate[:, 1],
                         np.sin(y) * np.cos(pch) * rate[:, 0] + np.cos(y) * rate[:, 1],
                         -np.sin(pch) * rate[:, 0] + rate[:, 2]])
    R = rpy_to_matrix(rpy)
    st = ROBOT.stewart
    Rb = np.einsum("kij,lj->kli", R, st.b)
    leg = p[:, None] + Rb - st.a[None]
    s = leg / np.linalg.norm(leg, axis=2, keepdims=True)
    ldot = np.einsum("kli,kli->kl", s, v[:, None] + np.cross(w[:, None], Rb))
    planned = qd[:, 4:10]
    assert np.abs(planned).max() > 1e-3  # the legs move
    assert np.abs(ldot - planned).max() < 1e-6  # 0.1 % of the largest leg speed, < 1 um/s


def test_yaml_floats_keep_a_decimal_point():
    from planner.ros2 import JointTrajectory, joint_trajectory_yaml
    jt = JointTrajectory("world", ("a", "b: c"), np.array([0.0, 1.5]), np.array([[1e-5, 2.0], [1e20, -0.0]]),
                         np.zeros((2, 2)), np.zeros((2, 2)), 1)
    doc = yaml.safe_load(joint_trajectory_yaml(jt))
    assert doc["joint_names"] == ["a", "b: c"]  # a name YAML would misread is quoted
    assert doc["points"][0]["positions"] == [1e-5, 2.0] and doc["points"][1]["positions"] == [1e20, 0.0]
    assert doc["points"][1]["time_from_start"] == {"sec": 1, "nanosec": 500000000}
    with pytest.raises(ValueError, match="non-finite"):
        joint_trajectory_yaml(JointTrajectory("world", ("a",), np.zeros(1), np.array([[np.nan]]),
                                              np.zeros((1, 1)), np.zeros((1, 1)), 1))


def test_urdf_text_is_deterministic_and_names_the_tool():
    a, b = urdf_text(ROBOT), urdf_text(load_robot("iwr"))
    assert a == b and '<link name="tool">' in a and a.count("<joint ") == 4 + 1 + 6 + 1


def test_export_mistakes_exit_2_naming_the_flag(tmp_path):
    r = run("export", "urdf", "--robot", "nosuch", "--out", tmp_path / "x.urdf")
    assert r.exit_code == 2 and "nosuch" in r.output and not (tmp_path / "x.urdf").exists(), r.output
    (tmp_path / "dir").mkdir()
    r = run("export", "urdf", "--out", tmp_path / "dir")
    assert r.exit_code == 2 and "--out" in r.output, r.output
    r = run("export", "urdf", "--robot", "davliakos_stewart", "--out", tmp_path / "d.urdf")
    assert r.exit_code == 2 and not (tmp_path / "d.urdf").exists(), r.output
    line = tmp_path / "line.csv"
    line.write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n1495,1000,0,150,0,-150,10\n"
                    "1505,1000,0,150,0,-150,10\n")
    r = run("plan", line, "--out", tmp_path / "t.csv", "--ros2", tmp_path / "t.csv", "--no-approach")
    assert r.exit_code == 2 and "--ros2" in r.output and not (tmp_path / "t.csv").exists(), r.output
    r = run("plan", line, "--ros2", line)
    assert r.exit_code == 2 and "--ros2" in r.output and "input" in r.output, r.output


def test_matrix_to_rpy_round_trip_used_by_the_platform_joints():
    """The platform angles come from matrix_to_rpy; its inverse must be rpy_to_matrix on the
    platform's range (pitch within +-90 deg)."""
    rng = np.random.default_rng(0)
    rpy = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], (200, 3))
    assert np.abs(matrix_to_rpy(rpy_to_matrix(rpy)) - rpy).max() < 1e-12
