"""Sampling at the servo period: every output lies on the grid t_k = k dt.

A path profile of duration T is stretched to T' = ceil(T/dt) dt >= T (:func:`whole_periods`;
stretching time by a factor >= 1 only lowers velocities, accelerations and jerks); Ruckig moves
already last a whole number of periods (``DurationDiscretization.Discrete``). Ruckig trajectories
are sampled through ruckig's public ``Trajectory.at_time``, the path's S-curves by their own
closed form (planner.timing.scurve)."""
from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import chain
from typing import TYPE_CHECKING

import numpy as np

from planner.timing.scurve import SCurve, evaluate

if TYPE_CHECKING:
    from ruckig import Trajectory as RuckigTrajectory


def whole_periods(T: float, dt: float) -> tuple[np.ndarray, float]:
    """(t, c): the sample times t = k dt, k = 0..K, K = ceil(T/dt) (>= 1), and the time scale
    c = T / (K dt) <= 1 that maps them onto the profile's own time tau = c t."""
    K = max(1, math.ceil(T / dt - 1e-9))
    return np.arange(K + 1) * dt, T / (K * dt)


def sample_ruckig(traj: RuckigTrajectory, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p, v, a), each (K, n), of a ruckig.Trajectory at the times (K,) [s] from its start (its
    final state beyond its end), by ``Trajectory.at_time``."""
    n, K = int(traj.degrees_of_freedom), len(times)
    flat = chain.from_iterable(chain.from_iterable(map(traj.at_time, np.asarray(times, dtype=float).tolist())))
    state = np.fromiter(flat, dtype=float, count=3 * n * K).reshape(K, 3, n)  # at_time: ([p], [v], [a]) per time
    return state[:, 0], state[:, 1], state[:, 2]


def sample_move(traj: RuckigTrajectory, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, q, qd, qdd) of a ruckig.Trajectory at k dt, k = 0..K = round(T/dt), the last sample
    exactly at its end T (a Discrete duration is a whole number of periods)."""
    T = float(traj.duration)
    t = np.arange(int(round(T / dt)) + 1) * dt
    t[-1] = T
    q, qd, qdd = sample_ruckig(traj, t)
    return t, q, qd, qdd


def sample_chain(curves: Sequence[SCurve], dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Sample S-curves (planner.timing.scurve) run one after the other at whole periods, the chain
    (of total duration T) stretched to T' = ceil(T/dt) dt: (t, x, xd, xdd, time_scale = T/T')."""
    durations = np.array([c.duration for c in curves])
    T = float(np.sum(durations))
    t, c = whole_periods(T, dt)
    tau = np.minimum(t * c, T)
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    # tau is sorted: curve k holds the samples starts[k] <= tau < starts[k+1] (the last one also
    # those at its end), a slice
    groups = np.append(np.searchsorted(tau, starts[:-1], side="left"), tau.size)
    groups[0] = 0
    x, xd, xdd = np.empty(tau.size), np.empty(tau.size), np.empty(tau.size)
    for k, curve in enumerate(curves):
        a, b = groups[k], groups[k + 1]
        if b > a:
            x[a:b], xd[a:b], xdd[a:b] = evaluate(curve, tau[a:b] - starts[k])
    return t, x, xd * c, xdd * c**2, c
