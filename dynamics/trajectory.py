"""Types shared by the planner (which produces them) and the simulation (which consumes them).

All SI: joint vectors are the serial joints (prismatic [m], revolute [rad]) followed by the six
Stewart leg lengths [m]; times [s]; the path parameter [m].
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np


class SegmentKind(str, Enum):
    """What a part of a trajectory does (the CSV's ``segment`` column holds the value)."""

    APPROACH = "approach"  # jerk-limited move from the start state to the first path point
    PATH = "path"  # the tool follows the prescribed path (the cut)
    RELOCATION = "relocation"  # the tool stops, the carriage moves, between two pieces of a cut
    RETREAT = "retreat"  # jerk-limited move from the last path point to the end state


@dataclass(frozen=True, eq=False)
class MotionLimits:
    """Position, velocity, acceleration and jerk limits of the full joint vector (SI).

    ``names`` (n,), ``lower``/``upper`` (n,) position bounds [m | rad], ``velocity`` [/s],
    ``acceleration`` [/s^2], ``jerk`` [/s^3]: all positive; ``inf`` means unlimited.
    ``units`` (n,) the position unit of each joint ('m' | 'rad', for messages) or () when unknown.
    """

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    units: tuple[str, ...] = ()

    def __post_init__(self):
        n = len(self.names)
        if self.units and len(self.units) != n:
            raise ValueError(f"MotionLimits.units has {len(self.units)} entries, expected {n}")
        for k in ("lower", "upper", "velocity", "acceleration", "jerk"):
            a = np.asarray(getattr(self, k), float)
            if a.shape != (n,):
                raise ValueError(f"MotionLimits.{k} has shape {a.shape}, expected ({n},)")
            object.__setattr__(self, k, a)

    @property
    def n(self) -> int:
        return len(self.names)


@dataclass(frozen=True, eq=False)
class JointState:
    """A state of the full joint vector: positions (n,), velocities and accelerations (n,) or None (rest)."""

    names: tuple[str, ...]
    q: np.ndarray
    qd: np.ndarray | None = None
    qdd: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "q", np.asarray(self.q, float))
        if self.q.shape != (len(self.names),):
            raise ValueError(f"JointState.q has shape {self.q.shape}, expected ({len(self.names)},)")


@dataclass(frozen=True, eq=False)
class ToolPoseSamples:
    """Tool centre point poses in the global frame: positions (K, 3) [m], rotations (K, 3, 3)."""

    positions: np.ndarray
    rotations: np.ndarray
    residual: np.ndarray | None = None  # (K,) leg-length residual [m] of the FK that gave them

    @property
    def n(self) -> int:
        return len(self.positions)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A uniformly sampled joint trajectory, ready for a machine or the simulation.

    Attributes
    ----------
    dt : [s] sampling period; duration : [s] t[-1].
    t : (K,) [s] with t_k = k dt; q, qd, qdd : (K, n) joint positions, velocities, accelerations.
    segment : (K,) int, the index of each sample's segment in ``segment_kinds``.
    segment_kinds : (n_segments,) what each segment is (approach, path, relocation, retreat).
    s, sd, sdd : (K,) path parameter [m], [m/s], [m/s^2] on path samples, NaN elsewhere.
    segment_durations : (n_segments,) [s].
    joint_names : (n,) names of the joint vector's entries (serial joints, then leg1..leg6).
    """

    dt: float
    duration: float
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    segment: np.ndarray
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    segment_durations: np.ndarray
    segment_kinds: tuple[SegmentKind, ...] = ()
    joint_names: tuple[str, ...] = field(default=())

    @property
    def n_samples(self) -> int:
        return len(self.t)

    def is_kind(self, kind: SegmentKind) -> np.ndarray:
        """(K,) bool: samples that belong to a segment of this kind."""
        kinds = np.array([k == kind for k in self.segment_kinds] + [False])
        return kinds[np.clip(self.segment, 0, len(self.segment_kinds))]


def leg_move(home: np.ndarray, n_serial: int, joint_names: tuple[str, ...], t: np.ndarray, s: np.ndarray,
             sd: np.ndarray, sdd: np.ndarray, direction: np.ndarray, dt: float) -> Trajectory:
    """A trajectory from the joint vector ``home`` with the serial joints fixed and the six legs
    moved by ``direction`` (6,) [m] times the scalar profile s(t) (with its rates sd, sdd) at the
    sample times t [s] (one approach segment, no path parameter)."""
    n, K = n_serial, len(t)
    home = np.asarray(home, float)
    d = np.asarray(direction, float)
    q = np.hstack([np.tile(home[:n], (K, 1)), home[n:] + np.outer(s, d)])
    qd = np.hstack([np.zeros((K, n)), np.outer(sd, d)])
    qdd = np.hstack([np.zeros((K, n)), np.outer(sdd, d)])
    nan = np.full(K, np.nan)
    return Trajectory(dt=dt, duration=float(t[-1]), t=t, q=q, qd=qd, qdd=qdd, segment=np.zeros(K, int), s=nan,
                      sd=nan, sdd=nan, segment_durations=np.array([t[-1]]), segment_kinds=(SegmentKind.APPROACH,),
                      joint_names=tuple(joint_names))
