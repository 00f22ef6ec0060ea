"""Stage 4: the time law -- the path timed under joint velocity, acceleration and (by default)
jerk limits and the tool feed (planner.timing: toppra, then a jerk-limited re-timing of the path
coordinate with ruckig), and ruckig jerk-limited moves from the start state to the path and from
it to the end."""
from __future__ import annotations

import time

import numpy as np

from dynamics.errors import InputError
from dynamics.trajectory import SegmentKind
from planner.paths import ToolPath, relative_angles
from planner.result import SmoothResult, TimingResult
from planner.stages.problem import PlanProblem


def path_parameter(path: ToolPath, angle_length: float) -> np.ndarray:
    """sigma [m]: cumulative sqrt(|dp|^2 + (rho dtheta)^2), >= tool arc length, strictly increasing."""
    dp = np.linalg.norm(np.diff(path.positions, axis=0), axis=1)
    dth = relative_angles(path.rotations[:-1], path.rotations[1:])
    return np.concatenate([[0.0], np.cumsum(np.sqrt(dp**2 + (angle_length * dth) ** 2))])


def path_feed(problem: PlanProblem) -> float:
    """The feed [m/s]: the settings' or the path file's smallest; InputError when neither."""
    s, wp = problem.settings, problem.path
    if s.feed is not None:
        return float(s.feed)
    if wp.feed is not None:
        return float(np.min(wp.feed))
    raise InputError("the path has no feed and no feed was given (--feed)", field="feed")


def time_law(problem: PlanProblem, sm: SmoothResult, feed: float | None = None) -> TimingResult:
    """Time the full joint path (serial joints + legs) and join the approach and retreat moves.

    ``feed`` [m/s] overrides the path's feed (the plan lowers it when the tool speed from forward
    kinematics, which follows the joint spline between waypoints, exceeds the path speed)."""
    from planner.timing import concatenate, point_to_point, time_parameterise_path
    t0 = time.perf_counter()
    robot, s, wp = problem.robot, problem.settings, problem.path
    Q = np.hstack([sm.q, sm.legs])  # (N, n + 6)
    sigma = path_parameter(wp, s.angle_length)
    vmax, amax, jmax = robot.motion_limits()
    feed = path_feed(problem) if feed is None else float(feed)
    start = s.start if s.start is not None else robot.home
    end = s.end if s.end is not None else robot.home
    # the moves first: the path samples are then placed between them in the trajectory's arrays
    # (pad_rows, concatenate into_padding) instead of being copied there
    approach = retreat = None
    if s.approach and start is not None:
        approach = point_to_point(np.asarray(start, float), Q[0], vmax, amax, jmax, dt=s.dt)
    if s.approach and end is not None:
        retreat = point_to_point(Q[-1], np.asarray(end, float), vmax, amax, jmax, dt=s.dt)
    pad = tuple(max(0, len(m.t) - 1) if m is not None else 0 for m in (approach, retreat))
    pt = time_parameterise_path(sigma, Q, vmax, amax, feed, dt=s.dt, j_max=jmax if s.jerk_limit else None,
                                pad_rows=pad)
    if not pt.success:
        return TimingResult(False, f"time parameterisation failed: {pt.message}", feed, pt, None,
                            time.perf_counter() - t0)
    segs, kinds = [], []
    if approach is not None:
        segs.append(approach)
        kinds.append(SegmentKind.APPROACH)
    segs.append(pt)
    kinds.append(SegmentKind.PATH)
    if retreat is not None:
        segs.append(retreat)
        kinds.append(SegmentKind.RETREAT)
    for g in segs:
        if not g.success:
            return TimingResult(False, f"joint-space move failed: {g.message}", feed, pt, None,
                                time.perf_counter() - t0)
    traj = concatenate(segs, kinds, joint_names=robot.full_joint_names, into_padding=True)
    return TimingResult(True, pt.message, feed, pt, traj, time.perf_counter() - t0)
