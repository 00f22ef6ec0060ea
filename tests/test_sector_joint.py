"""The real cut of examples/paths/sector_joint.csv (issue 19 item 2): 3 m along the vessel's wall, the
tool normal to it.

The file is checked against its header's closed form (a circle of radius 6 m about the vertical axis
through C, the tool axis on the wall's normal); a 100 mm slice of it (the arc's end, the largest
turn of the tool about the vertical) is planned and validated by one command, and the timed tool is
checked by an independent forward kinematics (pinocchio's serial chain and the Newton Stewart
FK of the legs) against the wall: on the circle and normal to the wall at sampled path instants.
The whole example's plan and validation is timed by benchmarks/bench_relocation.py --sector-joint
(docs/benchmarks.md).
"""
import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from dynamics.spatial import rpy_to_matrix
from service.cli import app
from tests.test_relocation import tool_pose

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "paths" / "sector_joint.csv"
CENTRE = np.array([2.0, -5.0, 0.0])  # m, the header's C
RADIUS = 6.0  # m
TILT = np.arctan2(2.0, 1.0)  # the wall's normal 63.43 deg below the horizontal (point A's axis without its lead)


def _rows() -> tuple[list[str], np.ndarray]:
    lines = EXAMPLE.read_text().splitlines()
    data = [ln for ln in lines if ln and not ln.startswith("#")][1:]
    return lines, np.array([[float(v) for v in ln.split(",")] for ln in data])


def _tool_axis_on_wall(p: np.ndarray) -> np.ndarray:
    """The tool axis normal to the wall at p (m): the horizontal radial direction from the vertical
    axis through C, turned down by the wall's tilt (pointing into the wall)."""
    u = p - CENTRE
    u[..., 2] = 0.0
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return np.cos(TILT) * u - np.sin(TILT) * np.array([0.0, 0.0, 1.0])


def test_the_file_is_the_headers_arc_with_the_tool_normal_to_the_wall():
    lines, t = _rows()
    assert lines[0].startswith("#") and "ASSUMPTION" in "\n".join(lines[:4])
    p = t[:, :3] * 1e-3
    assert len(t) == 301 and np.all(t[:, 6] == 2.0)
    r = np.linalg.norm((p - CENTRE)[:, :2], axis=1)
    np.testing.assert_allclose(r, RADIUS, atol=2e-6)  # the file's 1 um rounding
    np.testing.assert_allclose(p[:, 2], 0.0, atol=1e-12)
    arc = RADIUS * np.abs(np.diff(np.arctan2(p[:, 0] - CENTRE[0], p[:, 1] - CENTRE[1])))
    np.testing.assert_allclose(arc, 0.01, atol=1e-6)
    assert abs(arc.sum() - 3.0) < 1e-5
    axis = rpy_to_matrix(np.radians(t[:, 3:6]))[:, :, 2]
    np.testing.assert_allclose(axis, _tool_axis_on_wall(p), atol=3e-6)  # the file's 1e-4 deg rounding


def test_a_slice_plans_and_validates_with_the_tool_on_the_wall(robot, kin, tmp_path):
    """The arc's first 100 mm (yaw -141.6 to -142.5 deg) at 5 mm spacing and 10 mm/s, planned and
    validated by one command; the tool at every 50th path sample, by an independent FK, lies on the
    6 m circle within the path tolerance and the file's chord error, with its axis on the wall's
    normal."""
    lines, _ = _rows()
    header = [ln for ln in lines if ln.startswith("#")]
    data = [ln for ln in lines if ln and not ln.startswith("#")]
    (tmp_path / "slice.csv").write_text("\n".join(header[:1] + data[:12]) + "\n")
    out = tmp_path / "slice_out.csv"
    r = CliRunner().invoke(app, ["plan", str(tmp_path / "slice.csv"), "--out", str(out), "--spacing", "5",
                                 "--feed", "10", "--no-approach", "--validate", "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["validation"]["passed"], summary["validation"]
    table = np.genfromtxt(out, delimiter=",", names=True)
    on_path = np.flatnonzero(np.isfinite(table["s_m"]))
    assert on_path.size > 100  # 10 s of path at 2 ms
    names = ["l1_m", "l2_m", "a3_rad", "a4_rad"] + [f"leg{i}_m" for i in range(1, 7)]
    worst_r = worst_axis = 0.0
    for k in on_path[::50]:
        p, R = tool_pose(robot, kin, np.array([table[n][k] for n in names]))
        worst_r = max(worst_r, abs(np.linalg.norm((p - CENTRE)[:2]) - RADIUS), abs(p[2]))
        worst_axis = max(worst_axis, float(np.linalg.norm(R[:, 2] - _tool_axis_on_wall(p))))
    print(f"tool off the 6 m circle by {worst_r * 1e6:.2f} um at most, axis off the wall normal by "
          f"{worst_axis * 1e6:.2f} urad")
    assert worst_r < 1e-5 + 2.1e-6  # the path tolerance (10 um) and the chord between rows
    assert worst_axis < 1e-5
