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
from dataclasses import replace

import numpy as np

from dynamics.description import RobotDescription
from dynamics.versions import package_versions
from planner.fidelity import path_deviation
from planner.paths import ToolPath, discretise, refine
from planner.result import PlanResult, PlanStatus, StageTimes
from planner.settings import PlanSettings
from planner.carriage import carriage_reach, exceeds_one_position
from planner.result import SweepResult
from planner.stages.anchor import resolve_anchor
from planner.stages.compensate import compensate
from planner.stages.pieces import (carriage_joint, carriage_result, combine, index_cost, plan_pieces, time_pieces,
                                   unreachable_everywhere)
from planner.stages.problem import make_problem
from planner.stages.smooth import smooth
from planner.stages.sweep import SweepContext, sweep
from planner.stages.timelaw import corners, path_parameter, time_law
from planner.stages.verify import tool_poses, verify
from planner.warm import Planner

__all__ = ["plan_path", "PlanSettings", "PlanResult", "Planner", "path_parameter", "package_versions"]

log = logging.getLogger(__name__)
FEED_RETRIES = 2
MAX_REFINEMENTS = 3  # halvings of the waypoint intervals where the tool leaves the path (planner.fidelity)


def plan_path(path: ToolPath, robot: RobotDescription, settings: PlanSettings = PlanSettings(),
              progress: Callable[[str, int, int], None] | None = None, planner: Planner | None = None,
              discretised: bool = False, cancel: Callable[[], bool] | None = None) -> PlanResult:
    """Plan a stiffness-maximum, timed joint trajectory for a tool path.

    ``path`` is discretised at the settings' spacing unless ``discretised``; ``progress`` is
    called as progress(stage, done, total); ``cancel()`` returning True stops the sweep
    (dynamics.errors.Cancelled). ``planner`` is a warm :class:`Planner` (rebuilt if it does not
    match). Returns a frozen PlanResult; success is False with the reason in ``status`` and
    ``message`` when a waypoint cannot be reached or the time law fails.

    Path fidelity (planner.fidelity): the timed tool's distance from the path is measured; where it
    exceeds ``settings.path_tolerance`` the waypoint intervals beyond it are halved
    (planner.paths.refine) and the path is planned again, up to MAX_REFINEMENTS times; still beyond
    it, the status is PATH_DEVIATION (the message names the waypoints).
    """
    t_start = time.perf_counter()
    s = settings
    if planner is None or not planner.matches(robot, s.resolution()):
        planner = Planner(robot, s.resolution())
    nfev0 = planner.nfev
    wp = path if discretised else discretise(path, s.spacing, s.angle_spacing)
    res = _plan_once(wp, robot, s, progress, planner, cancel)
    # path fidelity: halve the waypoint intervals where the tool left the path by more than the
    # tolerance and plan again (planner.fidelity)
    for rounds in range(1, MAX_REFINEMENTS + 1):
        if res.status is not PlanStatus.PATH_DEVIATION:
            break
        bad = res.fidelity.bad_intervals()
        log.info("the tool leaves the path by %.3g um in %d waypoint interval(s); halving them (round %d)",
                 res.fidelity.max_position * 1e6, bad.size, rounds)
        res = _plan_once(refine(res.path, bad), robot, s, progress, planner, cancel)
        if res.fidelity is not None:
            res = replace(res, fidelity=replace(res.fidelity, n_refinements=rounds))
    return replace(res, plan_time_s=time.perf_counter() - t_start, nfev=planner.nfev - nfev0)


def _plan_once(wp: ToolPath, robot: RobotDescription, s: PlanSettings, progress, planner: Planner,
               cancel) -> PlanResult:
    """One plan of the discretised waypoints ``wp`` (stages 1-5 and the path fidelity check)."""
    t_start = time.perf_counter()
    nfev0 = planner.nfev
    problem = make_problem(wp, robot, s)
    done = lambda status, message, **stages: _result(problem, planner, nfev0, t_start, status, message,  # noqa: E731
                                                     **stages)
    _stage(progress, "anchor", 0)
    anchor = resolve_anchor(planner, problem)
    _stage(progress, "anchor", 1)
    if not anchor.success:
        return done(PlanStatus.UNREACHABLE, anchor.message, anchor=anchor)
    joint = carriage_joint(problem)
    if joint is not None and exceeds_one_position(planner, problem.positions, problem.rotations, joint, problem.lower,
                                                  problem.upper, problem.anchor, anchor.best.q):
        # a path longer along the track than the carriage's reach at the anchor is wide: the
        # sweep at the anchor's position would stop far out, its work discarded
        log.info("the path's travel along the carriage exceeds its reach at the anchor; solving its reach")
        return _plan_by_reach(planner, problem, anchor, joint, progress, cancel, done)
    # A one-piece sweep with the carriage locked at the anchor's position serves most cuts; only
    # when it stops is the carriage's reach along the path solved, to choose one position or pieces.
    resolved = sweep(SweepContext.create(planner, problem, anchor, fail_fast=joint is not None), anchor, progress,
                     cancel)
    if not resolved.success and joint is not None:
        log.info("the sweep with the carriage at the anchor's position stopped (%s); solving its reach",
                 resolved.message)
        return _plan_by_reach(planner, problem, anchor, joint, progress, cancel, done)
    if not resolved.success:
        return done(PlanStatus.UNREACHABLE, resolved.message, anchor=anchor, sweep=resolved)
    return _smooth_time_verify(planner, problem, anchor, resolved, progress, done)


def _smooth_time_verify(planner: Planner, problem, anchor, resolved, progress, done) -> PlanResult:
    """Stages 3-5 of a one-piece plan (with the deflection compensation after the smoothing when
    the settings ask for it: the legs re-solved at the offset poses, the serial joints kept)."""
    _stage(progress, "smoothing", 0)
    smoothed = smooth(planner, problem, resolved)
    comp = None
    if problem.settings.compensate is not None:
        comp, smoothed = compensate(planner, problem, smoothed, problem.settings.compensate)
        if not comp.success:
            return done(PlanStatus.UNREACHABLE, f"deflection compensation: {comp.message}", anchor=anchor,
                        sweep=resolved, smooth=smoothed, compensation=comp)
    _stage(progress, "timing", 0)
    timed = time_law(problem, smoothed)
    return _time_checked(planner, problem, timed, lambda feed: time_law(problem, smoothed, feed=feed), progress,
                         done, anchor=anchor, sweep=resolved, smooth=smoothed, compensation=comp)


def _plan_by_reach(planner: Planner, problem, anchor, joint: int, progress, cancel, done) -> PlanResult:
    """The carriage's reach at every waypoint (planner.carriage) decides: one position (the sweep
    again, with the global search over the free joints' full ranges) or pieces."""
    s = problem.settings
    _stage(progress, "reach", 0)
    reach = carriage_reach(planner, problem.positions, problem.rotations, joint, problem.lower, problem.upper,
                           problem.anchor, anchor.best.q, sigma=path_parameter(problem.path, s.angle_length),
                           stride=s.carriage_stride)
    if not reach.success:
        failed = unreachable_everywhere(problem, reach)
        return done(PlanStatus.UNREACHABLE, failed.message, anchor=anchor, sweep=failed)
    c = anchor.best.q[joint]
    if not np.all((reach.lo <= c) & (c <= reach.hi)):
        return _plan_relocated(planner, problem, reach, progress, cancel, done)
    resolved = sweep(SweepContext.create(planner, problem, anchor), anchor, progress, cancel)
    if not resolved.success:
        log.info("the sweep with one carriage position failed (%s); planning pieces", resolved.message)
        return _plan_relocated(planner, problem, reach, progress, cancel, done)
    return _smooth_time_verify(planner, problem, anchor, resolved, progress, done)


def _plan_relocated(planner: Planner, problem, reach, progress, cancel, done) -> PlanResult:
    """The cut in the fewest pieces with the carriage locked, relocated between them
    (planner.stages.pieces), then timed and verified like a one-piece plan."""
    if problem.settings.compensate is not None:
        return done(PlanStatus.UNREACHABLE, "deflection compensation is not available for a cut in carriage pieces "
                    "(the relocation moves at the uncompensated pose); the path needs a carriage relocation: "
                    "plan it without --compensate or in pieces that each fit one carriage position")
    t0 = time.perf_counter()
    pw = plan_pieces(planner, problem, reach, progress, cancel)
    if not pw.success:
        failed = SweepResult(False, pw.message, None, None, None, (), pw.unreachable, 0, 0, pw.time_s)
        return done(PlanStatus.UNREACHABLE, pw.message, sweep=failed,
                    carriage=carriage_result(problem, pw, (), None, time.perf_counter() - t0))
    anchor, resolved, smoothed = combine(problem, pw)
    _stage(progress, "timing", 0)
    timed, durations = time_pieces(problem, pw)
    cost = index_cost(planner, problem, pw)
    carriage = carriage_result(problem, pw, durations, cost, time.perf_counter() - t0 + reach.time_s)
    return _time_checked(planner, problem, timed, lambda feed: time_pieces(problem, pw, feed=feed)[0], progress,
                         done, anchor=anchor, sweep=resolved, smooth=smoothed, carriage=carriage)


def _time_checked(planner: Planner, problem, timed, retime, progress, done, **stages) -> PlanResult:
    """Stage 5 on a timed plan: the tool poses by FK and the limit check of every sample; when
    only the feed is exceeded (between waypoints the tool follows the joint spline, slightly
    longer than the straight path), re-time at a feed lowered by the measured excess."""
    _stage(progress, "timing", 1)
    if not timed.success:
        return done(PlanStatus.TIMING_FAILED, timed.message, timing_stage=timed, **stages)
    if not problem.settings.verify:
        return done(PlanStatus.SUCCESS, None, timing_stage=timed, tool=tool_poses(planner, problem, timed), **stages)
    _stage(progress, "verify", 0)
    t0 = time.perf_counter()
    tool = tool_poses(planner, problem, timed)
    checked = verify(problem, timed, tool)
    for _ in range(FEED_RETRIES):
        if checked.success or any(v.kind != "feed" for v in checked.violations):
            break
        log.info("tool speed %.4f of the feed on the path; re-timing at a lower feed", checked.peak_feed)
        again = retime(timed.feed / checked.peak_feed * (1.0 - 1e-4))
        if not again.success:
            break
        timed, tool = again, tool_poses(planner, problem, again)
        checked = verify(problem, timed, tool)
    fid = path_deviation(_commanded_path(problem, stages.get("compensation")),
                         path_parameter(problem.path, problem.settings.angle_length), timed.trajectory, tool,
                         problem.settings.path_tolerance, corners(problem))
    stages.update(timing_stage=timed, tool=tool, verification=checked, verify_s=time.perf_counter() - t0,
                  fidelity=fid)
    if not checked.success:
        return done(PlanStatus.LIMIT_VIOLATION, f"the timed trajectory fails the limit check: {checked.message}",
                    **stages)
    if not fid.success:
        return done(PlanStatus.PATH_DEVIATION, f"{fid.message} after {MAX_REFINEMENTS} halving(s) of the waypoint "
                    "intervals beyond it; a smaller --spacing or a larger --path-tolerance may plan", **stages)
    return done(PlanStatus.SUCCESS, None, **stages)


def _commanded_path(problem, comp) -> ToolPath:
    """The path the tool is commanded along: the waypoints, or with a deflection compensation its
    commanded poses at the waypoints (as a polyline; the path's arcs are offset by the compensation)."""
    wp = problem.path
    if comp is None or not comp.success:
        return wp
    return ToolPath(comp.positions, wp.rpy, comp.rotations, wp.feed, wp.s, wp.source, labels=wp.labels)


def _stage(progress, name: str, done: int) -> None:
    if progress is not None:
        progress(name, done, 1)


def _result(problem, planner: Planner, nfev0: int, t_start: float, status: PlanStatus, message: str | None,
            anchor=None, sweep=None, smooth=None, timing_stage=None, tool=None, verification=None,
            verify_s=0.0, carriage=None, compensation=None, fidelity=None) -> PlanResult:
    s = problem.settings
    t_anchor, t_sweep, t_smooth, t_timing = (0.0 if st is None else st.time_s for st in (anchor, sweep, smooth,
                                                                                          timing_stage))
    times = StageTimes(t_anchor, t_sweep, t_smooth, t_timing, verify_s=verify_s)
    res = PlanResult(success=status is PlanStatus.SUCCESS, status=status, message=message or "",
                     robot=problem.robot.name, settings=s, seed=s.seed, versions=package_versions(),
                     path=problem.path, anchor=anchor, sweep=sweep, smooth=smooth, timing_stage=timing_stage,
                     tool=tool, verification=verification, carriage=carriage, compensation=compensation,
                     fidelity=fidelity,
                     nfev=planner.nfev - nfev0,
                     plan_time_s=time.perf_counter() - t_start, stage_times=times)
    if message is None:
        message = (f"planned {res.path.n} waypoints; index min {res.index_min:.6g}, mean {res.index_mean:.6g}; "
                   f"{res.n_fallback} DE fallback(s)")
        if carriage is not None and carriage.success:
            moves = ", ".join(f"{r.position_from:.4f} -> {r.position_to:.4f} m at waypoint {r.waypoint}"
                              for r in carriage.relocations)
            message += (f"; {carriage.n_pieces} piece(s) with {carriage.joint} locked, relocation(s): {moves}; "
                        f"index / carriage-free index {carriage.index_cost.ratio_min:.3f} (worst), "
                        f"{carriage.index_cost.ratio_mean:.3f} (mean)")
        if anchor is not None and anchor.success and not anchor.refined:
            message += f"; {anchor.message}"
        res = replace(res, message=message)
    log.info("plan %s: %s", status.value, res.message)
    return res
