"""Path fidelity between waypoints (issue 15 item 4): corner stops and the tool's deviation.

The planner resolves the joints at the waypoints (where the tool pose is exact by inverse
kinematics); between them the time law moves the joints along a cubic spline through the
waypoints' joints (planner.timing), and the tool follows the forward kinematics of that spline.
Two things take it off the path there:

- **Corners.** Where the path turns abruptly (a polyline's vertex), the joint path has a kink and
  its spline rings around it, like the spline of max(0, x), which leaves the data by RING = 0.085
  of the change of slope times the spacing (planner.spline_bounds): at a 90 deg corner with 1 mm
  waypoints the tool passed 85 um off the polyline. The time law therefore stops the tool at
  every *corner* (:func:`corner_waypoints`): each stretch between corners gets its own spline and
  is timed rest to rest (:func:`spline_pieces`), so nothing is interpolated across the kink. A
  corner is a waypoint where the path's direction in (position, angle_length x rotation) turns by
  more than at both its neighbours (an arc turns by the same angle at each of its points and is
  not a corner) and where the ring that excess turn would cause, RING x 2 sin(excess / 2) x the
  longer of the two waypoint spacings, would exceed half the path tolerance.
- **Interpolation.** Elsewhere the tool leaves the waypoints' polyline by the joint spline's
  interpolation error, small at the default 1 mm spacing; the plan measures it
  (:func:`path_deviation`) and halves the intervals where it exceeds the tolerance
  (planner.paths.refine, planner.plan), then plans again.

The deviation of a sampled tool position (forward kinematics of the sampled joints, the CSV's
x_m, y_m, z_m) is its distance to the input path: the nearest point of its own waypoint interval
and of the two neighbouring ones, each a straight segment or, on a path read from arc segments or
G2/G3 moves, its arc (ToolPath.arc_centres). The
orientation deviation is the angle between the sampled tool rotation and the path's rotation
(slerp between the interval's waypoints at the sample's path parameter).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from dynamics.trajectory import SegmentKind, ToolPoseSamples, Trajectory
from planner.paths import ToolPath

RING = 0.085  # depth of a cubic spline's ring at a kink per unit slope change and spacing (max(0, x))


def _steps(path: ToolPath, angle_length: float) -> tuple[np.ndarray, np.ndarray]:
    """((N-1, 6) unit direction, (N-1,) length [m]) of each waypoint interval in (position,
    angle_length x rotation vector in the global frame); the lengths are planner.stages.timelaw's
    path parameter steps."""
    dp = np.diff(path.positions, axis=0)
    R = path.rotations
    rel = Rotation.from_matrix(np.swapaxes(R[:-1], 1, 2) @ R[1:]).as_rotvec()  # in the frame of R_k
    w = np.einsum("kij,kj->ki", R[:-1], rel)  # global frame
    d = np.hstack([dp, angle_length * w])
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return d / np.where(n > 0, n, 1.0), n[:, 0]


def turning_angles(path: ToolPath, angle_length: float) -> np.ndarray:
    """(N,) [rad] the angle between the incoming and outgoing interval directions at each
    waypoint (:func:`_tangents`); 0 at both ends."""
    out = np.zeros(path.n)
    if path.n >= 3:
        u, _ = _steps(path, angle_length)
        c = np.clip(np.sum(u[:-1] * u[1:], axis=1), -1.0, 1.0)
        out[1:-1] = np.arctan2(np.linalg.norm(_wedge(u[:-1], u[1:]), axis=1), c)
    return out


def _wedge(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a ^ b| components for 6-vectors (sin of the angle for unit vectors), as a (k, 15) array."""
    i, j = np.triu_indices(a.shape[1], 1)
    return a[:, i] * b[:, j] - a[:, j] * b[:, i]


def corner_waypoints(path: ToolPath, angle_length: float, tolerance: float) -> tuple[int, ...]:
    """Waypoints where the tool stops (see the module docstring): the excess turn over both
    neighbours' turns would ring by more than tolerance / 2 [m] in a spline through the joints."""
    if path.n < 3:
        return ()
    th = turning_angles(path, angle_length)
    _, h = _steps(path, angle_length)
    excess = th[1:-1] - np.maximum(th[:-2], th[2:])
    spacing = np.maximum(h[:-1], h[1:])
    ring = RING * 2.0 * np.sin(np.clip(excess, 0.0, np.pi) / 2.0) * spacing
    return tuple(int(k) + 1 for k in np.flatnonzero((excess > 0) & (ring > 0.5 * tolerance)))


def spline_pieces(n_waypoints: int, corners: tuple[int, ...]) -> tuple[tuple[int, int], ...]:
    """[first, stop) waypoint ranges of the stretches between corners; consecutive stretches share
    their corner waypoint."""
    cuts = [0] + [k for k in sorted(corners) if 0 < k < n_waypoints - 1] + [n_waypoints - 1]
    return tuple((a, b + 1) for a, b in zip(cuts[:-1], cuts[1:]))


@dataclass(frozen=True, eq=False)
class PathDeviation:
    """How far the timed tool leaves the path (see the module docstring).

    success : max_position <= tolerance; message : the figures and where.
    tolerance [m]; max_position [m] the largest distance of a sampled tool position from the
    waypoints' polyline; max_orientation [rad] the largest angle from the path's rotation;
    worst_sample (trajectory sample index) and worst_interval (waypoint k: between k and k + 1)
    of max_position; interval_position (N-1,) [m] the largest distance per waypoint interval;
    corners : the waypoints where the tool stops; n_refinements : times the plan halved the
    intervals beyond the tolerance and planned again; n_samples : path samples measured.
    """

    success: bool
    message: str
    tolerance: float
    max_position: float
    max_orientation: float
    worst_sample: int
    worst_interval: int
    interval_position: np.ndarray
    corners: tuple[int, ...]
    n_samples: int
    n_refinements: int = 0

    def bad_intervals(self) -> np.ndarray:
        """Waypoint intervals whose largest deviation exceeds the tolerance."""
        return np.flatnonzero(self.interval_position > self.tolerance)


def segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(K,) distance of each point (K, 3) to its segment a[k] -> b[k] (K, 3) [m]."""
    d = b - a
    dd = np.sum(d * d, axis=1)
    t = np.clip(np.sum((points - a) * d, axis=1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * d), axis=1)


def arc_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray, nrm: np.ndarray) -> np.ndarray:
    """(K,) distance [m] of each point (K, 3) to its arc piece from a[k] to b[k] about the centre
    c[k] with unit normal nrm[k] (the radius blended linearly in angle from |a - c| to |b - c|, as
    the path's arcs): sqrt(height over the plane^2 + (in-plane radius - arc radius)^2) where the
    point's angle lies within the piece, else the distance to the nearer end."""
    u0, u1, w = a - c, b - c, points - c
    h = np.sum(w * nrm, axis=1)
    wp = w - h[:, None] * nrm
    r0, r1 = np.linalg.norm(u0, axis=1), np.linalg.norm(u1, axis=1)
    e1 = u0 / r0[:, None]
    e2 = np.cross(nrm, e1)
    phi = np.arctan2(np.sum(u1 * e2, axis=1), np.sum(u1 * e1, axis=1))  # signed sweep of the piece
    psi = np.arctan2(np.sum(wp * e2, axis=1), np.sum(wp * e1, axis=1))
    f = np.where(np.abs(phi) > 0, psi / np.where(phi != 0, phi, 1.0), 0.0)
    inside = (f >= 0.0) & (f <= 1.0)
    r = r0 + (r1 - r0) * np.clip(f, 0.0, 1.0)
    d_arc = np.sqrt(h * h + (np.linalg.norm(wp, axis=1) - r) ** 2)
    d_end = np.minimum(np.linalg.norm(points - a, axis=1), np.linalg.norm(points - b, axis=1))
    return np.where(inside, d_arc, d_end)


def interval_distances(path: ToolPath, points: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(K,) distance [m] of each point (K, 3) to the path's interval k[i]: its segment, or its arc."""
    W = path.positions
    out = segment_distances(points, W[k], W[k + 1])
    if path.arc_centres is not None:
        c = path.arc_centres[k]
        on_arc = np.all(np.isfinite(c), axis=1)
        if on_arc.any():
            i = np.flatnonzero(on_arc)
            kk = k[i]
            out[i] = arc_distances(points[i], W[kk], W[kk + 1], c[i], path.arc_normals[kk])
    return out


def _orientation_deviation(R: np.ndarray, k: np.ndarray, f: np.ndarray, Rs: np.ndarray) -> np.ndarray:
    """(K,) [rad] the angle between each sampled rotation Rs (K, 3, 3) and the path's rotation at
    fraction f of interval k, R_k E(f w_k) (slerp: E the rotation by f |w_k| about w_k, w_k the
    rotation vector of R_k^T R_k+1), from the trace: with M = R_k^T Rs, u = w_k / |w_k|, theta =
    f |w_k|, tr(E^T M) = cos(theta) tr M + sin(theta) u.(M32 - M23, M13 - M31, M21 - M12) +
    (1 - cos(theta)) u^T M u, and the angle is arccos((tr(E^T M) - 1) / 2) (about 1e-8 rad of
    rounding noise near zero)."""
    w = Rotation.from_matrix(np.swapaxes(R[:-1], 1, 2) @ R[1:]).as_rotvec()  # per interval
    nw = np.linalg.norm(w, axis=1)
    u = (w / np.where(nw > 0, nw, 1.0)[:, None])[k]
    th = f * nw[k]
    M = np.swapaxes(R, 1, 2)[k] @ Rs
    tr = M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2]
    skew = np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], axis=1)
    uMu = np.einsum("ki,kij,kj->k", u, M, u)
    c, sn = np.cos(th), np.sin(th)
    t = c * tr + sn * np.sum(u * skew, axis=1) + (1.0 - c) * uMu
    return np.arccos(np.clip((t - 1.0) / 2.0, -1.0, 1.0))


def path_deviation(path: ToolPath, sigma: np.ndarray, trajectory: Trajectory, tool: ToolPoseSamples,
                   tolerance: float, corners: tuple[int, ...] = ()) -> PathDeviation:
    """Deviation of the PATH samples' tool poses from ``path`` (the discretised waypoints, whose
    path parameter is ``sigma`` (N,), as the samples' trajectory.s); see the module docstring."""
    on = np.flatnonzero(trajectory.is_kind(SegmentKind.PATH)) if trajectory.segment_kinds else \
        np.arange(trajectory.n_samples)
    N = path.n
    per = np.zeros(max(N - 1, 0))
    if on.size == 0 or N < 2:
        return PathDeviation(True, "no path samples", tolerance, 0.0, 0.0, -1, -1, per, corners, 0)
    s = np.asarray(trajectory.s, float)[on]
    k = np.clip(np.searchsorted(sigma, s, side="right") - 1, 0, N - 2)
    P = tool.positions[on]
    dist = np.full(on.size, np.inf)
    for off in (-1, 0, 1):
        j = np.clip(k + off, 0, N - 2)
        dist = np.minimum(dist, interval_distances(path, P, j))
    f = np.clip((s - sigma[k]) / (sigma[k + 1] - sigma[k]), 0.0, 1.0)
    ang = _orientation_deviation(path.rotations, k, f, tool.rotations[on])
    first = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])  # k is sorted: the samples run along the path
    per[k[first]] = np.maximum.reduceat(dist, first)
    w = int(np.argmax(dist))
    mx = float(dist[w])
    ok = bool(mx <= tolerance)
    where = f"between waypoints {int(k[w])} and {int(k[w]) + 1}"
    labels = path.labels
    if labels and int(k[w]) + 1 < len(labels):
        a, b = labels[int(k[w])], labels[int(k[w]) + 1]
        inner = b if b.startswith("between") or a == b else a if a.startswith("between") else f"{a} .. {b}"
        where += f" ({path.source} {inner})" if path.source else f" ({inner})"
    msg = (f"the tool keeps within {mx * 1e6:.3g} um of the path (tolerance {tolerance * 1e6:.3g} um; largest "
           f"{where}), orientation within {np.degrees(ang.max()):.3g} deg; {len(corners)} corner stop(s)")
    if not ok:
        msg = (f"the tool passes {mx * 1e6:.3g} um from the path {where}, beyond the path tolerance "
               f"{tolerance * 1e6:.3g} um")
    return PathDeviation(ok, msg, float(tolerance), mx, float(ang.max()), int(on[w]), int(k[w]), per,
                         tuple(corners), int(on.size))
