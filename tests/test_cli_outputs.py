"""Outputs and inputs of `stiffplan plan` as a user meets them (issue 7 items 1, 4, 5, 8).

Each test makes the mistake a user makes and checks the one outcome that is safe: exit status 2,
a message naming the flag, file or field, and nothing written (or, for a good run, every file).
"""
from __future__ import annotations

import json
import os
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynamics.description import RobotDescriptionError, parse_robot
from service.cli import app
from service.writers import write_all

EXAMPLE = Path(__file__).parents[1] / "examples" / "paths" / "thesis_line.csv"
FAST = ["--spacing", "20"]  # 11 waypoints: a plan in about a second


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _files(d: Path) -> list[Path]:
    return sorted(p for p in d.rglob("*") if p.is_file())


def test_out_equal_to_the_input_is_refused(tmp_path):
    src = tmp_path / "p.csv"
    src.write_bytes(EXAMPLE.read_bytes())
    r = run("plan", src, "--out", src, *FAST)
    assert r.exit_code == 2 and "is the input file" in r.output
    assert src.read_bytes() == EXAMPLE.read_bytes()


def test_out_json_does_not_collide_with_the_metadata(tmp_path):
    r = run("plan", EXAMPLE, "--out", tmp_path / "t.json", *FAST)
    assert r.exit_code == 0, r.output
    traj, meta = tmp_path / "t.json", tmp_path / "t.json.meta.json"
    assert traj.read_text().startswith("t_s,segment,s_m,")  # the trajectory CSV is where --out says
    assert json.loads(meta.read_text())["robot"] == "iwr"


@pytest.mark.parametrize("kind", ["fifo", "symlink", "directory"])
def test_non_regular_out_targets_are_refused(tmp_path, kind):
    target = tmp_path / "t.csv"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "symlink":
        (tmp_path / "real.csv").write_text("keep\n")
        target.symlink_to(tmp_path / "real.csv")
    else:
        target.mkdir()
    before = _files(tmp_path)
    r = run("plan", EXAMPLE, "--out", target, *FAST)
    assert r.exit_code == 2 and "--out" in r.output
    assert _files(tmp_path) == before
    if kind == "symlink":
        assert (tmp_path / "real.csv").read_text() == "keep\n"


def test_plots_path_that_is_a_file_fails_before_planning(tmp_path):
    (tmp_path / "plots").write_text("x")
    r = run("plan", EXAMPLE, "--out", tmp_path / "t.csv", "--plots", tmp_path / "plots", *FAST)
    assert r.exit_code == 2 and "--plots" in r.output and "not a directory" in r.output
    assert [p.name for p in _files(tmp_path)] == ["plots"]


def test_all_files_or_none(tmp_path):
    """A failure while the outputs are being written leaves nothing behind (nor temporary files)."""
    files = {tmp_path / "a" / "t.csv": b"1", tmp_path / "a" / "t.json": None, tmp_path / "plots" / "x.png": b"3"}
    with pytest.raises(TypeError):  # the second file cannot be written
        write_all(files)
    assert not any(tmp_path.iterdir())
    files[tmp_path / "a" / "t.json"] = b"2"
    written = write_all(files)
    assert sorted(written) == sorted(files) and all(p.read_bytes() == b for p, b in files.items())
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["t.csv", "t.json"]  # no temporary left



def test_a_writer_that_fails_halfway_leaves_nothing(tmp_path):
    """A file written by a function (the trajectory CSV, written by polars at the staged path) that
    fails after writing part of it leaves neither it nor the other files behind."""
    def half(path):
        path.write_bytes(b"t_s,segment\n0.0,0\n")
        raise OSError("disk full")

    files = {tmp_path / "a" / "t.json": b"{}", tmp_path / "a" / "t.csv": half}
    with pytest.raises(OSError, match="disk full"):
        write_all(files)
    assert not any(tmp_path.iterdir())
    files[tmp_path / "a" / "t.csv"] = lambda path: path.write_bytes(b"t_s\n0.0\n")
    assert sorted(write_all(files)) == sorted(files)
    assert (tmp_path / "a" / "t.csv").read_bytes() == b"t_s\n0.0\n"
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["t.csv", "t.json"]  # no temporary left

def test_a_good_plan_writes_every_file_at_once(tmp_path):
    r = run("plan", EXAMPLE, "--out", tmp_path / "o" / "t.csv", "--plots", tmp_path / "o" / "plots", *FAST)
    assert r.exit_code == 0, r.output
    names = sorted(p.relative_to(tmp_path).as_posix() for p in _files(tmp_path))
    assert names == ["o/plots/index_along_path.png", "o/plots/joint_speeds.png", "o/plots/joint_trajectories.png",
                     "o/plots/leg_lengths.png", "o/t.csv", "o/t.json"]
    header = (tmp_path / "o" / "t.csv").read_text().splitlines()[0].split(",")
    assert header[:11] == ["t_s", "segment", "s_m", "x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad",
                           "tool_speed_m_s", "feed_m_s"]
    meta = json.loads((tmp_path / "o" / "t.json").read_text())
    assert meta["segment_kinds"] == ["approach", "path", "retreat"]


def test_tool_pose_columns_reproduce_the_path(tmp_path):
    """The CSV's tool pose (forward kinematics) is on the path's line at every path sample, and its
    speed never exceeds the feed: an independent check of what the file says."""
    r = run("plan", EXAMPLE, "--out", tmp_path / "t.csv", *FAST)
    assert r.exit_code == 0, r.output
    lines = (tmp_path / "t.csv").read_text().splitlines()
    cols = lines[0].split(",")
    data = np.array([ln.split(",") for ln in lines[1:]], float)
    on = data[:, cols.index("segment")] == 1
    x, y, z = (data[on, cols.index(c)] for c in ("x_m", "y_m", "z_m"))
    assert np.all(np.abs(y - 1.0) < 1e-6) and np.all(np.abs(z) < 1e-6)  # the line y = 1 m, z = 0
    assert x.min() == pytest.approx(1.4, abs=1e-6) and x.max() == pytest.approx(1.6, abs=1e-6)
    speed = data[on, cols.index("tool_speed_m_s")]
    assert speed.max() <= 2e-3 * (1 + 1e-3)


def test_home_outside_the_limits_is_rejected():
    doc = tomllib.loads(resources.files("dynamics.robots").joinpath("iwr.toml").read_text())
    doc["home"][0] = 9.0  # l1 on a 0..4 m track
    with pytest.raises(RobotDescriptionError, match=r"home\[0\] \(l1\) = 9 m outside"):
        parse_robot(doc, "test")


def test_missing_feed_is_an_error_before_planning(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n1500,1000,0,150,0,-150\n1510,1000,0,150,0,-150\n")
    r = run("plan", p, "--out", tmp_path / "t.csv")
    assert r.exit_code == 2 and "no feed column" in r.output and "--feed" in r.output
    assert [q.name for q in _files(tmp_path)] == ["p.csv"]


def test_positions_beyond_reach_name_the_file_line(tmp_path):
    p = tmp_path / "p.csv"
    p.write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n1500,1000,0,150,0,-150,2\n"
                 "1500,1000,90000,150,0,-150,2\n")
    r = run("plan", p, "--out", tmp_path / "t.csv")
    assert r.exit_code == 2 and "line 3" in r.output and "beyond the reach" in r.output


def test_dry_run_estimates_and_writes_nothing(tmp_path):
    r = run("plan", EXAMPLE, "--out", tmp_path / "t.csv", "--dry-run", "--json")
    assert r.exit_code == 0, r.output
    est = json.loads(r.stdout.strip().splitlines()[-1])
    assert est["waypoints"] == 201 and est["estimated_path_duration_s"] == pytest.approx(100.0)
    assert not any(tmp_path.iterdir())


def test_size_guard_and_force(tmp_path):
    r = run("plan", EXAMPLE, "--out", tmp_path / "t.csv", "--spacing", "0.001")
    assert r.exit_code == 2 and "--spacing" in r.output and "--force" in r.output
    assert not any(tmp_path.iterdir())


def test_brackets_are_kept_in_messages(tmp_path):
    r = run("plan", EXAMPLE, "--out", tmp_path / "t.csv", "--start", "1,2")
    assert r.exit_code == 2 and "l1 [m]" in r.output and "a3 [deg]" in r.output


def test_check_robot_and_version():
    r = run("check-robot", "iwr", "--json")
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert [j["name"] for j in rep["joints"]][:4] == ["l1", "l2", "a3", "a4"]
    ws = rep["home_workspace"]
    assert ws is not None and 0 < sum(map(sum, ws["reachable"])) < len(ws["x_m"]) ** 2
    r = run("--version")
    assert r.exit_code == 0 and r.stdout.startswith("stiffplan ")
