"""The 1-D time-optimal jerk-limited S-curve between two speeds with zero acceleration at both
ends, owned outright (closed form; tests/test_timing_parts.py checks it against its definition).

A speed change by dv >= 0 between zero accelerations with |acceleration| <= A, |jerk| <= J is a
symmetric ramp: jerk +J for tj, 0 for ta, -J for tj, with tj = sqrt(dv/J), ta = 0 if dv <= A^2/J
(the acceleration limit not reached), else tj = A/J, ta = dv/A - A/J; it lasts T = 2 tj + ta and,
its acceleration being symmetric, covers (v0 + v1)/2 T. A piece of length L from v0 to v1 under
the speed limit V ramps up to a peak speed vp, cruises at vp, ramps down: vp = V with a cruise of
(L - d_up - d_down)/V when both ramps fit, else the vp in [max(v0, v1), V] at which they cover L
exactly (bisection; the covered distance grows with vp) and no cruise. This is the bang-bang jerk
profile of CNC look-ahead feed planning; the seven phases have the jerks (J, 0, -J, 0, -J, 0, J).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

PHASE_JERK = np.array([1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0])  # times J
_CHUNK = 8192  # samples per pass of evaluate: its temporaries stay small


def speed_change_time(dv: ArrayLike, A: float, J: float) -> np.ndarray:
    """[s] shortest time to change speed by dv >= 0 between zero accelerations (|sdd| <= A,
    |sddd| <= J): 2 sqrt(dv/J) if the acceleration limit is not reached, else dv/A + A/J."""
    dv = np.asarray(dv, dtype=float)
    return np.where(dv <= A * A / J, 2.0 * np.sqrt(dv / J), dv / A + A / J)


def _ramp(dv: float, A: float, J: float) -> tuple[float, float]:
    """(tj, ta) of the ramp changing speed by dv >= 0 (module docstring)."""
    if dv <= A * A / J:
        return math.sqrt(dv / J), 0.0
    return A / J, dv / A - A / J


def _covered(v0: float, vp: float, v1: float, A: float, J: float) -> float:
    """[m] distance of the ramps v0 -> vp -> v1 (no cruise)."""
    up, down = float(speed_change_time(vp - v0, A, J)), float(speed_change_time(vp - v1, A, J))
    return 0.5 * (v0 + vp) * up + 0.5 * (vp + v1) * down


@dataclass(frozen=True, eq=False)
class SCurve:
    """One piece: start position x0 [m], speed v0 [m/s], jerk J [m/s^3] and the seven phase
    durations (7,) [s] (jerks PHASE_JERK * J); duration = their sum."""

    x0: float
    v0: float
    J: float
    phases: np.ndarray

    @property
    def duration(self) -> float:
        return float(np.sum(self.phases))


def scurve(x0: float, length: float, v0: float, v1: float, V: float, A: float, J: float) -> SCurve:
    """The time-optimal S-curve over ``length`` [m] from speed v0 to v1 (both <= V, zero
    acceleration at both ends) under |speed| <= V, |acceleration| <= A, |jerk| <= J (module
    docstring). Raises ValueError when the speed change does not fit into the length."""
    if not (0.0 <= v0 <= V * (1 + 1e-12) and 0.0 <= v1 <= V * (1 + 1e-12) and length >= 0.0 and A > 0 and J > 0):
        raise ValueError(f"S-curve needs 0 <= v0, v1 <= V and positive limits: v0 {v0!r}, v1 {v1!r}, V {V!r}, "
                         f"A {A!r}, J {J!r}, length {length!r}")
    lo = max(v0, v1)
    need = _covered(v0, lo, v1, A, J)
    if need > length * (1 + 1e-9) + 1e-15:
        raise ValueError(f"a speed change {v0!r} -> {v1!r} m/s needs {need!r} m, the piece has {length!r} m")
    if _covered(v0, V, v1, A, J) <= length:
        vp = V
        cruise = (length - _covered(v0, V, v1, A, J)) / V if V > 0 else 0.0
    else:
        hi = V
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if _covered(v0, mid, v1, A, J) <= length else (lo, mid)
        vp, cruise = lo, 0.0
    tj1, ta1 = _ramp(vp - v0, A, J)
    tj2, ta2 = _ramp(vp - v1, A, J)
    return SCurve(float(x0), float(v0), float(J), np.array([tj1, ta1, tj1, cruise, tj2, ta2, tj2]))


def phase_starts(c: SCurve) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(start times (8,), positions, speeds, accelerations (8,) at each phase start -- index 7:
    the end -- and the jerks (8,), 0 after the end), by exact integration of the constant-jerk
    phases: p + v t + a t^2/2 + j t^3/6, v + a t + j t^2/2, a + j t."""
    jerk = np.append(PHASE_JERK * c.J, 0.0)
    t0, p, v, a = np.zeros(8), np.zeros(8), np.zeros(8), np.zeros(8)
    p[0], v[0] = c.x0, c.v0
    for k, d in enumerate(c.phases):
        j = jerk[k]
        t0[k + 1] = t0[k] + d
        p[k + 1] = p[k] + d * (v[k] + d * (a[k] / 2.0 + d * j / 6.0))
        v[k + 1] = v[k] + d * (a[k] + d * j / 2.0)
        a[k + 1] = a[k] + d * j
    a[3] = a[4] = 0.0  # the cruise and the peak: exactly zero acceleration (no rounding residue)
    a[7] = 0.0
    return t0, p, v, a, jerk


def evaluate(c: SCurve, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, v, a) (K,) of the S-curve at the sorted times t (K,) [s] from its start; past its end
    it holds its final state, before its start its first phase is extrapolated.

    The phase of a sample is the latest phase that has started, a slice of the sorted times, so
    the phase start states are repeated over their slices; the times are taken _CHUNK at a time."""
    starts, p0, v0, a0, jerk = phase_starts(c)
    x, v, a = np.empty(t.size), np.empty(t.size), np.empty(t.size)
    edges = np.zeros(9, dtype=np.intp)
    for c0 in range(0, t.size, _CHUNK):
        c1 = min(t.size, c0 + _CHUNK)
        tau = t[c0:c1].astype(float, copy=True)
        edges[1:8] = tau.searchsorted(starts[1:], side="left")  # first sample of phases 1..7
        edges[8] = c1 - c0
        counts = edges[1:] - edges[:-1]
        tau -= starts.repeat(counts)
        j, A0, V0 = jerk.repeat(counts), a0.repeat(counts), v0.repeat(counts)
        x[c0:c1] = p0.repeat(counts) + tau * (V0 + tau * (A0 / 2.0 + tau * j / 6.0))
        v[c0:c1] = V0 + tau * (A0 + tau * j / 2.0)
        a[c0:c1] = A0 + tau * j
        end = c0 + edges[7]  # from here on the S-curve has ended
        x[end:c1], v[end:c1], a[end:c1] = p0[7], v0[7], a0[7]
    return x, v, a
