"""Path interpolation: the cubic spline q(s) through the waypoints, its derivatives, the grid.

The joint path is scipy's ``CubicSpline(s, q, bc_type)`` (toppra's ``SplineInterpolator`` is the
same spline); everything here goes through its public call ``spline(s, nu)``. A path q(s) timed
by s(t) moves the joints by the chain rule qd = q'(s) sd, qdd = q''(s) sd^2 + q'(s) sdd.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from planner.timing.inputs import vector

# spline(s, nu): the nu-th derivative at s, (K, m) -- scipy's PPoly and toppra's interpolators
PathFunction = Callable[[np.ndarray, int], np.ndarray]


def joint_spline(s: np.ndarray, q: np.ndarray, bc_type: str = "not-a-knot") -> CubicSpline:
    """The cubic spline q(s) (N,) x (N, n) -> (n,) with the given boundary condition."""
    return CubicSpline(s, q, bc_type=bc_type)


def path_kinematics(spline: PathFunction, s: np.ndarray, sd: np.ndarray, sdd: np.ndarray, n: int | None = None,
                    out: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, qdd), each (K, n), of the path q(s) timed by s(t): q(s), q'(s) sd and
    q''(s) sd^2 + q'(s) sdd (chain rule) for s, sd, sdd (K,) [path unit, /s, /s^2]; the first n
    columns of the spline (all by default). ``out``: three float64 (K, n) arrays to write into
    (e.g. views into larger arrays), else new ones."""
    s, sd, sdd = (np.asarray(v, dtype=float) for v in (s, sd, sdd))
    if s.ndim != 1 or sd.shape != s.shape or sdd.shape != s.shape:
        raise ValueError(f"s, sd, sdd must be 1-D of one length, got {s.shape}, {sd.shape}, {sdd.shape}")
    q = spline(s, 0)[:, :n]
    dq = spline(s, 1)[:, :n]
    ddq = spline(s, 2)[:, :n]
    qd = dq * sd[:, None]
    qdd = ddq * (sd**2)[:, None] + dq * sdd[:, None]
    if out is None:
        return q, qd, qdd
    if any(x.shape != q.shape or x.dtype != np.float64 for x in out):
        raise ValueError(f"out must be three float64 arrays of shape {q.shape}")
    for dst, src in zip(out, (q, qd, qdd)):
        dst[...] = src
    return out


def derivative_bounds(spline: CubicSpline, grid: np.ndarray, sub: int = 4) -> np.ndarray:
    """(3, M, n): max over each of the M grid intervals of |q'|, |q''|, |q'''| of the spline,
    from sub+1 points per interval (ends included)."""
    u = np.linspace(0.0, 1.0, sub + 1)
    pts = (grid[:-1, None] + np.diff(grid)[:, None] * u[None, :]).ravel()
    m = grid.size - 1
    return np.stack([np.abs(spline(pts, nu)).reshape(m, sub + 1, -1).max(axis=1) for nu in (1, 2, 3)])


def initial_grid(s: np.ndarray, grid_points: int | ArrayLike | None, min_points: int) -> np.ndarray:
    """Gridpoints [m] from the waypoints s (toppra's gridpoints, the jerk method's intervals).

    None: the waypoints, each interval split uniformly so that there are >= min_points.
    int: that many uniform points on [s0, sN]. array: used as given (must span [s0, sN]).
    """
    if grid_points is None:
        m = max(1, math.ceil((min_points - 1) / (s.size - 1)))
        frac = np.arange(m) / m
        inner = (s[:-1, None] + np.diff(s)[:, None] * frac[None, :]).ravel()
        return np.append(inner, s[-1])
    if isinstance(grid_points, int | float | np.number):
        n = int(grid_points)
        if n < 2:
            raise ValueError(f"grid_points = {grid_points!r} must be >= 2")
        g = np.linspace(s[0], s[-1], n)
        g[0], g[-1] = s[0], s[-1]
        return g
    g = vector(grid_points, "grid_points")
    if g[0] != s[0] or g[-1] != s[-1] or np.any(np.diff(g) <= 0.0):
        raise ValueError("grid_points must be strictly increasing from s[0] to s[-1]")
    return g


def densify(grid: np.ndarray) -> np.ndarray:
    """Insert the midpoint of every grid interval (2N-1 points)."""
    out = np.empty(2 * grid.size - 1)
    out[0::2] = grid
    out[1::2] = 0.5 * (grid[:-1] + grid[1:])
    return out
