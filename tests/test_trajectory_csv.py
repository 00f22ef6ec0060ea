"""The trajectory CSV (planner.output, written by polars) reads back as the planned arrays.

Independent route: the file is parsed by numpy (np.loadtxt) and by the repo's own reader
(dynamics.trajectory_io, as `stiffplan simulate` uses it), not by polars, and compared with the
arrays the file was made from (planner.output.trajectory_columns). The stated resolution is half a
rounding step per column (planner.output.csv_decimals), plus one unit in the last place.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from planner import PlanSettings, plan_path
from planner.output import (CSV_DECIMALS, csv_decimals, position_decimals, trajectory_columns, trajectory_csv_text,
                            write_trajectory_csv)
from planner.paths import load_path

EXAMPLE = Path(__file__).parents[1] / "examples" / "paths" / "thesis_line.csv"


@pytest.fixture(scope="module")
def planned(robot):
    res = plan_path(load_path(EXAMPLE), robot, PlanSettings(seed=0, spacing=0.02))  # 11 waypoints
    assert res.success, res.message
    return res


@pytest.fixture(scope="module")
def written(planned, robot, tmp_path_factory):
    path = tmp_path_factory.mktemp("csv") / "t.csv"
    write_trajectory_csv(planned, robot, path)
    return path


def test_the_file_reads_back_within_the_stated_resolution(planned, robot, written):
    header, data = trajectory_columns(planned, robot)
    assert written.read_text().split("\n", 1)[0] == ",".join(header)  # names and units unchanged
    back = np.loadtxt(written, delimiter=",", skiprows=1)
    assert back.shape == data.shape
    np.testing.assert_array_equal(np.isnan(back), np.isnan(data))  # NaN where a column does not apply
    for k, (name, d) in enumerate(zip(header, csv_decimals(header, data, position_decimals(planned, robot)))):
        x, y = data[:, k], back[:, k]
        on = np.isfinite(x)
        err = np.abs(y[on] - x[on])
        if d is None:
            assert name == "segment" and np.all(err == 0)
            continue
        bound = 0.5 * 10.0**-d + np.spacing(np.abs(x[on]))
        assert np.all(err <= bound), f"{name}: error {err.max():.3g} above half the step 1e-{d}"
    # the CSV keeps what the planner's limits are checked at: joints to 1e-12 m or rad at 2 ms (the
    # jerk rule, planner.output.joint_position_decimals), time to 1 ns
    q = back[:, header.index("l1_m"):header.index("leg6_m") + 1]
    assert np.max(np.abs(q - planned.trajectory.q)) <= 0.5e-12 + 1e-15
    assert np.max(np.abs(back[:, 0] - planned.trajectory.t)) <= 0.5e-9 + 1e-13


def test_no_column_holds_more_decimals_than_its_resolution(planned, robot, written):
    """Not 17-digit noise: every written number has at most the column's decimals."""
    header, data = trajectory_columns(planned, robot)
    decimals = csv_decimals(header, data, position_decimals(planned, robot))
    lines = written.read_text().splitlines()[1::50]  # every 50th row: ~1300 rows of 48 cells
    number = re.compile(r"^-?(\d+)(?:\.(\d+))?(?:e([+-]?\d+))?$")
    worst = {}
    for line in lines:
        for name, d, cell in zip(header, decimals, line.split(",")):
            if cell == "NaN":
                continue
            m = number.match(cell)
            assert m, f"{name}: {cell!r} is not a plain number"
            frac = len(m.group(2) or "") - int(m.group(3) or 0)
            worst[name] = max(worst.get(name, 0), frac)
            assert frac <= (d or 0), f"{name}: {cell!r} has {frac} decimals, the column {d}"
    assert worst["l1_m"] > 6 and worst["a4_rad_s2"] > 6  # the precision is kept, not just truncated


def test_text_and_file_are_the_same_bytes(planned, robot, written):
    """The service returns the text (planner.output.trajectory_csv_text), the CLI writes the file."""
    assert trajectory_csv_text(planned, robot).encode() == written.read_bytes()


def test_the_simulate_reader_reads_the_file(planned, robot, written):
    from dynamics.trajectory_io import read_trajectory_csv
    types = [j.type for j in robot.serial.joints] + ["prismatic"] * 6
    tr = read_trajectory_csv(written, robot.full_joint_names, types)
    ref = planned.trajectory
    np.testing.assert_allclose(tr.q, ref.q, rtol=0, atol=0.5e-12 + 1e-15)
    np.testing.assert_allclose(tr.qd, ref.qd, rtol=0, atol=0.5e-12 + 1e-15)
    np.testing.assert_array_equal(tr.segment, ref.segment)
    assert tr.segment_kinds == ref.segment_kinds
    assert tr.dt == pytest.approx(ref.dt, abs=1e-9)


def test_decimals_follow_the_unit_of_the_column_name():
    header = ["t_s", "segment", "s_m", "roll_rad", "tool_speed_m_s", "a3_rad_s", "leg2_m_s2", "a4_rad_s2",
              "index", "leg1_margin_m"]
    data = np.zeros((2, len(header)))
    data[:, header.index("index")] = [9.6e5, np.nan]
    assert csv_decimals(header, data) == [9, None, 10, 10, 12, 12, 12, 12, 4, 10]
    assert CSV_DECIMALS["m"] == 10 and CSV_DECIMALS["s"] == 9
    with pytest.raises(ValueError, match="no unit"):
        csv_decimals(["speed"], np.zeros((1, 1)))


def test_position_rounding_adds_under_a_thousandth_of_the_jerk_limit(planned, robot, written):
    """The positions read back from the file, differentiated three times at the sample period,
    differ from the unrounded trajectory's third differences by < 0.1 % of each joint's jerk limit
    (planner.output.joint_position_decimals); the former 1e-10 rounding did not keep that."""
    header = written.read_text().split("\n", 1)[0].split(",")
    back = np.loadtxt(written, delimiter=",", skiprows=1)
    names = [f"{j.name}_{'m' if j.type == 'prismatic' else 'rad'}" for j in robot.serial.joints] + \
        [f"leg{i + 1}_m" for i in range(6)]
    jmax = robot.motion_limits()[2]
    dt = planned.trajectory.dt
    exact = np.diff(planned.trajectory.q, n=3, axis=0) / dt**3
    for k, (name, j) in enumerate(zip(names, jmax)):
        read = np.diff(back[:, header.index(name)], n=3) / dt**3
        excess = np.max(np.abs(read - exact[:, k]))
        assert excess < 1e-3 * j, f"{name}: rounding adds {excess:.3g} to the jerk, limit {j:.3g}"
        old = np.diff(np.round(planned.trajectory.q[:, k], 10), n=3) / dt**3
        assert np.max(np.abs(old - exact[:, k])) > 1e-3 * j  # 1e-10 would not do: the test can fail


def test_position_decimals_from_the_jerk_limit_and_the_period():
    from planner.output import joint_position_decimals
    # 4 q / dt^3 <= 1e-3 j: q <= 2e-12 m for 1 m/s^3 at 2 ms -> 12 decimals; 30 deg/s^3 -> q <= 1.05e-12 -> 12
    assert joint_position_decimals(["leg1_m", "a4_rad"], np.array([1.0, np.radians(30.0)]), 2e-3) == \
        {"leg1_m": 12, "a4_rad": 12}
    assert joint_position_decimals(["leg1_m"], np.array([1.0]), 4e-3) == {"leg1_m": 11}  # 1.6e-11 -> 11
    assert joint_position_decimals(["leg1_m"], np.array([1.0]), 1e-4) == {"leg1_m": 16}  # finer than a double
