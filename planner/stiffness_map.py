"""Stiffness map: the best index over a grid of tool positions (thesis sec. 3.3.2, Fig. 22).

Thesis, Fig. 22: the workspace around point A (a 200 x 200 mm square centred on A, tool height
and orientation held as at A) is searched with DE for the best stiffness (objective Eq. 60)
with the carriage l1 locked at its value of the 10-DOF optimum at A ("the other points are
searched for in joint spaces of 9 degrees of freedom due to the fixed carriage position").

Here every point takes the thesis DE (:func:`planner.redundancy.global_search`) over the free
serial joints with l1 fixed, refined by the NLP (:class:`planner.redundancy.NLPRefiner`); the
better feasible of the two is kept. Pure functions of a warm :class:`planner.plan.Planner` and a
list of points, so a caller may split a grid into tasks (each point is seeded by its own
global grid number, so the split does not change any value).
"""
from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from dynamics.errors import Cancelled
from planner.global_search import global_search

if TYPE_CHECKING:
    from planner.warm import Planner


@dataclass(frozen=True)
class MapAnchor:
    """The 10-DOF optimum at the map's centre (point A): its joints [SI] and index."""

    success: bool
    message: str
    q: np.ndarray
    index: float
    locked: tuple[str, ...]


@dataclass(frozen=True)
class StiffnessMapResult:
    """Per point (M): best index (NaN where unreachable), the joints (M, n) SI, success, method."""

    index: np.ndarray
    q: np.ndarray
    success: np.ndarray
    method: tuple[str, ...]
    message: str
    nfev: int


def grid_points(center: np.ndarray | list[float], size: float, n: int) -> np.ndarray:
    """(n*n, 3) tool positions [m] of an n x n grid of side ``size`` [m] centred on ``center``
    in the global x-y plane (z held); row-major: x varies fastest (point k = i_y * n + i_x)."""
    if n < 1:
        raise ValueError(f"grid: {n} points per side must be >= 1")
    c = np.asarray(center, float)
    off = np.linspace(-size / 2, size / 2, n) if n > 1 else np.zeros(1)
    X, Y = np.meshgrid(c[0] + off, c[1] + off)
    return np.column_stack([X.ravel(), Y.ravel(), np.full(n * n, c[2])])


def map_anchor(planner: Planner, p_center: np.ndarray, R: np.ndarray, seed: int,
               locked: tuple[str, ...] = ("l1",)) -> MapAnchor:
    """DE over all serial joints at the centre, refined by the NLP (thesis Fig. 21)."""
    rb = planner.robot
    de = global_search(planner.ev, np.asarray(p_center, float), R, rb.lower, rb.upper, seed=seed)
    if not de.success:
        return MapAnchor(False, f"centre unreachable: {de.message}", de.q, float("nan"), locked)
    an = planner.nlp.solve(de.q, np.asarray(p_center, float), R, rb.lower, rb.upper)
    best = an if (an.success and an.index >= de.index) else de
    return MapAnchor(True, best.message, best.q, float(best.index), locked)


def stiffness_map(planner: Planner, points: np.ndarray, R: np.ndarray, anchor: MapAnchor, seed: int, first: int = 0,
                  cancel: Callable[[], bool] | None = None) -> StiffnessMapResult:
    """Best index at each tool position of ``points`` (M, 3) [m] with orientation R and the
    ``anchor.locked`` joints at the anchor's values. ``first`` is the global number of
    points[0] in its grid (the seed of point k is seed + first + k). ``cancel()`` returning
    True stops between points (dynamics.errors.Cancelled)."""
    rb = planner.robot
    names = rb.joint_names
    fixed = {names.index(nm): float(anchor.q[names.index(nm)]) for nm in anchor.locked}
    lo, hi = rb.lower.copy(), rb.upper.copy()
    for k, v in fixed.items():
        lo[k] = hi[k] = v
    P = np.atleast_2d(np.asarray(points, float))
    M = len(P)
    idx = np.full(M, np.nan)
    Q = np.full((M, rb.n_serial), np.nan)
    ok = np.zeros(M, bool)
    methods = []
    nfev0 = planner.ev.nfev
    for k, p in enumerate(P):
        if cancel is not None and cancel():
            raise Cancelled("stiffness map cancelled")
        de = global_search(planner.ev, p, R, lo, hi, seed=seed + first + k, fixed=fixed)
        cands = [de] if de.success else []
        if de.success:
            r = planner.nlp.solve(de.q, p, R, lo, hi)
            if r.success:
                cands.append(r)
        if cands:
            best = max(cands, key=lambda c: c.index)
            idx[k], Q[k], ok[k] = best.index, best.q, True
            methods.append("de+nlp" if best is not de else "de")
        else:
            methods.append("unreachable")
    n_bad = int(M - ok.sum())
    msg = f"{M} points, {n_bad} unreachable" if n_bad else f"{M} points"
    return StiffnessMapResult(idx, Q, ok, tuple(methods), msg, planner.ev.nfev - nfev0)
