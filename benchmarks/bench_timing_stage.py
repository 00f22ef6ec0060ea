"""Benchmark: the timing stage of a warm plan (planner.stages.timelaw.time_law).

For the example path (examples/paths/thesis_line.csv at the default 1 mm spacing, 201 waypoints)
and the dense one (0.1 mm, 2001 waypoints): one plan on a warm Planner (seed 0, default
settings: jerk-limited timing, approach and retreat moves), then the stage alone re-run on that
plan's inputs (best of 7), and ``result.stage_times.timing_s`` of 5 further plans (best).

The machine is shared: read best-of figures, and compare before/after in the same minute.

    python benchmarks/bench_timing_stage.py
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

from common import best_of, warm_example_plans  # noqa: E402

from dynamics.description import load_robot  # noqa: E402
from planner.plan import plan_path  # noqa: E402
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


if __name__ == "__main__":
    main()
