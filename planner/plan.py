"""plan_path: the product's main job, from a tool path to a timed joint trajectory.

Pipeline (thesis section 3.3 extended with its own future work, velocity and acceleration limits):
1. discretise the tool path in SE(3) (planner.paths);
2. at the anchor waypoint (default: the middle one, as in the thesis) search the 4 redundant
   joints globally with differential evolution (thesis settings) and refine with the NLP;
3. lock the carriage l1 at the anchor value (thesis: the track is not accurate enough while
   machining) and resolve the other redundant joints waypoint by waypoint in both directions,
   each NLP warm-started from its neighbour within a per-waypoint change bound (a verified
   Newton continuation step first, IPOPT when it does not verify), with
   differential evolution as the fallback when the NLP fails or loses too much index;
4. smooth the redundant joints with a QP that loses at most a set fraction of index;
5. time the full joint path (serial joints + legs) with toppra under joint velocity and
   acceleration limits and the tool feed, and add jerk-limited ruckig moves from the start state
   to the path and from the path to the end state; sample at the control period.
"""
from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from dynamics.description import RobotDescription
from dynamics.hybrid import HybridKinematics
from dynamics.spatial import rot_cols
from dynamics.versions import package_versions
from planner.paths import ToolPath, discretise
from planner.redundancy import (IndexEvaluator, NLPRefiner, PoseResult, ResolutionSettings, global_search)
from planner.smoothing import SmoothingResult, leg_jacobian_function, smooth_path
from stiffness.model import StiffnessModel

@dataclass(frozen=True)
class PlanSettings:
    """Planner settings (SI). ``None`` start/end use the description's home state."""

    index: str = "min-eig"
    tool_load: float = 5000.0  # N along the tool axis (deflection index)
    spacing: float = 1e-3  # m between waypoints
    angle_spacing: float = float(np.radians(0.5))  # rad between waypoints
    anchor: Optional[int] = None  # waypoint index of the global search; None: the middle one
    seed: int = 0
    locked: tuple[str, ...] = ("l1",)  # joints locked at their anchor value
    step_prismatic: float = 0.01  # m: largest change of a prismatic joint between waypoints
    step_revolute: float = float(np.radians(2.0))  # rad: the same for revolute joints
    fallback_drop: float = 0.02  # DE fallback when the NLP's index is this fraction below its neighbour's
    fallback_popsize: int = 10  # scipy multiplier: 10 x 3 free joints = NP 30 (thesis, after the first point)
    smoothing: bool = True
    smoothing_loss: float = 0.01  # largest relative index loss traded for smoothness
    smoothing_length: float = 0.3  # m: cutoff wavelength of the smoothing (the QP's low-pass)
    feed: Optional[float] = None  # m/s; None: the path file's feed (its smallest value)
    angle_length: float = 0.1  # m: length that converts rotation to path parameter (pure rotations)
    dt: float = 0.002  # s control period (seed 000: 2 ms)
    start: Optional[tuple[float, ...]] = None  # full joint state (serial + legs), SI
    end: Optional[tuple[float, ...]] = None
    stroke_margin: Optional[float] = None  # m; None: the description's value
    singularity_margin: float = 0.2
    threads: int = 1  # 2: sweep the two directions from the anchor in parallel threads

    def resolution(self) -> ResolutionSettings:
        return ResolutionSettings(index=self.index, tool_load=self.tool_load, stroke_margin=self.stroke_margin,
                                  singularity_margin=self.singularity_margin)


@dataclass
class PlanResult:
    """Result of :func:`plan_path` (scipy.optimize style: success, message, counts)."""

    success: bool
    message: str
    robot: str
    settings: PlanSettings
    seed: int
    versions: dict
    path: ToolPath  # the discretised waypoints
    unreachable: list = field(default_factory=list)  # [(waypoint index, reason)]
    q: Optional[np.ndarray] = None  # (N, n) serial joints at the waypoints (after smoothing)
    legs: Optional[np.ndarray] = None  # (N, 6)
    index: Optional[np.ndarray] = None  # (N,) planned index
    index_resolved: Optional[np.ndarray] = None  # (N,) before smoothing
    index_fixed: Optional[np.ndarray] = None  # (N,) redundant joints frozen at the anchor (NaN: unreachable)
    anchor_index: int = 0
    anchor_de: Optional[PoseResult] = None
    anchor_nlp: Optional[PoseResult] = None
    waypoint_status: list = field(default_factory=list)  # per waypoint: method, status, nit, index
    smoothing: Optional[SmoothingResult] = None
    timing: object = None  # planner.timing.PathTiming
    trajectory: object = None  # planner.timing.Trajectory
    nfev: int = 0  # stiffness evaluations
    nit: int = 0  # NLP iterations in all
    n_fallback: int = 0  # waypoints that needed the DE fallback
    plan_time_s: float = 0.0
    stage_times: dict = field(default_factory=dict)

    @property
    def index_min(self) -> float:
        return float(np.min(self.index)) if self.index is not None else float("nan")

    @property
    def index_mean(self) -> float:
        return float(np.mean(self.index)) if self.index is not None else float("nan")


def path_parameter(path: ToolPath, angle_length: float) -> np.ndarray:
    """sigma [m]: cumulative sqrt(|dp|^2 + (rho dtheta)^2), >= tool arc length, strictly increasing."""
    from planner.paths import relative_angles
    dp = np.linalg.norm(np.diff(path.positions, axis=0), axis=1)
    dth = relative_angles(path.rotations[:-1], path.rotations[1:])
    return np.concatenate([[0.0], np.cumsum(np.sqrt(dp**2 + (angle_length * dth) ** 2))])


class Planner:
    """Holds the compiled model and solvers for one robot and index (reuse across paths)."""

    def __init__(self, robot: RobotDescription, index: str = "min-eig", tool_load: float = 5000.0,
                 stroke_margin: float | None = None, singularity_margin: float = 0.2):
        self.robot = robot
        self.res_settings = ResolutionSettings(index=index, tool_load=tool_load, stroke_margin=stroke_margin,
                                               singularity_margin=singularity_margin)
        self.model = StiffnessModel(robot)
        self.ev = IndexEvaluator(robot, self.res_settings, self.model)
        self.nlp = NLPRefiner(self.ev)
        self.kin = HybridKinematics(robot)
        self.legs_jac = leg_jacobian_function(robot)
        self._sweepers: list = []

    def sweepers(self, threads: int) -> list:
        """(evaluator, solver) per sweep direction: shared when serial, one each for threads."""
        if threads <= 1:
            return [(self.ev, self.nlp), (self.ev, self.nlp)]
        if not self._sweepers:
            for _ in range(2):
                e = IndexEvaluator(self.robot, self.res_settings, StiffnessModel(self.robot))
                self._sweepers.append((e, NLPRefiner(e)))
        return self._sweepers

    @property
    def nfev(self) -> int:
        return self.ev.nfev + sum(e.nfev for e, _ in self._sweepers)

    def matches(self, s: PlanSettings) -> bool:
        return self.res_settings == s.resolution()


def plan_path(path: ToolPath, robot: RobotDescription, settings: PlanSettings = PlanSettings(),
              progress: Callable[[str, int, int], None] | None = None, planner: Planner | None = None,
              discretised: bool = False) -> PlanResult:
    """Plan a stiffness-maximum, timed joint trajectory for a tool path.

    ``path`` is discretised at the settings' spacing unless ``discretised``. ``progress`` is
    called as progress(stage, done, total). Returns a PlanResult; success is False (with the
    reasons in ``unreachable``/``message``) when a waypoint cannot be reached.
    """
    t_start = time.perf_counter()
    s = settings
    prog = progress or (lambda stage, done, total: None)
    if planner is None or not planner.matches(s):
        planner = Planner(robot, s.index, s.tool_load, s.stroke_margin, s.singularity_margin)
    ev, nlp = planner.ev, planner.nlp
    nfev0 = planner.nfev
    times = {}
    wp = path if discretised else discretise(path, s.spacing, s.angle_spacing)
    N = wp.n
    P, R = wp.positions, wp.rotations
    base = PlanResult(False, "", robot.name, s, s.seed, package_versions(), wp)
    n = robot.n_serial
    lo, hi = robot.lower, robot.upper
    names = robot.joint_names
    for name in s.locked:
        if name not in names:
            raise ValueError(f"locked joint {name!r} is not a joint of {robot.name} ({', '.join(names)})")
    locked = [names.index(nm) for nm in s.locked]
    free = [k for k in range(n) if k not in locked]
    step = np.array([s.step_prismatic if j.type == "prismatic" else s.step_revolute for j in robot.serial.joints])
    ka = N // 2 if s.anchor is None else int(s.anchor)
    if not 0 <= ka < N:
        raise ValueError(f"anchor waypoint {ka} outside the path's waypoints 0..{N - 1}")
    base.anchor_index = ka

    # 2. anchor: global search over all redundant joints, then the NLP
    t0 = time.perf_counter()
    prog("anchor", 0, 1)
    de = global_search(ev, P[ka], R[ka], lo, hi, seed=s.seed)
    base.anchor_de = de
    if not de.success:
        base.unreachable = [(ka, de.message)]
        base.message = f"anchor waypoint {ka} unreachable: {de.message}"
        return _finish(base, t_start, planner, nfev0, times)
    an = nlp.solve(de.q, P[ka], R[ka], lo, hi)
    base.anchor_nlp = an
    anchor = an if (an.success and an.index >= de.index) else de
    prog("anchor", 1, 1)
    times["anchor_s"] = time.perf_counter() - t0

    # 3. sweep both directions with the locked joints fixed
    t0 = time.perf_counter()
    lo_l, hi_l = lo.copy(), hi.copy()
    for k in locked:
        lo_l[k] = hi_l[k] = anchor.q[k]
    results: list[Optional[PoseResult]] = [None] * N
    results[ka] = anchor
    status = [None] * N
    status[ka] = {"method": "de+nlp" if anchor is an else "de", "status": an.status, "nit": an.nit,
                  "index": anchor.index}
    lock = threading.Lock()
    counter = [1]

    def tick():
        with lock:
            counter[0] += 1
            prog("waypoints", counter[0], N)

    fixed = {j: anchor.q[j] for j in locked}
    # The two directions are independent; with threads = 2 each runs in its own thread with its
    # own solver (CasADi/IPOPT release the GIL; worth it when IPOPT dominates, not for the
    # Newton continuation, which is mostly Python).
    sw = planner.sweepers(s.threads)
    jobs = [(1, sw[0]), (-1, sw[1])]
    run = lambda job: _sweep(job[0], job[1], anchor, ka, N, P, R, lo_l, hi_l, step, fixed,  # noqa: E731
                             s, results, status, tick, planner)
    if s.threads > 1:
        with ThreadPoolExecutor(max_workers=2) as pool:
            outs = list(pool.map(run, jobs))
    else:
        outs = [run(job) for job in jobs]
    nit = an.nit + sum(o[0] for o in outs)
    n_fb = sum(o[1] for o in outs)
    unreachable = [u for o in outs for u in o[2]]
    times["sweep_s"] = time.perf_counter() - t0
    base.nit, base.n_fallback, base.waypoint_status = nit, n_fb, status
    if unreachable:
        base.unreachable = unreachable
        base.message = "; ".join(f"waypoint {k}: {why}" for k, why in unreachable)
        return _finish(base, t_start, planner, nfev0, times)

    q_res = np.array([r.q for r in results])
    Rc = rot_cols(R)

    def evaluate(q):
        idx, legs, _, _ = ev(q, P, R)
        return idx, legs

    # exact index of the resolved joints (the sweep kept the NLP's own value away from the anchor)
    idx_res, _ = evaluate(q_res)
    for k, st in enumerate(status):
        st["index"] = float(idx_res[k])

    # baseline: redundant joints frozen at the anchor solution (NaN where that is unreachable)
    idx_fix, _, viol_fix, _ = ev(np.broadcast_to(anchor.q, (N, n)), P, R)
    idx_fix = np.where(viol_fix <= 1e-6, idx_fix, np.nan)  # 1 um: as the NLP's own feasibility

    # 4. smoothing QP
    t0 = time.perf_counter()
    prog("smoothing", 0, 1)
    floor = np.fmax((1.0 - s.smoothing_loss) * idx_res, np.nan_to_num(idx_fix, nan=-np.inf))
    floor = np.minimum(floor, idx_res)
    if s.smoothing:
        # deviations of wavelength lambda (in waypoints) cost mu |dz|^2 against (2 pi / lambda)^4 |dz|^2
        # of roughness, so mu = (2 pi h / L)^4 passes wavelengths longer than L (h: mean spacing)
        h = float(wp.s[-1] / max(N - 1, 1)) if wp.s[-1] > 0 else s.spacing
        mu0 = (2.0 * np.pi * h / s.smoothing_length) ** 4
        sm = smooth_path(q_res, idx_res, free, lo, hi, step, planner.legs_jac, ev.leg_lo, ev.leg_hi, P, Rc,
                         evaluate, max_loss=s.smoothing_loss, floor=floor, mu0=mu0)
        q_fin = sm.q
        base.smoothing = sm
    else:
        q_fin = q_res
    idx_fin, legs_fin = evaluate(q_fin)
    prog("smoothing", 1, 1)
    times["smoothing_s"] = time.perf_counter() - t0

    base.q, base.legs, base.index = q_fin, legs_fin, idx_fin
    base.index_resolved, base.index_fixed = idx_res, idx_fix

    # 5. time law
    t0 = time.perf_counter()
    prog("timing", 0, 1)
    _time_law(base, robot, s, planner)
    prog("timing", 1, 1)
    times["timing_s"] = time.perf_counter() - t0
    return _finish(base, t_start, planner, nfev0, times)


def _sweep(direction, sw, anchor, ka, N, P, R, lo_l, hi_l, step, fixed, s, results, status, tick, planner):
    """Resolve waypoints ka+direction, ka+2 direction, ... warm-starting each from its neighbour.

    ``sw`` = (IndexEvaluator, NLPRefiner) owned by this direction. Writes into ``results`` and
    ``status`` (disjoint index ranges per direction); returns (nit, n_fallback, unreachable).
    """
    ev, nlp = sw
    nit, n_fb, unreachable = 0, 0, []
    prev, prev2 = anchor, None
    near_anchor = True  # the frozen anchor joints are within 0.1 % of the plan's index
    k = ka + direction
    while 0 <= k < N:
        wlo = np.maximum(lo_l, prev.q - step)
        whi = np.minimum(hi_l, prev.q + step)
        # predictor: linear extrapolation of the last two solutions (the optimum is smooth in s)
        guess = prev.q if prev2 is None else 2.0 * prev.q - prev2.q
        r = None
        if prev.warm is not None:
            r = nlp.solve_continuation(prev.warm, prev2.warm if prev2 is not None else None, P[k], R[k], wlo, whi)
        if r is None:
            r = nlp.solve(guess, P[k], R[k], wlo, whi, warm=prev.warm, exact=False)
        nit += r.nit
        method = "nlp"
        # Exact index of the NLP's joints and of the frozen anchor joints (one batched call)
        # while the anchor joints are competitive (near the anchor) or the NLP gave no index;
        # further away the NLP's own index (accurate to ~1e-7) is kept.
        near = near_anchor or not np.isfinite(r.index)
        if near:
            ci, cl, cv, _ = ev(np.stack([r.q, anchor.q]), P[k], R[k])
            r = PoseResult(r.success and cv[0] <= 1e-6 and bool(np.isfinite(ci[0])), r.message, r.q, float(ci[0]),
                           cl[0], r.method, nit=r.nit, status=r.status, warm=r.warm)
        if not r.success or r.index < (1.0 - s.fallback_drop) * prev.index:
            n_fb += 1
            d = global_search(ev, P[k], R[k], wlo, whi, seed=s.seed + k, popsize=s.fallback_popsize, fixed=fixed)
            cands = [c for c in (r, d) if c.success]
            if d.success:
                r2 = nlp.solve(d.q, P[k], R[k], wlo, whi)
                nit += r2.nit
                if r2.success:
                    cands.append(r2)
            if not cands:
                unreachable.append((k, _unreachable_reason(planner, P[k], R[k], d)))
                break
            best = max(cands, key=lambda c: c.index)
            method = "nlp" if best is r else ("de" if best is d else "de+nlp")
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
                    r, method = r2, "nlp"
                else:
                    r = PoseResult(True, "frozen anchor joints", anchor.q.copy(), float(fi[0]), fl[0], "fixed",
                                   warm=r.warm)
                    method = "fixed"
        results[k] = r
        status[k] = {"method": method, "status": r.status or r.message, "nit": r.nit, "index": r.index}
        prev2, prev = prev, r
        tick()
        k += direction
    return nit, n_fb, unreachable


def _unreachable_reason(planner: Planner, p, R, de: PoseResult) -> str:
    res = planner.kin.inverse(de.q[None], p, R, margin=planner.ev.margin)
    why = res.reasons[0] or de.message
    return (f"pose x={p[0]:.4f} y={p[1]:.4f} z={p[2]:.4f} m cannot be reached with the locked joints "
            f"within the per-waypoint change bound; best candidate: {why}")


def _time_law(res: PlanResult, robot: RobotDescription, s: PlanSettings, planner: Planner) -> None:
    from planner.timing import concatenate, point_to_point, time_parameterise_path
    wp = res.path
    Q = np.hstack([res.q, res.legs])  # (N, n + 6)
    sigma = path_parameter(wp, s.angle_length)
    vmax, amax, jmax = robot.motion_limits()
    if s.feed is not None:
        feed = s.feed
    elif wp.feed is not None:
        feed = float(np.min(wp.feed))
    else:
        raise ValueError("the path has no feed and no feed was given")
    pt = time_parameterise_path(sigma, Q, vmax, amax, feed, dt=s.dt)
    res.timing = pt
    if not pt.success:
        res.message = f"time parameterisation failed: {pt.message}"
        return
    start = s.start if s.start is not None else robot.home
    end = s.end if s.end is not None else robot.home
    segs = []
    if start is not None:
        segs.append(point_to_point(np.asarray(start, float), Q[0], vmax, amax, jmax, dt=s.dt))
    segs.append(pt)
    if end is not None:
        segs.append(point_to_point(Q[-1], np.asarray(end, float), vmax, amax, jmax, dt=s.dt))
    for g in segs:
        if not g.success:
            res.message = f"joint-space move failed: {g.message}"
            return
    res.trajectory = concatenate(segs)


def _finish(res: PlanResult, t_start, planner, nfev0, times) -> PlanResult:
    res.nfev = planner.nfev - nfev0
    res.plan_time_s = time.perf_counter() - t_start
    res.stage_times = times
    if not res.unreachable and res.trajectory is not None and not res.message:
        res.success = True
        res.message = (f"planned {res.path.n} waypoints; index min {res.index_min:.6g}, mean {res.index_mean:.6g}; "
                       f"{res.n_fallback} DE fallback(s)")
    return res
