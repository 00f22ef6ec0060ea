"""Joint waypoints whose interpolating cubic spline stays within the joint bounds (issue 15 item 1).

The time law (planner.timing) moves the joints along the not-a-knot cubic spline q(sigma)
through the waypoints' joints (scipy ``CubicSpline``), and every timed sample is q(sigma(t)) of
that spline, sigma(t) within [sigma_0, sigma_N]. So the trajectory stays within a joint's bounds
exactly when the spline does, and the spline's extremes are known in closed form: on each interval
the cubic c0 h^3 + c1 h^2 + c2 h + c3 takes its extremes at the interval's ends or at the roots of
3 c0 h^2 + 2 c1 h + c2 inside it (:func:`spline_extremes`).

Why the spline crosses a bound that every waypoint keeps (the crossing is the time law's
interpolation, not the smoothing: the smoothing QP holds every waypoint within the bounds by its
box constraints, and without smoothing the same happens): the optimiser puts a joint on its bound
over a run of waypoints (the stiffest configuration presses against it) and the joint leaves the
run with a jump of its second difference (its "curvature"); a cubic spline through such data
rings, like the spline of max(0, x) at integer x, which reaches -0.085 (a tenth of the slope
change times the spacing) before the kink. On the example paths the NLP's a4 sits on its -88 deg
bound and the spline went 1e-8 .. 5e-7 rad beyond it; with the optimiser's bounds shrunk by a
1e-5 rad margin (tried first) the deflection index still crossed by 2.8e-5 rad (a4 leaves the
bound at up to 2 deg per waypoint, so the ring is 3.8e-5 rad deep): no fixed margin covers every
index and spacing. Clipping the samples would put a kink into the trajectory (an acceleration
impulse the jerk check rejects). Instead the waypoint joints are moved inward where their spline
would cross, by :func:`keep_within_bounds`: the joints of the two waypoints of an interval whose
spline leaves [lower, upper] are moved inward by 1.5 x the excess (the two cardinal functions of
an interval sum to about 1 on it, so this lifts the spline there by about the excess; the lift
itself rings a fifth as deep one interval further), the spline is rebuilt and checked again, until
no interval crosses (4 rounds for max(0, x)). The optimiser's bounds are the description's: a
joint may stay on its bound where the spline does not cross it. The redundant joints are free at
a fixed tool pose, so the caller recomputes the legs by inverse kinematics and the waypoints' tool
poses stay exact; the changes are of the size of the excess (micro-radians), which costs a
negligible index.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

BC_TYPE = "not-a-knot"  # as planner.timing's default (planner.timing.interpolation.joint_spline)
LIFT = 1.5  # move by this multiple of the excess
MAX_ROUNDS = 50
TOL = 1e-12  # [m | rad] excess below this is float rounding (planner.verify allows 1e-9)


def spline_extremes(x: ArrayLike, y: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(min, max), each (M, n): the exact extremes of the not-a-knot cubic spline through
    (x (M+1,), y (M+1, n)) on each of its M intervals."""
    x = np.asarray(x, float)
    y = np.asarray(y, float).reshape(len(x), -1)
    if len(x) < 2:
        return y[:0].copy(), y[:0].copy()
    c = CubicSpline(x, y, bc_type=BC_TYPE).c  # (4, M, n): c[0] h^3 + c[1] h^2 + c[2] h + c[3]
    h = np.diff(x)[:, None]
    lo, hi = np.minimum(y[:-1], y[1:]), np.maximum(y[:-1], y[1:])
    a, b, cc = 3.0 * c[0], 2.0 * c[1], c[2]  # derivative a t^2 + b t + cc
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = b * b - 4.0 * a * cc
        sq = np.sqrt(np.maximum(disc, 0.0))
        quad = np.abs(a) > 1e-300
        roots = [np.where(quad, (-b + sq) / (2.0 * a), np.where(b != 0, -cc / b, np.nan)),
                 np.where(quad, (-b - sq) / (2.0 * a), np.nan)]
    for t in roots:
        ok = (disc >= 0) & np.isfinite(t) & (t > 0) & (t < h)
        t = np.where(ok, t, 0.0)
        v = ((c[0] * t + c[1]) * t + c[2]) * t + c[3]
        lo = np.where(ok, np.minimum(lo, v), lo)
        hi = np.where(ok, np.maximum(hi, v), hi)
    return lo, hi


@dataclass(frozen=True, eq=False)
class BoundedJoints:
    """Result of :func:`keep_within_bounds`: success (the spline within the bounds), message, the
    moved waypoint joints y (N, n), the largest move [m | rad] per column, the waypoints moved, the
    rounds taken and the largest excess of the spline before (>= 0, per column)."""

    success: bool
    message: str
    y: np.ndarray
    max_shift: np.ndarray
    moved: tuple[int, ...]
    n_rounds: int
    excess_before: np.ndarray


def _excess(x: np.ndarray, y: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(below, above) (M, n) >= 0: how far the spline's interval extremes pass lower / upper."""
    mn, mx = spline_extremes(x, y)
    below, above = lower - mn, mx - upper
    return np.where(below > TOL, below, 0.0), np.where(above > TOL, above, 0.0)


def keep_within_bounds(x: ArrayLike, y: ArrayLike, lower: ArrayLike, upper: ArrayLike,
                       max_rounds: int = MAX_ROUNDS) -> BoundedJoints:
    """Move the waypoint values y (N, n) inward until their not-a-knot cubic spline over x (N,)
    stays within [lower, upper] (n,) on every interval (see the module docstring).

    y must lie within the bounds at every waypoint. Infinite bounds are never crossed. Returns
    :class:`BoundedJoints` (success False when ``max_rounds`` rounds did not suffice; y then holds
    the last values, still within the bounds at every waypoint)."""
    x = np.asarray(x, float)
    y0 = np.asarray(y, float).reshape(len(x), -1)
    n = y0.shape[1]
    lower = np.broadcast_to(np.asarray(lower, float), (n,))
    upper = np.broadcast_to(np.asarray(upper, float), (n,))
    if np.any(y0 < lower) or np.any(y0 > upper):
        raise ValueError("keep_within_bounds: the waypoint values must lie within the bounds")
    y = y0.copy()
    below, above = _excess(x, y, lower, upper)
    before = np.concatenate([below, above]).max(axis=0) if len(below) else np.zeros(n)
    rounds = 0
    while (below.any() or above.any()) and rounds < max_rounds:
        rounds += 1
        for ex, sign in ((below, 1.0), (above, -1.0)):
            move = np.zeros_like(y)  # the largest lift each waypoint needs from its two intervals
            move[:-1] = np.maximum(move[:-1], ex)
            move[1:] = np.maximum(move[1:], ex)
            y += sign * LIFT * move
        y = np.clip(y, lower, upper)
        below, above = _excess(x, y, lower, upper)
    ok = not (below.any() or above.any())
    shift = np.abs(y - y0)
    moved = tuple(int(k) for k in np.flatnonzero(shift.max(axis=1) > 0))
    msg = (f"spline within the bounds; {len(moved)} waypoint(s) moved inward by up to {shift.max():.3g} "
           f"in {rounds} round(s)" if ok else
           f"the spline still crosses a bound by {max(below.max(), above.max()):.3g} after {rounds} rounds")
    return BoundedJoints(ok, msg, y, shift.max(axis=0), moved, rounds, before)


def bounded_stretches(x: ArrayLike, y: ArrayLike, ranges: tuple[tuple[int, int], ...], lower: ArrayLike,
                      upper: ArrayLike, max_passes: int = 5) -> BoundedJoints:
    """:func:`keep_within_bounds` on each [first, stop) range of waypoints, each its own spline
    (the time law's stretches between corners, which share their corner waypoint): repeated over
    all ranges until a pass moves nothing (a corner moved for one stretch changes its neighbour's)."""
    x = np.asarray(x, float)
    y0 = np.asarray(y, float).reshape(len(x), -1)
    y = y0.copy()
    before = None
    rounds, ok = 0, True
    for _ in range(max_passes):
        moved_any, ok = False, True
        for a, b in ranges:
            r = keep_within_bounds(x[a:b], y[a:b], lower, upper)
            before = r.excess_before if before is None else np.maximum(before, r.excess_before)
            rounds += r.n_rounds
            ok = ok and r.success
            if r.moved:
                y[a:b] = r.y
                moved_any = True
        if not moved_any:
            break
    success = ok and not moved_any
    shift = np.abs(y - y0)
    moved = tuple(int(k) for k in np.flatnonzero(shift.max(axis=1) > 0))
    msg = (f"spline within the bounds; {len(moved)} waypoint(s) moved inward by up to {shift.max():.3g} "
           f"in {rounds} round(s)" if success else "the spline still crosses a joint bound after moving the waypoints")
    return BoundedJoints(success, msg, y, shift.max(axis=0), moved, rounds,
                         before if before is not None else np.zeros(y.shape[1]))
