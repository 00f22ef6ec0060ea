"""The library's own limit check of a sampled joint trajectory (issue 7 item 1).

:func:`verify_trajectory` checks every sample of a :class:`~dynamics.trajectory.Trajectory`
against the position limits (joint ranges and leg strokes, ``MotionLimits.lower/upper``) and,
by finite differences of the sampled positions at the sample period dt, against the velocity,
acceleration and jerk limits, and the tool speed against the feed on the cut.

Finite differences (what the machine is commanded: the positions, one per period)
---------------------------------------------------------------------------------
- velocity: forward difference v_{k+1/2} = (q_{k+1} - q_k) / dt, the mean velocity over the
  period from sample k to k+1;
- acceleration: central second difference a_k = (q_{k+1} - 2 q_k + q_{k-1}) / dt^2, at sample k;
- jerk: third difference j_{k+1/2} = (q_{k+2} - 3 q_{k+1} + 3 q_k - q_{k-1}) / dt^3, centred at
  t_k + dt/2.

Each of these is a weighted mean of the true derivative with positive weights that sum to one
(Peano kernel of the m-th difference: the B-spline of degree m-1 on the stencil, e.g.
(q_{k+1} - 2 q_k + q_{k-1}) / dt^2 = integral of q''(t_k + u) (dt - |u|) / dt^2 du over |u| < dt).
So the check gives no false alarm for a trajectory whose derivative stays within its limit, also
where the derivative jumps (at a segment seam, at a switch of a jerk-limited profile); it
underestimates a smooth peak by O(dt^2) only (relative (omega dt)^2 / 24 for the velocity of a
sine of angular frequency omega, (omega dt)^2 / 12 for the acceleration, (omega dt)^2 / 8 for the
jerk).

Ends: the machine is at rest before the first and after the last sample (``at_rest=True``, the
default), so the positions are padded with three copies of the first and of the last sample;
a trajectory that does not start or end at rest then shows its start-up or stopping
acceleration and jerk as a violation, which is real. ``at_rest=False`` uses only the stencils
inside the data.

Tolerances: a violation is a value beyond limit * (1 + relative tolerance) + rounding allowance,
where the allowance is the float rounding of the difference stencil, 4 eps max|q_j| (sum of the
stencil's absolute coefficients) / dt^m (m = 1, 2, 3), so it cannot be caused by rounding alone
(plus the rounding of positions read from a file, ``quantum``).

The tool speed comes from forward kinematics, which the caller computes: ``tool_speed`` is
either (K,) per sample or (K-1,) per period (e.g. |p_{k+1} - p_k| / dt of the FK tool positions);
it is checked against ``feed`` on the samples of the PATH segments (all samples if the trajectory
has no segment kinds).

Ratios: |value| / limit for velocity, acceleration, jerk and feed; for positions the fraction of
the half range used, |q - (lower + upper)/2| / ((upper - lower)/2), which is 1 on a bound (0 if a
bound is infinite). Everything is vectorised (about 50 000 samples x 10 joints in a few ms, see
benchmarks/bench_timing.py).
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from dynamics.errors import LimitViolation, num
from dynamics.trajectory import MotionLimits, SegmentKind, ToolPoseSamples, Trajectory

KINDS = ("position", "velocity", "acceleration", "jerk", "feed")
_ORDER = {"velocity": 1, "acceleration": 2, "jerk": 3}
_PAD = 3
_RatioOf = Callable[[np.ndarray, np.ndarray], np.ndarray]  # ratio_of(rows, cols) of the masked entries


@dataclass(frozen=True)
class Tolerances:
    """Allowed excess: position [m | rad] absolute beyond lower/upper; the others relative."""

    position: float = 1e-9
    velocity: float = 1e-6
    acceleration: float = 1e-3  # as planner.timing.constraints.A_TOL (toppra holds a_max at gridpoints only)
    jerk: float = 1e-3
    # ASSUMPTION: 1e-3 for the FK tool speed: the joint path is a spline through the waypoints, so
    # the tool leaves the straight polyline between them by a little, and the speed with it.
    feed: float = 1e-3


@dataclass(frozen=True)
class Violation:
    """One run of consecutive violating samples of one limit and joint, at its worst sample.

    kind : 'position' | 'velocity' | 'acceleration' | 'jerk' | 'feed'; joint : joint name
    ('tool' for the feed); index : sample index (for interval-centred differences the sample the
    period starts at, clipped to the trajectory); time [s] : where the difference is centred;
    value : the sampled value (position, velocity, ... in SI); limit : the bound it breaks
    (the signed bound for positions, the magnitude otherwise); ratio : as in the module docstring;
    n_samples : length of the run; tolerance : the allowed excess it was checked with (absolute
    [value unit] for positions, relative otherwise; NaN when unknown); unit : of value and limit
    ('rad', 'm/s', ...; '' when unknown).
    """

    kind: str
    joint: str
    index: int
    time: float
    value: float
    limit: float
    ratio: float
    n_samples: int = 1
    tolerance: float = float("nan")
    unit: str = ""

    def describe(self) -> str:
        """One line naming the sample, the value, the limit, the excess and the tolerance it was
        checked with. Positions print 8 significant digits and the excess, so that a value just
        beyond its bound does not read as equal to it, e.g. "a4 = -1.5358902 rad is 4.9e-07 rad
        beyond its lower bound -1.5358897 rad (tolerance 1e-09 rad)"."""
        where = f"{self.kind} of {self.joint} at sample {self.index} (t = {self.time:.4f} s)"
        runs = f", {self.n_samples} samples" if self.n_samples > 1 else ""
        u = f" {self.unit}" if self.unit else ""
        tolerance = None if np.isnan(self.tolerance) else self.tolerance
        if self.kind == "position":
            side = "lower" if self.value < self.limit else "upper"
            tol = f" (tolerance {tolerance:.3g}{u})" if tolerance is not None else ""
            return (f"{where}: {self.joint} = {self.value:.8g}{u} is {abs(self.value - self.limit):.3g}{u} beyond "
                    f"its {side} bound {self.limit:.8g}{u}{tol}{runs}")
        tol = f" (tolerance {tolerance:.3g} relative)" if tolerance is not None else ""
        return (f"{where}: |{self.value:.8g}|{u} exceeds {self.limit:.8g}{u} by {abs(self.value) - self.limit:.3g}{u}, "
                f"ratio {self.ratio:.6f}{tol}{runs}")


@dataclass(frozen=True, eq=False)
class VerificationResult:
    """Outcome of :func:`verify_trajectory` (scipy.optimize style).

    success : no violation; message : summary (the first violations named).
    violations : worst sample of each run of violating samples, sorted by time, at most
    max_violations of them; n_violations : number of runs; n_violating_samples : samples (per
    limit and joint) beyond a limit. peak_position, peak_velocity, peak_acceleration, peak_jerk :
    (n,) largest ratio per joint (NaN if not checked); peak_feed : largest feed ratio (NaN if not
    checked). checked : the kinds checked; names : joint names; n_samples, dt.
    """

    success: bool
    message: str
    violations: tuple[Violation, ...]
    n_violations: int
    n_violating_samples: int
    peak_position: np.ndarray
    peak_velocity: np.ndarray
    peak_acceleration: np.ndarray
    peak_jerk: np.ndarray
    peak_feed: float
    checked: tuple[str, ...]
    names: tuple[str, ...]
    n_samples: int
    dt: float

    def peak(self, kind: str) -> np.ndarray | float:
        """Peak ratio of one kind: (n,) per joint, or a float for 'feed'."""
        if kind not in KINDS:
            raise ValueError(f"kind={kind!r} is not one of {KINDS}")
        return getattr(self, f"peak_{kind}")

    def raise_if_failed(self) -> None:
        """Raise dynamics.errors.LimitViolation with the message if the check failed."""
        if not self.success:
            raise LimitViolation(self.message)


def _interior_extrema(q: np.ndarray, block: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    """Column extrema of q (K, n) and of its raw m-th differences (m = 1, 2, 3; stencils inside
    the data only, not divided by dt^m): (min, max) each (4, n), row m = order (0: q itself).
    Works on blocks of ``block`` samples transposed to (n, block): cache-sized and contiguous
    reductions, about 3 ms for 50 000 x 10 samples against about 10 ms on whole arrays."""
    K, n = q.shape
    mx, mn = np.full((4, n), -np.inf), np.full((4, n), np.inf)
    for a in range(0, K, block):
        d = np.ascontiguousarray(q[a:a + block + 3].T)
        for m in range(4):
            if m:
                d = d[:, 1:] - d[:, :-1]
            w = d[:, :block]
            if w.shape[1]:
                np.maximum(mx[m], w.max(axis=1), out=mx[m])
                np.minimum(mn[m], w.min(axis=1), out=mn[m])
    return mn, mx


def _edge_parts(q: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Raw order-th differences (n, order) of the stencils that reach into the rest before the
    first sample (lo = -order .. -1) and after the last (lo = K-order .. K-1); K >= 2 * 3."""
    qt = q.T
    head = np.concatenate([np.repeat(qt[:, :1], _PAD, 1), qt[:, :_PAD]], axis=1)  # samples -3 .. 2
    tail = np.concatenate([qt[:, -_PAD:], np.repeat(qt[:, -1:], _PAD, 1)], axis=1)  # K-3 .. K+2
    return (np.diff(head, n=order, axis=1)[:, _PAD - order:_PAD],
            np.diff(tail, n=order, axis=1)[:, _PAD - order:_PAD])


def _full_differences(q: np.ndarray, order: int, at_rest: bool) -> tuple[np.ndarray, int]:
    """All raw order-th differences (n, M) touching the data and the index lo of the first."""
    qt = q.T
    if not at_rest:
        return np.diff(qt, n=order, axis=1), 0
    K = q.shape[0]
    qp = np.concatenate([np.repeat(qt[:, :1], _PAD, 1), qt, np.repeat(qt[:, -1:], _PAD, 1)], axis=1)
    d = np.diff(qp, n=order, axis=1)
    a, b = _PAD - order, min(d.shape[1], K + _PAD)  # lo = -order .. K-1
    return d[:, a:b], -order


def _runs(mask: np.ndarray, ratio_of: _RatioOf) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(row, first column, worst column, run length) of each run of True along axis 1, per row;
    ratio_of(rows, cols) gives the ratios of the masked entries."""
    rows, cols = np.nonzero(mask)  # sorted by row, then column
    if rows.size == 0:
        z = np.zeros(0, int)
        return z, z, z, z
    new = np.ones(rows.size, bool)
    new[1:] = (rows[1:] != rows[:-1]) | (cols[1:] != cols[:-1] + 1)
    run_id = np.cumsum(new) - 1
    r = ratio_of(rows, cols)
    order = np.lexsort((-r, run_id))  # within a run, worst first
    first_of_run = np.flatnonzero(new)
    worst = cols[order][np.searchsorted(run_id[order], np.arange(run_id[-1] + 1))]
    lengths = np.diff(np.append(first_of_run, rows.size))
    return rows[first_of_run], cols[first_of_run], worst, lengths


def tool_speed(tool: ToolPoseSamples, trajectory: Trajectory) -> np.ndarray:
    """(K,) tool speed [m/s]: |p_k - p_(k-1)| / dt (0 at the first sample)."""
    v = np.zeros(tool.n)
    v[1:] = np.linalg.norm(np.diff(tool.positions, axis=0), axis=1) / trajectory.dt
    return v


def verify_trajectory(trajectory: Trajectory, limits: MotionLimits, *, feed: ArrayLike | None = None,
                      tool_speed: ArrayLike | None = None,
                      tolerances: Tolerances = Tolerances(), kinds: Iterable[str] | None = None, at_rest: bool = True,
                      max_violations: int = 100, quantum: float = 0.0) -> VerificationResult:
    """Check every sample of ``trajectory`` against ``limits`` (and the feed); see the module doc.

    Parameters
    ----------
    trajectory : uniformly sampled (dt) joint trajectory, columns as limits.names.
    limits : position [m | rad], velocity [/s], acceleration [/s^2], jerk [/s^3]; inf = none.
    feed : [m/s] tool feed limit, scalar or (K,) per sample; required with tool_speed.
    tool_speed : [m/s] tool speed from forward kinematics, (K,) per sample or (K-1,) per period.
    tolerances : allowed excess per kind (:class:`Tolerances`).
    kinds : kinds to check (default: all of position, velocity, acceleration, jerk, and feed when
        tool_speed is given).
    at_rest : the machine rests before the first and after the last sample (pad with rest).
    max_violations : cap on the violations listed (all are counted).
    quantum : [m | rad] the positions' rounding step when they were read from a file (each within
        quantum/2 of its value, an m-th difference within 2^m quantum/2 / dt^m: added to the
        allowance); 0 for a trajectory in memory.
    """
    q = np.asarray(trajectory.q, dtype=float)
    if q.ndim != 2 or q.shape[0] < 1:
        raise ValueError(f"trajectory.q must have shape (K, n) with K >= 1, got {q.shape}")
    K, n = q.shape
    if limits.n != n:
        raise ValueError(f"limits have {limits.n} joints ({', '.join(limits.names)}), the trajectory {n}")
    if trajectory.joint_names and tuple(trajectory.joint_names) != tuple(limits.names):
        raise ValueError(f"trajectory joints {trajectory.joint_names} differ from the limits' {limits.names}")
    dt = float(trajectory.dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"trajectory.dt = {dt!r} must be positive")
    if kinds is None:
        kinds = KINDS if tool_speed is not None else KINDS[:4]
    kinds = tuple(kinds)
    for k in kinds:
        if k not in KINDS:
            raise ValueError(f"kinds: {k!r} is not one of {KINDS}")
    if "feed" in kinds and (tool_speed is None or feed is None):
        raise ValueError("the feed check needs both tool_speed and feed")
    emin, emax = _interior_extrema(q)
    qmin, qmax = emin[0], emax[0]
    if not (np.all(np.isfinite(qmin)) and np.all(np.isfinite(qmax))):
        k, j = np.argwhere(~np.isfinite(q))[0]
        raise ValueError(f"trajectory.q[{k}, {j}] ({limits.names[j]}) = {num(q[k, j])} is not finite")
    t0 = float(trajectory.t[0]) if len(trajectory.t) else 0.0
    names = tuple(limits.names)
    found = []  # (time, kind order, Violation)
    n_runs = n_bad = 0
    peaks = {k: np.full(n, np.nan) for k in KINDS[:4]}
    peak_feed = float("nan")

    units = tuple(limits.units) if limits.units else ("",) * n

    def unit_of(kind: str, j: int) -> str:
        if kind == "feed":
            return "m/s"
        u = units[j]
        return u + {"position": "", "velocity": "/s", "acceleration": "/s^2", "jerk": "/s^3"}[kind] if u else ""

    def collect(kind: str, mask: np.ndarray, ratio_of: _RatioOf,
                value: np.ndarray, limit_of: Callable[[int, int], float], index: np.ndarray, time: np.ndarray,
                joint_names: Sequence[str]) -> None:
        nonlocal n_runs, n_bad
        rows, _, worst, lengths = _runs(mask, ratio_of)
        n_runs += rows.size
        n_bad += int(lengths.sum())
        for j, w, ln in zip(rows, worst, lengths):
            v = Violation(kind, joint_names[j], int(index[w]), float(time[w]), float(value[j, w]),
                          float(limit_of(j, w)), float(ratio_of(np.array([j]), np.array([w]))[0]), int(ln),
                          tolerance=float(getattr(tolerances, kind)), unit=unit_of(kind, j))
            found.append((v.time, KINDS.index(kind), v))

    if "position" in kinds:
        lo, hi = np.asarray(limits.lower, float), np.asarray(limits.upper, float)
        finite = np.isfinite(lo) & np.isfinite(hi)
        half = np.where(finite, 0.5 * (hi - lo), 1.0)
        mid = np.where(finite, 0.5 * (hi + lo), 0.0)
        peaks["position"] = np.where(finite, np.maximum(qmax - mid, mid - qmin) / half, 0.0)
        tol = tolerances.position + 0.5 * quantum
        if np.any(qmin < lo - tol) or np.any(qmax > hi + tol):  # rare: build the mask only now
            qt = q.T
            mask = (qt < (lo - tol)[:, None]) | (qt > (hi + tol)[:, None])
            collect("position", mask,
                    lambda r, c: np.where(finite[r], np.abs(qt[r, c] - mid[r]) / half[r], np.inf), qt,
                    lambda j, w: hi[j] if qt[j, w] > hi[j] else lo[j], np.arange(K), t0 + dt * np.arange(K), names)

    scale = np.maximum(np.abs(qmin), np.abs(qmax))
    for kind in ("velocity", "acceleration", "jerk"):
        if kind not in kinds:
            continue
        m = _ORDER[kind]
        lim = np.asarray(getattr(limits, kind), float)
        finite = np.isfinite(lim)
        if at_rest and K < 2 * _PAD:  # a few samples: all stencils at once
            raw = np.abs(_full_differences(q, m, at_rest)[0]).max(axis=1)
        else:
            raw = np.maximum(emax[m], -emin[m]) if K > m else np.zeros(n)
            if at_rest:
                for part in _edge_parts(q, m):
                    raw = np.maximum(raw, np.abs(part).max(axis=1))
        peak_abs = raw / dt**m
        peaks[kind] = np.where(finite, peak_abs / np.where(finite, lim, 1.0), 0.0)
        allowance = (4.0 * np.finfo(float).eps * scale + 0.5 * quantum) * (2 ** m) / dt**m
        thr = lim * (1.0 + getattr(tolerances, kind)) + allowance
        if np.any(peak_abs > thr):  # rare: build the full arrays only now
            d, first = _full_differences(q, m, at_rest)
            d = d / dt**m
            centre = first + np.arange(d.shape[1]) + 0.5 * m
            index = np.clip(np.floor(centre).astype(int), 0, K - 1)
            mask = np.abs(d) > thr[:, None]
            collect(kind, mask, lambda r, c, d=d, lim=lim: np.abs(d[r, c]) / lim[r], d,
                    lambda j, w, lim=lim: lim[j], index, t0 + dt * centre, names)

    if "feed" in kinds:
        speed = np.asarray(tool_speed, float).ravel()
        f = np.broadcast_to(np.asarray(feed, float), (K,)).astype(float)
        if np.any(~(f > 0)):
            raise ValueError("feed must be positive")
        on = _path_samples(trajectory, K)
        if speed.size == K:
            lim_f, index, centre, sel = f, np.arange(K), np.arange(K, dtype=float), on
        elif speed.size == K - 1:
            lim_f = np.minimum(f[:-1], f[1:])
            index, centre, sel = np.arange(K - 1), np.arange(K - 1) + 0.5, on[:-1] & on[1:]
        else:
            raise ValueError(f"tool_speed must have {K} (per sample) or {K - 1} (per period) entries, "
                             f"got {speed.size}")
        if not np.all(np.isfinite(speed)):
            raise ValueError("tool_speed has non-finite entries")
        ratio = np.where(sel, np.abs(speed) / lim_f, 0.0)
        peak_feed = float(ratio.max()) if ratio.size else 0.0
        mask = (sel & (np.abs(speed) > lim_f * (1.0 + tolerances.feed)))[None, :]
        collect("feed", mask, lambda r, c: ratio[c], speed[None, :], lambda j, w: lim_f[w], index,
                t0 + dt * centre, ("tool",))

    found.sort(key=lambda x: (x[0], x[1]))
    violations = tuple(v for _, _, v in found[:max_violations])
    success = n_runs == 0
    message = _message(success, K, kinds, peaks, peak_feed, violations, n_runs, n_bad)
    return VerificationResult(success=success, message=message, violations=violations, n_violations=n_runs,
                              n_violating_samples=n_bad, peak_position=peaks["position"],
                              peak_velocity=peaks["velocity"], peak_acceleration=peaks["acceleration"],
                              peak_jerk=peaks["jerk"], peak_feed=peak_feed, checked=kinds, names=names,
                              n_samples=K, dt=dt)


def _path_samples(trajectory: Trajectory, K: int) -> np.ndarray:
    if not trajectory.segment_kinds:
        return np.ones(K, bool)
    return np.asarray(trajectory.is_kind(SegmentKind.PATH), bool)


def _message(success: bool, K: int, kinds: Sequence[str], peaks: dict[str, np.ndarray], peak_feed: float,
             violations: Sequence[Violation], n_runs: int, n_bad: int) -> str:
    parts = []
    for k in kinds:
        p = peak_feed if k == "feed" else np.nanmax(peaks[k]) if peaks[k].size else 0.0
        parts.append(f"{k} {p:.4f}")
    peak_text = "peak ratios: " + ", ".join(parts)
    if success:
        return f"all {K} samples within limits ({peak_text})"
    shown = "; ".join(v.describe() for v in violations[:3])
    more = f"; ... ({n_runs - 3} more)" if n_runs > 3 else ""
    return f"{n_runs} limit violation(s) ({n_bad} samples): {shown}{more} ({peak_text})"
