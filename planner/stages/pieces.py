"""A cut longer than one carriage position: the fewest pieces, each planned with the carriage locked,
and the carriage relocated between them (the thesis locks the track during machining, Li 2014
section 3.3.2; planner.carriage).

1. :func:`planner.carriage.carriage_reach` gives the locked joint's feasible interval at every
   waypoint; :func:`planner.carriage.balanced_cover` the fewest runs of waypoints sharing a
   position (consecutive runs share their end waypoint, where the tool stops);
2. each piece is an ordinary plan's stages on its waypoints: the anchor's global search with the
   carriage bounded to the piece's interval, the sweep with the carriage locked, the smoothing;
3. :func:`planner.stages.relocation.relocation_path` moves the carriage between pieces at the
   shared waypoint's tool pose (null-space motion);
4. :func:`time_pieces` times approach, piece 1, relocation, piece 2, ..., retreat;
5. :func:`index_cost` compares the planned index with the carriage-free optimum at sample waypoints.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from collections.abc import Callable

import numpy as np

from dynamics import interrupt
from dynamics.trajectory import SegmentKind
from planner.carriage import Piece, ReachResult, balanced_cover
from planner.paths import ToolPath
from planner.result import (AnchorResult, CarriagePiece, CarriageResult, IndexCost, Relocation, SmoothResult,
                            SweepResult, TimingResult, Unreachable)
from planner.stages.anchor import resolve_anchor
from planner.stages.problem import PlanProblem
from planner.stages.relocation import RelocationPath, relocation_path
from planner.stages.smooth import smooth
from planner.stages.sweep import SweepContext, sweep
from planner.stages.timelaw import path_feed, path_parameter, stretches, time_stretches
from planner.timing import P2PTiming, concatenate, jerk_limited_path, point_to_point, time_optimal_path
from planner.warm import Planner

log = logging.getLogger(__name__)
Progress = Callable[[str, int, int], None]


def carriage_joint(problem: PlanProblem) -> int | None:
    """The joint relocated between pieces: the one locked joint when relocation is on, else None."""
    if problem.settings.relocate and len(problem.locked) == 1:
        return problem.locked[0]
    return None


@dataclass(frozen=True, eq=False)
class PieceStages:
    """One piece's problem (its waypoints, the carriage bounded to its interval) and stage results."""

    piece: Piece
    problem: PlanProblem
    anchor: AnchorResult
    sweep: SweepResult | None
    smooth: SmoothResult | None


@dataclass(frozen=True, eq=False)
class PiecewisePlan:
    """The pieces and the relocations between them (untimed); ``unreachable`` in global waypoints."""

    success: bool
    message: str
    joint: int
    reach: ReachResult
    margin: float
    pieces: tuple  # PieceStages
    relocations: tuple  # RelocationPath
    unreachable: tuple
    time_s: float


def sub_problem(problem: PlanProblem, piece: Piece, joint: int) -> PlanProblem:
    """The piece's waypoints as a problem of their own, the carriage bounded to the piece's interval."""
    i, j = piece.first, piece.last + 1
    wp = problem.path
    path = ToolPath(wp.positions[i:j], wp.rpy[i:j], wp.rotations[i:j], None if wp.feed is None else wp.feed[i:j],
                    wp.s[i:j] - wp.s[i], wp.source)
    lo, hi = problem.lower.copy(), problem.upper.copy()
    lo[joint], hi[joint] = max(lo[joint], piece.lo), min(hi[joint], piece.hi)
    return replace(problem, path=path, lower=lo, upper=hi, anchor=(j - i - 1) // 2)


def plan_pieces(planner: Planner, problem: PlanProblem, reach: ReachResult, progress: Progress | None = None,
                cancel: Callable[[], bool] | None = None) -> PiecewisePlan:
    """Cover the path with the fewest carriage positions and plan each piece (see the module docstring)."""
    t0 = time.perf_counter()
    joint = reach.joint
    s = problem.settings
    N = problem.n_waypoints
    fail = lambda msg, unreachable=(), pieces=(), margin=float("nan"): PiecewisePlan(  # noqa: E731
        False, msg, joint, reach, margin, tuple(pieces), (), tuple(unreachable), time.perf_counter() - t0)
    try:
        cover, margin = balanced_cover(reach.lo, reach.hi, s.carriage_margin)
    except ValueError as e:
        return fail(f"the path cannot be split into carriage positions: {e}")
    name = problem.robot.joint_names[joint]
    log.info("carriage %s: %d piece(s), margin %.4f m: %s", name, len(cover), margin,
             "; ".join(f"waypoints {c.first}-{c.last} at [{c.lo:.4f}, {c.hi:.4f}] m" for c in cover))
    done = [0]

    def prog(stage, k, total):
        if progress is not None:
            progress(stage, min(done[0] + k, N), N)

    out = []
    for c in cover:
        interrupt.check()  # a cancelled job stops between pieces (dynamics.interrupt.cancellable)
        sp = sub_problem(problem, c, joint)
        an = resolve_anchor(planner, sp)
        if not an.success:
            ka = c.first + sp.anchor
            return fail(f"piece {c.first}-{c.last}: {an.message}", [Unreachable(ka, an.message)], out, margin)
        sw = sweep(SweepContext.create(planner, sp, an), an, prog, cancel)
        if not sw.success:
            unr = [Unreachable(u.waypoint + c.first, u.reason) for u in sw.unreachable]
            return fail(f"piece {c.first}-{c.last}: " + "; ".join(f"waypoint {u.waypoint}: {u.reason}" for u in unr),
                        unr, out, margin)
        sm = smooth(planner, sp, sw)
        out.append(PieceStages(c, sp, an, sw, sm))
        done[0] += c.last - c.first
    relocs = []
    for a, b in zip(out[:-1], out[1:]):
        interrupt.check()
        k = a.piece.last
        r = relocation_path(planner, problem.positions[k], problem.rotations[k], a.smooth.q[-1], b.smooth.q[0],
                            joint, problem.step, k, problem.lower, problem.upper)
        if not r.success:
            return fail(f"relocation at waypoint {k}: {r.message}", [Unreachable(k, r.message)], out, margin)
        relocs.append(r)
    msg = (f"{len(out)} piece(s) with {name} locked, {len(relocs)} relocation(s) at waypoint(s) "
           f"{', '.join(str(r.waypoint) for r in relocs) or '-'}")
    return PiecewisePlan(True, msg, joint, reach, margin, tuple(out), tuple(relocs), (), time.perf_counter() - t0)


def combine(problem: PlanProblem, pw: PiecewisePlan) -> tuple[AnchorResult, SweepResult, SmoothResult]:
    """The pieces as one plan's stage results over all N waypoints; a relocation waypoint carries the
    configuration of the piece that arrives there (the next piece leaves it from its own)."""
    N, n = problem.n_waypoints, problem.robot.n_serial
    q, idx, idx_fix = np.empty((N, n)), np.empty(N), np.empty(N)
    qs, idxs, legs = np.empty((N, n)), np.empty(N), np.empty((N, 6))
    status: list = [None] * N
    jumps = []
    for ps in reversed(pw.pieces):  # earlier pieces written last: they own the shared waypoint
        a, b = ps.piece.first, ps.piece.last + 1
        q[a:b], idx[a:b], idx_fix[a:b] = ps.sweep.q, ps.sweep.index, ps.sweep.index_frozen
        qs[a:b], idxs[a:b], legs[a:b] = ps.smooth.q, ps.smooth.index, ps.smooth.legs
        status[a:b] = ps.sweep.waypoints
        jumps += [a + j for j in ps.sweep.jumps]
    first = pw.pieces[0]
    an = first.anchor
    anchor = AnchorResult(an.success, an.message, an.waypoint + first.piece.first, an.de, an.nlp, an.best,
                          sum(p.anchor.time_s for p in pw.pieces))
    sw = SweepResult(True, pw.message, q, idx, idx_fix, tuple(status), (), sum(p.sweep.nit for p in pw.pieces),
                     sum(p.sweep.n_fallback for p in pw.pieces), sum(p.sweep.time_s for p in pw.pieces),
                     jumps=tuple(sorted(set(jumps))))
    sm = SmoothResult(qs, idxs, legs, first.smooth.smoothing, sum(p.smooth.time_s for p in pw.pieces))
    return anchor, sw, sm


def _as_move(pt, v_max, a_max, j_max):
    """A timed relocation as a joint-space move (no path parameter in the trajectory: the tool is
    not on the cut; concatenate then labels it between two path pieces)."""
    return P2PTiming(pt.success, pt.message, pt.duration, pt.dt, pt.t, pt.q, pt.qd, pt.qdd, v_max, a_max, j_max, 0.0)


def time_pieces(problem: PlanProblem, pw: PiecewisePlan, feed: float | None = None) -> tuple[TimingResult, tuple]:
    """approach, path piece 1, relocation, path piece 2, ..., retreat (jerk-limited by default);
    returns the TimingResult and the relocations' durations [s]. ``feed`` [m/s] overrides the
    path's feed (see planner.stages.timelaw.time_law)."""
    t0 = time.perf_counter()
    robot, s = problem.robot, problem.settings
    sigma = path_parameter(problem.path, s.angle_length)
    vmax, amax, jmax = robot.motion_limits()
    jm = jmax if s.jerk_limit else None
    feed = path_feed(problem) if feed is None else float(feed)
    segs, kinds, durations = [], [], []
    first_path = None
    prev_end = None
    for i, ps in enumerate(pw.pieces):
        Q = np.hstack([ps.smooth.q, ps.smooth.legs])
        if i > 0:
            r = pw.relocations[i - 1]
            Qr = r.q.copy()
            Qr[0], Qr[-1] = prev_end, Q[0]  # the pieces' own end states (IK of the same pose)
            rt = (time_optimal_path(r.sigma, Qr, vmax, amax, np.inf, dt=s.dt) if jm is None
                  else jerk_limited_path(r.sigma, Qr, vmax, amax, jm, np.inf, dt=s.dt))
            if not rt.success:
                return TimingResult(False, f"relocation at waypoint {r.waypoint}: {rt.message}", feed, first_path,
                                    None, time.perf_counter() - t0), ()
            segs.append(_as_move(rt, vmax, amax, jmax))
            kinds.append(SegmentKind.RELOCATION)
            durations.append(rt.duration)
        a, b = ps.piece.first, ps.piece.last + 1
        parts = time_stretches(sigma[a:b], Q, stretches(ps.problem), vmax, amax, jm, feed, s.dt)
        if not parts[-1].success:
            return TimingResult(False, f"piece {a}-{b - 1}: time parameterisation failed: {parts[-1].message}",
                                feed, first_path, None, time.perf_counter() - t0), ()
        first_path = first_path or parts[0]
        segs += parts
        kinds += [SegmentKind.PATH] * len(parts)
        prev_end = Q[-1]
    start = s.start if s.start is not None else robot.home
    end = s.end if s.end is not None else robot.home
    if s.approach and start is not None:
        segs.insert(0, point_to_point(np.asarray(start, float), segs[0].q[0], vmax, amax, jmax, dt=s.dt))
        kinds.insert(0, SegmentKind.APPROACH)
    if s.approach and end is not None:
        segs.append(point_to_point(prev_end, np.asarray(end, float), vmax, amax, jmax, dt=s.dt))
        kinds.append(SegmentKind.RETREAT)
    for g in segs:
        if not g.success:
            return TimingResult(False, f"joint-space move failed: {g.message}", feed, first_path, None,
                                time.perf_counter() - t0), ()
    traj = concatenate(segs, kinds, joint_names=robot.full_joint_names)
    msg = f"{len(pw.pieces)} path piece(s), {len(pw.relocations)} relocation(s)"
    return TimingResult(True, msg, feed, first_path, traj, time.perf_counter() - t0), tuple(durations)


def index_cost(planner: Planner, problem: PlanProblem, pw: PiecewisePlan) -> IndexCost:
    """Planned index against IPOPT with every serial joint free (the carriage too) from the planned
    configuration, at each piece's anchor and on both sides of each relocation."""
    samples = []  # (global waypoint, serial joints, planned index)
    for ps in pw.pieces:
        a = ps.piece.first
        for loc in sorted({0, ps.problem.anchor, ps.problem.n_waypoints - 1}):
            samples.append((a + loc, ps.smooth.q[loc], float(ps.smooth.index[loc])))
    lo, hi = problem.robot.lower, problem.robot.upper
    wps, planned, unlocked = [], [], []
    for k, q, ix in samples:
        r = planner.nlp.solve(q, problem.positions[k], problem.rotations[k], lo, hi)
        wps.append(k)
        planned.append(ix)
        unlocked.append(max(float(r.index), ix) if r.success else ix)
    ratio = np.array(planned) / np.array(unlocked)
    return IndexCost(tuple(wps), tuple(planned), tuple(unlocked), float(ratio.min()), float(ratio.mean()))


def carriage_result(problem: PlanProblem, pw: PiecewisePlan, durations: tuple, cost: IndexCost | None,
                    time_s: float) -> CarriageResult:
    """The report of the pieces and relocations (planner.result.CarriageResult)."""
    joint = pw.joint
    pieces = tuple(CarriagePiece(ps.piece.first, ps.piece.last, float(ps.anchor.best.q[joint]),
                                 (ps.piece.lo, ps.piece.hi), ps.piece.first + ps.problem.anchor,
                                 float(np.min(ps.smooth.index)), float(np.mean(ps.smooth.index)))
                   for ps in pw.pieces) if pw.success else ()
    relocs = tuple(Relocation(r.waypoint, r.position_from, r.position_to, float(d), r.n_via)
                   for r, d in zip(pw.relocations, durations))
    return CarriageResult(pw.success, pw.message, problem.robot.joint_names[joint], pw.reach.lo, pw.reach.hi,
                          pw.margin, pieces, relocs, cost, time_s)


def unreachable_everywhere(problem: PlanProblem, reach: ReachResult) -> SweepResult:
    """The sweep-shaped failure for waypoints that no carriage position reaches."""
    bad = reach.unreachable
    unr = tuple(Unreachable(int(k), f"pose x={problem.positions[k][0]:.4f} y={problem.positions[k][1]:.4f} "
                                    f"z={problem.positions[k][2]:.4f} m is reached by no position of the carriage "
                                    f"{problem.robot.joint_names[reach.joint]} (legs within their strokes and the "
                                    f"singularity margin)") for k in bad[:5])
    return SweepResult(False, reach.message, None, None, None, (), unr, 0, 0, reach.time_s)


__all__ = ["carriage_joint", "plan_pieces", "combine", "time_pieces", "index_cost", "carriage_result",
           "unreachable_everywhere", "PiecewisePlan", "PieceStages", "RelocationPath"]
