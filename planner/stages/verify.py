"""Stage 5: the library's own check of what goes to the machine (planner.verify).

Every sample of the timed trajectory is checked against the joint ranges and leg strokes, and by
finite differences against the velocity, acceleration and jerk limits; on the path the tool
speed from forward kinematics (serial FK + Newton Stewart FK of the sampled legs) is checked
against the feed. A plan that fails is not written by the use-case layer.
"""
from __future__ import annotations

import numpy as np

from dynamics.trajectory import SegmentKind
from planner.result import TimingResult
from planner.stages.problem import PlanProblem
from planner.stages.timelaw import path_parameter
from planner.verify import VerificationResult, verify_trajectory
from planner.warm import Planner


def tool_speed(planner: Planner, problem: PlanProblem, timing: TimingResult) -> np.ndarray:
    """(K,) tool speed [m/s] per sample from FK: |p_k - p_(k-1)| / dt on path samples, 0 elsewhere.

    The FK starts from the waypoint poses interpolated in the path parameter (a guess within a few
    micrometres); its leg residual is checked by the caller's limits indirectly (positions).
    """
    tr = timing.trajectory
    on = tr.is_kind(SegmentKind.PATH)
    speed = np.zeros(len(tr.t))
    if not on.any():
        return speed
    wp = problem.path
    sigma = path_parameter(wp, problem.settings.angle_length)
    s = tr.s[on]
    k = np.clip(np.searchsorted(sigma, s, side="right") - 1, 0, wp.n - 1)
    guess_p = np.column_stack([np.interp(s, sigma, wp.positions[:, j]) for j in range(3)])
    P, _, _ = planner.kin.tool_poses(tr.q[on], wp.rotations[k], guess_p)
    idx = np.flatnonzero(on)
    v = np.linalg.norm(np.diff(P, axis=0), axis=1) / tr.dt
    contiguous = np.diff(idx) == 1  # consecutive samples of the same path piece
    speed[idx[1:][contiguous]] = v[contiguous]
    return speed


def verify(planner: Planner, problem: PlanProblem, timing: TimingResult) -> VerificationResult:
    """Check the timed trajectory (positions, velocity, acceleration, jerk, feed)."""
    limits = problem.robot.limits()
    return verify_trajectory(timing.trajectory, limits, feed=timing.feed,
                             tool_speed=tool_speed(planner, problem, timing))
