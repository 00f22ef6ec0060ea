"""The premise of stiffplan, shown in the closed-loop simulation (issue 8, item 9).

Plan the example line (examples/paths/thesis_line.csv) at the stiffness maximum, and the same
line, with the same timing, at a poor but reachable configuration: the carriage locked at the
serial joints that MINIMISE the least-eigenvalue index among 3000 random reachable ones (seed 0).
Simulate both path segments under publication I's milling force (51 Hz) with the phase-lag
controller, and print the simulated tool deviation of each beside the static compliance of each
configuration along the mean cutting force.

Run:  PYTHONPATH=$PWD python examples/premise_milling.py [--path FILE]   (default: the thesis line)
"""
from __future__ import annotations

import argparse

import numpy as np

from dynamics.description import load_robot
from dynamics.disturbances import MillingForce, milling_force_numeric
from dynamics.hybrid import HybridKinematics
from dynamics.hybrid_plant import base_poses, tool_poses, iwr_plant, load_platform_dynamics
from dynamics.simulate import forward_kinematics_batch
from dynamics.trajectory import SegmentKind, Trajectory
from planner.paths import discretise, load_path
from planner.plan import PlanSettings, plan_path
from planner.validate import ValidationSettings, validate_trajectory
from stiffness.indices import min_eig
from stiffness.model import StiffnessModel


def path_part(tr: Trajectory, q: np.ndarray | None = None) -> Trajectory:
    """The path segment of ``tr`` as its own trajectory (optionally with other joint values)."""
    on = tr.is_kind(SegmentKind.PATH)
    k = np.flatnonzero(on)
    sl = slice(int(k[0]), int(k[-1]) + 1)
    qq = tr.q[sl] if q is None else q
    qd = np.gradient(qq, tr.dt, axis=0)
    qdd = np.gradient(qd, tr.dt, axis=0)
    n = qq.shape[0]
    return Trajectory(dt=tr.dt, duration=(n - 1) * tr.dt, t=np.arange(n) * tr.dt, q=qq, qd=qd, qdd=qdd,
                      segment=np.zeros(n, int), s=tr.s[sl], sd=tr.sd[sl], sdd=tr.sdd[sl],
                      segment_durations=np.array([(n - 1) * tr.dt]), segment_kinds=(SegmentKind.PATH,),
                      joint_names=tr.joint_names)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--path", default="examples/paths/thesis_line.csv",
                    help="tool path file (default: the thesis line)")
    args = ap.parse_args(argv)
    robot = load_robot("iwr")
    n = robot.n_serial
    st = PlanSettings()
    path = load_path(args.path, spacing=st.spacing, angle_spacing=st.angle_spacing)
    res = plan_path(discretise(path, st.spacing, st.angle_spacing), robot, st, discretised=True)
    best = path_part(res.trajectory)
    # planned tool poses along the path (forward kinematics of the plan)
    plant = iwr_plant(robot, load_platform_dynamics("iwr"))
    R4, p4 = base_poses(robot, best.q[:, :n])
    R, p = forward_kinematics_batch(plant.model.a, plant.model.b, best.q[:, n:])
    pos, rot = tool_poses(plant.model, plant.tool_rotation, R4, p4, R, p)
    # a poor but reachable configuration: minimise the index over random serial joints
    hk = HybridKinematics(robot)
    sm = StiffnessModel(robot)
    rng = np.random.default_rng(0)
    cand = rng.uniform(robot.lower, robot.upper, size=(3000, n))
    check = np.linspace(0, len(pos) - 1, 21).astype(int)
    margin = robot.stewart.stroke_margin
    ok = np.ones(len(cand), bool)
    for k in check:
        ik = hk.inverse(cand, np.repeat(pos[k:k + 1], len(cand), 0), np.repeat(rot[k:k + 1], len(cand), 0), margin)
        ok &= ik.reachable
    cand = cand[ok]
    mid = len(pos) // 2
    K, _ = sm.stiffness(cand, np.repeat(pos[mid:mid + 1], len(cand), 0), np.repeat(rot[mid:mid + 1], len(cand), 0))
    q_poor = cand[int(np.argmin(min_eig(K)))]
    legs = hk.legs(np.repeat(q_poor[None], len(pos), 0), pos, rot)
    poor = path_part(res.trajectory, np.hstack([np.repeat(q_poor[None], len(pos), 0), legs]))
    poor = Trajectory(**{**poor.__dict__, "t": best.t, "s": best.s, "sd": best.sd, "sdd": best.sdd})
    # static compliance along the mean cutting force, at the middle of the path
    mill = MillingForce()
    f_tool = milling_force_numeric(mill, np.arange(0, 1.0, 1e-4)).mean(axis=0)
    w = np.concatenate([rot[mid] @ f_tool, np.zeros(3)])
    comp = {}
    for name, tr in (("stiffness maximum", best), ("index minimum", poor)):
        Kq, _ = sm.stiffness(tr.q[mid:mid + 1, :n], pos[mid:mid + 1], rot[mid:mid + 1])
        comp[name] = (np.linalg.norm(np.linalg.solve(Kq[0], w)[:3]), float(min_eig(Kq)[0]))
    out = {}
    for name, tr in (("stiffness maximum", best), ("index minimum", poor)):
        rep = validate_trajectory(robot, tr, ValidationSettings(controller="phase-lag", disturbance="milling"))
        e = np.linalg.norm(rep.tool_error, axis=1)
        late = e[250:]
        out[name] = (float(late.max()), float(np.sqrt(np.mean(late ** 2))), rep)
        q = tr.q[0, :n]
        print(f"{name:18s} joints l1 {q[0]:.4f} m, l2 {q[1]:.4f} m, a3 {np.degrees(q[2]):.2f} deg, "
              f"a4 {np.degrees(q[3]):.2f} deg; min-eig index {comp[name][1]:.4g}")
        print(f"{'':18s} static deflection along the mean cutting force {comp[name][0] * 1e6:.2f} um; "
              f"simulated tool deviation max {out[name][0] * 1e6:.2f} um, rms {out[name][1] * 1e6:.2f} um "
              f"(legs alone max {np.linalg.norm(rep.tool_error_rigid, axis=1)[250:].max() * 1e6:.2f} um); "
              f"{rep.message}")
    a, b = "stiffness maximum", "index minimum"
    print(f"ratio poor / best: simulated deviation max {out[b][0] / out[a][0]:.2f}, rms {out[b][1] / out[a][1]:.2f}; "
          f"static compliance along the force {comp[b][0] / comp[a][0]:.2f}; 1/min-eig {comp[a][1] / comp[b][1]:.2f}")


if __name__ == "__main__":
    main()
