"""Time parameterisation: TOPP-RA along the tool path, Ruckig for joint-space moves.

Units: SI throughout (m, rad, s). Joint vectors mix prismatic [m] and revolute [rad]
coordinates; velocity limits are then in m/s or rad/s, accelerations in m/s^2 or rad/s^2.

Three public functions:

- :func:`time_parameterise_path` -- time-optimal timing of a geometric joint path q(s)
  (s = tool arc length [m]) under per-joint velocity / acceleration limits and a tool feed
  limit on ds/dt, via toppra (seidel backend), sampled at the servo period dt; with
  ``j_max`` a jerk-limited timing instead (S-curves of s per path piece with Ruckig, zero
  path acceleration at both ends, checked with planner.verify).
- :func:`point_to_point` -- jerk-limited, time-synchronised rest-to-rest (or general
  boundary state) move with Ruckig community (offline ``calculate``), sampled at dt.
- :func:`concatenate` -- join [approach, path, retreat] into one :class:`Trajectory`.

All sampled outputs lie on the uniform grid t_k = k*dt: the path timing is stretched by
at most one period so that its duration is a whole number of periods (stretching by a
factor >= 1 only lowers velocities and accelerations), Ruckig uses
``DurationDiscretization.Discrete`` for the same purpose.

toppra and ruckig are imported lazily (``import toppra`` takes ~1 s).
"""
from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from dynamics.errors import num
from dynamics.trajectory import SegmentKind, Trajectory
from planner.cubic import CubicTable, cubic_derivatives, cubic_path_kinematics, cubic_table

if TYPE_CHECKING:
    from ruckig import InputParameter, Profile
    from ruckig import Trajectory as RuckigTrajectory
    from toppra.interpolator import AbstractGeometricPath

log = logging.getLogger(__name__)


# Relative tolerances of the checks on the sampled output.
V_TOL = 1e-6  # joint velocity
A_TOL = 1e-3  # joint acceleration (finite differences / analytic)
SD_TOL = 1e-6  # tool feed ds/dt
J_TOL = 1e-3  # jerk (Ruckig moves)

SEAM_POS_TOL = 1e-9  # [m or rad] position mismatch allowed at a seam
SEAM_VEL_TOL = 1e-6  # [m/s or rad/s] velocity mismatch allowed at a seam


# ---------------------------------------------------------------------------------------
# Result objects
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class PathTiming:
    """Result of :func:`time_parameterise_path` (scipy.optimize style).

    Sampled arrays have K samples at t_k = k*dt, k = 0..K-1; t[-1] == duration.

    Attributes
    ----------
    success, message : outcome; success means every check on the sampled output passed.
    n_tries : number of toppra solves made (retries shrink limits / densify the grid).
    duration : [s] total time, a whole number of periods dt.
    dt : [s] sampling period.
    t : (K,) [s].  s, sd, sdd : (K,) path parameter [m], [m/s], [m/s^2].
    q, qd, qdd : (K, n) joint positions, velocities, accelerations (analytic:
        q(s), q'(s) sd, q''(s) sd^2 + q'(s) sdd; qdd is piecewise continuous).
    v_max, a_max, path_speed_max : the limits requested.
    v_max_used, a_max_used, path_speed_max_used : the limits handed to toppra in the
        last try (<= requested).
    n_gridpoints : toppra grid size of the last try.
    time_scale : toppra duration / returned duration (<= 1, the stretch to whole dt).
    peak_ratio_v, peak_ratio_a : (n,) max over samples of |qd|/v_max and |qdd|/a_max,
        each the worst of the analytic samples and the finite differences of q.
    peak_ratio_sd : max of sd / path_speed_max (analytic and finite differences of s).
    j_max, j_max_used, peak_ratio_j : (n,) jerk limits requested / used in the last try and
        max over the third differences of q (padded with rest) / j_max; None without j_max.
    method : 'toppra' (j_max None) or 'jerk-scurve' (see :func:`time_parameterise_path`).
    n_pieces : number of path pieces of the jerk-limited method (0 for toppra).
    """

    success: bool
    message: str
    n_tries: int
    duration: float
    dt: float
    t: np.ndarray
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    path_speed_max: float
    v_max_used: np.ndarray
    a_max_used: np.ndarray
    path_speed_max_used: float
    n_gridpoints: int
    time_scale: float
    peak_ratio_v: np.ndarray
    peak_ratio_a: np.ndarray
    peak_ratio_sd: float
    j_max: np.ndarray | None = None
    j_max_used: np.ndarray | None = None
    peak_ratio_j: np.ndarray | None = None
    method: str = "toppra"
    n_pieces: int = 0


@dataclass(frozen=True, eq=False)
class P2PTiming:
    """Result of :func:`point_to_point`.

    Attributes
    ----------
    success, message : outcome (message carries Ruckig's result / error text).
    duration : [s] move time, a whole number of periods dt (0 for a null move).
    dt : [s] sampling period.
    t : (K,) [s] with t_k = k*dt; q, qd, qdd : (K, n) sampled Ruckig trajectory.
    v_max, a_max, j_max : (n,) limits used.
    final_error : max abs difference between the last sample (q, qd, qdd) and the
        requested target state (q1, v1, a1).
    """

    success: bool
    message: str
    duration: float
    dt: float
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray
    final_error: float


# ---------------------------------------------------------------------------------------
# Input validation (pure helpers)
# ---------------------------------------------------------------------------------------


def _vector(x: ArrayLike, name: str, n: int | None = None) -> np.ndarray:
    """x as a 1-D float array of length n (if given), all entries finite."""
    a = np.atleast_1d(np.asarray(x, dtype=float))
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    if n is not None and a.size != n:
        raise ValueError(f"{name} must have {n} entries, got {a.size}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}[{i}] = {float(a[i])!r} is not finite")
    return a


def _limits(x: ArrayLike, name: str, n: int, allow_inf: bool) -> np.ndarray:
    """Per-joint limit vector: strictly positive, finite unless allow_inf (NaN never)."""
    a = np.atleast_1d(np.asarray(x, dtype=float))
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    for i, v in enumerate(a):
        if math.isnan(v) or v <= 0.0 or (math.isinf(v) and not allow_inf):
            kind = "positive" if allow_inf else "positive and finite"
            raise ValueError(f"{name}[{i}] = {float(v)!r} must be {kind}")
    return a


def _period(dt: float) -> float:
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt = {dt!r} must be positive and finite")
    return dt


def _path_inputs(s: ArrayLike, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Validate s (N,) strictly increasing and q (N, n), both finite."""
    s = _vector(s, "s")
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[:, None]
    if q.ndim != 2 or q.shape[0] != s.size:
        raise ValueError(f"q must have shape ({s.size}, n), got {q.shape}")
    if s.size < 2:
        raise ValueError("need at least 2 path points")
    bad = np.argwhere(~np.isfinite(q))
    if bad.size:
        k, j = bad[0]
        raise ValueError(f"q[{k}, {j}] = {float(q[k, j])!r} is not finite")
    steps = np.diff(s)
    if np.any(steps <= 0.0):
        k = int(np.flatnonzero(steps <= 0.0)[0])
        raise ValueError(f"s must be strictly increasing: s[{k}] = {float(s[k])!r} >= s[{k + 1}] = {float(s[k + 1])!r}")
    return s, q


# ---------------------------------------------------------------------------------------
# Path timing (toppra)
# ---------------------------------------------------------------------------------------


def _initial_grid(s: np.ndarray, grid_points: int | ArrayLike | None, min_points: int) -> np.ndarray:
    """toppra gridpoints [m] from the waypoints s.

    None: the waypoints, each interval split uniformly so that there are >= min_points.
    int: that many uniform points on [s0, sN]. array: used as given (must span [s0, sN]).
    """
    if grid_points is None:
        m = max(1, math.ceil((min_points - 1) / (s.size - 1)))
        frac = np.arange(m) / m
        inner = (s[:-1, None] + np.diff(s)[:, None] * frac[None, :]).ravel()
        return np.append(inner, s[-1])
    if np.isscalar(grid_points):
        n = int(grid_points)
        if n < 2:
            raise ValueError(f"grid_points = {grid_points!r} must be >= 2")
        g = np.linspace(s[0], s[-1], n)
        g[0], g[-1] = s[0], s[-1]
        return g
    g = _vector(grid_points, "grid_points")
    if g[0] != s[0] or g[-1] != s[-1] or np.any(np.diff(g) <= 0.0):
        raise ValueError("grid_points must be strictly increasing from s[0] to s[-1]")
    return g


def _densify(grid: np.ndarray) -> np.ndarray:
    """Insert the midpoint of every grid interval (2N-1 points)."""
    out = np.empty(2 * grid.size - 1)
    out[0::2] = grid
    out[1::2] = 0.5 * (grid[:-1] + grid[1:])
    return out


def _solve_toppra(path: AbstractGeometricPath, grid: np.ndarray, v_lim: np.ndarray,
                  a_lim: np.ndarray) -> tuple[np.ndarray | None, str]:
    """Rest-to-rest TOPP-RA on gridpoints; returns (sd at gridpoints [m/s] or None, text).

    Uses the seidel solver wrapper (the only working backend here) and the
    Interpolation discretisation for the (linear) acceleration constraint.
    """
    import toppra.algorithm as algo  # here, not at the top: toppra imports matplotlib.pyplot (~0.6 s)
    import toppra.constraint as constr

    pc = constr.JointVelocityConstraint(v_lim)
    ac = constr.JointAccelerationConstraint(
        a_lim, discretization_scheme=constr.DiscretizationType.Interpolation
    )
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


def _sample_path_parameter(grid: np.ndarray, sd_grid: np.ndarray, t_grid: np.ndarray,
                           dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Sample s(t) of the constant-sdd-per-interval profile at whole periods dt.

    The profile (duration T) is stretched to T' = ceil(T/dt)*dt >= T. Returns
    (t, s, sd, sdd, time_scale = T/T').
    """
    T = float(t_grid[-1])
    K = max(1, math.ceil(T / dt - 1e-9))
    T_out = K * dt
    c = T / T_out
    t = np.arange(K + 1) * dt
    tau = t * c  # toppra time
    u = 0.5 * np.diff(sd_grid**2) / np.diff(grid)  # sdd on each interval
    i = np.clip(np.searchsorted(t_grid, tau, side="right") - 1, 0, grid.size - 2)
    sig = tau - t_grid[i]
    s = np.clip(grid[i] + sd_grid[i] * sig + 0.5 * u[i] * sig**2, grid[0], grid[-1])
    sd = np.maximum(sd_grid[i] + u[i] * sig, 0.0) * c
    sdd = u[i] * c**2
    s[0], s[-1], sd[0], sd[-1] = grid[0], grid[-1], 0.0, 0.0
    return t, s, sd, sdd, c


def _joint_kinematics(path: AbstractGeometricPath, n: int, s: np.ndarray, sd: np.ndarray,
                      sdd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q(s), q'(s) sd, q''(s) sd^2 + q'(s) sdd for the first n path coordinates."""
    q = path(s, 0)[:, :n]
    dq = path(s, 1)[:, :n]
    ddq = path(s, 2)[:, :n]
    return q, dq * sd[:, None], ddq * (sd**2)[:, None] + dq * sdd[:, None]


def _fd_velocity(x: np.ndarray, dt: float) -> np.ndarray:
    """Forward differences (x[k+1]-x[k])/dt: mean velocity over each period."""
    return np.diff(x, axis=0) / dt


def _fd_acceleration(x: np.ndarray, dt: float) -> np.ndarray:
    """Central second differences of x, padded with the end values (at rest outside)."""
    xp = np.concatenate([x[:1], x, x[-1:]], axis=0)
    return (xp[2:] - 2.0 * xp[1:-1] + xp[:-2]) / dt**2


def column_abs_max(x: np.ndarray) -> np.ndarray:
    """max over the rows of |x| (K, n) per column, as max(max x, -min x) (exact, no |x| array).

    numpy reduces a C-ordered (K, n) array over axis 0 with an inner loop of length n per row,
    slow for the few joint columns; the rows are therefore first taken r at a time as rows of
    length r n (a view), reduced over those, then the r partial results per column."""
    K, n = x.shape
    r = max(1, 4096 // max(n, 1))
    m = K // r * r
    parts = []
    if m:
        wide = x[:m].reshape(m // r, r * n)
        parts += [wide.max(axis=0).reshape(r, n).max(axis=0), -wide.min(axis=0).reshape(r, n).min(axis=0)]
    if m < K:
        parts += [x[m:].max(axis=0), -x[m:].min(axis=0)]
    return np.maximum.reduce(parts) + 0.0  # + 0.0: no -0.0, as |x|


def _peak_ratio(x: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Per column max |x| / limit (0 for an infinite limit)."""
    x = np.asarray(x).reshape(len(x), -1)
    if x.shape[0] == 0:
        return np.zeros(x.shape[1])
    return column_abs_max(x) / limit


def _path_ratios(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, s: np.ndarray, sd: np.ndarray, dt: float,
                 v_max: np.ndarray, a_max: np.ndarray, feed: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(peak_ratio_v (n,), peak_ratio_a (n,), peak_ratio_sd) over analytic and FD values."""
    rv = np.maximum(_peak_ratio(qd, v_max), _peak_ratio(_fd_velocity(q, dt), v_max))
    ra = np.maximum(_peak_ratio(qdd, a_max), _peak_ratio(_fd_acceleration(q, dt), a_max))
    rs = max(float(np.max(sd)), float(np.max(_fd_velocity(s, dt)))) / feed
    return rv, ra, rs


def time_parameterise_path(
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
    j_max: ArrayLike | None = None,
    pad_rows: tuple[int, int] = (0, 0),
    path_jerk_max: float = math.inf,
) -> PathTiming:
    """Time-optimal rest-to-rest timing of the joint path q(s) with toppra, sampled at dt;
    with ``j_max`` a jerk-limited timing instead (see Notes).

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
    PathTiming. Checks on the sampled output: |qd| <= v_max (1+1e-6) (analytic and
    forward differences of q), |qdd| <= a_max (1+1e-3) (analytic and central second
    differences of q), sd <= path_speed_max (1+1e-6). toppra only enforces limits at its
    gridpoints, hence the retries.

    j_max : None (default: toppra, velocity and acceleration limits only, as before) or (n,)
        positive jerk limits [/s^3] (inf allowed): jerk-limited timing whose path acceleration is
        zero at both ends, so that the seams with Ruckig moves are jerk-bounded too. Checked on
        the sampled output with planner.verify (third differences padded with rest,
        |jerk| <= j_max (1+1e-3)), retried with shrunk limits like the toppra path.
    path_jerk_max : [m/s^3] a limit on the jerk of the path coordinate s (jerk-limited method
        only; default inf): the tool's own jerk limit along the path.
    pad_rows : (before, after) >= 0, jerk-limited method only: the sampled q, qd, qdd are then views
        into (before + K + after, n) arrays, whose free rows :func:`concatenate` (into_padding) fills
        with the moves to and from the path instead of copying the path into new arrays.

    Notes
    -----
    Jerk-limited method (toppra has no jerk limit): the path is cut into pieces over which
    the bounds P1, P2, P3 of the first three derivatives of the cubic spline q(s) (evaluated at
    5 points per grid interval) change little; on each piece constant limits V, A, J on ds/dt,
    d2s/dt2, d3s/dt3 are chosen so that, by the chain rule qd = q' sd, qdd = q'' sd^2 + q' sdd,
    qddd = q''' sd^3 + 3 q'' sd sdd + q' sddd and the triangle inequality, every joint stays
    within its limits: V = min(feed, v/P1, sqrt(a/(2 P2)), cbrt(j/(2 P3))), A = min((a - P2 V^2)/P1,
    (3/4 j - P3 V^3)/(3 P2 V)), J = (j - P3 V^3 - 3 P2 V A)/P1 (minimum over the joints). The
    speeds at the junctions between pieces come from a forward and a backward pass with the
    exact distance an S-curve needs to change speed between zero accelerations,
    d = (v0 + v1)/2 T, T = 2 sqrt(dv/J) (dv <= A^2/J) or dv/A + A/J; each piece is then a 1-D
    time-optimal jerk-limited Ruckig move of s between its junction speeds, acceleration 0 at
    every junction and at both ends. This is the look-ahead S-curve feed planning of CNC
    controllers, on the path coordinate: robust and fast (no NLP, no iteration on a profile),
    but conservative where q'' or q''' matter (a fixed split of the budgets instead of the exact
    trade-off, worst case over a piece) and with zero path acceleration at every junction;
    benchmarks/bench_timing.py prints its cost against toppra.

    The feed limit is an extra path coordinate equal to s itself (appended as column n
    of the spline, exactly linear) with velocity limit path_speed_max and no
    acceleration limit. s(t) is the exact constant-sdd-per-grid-interval profile of
    TOPP-RA's solution (toppra's ParametrizeConstAccel), so q(t) = q(s(t)) lies on
    the spline exactly.
    """
    s, q = _path_inputs(s, q)
    n = q.shape[1]
    v_max = _limits(v_max, "v_max", n, allow_inf=True)
    a_max = _limits(a_max, "a_max", n, allow_inf=True)
    feed = float(path_speed_max)
    if math.isnan(feed) or feed <= 0.0:
        raise ValueError(f"path_speed_max = {path_speed_max!r} must be positive")
    dt = _period(dt)
    if max_tries < 1:
        raise ValueError(f"max_tries = {max_tries!r} must be >= 1")
    pad = tuple(int(r) for r in pad_rows)
    if len(pad) != 2 or min(pad) < 0:
        raise ValueError(f"pad_rows = {pad_rows!r} must be two rows counts >= 0")
    if j_max is not None:
        j_max = _limits(j_max, "j_max", n, allow_inf=True)
        grid = _initial_grid(s, grid_points, min_grid_points)
        return _jerk_limited_path(s, q, v_max, a_max, j_max, feed, dt, grid, bc_type, max_tries, shrink, pad,
                                  path_jerk_max)

    import toppra  # here, not at the top: it imports matplotlib.pyplot (~0.6 s), which the S-curve timing never needs

    path = toppra.SplineInterpolator(s, np.column_stack([q, s]), bc_type=bc_type)
    grid = _initial_grid(s, grid_points, min_grid_points)
    scale_v, scale_a, scale_f = np.ones(n), np.ones(n), 1.0
    last = None
    for attempt in range(1, max_tries + 1):
        v_used, a_used, f_used = v_max * scale_v, a_max * scale_a, feed * scale_f
        sd_grid, text = _solve_toppra(path, grid, np.append(v_used, f_used), np.append(a_used, np.inf))
        t_grid = None if sd_grid is None else _grid_times(grid, sd_grid)
        if t_grid is None:
            last = dict(message=text if sd_grid is None else "toppra returned a stalled profile (sd = 0 inside)",
                        v_used=v_used, a_used=a_used, f_used=f_used, n_grid=grid.size)
            grid = _densify(grid)
            continue
        t, s_t, sd_t, sdd_t, c = _sample_path_parameter(grid, sd_grid, t_grid, dt)
        q_t, qd_t, qdd_t = _joint_kinematics(path, n, s_t, sd_t, sdd_t)
        rv, ra, rs = _path_ratios(q_t, qd_t, qdd_t, s_t, sd_t, dt, v_max, a_max, feed)
        over_v, over_a, over_s = rv > 1 + V_TOL, ra > 1 + A_TOL, rs > 1 + SD_TOL
        ok = not (over_v.any() or over_a.any() or over_s)
        msg = _path_message(ok, attempt, rv, ra, rs, grid.size)
        last = dict(message=msg, v_used=v_used, a_used=a_used, f_used=f_used, n_grid=grid.size,
                    sampled=(t, s_t, sd_t, sdd_t, q_t, qd_t, qdd_t), c=c, ratios=(rv, ra, rs))
        if ok:
            break
        scale_v = np.where(over_v, scale_v * np.minimum(shrink, 0.999 / np.maximum(rv, 1.0)), scale_v)
        scale_a = np.where(over_a, scale_a * np.minimum(shrink, 0.999 / np.maximum(ra, 1.0)), scale_a)
        scale_f = scale_f * min(shrink, 0.999 / rs) if over_s else scale_f
        grid = _densify(grid)
    return _path_result(last, attempt, dt, v_max, a_max, feed, n)


def _path_message(ok: bool, attempt: int, rv: np.ndarray, ra: np.ndarray, rs: float, n_grid: int) -> str:
    head = "limits satisfied on the sampled output" if ok else "sampled output violates limits"
    return (f"{head} after {attempt} toppra solve(s), {n_grid} gridpoints; peak ratios: "
            f"velocity {np.max(rv):.6f}, acceleration {np.max(ra):.6f}, feed {rs:.6f}")


def _path_result(last: dict, attempt: int, dt: float, v_max: np.ndarray, a_max: np.ndarray, feed: float,
                 n: int) -> PathTiming:
    """Assemble PathTiming from the last try (empty arrays if toppra never succeeded)."""
    if "sampled" not in last:
        e, e2 = np.zeros(0), np.zeros((0, n))
        sampled, c = (e, e, e, e, e2, e2, e2), float("nan")
        ratios = (np.full(n, np.nan), np.full(n, np.nan), float("nan"))
        success, duration = False, float("nan")
    else:
        sampled, c, ratios = last["sampled"], last["c"], last["ratios"]
        rv, ra, rs = ratios
        success = bool(np.all(rv <= 1 + V_TOL) and np.all(ra <= 1 + A_TOL) and rs <= 1 + SD_TOL)
        duration = float(sampled[0][-1])
    t, s_t, sd_t, sdd_t, q_t, qd_t, qdd_t = sampled
    return PathTiming(
        success=success, message=last["message"], n_tries=attempt, duration=duration, dt=dt,
        t=t, s=s_t, sd=sd_t, sdd=sdd_t, q=q_t, qd=qd_t, qdd=qdd_t,
        v_max=v_max, a_max=a_max, path_speed_max=feed,
        v_max_used=last["v_used"], a_max_used=last["a_used"], path_speed_max_used=last["f_used"],
        n_gridpoints=int(last["n_grid"]), time_scale=float(c),
        peak_ratio_v=ratios[0], peak_ratio_a=ratios[1], peak_ratio_sd=float(ratios[2]),
    )


# ---------------------------------------------------------------------------------------
# Jerk-limited path timing (S-curves of the path coordinate, see time_parameterise_path)
# ---------------------------------------------------------------------------------------

_V_SHARE = 0.5  # share of a (of j) that the terms q'' sd^2 (q''' sd^3) may use at the speed V
_A_SHARE = 0.75  # share of j that q''' sd^3 + 3 q'' sd sdd may use at V and A
_MERGE_TOL = 0.1  # a piece may lose this fraction of V, A or J against its best grid interval
_BIG = 1e9  # finite stand-in for an unbounded path-coordinate limit (Ruckig needs finite ones)


def _derivative_bounds(table: CubicTable, grid: np.ndarray, sub: int = 4) -> np.ndarray:
    """(3, M, n): max over each of the M grid intervals of |q'|, |q''|, |q'''| of the spline
    (its coefficient tables, planner.cubic), from sub+1 points per interval (ends included)."""
    u = np.linspace(0.0, 1.0, sub + 1)
    pts = (grid[:-1, None] + np.diff(grid)[:, None] * u[None, :]).ravel()
    out = np.empty((3, grid.size - 1, table.n))
    for d, o in zip(cubic_derivatives(table, pts, (1, 2, 3)), out):
        d = np.abs(d, out=d).reshape(grid.size - 1, sub + 1, -1)
        np.maximum(d[:, 0], d[:, 1], out=o)  # the max over the sub+1 points, one point at a time
        for k in range(2, sub + 1):
            np.maximum(o, d[:, k], out=o)
    return out


def _coordinate_limits(P1: np.ndarray, P2: np.ndarray, P3: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray,
                       feed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Limits (V, A, J) of sd, sdd, sddd that keep every joint within v, a, j for derivative
    bounds P1, P2, P3 (..., n) (chain rule and triangle inequality, time_parameterise_path Notes).
    Returns arrays of shape P1.shape[:-1]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        def lim(num: ArrayLike, den: np.ndarray) -> np.ndarray:  # num/den per joint, inf where den == 0 or num == inf
            return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.inf)

        V = np.minimum.reduce([lim(v, P1), np.sqrt(lim(_V_SHARE * a, P2)), np.cbrt(lim(_V_SHARE * j, P3))])
        V = np.minimum(np.min(V, axis=-1), feed)
        Vn = V[..., None]
        A = np.minimum(lim(a - P2 * Vn**2, P1), lim(_A_SHARE * j - P3 * Vn**3, 3.0 * P2 * Vn))
        A = np.minimum(np.min(A, axis=-1), _BIG)
        J = lim(j - P3 * Vn**3 - 3.0 * P2 * Vn * A[..., None], P1)
        J = np.minimum(np.min(J, axis=-1), _BIG)
    return V, A, J


def _pieces(bounds: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray,
            feed: float) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray, np.ndarray]:
    """Greedy merge of grid intervals into pieces: [(first, stop) interval ranges] and the
    piece limits (V, A, J) each (P,), from the worst-case derivative bounds over each piece.

    A piece starting at interval i takes intervals i+1, i+2, ... while the limits of the merged
    bounds (their running maximum) stay within _MERGE_TOL of the best limits of its intervals
    taken one by one (their running maximum). The candidates ahead of i are evaluated together,
    in windows that double until the piece ends; each window evaluates only its new rows (the
    running maxima continued from the previous window's last row; the limits are row-wise).
    """
    P1, P2, P3 = bounds
    indiv = np.stack(_coordinate_limits(P1, P2, P3, v, a, j, feed), axis=-1)  # (M, 3)
    ranges, lims = [], []
    i, M = 0, P1.shape[0]
    while i < M:
        w, done, last, parts = 32, i, None, []  # rows i..done-1 evaluated: their limits in parts
        while True:
            stop = min(M, i + w)
            his = [np.maximum.accumulate(P[done:stop], axis=0) for P in (P1, P2, P3)]
            if last is not None:
                his = [np.maximum(h, hl, out=h) for h, hl in zip(his, last)]
            last = [h[-1] for h in his]
            parts.append(np.stack(_coordinate_limits(*his, v, a, j, feed), axis=-1))
            cand = parts[0] if len(parts) == 1 else np.concatenate(parts)  # merged i..k, k = i..stop-1
            done = stop
            best = np.maximum.accumulate(indiv[i:stop], axis=0)
            fail = np.flatnonzero(np.any(cand[1:] < (1.0 - _MERGE_TOL) * best[1:], axis=1))
            if fail.size or stop == M:
                k = i + 1 + int(fail[0]) if fail.size else M
                break
            w *= 2
        ranges.append((i, k))
        lims.append(cand[k - 1 - i])
        i = k
    L = np.array(lims)
    return ranges, L[:, 0], L[:, 1], L[:, 2]


def _speed_change_time(dv: ArrayLike, A: float, J: float) -> np.ndarray:
    """[s] shortest time to change speed by dv >= 0 between zero accelerations (|sdd| <= A,
    |sddd| <= J): 2 sqrt(dv/J) if the acceleration limit is not reached, else dv/A + A/J."""
    return np.where(dv <= A * A / J, 2.0 * np.sqrt(dv / J), dv / A + A / J)


def _reach(v0: float, length: float, A: float, J: float, cap: float) -> float:
    """Largest v in [v0, cap] reachable from v0 over length [m]: (v0 + v)/2 T(v - v0) <= length."""
    def dist(v: float) -> float:
        return 0.5 * (v0 + v) * float(_speed_change_time(v - v0, A, J))

    if cap <= v0 or dist(cap) <= length:
        return cap
    lo, hi = v0, cap
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if dist(mid) <= length else (lo, mid)
    return lo


def _junction_speeds(lengths: np.ndarray, V: np.ndarray, A: np.ndarray, J: np.ndarray) -> np.ndarray:
    """Speeds [m/s] at the P+1 piece junctions: 0 at both ends, <= the V of both neighbours,
    and reachable (backward then forward pass with the exact S-curve distance)."""
    P = len(lengths)
    u = np.empty(P + 1)
    u[0] = u[-1] = 0.0
    u[1:-1] = np.minimum(V[:-1], V[1:])
    for k in range(P - 1, 0, -1):  # braking: u[k] must be able to reach u[k+1] over piece k
        u[k] = min(u[k], _reach(u[k + 1], lengths[k], A[k], J[k], u[k]))
    for k in range(P):  # accelerating: u[k+1] reachable from u[k] over piece k
        u[k + 1] = min(u[k + 1], _reach(u[k], lengths[k], A[k], J[k], max(u[k + 1], u[k])))
    return u


def _scurve_pieces(ruckig: ModuleType, knots: np.ndarray, u: np.ndarray, V: np.ndarray, A: np.ndarray,
                   J: np.ndarray) -> tuple[list[Profile], np.ndarray]:
    """1-D Ruckig profiles of s over each piece (rest -> junction speeds -> rest, zero
    acceleration at every junction); returns ([profile], [duration]) or raises RuntimeError."""
    profiles, durations = [], []
    otg = ruckig.Ruckig(1)
    for k in range(len(V)):
        inp = ruckig.InputParameter(1)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [knots[k]], [min(u[k], V[k])], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [knots[k + 1]], [min(u[k + 1], V[k])], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [V[k]], [A[k]], [J[k]]
        inp.min_velocity = [0.0]  # s never runs backwards
        traj = ruckig.Trajectory(1)
        try:
            res = otg.calculate(inp, traj)
        except ruckig.RuckigError as exc:
            raise RuntimeError(f"ruckig error on path piece {k}: {exc}") from None
        if res not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise RuntimeError(f"ruckig returned {res} on path piece {k}")
        pr = traj.profiles[0][0]
        if getattr(pr.brake, "duration", 0.0) > 0.0:
            raise RuntimeError(f"ruckig needed a braking pre-phase on path piece {k}")
        profiles.append(pr)
        durations.append(float(traj.duration))
    return profiles, np.array(durations)


def _sample_scurves(profiles: Sequence[Profile], durations: np.ndarray,
                    dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Sample the chained profiles at whole periods, stretched to T' = ceil(T/dt) dt >= T:
    (t, s, sd, sdd, time_scale = T/T')."""
    T = float(np.sum(durations))
    K = max(1, math.ceil(T / dt - 1e-9))
    c = T / (K * dt)
    t = np.arange(K + 1) * dt
    tau = np.minimum(t * c, T)
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    # tau is sorted: piece k holds the samples starts[k] <= tau < starts[k+1] (the last piece also
    # those beyond its end, the first those before 0), a slice
    groups = np.append(np.searchsorted(tau, starts[:-1], side="left"), K + 1)
    groups[0] = 0
    s, sd, sdd = np.empty(K + 1), np.empty(K + 1), np.empty(K + 1)
    tables = _profile_tables(profiles)
    for k in range(len(profiles)):
        a, b = groups[k], groups[k + 1]
        if b > a:
            _profile_state(tables, k, tau[a:b], starts[k], s[a:b], sd[a:b], sdd[a:b])
    return t, s, sd * c, sdd * c**2, c


def _jerk_limited_path(s: np.ndarray, q: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, j_max: np.ndarray,
                       feed: float, dt: float, grid: np.ndarray, bc_type: str, max_tries: int,
                       shrink: float, pad: tuple[int, int] = (0, 0), path_jerk_max: float = math.inf) -> PathTiming:
    """Jerk-limited timing of q(s) (time_parameterise_path Notes), checked by planner.verify;
    the sampled q, qd, qdd are rows pad[0]: pad[0] + K of (pad[0] + K + pad[1], n) arrays.
    ``path_jerk_max`` [m/s^3] caps the path coordinate's jerk J of every piece as well (the tool's
    jerk along the path: gentler starts and stops of a cut)."""
    import ruckig
    from scipy.interpolate import CubicSpline

    from dynamics.trajectory import MotionLimits
    from planner.verify import verify_trajectory

    n = q.shape[1]
    table = cubic_table(CubicSpline(s, q, bc_type=bc_type))
    bounds = _derivative_bounds(table, grid)
    names = tuple(f"q{i}" for i in range(n))
    scale = {"velocity": np.ones(n), "acceleration": np.ones(n), "jerk": np.ones(n)}
    scale_f = 1.0
    last = None
    for attempt in range(1, max_tries + 1):
        v_used, a_used, j_used = (lim * scale[k] for lim, k in ((v_max, "velocity"), (a_max, "acceleration"),
                                                                (j_max, "jerk")))
        f_used = feed * scale_f
        ranges, V, A, J = _pieces(bounds, v_used, a_used, j_used, f_used)
        J = np.minimum(J, path_jerk_max)
        knots = np.array([grid[a] for a, _ in ranges] + [grid[-1]])
        u = _junction_speeds(np.diff(knots), V, A, J)
        try:
            profiles, durations = _scurve_pieces(ruckig, knots, u, V, A, J)
        except RuntimeError as exc:
            last = dict(message=str(exc), v_used=v_used, a_used=a_used, j_used=j_used, f_used=f_used,
                        n_grid=grid.size, n_pieces=len(ranges))
            break
        t, s_t, sd_t, sdd_t, c = _sample_scurves(profiles, durations, dt)
        s_t = np.clip(s_t, grid[0], grid[-1])
        s_t[0], s_t[-1] = grid[0], grid[-1]  # the ends are at rest with zero acceleration (Ruckig
        sd_t[[0, -1]] = sdd_t[[0, -1]] = 0.0  # targets); remove the float noise of the sampling
        out = None
        if pad != (0, 0):
            out = tuple(np.empty((pad[0] + t.size + pad[1], n))[pad[0]:pad[0] + t.size] for _ in range(3))
        q_t, qd_t, qdd_t = cubic_path_kinematics(table, s_t, sd_t, sdd_t, out=out)
        nan = np.full(t.size, np.nan)
        tr = Trajectory(dt=dt, duration=float(t[-1]), t=t, q=q_t, qd=qd_t, qdd=qdd_t, segment=np.zeros(t.size, int),
                        s=nan, sd=nan, sdd=nan, segment_durations=np.array([t[-1]]))
        lim = MotionLimits(names, np.full(n, -np.inf), np.full(n, np.inf), v_max, a_max, j_max)
        check = verify_trajectory(tr, lim, kinds=("velocity", "acceleration", "jerk"))
        rv, ra, rj = (np.maximum(check.peak_velocity, _peak_ratio(qd_t, v_max)),
                      np.maximum(check.peak_acceleration, _peak_ratio(qdd_t, a_max)), check.peak_jerk)
        rs = max(float(np.max(sd_t)), float(np.max(_fd_velocity(s_t, dt)))) / feed
        over = {"velocity": rv > 1 + V_TOL, "acceleration": ra > 1 + A_TOL, "jerk": rj > 1 + J_TOL}
        ok = not (any(o.any() for o in over.values()) or rs > 1 + SD_TOL)
        head = "limits satisfied on the sampled output" if ok else "sampled output violates limits"
        msg = (f"{head} after {attempt} jerk-limited tries, {len(ranges)} path pieces; peak ratios: velocity "
               f"{np.max(rv):.6f}, acceleration {np.max(ra):.6f}, jerk {np.max(rj):.6f}, feed {rs:.6f}")
        last = dict(message=msg, v_used=v_used, a_used=a_used, j_used=j_used, f_used=f_used, n_grid=grid.size,
                    n_pieces=len(ranges), sampled=(t, s_t, sd_t, sdd_t, q_t, qd_t, qdd_t), c=c,
                    ratios=(rv, ra, rs), rj=rj)
        if ok:
            break
        for k, r in (("velocity", rv), ("acceleration", ra), ("jerk", rj)):
            scale[k] = np.where(over[k], scale[k] * np.minimum(shrink, 0.999 / np.maximum(r, 1.0)), scale[k])
        if rs > 1 + SD_TOL:
            scale_f *= min(shrink, 0.999 / rs)
    res = _path_result(last, attempt, dt, v_max, a_max, feed, n)
    rj = last.get("rj")
    success = res.success and rj is not None and bool(np.all(rj <= 1 + J_TOL))
    return replace(res, success=success, j_max=j_max, j_max_used=last["j_used"], peak_ratio_j=rj,
                   method="jerk-scurve", n_pieces=int(last["n_pieces"]))


# ---------------------------------------------------------------------------------------
# Point-to-point moves (ruckig)
# ---------------------------------------------------------------------------------------


def _ruckig_input(ruckig: ModuleType, q0: np.ndarray, q1: np.ndarray, v0: np.ndarray, a0: np.ndarray, v1: np.ndarray,
                  a1: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, j_max: np.ndarray) -> InputParameter:
    inp = ruckig.InputParameter(q0.size)
    inp.current_position, inp.current_velocity, inp.current_acceleration = list(q0), list(v0), list(a0)
    inp.target_position, inp.target_velocity, inp.target_acceleration = list(q1), list(v1), list(a1)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = list(v_max), list(a_max), list(j_max)
    inp.synchronization = ruckig.Synchronization.Time
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    return inp


def sample_ruckig(traj: RuckigTrajectory, dt: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sample a ruckig.Trajectory at k*dt, k = 0..K, last sample exactly at its end.

    Vectorised over the samples from the trajectory's per-DOF jerk profiles (7 phases of
    constant jerk: p + v t + a t^2/2 + j t^3/6); falls back to ``at_time`` per sample when a
    profile has a braking pre-phase.
    """
    T = float(traj.duration)
    K = int(round(T / dt))
    t = np.arange(K + 1) * dt
    t[-1] = T
    q, qd, qdd = np.empty((K + 1, n)), np.empty((K + 1, n)), np.empty((K + 1, n))
    profiles = traj.profiles[0] if len(traj.profiles) == 1 else None
    if profiles is None or any(getattr(pr.brake, "duration", 0.0) > 0.0 for pr in profiles):
        for k in range(K + 1):
            q[k], qd[k], qdd[k] = traj.at_time(float(t[k]))[:3]
        return t, q, qd, qdd
    tables = _profile_tables(profiles)
    for d in range(n):
        _profile_state(tables, d, t, 0.0, q[:, d], qd[:, d], qdd[:, d])
    return t, q, qd, qdd


_CHUNK = 8192  # samples per pass of _profile_state: its temporaries stay small (no fresh pages)


def _profile_tables(profiles: Sequence[Profile]) -> tuple[np.ndarray, ...]:
    """(starts, p, v, a, a/2, j), each (m, 8), of m Ruckig DOF profiles: the phase start times [s],
    the state at each phase start (index 7: the end) and the jerk of each phase (0 after the end)."""
    m = len(profiles)
    starts = np.zeros((m, 8))
    starts[:, 1:] = np.cumsum([pr.t for pr in profiles], axis=1)
    p0, v0, a0 = (np.array([getattr(pr, k) for pr in profiles]) for k in ("p", "v", "a"))
    jerk = np.zeros((m, 8))
    jerk[:, :7] = [pr.j for pr in profiles]
    return starts, p0, v0, a0, a0 / 2.0, jerk


def _profile_state(tables: tuple[np.ndarray, ...], g: int, t: np.ndarray, offset: float, p: np.ndarray,
                   v: np.ndarray, a: np.ndarray) -> None:
    """(p, v, a) of Ruckig DOF profile g of ``tables`` (:func:`_profile_tables`; 7 phases of constant
    jerk j each: p0 + v0 tau + a0 tau^2/2 + j tau^3/6, v0 + a0 tau + j tau^2/2, a0 + j tau, tau from
    the phase start) at the sorted times t - offset [s] from the profile's start, written into p, v,
    a (K,); past the profile's end it holds its final state (a DOF that finishes early), before its
    start its first phase is extrapolated.

    The phase of a sample is the latest phase that has started, a slice of the sorted times, so
    the phase start states are repeated over their slices (np.repeat, no gather); the times are
    taken _CHUNK at a time."""
    starts, p0, v0, a0, a0h, jerk = (x[g] for x in tables)
    edges = np.zeros(9, dtype=np.intp)
    for c0 in range(0, t.size, _CHUNK):
        c1 = min(t.size, c0 + _CHUNK)
        tau = t[c0:c1] - offset if offset else t[c0:c1].copy()
        edges[1:8] = tau.searchsorted(starts[1:], side="left")  # first sample of phases 1..7
        edges[8] = c1 - c0
        counts = edges[1:] - edges[:-1]
        tau -= starts.repeat(counts)
        tj = jerk.repeat(counts)
        tj *= tau
        A0, V0 = a0.repeat(counts), v0.repeat(counts)
        pk, vk, ak = p[c0:c1], v[c0:c1], a[c0:c1]
        x = tj / 6.0  # p0 + tau (v0 + tau (a0/2 + (tau j)/6))
        x += a0h.repeat(counts)
        x *= tau
        x += V0
        x *= tau
        np.add(p0.repeat(counts), x, out=pk)
        np.divide(tj, 2.0, out=x)  # v0 + tau (a0 + (tau j)/2)
        x += A0
        x *= tau
        np.add(V0, x, out=vk)
        np.add(A0, tj, out=ak)
        end = edges[7]  # from here on the profile has ended
        pk[end:], vk[end:], ak[end:] = p0[7], v0[7], a0[7]


def point_to_point(
    q0: ArrayLike, q1: ArrayLike, v_max: ArrayLike, a_max: ArrayLike, j_max: ArrayLike, dt: float = 0.002,
    v0: ArrayLike | None = None, a0: ArrayLike | None = None, v1: ArrayLike | None = None, a1: ArrayLike | None = None
) -> P2PTiming:
    """Jerk-limited, time-synchronised joint move q0 -> q1 with Ruckig, sampled at dt.

    Parameters
    ----------
    q0, q1 : (n,) start / target joint positions [m or rad].
    v_max, a_max, j_max : (n,) positive finite limits [/s, /s^2, /s^3].
    dt : [s] sampling period; the duration is a whole number of periods (Ruckig's
        Discrete duration discretisation).
    v0, a0, v1, a1 : (n,) start / target velocity and acceleration (default 0, rest).

    Returns
    -------
    P2PTiming; a null move (q0 == q1 at rest) has duration 0 and a single sample.

    Raises
    ------
    ValueError naming the argument and joint index for non-finite inputs or
    non-positive / non-finite limits.
    """
    q0 = _vector(q0, "q0")
    n = q0.size
    q1 = _vector(q1, "q1", n)
    zeros = np.zeros(n)
    v0, a0, v1, a1 = (zeros if x is None else _vector(x, name, n)
                      for x, name in ((v0, "v0"), (a0, "a0"), (v1, "v1"), (a1, "a1")))
    v_max = _limits(v_max, "v_max", n, allow_inf=False)
    a_max = _limits(a_max, "a_max", n, allow_inf=False)
    j_max = _limits(j_max, "j_max", n, allow_inf=False)
    dt = _period(dt)

    import ruckig

    inp = _ruckig_input(ruckig, q0, q1, v0, a0, v1, a1, v_max, a_max, j_max)
    traj = ruckig.Trajectory(n)
    try:
        res = ruckig.Ruckig(n, dt).calculate(inp, traj)
    except ruckig.RuckigError as exc:
        return _p2p_failure(f"ruckig error: {exc}", dt, n, v_max, a_max, j_max)
    if res not in (ruckig.Result.Working, ruckig.Result.Finished):
        return _p2p_failure(f"ruckig returned {res}", dt, n, v_max, a_max, j_max)
    t, q, qd, qdd = sample_ruckig(traj, dt, n)
    err = float(max(np.max(np.abs(q[-1] - q1)), np.max(np.abs(qd[-1] - v1)), np.max(np.abs(qdd[-1] - a1))))
    return P2PTiming(
        success=True, message=f"ruckig {res}; duration {traj.duration:.6f} s, {t.size} samples",
        duration=float(t[-1]), dt=dt, t=t, q=q, qd=qd, qdd=qdd,
        v_max=v_max, a_max=a_max, j_max=j_max, final_error=err,
    )


def with_dwell(move: P2PTiming, seconds: float) -> P2PTiming:
    """The move followed by ``seconds`` (rounded up to whole periods) at rest at its last
    position (velocity and acceleration zero): a dwell, e.g. the axes settling before a cut.
    A failed move or a zero dwell is returned as it is."""
    n = int(math.ceil(float(seconds) / move.dt - 1e-9)) if seconds > 0 else 0
    if not move.success or n == 0:
        return move
    K = len(move.t)
    t = np.concatenate([move.t, move.t[-1] + move.dt * np.arange(1, n + 1)])
    still = np.zeros((n, move.q.shape[1]))
    return replace(move, t=t, q=np.vstack([move.q, np.repeat(move.q[-1:], n, axis=0)]),
                   qd=np.vstack([move.qd, still]), qdd=np.vstack([move.qdd, still]), duration=float(t[-1]),
                   message=f"{move.message}; dwell {n * move.dt:.3f} s at the end ({K} + {n} samples)")


def _p2p_failure(message: str, dt: float, n: int, v_max: np.ndarray, a_max: np.ndarray, j_max: np.ndarray) -> P2PTiming:
    e, e2 = np.zeros(0), np.zeros((0, n))
    return P2PTiming(success=False, message=message, duration=float("nan"), dt=dt, t=e, q=e2,
                     qd=e2, qdd=e2, v_max=v_max, a_max=a_max, j_max=j_max, final_error=float("nan"))


# ---------------------------------------------------------------------------------------
# Concatenation
# ---------------------------------------------------------------------------------------

Segment = P2PTiming | PathTiming


def _check_seam(i: int, prev: Segment, nxt: Segment) -> None:
    """Raise ValueError if segment i does not start where segment i-1 ends."""
    dq = np.abs(prev.q[-1] - nxt.q[0])
    if np.any(dq > SEAM_POS_TOL):
        j = int(np.argmax(dq))
        raise ValueError(
            f"position discontinuity between segments {i - 1} and {i}: joint {j} ends at "
            f"{num(prev.q[-1][j])} and starts at {num(nxt.q[0][j])} (|diff| {dq[j]:.3e} > {SEAM_POS_TOL})"
        )
    dv = np.abs(prev.qd[-1] - nxt.qd[0])
    if np.any(dv > SEAM_VEL_TOL):
        j = int(np.argmax(dv))
        raise ValueError(
            f"velocity discontinuity between segments {i - 1} and {i}: joint {j} "
            f"{num(prev.qd[-1][j])} -> {num(nxt.qd[0][j])}"
        )


def _kept_ranges(segments: Sequence[Segment]) -> list[list[int]]:
    """[start, stop) sample range kept per segment: each seam sample is kept once.

    The seam sample belongs to the later segment's predecessor (the later one's first
    sample is dropped), except that a path segment keeps both its end samples.
    """
    ranges = [[0, len(seg.t)] for seg in segments]
    for i in range(1, len(segments)):
        if isinstance(segments[i], PathTiming) and not isinstance(segments[i - 1], PathTiming):
            ranges[i - 1][1] -= 1
        else:
            ranges[i][0] += 1
    return ranges


def concatenate(segments: Sequence[Segment], kinds: Sequence[SegmentKind] | None = None,
                joint_names: Sequence[str] = (), *, into_padding: bool = False) -> Trajectory:
    """Join timed segments, e.g. [approach P2P, path, retreat P2P], into one Trajectory.

    All segments must have succeeded, share dt and the joint count, and meet end to
    start within 1e-9 in position (and 1e-6 in velocity); otherwise ValueError. Times
    are continuous (segment i is offset by the durations of 0..i-1) and each seam
    sample appears once. segment labels are the list indices; s, sd, sdd are kept on
    path samples and NaN elsewhere. ``kinds`` (default: PathTiming segments are PATH, a
    point-to-point move before the first path segment APPROACH, after the last RETREAT, between
    two path segments RELOCATION) labels the segments of the returned Trajectory.

    ``into_padding``: when a path segment's q, qd, qdd are views into arrays of exactly the joined
    length at its place in them (time_parameterise_path pad_rows), the other segments are written
    into those arrays' free rows and they become the trajectory's (the path is not copied); the
    path segment must then not be concatenated again (its padding belongs to this trajectory).
    """
    if len(segments) == 0:
        raise ValueError("no segments to concatenate")
    for i, seg in enumerate(segments):
        if not seg.success:
            raise ValueError(f"segment {i} did not succeed: {seg.message}")
    dt, n = segments[0].dt, segments[0].q.shape[1]
    for i, seg in enumerate(segments):
        if abs(seg.dt - dt) > 1e-12 * dt:
            raise ValueError(f"segment {i} has dt = {seg.dt!r}, segment 0 has {dt!r}")
        if seg.q.shape[1] != n:
            raise ValueError(f"segment {i} has {seg.q.shape[1]} joints, segment 0 has {n}")
    for i in range(1, len(segments)):
        _check_seam(i, segments[i - 1], segments[i])

    durations = np.array([seg.duration for seg in segments], dtype=float)
    offsets = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    ranges = _kept_ranges(segments)
    rows = np.concatenate([[0], np.cumsum([b - a for a, b in ranges])])  # first output row of each segment
    parts = {k: [] for k in ("t", "segment", "s", "sd", "sdd")}
    for i, (seg, (a, b)) in enumerate(zip(segments, ranges)):
        parts["t"].append(offsets[i] + seg.t[a:b])
        parts["segment"].append(np.full(b - a, i, dtype=int))
        for k in ("s", "sd", "sdd"):
            parts[k].append(getattr(seg, k)[a:b] if isinstance(seg, PathTiming) else np.full(b - a, np.nan))
    out = {k: np.concatenate(v, axis=0) for k, v in parts.items()}
    host = _padded_path(segments, ranges, rows) if into_padding else None
    for k in ("q", "qd", "qdd"):
        if host is None:
            out[k] = np.concatenate([getattr(seg, k)[a:b] for seg, (a, b) in zip(segments, ranges)], axis=0)
            continue
        full = getattr(segments[host], k).base
        for i, (seg, (a, b)) in enumerate(zip(segments, ranges)):
            if i != host:
                full[rows[i]:rows[i + 1]] = getattr(seg, k)[a:b]
        out[k] = full
    steps = np.diff(out["t"])
    if steps.size and np.max(np.abs(steps - dt)) > 1e-9:
        raise ValueError("concatenated samples are not uniformly spaced by dt")
    if kinds is None:
        kinds = _default_kinds(segments)
    if len(kinds) != len(segments):
        raise ValueError(f"{len(kinds)} segment kinds for {len(segments)} segments")
    return Trajectory(dt=dt, duration=float(out["t"][-1]), segment_durations=durations,
                      segment_kinds=tuple(SegmentKind(k) for k in kinds), joint_names=tuple(joint_names), **out)


def _padded_path(segments: Sequence[Segment], ranges: Sequence[Sequence[int]], rows: np.ndarray) -> int | None:
    """Index of the path segment whose q, qd, qdd (kept rows) sit at their output rows in arrays
    of the joined length (time_parameterise_path pad_rows), or None."""
    total, n = int(rows[-1]), segments[0].q.shape[1]
    for i, seg in enumerate(segments):
        if not isinstance(seg, PathTiming):
            continue
        a, b = ranges[i]
        fits = True
        for x in (seg.q, seg.qd, seg.qdd):
            base, kept = x.base, x[a:b]
            fits = fits and (isinstance(base, np.ndarray) and base.shape == (total, n) and base.dtype == np.float64
                             and base.flags.c_contiguous and kept.strides == base.strides
                             and kept.ctypes.data - base.ctypes.data == int(rows[i]) * base.strides[0])
        if fits:
            return i
    return None


def _default_kinds(segments: Sequence[Segment]) -> list[SegmentKind]:
    paths = [i for i, seg in enumerate(segments) if isinstance(seg, PathTiming)]
    out = []
    for i, seg in enumerate(segments):
        if isinstance(seg, PathTiming):
            out.append(SegmentKind.PATH)
        elif not paths or i < paths[0]:
            out.append(SegmentKind.APPROACH)
        elif i > paths[-1]:
            out.append(SegmentKind.RETREAT)
        else:
            out.append(SegmentKind.RELOCATION)
    return out
