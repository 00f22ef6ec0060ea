"""The dry run's estimate (``plan --dry-run``, planner.estimate) against what a plan writes.

Independent routes: the closed-form rest-to-rest time against Ruckig's time-optimal synchronised
move (planner.timing.point_to_point), and the dry run's samples and CSV size against a real plan
of the same path (issue 15, item 9: the estimate left out the approach and retreat, 50,000
samples and 28.8 MB for 65,713 and 36.4 MB).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from planner.estimate import move_time, rest_to_rest_time
from planner.timing import point_to_point
from service.cli import app

EXAMPLES = Path(__file__).parents[1] / "examples" / "paths"


@pytest.mark.parametrize("distance,v,a,j", [
    (0.9, 0.05, 0.1, 1.0),  # cruises at v_max, reaches a_max (the carriage's approach)
    (0.003, 0.05, 0.1, 1.0),  # peaks below v_max, a_max reached (v_p >= a^2/j)
    (1e-5, 0.05, 0.1, 1.0),  # too short to reach a_max
    (0.2, 0.02, 1.0, 1.0),  # v_max below a^2/j: a_max never reached, cruises
    (-0.4, np.radians(3), np.radians(6), np.radians(30)),  # a4, either sign
])
def test_rest_to_rest_time_is_ruckigs(distance, v, a, j):
    dt = 1e-4
    m = point_to_point([0.0], [distance], [v], [a], [j], dt=dt)
    assert m.success
    # Ruckig rounds the duration up to a whole number of periods
    assert -1e-9 <= m.t[-1] - rest_to_rest_time(distance, v, a, j) <= dt + 1e-9


def test_move_time_is_the_synchronised_moves(robot):
    v, a, j = robot.motion_limits()
    q0 = np.asarray(robot.home, float)
    q1 = q0 + np.array([0.75, -0.15, -0.2, -0.15, 0.01, -0.02, 0.0, 0.01, 0.04, -0.03])
    m = point_to_point(q0, q1, v, a, j, dt=1e-4)
    assert -1e-9 <= m.t[-1] - move_time(q0, q1, robot) <= 1e-4 + 1e-9


def test_dry_run_estimates_a_real_plan_within_15_percent(tmp_path):
    out = tmp_path / "t.csv"
    line = EXAMPLES / "thesis_line.csv"
    r = CliRunner().invoke(app, ["plan", str(line), "--spacing", "5", "--dry-run", "--json"])
    assert r.exit_code == 0, r.output
    est = json.loads(r.stdout)
    assert est["estimated_approach_s"] > 5 and est["estimated_retreat_s"] > 5  # the carriage travels ~0.75 m
    assert est["moves_estimate_reached_path"] is True
    assert est["estimated_duration_s"] == pytest.approx(est["estimated_path_duration_s"] + est["estimated_approach_s"]
                                                        + est["estimated_retreat_s"])
    r = CliRunner().invoke(app, ["plan", str(line), "--spacing", "5", "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    plan = json.loads(r.stdout)
    rows = sum(1 for ln in out.open() if ln and not ln.startswith("#")) - 1
    assert abs(est["estimated_samples"] - rows) < 0.15 * rows, (est, rows)
    assert abs(est["estimated_csv_bytes"] - out.stat().st_size) < 0.15 * out.stat().st_size
    approach, _, retreat = plan["segment_durations_s"]
    assert abs(est["estimated_approach_s"] - approach) < 0.15 * approach
    assert abs(est["estimated_retreat_s"] - retreat) < 0.15 * retreat
    # a dwell ends the approach segment and a cut ramp lengthens the path: both in the estimate
    r = CliRunner().invoke(app, ["plan", str(line), "--spacing", "5", "--dry-run", "--json", "--dwell", "4",
                                 "--cut-ramp", "6"])
    assert r.exit_code == 0, r.output
    slow = json.loads(r.stdout)
    assert slow["estimated_approach_s"] == pytest.approx(est["estimated_approach_s"] + 4.0)
    assert slow["estimated_path_duration_s"] == pytest.approx(est["estimated_path_duration_s"] + 6.0)
    # without the moves the estimate is the path alone
    r = CliRunner().invoke(app, ["plan", str(line), "--spacing", "5", "--dry-run", "--json", "--no-approach"])
    bare = json.loads(r.stdout)
    assert bare["estimated_approach_s"] == bare["estimated_retreat_s"] == 0.0
    assert bare["estimated_samples"] == round(bare["estimated_path_duration_s"] / 0.002) + 1


def test_a_description_whose_kinematics_fail_gets_a_rough_estimate_not_a_crash(tmp_path):
    """A description that parses but whose platform assembles nowhere near (a base anchor 1 m
    below the others, found by tests/test_cli_fuzz.py) still dry-runs, and says the moves'
    estimate is rough."""
    from tests.test_cli_fuzz import iwr_toml_document, toml_text
    doc = iwr_toml_document()
    doc["stewart"]["base_anchors"][3][2] = -1.0
    f = tmp_path / "r.toml"
    f.write_text(toml_text(doc))
    r = CliRunner().invoke(app, ["plan", str(EXAMPLES / "thesis_line.csv"), "--robot", str(f), "--dry-run", "--json"])
    assert r.exit_code == 0, (r.output, r.exception)
    est = json.loads(r.stdout)
    assert est["moves_estimate_reached_path"] is False and np.isfinite(est["estimated_duration_s"])
