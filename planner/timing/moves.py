"""Point-to-point joint moves with Ruckig (community version, offline ``calculate``): jerk-limited,
time-synchronised, from one joint state (position, velocity, acceleration) to another."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike

from planner.timing import inputs
from planner.timing.results import P2PTiming
from planner.timing.sampling import sample_move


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
    q0 = inputs.vector(q0, "q0")
    n = q0.size
    q1 = inputs.vector(q1, "q1", n)
    zeros = np.zeros(n)
    v0, a0, v1, a1 = (zeros if x is None else inputs.vector(x, name, n)
                      for x, name in ((v0, "v0"), (a0, "a0"), (v1, "v1"), (a1, "a1")))
    v_max = inputs.limit_vector(v_max, "v_max", n, allow_inf=False)
    a_max = inputs.limit_vector(a_max, "a_max", n, allow_inf=False)
    j_max = inputs.limit_vector(j_max, "j_max", n, allow_inf=False)
    dt = inputs.period(dt)

    import ruckig

    inp = ruckig.InputParameter(n)
    inp.current_position, inp.current_velocity, inp.current_acceleration = list(q0), list(v0), list(a0)
    inp.target_position, inp.target_velocity, inp.target_acceleration = list(q1), list(v1), list(a1)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = list(v_max), list(a_max), list(j_max)
    inp.synchronization = ruckig.Synchronization.Time
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    traj = ruckig.Trajectory(n)
    try:
        res = ruckig.Ruckig(n, dt).calculate(inp, traj)
    except ruckig.RuckigError as exc:
        return _failure(f"ruckig error: {exc}", dt, n, v_max, a_max, j_max)
    if res not in (ruckig.Result.Working, ruckig.Result.Finished):
        return _failure(f"ruckig returned {res}", dt, n, v_max, a_max, j_max)
    t, q, qd, qdd = sample_move(traj, dt)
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


def _failure(message: str, dt: float, n: int, v_max: np.ndarray, a_max: np.ndarray, j_max: np.ndarray) -> P2PTiming:
    e, e2 = np.zeros(0), np.zeros((0, n))
    return P2PTiming(success=False, message=message, duration=float("nan"), dt=dt, t=e, q=e2,
                     qd=e2, qdd=e2, v_max=v_max, a_max=a_max, j_max=j_max, final_error=float("nan"))
