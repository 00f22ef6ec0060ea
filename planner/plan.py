"""plan_path: the product's main job, from a tool path to a timed joint trajectory.

A plan is a pipeline of stages (planner.stages), each a function from frozen inputs to a frozen
result (thesis section 3.3 extended with its own future work, velocity and acceleration limits):
discretise the path (planner.paths), resolve the anchor (DE + NLP), sweep the waypoints from it
with the carriage locked, smooth the redundant joints (QP), time the joint path (toppra + ruckig,
jerk-limited), verify every sample against every limit (planner.verify).
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable

from dynamics.description import RobotDescription
from dynamics.versions import package_versions
from planner.paths import ToolPath, discretise
from planner.result import PlanResult, PlanStatus, StageTimes
from planner.settings import PlanSettings
from planner.stages.anchor import resolve_anchor
from planner.stages.problem import make_problem
from planner.stages.smooth import smooth
from planner.stages.sweep import SweepContext, sweep
from planner.stages.timelaw import path_parameter, time_law
from planner.stages.verify import tool_poses, verify
from planner.warm import Planner

__all__ = ["plan_path", "PlanSettings", "PlanResult", "Planner", "path_parameter", "package_versions"]

log = logging.getLogger(__name__)
FEED_RETRIES = 2


def plan_path(path: ToolPath, robot: RobotDescription, settings: PlanSettings = PlanSettings(),
              progress: Callable[[str, int, int], None] | None = None, planner: Planner | None = None,
              discretised: bool = False, cancel: Callable[[], bool] | None = None) -> PlanResult:
    """Plan a stiffness-maximum, timed joint trajectory for a tool path.

    ``path`` is discretised at the settings' spacing unless ``discretised``; ``progress`` is
    called as progress(stage, done, total); ``cancel()`` returning True stops the sweep
    (dynamics.errors.Cancelled). ``planner`` is a warm :class:`Planner` (rebuilt if it does not
    match). Returns a frozen PlanResult; success is False with the reason in ``status`` and
    ``message`` when a waypoint cannot be reached or the time law fails.
    """
    t_start = time.perf_counter()
    s = settings
    if planner is None or not planner.matches(robot, s.resolution()):
        planner = Planner(robot, s.resolution())
    nfev0 = planner.nfev
    problem = make_problem(path if discretised else discretise(path, s.spacing, s.angle_spacing), robot, s)
    done = lambda status, message, **stages: _result(problem, planner, nfev0, t_start, status, message,  # noqa: E731
                                                     **stages)
    _stage(progress, "anchor", 0)
    anchor = resolve_anchor(planner, problem)
    _stage(progress, "anchor", 1)
    if not anchor.success:
        return done(PlanStatus.UNREACHABLE, anchor.message, anchor=anchor)
    resolved = sweep(SweepContext.create(planner, problem, anchor), anchor, progress, cancel)
    if not resolved.success:
        return done(PlanStatus.UNREACHABLE, resolved.message, anchor=anchor, sweep=resolved)
    _stage(progress, "smoothing", 0)
    smoothed = smooth(planner, problem, resolved)
    _stage(progress, "timing", 0)
    timed = time_law(problem, smoothed)
    _stage(progress, "timing", 1)
    stages = dict(anchor=anchor, sweep=resolved, smooth=smoothed, timing_stage=timed)
    if not timed.success:
        return done(PlanStatus.TIMING_FAILED, timed.message, **stages)
    if not s.verify:
        return done(PlanStatus.SUCCESS, None, tool=tool_poses(planner, problem, timed), **stages)
    _stage(progress, "verify", 0)
    t_verify = time.perf_counter()
    tool = tool_poses(planner, problem, timed)
    checked = verify(problem, timed, tool)
    for _ in range(FEED_RETRIES):
        # Between waypoints the tool follows the joint spline, slightly longer than the straight
        # path, so its speed can exceed the path speed by a fraction of a per cent: re-time at a
        # feed lowered by the measured excess when that is the only violation.
        if checked.success or any(v.kind != "feed" for v in checked.violations):
            break
        log.info("tool speed %.4f of the feed on the path; re-timing at a lower feed", checked.peak_feed)
        timed = time_law(problem, smoothed, feed=timed.feed / checked.peak_feed * (1.0 - 1e-4))
        if not timed.success:
            break
        tool = tool_poses(planner, problem, timed)
        checked = verify(problem, timed, tool)
    stages["timing_stage"] = timed
    stages.update(tool=tool, verification=checked, verify_s=time.perf_counter() - t_verify)
    if not checked.success:
        return done(PlanStatus.LIMIT_VIOLATION, f"the timed trajectory fails the limit check: {checked.message}",
                    **stages)
    return done(PlanStatus.SUCCESS, None, **stages)


def _stage(progress, name: str, done: int) -> None:
    if progress is not None:
        progress(name, done, 1)


def _result(problem, planner: Planner, nfev0: int, t_start: float, status: PlanStatus, message: str | None,
            anchor=None, sweep=None, smooth=None, timing_stage=None, tool=None, verification=None,
            verify_s=0.0) -> PlanResult:
    s = problem.settings
    times = StageTimes(*(0.0 if st is None else st.time_s for st in (anchor, sweep, smooth, timing_stage)),
                       verify_s=verify_s)
    res = PlanResult(success=status is PlanStatus.SUCCESS, status=status, message=message or "",
                     robot=problem.robot.name, settings=s, seed=s.seed, versions=package_versions(),
                     path=problem.path, anchor=anchor, sweep=sweep, smooth=smooth, timing_stage=timing_stage,
                     tool=tool, verification=verification, nfev=planner.nfev - nfev0,
                     plan_time_s=time.perf_counter() - t_start, stage_times=times)
    if message is None:
        message = (f"planned {res.path.n} waypoints; index min {res.index_min:.6g}, mean {res.index_mean:.6g}; "
                   f"{res.n_fallback} DE fallback(s)")
        object.__setattr__(res, "message", message)
    log.info("plan %s: %s", status.value, res.message)
    return res
