"""Benchmark: the verify stage of a plan (forward kinematics of every sample + the limit check).

Plans examples/paths/thesis_line.csv (seed 0, default settings: 201 waypoints, 131 s at 2 ms =
65,713 samples of 10 joints), then times in the same warm process, best of 5:
- planner.stages.verify.tool_poses (HybridKinematics.tool_poses: serial FK + the Stewart FK of
  all samples at once, dynamics.stewart_path) and planner.stages.verify.verify;
- for comparison, the Stewart FK as it was before (batched Newton in blocks of 512 samples, each
  block started from the previous block's last pose, tol 1e-10), and the largest difference of
  the two platform poses.

    python benchmarks/bench_fk.py
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
from common import EXAMPLE, best_of  # noqa: E402

from dynamics.description import load_robot  # noqa: E402
from dynamics.stewart import forward_kinematics_batch, nominal_pose  # noqa: E402
from dynamics.stewart_path import forward_kinematics_path  # noqa: E402
from planner.paths import discretise, load_path  # noqa: E402
from planner.plan import plan_path  # noqa: E402
from planner.settings import PlanSettings  # noqa: E402
from planner.stages import verify as stage  # noqa: E402
from planner.warm import Planner  # noqa: E402

def block_newton(a: np.ndarray, b: np.ndarray, legs: np.ndarray, block: int = 512):
    """The previous Stewart FK of a trajectory: Newton in blocks, warm-started block to block."""
    K = len(legs)
    R, p = np.empty((K, 3, 3)), np.empty((K, 3))
    Rg, pg = np.eye(3), nominal_pose(a, b, float(np.mean(legs[0])))
    for k0 in range(0, K, block):
        sl = slice(k0, min(k0 + block, K))
        m = sl.stop - sl.start
        R[sl], p[sl], _ = forward_kinematics_batch(a, b, legs[sl], np.broadcast_to(Rg, (m, 3, 3)),
                                                   np.broadcast_to(pg, (m, 3)), tol=1e-10)
        Rg, pg = R[sl.stop - 1], p[sl.stop - 1]
    return R, p


def main() -> None:
    robot = load_robot("iwr")
    settings = PlanSettings(seed=0)
    wp = discretise(load_path(EXAMPLE), settings.spacing, settings.angle_spacing)
    planner = Planner(robot, settings.resolution())
    captured = {}
    import planner.plan as plan_module
    original = plan_module.tool_poses

    def capture(pl, problem, timed):
        captured["args"] = (problem, timed)
        return original(pl, problem, timed)

    plan_module.tool_poses = capture
    res = plan_path(wp, robot, settings, planner=planner, discretised=True)
    plan_module.tool_poses = original
    assert res.success, res.message
    problem, timed = captured["args"]
    q = timed.trajectory.q
    tool = stage.tool_poses(planner, problem, timed)
    t_tool = best_of(5, lambda: stage.tool_poses(planner, problem, timed))
    t_verify = best_of(5, lambda: stage.verify(problem, timed, tool))
    t_stage = best_of(5, lambda: stage.verify(problem, timed, stage.tool_poses(planner, problem, timed)))
    st = robot.stewart
    legs = q[:, robot.n_serial:]
    t_new = best_of(5, lambda: forward_kinematics_path(st.a, st.b, legs))
    t_old = best_of(3, lambda: block_newton(st.a, st.b, legs))
    fk = forward_kinematics_path(st.a, st.b, legs)
    R_old, p_old = block_newton(st.a, st.b, legs)
    print(f"{q.shape[0]} samples x {q.shape[1]} joints, best of 5 in a warm process")
    print(f"verify stage (tool_poses + verify): {t_stage * 1e3:.1f} ms "
          f"(tool_poses {t_tool * 1e3:.1f} ms, verify {t_verify * 1e3:.1f} ms)")
    print(f"FK leg residual: max {tool.residual.max():.2e} m")
    print(f"Stewart FK of the trajectory: {t_new * 1e3:.1f} ms (dynamics.stewart_path, {fk.n_coarse} coarse "
          f"samples, {fk.nit} chord steps, {fk.n_fallback} Newton fallbacks) against {t_old * 1e3:.1f} ms "
          f"(Newton in blocks of 512, best of 3)")
    print(f"difference of the platform poses: position {np.abs(fk.p - p_old).max():.2e} m, "
          f"rotation entries {np.abs(fk.R - R_old).max():.2e}")


if __name__ == "__main__":
    main()
