"""The tool path type and what builds one from pieces, shared by the path file readers
(planner.paths) and the G-code reader (planner.gcode): :class:`ToolPath`, :class:`PathError`, arc
lengths and relative angles, and the sub-stepping of a segment into waypoints at a spacing."""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation, Slerp

from dynamics.errors import InputError
from dynamics.spatial import matrix_to_rpy, rotation_angle, rpy_to_matrix

SAME_POSITION_TOL = 1e-9   # m: consecutive points closer than this (and ...)
SAME_ANGLE_TOL = 1e-9      # rad: ... with orientations closer than this are repeats
STEP_RTOL = 1e-9          # relative slack in step counting so float noise adds no sub-step
# a discretised piece (positions, rpy, rotations, feed or None[, arc: (centre, unit normal) or None])
Piece = (tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]
         | tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, tuple[np.ndarray, np.ndarray] | None])


class PathError(InputError):
    """Invalid path file or path data; the message names file, line/index, field and value."""


@dataclass(frozen=True, eq=False)
class ToolPath:
    """Sampled tool path in SI: positions (N,3) m, rpy (N,3) rad, rotations (N,3,3),
    feed (N,) m/s or None, s (N,) cumulative polyline arc length in m, source (file name)."""

    positions: np.ndarray
    rpy: np.ndarray
    rotations: np.ndarray
    feed: np.ndarray | None
    s: np.ndarray
    source: str = ""
    labels: tuple = ()  # where each sample came from ("line 7", "waypoint 3"), when read from a file
    # (N-1, 3) each interval's arc centre [m] and unit normal, NaN rows for a straight interval;
    # None: every interval straight (the polyline). Read from arc segments and G2/G3 moves.
    arc_centres: np.ndarray | None = None
    arc_normals: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.positions)
        shapes = {"positions": (n, 3), "rpy": (n, 3), "rotations": (n, 3, 3), "s": (n,)}
        if self.feed is not None:
            shapes["feed"] = (n,)
        if (self.arc_centres is None) != (self.arc_normals is None):
            raise ValueError("ToolPath.arc_centres and arc_normals are given together")
        if self.arc_centres is not None:
            shapes["arc_centres"] = shapes["arc_normals"] = (max(n - 1, 0), 3)
        for name, shape in shapes.items():
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != shape:
                raise ValueError(f"ToolPath.{name} has shape {arr.shape}, expected {shape}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n(self) -> int:
        """Number of samples."""
        return self.positions.shape[0]

    @classmethod
    def from_poses(cls, positions: ArrayLike, rpy: ArrayLike, feed: ArrayLike | None = None,
                   source: str = "") -> ToolPath:
        """Build from positions (N,3) m, rpy (N,3) rad and feed (N,) or scalar m/s (or None)."""
        positions = np.asarray(positions, dtype=float)
        rpy = np.asarray(rpy, dtype=float)
        if feed is not None:
            feed = np.broadcast_to(np.asarray(feed, dtype=float), positions.shape[:1])
        return cls(positions, rpy, rpy_to_matrix(rpy), feed, arc_length(positions), source)


def arc_length(positions: ArrayLike) -> np.ndarray:
    """Cumulative polyline length [m] of positions (N,3), starting at 0."""
    d = np.linalg.norm(np.diff(np.asarray(positions, dtype=float), axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(d)])


def relative_angles(Ra: ArrayLike, Rb: ArrayLike) -> np.ndarray:
    """Angle [rad] of Ra^T Rb, batched (dynamics.spatial.rotation_angle), at least 1-D."""
    return np.atleast_1d(rotation_angle(Ra, Rb))


# ----------------------------------------------------------------------------- parsing helpers

MAX_STEPS = 5_000_000  # sub-steps of one segment: beyond this the spacing is surely a mistake


def n_steps(dist: float, angle: float, spacing: float, angle_spacing: float) -> int:
    """Sub-steps so that dist/n <= spacing and angle/n <= angle_spacing (up to float noise)."""
    k = 1.0 - STEP_RTOL
    n = max(dist / spacing * k, angle / angle_spacing * k, 1.0)
    if not n <= MAX_STEPS:
        raise PathError(f"a segment of {dist:.6g} m and {math.degrees(angle):.6g} deg at {spacing * 1e3:g} mm / "
                        f"{math.degrees(angle_spacing):g} deg spacing would need {n:.3g} waypoints (limit "
                        f"{MAX_STEPS:,}); use a larger spacing")
    return max(math.ceil(dist / spacing * k), math.ceil(angle / angle_spacing * k), 1)


def orient(rpy0: np.ndarray, rpy1: np.ndarray, R0: np.ndarray, R1: np.ndarray,
            t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slerp R0 -> R1 at t in (0, 1]; rpy unwrapped from rpy0; t == 1 gives rpy1, R1 exactly."""
    R = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([R0, R1])))(t).as_matrix()
    rpy = np.unwrap(np.vstack([rpy0, matrix_to_rpy(R)]), axis=0)[1:]
    R[-1], rpy[-1] = R1, rpy1
    return rpy, R


def check_spacing(spacing: float, angle_spacing: float) -> None:
    for name, v in (("spacing", spacing), ("angle_spacing", angle_spacing)):
        if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
            raise PathError(f"argument {name}={v!r} must be a finite number > 0 (m / rad)")


def assemble(pieces: Sequence[tuple], source: str) -> ToolPath:
    """Concatenate [(pos, rpy, R, feed|None[, arc])] pieces into a ToolPath; ``arc`` = (centre (3,),
    unit normal (3,)) of a piece on an arc (its points and the interval into its first point), or
    None (a line). Without any arc the path has no arc data."""
    pos, rpy, R = (np.concatenate([p[k] for p in pieces]) for k in range(3))
    feed = np.concatenate([p[3] for p in pieces]) if pieces[0][3] is not None else None
    arcs = [p[4] if len(p) > 4 else None for p in pieces]
    centres = normals = None
    if any(a is not None for a in arcs):
        rows = [np.full((len(p[0]), 3), np.nan) if a is None else np.tile(a[0], (len(p[0]), 1))
                for p, a in zip(pieces, arcs)]
        nrows = [np.full((len(p[0]), 3), np.nan) if a is None else np.tile(a[1], (len(p[0]), 1))
                 for p, a in zip(pieces, arcs)]
        centres, normals = np.concatenate(rows)[1:], np.concatenate(nrows)[1:]  # per interval: of its end point
    return ToolPath(pos, rpy, R, feed, arc_length(pos), source, arc_centres=centres, arc_normals=normals)


def rotate(v: np.ndarray, axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rodrigues: rotate vector v (3,) about unit axis by angles (k,) [rad] -> (k, 3)."""
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    return v * c + np.cross(axis, v) * s + axis * (axis @ v) * (1.0 - c)
