"""Constraints: the joint limits mapped onto the path coordinate, and the checks of a sampled
output against the limits (the tolerances, finite differences, peak ratios).

Both path algorithms enforce their limits on a grid only (toppra at its gridpoints, the jerk
method from derivative bounds at a few points per interval), so every sampled output is checked
here and a try that violates a limit is repeated with shrunk limits (:func:`shrunk`)."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

# Relative tolerances of the checks on the sampled output.
V_TOL = 1e-6  # joint velocity
A_TOL = 1e-3  # joint acceleration (finite differences / analytic)
SD_TOL = 1e-6  # tool feed ds/dt
J_TOL = 1e-3  # jerk (the jerk-limited path)

V_SHARE = 0.5  # share of a (of j) that the terms q'' sd^2 (q''' sd^3) may use at the speed V
A_SHARE = 0.75  # share of j that q''' sd^3 + 3 q'' sd sdd may use at V and A
BIG = 1e9  # finite stand-in for an unbounded path-coordinate limit (the S-curves need finite ones)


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


def peak_ratio(x: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Per column max |x| / limit (0 for an infinite limit)."""
    x = np.asarray(x).reshape(len(x), -1)
    if x.shape[0] == 0:
        return np.zeros(x.shape[1])
    return column_abs_max(x) / limit


def fd_velocity(x: np.ndarray, dt: float) -> np.ndarray:
    """Forward differences (x[k+1]-x[k])/dt: mean velocity over each period."""
    return np.diff(x, axis=0) / dt


def fd_acceleration(x: np.ndarray, dt: float) -> np.ndarray:
    """Central second differences of x, padded with the end values (at rest outside)."""
    xp = np.concatenate([x[:1], x, x[-1:]], axis=0)
    return (xp[2:] - 2.0 * xp[1:-1] + xp[:-2]) / dt**2


def feed_ratio(s: np.ndarray, sd: np.ndarray, dt: float, feed: float) -> float:
    """max of ds/dt over the analytic sd and the forward differences of s, over the feed."""
    return max(float(np.max(sd)), float(np.max(fd_velocity(s, dt)))) / feed


def shrunk(scale: np.ndarray, over: np.ndarray, ratio: np.ndarray, shrink: float) -> np.ndarray:
    """The limit scales of the next try: each violated one (over) times min(shrink, 0.999/ratio)."""
    return np.where(over, scale * np.minimum(shrink, 0.999 / np.maximum(ratio, 1.0)), scale)


def coordinate_limits(P1: np.ndarray, P2: np.ndarray, P3: np.ndarray, v: np.ndarray, a: np.ndarray, j: np.ndarray,
                      feed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Limits (V, A, J) of sd, sdd, sddd that keep every joint within v, a, j for derivative
    bounds P1, P2, P3 (..., n) of q(s), by the chain rule qd = q' sd, qdd = q'' sd^2 + q' sdd,
    qddd = q''' sd^3 + 3 q'' sd sdd + q' sddd and the triangle inequality:
    V = min(feed, v/P1, sqrt(V_SHARE a/P2), cbrt(V_SHARE j/P3)),
    A = min((a - P2 V^2)/P1, (A_SHARE j - P3 V^3)/(3 P2 V)), J = (j - P3 V^3 - 3 P2 V A)/P1
    (minimum over the joints). Returns arrays of shape P1.shape[:-1]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        def lim(num: ArrayLike, den: np.ndarray) -> np.ndarray:  # num/den per joint, inf where den == 0 or num == inf
            return np.where(den > 0, np.asarray(num) / np.where(den > 0, den, 1.0), np.inf)

        V = np.minimum.reduce([lim(v, P1), np.sqrt(lim(V_SHARE * a, P2)), np.cbrt(lim(V_SHARE * j, P3))])
        V = np.minimum(np.min(V, axis=-1), feed)
        Vn = V[..., None]
        A = np.minimum(lim(a - P2 * Vn**2, P1), lim(A_SHARE * j - P3 * Vn**3, 3.0 * P2 * Vn))
        A = np.minimum(np.min(A, axis=-1), BIG)
        J = lim(j - P3 * Vn**3 - 3.0 * P2 * Vn * A[..., None], P1)
        J = np.minimum(np.min(J, axis=-1), BIG)
    return V, A, J
