"""Benchmark: the sweep stage of a warm plan (planner.stages.sweep: the verified Newton
continuation steps, the batched gap filling and their fallbacks).

For the example path (examples/paths/thesis_line.csv at the default 1 mm spacing, 201 waypoints)
and the dense one (0.1 mm, 2001 waypoints): one plan on a warm Planner (seed 0, default
settings), then ``result.stage_times.sweep_s`` of 7 further plans (best and median), the whole
plan's time (best) and the sweep's Newton/IPOPT iteration count; every repeated plan must give
the first plan's resolved joints bit for bit (the stage is deterministic).

The machine is shared: read best-of figures, and compare before/after in the same minute (two
checkouts: run this script with PYTHONPATH at each, alternating).

    python benchmarks/bench_sweep_stage.py
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402
from common import warm_example_plans  # noqa: E402

from dynamics.description import load_robot  # noqa: E402
from planner.plan import plan_path  # noqa: E402


def main(repeats: int = 7) -> None:
    robot = load_robot("iwr")
    print(f"sweep stage of a warm plan, thesis line example; best of {repeats} (wall time)")
    for label, settings, wp, planner, first in warm_example_plans(robot):
        sweep_s, plan_s = [], []
        for _ in range(repeats):
            res = plan_path(wp, robot, settings, planner=planner, discretised=True)
            if not np.array_equal(res.sweep.q, first.sweep.q):
                raise AssertionError("a repeated plan resolved different joints")
            sweep_s.append(res.stage_times.sweep_s)
            plan_s.append(res.plan_time_s)
        print(f"  {label}: sweep {min(sweep_s) * 1e3:7.1f} ms (median {np.median(sweep_s) * 1e3:7.1f}), "
              f"plan {min(plan_s) * 1e3:7.1f} ms, {res.sweep.nit} iterations, {res.sweep.n_fallback} fallbacks")


if __name__ == "__main__":
    main()
