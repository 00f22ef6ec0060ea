"""Path fidelity between waypoints (issue 15 item 4): corner stops, the deviation of the sampled
tool from the path, its report in the JSON and the failure beyond --path-tolerance.

The deviation of the written trajectory is computed here independently of planner.fidelity: the
distance of every CSV tool point (x_m, y_m, z_m: forward kinematics of the sampled joints) to
every segment of the input polyline, the smallest."""
from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

from planner.fidelity import arc_distances, corner_waypoints, path_deviation, spline_pieces, turning_angles
from planner.paths import ToolPath, discretise, load_path, refine
from planner.warm import PlannerCache
from service.usecases import PathInput, PlanRequest, parse_plan_options, plan_job

CACHE = PlannerCache()
RPY = "150,0,-150"
# three segments of 30 mm with two 90 deg corners about point A = [1500, 1000, 0] mm
ZIGZAG_MM = [(1470, 985, 0), (1500, 985, 0), (1500, 1015, 0), (1530, 1015, 0)]


def zigzag_csv(tmp_path, points=ZIGZAG_MM):
    p = tmp_path / "zigzag.csv"
    p.write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n"
                 + "".join(f"{x},{y},{z},{RPY},2\n" for x, y, z in points))
    return p


def polyline_distance(P: np.ndarray, W: np.ndarray) -> np.ndarray:
    """(K,) smallest distance of points P (K, 3) to the segments W[i] -> W[i+1] (brute force)."""
    best = np.full(len(P), np.inf)
    for a, b in zip(W[:-1], W[1:]):
        d = b - a
        t = np.clip((P - a) @ d / (d @ d), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(P - (a + t[:, None] * d), axis=1))
    return best


def csv_columns(data: bytes, names) -> np.ndarray:
    rows = list(csv.reader(io.StringIO(data.decode())))
    head = rows[0]
    idx = [head.index(n) for n in names]
    return np.array([[float(r[i]) for i in idx] for r in rows[1:]])


@pytest.fixture(scope="module")
def zigzag_plan(tmp_path_factory):
    path = zigzag_csv(tmp_path_factory.mktemp("zz"))
    req = PlanRequest(robot="iwr", path=PathInput.from_file(path), options=parse_plan_options({"approach": False}))
    return plan_job(req, cache=CACHE)


def test_zigzag_with_sharp_corners_keeps_within_10_um_of_the_polyline(zigzag_plan):
    art = zigzag_plan
    assert art.result.success, art.result.message
    P = csv_columns(art.trajectory_csv, ["x_m", "y_m", "z_m"])  # every sample is on the path (no approach)
    W = np.array(ZIGZAG_MM, float) * 1e-3
    d = polyline_distance(P, W)
    assert d.max() <= 1e-5, d.max()
    # the tool passes through both corners (stops there: rest-to-rest stretches between them)
    for corner in W[1:3]:
        assert np.min(np.linalg.norm(P - corner, axis=1)) < 1e-8
    kinds = json.loads(art.metadata_json)["segment_kinds"]
    assert kinds == ["path", "path", "path"]


def test_the_json_and_the_summary_report_the_deviation(zigzag_plan):
    art = zigzag_plan
    meta = json.loads(art.metadata_json)
    fid = meta["path_fidelity"]
    P = csv_columns(art.trajectory_csv, ["x_m", "y_m", "z_m"])
    d = polyline_distance(P, np.array(ZIGZAG_MM, float) * 1e-3)
    # the CSV rounds positions to 1e-10 m
    assert abs(fid["max_deviation_m"] - d.max()) < 2e-10, (fid, d.max())
    assert fid["success"] and fid["tolerance_m"] == pytest.approx(1e-5) and len(fid["corner_stops"]) == 2
    assert art.summary.path_deviation_m == pytest.approx(fid["max_deviation_m"])
    assert art.summary.path_tolerance_m == pytest.approx(1e-5)


def test_a_blended_corner_leaves_the_polyline():
    """Why the stops: the time law's not-a-knot spline through the joints of a 90 deg corner at 1 mm
    spacing rings by about RING x sqrt(2) x 1 mm (~0.1 mm); corner_waypoints finds both corners."""
    from scipy.interpolate import CubicSpline

    from planner.fidelity import RING
    W = np.array(ZIGZAG_MM, float) * 1e-3
    path = discretise(ToolPath.from_poses(W, np.tile(np.radians([150, 0, -150]), (4, 1)), 0.002), 1e-3)
    s = path.s
    spline = CubicSpline(s, path.positions)  # a joint-space spline rings the same way in its coordinates
    ss = np.linspace(0, s[-1], 20001)
    dev = polyline_distance(spline(ss), W).max()
    assert 0.5 * RING * math.sqrt(2) * 1e-3 < dev < 1.5 * RING * math.sqrt(2) * 1e-3
    corners = corner_waypoints(path, 0.1, 1e-5)
    assert corners == (30, 60)
    assert spline_pieces(path.n, corners) == ((0, 31), (30, 61), (60, 91))
    pieces = [CubicSpline(s[a:b], path.positions[a:b])(np.linspace(s[a], s[b - 1], 5001))
              for a, b in spline_pieces(path.n, corners)]
    assert polyline_distance(np.vstack(pieces), W).max() < 1e-12  # straight stretches: exact


def test_an_arc_and_its_tangent_line_have_no_corner_and_a_kink_in_orientation_is_one():
    arc = load_path("examples/paths/arc_example.json")
    th = turning_angles(arc, 0.1)
    assert th.max() < 0.04  # 1 mm on a 30 mm radius: 1/30 rad per waypoint
    assert corner_waypoints(arc, 0.1, 1e-5) == ()
    # a line whose orientation turns at a constant rate, then stops turning: a corner in SE(3)
    n = 41
    pos = np.column_stack([np.linspace(1.48, 1.52, n), np.full(n, 1.0), np.zeros(n)])
    yaw = np.radians(-150 + np.minimum(np.arange(n), 20) * 1.0)
    rpy = np.column_stack([np.full(n, math.radians(150)), np.zeros(n), yaw])
    assert corner_waypoints(ToolPath.from_poses(pos, rpy, 0.002), 0.1, 1e-5) == (20,)


def test_refine_keeps_the_path_and_its_arcs():
    arc = load_path("examples/paths/arc_example.json", spacing=5e-3)
    r = refine(arc, range(arc.n - 1))
    assert r.n == 2 * arc.n - 1
    on = np.r_[False, np.isfinite(r.arc_centres[:, 0])]
    np.testing.assert_allclose(np.linalg.norm(r.positions[on] - [1.5, 1.03, 0.0], axis=1), 0.03, atol=1e-14)
    line = ~on
    line[0] = True
    np.testing.assert_allclose(r.positions[line, 1], 1.0, atol=1e-15)  # the line part: on the line
    np.testing.assert_array_equal(r.positions[::2], arc.positions)
    assert r.labels[1].startswith("between") or r.labels[1] == arc.labels[1]


def test_arc_distances_match_dense_sampling_of_the_arc():
    rng = np.random.default_rng(2)
    c, nrm = np.array([1.5, 1.03, 0.0]), np.array([0.0, 0.0, 1.0])
    a = c + 0.03 * np.array([0.0, -1.0, 0.0])
    b = c + 0.03 * np.array([math.sin(0.2), -math.cos(0.2), 0.0])
    P = c + 0.03 * np.column_stack([np.sin(rng.uniform(-0.1, 0.3, 50)), -np.cos(rng.uniform(-0.1, 0.3, 50)),
                                    np.zeros(50)]) + rng.normal(scale=2e-4, size=(50, 3))
    t = np.linspace(0.0, 0.2, 40001)
    dense = c + 0.03 * np.column_stack([np.sin(t), -np.cos(t), np.zeros_like(t)])
    want = np.array([np.min(np.linalg.norm(dense - p, axis=1)) for p in P])
    got = arc_distances(P, np.tile(a, (50, 1)), np.tile(b, (50, 1)), np.tile(c, (50, 1)), np.tile(nrm, (50, 1)))
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_path_deviation_of_known_samples_names_the_interval():
    from dynamics.trajectory import ToolPoseSamples, Trajectory
    W = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]])
    path = ToolPath.from_poses(W, np.zeros((3, 3)), 0.002)
    object.__setattr__(path, "labels", ("line 2", "line 3", "line 4"))
    s = np.linspace(0, 0.02, 21)
    P = np.column_stack([s, np.where(np.abs(s - 0.015) < 1e-9, 2e-5, 0.0), np.zeros(21)])
    K = len(s)
    z = np.zeros((K, 1))
    tr = Trajectory(dt=0.002, duration=0.04, t=np.arange(K) * 0.002, q=z, qd=z, qdd=z, segment=np.zeros(K, int),
                    s=s, sd=s, sdd=s, segment_durations=np.array([0.04]))
    tool = ToolPoseSamples(P, np.tile(np.eye(3), (K, 1, 1)))
    fid = path_deviation(path, s[[0, 10, 20]], tr, tool, 1e-5)
    assert not fid.success and fid.max_position == pytest.approx(2e-5) and fid.worst_interval == 1
    assert list(fid.bad_intervals()) == [1]
    assert "20 um from the path between waypoints 1 and 2 (line 3 .. line 4)" in fid.message, fid.message
    # orientation: a path turning 10 deg about z per interval, one sample turned 0.2 deg more about x
    from scipy.spatial.transform import Rotation
    rpy = np.column_stack([np.zeros(3), np.zeros(3), np.radians([0.0, 10.0, 20.0])])
    turning = ToolPath.from_poses(W, rpy, 0.002)
    Rs = Rotation.from_euler("z", np.radians(np.linspace(0.0, 20.0, K))).as_matrix()
    Rs[7] = Rs[7] @ Rotation.from_euler("x", 0.2, degrees=True).as_matrix()
    fid = path_deviation(turning, s[[0, 10, 20]], tr, ToolPoseSamples(P, Rs), 1e-5)
    assert fid.max_orientation == pytest.approx(math.radians(0.2), rel=1e-6)


def test_a_plan_beyond_the_path_tolerance_fails_naming_where(tmp_path):
    from typer.testing import CliRunner

    from service.cli import app
    out = tmp_path / "t.csv"
    r = CliRunner().invoke(app, ["plan", "examples/paths/arc_example.json", "--out", str(out), "--no-approach",
                                 "--spacing", "10", "--path-tolerance", "0.0001"])
    assert r.exit_code == 2, r.output
    assert "beyond the path tolerance 0.1 um" in r.output and "between waypoints" in r.output
    assert "after 3 halving(s)" in r.output
    assert not out.exists() and not list(tmp_path.iterdir())


def test_the_option_reaches_the_settings_and_is_checked_for_both_front_ends(robot):
    from dynamics.errors import InputError
    from service.usecases import plan_settings
    assert plan_settings(parse_plan_options({}), robot).path_tolerance == pytest.approx(1e-5)
    assert plan_settings(parse_plan_options({"path_tolerance": 0.002}, "http"), robot).path_tolerance == \
        pytest.approx(2e-6)
    with pytest.raises(InputError, match=r"options\.path_tolerance"):
        parse_plan_options({"path_tolerance": 0}, "http")
    with pytest.raises(InputError, match="--path-tolerance"):
        parse_plan_options({"path_tolerance": -1})


def test_gcode_arcs_carry_their_centre_for_the_deviation():
    from planner.gcode import read_gcode
    prog = "G21 G90 G17\nG0 X1500 Y1000 Z0 A150 B0 C-150\nG1 X1510 F120\nG3 X1530 Y1020 I0 J20\nM30\n"
    p = read_gcode(prog, "arc.nc")
    on = np.isfinite(p.arc_centres[:, 0])
    assert on.sum() > 10 and not on[:10].any()  # the line's 10 intervals are straight
    np.testing.assert_allclose(p.arc_centres[on], np.tile([1.51, 1.02, 0.0], (on.sum(), 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(p.positions[1:][on] - [1.51, 1.02, 0.0], axis=1), 0.02, atol=1e-12)
