"""Tests for planner.gcode: G-code programs against JSON segment files, closed-form arcs,
equivalent forms (I/J/K vs R, G91 vs G90, G20 vs G21) and errors that name their line."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from dynamics.spatial import rpy_to_matrix
from planner.gcode import read_gcode
from planner.paths import PathError, ToolPath, load_path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "paths"
RPY_A = "A150 B0 C-150"


def same(a: ToolPath, b: ToolPath, atol=1e-12):
    assert a.n == b.n
    np.testing.assert_allclose(a.positions, b.positions, rtol=0, atol=atol)
    np.testing.assert_allclose(a.rotations, b.rotations, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.s, b.s, rtol=0, atol=atol)
    np.testing.assert_allclose(a.feed, b.feed, rtol=1e-12, atol=0)


def prog(*lines) -> str:
    return "\n".join(lines) + "\n"


def test_thesis_line_example_equals_segments_file():
    nc = load_path(EXAMPLES / "thesis_line.nc")
    js = load_path(EXAMPLES / "thesis_line_segments.json")
    assert nc.source == "thesis_line.nc"
    same(nc, js)
    # closed form: 200 mm along x through A at 1 mm spacing, F120 mm/min = 2 mm/s
    np.testing.assert_allclose(nc.positions[:, 0], 1.4 + 1e-3 * np.arange(201), atol=1e-12)
    assert nc.positions[100] == pytest.approx([1.5, 1.0, 0.0], abs=1e-12)
    np.testing.assert_allclose(nc.feed, 0.002, rtol=1e-15)


def test_line_and_arc_program_equals_arc_example(tmp_path):
    text = prog("G21 G90 G17", f"G0 X1450 Y1000 Z0 {RPY_A}", "G1 X1500 F120", "G3 X1530 Y1030 I0 J30")
    f = tmp_path / "arc.ngc"
    f.write_text(text)
    nc = load_path(f)
    same(nc, load_path(EXAMPLES / "arc_example.json"))
    # closed form of the arc part: radius 30 mm about [1500, 1030, 0], quarter turn ccw
    arc = nc.positions[nc.positions[:, 0] >= 1.5 - 1e-12][1:]
    r = np.linalg.norm(arc - [1.5, 1.03, 0.0], axis=1)
    np.testing.assert_allclose(r, 0.03, atol=1e-12)
    assert nc.s[-1] == pytest.approx(0.05 + 0.03 * math.pi / 2, rel=1e-4)  # polyline ~ arc length
    # ccw about +z: the angle about the centre increases monotonically from -90 to 0 deg
    phi = np.arctan2(arc[:, 1] - 1.03, arc[:, 0] - 1.5)
    assert np.all(np.diff(phi) > 0) and phi[-1] == pytest.approx(0.0, abs=1e-12)


def arc_program(move: str, plane="G17") -> str:
    return prog(f"G21 G90 {plane}", f"G0 X10 Y20 Z5 {RPY_A}", f"F60 {move}")


@pytest.mark.parametrize("ijk, r", [
    ("G3 X40 Y50 I0 J30", "G3 X40 Y50 R30"),        # quarter, ccw about (10, 50)
    ("G2 X40 Y50 I30 J0", "G2 X40 Y50 R30"),        # quarter, cw about (40, 20)
    ("G3 X40 Y50 I30 J0", "G3 X40 Y50 R-30"),       # three quarters ccw about (40, 20)
    ("G2 X40 Y50 I0 J30", "G2 X40 Y50 R-30"),       # three quarters cw about (10, 50)
])
def test_ijk_and_r_forms_agree(ijk, r):
    a, b = read_gcode(arc_program(ijk)), read_gcode(arc_program(r))
    same(a, b, atol=1e-12)
    quarter = "R30" in r
    assert a.s[-1] == pytest.approx(0.03 * math.pi / 2 * (1 if quarter else 3), rel=1e-4)


def test_full_circle_and_planes():
    # full circle in G17 (end == start with I J)
    c = read_gcode(arc_program("G2 X10 Y20 I5 J0"))
    np.testing.assert_allclose(np.linalg.norm(c.positions - [0.015, 0.02, 0.005], axis=1), 0.005, atol=1e-12)
    n = c.n - 1  # equal chords of a regular polygon inscribed in the circle
    assert c.s[-1] == pytest.approx(2 * n * 0.005 * math.sin(math.pi / n), rel=1e-12)
    assert n == math.ceil(2 * math.pi * 5)  # steps <= 1 mm
    # G18 (ZX plane, normal +Y): G3 turns right-handed about +Y, so +X goes to -Z
    g18 = read_gcode(arc_program("G3 X0 Z-5 I-10 K0", "G18"))  # centre (0, 20, 5), r = 10 mm
    assert g18.n == 17
    mid = g18.positions[g18.n // 2]
    np.testing.assert_allclose(mid, [0.01 * math.cos(math.pi / 4), 0.02, 0.005 - 0.01 * math.sin(math.pi / 4)],
                               atol=1e-12)  # 16 equal steps: sample 8 is the arc's midpoint
    assert np.ptp(g18.positions[:, 1]) == 0.0
    # G19 (YZ plane, normal +X): G3 turns +Y to +Z
    g19 = read_gcode(arc_program("G3 Y10 Z15 J-10 K0", "G19"))  # centre (10, 10, 5)
    mid = g19.positions[g19.n // 2]
    np.testing.assert_allclose(mid, [0.01, 0.01 + 0.01 * math.cos(math.pi / 4), 0.005 + 0.01 * math.sin(math.pi / 4)],
                               atol=1e-12)


def test_incremental_equals_absolute():
    absolute = prog("G21 G90", f"G0 X100 Y200 Z0 {RPY_A}", "G1 X150 F120", "G3 X180 Y230 I0 J30",
                    "G1 Z20 A160", "G2 X150 Y260 R30")
    incremental = prog("G21 G90", f"G0 X100 Y200 Z0 {RPY_A}", "G91", "G1 X50 F120", "G3 X30 Y30 I0 J30",
                       "G1 Z20 A10", "G2 X-30 Y30 R30")
    same(read_gcode(absolute), read_gcode(incremental), atol=1e-12)


def test_inch_equals_mm_scaled():
    mm = prog("G21 G90", f"G0 X25.4 Y50.8 Z0 {RPY_A}", "G1 X76.2 F254", "G3 X101.6 Y76.2 I0 J25.4")
    inch = prog("G20 G90", f"G0 X1 Y2 Z0 {RPY_A}", "G1 X3 F10", "G3 X4 Y3 I0 J1")
    a, b = read_gcode(mm), read_gcode(inch)
    same(a, b, atol=1e-12)
    np.testing.assert_allclose(b.feed, 10 * 0.0254 / 60, rtol=1e-12)
    # no unit in the program: taken from the argument, or an error naming the line
    bare = prog(f"G0 X1 Y2 Z0 {RPY_A}", "G1 X3 F10", "G3 X4 Y3 I0 J1")
    same(read_gcode(bare, length_unit="in"), b)
    with pytest.raises(PathError, match=r"line 1, word 'X1': no length unit"):
        read_gcode(bare)
    with pytest.raises(PathError, match=r"disagrees with argument length_unit='in'"):
        read_gcode(mm, length_unit="in")


def test_orientation_words_and_fixed_orientation(tmp_path):
    # A B C change along a line: same as the JSON line segment with the same end orientation
    nc = read_gcode(prog("G21", "G0 X1400 Y1000 Z0 A150 B0 C-150", "G1 X1420 A160 B10 C-140 F120"))
    doc = {"units": {"length": "mm", "angle": "deg", "feed": "mm/s"}, "feed": 2.0,
           "start": {"x": 1400, "y": 1000, "z": 0, "roll": 150, "pitch": 0, "yaw": -150},
           "segments": [{"type": "line", "to": {"x": 1420, "y": 1000, "z": 0, "roll": 160, "pitch": 10, "yaw": -140}}]}
    f = tmp_path / "turn.json"
    f.write_text(json.dumps(doc))
    same(nc, load_path(f))
    np.testing.assert_allclose(nc.rotations[-1], rpy_to_matrix(np.radians([160, 10, -140])), atol=1e-12)
    # a fixed orientation from the caller equals the same A B C words
    fixed = read_gcode(prog("G21", "G0 X1400 Y1000 Z0", "G1 X1600 F120"),
                       orientation_rpy=np.radians([150, 0, -150]))
    same(fixed, load_path(EXAMPLES / "thesis_line_segments.json"))


def test_comments_modal_motion_and_ignored_words():
    a = read_gcode(prog("%", "(header comment)", "N10 G21 G90 G94 G40 G49 G80 ; preamble",
                        f"N20 G0 X0 Y0 Z0 {RPY_A}", "M3 S1000 T1", "N30 G1 X10 F60 (cut)", "Y10",
                        "G1 Y10", "X0", "M30", "G0 X99 (after the end: not read)"))
    corners = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]]) * 1e-3
    for c in corners:
        assert np.min(np.linalg.norm(a.positions - c, axis=1)) < 1e-15
    assert a.n == 31 and a.s[-1] == pytest.approx(0.03, abs=1e-12)  # the repeated Y10 is skipped


@pytest.mark.parametrize("lines, line, needle", [
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "G1 X10 F60", "G0 X20"], 4, r"word 'G0': rapid move after the cut"),
    (["G21", f"G0 X0 Y0 {RPY_A}", "G1 X10 F60"], 3, r"unknown start \(Z not set"),
    (["G21", "G0 X0 Y0 Z0", "G1 X10 F60"], 3, r"A, B, C not set"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "G1 X10"], 3, r"without a feed"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "G1 X10 F0"], 3, r"word 'F0': feed must be > 0"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "F60", "G2 X10 Y0 R4"], 4, r"word 'R': radius 4 mm is smaller"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "F60", "G2 X10 Y0 I4 J0"], 4, r"radius mismatch: start radius 4 mm vs end radius 6 mm"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "F60", "G2 X10 Y0 I5 K1"], 4, r"word 'K': not an offset of the G17"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "F60", "G2 X10 Y0 Z1 I5"], 4, r"helical arcs are not supported"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "F60", "G3 X10 Y0"], 4, r"arc without centre"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "F60", "G2 X0 Y0 R5"], 4, r"needs an end point different"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "G1 X10 X20 F60"], 3, r"word 'X20': 'X' appears twice"),
    (["G21", "G54", f"G0 X0 Y0 Z0 {RPY_A}"], 2, r"word 'G54': not supported"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "G1 X#1 F60"], 3, r"cannot read 'X#1' at column 4"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "G1 X10 F60 (open"], 3, r"not closed"),
    (["G21", "G91", "G0 X0 Y0 Z0"], 3, r"incremental \(G91\) move from an unknown X"),
    (["G21", "X0 Y0 Z0"], 2, r"axis word without a motion mode"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "M0", "G1 X1 F60"], 3, r"word 'M0': not supported"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "G1 X1 Q2 F60"], 3, r"letter 'Q' is not supported"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "G1 G2 X1 F60"], 3, r"two motion codes"),
    (["G21", f"G0 X0 Y0 Z0 {RPY_A}", "G1 X1 I2 F60"], 3, r"arc word in a G1 move"),
])
def test_errors_name_their_line(lines, line, needle):
    with pytest.raises(PathError) as info:
        read_gcode(prog(*lines), "cut.nc")
    msg = str(info.value)
    assert f"cut.nc line {line}" in msg, msg
    assert (info.value.source, info.value.line) == ("cut.nc", line)
    assert re.search(needle, msg), msg


def test_error_fixed_orientation_with_abc_words_and_no_cut():
    with pytest.raises(PathError, match=r"line 2, word 'A1'.*orientation is fixed"):
        read_gcode(prog("G21", "G0 X0 Y0 Z0 A1", "G1 X1 F60"), "p.nc", orientation_rpy=[0, 0, 0])
    with pytest.raises(PathError, match=r"p.nc: no cutting move"):
        read_gcode(prog("G21", "G0 X0 Y0 Z0"), "p.nc")


@pytest.mark.parametrize("ext", [".nc", ".gcode", ".ngc", ".tap", ".NC"])
def test_load_path_dispatches_gcode_extensions(tmp_path, ext):
    f = tmp_path / f"line{ext}"
    f.write_text((EXAMPLES / "thesis_line.nc").read_text())
    same(load_path(f), load_path(EXAMPLES / "thesis_line_segments.json"))


def test_load_path_gcode_arguments(tmp_path):
    with pytest.raises(PathError, match=r"angle unit 'rad' is not allowed for G-code"):
        load_path(EXAMPLES / "thesis_line.nc", angle_unit="rad")
    with pytest.raises(PathError, match=r"fixed tool orientation applies to G-code files only"):
        load_path(EXAMPLES / "thesis_line.csv", orientation_rpy=[0, 0, 0])
    f = tmp_path / "p.txt"
    f.write_text("G1 X1")
    with pytest.raises(PathError, match=r"unknown extension '.txt' \(allowed: .csv, .json, .nc"):
        load_path(f)
