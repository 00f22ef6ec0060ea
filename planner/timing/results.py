"""The result objects of the timing functions (scipy.optimize style: success, message, counts)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.timing.constraints import A_TOL, J_TOL, SD_TOL, V_TOL


@dataclass(frozen=True, eq=False)
class PathTiming:
    """Result of :func:`planner.timing.time_optimal_path` or :func:`planner.timing.jerk_limited_path`.

    Sampled arrays have K samples at t_k = k*dt, k = 0..K-1; t[-1] == duration.

    Attributes
    ----------
    success, message : outcome; success means every check on the sampled output passed.
    n_tries : number of solves made (retries shrink limits / densify the grid).
    duration : [s] total time, a whole number of periods dt.
    dt : [s] sampling period.
    t : (K,) [s].  s, sd, sdd : (K,) path parameter [m], [m/s], [m/s^2].
    q, qd, qdd : (K, n) joint positions, velocities, accelerations (analytic:
        q(s), q'(s) sd, q''(s) sd^2 + q'(s) sdd; qdd is piecewise continuous).
    v_max, a_max, path_speed_max : the limits requested.
    v_max_used, a_max_used, path_speed_max_used : the limits handed to the algorithm in the
        last try (<= requested).
    n_gridpoints : grid size of the last try.
    time_scale : the algorithm's duration / returned duration (<= 1, the stretch to whole dt).
    peak_ratio_v, peak_ratio_a : (n,) max over samples of |qd|/v_max and |qdd|/a_max,
        each the worst of the analytic samples and the finite differences of q.
    peak_ratio_sd : max of sd / path_speed_max (analytic and finite differences of s).
    j_max, j_max_used, peak_ratio_j : (n,) jerk limits requested / used in the last try and
        max over the third differences of q (padded with rest) / j_max; None for toppra.
    method : 'toppra' or 'jerk-scurve'.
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
class SampledPath:
    """One try's sampled output: t (K,) [s], s, sd, sdd (K,), q, qd, qdd (K, n), and the
    stretch time_scale (<= 1) of the algorithm's profile to whole periods."""

    t: np.ndarray
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    time_scale: float


@dataclass(frozen=True, eq=False)
class PathTry:
    """One try of a path timing: the limits it used, the grid size, its text and, if the
    algorithm returned a profile, the sampled output and its peak ratios (velocity (n,),
    acceleration (n,), feed, jerk (n,) or None)."""

    message: str
    v_used: np.ndarray
    a_used: np.ndarray
    f_used: float
    n_grid: int
    sampled: SampledPath | None = None
    ratio_v: np.ndarray | None = None
    ratio_a: np.ndarray | None = None
    ratio_sd: float = float("nan")
    j_used: np.ndarray | None = None
    ratio_j: np.ndarray | None = None
    n_pieces: int = 0

    @property
    def within_limits(self) -> bool:
        """The sampled output exists and every peak ratio is within its tolerance."""
        if self.sampled is None or self.ratio_v is None or self.ratio_a is None:
            return False
        ok = bool(np.all(self.ratio_v <= 1 + V_TOL) and np.all(self.ratio_a <= 1 + A_TOL)
                  and self.ratio_sd <= 1 + SD_TOL)
        return ok and (self.j_used is None or (self.ratio_j is not None and bool(np.all(self.ratio_j <= 1 + J_TOL))))


def path_timing(last: PathTry, attempts: int, dt: float, v_max: np.ndarray, a_max: np.ndarray, feed: float,
                n: int, method: str, j_max: np.ndarray | None = None) -> PathTiming:
    """Assemble PathTiming from the last try (empty arrays if the algorithm never returned a profile)."""
    sp = last.sampled
    if sp is None or last.ratio_v is None or last.ratio_a is None:
        e, e2 = np.zeros(0), np.zeros((0, n))
        sp = SampledPath(e, e, e, e, e2, e2, e2, float("nan"))
        rv, ra, rs = np.full(n, np.nan), np.full(n, np.nan), float("nan")
        duration = float("nan")
    else:
        rv, ra, rs = last.ratio_v, last.ratio_a, last.ratio_sd
        duration = float(sp.t[-1])
    return PathTiming(
        success=last.within_limits, message=last.message, n_tries=attempts, duration=duration, dt=dt,
        t=sp.t, s=sp.s, sd=sp.sd, sdd=sp.sdd, q=sp.q, qd=sp.qd, qdd=sp.qdd,
        v_max=v_max, a_max=a_max, path_speed_max=feed,
        v_max_used=last.v_used, a_max_used=last.a_used, path_speed_max_used=last.f_used,
        n_gridpoints=int(last.n_grid), time_scale=float(sp.time_scale),
        peak_ratio_v=rv, peak_ratio_a=ra, peak_ratio_sd=float(rs),
        j_max=j_max, j_max_used=last.j_used, peak_ratio_j=last.ratio_j, method=method, n_pieces=last.n_pieces,
    )


@dataclass(frozen=True, eq=False)
class P2PTiming:
    """Result of :func:`planner.timing.point_to_point`.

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


Segment = P2PTiming | PathTiming
