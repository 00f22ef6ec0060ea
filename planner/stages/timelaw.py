"""Stage 4: the time law -- the path timed under joint velocity, acceleration and (by default)
jerk limits and the tool feed (planner.timing: the jerk-limited S-curves of the path coordinate,
or toppra without jerk limits), and ruckig jerk-limited moves from the start state to the path and from
it to the end."""
from __future__ import annotations

import time

import numpy as np

from dynamics import interrupt
from dynamics.errors import InputError
from dynamics.trajectory import SegmentKind
from planner.fidelity import corner_waypoints, spline_pieces
from planner.toolpath import ToolPath, relative_angles
from planner.result import SmoothResult, TimingResult
from planner.stages.problem import PlanProblem
from planner.timing import concatenate, jerk_limited_path, point_to_point, time_optimal_path, with_dwell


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


def corners(problem: PlanProblem) -> tuple[int, ...]:
    """The waypoints where the tool stops (planner.fidelity.corner_waypoints at the path tolerance)."""
    s = problem.settings
    return corner_waypoints(problem.path, s.angle_length, s.path_tolerance)


def stretches(problem: PlanProblem) -> tuple[tuple[int, int], ...]:
    """[first, stop) waypoint ranges between the corners: each is one cubic spline of the joints,
    timed rest to rest (planner.fidelity.spline_pieces)."""
    return spline_pieces(problem.n_waypoints, corners(problem))


def time_stretches(sigma: np.ndarray, Q: np.ndarray, ranges: tuple[tuple[int, int], ...], vmax: np.ndarray,
                   amax: np.ndarray, jmax: np.ndarray | None, feed: float, dt: float,
                   pad: tuple[int, int] = (0, 0), path_jerk_max: float = float("inf")) -> list:
    """planner.timing.PathTiming of each stretch of the joint path Q (N, m) over sigma (N,), in order;
    the list stops at the first that fails. The algorithm: planner.timing.jerk_limited_path with the
    jerk limits ``jmax``, planner.timing.time_optimal_path (toppra) when ``jmax`` is None. ``pad`` as
    jerk_limited_path's pad_rows (one stretch)."""
    out = []
    for a, b in ranges:
        interrupt.check()  # a cancelled job stops between stretches (dynamics.interrupt.cancellable)
        if jmax is None:
            pt = time_optimal_path(sigma[a:b], Q[a:b], vmax, amax, feed, dt=dt)
        else:
            pt = jerk_limited_path(sigma[a:b], Q[a:b], vmax, amax, jmax, feed, dt=dt,
                                   pad_rows=pad if len(ranges) == 1 else (0, 0), path_jerk_max=path_jerk_max)
        out.append(pt)
        if not pt.success:
            break
    return out


def time_law(problem: PlanProblem, sm: SmoothResult, feed: float | None = None) -> TimingResult:
    """Time the full joint path (serial joints + legs) and join the approach and retreat moves.

    The path is timed stretch by stretch between the corners (:func:`stretches`), the tool at rest
    at each corner. ``feed`` [m/s] overrides the path's feed (the plan lowers it when the tool
    speed from forward kinematics, which follows the joint spline between waypoints, exceeds the
    path speed)."""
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
        approach = with_dwell(point_to_point(np.asarray(start, float), Q[0], vmax, amax, jmax, dt=s.dt), s.dwell_s)
    if s.approach and end is not None:
        retreat = point_to_point(Q[-1], np.asarray(end, float), vmax, amax, jmax, dt=s.dt)
    interrupt.check()
    pad = (max(0, len(approach.t) - 1) if approach is not None else 0,
           max(0, len(retreat.t) - 1) if retreat is not None else 0)
    ranges = stretches(problem)
    parts = time_stretches(sigma, Q, ranges, vmax, amax, jmax if s.jerk_limit else None, feed, s.dt, pad,
                           s.path_jerk_max(feed))
    pt = parts[0]
    if not parts[-1].success:
        a, b = ranges[len(parts) - 1]
        where = f" (waypoints {a}-{b - 1} between corners)" if len(ranges) > 1 else ""
        return TimingResult(False, f"time parameterisation failed{where}: {parts[-1].message}", feed, pt, None,
                            time.perf_counter() - t0)
    segs, kinds = [], []
    if approach is not None:
        segs.append(approach)
        kinds.append(SegmentKind.APPROACH)
    segs += parts
    kinds += [SegmentKind.PATH] * len(parts)
    if retreat is not None:
        segs.append(retreat)
        kinds.append(SegmentKind.RETREAT)
    for g in segs:
        if not g.success:
            return TimingResult(False, f"joint-space move failed: {g.message}", feed, pt, None,
                                time.perf_counter() - t0)
    traj = concatenate(segs, kinds, joint_names=robot.full_joint_names, into_padding=len(parts) == 1)
    return TimingResult(True, pt.message, feed, pt, traj, time.perf_counter() - t0)
