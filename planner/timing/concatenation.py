"""Concatenation: timed segments, e.g. [approach move, path, ..., retreat move], become one
:class:`dynamics.trajectory.Trajectory` on one time grid, each seam sample once."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dynamics.errors import num
from dynamics.trajectory import SegmentKind, Trajectory
from planner.timing.results import PathTiming, Segment

SEAM_POS_TOL = 1e-9  # [m or rad] position mismatch allowed at a seam
SEAM_VEL_TOL = 1e-6  # [m/s or rad/s] velocity mismatch allowed at a seam


def _check_seam(i: int, prev: Segment, nxt: Segment) -> None:
    """Raise ValueError if segment i does not start where segment i-1 ends."""
    dq = np.abs(prev.q[-1] - nxt.q[0])
    if np.any(dq > SEAM_POS_TOL):
        j = int(np.argmax(dq))
        raise ValueError(
            f"position discontinuity between segments {i - 1} and {i}: joint {j} ends at "
            f"{num(prev.q[-1][j])} and starts at {num(nxt.q[0][j])} (|diff| {dq[j]:.3e} > {SEAM_POS_TOL})"
        )
    dv = np.abs(prev.qd[-1] - nxt.qd[0])
    if np.any(dv > SEAM_VEL_TOL):
        j = int(np.argmax(dv))
        raise ValueError(
            f"velocity discontinuity between segments {i - 1} and {i}: joint {j} "
            f"{num(prev.qd[-1][j])} -> {num(nxt.qd[0][j])}"
        )


def _kept_ranges(segments: Sequence[Segment]) -> list[list[int]]:
    """[start, stop) sample range kept per segment: each seam sample is kept once.

    The seam sample belongs to the later segment's predecessor (the later one's first
    sample is dropped), except that a path segment keeps both its end samples.
    """
    ranges = [[0, len(seg.t)] for seg in segments]
    for i in range(1, len(segments)):
        if isinstance(segments[i], PathTiming) and not isinstance(segments[i - 1], PathTiming):
            ranges[i - 1][1] -= 1
        else:
            ranges[i][0] += 1
    return ranges


def concatenate(segments: Sequence[Segment], kinds: Sequence[SegmentKind] | None = None,
                joint_names: Sequence[str] = (), *, into_padding: bool = False) -> Trajectory:
    """Join timed segments, e.g. [approach P2P, path, retreat P2P], into one Trajectory.

    All segments must have succeeded, share dt and the joint count, and meet end to
    start within 1e-9 in position (and 1e-6 in velocity); otherwise ValueError. Times
    are continuous (segment i is offset by the durations of 0..i-1) and each seam
    sample appears once. segment labels are the list indices; s, sd, sdd are kept on
    path samples and NaN elsewhere. ``kinds`` (default: PathTiming segments are PATH, a
    point-to-point move before the first path segment APPROACH, after the last RETREAT, between
    two path segments RELOCATION) labels the segments of the returned Trajectory.

    ``into_padding``: when a path segment's q, qd, qdd are views into arrays of exactly the joined
    length at its place in them (jerk_limited_path pad_rows), the other segments are written
    into those arrays' free rows and they become the trajectory's (the path is not copied); the
    path segment must then not be concatenated again (its padding belongs to this trajectory).
    """
    if len(segments) == 0:
        raise ValueError("no segments to concatenate")
    for i, seg in enumerate(segments):
        if not seg.success:
            raise ValueError(f"segment {i} did not succeed: {seg.message}")
    dt, n = segments[0].dt, segments[0].q.shape[1]
    for i, seg in enumerate(segments):
        if abs(seg.dt - dt) > 1e-12 * dt:
            raise ValueError(f"segment {i} has dt = {seg.dt!r}, segment 0 has {dt!r}")
        if seg.q.shape[1] != n:
            raise ValueError(f"segment {i} has {seg.q.shape[1]} joints, segment 0 has {n}")
    for i in range(1, len(segments)):
        _check_seam(i, segments[i - 1], segments[i])

    durations = np.array([seg.duration for seg in segments], dtype=float)
    offsets = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    ranges = _kept_ranges(segments)
    rows = np.concatenate([[0], np.cumsum([b - a for a, b in ranges])])  # first output row of each segment
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("t", "segment", "s", "sd", "sdd")}
    for i, (seg, (a, b)) in enumerate(zip(segments, ranges)):
        parts["t"].append(offsets[i] + seg.t[a:b])
        parts["segment"].append(np.full(b - a, i, dtype=int))
        for k in ("s", "sd", "sdd"):
            parts[k].append(getattr(seg, k)[a:b] if isinstance(seg, PathTiming) else np.full(b - a, np.nan))
    out = {k: np.concatenate(v, axis=0) for k, v in parts.items()}
    host = _padded_path(segments, ranges, rows) if into_padding else None
    for k in ("q", "qd", "qdd"):
        if host is None:
            out[k] = np.concatenate([getattr(seg, k)[a:b] for seg, (a, b) in zip(segments, ranges)], axis=0)
            continue
        full = getattr(segments[host], k).base
        for i, (seg, (a, b)) in enumerate(zip(segments, ranges)):
            if i != host:
                full[rows[i]:rows[i + 1]] = getattr(seg, k)[a:b]
        out[k] = full
    steps = np.diff(out["t"])
    if steps.size and np.max(np.abs(steps - dt)) > 1e-9:
        raise ValueError("concatenated samples are not uniformly spaced by dt")
    if kinds is None:
        kinds = _default_kinds(segments)
    if len(kinds) != len(segments):
        raise ValueError(f"{len(kinds)} segment kinds for {len(segments)} segments")
    return Trajectory(dt=dt, duration=float(out["t"][-1]), segment_durations=durations,
                      segment_kinds=tuple(SegmentKind(k) for k in kinds), joint_names=tuple(joint_names), **out)


def _padded_path(segments: Sequence[Segment], ranges: Sequence[Sequence[int]], rows: np.ndarray) -> int | None:
    """Index of the path segment whose q, qd, qdd (kept rows) sit at their output rows in arrays
    of the joined length (jerk_limited_path pad_rows), or None."""
    total, n = int(rows[-1]), segments[0].q.shape[1]
    for i, seg in enumerate(segments):
        if not isinstance(seg, PathTiming):
            continue
        a, b = ranges[i]
        fits = True
        for x in (seg.q, seg.qd, seg.qdd):
            base, kept = x.base, x[a:b]
            fits = fits and (isinstance(base, np.ndarray) and base.shape == (total, n) and base.dtype == np.float64
                             and base.flags.c_contiguous and kept.strides == base.strides
                             and kept.ctypes.data - base.ctypes.data == int(rows[i]) * base.strides[0])
        if fits:
            return i
    return None


def _default_kinds(segments: Sequence[Segment]) -> list[SegmentKind]:
    paths = [i for i, seg in enumerate(segments) if isinstance(seg, PathTiming)]
    out = []
    for i, seg in enumerate(segments):
        if isinstance(seg, PathTiming):
            out.append(SegmentKind.PATH)
        elif not paths or i < paths[0]:
            out.append(SegmentKind.APPROACH)
        elif i > paths[-1]:
            out.append(SegmentKind.RETREAT)
        else:
            out.append(SegmentKind.RELOCATION)
    return out
