"""Deformation of the Stewart workspace borders under a 5 kN tool load (thesis 3.2.3, Fig. 18).

Publication II, Fig. 7. The serial joints are held at q_A (the model's stiffest configuration at
point A); the Stewart platform moves its end-effector frame X5 over the 200 x 200 x 200 mm cube
workspace whose lower face is 450 mm above the Stewart base plane:

    p45 = position of X5 in the base frame X4, x, y in [-0.1, 0.1] m, z in [0.45, 0.65] m,
    R45 = I (X5 unrotated relative to X4).

At each sampled point of the 12 cube edges the tool pose in the global frame is
T_0_tcp = T_04(q_A) T_45 T_tool, and the TCP deflection under the wrench w is

    [d; theta] = K^-1 w,   d = TCP translation [m] (global axes, then rotated into X4),

with (a) K_stewart (serial part rigid, thesis Eq. 46) and (b) K (serial part flexible, Eq. 55).
Load: a force of 5 kN normal to the end-effector plane pointing into the platform,
f = -5000 N * z5 (z5 = the platform normal, pointing from the platform to the tool), no moment;
this is the reaction of the workpiece on a tool pressed against it.

Each cube face (Fig. 18 (i)-(vi): bottom z4 = 450, top z4 = 650, left x4 = -100, right x4 = +100,
front y4 = -100, back y4 = +100 mm) gets one PNG in 3D axes of X4 [mm]: the undeformed border
(solid line), the deformed border with the serial part rigid (stars) and flexible (circles), the
deflections magnified by --scale, equal scales on the three axes (the other cube edges in light
grey for orientation). A border point is the X5 origin p45 displaced by the TCP
deflection d at that pose.

Run:  python examples/workspace_deformation.py [--out DIR] [--scale 200] [--samples 21]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dynamics.description import load_robot  # noqa: E402
from dynamics.hybrid import HybridKinematics  # noqa: E402
from dynamics.kinematics import serial_fk  # noqa: E402
from dynamics.spatial import rpy_to_matrix  # noqa: E402
from stiffness import indices  # noqa: E402
from stiffness.model import StiffnessModel  # noqa: E402

Q_A = np.array([1.74933, 0.35600, np.radians(28.8187), np.radians(-77.1055)])  # [m, m, rad, rad]
HALF = 0.1  # m, half side of the cube in x4, y4
Z_LO, Z_HI = 0.45, 0.65  # m, lower and upper face above the base plane
LOAD = 5000.0  # N, magnitude of the force along -z5

# Face name -> (fixed axis index, fixed value [m]); Fig. 18 (i)-(vi).
FACES = {
    "bottom": (2, Z_LO),
    "top": (2, Z_HI),
    "left": (0, -HALF),
    "right": (0, HALF),
    "front": (1, -HALF),
    "back": (1, HALF),
}


def cube_vertices() -> np.ndarray:
    """The 8 cube corners (8, 3) in X4 [m]; index bits (x, y, z) = (i & 1, i & 2, i & 4)."""
    return np.array([[(-HALF, HALF)[i & 1], (-HALF, HALF)[(i >> 1) & 1], (Z_LO, Z_HI)[(i >> 2) & 1]]
                     for i in range(8)])


def cube_edges() -> list[tuple[int, int]]:
    """The 12 edges as vertex index pairs (corners differing in exactly one coordinate)."""
    return [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]


def sample_edges(samples: int) -> np.ndarray:
    """Points along every edge, (12, samples, 3) in X4 [m], end points included."""
    v = cube_vertices()
    t = np.linspace(0.0, 1.0, samples)[:, None]
    return np.array([v[i] + t * (v[j] - v[i]) for i, j in cube_edges()])


def tool_poses(robot, R4, p4, p45):
    """Global TCP poses for X5 at p45 (M, 3) in X4 with R45 = I: T_0_tcp = T_04 T_45 T_tool.

    Returns (p_tool (M, 3) [m], R_tool (3, 3), R5 (3, 3)); R5 = R4 since X5 is unrotated.
    """
    R5 = R4
    p5 = p4 + p45 @ R4.T
    R5t = rpy_to_matrix(robot.tool.rpy)
    p_tool = p5 + R5 @ np.asarray(robot.tool.origin, float)
    return p_tool, R5 @ R5t, R5


def deflections_x4(K, wrench, R4) -> np.ndarray:
    """TCP translations d = (K^-1 w)[:3] (M, 3), rotated from global axes into X4 [m]."""
    u = np.linalg.solve(K, np.broadcast_to(wrench, (len(K), 6))[..., None])[..., 0]
    return u[:, :3] @ R4  # d4 = R4^T d for each row


def check_reach(kin, q, p_tool, R_tool) -> tuple[np.ndarray, np.ndarray]:
    """Hybrid IK with stroke checks; raises if any point leaves a stroke. Returns (legs, margins) [m]."""
    res = kin.inverse(q[None], p_tool, R_tool)
    if not res.reachable.all():
        bad = [r for r in res.reasons if r]
        raise SystemExit(f"{len(bad)} workspace points are not reachable, e.g. {bad[0]}")
    return res.legs, res.stroke_margin


def face_mask(points: np.ndarray, face: str) -> np.ndarray:
    """Which of the 12 edges (points (12, S, 3)) lie on the face."""
    axis, value = FACES[face]
    return np.all(np.isclose(points[:, :, axis], value), axis=1)


def plot_face(face: str, number: str, points, d_rigid, d_flex, scale: float, out: Path) -> Path:
    """One PNG: undeformed border, deformed borders (rigid serial: stars, flexible: circles), mm."""
    mask = face_mask(points, face)
    fig = plt.figure(figsize=(7.0, 6.6))
    ax = fig.add_subplot(projection="3d")
    for edge in np.flatnonzero(~mask):  # the rest of the cube, for orientation
        ax.plot(*(points[edge] * 1e3).T, "-", color="0.75", lw=0.8)
    drawn = [points[mask] * 1e3]
    for k, edge in enumerate(np.flatnonzero(mask)):
        p = points[edge] * 1e3
        pr = p + scale * d_rigid[edge] * 1e3
        pf = p + scale * d_flex[edge] * 1e3
        drawn += [pr, pf]
        first = k == 0
        ax.plot(*p.T, "k-", lw=1.5, label="undeformed border" if first else None)
        ax.plot(*pr.T, "*", color="tab:blue", ms=6, ls=":", lw=0.8,
                label="deformed, serial part rigid (K_stewart)" if first else None)
        ax.plot(*pf.T, "o", color="tab:red", ms=4, mfc="none", ls=":", lw=0.8,
                label="deformed, serial part flexible (K)" if first else None)
    ax.set_xlabel("x4 [mm]")
    ax.set_ylabel("y4 [mm]")
    ax.set_zlabel("z4 [mm]")
    _equal_axes(ax, np.concatenate([a.reshape(-1, 3) for a in drawn] + [points.reshape(-1, 3) * 1e3]))
    ax.view_init(elev=22, azim=-58)
    ax.set_title(f"Fig. 18 ({number}) {face} face of the workspace, X4 frame\n"
                 f"5 kN along -z5; deflections magnified x{scale:g}", fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    path = out / f"{number}_{face}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _equal_axes(ax, xyz: np.ndarray) -> None:
    """Same mm per unit on all three axes, so the magnified deflections are not distorted."""
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2 * 1.02
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))


def where(points_flat, k) -> str:
    """Location of flat point k: p45 in X4 [mm]."""
    x, y, z = points_flat[k] * 1e3
    return f"p45 = ({x:+.0f}, {y:+.0f}, {z:.0f}) mm"


def report(name: str, d: np.ndarray, points: np.ndarray) -> None:
    """Print the largest and smallest |d| [um] and where they occur."""
    flat = points.reshape(-1, 3)
    n = np.linalg.norm(d.reshape(-1, 3), axis=1)
    kmax, kmin = int(np.argmax(n)), int(np.argmin(n))
    dmax = d.reshape(-1, 3)[kmax] * 1e6
    print(f"  {name:<24} max |d| = {n[kmax] * 1e6:8.1f} um at {where(flat, kmax)}"
          f"  (d4 = [{dmax[0]:+.1f}, {dmax[1]:+.1f}, {dmax[2]:+.1f}] um)")
    print(f"  {'':<24} min |d| = {n[kmin] * 1e6:8.1f} um at {where(flat, kmin)}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/workspace_deformation", help="output directory for the PNGs")
    ap.add_argument("--scale", type=float, default=200.0, help="deflection magnification factor [-]")
    ap.add_argument("--samples", type=int, default=21, help="points per cube edge")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    robot = load_robot("iwr")
    kin = HybridKinematics(robot)
    sm = StiffnessModel(robot)
    R4, p4 = serial_fk(kin.serial, Q_A)
    points = sample_edges(args.samples)  # (12, S, 3) in X4
    p_tool, R_tool, R5 = tool_poses(robot, R4, p4, points.reshape(-1, 3))

    legs, margin = check_reach(kin, Q_A, p_tool, R_tool)
    res = sm.evaluate(Q_A[None], p_tool, R_tool)
    assert np.allclose(res.legs, legs, atol=1e-12)
    # -5000 N along z5: tool_wrench presses `load` N against the z axis of the frame it is given.
    w = indices.tool_wrench(R5, load=LOAD)
    d_rigid = deflections_x4(res.K_stewart, w, R4).reshape(points.shape)
    d_flex = deflections_x4(res.K, w, R4).reshape(points.shape)

    lo, hi = kin.leg_range
    print(f"Workspace deformation (thesis Fig. 18) at q_A = [{Q_A[0]:.5f} m, {Q_A[1]:.5f} m, "
          f"{np.degrees(Q_A[2]):.4f} deg, {np.degrees(Q_A[3]):.4f} deg]")
    print(f"  cube x4, y4 in [-100, 100] mm, z4 in [450, 650] mm; 12 edges x {args.samples} points "
          f"= {points.shape[0] * points.shape[1]} poses; load {LOAD:g} N along -z5")
    print(f"  reachability: all {len(legs)} points within the leg strokes [{lo:.3f}, {hi:.3f}] m; "
          f"legs {legs.min():.4f}..{legs.max():.4f} m, least stroke margin {margin.min() * 1e3:.1f} mm")
    report("(a) serial part rigid", d_rigid, points)
    report("(b) serial part flexible", d_flex, points)
    paths = [plot_face(face, num, points, d_rigid, d_flex, args.scale, out)
             for face, num in zip(FACES, ["i", "ii", "iii", "iv", "v", "vi"])]
    print(f"  deflections magnified x{args.scale:g}; wrote {len(paths)} PNGs to {out}/")


if __name__ == "__main__":
    main()
