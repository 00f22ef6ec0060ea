"""Tests for planner.paths: file forms, units, resampling, arcs, slerp and error messages."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dynamics.spatial import rotation_angle, rpy_to_matrix
from planner.paths import PathError, ToolPath, discretise, load_path, thesis_line

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "paths"
A_POS = np.array([1.5, 1.0, 0.0])
A_RPY = np.radians([150.0, 0.0, -150.0])
HEADER_MM = "x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s"


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def write_json(tmp_path, name, doc):
    return write(tmp_path, name, json.dumps(doc))


def line_rows(n=21, x0=1400.0, dx=10.0):
    return [f"{x0 + dx * k:g},1000,0,150,0,-150,2" for k in range(n)]


def assert_same_path(a: ToolPath, b: ToolPath):
    assert a.n == b.n
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.rotations, b.rotations, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.s, b.s, rtol=0, atol=1e-12)
    if a.feed is None or b.feed is None:
        assert a.feed is None and b.feed is None
    else:
        np.testing.assert_allclose(a.feed, b.feed, rtol=0, atol=1e-15)


def raises_at(path_or_call, *needles):
    """Call, expect PathError and check each needle (regex) occurs in the message."""
    with pytest.raises(PathError) as info:
        path_or_call()
    msg = str(info.value)
    for needle in needles:
        assert re.search(needle, msg), f"{needle!r} not in {msg!r}"
    return msg


# ----------------------------------------------------------------------------- thesis line forms

def test_thesis_line_reference_values():
    p = thesis_line()
    assert p.n == 21 and p.source == "thesis_line"
    x = 1.4 + 0.01 * np.arange(21)
    np.testing.assert_allclose(p.positions[:, 0], x, atol=1e-12)
    np.testing.assert_allclose(p.positions[:, 1:], np.tile([1.0, 0.0], (21, 1)), atol=0)
    np.testing.assert_allclose(p.positions[10], A_POS, atol=1e-15)  # A is the middle
    np.testing.assert_allclose(p.feed, 0.002)
    np.testing.assert_allclose(p.s, x - 1.4, atol=1e-12)
    # roll 150, yaw -150, pitch 0: R = Rz(-150) Rx(150) written out independently
    c, s = math.cos(math.radians(150)), math.sin(math.radians(150))
    Rz = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])  # Rz(-150 deg)
    Rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    np.testing.assert_allclose(p.rotations, np.broadcast_to(Rz @ Rx, (21, 3, 3)), atol=1e-15)


@pytest.mark.parametrize("name", ["thesis_line.csv", "thesis_line.json"])
def test_waypoint_files_match_thesis_line(name):
    p = load_path(EXAMPLES / name)
    assert p.source == name
    assert_same_path(p, thesis_line())


def test_all_forms_give_same_discretised_path():
    ref = discretise(thesis_line())
    assert ref.n == 201
    np.testing.assert_allclose(ref.positions[:, 0], 1.4 + 1e-3 * np.arange(201), atol=1e-12)
    assert_same_path(discretise(load_path(EXAMPLES / "thesis_line.csv")), ref)
    assert_same_path(discretise(load_path(EXAMPLES / "thesis_line.json")), ref)
    seg = load_path(EXAMPLES / "thesis_line_segments.json")
    assert_same_path(seg, ref)
    assert_same_path(discretise(seg), ref)  # already fine enough: resampling is a no-op


# ----------------------------------------------------------------------------- units

def test_mm_deg_and_m_rad_files_identical(tmp_path):
    a_mm = write(tmp_path, "a.csv", "\n".join([HEADER_MM] + line_rows()) + "\n")
    rad = [math.radians(150.0), math.radians(-150.0)]
    rows_m = [f"{(1400 + 10 * k) / 1000!r},1.0,0.0,{rad[0]!r},0.0,{rad[1]!r},0.002" for k in range(21)]
    b_m = write(tmp_path, "b.csv", "\n".join(["x[m],y[m],z[m],roll[rad],pitch[rad],yaw[rad],feed[m/s]"]
                                           + rows_m) + "\n")
    c_arg = write(tmp_path, "c.csv", "\n".join(["x,y,z,roll,pitch,yaw,feed"] + line_rows()) + "\n")
    d_slash = write(tmp_path, "d.csv", "\n".join(["x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed[mm/s]"]
                                               + line_rows()) + "\n")
    ref = load_path(a_mm)
    assert_same_path(load_path(b_m), ref)
    assert_same_path(load_path(c_arg, length_unit="mm", angle_unit="deg"), ref)  # feed in mm/s
    assert_same_path(load_path(d_slash), ref)
    assert_same_path(load_path(a_mm, length_unit="mm", angle_unit="deg"), ref)  # agreeing is fine
    doc_m = {"units": {"length": "m", "angle": "rad", "feed": "m_s"},
             "waypoints": [dict(x=(1400 + 10 * k) / 1000, y=1.0, z=0.0, roll=rad[0], pitch=0.0,
                                yaw=rad[1], feed=0.002) for k in range(21)]}
    assert_same_path(load_path(write_json(tmp_path, "e.json", doc_m)), ref)
    assert_same_path(ref, thesis_line())


def test_unit_disagreement_and_unknown_unit(tmp_path):
    f = write(tmp_path, "u.csv", "\n".join([HEADER_MM] + line_rows()) + "\n")
    raises_at(lambda: load_path(f, length_unit="m"), r"u\.csv line 1, field 'x'", "'mm'", "'m'")
    g = write(tmp_path, "cm.csv", "\n".join(["x_cm,y_cm,z_cm,roll,pitch,yaw"] + ["1,2,3,0,0,0", "2,2,3,0,0,0"]))
    raises_at(lambda: load_path(g, angle_unit="rad"), r"line 1, field 'x'", "'cm'", "m\\|mm")


def test_missing_units(tmp_path):
    f = write(tmp_path, "nounits.csv", "\n".join(["x,y,z,roll,pitch,yaw", "0,0,0,0,0,0", "1,0,0,0,0,0"]))
    raises_at(lambda: load_path(f), r"nounits\.csv line 1, field 'x'", "units are required")
    raises_at(lambda: load_path(f, length_unit="m"), r"line 1, field 'roll'", "angle unit")
    j = write_json(tmp_path, "nounits.json", {"waypoints": [dict(x=0, y=0, z=0, roll=0, pitch=0, yaw=0),
                                                            dict(x=1, y=0, z=0, roll=0, pitch=0, yaw=0)]})
    raises_at(lambda: load_path(j, angle_unit="rad"), "nounits.json units", "units are required")


# ----------------------------------------------------------------------------- resampling

def wiggly_path():
    pos = np.array([[0, 0, 0], [0.0107, 0, 0], [0.0107, 0.0031, 0.002], [0.0107, 0.0031, 0.002],
                    [0.02, -0.01, 0.005]])
    rpy = np.radians([[0, 0, 0], [3, 0, 0], [3, 20, -5], [3, 20, 40], [170, 10, 60]])
    return ToolPath.from_poses(pos, rpy, feed=[1e-3, 2e-3, 2e-3, 3e-3, 1e-3], source="wiggly")


@pytest.mark.parametrize("spacing,angle_spacing", [(1e-3, np.radians(0.5)), (2.5e-4, np.radians(2.0)),
                                                   (0.05, np.radians(0.1))])
def test_steps_bounded_and_waypoints_kept(spacing, angle_spacing):
    wp = wiggly_path()
    d = discretise(wp, spacing, angle_spacing)
    steps = np.linalg.norm(np.diff(d.positions, axis=0), axis=1)
    angles = rotation_angle(d.rotations[:-1], d.rotations[1:])
    assert steps.max() <= spacing * (1 + 1e-9)
    assert angles.max() <= angle_spacing * (1 + 1e-6)  # arccos in rotation_angle is noisy near 0
    # each original waypoint appears exactly, in order
    idx = [int(np.flatnonzero(np.all(d.positions == p, axis=1) & np.all(d.rpy == a, axis=1))[0])
           for p, a in zip(wp.positions, wp.rpy)]
    assert idx == sorted(idx) and idx[0] == 0 and idx[-1] == d.n - 1
    for i, k in enumerate(idx):
        np.testing.assert_array_equal(d.rotations[k], wp.rotations[i])
        assert d.feed[k] == wp.feed[i]
    # interior samples of each interval lie on the chord and rpy matches the rotation
    np.testing.assert_allclose(rpy_to_matrix(d.rpy), d.rotations, atol=1e-12)
    np.testing.assert_allclose(d.s[-1], steps.sum())
    assert np.all(np.diff(d.s) >= 0)


def test_step_count_per_interval():
    # 10.7 mm at 1 mm -> 11 steps; 20 deg at 0.5 deg -> 40 steps (angle dominates)
    wp = ToolPath.from_poses([[0, 0, 0], [0.0107, 0, 0], [0.0107, 0, 0.001]],
                             np.radians([[0, 0, 0], [0, 0, 0], [0, 20, 0]]))
    d = discretise(wp, 1e-3, np.radians(0.5))
    assert d.n == 1 + 11 + 40
    np.testing.assert_allclose(np.diff(d.positions[:12, 0]), 0.0107 / 11, atol=1e-15)
    assert d.feed is None


def test_slerp_midpoint_is_half_angle():
    rpy0, rpy1 = np.radians([10.0, -20.0, 30.0]), np.radians([-40.0, 15.0, 100.0])
    wp = ToolPath.from_poses([[0, 0, 0], [1e-3, 0, 0]], [rpy0, rpy1])
    d = discretise(wp, spacing=1.0, angle_spacing=1.0)  # position never binds
    total = (Rotation.from_euler("xyz", rpy0).inv() * Rotation.from_euler("xyz", rpy1)).magnitude()
    k = math.ceil(total / 1.0)
    assert d.n == k + 1
    # ask for an even count so a sample sits at the exact middle
    d = discretise(wp, spacing=1.0, angle_spacing=total / 4 * 1.0000001)
    assert d.n == 5
    R0, Rm, R1 = rpy_to_matrix(rpy0), d.rotations[2], rpy_to_matrix(rpy1)
    np.testing.assert_allclose(rotation_angle(R0, Rm), total / 2, atol=1e-9)
    np.testing.assert_allclose(rotation_angle(Rm, R1), total / 2, atol=1e-9)
    # same axis: the middle is R0 exp(axis * total/2)
    half = Rotation.from_rotvec((Rotation.from_matrix(R0).inv() * Rotation.from_matrix(R1)).as_rotvec() / 2)
    np.testing.assert_allclose(Rm, R0 @ half.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(d.positions[2], [5e-4, 0, 0], atol=1e-15)


# ----------------------------------------------------------------------------- arcs

def test_arc_example_geometry():
    p = load_path(EXAMPLES / "arc_example.json", spacing=1e-3)
    c, r, theta = np.array([1.5, 1.03, 0.0]), 0.03, math.pi / 2
    i0 = int(np.flatnonzero(np.all(np.isclose(p.positions, A_POS, atol=1e-15), axis=1))[0])
    assert i0 == 50  # 50 mm line at 1 mm
    np.testing.assert_allclose(p.s[i0], 0.05, atol=1e-12)
    arc = p.positions[i0:]
    k = math.ceil(r * theta / 1e-3)
    assert len(arc) == k + 1
    np.testing.assert_allclose(np.linalg.norm(arc - c, axis=1), r, atol=1e-12)
    np.testing.assert_allclose(arc[:, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(arc[-1], [1.53, 1.03, 0.0], atol=0)
    # closed form: angle of each sample about c, counter-clockwise from -y
    phi = np.arctan2(arc[:, 1] - c[1], arc[:, 0] - c[0])
    np.testing.assert_allclose(phi, -np.pi / 2 + theta * np.arange(k + 1) / k, atol=1e-12)
    chord_sum = k * 2 * r * math.sin(theta / (2 * k))
    np.testing.assert_allclose(p.s[-1] - p.s[i0], chord_sum, rtol=1e-12)
    np.testing.assert_allclose(p.s[-1] - p.s[i0], r * theta, rtol=1e-4)
    np.testing.assert_allclose(p.rotations, np.broadcast_to(rpy_to_matrix(A_RPY), p.rotations.shape), atol=1e-12)
    np.testing.assert_allclose(p.feed, 0.002)


def arc_doc(direction="ccw", to=(1530, 1030), normal=None, rpy_to=(150, 0, -150)):
    pose = lambda x, y, rpy=(150, 0, -150): dict(x=x, y=y, z=0, roll=rpy[0], pitch=rpy[1], yaw=rpy[2])
    seg = {"type": "arc", "center": [1500, 1030, 0], "to": pose(*to, rpy_to), "direction": direction}
    if normal is not None:
        seg["normal"] = normal
    return {"units": {"length": "mm", "angle": "deg"}, "start": pose(1500, 1000),
            "segments": [seg]}


def test_arc_cw_and_flipped_normal_and_slerp(tmp_path):
    c, r = np.array([1.5, 1.03, 0.0]), 0.03
    cw = load_path(write_json(tmp_path, "cw.json", arc_doc("cw")))
    np.testing.assert_allclose(np.linalg.norm(cw.positions - c, axis=1), r, atol=1e-12)
    assert cw.positions[1:-1, 0].min() < 1.5 - 0.02  # goes round the far (-x) side: 270 deg
    np.testing.assert_allclose(cw.s[-1], r * 1.5 * math.pi, rtol=1e-4)
    flipped = load_path(write_json(tmp_path, "flip.json", arc_doc("ccw", normal=[0, 0, -1])))
    assert_same_path(flipped, cw)  # ccw about -z is cw about +z
    turn = load_path(write_json(tmp_path, "turn.json", arc_doc(rpy_to=(150, 0, -60))), angle_spacing=np.radians(0.5))
    assert turn.n == 1 + 180  # 90 deg of yaw at 0.5 deg binds over 47 mm at 1 mm
    yaw = np.degrees(turn.rpy[:, 2])
    np.testing.assert_allclose(yaw, np.linspace(-150, -60, 181), atol=1e-9)


# ----------------------------------------------------------------------------- errors

def csv_with(tmp_path, rows, name="bad.csv", header=HEADER_MM):
    """Write header (line 3) after a comment and a blank line; row k lands on line 4 + k."""
    return write(tmp_path, name, "\n".join(["# comment", "", header] + rows) + "\n")


def test_error_non_number(tmp_path):
    rows = line_rows(6)
    rows[3] = rows[3].replace(",1000,", ",abc,", 1)
    f = csv_with(tmp_path, rows, "thesis_line.csv")
    msg = raises_at(lambda: load_path(f), r"thesis_line\.csv line 7, field 'y'", "'abc'", "not a number",
                    "in mm")
    assert msg.startswith("thesis_line.csv line 7, field 'y': 'abc' is not a number")


def test_error_blank_lines_keep_line_numbers(tmp_path):
    rows = line_rows(5)
    rows[2] = "# interior comment\n\n" + rows[2]
    rows[4] = rows[4].replace(",150,", ",1e999,", 1)  # inf
    f = csv_with(tmp_path, rows)
    raises_at(lambda: load_path(f), r"line 10, field 'roll'", "not finite")


def test_error_nan(tmp_path):
    rows = line_rows(6)
    rows[1] = rows[1].replace(",0,150", ",nan,150", 1)
    raises_at(lambda: load_path(csv_with(tmp_path, rows)), r"bad\.csv line 5, field 'z'", "'nan'", "not finite")
    doc = json.loads((EXAMPLES / "thesis_line.json").read_text())
    doc["waypoints"][3]["pitch"] = float("nan")
    raises_at(lambda: load_path(write_json(tmp_path, "n.json", doc)), r"waypoints\[3\], field 'pitch'", "not finite")
    doc["waypoints"][3]["pitch"] = "0"
    raises_at(lambda: load_path(write_json(tmp_path, "n.json", doc)), r"waypoints\[3\], field 'pitch'", "not a number")


def test_error_too_few_points(tmp_path):
    raises_at(lambda: load_path(csv_with(tmp_path, line_rows(1))), r"bad\.csv", "line 4", "at least 2")
    doc = {"units": {"length": "m", "angle": "rad"}, "waypoints": [dict(x=0, y=0, z=0, roll=0, pitch=0, yaw=0)]}
    raises_at(lambda: load_path(write_json(tmp_path, "one.json", doc)), r"waypoints\[0\]", "at least 2")


def test_error_repeated_point(tmp_path):
    rows = line_rows(6)
    rows.insert(3, rows[2])  # row 3 lands on line 7 and repeats line 6
    raises_at(lambda: load_path(csv_with(tmp_path, rows)), r"bad\.csv line 7, fields .*'x'", "repeats line 6")
    rows = line_rows(3)
    rows.insert(1, rows[0].replace(",-150,", ",-149,"))  # same position, new orientation: allowed
    assert load_path(csv_with(tmp_path, rows, "ok.csv")).n == 4


def test_error_jump(tmp_path):
    xs = [1400, 1410, 1420, 1430, 1630, 1640, 1650]  # 200 mm jump; median spacing 10 -> limit 100
    rows = [f"{x},1000,0,150,0,-150,2" for x in xs]
    f = csv_with(tmp_path, rows)
    raises_at(lambda: load_path(f), r"bad\.csv line 8, fields .*'x'", "line 7 to line 8", "200 mm",
              "maximum 100 mm")
    assert load_path(f, max_jump=0.25).n == 7
    raises_at(lambda: load_path(f, max_jump=0.005), "line 5, fields", "line 4 to line 5", "10 mm", "maximum 5 mm")


def test_error_columns(tmp_path):
    raises_at(lambda: load_path(csv_with(tmp_path, line_rows(3), header="x_mm,y_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s,w")),
              r"line 3, field 'w'", "unknown column")
    raises_at(lambda: load_path(csv_with(tmp_path, ["1,2,0,0,0"] * 3, header="x_mm,y_mm,roll_deg,pitch_deg,yaw_deg")),
              r"line 3, field 'z'", "missing column")
    raises_at(lambda: load_path(csv_with(tmp_path, ["1400,1000,0,150,0,-150"] * 3)), r"line 4", "6 values", "7 columns")


def test_error_feed_not_positive(tmp_path):
    rows = line_rows(4)
    rows[2] = rows[2][: rows[2].rindex(",")] + ",0"
    raises_at(lambda: load_path(csv_with(tmp_path, rows)), r"line 6, field 'feed'", "not positive", "mm/s")


def test_error_arc_radius_mismatch(tmp_path):
    doc = json.loads((EXAMPLES / "arc_example.json").read_text())
    doc["segments"][1]["to"]["x"] = 1531
    msg = raises_at(lambda: load_path(write_json(tmp_path, "arc.json", doc)), r"arc\.json segments\[1\], field 'to'",
                    "radius mismatch", r"\b30 mm", r"\b31 mm")
    assert "segments[0]" not in msg


def test_error_segment_fields(tmp_path):
    doc = json.loads((EXAMPLES / "arc_example.json").read_text())
    doc["segments"][1]["type"] = "spline"
    raises_at(lambda: load_path(write_json(tmp_path, "s.json", doc)), r"segments\[1\], field 'type'", "'spline'")
    doc = json.loads((EXAMPLES / "arc_example.json").read_text())
    doc["segments"][1]["to"]["z"] = 5
    raises_at(lambda: load_path(write_json(tmp_path, "s.json", doc)), r"segments\[1\], field 'center'", "off the arc plane")
    doc = json.loads((EXAMPLES / "arc_example.json").read_text())
    del doc["segments"][0]["to"]["yaw"]
    raises_at(lambda: load_path(write_json(tmp_path, "s.json", doc)), r"segments\[0\]\.to, field 'yaw'", "missing")


def test_missing_file_is_a_path_error(tmp_path):
    with pytest.raises(PathError, match="no such path file"):
        load_path(tmp_path / "none.csv")
