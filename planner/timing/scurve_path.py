"""Jerk-limited path timing: S-curves of the path coordinate s, one per path piece
(planner.timing.scurve; toppra has no jerk limit).

The path is cut into pieces over which the bounds P1, P2, P3 of the first three derivatives of
the cubic spline q(s) (interpolation.derivative_bounds) change little (:func:`path_pieces`); on
each piece constant limits V, A, J on ds/dt, d2s/dt2, d3s/dt3 keep every joint within its limits
(constraints.coordinate_limits). The speeds at the junctions between pieces come from a forward
and a backward pass with the exact distance an S-curve needs to change speed between zero
accelerations, d = (v0 + v1)/2 T, T = 2 sqrt(dv/J) (dv <= A^2/J) or dv/A + A/J; each piece is then
the 1-D time-optimal jerk-limited S-curve of s between its junction speeds, acceleration 0 at
every junction and at both ends (so that the seams with Ruckig moves are jerk-bounded too). This
is the look-ahead S-curve feed planning of CNC controllers, on the path coordinate: robust and
fast (no NLP, no iteration on a profile), but conservative where q'' or q''' matter (a fixed split
of the budgets instead of the exact trade-off, worst case over a piece) and with zero path
acceleration at every junction; benchmarks/bench_timing.py prints its cost against toppra.
"""
from __future__ import annotations

import math
import numpy as np
from numpy.typing import ArrayLike

from dynamics.trajectory import MotionLimits, Trajectory
from planner.timing import inputs
from planner.timing.constraints import (A_TOL, BIG, J_TOL, SD_TOL, V_TOL, coordinate_limits, feed_ratio, peak_ratio,
                                         shrunk)
from planner.timing.interpolation import derivative_bounds, initial_grid, joint_spline, path_kinematics
from planner.timing.results import PathTiming, PathTry, SampledPath, path_timing
from planner.timing.sampling import sample_chain
from planner.timing.scurve import SCurve, scurve, speed_change_time
from planner.verify import verify_trajectory

MERGE_TOL = 0.1  # a piece may lose this fraction of V, A or J against its best grid interval


def jerk_limited_path(
    s: ArrayLike,
    q: ArrayLike,
    v_max: ArrayLike,
    a_max: ArrayLike,
    j_max: ArrayLike,
    path_speed_max: float,
    dt: float = 0.002,
    grid_points: int | ArrayLike | None = None,
    *,
    bc_type: str = "not-a-knot",
    max_tries: int = 6,
    shrink: float = 0.99,
    min_grid_points: int = 200,
    pad_rows: tuple[int, int] = (0, 0),
    path_jerk_max: float = math.inf,
) -> PathTiming:
    """Jerk-limited rest-to-rest timing of the joint path q(s), sampled at dt (module docstring).

    Parameters
    ----------
    s, q, v_max, a_max, path_speed_max, dt, grid_points, bc_type, min_grid_points : as
        :func:`planner.timing.time_optimal_path` (the grid intervals are those of the derivative bounds).
    j_max : (n,) positive jerk limits [m/s^3 | rad/s^3] (inf allowed).
    max_tries, shrink : after a try whose sampled output violates a limit, the violated limits
        are shrunk by min(shrink, 0.999/r) (r = observed/limit).
    pad_rows : (before, after) >= 0: the sampled q, qd, qdd are then views into
        (before + K + after, n) arrays, whose free rows :func:`planner.timing.concatenate`
        (into_padding) fills with the moves to and from the path instead of copying the path.
    path_jerk_max : [m/s^3] a limit on the jerk of the path coordinate s (default inf): the
        tool's own jerk along the path (gentler starts and stops of a cut).

    Returns
    -------
    PathTiming (method 'jerk-scurve'), checked on the sampled output with planner.verify (third
    differences padded with rest, |jerk| <= j_max (1+1e-3)) and like the toppra timing for the
    velocity, acceleration and feed.
    """
    s, q, v_max, a_max, feed, dt = inputs.path_problem(s, q, v_max, a_max, path_speed_max, dt, max_tries)
    n = q.shape[1]
    j_max = inputs.limit_vector(j_max, "j_max", n, allow_inf=True)
    pad = inputs.pad_rows(pad_rows)
    grid = initial_grid(s, grid_points, min_grid_points)

    spline = joint_spline(s, q, bc_type)
    bounds = derivative_bounds(spline, grid)
    limits = MotionLimits(tuple(f"q{i}" for i in range(n)), np.full(n, -np.inf), np.full(n, np.inf), v_max, a_max,
                          j_max)
    scale_v, scale_a, scale_j, scale_f = np.ones(n), np.ones(n), np.ones(n), 1.0
    attempt = 0
    last = PathTry("no jerk-limited try made", v_max, a_max, feed, grid.size, j_used=j_max)
    for attempt in range(1, max_tries + 1):
        v_used, a_used, j_used, f_used = v_max * scale_v, a_max * scale_a, j_max * scale_j, feed * scale_f
        ranges, V, A, J = path_pieces(bounds, v_used, a_used, j_used, f_used)
        J = np.minimum(J, path_jerk_max)
        knots = np.array([grid[a] for a, _ in ranges] + [grid[-1]])
        u = junction_speeds(np.diff(knots), V, A, J)
        try:
            curves = _piece_curves(knots, u, V, A, J)
        except RuntimeError as exc:
            last = PathTry(str(exc), v_used, a_used, f_used, grid.size, j_used=j_used, n_pieces=len(ranges))
            break
        t, s_t, sd_t, sdd_t, c = sample_chain(curves, dt)
        s_t = np.clip(s_t, grid[0], grid[-1])
        s_t[0], s_t[-1] = grid[0], grid[-1]  # the ends are at rest with zero acceleration (the S-curve
        sd_t[[0, -1]] = sdd_t[[0, -1]] = 0.0  # targets); remove the float noise of the sampling
        out = None
        if pad != (0, 0):
            out = (np.empty((pad[0] + t.size + pad[1], n))[pad[0]:pad[0] + t.size],
                   np.empty((pad[0] + t.size + pad[1], n))[pad[0]:pad[0] + t.size],
                   np.empty((pad[0] + t.size + pad[1], n))[pad[0]:pad[0] + t.size])
        q_t, qd_t, qdd_t = path_kinematics(spline, s_t, sd_t, sdd_t, out=out)
        nan = np.full(t.size, np.nan)
        tr = Trajectory(dt=dt, duration=float(t[-1]), t=t, q=q_t, qd=qd_t, qdd=qdd_t, segment=np.zeros(t.size, int),
                        s=nan, sd=nan, sdd=nan, segment_durations=np.array([t[-1]]))
        check = verify_trajectory(tr, limits, kinds=("velocity", "acceleration", "jerk"))
        rv = np.maximum(check.peak_velocity, peak_ratio(qd_t, v_max))
        ra = np.maximum(check.peak_acceleration, peak_ratio(qdd_t, a_max))
        rj = check.peak_jerk
        rs = feed_ratio(s_t, sd_t, dt, feed)
        over_v, over_a, over_j = rv > 1 + V_TOL, ra > 1 + A_TOL, rj > 1 + J_TOL
        ok = not (over_v.any() or over_a.any() or over_j.any() or rs > 1 + SD_TOL)
        head = "limits satisfied on the sampled output" if ok else "sampled output violates limits"
        msg = (f"{head} after {attempt} jerk-limited tries, {len(ranges)} path pieces; peak ratios: velocity "
               f"{np.max(rv):.6f}, acceleration {np.max(ra):.6f}, jerk {np.max(rj):.6f}, feed {rs:.6f}")
        last = PathTry(msg, v_used, a_used, f_used, grid.size, SampledPath(t, s_t, sd_t, sdd_t, q_t, qd_t, qdd_t, c),
                       rv, ra, rs, j_used, rj, len(ranges))
        if ok:
            break
        scale_v, scale_a, scale_j = (shrunk(scale_v, over_v, rv, shrink), shrunk(scale_a, over_a, ra, shrink),
                                     shrunk(scale_j, over_j, rj, shrink))
        if rs > 1 + SD_TOL:
            scale_f *= min(shrink, 0.999 / rs)
    return path_timing(last, attempt, dt, v_max, a_max, feed, n, "jerk-scurve", j_max)


def path_pieces(bounds: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray,
                feed: float) -> tuple[list[tuple[int, int]], np.ndarray, np.ndarray, np.ndarray]:
    """Greedy merge of grid intervals into pieces: [(first, stop) interval ranges] and the
    piece limits (V, A, J) each (P,), from the worst-case derivative bounds (3, M, n) over each piece.

    A piece starting at interval i takes intervals i+1, i+2, ... while the limits of the merged
    bounds (their running maximum) stay within MERGE_TOL of the best limits of its intervals
    taken one by one (their running maximum). The candidates ahead of i are evaluated together,
    in windows that double until the piece ends; each window evaluates only its new rows (the
    running maxima continued from the previous window's last row; the limits are row-wise).
    """
    P1, P2, P3 = bounds
    indiv = np.stack(coordinate_limits(P1, P2, P3, v, a, j, feed), axis=-1)  # (M, 3)
    ranges, lims = [], []
    i, M = 0, P1.shape[0]
    while i < M:
        w, done, parts = 32, i, []  # rows i..done-1 evaluated: their limits in parts
        last: list[np.ndarray] | None = None
        while True:
            stop = min(M, i + w)
            his = [np.maximum.accumulate(P[done:stop], axis=0) for P in (P1, P2, P3)]
            if last is not None:
                his = [np.maximum(h, hl, out=h) for h, hl in zip(his, last)]
            last = [h[-1] for h in his]
            parts.append(np.stack(coordinate_limits(his[0], his[1], his[2], v, a, j, feed), axis=-1))
            cand = parts[0] if len(parts) == 1 else np.concatenate(parts)  # merged i..k, k = i..stop-1
            done = stop
            best = np.maximum.accumulate(indiv[i:stop], axis=0)
            fail = np.flatnonzero(np.any(cand[1:] < (1.0 - MERGE_TOL) * best[1:], axis=1))
            if fail.size or stop == M:
                k = i + 1 + int(fail[0]) if fail.size else M
                break
            w *= 2
        ranges.append((i, k))
        lims.append(cand[k - 1 - i])
        i = k
    L = np.array(lims)
    return ranges, L[:, 0], L[:, 1], L[:, 2]


def _reach(v0: float, length: float, A: float, J: float, cap: float) -> float:
    """Largest v in [v0, cap] reachable from v0 over length [m]: (v0 + v)/2 T(v - v0) <= length."""
    def dist(v: float) -> float:
        return 0.5 * (v0 + v) * float(speed_change_time(v - v0, A, J))

    if cap <= v0 or dist(cap) <= length:
        return cap
    lo, hi = v0, cap
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if dist(mid) <= length else (lo, mid)
    return lo


def junction_speeds(lengths: np.ndarray, V: np.ndarray, A: np.ndarray, J: np.ndarray) -> np.ndarray:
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


def _piece_curves(knots: np.ndarray, u: np.ndarray, V: np.ndarray, A: np.ndarray, J: np.ndarray) -> list[SCurve]:
    """The S-curve of s over each piece (junction speed -> junction speed, zero acceleration at
    every junction); raises RuntimeError naming the piece."""
    curves = []
    for k in range(len(V)):
        Vk = min(float(V[k]), BIG)
        try:
            curves.append(scurve(knots[k], knots[k + 1] - knots[k], min(u[k], Vk), min(u[k + 1], Vk), Vk,
                                 float(A[k]), float(J[k])))
        except ValueError as exc:
            raise RuntimeError(f"no S-curve on path piece {k}: {exc}") from None
    return curves
