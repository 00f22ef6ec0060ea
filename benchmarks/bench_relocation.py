"""Benchmark: what a user waits for a cut longer than one carriage position (issue 7 item 3).

Lines along the track through point A's orientation (1 m and 2 m, feed 2 mm/s as the thesis's
line), planned with the carriage l1 locked per piece and relocated between pieces (the default),
and with l1 unlocked (continuous motion: ``--unlock l1``), at 5 mm and at the CLI's default 1 mm
spacing. One warm planner (the model built once, as a service would hold it); the first plan
builds the solvers. Prints the plan's wall time with its stages, the pieces, the relocations and
the index against the carriage-free optimum. Single-threaded BLAS.

    python benchmarks/bench_relocation.py [--spacing-mm 5 1] [--lengths 1 2]
"""
from __future__ import annotations

import argparse
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from dynamics.description import load_robot  # noqa: E402
from planner.paths import THESIS_POINT_A, ToolPath, discretise  # noqa: E402
from planner.plan import Planner, PlanSettings, plan_path  # noqa: E402


def line(length: float) -> ToolPath:
    a, rpy = THESIS_POINT_A
    pos = np.tile(a, (2, 1))
    pos[:, 0] = a[0] + np.array([-0.5, 0.5]) * length
    return ToolPath.from_poses(pos, np.tile(rpy, (2, 1)), 2e-3, source=f"{length} m line along the track")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacing-mm", type=float, nargs="+", default=[5.0, 1.0])
    ap.add_argument("--lengths", type=float, nargs="+", default=[1.0, 2.0])
    args = ap.parse_args()
    robot = load_robot("iwr")
    t0 = time.perf_counter()
    planner = Planner(robot, PlanSettings().resolution())
    print(f"planner built in {time.perf_counter() - t0:.2f} s")
    for sp in args.spacing_mm:
        for L in args.lengths:
            for locked in (("l1",), ()):
                s = PlanSettings(spacing=sp * 1e-3, locked=locked)
                wp = discretise(line(L), s.spacing, s.angle_spacing)
                t = time.perf_counter()
                res = plan_path(wp, robot, s, planner=planner, discretised=True)
                wall = time.perf_counter() - t
                st = res.stage_times
                head = (f"{L:.0f} m at {sp:g} mm ({wp.n} waypoints), l1 {'locked' if locked else 'unlocked'}: "
                        f"{res.status.value} in {wall:.1f} s (sweep {st.sweep_s:.1f}, smoothing {st.smoothing_s:.1f}, "
                        f"timing {st.timing_s:.1f}, verify {st.verify_s:.1f} s)")
                print(head)
                c = res.carriage
                if c is not None and c.success:
                    print(f"    {c.n_pieces} pieces: " + "; ".join(
                        f"waypoints {p.first}-{p.last} at l1 = {p.position:.4f} m (index min {p.index_min:.4g}, "
                        f"mean {p.index_mean:.4g})" for p in c.pieces))
                    print("    relocations: " + "; ".join(
                        f"waypoint {r.waypoint}: {r.position_from:.4f} -> {r.position_to:.4f} m in {r.duration_s:.1f} s"
                        for r in c.relocations))
                    print(f"    index / carriage-free index: worst {c.index_cost.ratio_min:.3f}, mean "
                          f"{c.index_cost.ratio_mean:.3f}; carriage stages {c.time_s:.1f} s")
                if res.success:
                    print(f"    index min {res.index_min:.6g}, mean {res.index_mean:.6g}; trajectory "
                          f"{res.trajectory.duration:.1f} s")


if __name__ == "__main__":
    main()
