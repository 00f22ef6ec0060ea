"""Stewart platform kinematics over numpy arrays (thesis Eq. 37-42).

Notation of the thesis (Fig. 14): in the base frame X4, leg i runs from the base joint a_i
(the U-joint centre, node 6 of the foot) to the upper joint p + R b_i, where (R, p) is the pose
of the end-effector frame X5 and b_i the upper joint in X5. Loop closure (Eq. 37):
    p + R b_i = a_i + r_i,   l_i = |r_i|,   s_i = r_i / l_i.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from dynamics.spatial import skew


def leg_vectors(a: ArrayLike, b: ArrayLike, R: ArrayLike, p: ArrayLike) -> np.ndarray:
    """Leg vectors r_i (..., 6, 3) in X4 (thesis Eq. 37) for platform pose(s) R (...,3,3), p (...,3)."""
    R = np.asarray(R, float)
    p = np.asarray(p, float)
    Rb = np.swapaxes(R @ np.asarray(b, float).T, -1, -2)  # (..., 6, 3): R b_i
    return p[..., None, :] + Rb - np.asarray(a, float)


def inverse_kinematics(a: ArrayLike, b: ArrayLike, R: ArrayLike, p: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Leg lengths (..., 6) [m] and unit vectors (..., 6, 3) of the Stewart (Eq. 37)."""
    r = leg_vectors(a, b, R, p)
    L = np.linalg.norm(r, axis=-1)
    return L, r / L[..., None]


def kinematic_jacobian(a: ArrayLike, b: ArrayLike, R: ArrayLike, p: ArrayLike) -> np.ndarray:
    """J_x (..., 6, 6): rows [s_i^T, ((R b_i) x s_i)^T], so that dl = J_x [dp; dtheta] (Eq. 39-40).

    dtheta is the small rotation of the platform expressed in X4 (left perturbation R <- exp(dtheta) R).
    """
    L, s = inverse_kinematics(a, b, R, p)
    Rb = np.swapaxes(np.asarray(R, float) @ np.asarray(b, float).T, -1, -2)
    return np.concatenate([s, np.cross(Rb, s)], axis=-1)


def _exp_so3(w: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(w)
    K = skew(w)
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * (K @ K)


@dataclass(frozen=True)
class StewartFKResult:
    """Forward kinematics result (scipy.optimize style)."""

    success: bool
    message: str
    R: np.ndarray
    p: np.ndarray
    nit: int
    residual: float  # max |l_i(R, p) - l_i| [m]


def forward_kinematics(a: ArrayLike, b: ArrayLike, lengths: ArrayLike, R0: ArrayLike | None = None,
                       p0: ArrayLike | None = None, tol: float = 1e-12, maxiter: int = 50) -> StewartFKResult:
    """Numerical forward kinematics: Newton on the six leg lengths (Eq. 37, Jacobian Eq. 40).

    Starts from (R0, p0) (default: unrotated, centred, at the mean leg length above the base).
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    lengths = np.asarray(lengths, float)
    R = np.eye(3) if R0 is None else np.array(R0, float)
    p = np.array([0.0, 0.0, float(np.mean(lengths))]) if p0 is None else np.array(p0, float)
    res = np.inf
    for it in range(1, maxiter + 1):
        L, _ = inverse_kinematics(a, b, R, p)
        err = L - lengths
        res = float(np.max(np.abs(err)))
        if res < tol:
            return StewartFKResult(True, "converged", R, p, it - 1, res)
        J = kinematic_jacobian(a, b, R, p)
        try:
            dx = np.linalg.solve(J, -err)
        except np.linalg.LinAlgError:
            return StewartFKResult(False, "singular Jacobian", R, p, it, res)
        p = p + dx[:3]
        R = _exp_so3(dx[3:]) @ R
    L, _ = inverse_kinematics(a, b, R, p)
    res = float(np.max(np.abs(L - lengths)))
    return StewartFKResult(res < tol * 10, "maximum iterations reached", R, p, maxiter, res)


def _exp_so3_batch(w: np.ndarray) -> np.ndarray:
    """Rodrigues exp of rotation vectors w (..., 3) -> (..., 3, 3)."""
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    safe = np.where(th < 1e-12, 1.0, th)
    c1 = np.where(th < 1e-12, 1.0, np.sin(safe) / safe)
    c2 = np.where(th < 1e-12, 0.5, (1 - np.cos(safe)) / safe**2)
    return np.eye(3) + c1 * K + c2 * (K @ K)


def forward_kinematics_batch(a: ArrayLike, b: ArrayLike, lengths: ArrayLike, R0: ArrayLike, p0: ArrayLike,
                             tol: float = 1e-12, maxiter: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched Newton forward kinematics (as :func:`forward_kinematics`) for leg lengths (K, 6)
    from initial poses R0 (K, 3, 3), p0 (K, 3). Returns (R, p, residual (K,) [m])."""
    R, p = np.array(R0, float), np.array(p0, float)
    lengths = np.asarray(lengths, float)
    a, bT = np.asarray(a, float), np.asarray(b, float).T
    for _ in range(maxiter + 1):
        Rb = np.swapaxes(R @ bT, -1, -2)  # (K, 6, 3): R b_i, shared by the legs and J_x (Eq. 37, 40)
        r = p[..., None, :] + Rb - a
        L = np.sqrt(np.einsum("...ij,...ij->...i", r, r))
        err = L - lengths
        res = np.max(np.abs(err), axis=-1)
        if np.all(res < tol) or _ == maxiter:
            break
        sv = r / L[..., None]
        J = np.concatenate([sv, np.cross(Rb, sv)], axis=-1)
        dx = np.linalg.solve(J, -err[..., None])[..., 0]
        p = p + dx[..., :3]
        R = _exp_so3_batch(dx[..., 3:]) @ R
    return R, p, res


def nominal_pose(a: ArrayLike, b: ArrayLike, length_mid: float) -> np.ndarray:
    """Position p [m] of the unrotated, centred platform at which the legs' mean length is
    ``length_mid`` (the reference pose for the singularity measure)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    d = b[:, :2] - a[:, :2]
    dz = b[:, 2] - a[:, 2]
    h2 = length_mid**2 - np.mean(np.sum(d * d, axis=1))
    return np.array([0.0, 0.0, float(np.sqrt(h2) - np.mean(dz))])


def length_scale(b: ArrayLike) -> float:
    """Mean platform joint radius [m]: scales the rotation columns of J_x to length."""
    return float(np.mean(np.linalg.norm(np.asarray(b, float)[:, :2], axis=1)))


def singularity_measure(a: ArrayLike, b: ArrayLike, R: ArrayLike, p: ArrayLike) -> np.ndarray:
    """det of J_x (Eq. 40) with its rotation columns divided by the length scale; 0 at singularity."""
    J = kinematic_jacobian(a, b, R, p).copy()
    J[..., 3:] /= length_scale(b)
    return np.linalg.det(J)
