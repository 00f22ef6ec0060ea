"""Stage 2: the sweep -- resolve the redundant joints waypoint by waypoint from the anchor.

The locked joints (the carriage l1: the thesis locks the track while machining because it is not
accurate enough) stay at their anchor value. Each waypoint's NLP is warm-started from its
neighbour within a per-waypoint change bound: a verified Newton continuation step first, IPOPT
when it does not verify, differential evolution as the fallback when the NLP fails or loses too
much index. The two directions from the anchor are independent (optionally two threads).
"""
from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from collections.abc import Callable, Mapping

import numpy as np

from dynamics import interrupt
from dynamics.errors import Cancelled
from planner.evaluator import IndexEvaluator
from planner.global_search import global_search
from planner.nlp import NLPRefiner
from planner.pose import Method, PoseResult
from planner.result import AnchorResult, SweepResult, Unreachable, WaypointStatus
from planner.stages.problem import PlanProblem
from planner.stages.timelaw import path_parameter
from planner.warm import Planner

Progress = Callable[[str, int, int], None]
log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class SweepContext:
    """What every step of the sweep needs (replaces a long argument list)."""

    planner: Planner
    problem: PlanProblem
    anchor: PoseResult
    lower: np.ndarray  # (n,) joint bounds with the locked joints fixed at the anchor
    upper: np.ndarray
    fixed: Mapping[int, float]  # locked joint index -> value (for the DE fallback)
    # True: a waypoint that the step window cannot serve ends the sweep at once (no global search
    # over the free joints' full ranges): the plan then decides with the carriage's reach
    fail_fast: bool = False

    @classmethod
    def create(cls, planner: Planner, problem: PlanProblem, anchor: AnchorResult,
               fail_fast: bool = False) -> SweepContext:
        best = anchor.best
        lo, hi = problem.lower.copy(), problem.upper.copy()
        for k in problem.locked:
            lo[k] = hi[k] = best.q[k]
        return cls(planner, problem, best, lo, hi, {j: float(best.q[j]) for j in problem.locked}, fail_fast)


@dataclass(frozen=True, eq=False)
class _DirectionResult:
    entries: tuple  # (waypoint, PoseResult, Method)
    nit: int
    n_fallback: int
    unreachable: tuple
    jumps: tuple = ()  # waypoints resolved only by the global search (a change beyond the step window)
    gaps: tuple = ()  # (k0, k1): waypoints strictly between two strided NLP results, still to resolve


def sweep(ctx: SweepContext, anchor: AnchorResult, progress: Progress | None = None,
          cancel: Callable[[], bool] | None = None) -> SweepResult:
    """Resolve every waypoint; returns the joints, their exact index and the per-waypoint status."""
    t0 = time.perf_counter()
    problem, planner = ctx.problem, ctx.planner
    N, ka, s = problem.n_waypoints, problem.anchor, problem.settings
    P, R = problem.positions, problem.rotations
    lock = threading.Lock()
    counter = [1]

    def tick():
        with lock:
            counter[0] += 1
            if progress is not None:
                progress("waypoints", counter[0], N)
        if cancel is not None and cancel():
            raise Cancelled("planning cancelled")

    # The two directions are independent; with threads = 2 each runs in its own thread with its
    # own solver (CasADi/IPOPT release the GIL; worth it when IPOPT dominates, not for the
    # Newton continuation, which is mostly Python).
    sw = planner.sweepers(s.threads)
    jobs = [(1, sw[0]), (-1, sw[1])]
    stride = sweep_stride(problem)
    cancel_test = interrupt.cancel_test()  # the job's cancel test, also in the second direction's thread

    def run(job: tuple) -> _DirectionResult:
        d, (ev, nlp) = job
        with interrupt.cancellable(cancel_test):
            return _fill_gaps(ctx, _sweep_direction(ctx, d, ev, nlp, tick, stride=stride), d, ev, nlp)

    if ctx.fail_fast:
        # the strided passes first, one direction after the other: a waypoint the step window
        # cannot serve ends the sweep before the gaps (or the other direction) are resolved, work
        # the plan would discard (it then solves the carriage's reach)
        outs = []
        for d, (ev, nlp) in jobs:
            outs.append(_sweep_direction(ctx, d, ev, nlp, tick, stride=stride))
            if outs[-1].unreachable:
                break
        if not any(o.unreachable for o in outs):
            outs = [_fill_gaps(ctx, o, d, ev, nlp) for o, (d, (ev, nlp)) in zip(outs, jobs)]
    elif s.threads > 1:
        with ThreadPoolExecutor(max_workers=2) as pool:
            outs = list(pool.map(run, jobs))
    else:
        outs = [run(job) for job in jobs]
    nit = sum(o.nit for o in outs)
    n_fb = sum(o.n_fallback for o in outs)
    unreachable = tuple(u for o in outs for u in o.unreachable)
    jumps = tuple(sorted(j for o in outs for j in o.jumps))
    if unreachable:
        msg = "; ".join(f"waypoint {u.waypoint}: {u.reason}" for u in unreachable)
        return SweepResult(False, msg, None, None, None, (), unreachable, nit, n_fb, time.perf_counter() - t0,
                           jumps=jumps)

    results: list = [None] * N
    methods: list = [None] * N
    results[ka] = ctx.anchor
    methods[ka] = Method.DE_NLP if ctx.anchor is anchor.nlp else Method.DE
    for o in outs:
        for k, r, m in o.entries:
            results[k], methods[k] = r, m
    q_res = np.array([r.q for r in results])
    # exact index of the resolved joints (the sweep kept the NLP's own value away from the anchor)
    idx_res, _, _, _ = planner.ev(q_res, P, R)
    # baseline: redundant joints frozen at the anchor solution (NaN where that is unreachable)
    n = problem.robot.n_serial
    idx_fix, _, viol_fix, _ = planner.ev(np.broadcast_to(ctx.anchor.q, (N, n)), P, R)
    idx_fix = np.where(viol_fix <= 1e-6, idx_fix, np.nan)  # 1 um: as the NLP's own feasibility
    an = anchor.nlp
    status = []
    for k, (r, m) in enumerate(zip(results, methods)):
        if k == ka:
            status.append(WaypointStatus(m, an.status if an is not None else r.status,
                                         an.nit if an is not None else 0, float(idx_res[k])))
        else:
            status.append(WaypointStatus(m, r.status or r.message, r.nit, float(idx_res[k]), jump=k in jumps))
    msg = f"{N} waypoints resolved" + (f"; {len(jumps)} only by the global search (waypoints "
                                       f"{', '.join(map(str, jumps))})" if jumps else "")
    return SweepResult(True, msg, q_res, idx_res, idx_fix, tuple(status), (), nit, n_fb,
                       time.perf_counter() - t0, jumps=jumps)


def _sweep_direction(ctx: SweepContext, direction: int, ev: IndexEvaluator, nlp: NLPRefiner,
                     tick: Callable[[], None], stride: int = 1, start: tuple | None = None,
                     stop: int | None = None) -> _DirectionResult:
    """Resolve waypoints ka+direction, ka+2 direction, ... warm-starting each from its neighbour.

    With ``stride`` > 1, once the frozen anchor joints are no longer competitive, only every
    stride-th waypoint is resolved here (the window scaled by the gap) and the gaps between two
    plain NLP results are returned for :func:`_fill_gaps`; a strided step that needs more than
    the NLP (a DE fallback, a jump) is redone waypoint by waypoint. ``start`` = (k, prev) and
    ``stop`` resolve waypoints k, k+direction, ... before ``stop`` from ``prev`` only (a gap
    redone waypoint by waypoint).
    """
    problem, anchor = ctx.problem, ctx.anchor
    s = problem.settings
    P, R, N = problem.positions, problem.rotations, problem.n_waypoints
    step = problem.step
    entries, unreachable, jumps, gaps = [], [], [], []
    nit, n_fb = 0, 0
    prev, prev2 = anchor, None
    near_anchor = True  # the frozen anchor joints are within 0.1 % of the plan's index
    k = problem.anchor + direction
    if start is not None:
        (k, prev), near_anchor = start, False
    end = (N - 1 if direction > 0 else 0) if stop is None else stop - direction
    gap_prev = gap_prev2 = 1
    prev3 = None
    seq_until = None  # waypoints to take one by one after a strided step needed more than the NLP
    while 0 <= k < N and (stop is None or k != stop):
        # the strided waypoint (never past the end), with the window and the predictor scaled
        gap = 1
        if stride > 1 and not near_anchor and (seq_until is None or (k - seq_until) * direction > 0):
            k_next = k - direction + direction * stride
            k_next = min(k_next, end) if direction > 0 else max(k_next, end)
            gap = abs(k_next - (k - direction))
            k = k_next
        wlo = np.maximum(ctx.lower, prev.q - step * gap)
        whi = np.minimum(ctx.upper, prev.q + step * gap)
        # predictor: linear extrapolation of the last two solutions (the optimum is smooth in s)
        same = prev2 is not None and gap == gap_prev
        guess = 2.0 * prev.q - prev2.q if same else prev.q
        r = None
        if prev.warm is not None:
            # strided steps extrapolate quadratically from three equally spaced solutions
            quad = same and gap > 1 and prev3 is not None and gap_prev2 == gap and prev3.warm is not None
            r = nlp.solve_continuation(prev.warm, prev2.warm if same else None, P[k], R[k], wlo, whi,
                                       prev2_warm=prev3.warm if quad else None)
        if r is None:
            log.debug("waypoint %d: Newton step did not verify; warm IPOPT", k)
            # failing fast, a waypoint the warm solve cannot serve goes to the global search in the
            # window at once (a cold IPOPT there runs to its iteration limit at an infeasible pose;
            # a false stop only makes the plan solve the carriage's reach)
            r = nlp.solve(guess, P[k], R[k], wlo, whi, warm=prev.warm, exact=False, retry_cold=not ctx.fail_fast)
        nit += r.nit
        method = Method.NLP
        # Exact index of the NLP's joints and of the frozen anchor joints (one batched call)
        # while the anchor joints are competitive (near the anchor) or the NLP gave no index;
        # further away the NLP's own index (accurate to ~1e-7) is kept.
        near = near_anchor or not np.isfinite(r.index)
        if near:
            ci, cl, cv, _ = ev(np.stack([r.q, anchor.q]), P[k], R[k])
            r = PoseResult(r.success and cv[0] <= 1e-6 and bool(np.isfinite(ci[0])), r.message, r.q, float(ci[0]),
                           cl[0], r.method, nit=r.nit, status=r.status, warm=r.warm)
        if gap > 1 and (not r.success or r.index < (1.0 - s.fallback_drop) * prev.index):
            # redo this stretch waypoint by waypoint with the full logic (fallbacks, jumps)
            k = k - direction * (gap - 1)
            seq_until = k + direction * (stride - 1)
            gap_prev = gap_prev2 = 1
            prev2 = prev3 = None  # their spacing is the stride's, not the next step's
            continue
        if not r.success or r.index < (1.0 - s.fallback_drop) * prev.index:
            n_fb += 1
            log.info("waypoint %d: NLP %s (index %.6g vs neighbour %.6g); DE fallback", k,
                     "failed" if not r.success else "lost index", r.index, prev.index)
            d = global_search(ev, P[k], R[k], wlo, whi, seed=s.seed + k, popsize=s.fallback_popsize,
                              fixed=dict(ctx.fixed))
            cands = [c for c in (r, d) if c.success]
            if d.success:
                r2 = nlp.solve(d.q, P[k], R[k], wlo, whi)
                nit += r2.nit
                if r2.success:
                    cands.append(r2)
            if not cands and ctx.fail_fast:
                unreachable.append(Unreachable(k, "no feasible configuration within the step window with the "
                                                  "locked joints at the anchor's values"))
                break
            if not cands:
                # the step window may be what fails (the optimum can move faster than the bound
                # near a stroke limit): only a global search over the free joints' full ranges
                # decides that the pose is unreachable
                g = _global_step(ctx, ev, nlp, k, prev)
                nit += g.nit
                if g.best is None:
                    unreachable.append(Unreachable(k, _unreachable_reason(ctx, P[k], R[k], g.de)))
                    break
                r, method = g.best, g.method
                jumps.append(k)
                log.info("waypoint %d: resolved only by the global search (change %s beyond the step window)",
                         k, np.round(r.q - prev.q, 6).tolist())
                entries.append((k, r, method))
                prev3, prev2, prev = None, None, r  # the extrapolation across the jump would be meaningless
                near_anchor = False
                tick()
                k += direction
                continue
            best = max(cands, key=lambda c: c.index)
            method = Method.NLP if best is r else (Method.DE if best is d else Method.DE_NLP)
            r = best
        # The frozen anchor joints are always a candidate when they fit the step window: the
        # plan is then never worse than not moving the redundant joints (a loose NLP tolerance
        # or a local optimum could otherwise leave it slightly below near the anchor).
        if near and np.all(anchor.q >= wlo) and np.all(anchor.q <= whi):
            fi, fl, fv = ci[1:], cl[1:], cv[1:]
            near_anchor = bool(fv[0] <= 1e-6 and fi[0] > (1.0 - 1e-3) * r.index)
            if fv[0] <= 1e-6 and fi[0] > r.index:
                r2 = nlp.solve(anchor.q, P[k], R[k], wlo, whi)
                nit += r2.nit
                if r2.success and r2.index >= fi[0]:
                    r, method = r2, Method.NLP
                else:
                    r = PoseResult(True, "frozen anchor joints", anchor.q.copy(), float(fi[0]), fl[0], Method.FIXED,
                                   warm=r.warm)
                    method = Method.FIXED
        entries.append((k, r, method))
        if gap > 1:
            gaps.append((k - direction * gap, k))
        prev3, prev2, prev = prev2, prev, r
        gap_prev2, gap_prev = gap_prev, gap
        for _ in range(gap):
            tick()
        k += direction
    return _DirectionResult(tuple(entries), nit, n_fb, tuple(unreachable), tuple(jumps), tuple(gaps))


def sweep_stride(problem: PlanProblem) -> int:
    """Waypoints per strided step of the sweep: PlanSettings.sweep_stride [m of path parameter]
    over the mean waypoint spacing (1: every waypoint one by one)."""
    N, length = problem.n_waypoints, problem.settings.sweep_stride
    if length <= 0 or N < 3:
        return 1
    sigma = path_parameter(problem.path, problem.settings.angle_length)
    mean = sigma[-1] / (N - 1)
    return max(1, int(round(length / mean))) if mean > 0 else 1


def _fill_gaps(ctx: SweepContext, out: _DirectionResult, direction: int, ev: IndexEvaluator,
               nlp: NLPRefiner) -> _DirectionResult:
    """Resolve the waypoints inside the strided gaps: one batched Newton step
    (:meth:`planner.nlp.NLPRefiner.continuation_batch`) from the primal-dual points interpolated
    linearly between the gap's two ends, for all gaps that share an active set; a gap where a
    waypoint does not verify or loses more than the fallback drop against the gap's start is
    redone waypoint by waypoint (:func:`_sweep_direction` from the start of the gap)."""
    if not out.gaps:
        return out
    problem = ctx.problem
    P, R, step, drop = problem.positions, problem.rotations, problem.step, problem.settings.fallback_drop
    by_k = {k: r for k, r, _ in out.entries}
    by_k[problem.anchor] = ctx.anchor
    groups: dict = {}
    sets: dict = {}  # waypoint -> active set of its solution (each gap end is shared by two gaps)

    def active(k: int) -> tuple:
        a = sets.get(k)
        if a is None:
            a = sets[k] = nlp.active_set(by_k[k].warm)
        return a

    for k0, k1 in out.gaps:
        w0, w1 = by_k[k0].warm, by_k[k1].warm
        same = w0 is not None and w1 is not None and active(k0) == active(k1)
        key = active(k0) if same else ("redo", k0)
        groups.setdefault(key, []).append((k0, k1))
    entries, redo = list(out.entries), []
    nit, n_fb, jumps, unreachable = out.nit, out.n_fallback, list(out.jumps), list(out.unreachable)
    for key, gaps in groups.items():
        interrupt.check()  # a batched Newton step per active set: cancellation between them
        if key[0] == "redo":
            redo += gaps
            continue
        rows, jl, x0, l0 = [], [], [], []
        for k0, k1 in gaps:
            w0, w1 = by_k[k0].warm, by_k[k1].warm
            j = np.arange(k0 + direction, k1, direction)
            f = ((j - k0) / (k1 - k0))[:, None]  # the same divisions and products as one waypoint at a time
            x0.append((1.0 - f) * w0.x + f * w1.x)
            l0.append((1.0 - f) * w0.lam_g + f * w1.lam_g)
            jl.append(j)
            rows += [(jj, k0, k1) for jj in j.tolist()]
        js, x0 = np.concatenate(jl), np.concatenate(x0)
        q = x0[:, : problem.robot.n_serial]
        ok, res = nlp.continuation_batch(x0, np.concatenate(l0), by_k[gaps[0][0]].warm, P[js], R[js],
                                         np.maximum(ctx.lower, q - step), np.minimum(ctx.upper, q + step))
        bad = set()
        for (_, k0, k1), r in zip(rows, res):
            if r is None or not r.index >= (1.0 - drop) * by_k[k0].index:
                bad.add((k0, k1))
        for (j, k0, k1), r in zip(rows, res):
            if (k0, k1) not in bad:
                entries.append((j, r, Method.NLP))
                nit += r.nit
        redo += sorted(bad)
    for k0, k1 in redo:
        interrupt.check()
        log.debug("waypoints %d..%d: the batched Newton step did not verify; one by one", k0 + direction,
                  k1 - direction)
        o = _sweep_direction(ctx, direction, ev, nlp, lambda: None, start=(k0 + direction, by_k[k0]), stop=k1)
        entries += list(o.entries)
        nit, n_fb = nit + o.nit, n_fb + o.n_fallback
        jumps += list(o.jumps)
        unreachable += list(o.unreachable)
    return _DirectionResult(tuple(entries), nit, n_fb, tuple(unreachable), tuple(jumps))


@dataclass(frozen=True, eq=False)
class _GlobalStep:
    best: PoseResult | None  # None: no feasible configuration anywhere in the free joints' ranges
    method: Method
    de: PoseResult
    nit: int


def _global_step(ctx: SweepContext, ev: IndexEvaluator, nlp: NLPRefiner, k: int, prev: PoseResult) -> _GlobalStep:
    """Waypoint k over the FULL ranges of the free joints (locked joints fixed): IPOPT from the
    neighbour's joints, then differential evolution (seeded) refined by IPOPT; the stiffest wins."""
    problem = ctx.problem
    s = problem.settings
    p, R = problem.positions[k], problem.rotations[k]
    lo, hi = ctx.lower, ctx.upper
    cands, nit = [], 0
    local = nlp.solve(prev.q, p, R, lo, hi)
    nit += local.nit
    if local.success:
        cands.append((local, Method.NLP))
    d = global_search(ev, p, R, lo, hi, seed=s.seed + k, fixed=dict(ctx.fixed))
    if d.success:
        cands.append((d, Method.DE))
        r2 = nlp.solve(d.q, p, R, lo, hi)
        nit += r2.nit
        if r2.success:
            cands.append((r2, Method.DE_NLP))
    if not cands:
        return _GlobalStep(None, Method.DE, d, nit)
    best, method = max(cands, key=lambda c: c[0].index)
    return _GlobalStep(best, method, d, nit)


def _unreachable_reason(ctx: SweepContext, p, R, de: PoseResult) -> str:
    planner = ctx.planner
    res = planner.kin.inverse(de.q[None], p, R, margin=planner.ev.margin)
    why = res.reasons[0] or de.message
    return (f"pose x={p[0]:.4f} y={p[1]:.4f} z={p[2]:.4f} m cannot be reached with the locked joints "
            f"(a global search over the free joints' full ranges found no feasible configuration); "
            f"best candidate: {why}")
