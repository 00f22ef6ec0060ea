"""Benchmark: the timing stage of a warm plan (planner.stages.timelaw.time_law) and the one-pass
spline evaluation it uses (planner.cubic) against scipy's separate derivative calls.

For the example path (examples/paths/thesis_line.csv at the default 1 mm spacing, 201 waypoints)
and the dense one (0.1 mm, 2001 waypoints): one plan on a warm Planner (seed 0, default
settings: jerk-limited timing, approach and retreat moves), then the stage alone re-run on that
plan's inputs (best of 7), and ``result.stage_times.timing_s`` of 5 further plans (best). Then,
on the example plan's path samples, q(s), q'(s) sd, q''(s) sd^2 + q'(s) sdd from
``cubic_path_kinematics`` against three ``CubicSpline.__call__`` (orders 0, 1, 2) and the chain
rule, with the largest difference (0: bit-identical).

The machine is shared: read best-of figures, and compare before/after in the same minute.

    python benchmarks/bench_timing_stage.py
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
from common import best_of, warm_example_plans  # noqa: E402
from scipy.interpolate import CubicSpline  # noqa: E402

from dynamics.description import load_robot  # noqa: E402
from planner.cubic import cubic_path_kinematics, cubic_table  # noqa: E402
from planner.plan import path_parameter, plan_path  # noqa: E402
from planner.stages.problem import make_problem  # noqa: E402
from planner.stages.timelaw import time_law  # noqa: E402


def main() -> None:
    robot = load_robot("iwr")
    print("timing stage (time_law) of a warm plan, thesis line example; best-of wall times")
    for label, settings, wp, planner, res in warm_example_plans(robot):
        problem = make_problem(wp, robot, settings)
        feed = res.timing_stage.feed
        stage = best_of(7, lambda: time_law(problem, res.smooth, feed=feed))
        plans = [plan_path(wp, robot, settings, planner=planner, discretised=True) for _ in range(5)]
        print(f"  {label}: {len(res.trajectory.t)} samples, {res.timing_stage.path.n_pieces} path pieces; "
              f"time_law {stage * 1e3:.1f} ms (best of 7); stage_times.timing_s "
              f"{min(p.stage_times.timing_s for p in plans) * 1e3:.1f} ms (best of 5 plans of "
              f"{min(p.plan_time_s for p in plans):.3f} s)")
        if label.startswith("201"):
            example = (wp, res, settings)

    wp, res, settings = example
    sigma = path_parameter(wp, settings.angle_length)
    spline = CubicSpline(sigma, np.hstack([res.smooth.q, res.smooth.legs]))
    table = cubic_table(spline)
    p = res.timing_stage.path
    s, sd, sdd = p.s, p.sd, p.sdd

    def scipy_three() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        dq = spline(s, 1)
        return spline(s), dq * sd[:, None], spline(s, 2) * (sd**2)[:, None] + dq * sdd[:, None]

    diff = max(float(np.max(np.abs(a - b))) for a, b in zip(scipy_three(), cubic_path_kinematics(table, s, sd, sdd)))
    t_scipy = best_of(7, scipy_three)
    t_cubic = best_of(7, lambda: cubic_path_kinematics(table, s, sd, sdd))
    print(f"path kinematics on {s.size} samples x {table.n} joints: scipy (3 calls + chain rule) "
          f"{t_scipy * 1e3:.1f} ms, one pass {t_cubic * 1e3:.1f} ms (x{t_scipy / t_cubic:.2f}); "
          f"max |difference| {diff:.1e}")


if __name__ == "__main__":
    main()
