"""Time-optimal path timing with TOPP-RA (toppra, seidel backend): velocity and acceleration
limits per joint and a feed limit on ds/dt, no jerk limit."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from planner.timing import inputs
from planner.timing.constraints import (A_TOL, SD_TOL, V_TOL, fd_acceleration, fd_velocity, feed_ratio, peak_ratio,
                                         shrunk)
from planner.timing.interpolation import densify, initial_grid, path_kinematics
from planner.timing.results import PathTiming, PathTry, SampledPath, path_timing
from planner.timing.sampling import whole_periods

if TYPE_CHECKING:
    from toppra.interpolator import AbstractGeometricPath


def time_optimal_path(
    s: ArrayLike,
    q: ArrayLike,
    v_max: ArrayLike,
    a_max: ArrayLike,
    path_speed_max: float,
    dt: float = 0.002,
    grid_points: int | ArrayLike | None = None,
    *,
    bc_type: str = "not-a-knot",
    max_tries: int = 6,
    shrink: float = 0.99,
    min_grid_points: int = 200,
) -> PathTiming:
    """Time-optimal rest-to-rest timing of the joint path q(s) with toppra, sampled at dt.

    Parameters
    ----------
    s : (N,) strictly increasing path parameter [m] (tool arc length).
    q : (N, n) joint positions at s [m or rad].
    v_max, a_max : (n,) positive per-joint limits [m/s | rad/s], [m/s^2 | rad/s^2];
        inf is allowed (e.g. a locked joint with constant q).
    path_speed_max : [m/s] tool feed, the bound on ds/dt.
    dt : [s] sampling period (2 ms: servo period of the water-hydraulic system).
    grid_points : toppra gridpoints: None (waypoints, refined to >= min_grid_points),
        an int (uniform count) or an array spanning [s[0], s[-1]].
    bc_type : boundary condition of the cubic spline q(s) (scipy CubicSpline, through
        toppra.SplineInterpolator); default 'not-a-knot'.
    max_tries : bound on toppra solves. After a try whose sampled output violates a
        limit, the violated limits handed to toppra are shrunk by min(shrink, 0.999/r)
        (r = observed/limit) and the grid is densified (midpoints inserted).

    Returns
    -------
    PathTiming (method 'toppra'). Checks on the sampled output: |qd| <= v_max (1+1e-6) (analytic
    and forward differences of q), |qdd| <= a_max (1+1e-3) (analytic and central second
    differences of q), sd <= path_speed_max (1+1e-6). toppra only enforces limits at its
    gridpoints, hence the retries.

    Notes
    -----
    The feed limit is an extra path coordinate equal to s itself (appended as column n of the
    spline, exactly linear) with velocity limit path_speed_max and no acceleration limit. s(t) is
    the exact constant-sdd-per-grid-interval profile of TOPP-RA's solution (toppra's
    ParametrizeConstAccel), so q(t) = q(s(t)) lies on the spline exactly.
    """
    s, q, v_max, a_max, feed, dt = inputs.path_problem(s, q, v_max, a_max, path_speed_max, dt, max_tries)
    n = q.shape[1]

    import toppra  # here, not at the top: it imports matplotlib.pyplot (~0.6 s)

    path = toppra.SplineInterpolator(s, np.column_stack([q, s]), bc_type=bc_type)
    grid = initial_grid(s, grid_points, min_grid_points)
    scale_v, scale_a, scale_f = np.ones(n), np.ones(n), 1.0
    attempt = 0
    last = PathTry("no toppra solve made", v_max, a_max, feed, grid.size)
    for attempt in range(1, max_tries + 1):
        v_used, a_used, f_used = v_max * scale_v, a_max * scale_a, feed * scale_f
        sd_grid, text = _solve(path, grid, np.append(v_used, f_used), np.append(a_used, np.inf))
        t_grid = None if sd_grid is None else _grid_times(grid, sd_grid)
        if sd_grid is None or t_grid is None:
            last = PathTry(text if sd_grid is None else "toppra returned a stalled profile (sd = 0 inside)",
                           v_used, a_used, f_used, grid.size)
            grid = densify(grid)
            continue
        t, s_t, sd_t, sdd_t, c = _sample_const_accel(grid, sd_grid, t_grid, dt)
        q_t, qd_t, qdd_t = path_kinematics(path, s_t, sd_t, sdd_t, n)
        rv = np.maximum(peak_ratio(qd_t, v_max), peak_ratio(fd_velocity(q_t, dt), v_max))
        ra = np.maximum(peak_ratio(qdd_t, a_max), peak_ratio(fd_acceleration(q_t, dt), a_max))
        rs = feed_ratio(s_t, sd_t, dt, feed)
        over_v, over_a, over_s = rv > 1 + V_TOL, ra > 1 + A_TOL, rs > 1 + SD_TOL
        ok = not (over_v.any() or over_a.any() or over_s)
        head = "limits satisfied on the sampled output" if ok else "sampled output violates limits"
        msg = (f"{head} after {attempt} toppra solve(s), {grid.size} gridpoints; peak ratios: "
               f"velocity {np.max(rv):.6f}, acceleration {np.max(ra):.6f}, feed {rs:.6f}")
        last = PathTry(msg, v_used, a_used, f_used, grid.size, SampledPath(t, s_t, sd_t, sdd_t, q_t, qd_t, qdd_t, c),
                       rv, ra, rs)
        if ok:
            break
        scale_v, scale_a = shrunk(scale_v, over_v, rv, shrink), shrunk(scale_a, over_a, ra, shrink)
        scale_f = scale_f * min(shrink, 0.999 / rs) if over_s else scale_f
        grid = densify(grid)
    return path_timing(last, attempt, dt, v_max, a_max, feed, n, "toppra")


def _solve(path: AbstractGeometricPath, grid: np.ndarray, v_lim: np.ndarray,
           a_lim: np.ndarray) -> tuple[np.ndarray | None, str]:
    """Rest-to-rest TOPP-RA on gridpoints; returns (sd at gridpoints [m/s] or None, text).

    Uses the seidel solver wrapper (the only working backend here) and the
    Interpolation discretisation for the (linear) acceleration constraint.
    """
    import toppra.algorithm as algo
    import toppra.constraint as constr

    pc = constr.JointVelocityConstraint(v_lim)
    ac = constr.JointAccelerationConstraint(a_lim, discretization_scheme=constr.DiscretizationType.Interpolation)
    inst = algo.TOPPRA([pc, ac], path, gridpoints=grid, solver_wrapper="seidel")
    _, sd_vec, _ = inst.compute_parameterization(0.0, 0.0)
    code = inst.problem_data.return_code
    if sd_vec is None or np.any(~np.isfinite(sd_vec)):
        return None, f"toppra failed: {code}"
    sd_vec = np.maximum(np.asarray(sd_vec, dtype=float), 0.0)
    sd_vec[0] = sd_vec[-1] = 0.0
    return sd_vec, str(code)


def _grid_times(grid: np.ndarray, sd_grid: np.ndarray) -> np.ndarray | None:
    """Times [s] at the gridpoints for constant sdd between them (None if sd stalls)."""
    pair = sd_grid[:-1] + sd_grid[1:]
    if np.any(pair <= 0.0):
        return None
    return np.concatenate([[0.0], np.cumsum(2.0 * np.diff(grid) / pair)])


def _sample_const_accel(grid: np.ndarray, sd_grid: np.ndarray, t_grid: np.ndarray,
                        dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Sample s(t) of the constant-sdd-per-interval profile at whole periods dt, stretched
    (sampling.whole_periods): (t, s, sd, sdd, time_scale)."""
    t, c = whole_periods(float(t_grid[-1]), dt)
    tau = t * c  # toppra time
    u = 0.5 * np.diff(sd_grid**2) / np.diff(grid)  # sdd on each interval
    i = np.clip(np.searchsorted(t_grid, tau, side="right") - 1, 0, grid.size - 2)
    sig = tau - t_grid[i]
    s = np.clip(grid[i] + sd_grid[i] * sig + 0.5 * u[i] * sig**2, grid[0], grid[-1])
    sd = np.maximum(sd_grid[i] + u[i] * sig, 0.0) * c
    sdd = u[i] * c**2
    s[0], s[-1], sd[0], sd[-1] = grid[0], grid[-1], 0.0, 0.0
    return t, s, sd, sdd, c
