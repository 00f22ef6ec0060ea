"""The serial joints of a hybrid robot as servo axes: a position loop of given bandwidth with
velocity and acceleration feedforward (issue 16 item 3).

Each joint i follows its command q_c(t) as the second-order closed loop of a cascaded position /
velocity drive (the textbook servo-axis model, e.g. Ellis, *Control System Design Guide*, ch. 17):

    q'' = w^2 (q_c - q) + 2 zeta w (k_v q_c' - q') + k_a q_c''                       (1)

with w = 2 pi f_bw the closed-loop natural frequency [rad/s], zeta its damping, k_v the velocity
feedforward and k_a the acceleration feedforward fractions. The following error e = q_c - q obeys

    e'' + 2 zeta w e' + w^2 e = (1 - k_a) q_c'' + 2 zeta w (1 - k_v) q_c'             (2)

so that under a constant commanded acceleration a (and k_v = 1) it settles at
e = (1 - k_a) a / w^2, and a step of the command appears in e in full and decays with w.
The seeds give no drive data: the values in ``<robot>_dynamics.toml`` are ASSUMPTIONs.

:func:`simulate_servo_axes` integrates (1) exactly for inputs linear between the samples (first-
order hold, the matrix exponential of the augmented system), every sample at once (a prefix scan of
the linear recursion, :func:`affine_scan`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class ServoAxis:
    """One servo axis: bandwidth_hz [Hz] (w = 2 pi f), damping [-], velocity_feedforward and
    acceleration_feedforward [-] (fractions of the commanded rate / acceleration fed forward),
    following_error_limit [m | rad] (the drive's following-error window: beyond it a drive
    trips)."""

    bandwidth_hz: float
    damping: float
    velocity_feedforward: float = 1.0
    acceleration_feedforward: float = 0.0
    following_error_limit: float = math.inf

    def __post_init__(self) -> None:
        for name in ("bandwidth_hz", "damping", "following_error_limit"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ServoAxis.{name} must be positive, got {getattr(self, name)!r}")

    @property
    def omega(self) -> float:
        return 2.0 * math.pi * self.bandwidth_hz


@dataclass(frozen=True, eq=False)
class ServoResult:
    """Simulated serial joints: q, qd (K, n) [m | rad, /s] at the command's samples; error =
    q_c - q (K, n); max_error (n,) of |error|."""

    q: np.ndarray
    qd: np.ndarray
    error: np.ndarray

    @property
    def max_error(self) -> np.ndarray:
        return np.abs(self.error).max(axis=0) if len(self.error) else np.zeros(self.error.shape[1])


def foh_matrices(axis: ServoAxis, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretisation of Eq. (1) with inputs u = (q_c, q_c', q_c'') linear over a period:
    x_{k+1} = Ad x_k + B0 u_k + B1 u_{k+1} (x = (q, q'))."""
    w, z = axis.omega, axis.damping
    A = np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]])
    B = np.array([[0.0, 0.0, 0.0], [w * w, 2.0 * z * w * axis.velocity_feedforward, axis.acceleration_feedforward]])
    # augmented: d/dt [x; u; du] = [[A, B, 0], [0, 0, I], [0, 0, 0]] [x; u; du], du = (u_{k+1} - u_k) / dt
    M = np.zeros((8, 8))
    M[:2, :2], M[:2, 2:5], M[2:5, 5:8] = A * dt, B * dt, np.eye(3)
    E = expm(M)
    Ad, G0, G1 = E[:2, :2], E[:2, 2:5], E[:2, 5:8]  # G1 multiplies du * dt = u_{k+1} - u_k
    return Ad, G0 - G1, G1


def simulate_servo_axes(axes: tuple[ServoAxis, ...], dt: float, q_cmd: np.ndarray, qd_cmd: np.ndarray,
                        qdd_cmd: np.ndarray) -> ServoResult:
    """Simulate Eq. (1) for every joint along the sampled command (K, n) [SI], starting on the
    command at its rate (the axes are in their steady state before the first sample)."""
    q_cmd, qd_cmd, qdd_cmd = (np.asarray(a, float) for a in (q_cmd, qd_cmd, qdd_cmd))
    K, n = q_cmd.shape
    if len(axes) != n:
        raise ValueError(f"{len(axes)} servo axes for {n} joints")
    q, qd = np.empty((K, n)), np.empty((K, n))
    for j, ax in enumerate(axes):
        Ad, B0, B1 = foh_matrices(ax, dt)
        u = np.column_stack([q_cmd[:, j], qd_cmd[:, j], qdd_cmd[:, j]])
        drive = u[:-1] @ B0.T + u[1:] @ B1.T  # (K-1, 2)
        x0 = np.array([q_cmd[0, j], qd_cmd[0, j]])
        if K > 1:
            drive[0] += Ad @ x0
        x = affine_scan(Ad, drive)
        q[0, j], qd[0, j] = x0
        q[1:, j], qd[1:, j] = x[:, 0], x[:, 1]
    return ServoResult(q=q, qd=qd, error=q_cmd - q)


def affine_scan(A: np.ndarray, d: np.ndarray) -> np.ndarray:
    """All states of the recursion x_{k+1} = A x_k + d_k from x_0 = 0 at once: returns
    y (K, m) with y_k = sum_{i <= k} A^(k - i) d_i (= x_{k+1}), for A (m, m) and d (K, m), by a
    prefix scan (Hillis-Steele: log2 K vectorised steps y_k += A^s y_{k-s}, s = 1, 2, 4, ...)
    instead of K scalar steps."""
    y = np.array(d, float)
    P = np.asarray(A, float)
    s = 1
    while s < len(y):
        y[s:] = y[s:] + y[:-s] @ P.T
        P = P @ P
        s *= 2
    return y
