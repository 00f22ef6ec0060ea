"""Joint bounds between waypoints (issue 15 item 1): every stiffness index plans every example
path, the time law's spline keeps the joint bounds, and a position violation prints its excess.

The example plans share warm planners (planner.warm.PlannerCache), one per index. The five
example files are three distinct paths: thesis_line.csv, thesis_line.json, thesis_line.nc and
thesis_line_segments.json discretise to the same waypoints (checked here), so the line is planned
once per index from the CSV, and the arc example once per index."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from dynamics.trajectory import MotionLimits, Trajectory
from planner.spline_bounds import keep_within_bounds, spline_extremes
from planner.verify import verify_trajectory
from planner.warm import PlannerCache
from service.usecases import PathInput, PlanRequest, parse_plan_options, plan_job, prepare

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "paths"
CACHE = PlannerCache()


def _dense(x, y, per=400):
    xx = np.concatenate([np.linspace(a, b, per) for a, b in zip(x[:-1], x[1:])])
    return CubicSpline(x, y, bc_type="not-a-knot")(xx)


def test_spline_extremes_are_those_of_dense_sampling():
    rng = np.random.default_rng(4)
    x = np.cumsum(rng.uniform(0.5, 1.5, 30))
    y = rng.normal(size=(30, 3))
    mn, mx = spline_extremes(x, y)
    d = _dense(x, y, per=4001).reshape(29, 4001, 3)
    np.testing.assert_allclose(mn, d.min(axis=1), atol=1e-6)  # dense sampling misses by O(step^2)
    np.testing.assert_allclose(mx, d.max(axis=1), atol=1e-6)
    assert np.all(mn <= d.min(axis=1) + 1e-14) and np.all(mx >= d.max(axis=1) - 1e-14)  # exact: never inside


def test_a_kink_at_a_bound_rings_across_it_and_keep_within_bounds_moves_the_waypoints():
    """max(0, x) at integer x: the spline undershoots 0 by 0.085 before the kink (a tenth of the
    slope change times the spacing); after keep_within_bounds its dense samples keep >= 0."""
    x = np.arange(-10.0, 11.0)
    y = np.maximum(0.0, x)[:, None]
    assert _dense(x, y).min() < -0.08
    r = keep_within_bounds(x, y, [0.0], [np.inf])
    assert r.success, r.message
    assert _dense(x, r.y).min() >= -1e-12
    assert np.all(r.y >= y)  # moved inward only
    assert 0.08 < r.excess_before[0] < 0.09 and r.max_shift[0] <= 1.5 * r.excess_before[0] + 1e-12
    shift = (r.y - y)[:, 0]
    assert np.all(shift[x > 0] == 0.0)  # the ringing is on the flat side
    assert np.all(shift[x <= -6] < 1e-3 * r.max_shift[0] * 10)  # and decays away from the kink


def test_position_violation_message_prints_value_limit_excess_and_tolerance():
    lo = -1.53588974175501  # -88 deg
    K = 50
    q = np.full((K, 1), -1.4)
    q[20:30, 0] = lo - 4.9e-7
    t = np.arange(K) * 0.002
    nan = np.full(K, np.nan)
    tr = Trajectory(dt=0.002, duration=float(t[-1]), t=t, q=q, qd=np.zeros_like(q), qdd=np.zeros_like(q),
                    segment=np.zeros(K, int), s=nan, sd=nan, sdd=nan, segment_durations=np.array([t[-1]]))
    lim = MotionLimits(("a4",), np.array([lo]), np.array([-0.733]), np.array([np.inf]), np.array([np.inf]),
                       np.array([np.inf]), units=("rad",))
    res = verify_trajectory(tr, lim, kinds=("position",))
    assert not res.success
    assert ("a4 = -1.5358902 rad is 4.9e-07 rad beyond its lower bound -1.5358897 rad (tolerance 1e-09 rad)"
            in res.message), res.message
    assert "10 samples" in res.message


def test_the_line_examples_discretise_to_the_same_waypoints():
    opts = parse_plan_options({})
    ref = prepare(PlanRequest(robot="iwr", path=PathInput.from_file(EXAMPLES / "thesis_line.csv"), options=opts))[1]
    for name in ("thesis_line.json", "thesis_line.nc", "thesis_line_segments.json"):
        wp = prepare(PlanRequest(robot="iwr", path=PathInput.from_file(EXAMPLES / name), options=opts))[1]
        np.testing.assert_allclose(wp.positions, ref.positions, atol=1e-12)
        np.testing.assert_allclose(wp.rotations, ref.rotations, atol=1e-12)
        np.testing.assert_allclose(wp.feed, ref.feed, rtol=1e-12)


@pytest.mark.parametrize("index", ["min-eig", "translational", "deflection"])
@pytest.mark.parametrize("example", ["thesis_line.csv", "arc_example.json"])
def test_every_index_plans_every_example_path(robot, example, index):
    req = PlanRequest(robot="iwr", path=PathInput.from_file(EXAMPLES / example),
                      options=parse_plan_options({"index": index}))
    art = plan_job(req, cache=CACHE)
    res = art.result
    assert res.success, res.message
    q = res.trajectory.q[:, :robot.n_serial]
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
    # every timed sample lies on the spline through the waypoints: its exact extremes are within too
    sm = res.smooth
    assert sm.bounds is not None and sm.bounds.success
    mn, mx = spline_extremes(res.timing_stage.path.s[[0]] + _sigma(res), sm.q)
    assert np.all(mn >= robot.lower - 1e-12) and np.all(mx <= robot.upper + 1e-12)


def _sigma(res):
    from planner.stages.timelaw import path_parameter
    return path_parameter(res.path, res.settings.angle_length)
