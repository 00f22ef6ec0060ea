"""Stage 3: smoothing of the redundant joints within a bounded index loss (planner.smoothing)."""
from __future__ import annotations

import time

import numpy as np

from dynamics.spatial import rot_cols
from planner.result import SmoothResult, SweepResult
from planner.smoothing import smooth_path
from planner.spline_bounds import bounded_stretches
from planner.stages.timelaw import path_parameter, stretches
from planner.stages.problem import PlanProblem
from planner.warm import Planner


def smooth(planner: Planner, problem: PlanProblem, sw: SweepResult) -> SmoothResult:
    """Smooth the free joints of the sweep's result (or keep them when smoothing is off).

    The smallest index allowed at a waypoint is (1 - smoothing_loss) of its resolved index, and
    never below the frozen-anchor index (the plan then stays at least as stiff as not moving).
    Last, the joints are moved inward where the time law's spline through them would cross a
    joint bound between waypoints (planner.spline_bounds.keep_within_bounds).
    """
    t0 = time.perf_counter()
    s = problem.settings
    ev = planner.ev
    P, R = problem.positions, problem.rotations

    def evaluate(q):
        idx, legs, _, _ = ev(q, P, R)
        return idx, legs

    idx_res = sw.index
    floor = np.fmax((1.0 - s.smoothing_loss) * idx_res, np.nan_to_num(sw.index_frozen, nan=-np.inf))
    floor = np.minimum(floor, idx_res)
    sm = None
    q_fin = sw.q
    if s.smoothing:
        # deviations of wavelength lambda (in waypoints) cost mu |dz|^2 against (2 pi / lambda)^4 |dz|^2
        # of roughness, so mu = (2 pi h / L)^4 passes wavelengths longer than L (h: mean spacing)
        N = problem.n_waypoints
        wp = problem.path
        h = float(wp.s[-1] / max(N - 1, 1)) if wp.s[-1] > 0 else s.spacing
        mu0 = (2.0 * np.pi * h / s.smoothing_length) ** 4
        sm = smooth_path(sw.q, idx_res, list(problem.free), problem.lower, problem.upper, problem.step,
                         planner.legs_jac, ev.leg_lo, ev.leg_hi, P, rot_cols(R), evaluate,
                         max_loss=s.smoothing_loss, floor=floor, mu0=mu0)
        q_fin = sm.q
    # the time law follows the cubic spline through these joints: moved inward where it would cross
    # a joint bound between waypoints (planner.spline_bounds); the legs follow by inverse kinematics
    bounded = bounded_stretches(path_parameter(problem.path, s.angle_length), q_fin, stretches(problem),
                                problem.robot.lower, problem.robot.upper)
    idx_fin, legs_fin = evaluate(bounded.y)
    return SmoothResult(q=bounded.y, index=idx_fin, legs=legs_fin, smoothing=sm, time_s=time.perf_counter() - t0,
                        bounds=bounded)
