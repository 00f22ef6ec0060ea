"""Estimates for a dry run (``stiffplan plan --dry-run``): the approach and retreat moves' durations
without planning.

The first and last path configurations are known only after the anchor's global search; here they
are estimated by kinematics alone (:func:`configuration_estimate`): the serial joints that carry the
platform, legs at the start state's lengths, to the path's end point with the least joint motion in
time units (least-norm Gauss-Newton steps on the tool position), then the legs by the hybrid IK at the path
pose. Each move's duration is the time-optimal rest-to-rest jerk-limited time of the slowest joint
(:func:`rest_to_rest_time`), which is what a time-synchronised Ruckig move between the two
configurations lasts (checked against planner.timing.point_to_point in tests/test_cli_estimate.py).
"""
from __future__ import annotations

import math

import numpy as np

from dynamics.description import RobotDescription


REACHED_TOL = 1e-3  # m: an estimated configuration's tool within this of the path end counts as reached


def rest_to_rest_time(distance: float, v_max: float, a_max: float, j_max: float) -> float:
    """Least time [s] of a rest-to-rest move over ``distance`` [m or rad] under velocity, acceleration
    and jerk limits (the 7-phase jerk-limited profile, e.g. Biagiotti and Melchiorri 2008, sec. 3.4).

    The move from rest to a peak speed v and back is symmetric; reaching v takes t1 = v/a + a/j when
    the acceleration limit is reached (v >= a^2/j), else t1 = 2 sqrt(v/j), and covers v t1 / 2 each
    way. At v = v_max: D_v = v_max t1; a longer distance cruises the rest at v_max
    (T = 2 t1 + (D - D_v)/v_max); a shorter one peaks below v_max at the v solving D = v t1(v).
    """
    d = abs(float(distance))
    if d == 0.0 or not math.isfinite(d):
        return 0.0 if d == 0.0 else math.nan
    v, a, j = float(v_max), float(a_max), float(j_max)

    def t1(vp: float) -> float:
        return vp / a + a / j if vp >= a * a / j else 2.0 * math.sqrt(vp / j)

    if d >= v * t1(v):
        return 2.0 * t1(v) + (d - v * t1(v)) / v
    vp = 0.5 * a * (-a / j + math.sqrt((a / j) ** 2 + 4.0 * d / a))  # d = vp (vp/a + a/j)
    if vp < a * a / j:  # the acceleration limit is not reached: d = 2 vp^1.5 / sqrt(j)
        vp = (0.5 * d * math.sqrt(j)) ** (2.0 / 3.0)
    return 2.0 * t1(vp)


def move_time(q0: np.ndarray, q1: np.ndarray, robot: RobotDescription) -> float:
    """Duration [s] of the time-synchronised jerk-limited move between two full joint states (SI):
    the slowest joint's :func:`rest_to_rest_time` under the robot's limits."""
    vmax, amax, jmax = robot.motion_limits()
    return max((rest_to_rest_time(b - a, v, ac, j) for a, b, v, ac, j in zip(q0, q1, vmax, amax, jmax)),
               default=0.0)


def configuration_estimate(robot: RobotDescription, start: np.ndarray, p_tool: np.ndarray,
                           R_tool: np.ndarray, iterations: int = 30, locked: tuple[int, ...] = ()) -> np.ndarray:
    """A full joint state (serial joints, then legs; SI) that puts the tool at (p_tool, R_tool),
    reached from ``start`` with little joint motion: the serial joints by least-norm Gauss-Newton steps on
    the tool position with the legs held at the start's lengths, each joint's step weighted by its
    speed limit (so the motion is least in time) and kept within its range; then the legs by the
    hybrid IK (thesis Eq. 37) at the pose, clipped to the strokes; ``locked`` serial joints keep
    the start's values. An estimate, not the plan's configuration (which maximises the stiffness
    index)."""
    from dynamics.hybrid import HybridKinematics
    kin = HybridKinematics(robot)
    n = robot.n_serial
    lim = robot.limits()
    lo, hi = lim.lower[:n], lim.upper[:n]
    w = robot.motion_limits()[0][:n].copy()  # m/s or rad/s: a step of w * tau moves every joint for the same time
    w[list(locked)] = 0.0
    q = np.array(start, float)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # an FK that fails gives NaN: handled
        return _gauss_newton(kin, robot, q, np.asarray(p_tool, float), np.asarray(R_tool, float), w, lo, hi, n,
                             iterations)


def _gauss_newton(kin, robot, q, p_tool, R_tool, w, lo, hi, n, iterations) -> np.ndarray:
    """configuration_estimate's iteration: forward-difference Jacobian of the tool position in the
    serial joints (scaled by ``w``), least-norm steps clipped to [lo, hi], then the legs by IK."""
    lim = robot.limits()
    eps = 1e-6
    for _ in range(iterations):
        P0 = kin.tool_poses(q[None])[0][0]
        err = np.asarray(p_tool, float) - P0
        if not np.all(np.isfinite(err)) or np.linalg.norm(err) < 1e-6:
            break  # converged, or the start's legs assemble no platform: keep what there is
        Jac = np.empty((3, n))
        for k in range(n):
            dq = q.copy()
            dq[k] += eps
            Jac[:, k] = (kin.tool_poses(dq[None])[0][0] - P0) / eps
        Js = Jac * w  # in time units: q = q + w tau
        if not np.all(np.isfinite(Js)):
            break
        tau = np.linalg.lstsq(Js, err, rcond=1e-9)[0]  # the least-norm step (a singular Js included)
        q[:n] = np.clip(q[:n] + w * tau, lo, hi)
    legs = kin.legs(q[None, :n], np.asarray(p_tool, float)[None], np.asarray(R_tool, float)[None])[0]
    if np.all(np.isfinite(legs)):
        q[n:] = np.clip(legs, lim.lower[n:], lim.upper[n:])
    return q


def move_estimates(robot: RobotDescription, path_positions: np.ndarray, path_rotations: np.ndarray,
                   start: np.ndarray | None, end: np.ndarray | None, locked: tuple[int, ...] = (),
                   anchor: int | None = None) -> tuple[float, float, bool]:
    """Estimated durations [s] of the approach (``start`` -> the first path configuration) and the
    retreat (the last -> ``end``), 0 for a move without its state (None), and whether both
    estimated configurations put the tool within REACHED_TOL of the path's ends (if not, the
    durations are rough: the moves to the configurations the estimate reached). Locked joints (indices
    into the serial joints) hold one value along the cut, as the plan holds them at the anchor's:
    the anchor waypoint's estimate (default the middle one) gives it to both ends."""
    if start is None and end is None:
        return 0.0, 0.0, True
    ref = np.asarray(start if start is not None else end, float)
    k = len(path_positions) // 2 if anchor is None else anchor
    if locked:
        mid = configuration_estimate(robot, ref, path_positions[k], path_rotations[k])
        ref = ref.copy()
        ref[list(locked)] = mid[list(locked)]
    from dynamics.hybrid import HybridKinematics
    kin = HybridKinematics(robot)
    ends, reached = [], True
    for i in (0, -1):
        q = configuration_estimate(robot, ref, path_positions[i], path_rotations[i], locked=locked)
        ends.append(q)
        with np.errstate(invalid="ignore"):
            P = kin.tool_poses(q[None])[0][0]
        reached = reached and bool(np.linalg.norm(P - path_positions[i]) <= REACHED_TOL)
    t_in = 0.0 if start is None else move_time(np.asarray(start, float), ends[0], robot)
    t_out = 0.0 if end is None else move_time(ends[1], np.asarray(end, float), robot)
    return t_in, t_out, reached
