"""Spatial helpers over numpy arrays: rotations, roll-pitch-yaw, skew matrices.

Conventions (used everywhere in stiffplan):
- Angles in rad, lengths in m.
- Roll-pitch-yaw (thesis section 3.3.2, "Roll-Pitch-Yaw angles in the global frame"):
  fixed-axis X-Y-Z, R = Rz(yaw) @ Ry(pitch) @ Rx(roll).
- All functions accept a leading batch shape: rpy (..., 3) -> R (..., 3, 3).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def rot_x(a: ArrayLike) -> np.ndarray:
    """Rotation about x by angle a [rad]; a may be an array (...,) -> (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(a: ArrayLike) -> np.ndarray:
    """Rotation about y by angle a [rad] -> (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(a: ArrayLike) -> np.ndarray:
    """Rotation about z by angle a [rad] -> (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def rpy_to_matrix(rpy: ArrayLike) -> np.ndarray:
    """Roll-pitch-yaw [rad] (..., 3) to rotation matrix (..., 3, 3): R = Rz(y) Ry(p) Rx(r)."""
    rpy = np.asarray(rpy, dtype=float)
    return rot_z(rpy[..., 2]) @ rot_y(rpy[..., 1]) @ rot_x(rpy[..., 0])


def matrix_to_rpy(R: ArrayLike) -> np.ndarray:
    """Inverse of rpy_to_matrix (pitch in [-pi/2, pi/2]); R (..., 3, 3) -> (..., 3) [rad]."""
    R = np.asarray(R, dtype=float)
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], -1)


def skew(v: ArrayLike) -> np.ndarray:
    """Skew-symmetric matrix [v]x with [v]x w = v x w; v (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2)


def rotation_angle(Ra: ArrayLike, Rb: ArrayLike) -> np.ndarray:
    """Angle [rad] of the relative rotation Ra^T Rb, batched.

    atan2(sin, cos) with sin from the skew part: accurate also for tiny angles, where the
    arccos of the trace loses half the digits (~1e-8 rad of noise).
    """
    Rr = np.swapaxes(np.asarray(Ra, float), -1, -2) @ np.asarray(Rb, float)
    c = (np.trace(Rr, axis1=-2, axis2=-1) - 1.0) / 2.0
    w = np.stack([Rr[..., 2, 1] - Rr[..., 1, 2], Rr[..., 0, 2] - Rr[..., 2, 0], Rr[..., 1, 0] - Rr[..., 0, 1]], -1)
    return np.arctan2(np.linalg.norm(w, axis=-1) / 2.0, c)


def rot_cols(R: ArrayLike) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 9) column-major vectors (CasADi's reshape order)."""
    return np.asarray(R, float).reshape(-1, 3, 3).transpose(0, 2, 1).reshape(-1, 9)


def block_rotation(R: ArrayLike, n_blocks: int = 2) -> np.ndarray:
    """Block-diagonal diag(R, ..., R) of n_blocks copies (thesis Eq. 3 and 5 use 4 and 2)."""
    R = np.asarray(R, dtype=float)
    out = np.zeros(R.shape[:-2] + (3 * n_blocks, 3 * n_blocks))
    for k in range(n_blocks):
        out[..., 3 * k:3 * k + 3, 3 * k:3 * k + 3] = R
    return out
