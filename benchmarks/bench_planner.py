"""Benchmark: stiffplan's planner against the thesis's method on the thesis case.

Thesis method (Li 2014, section 3.3.2; publication IV): differential evolution at every
waypoint -- NP = 40 over (l1, l2, a3, a4) at the first (here: the middle) point, then NP = 30
over (l2, a3, a4) with the carriage locked, F = 0.8, CR = 0.7, tolerance 1e-5 -- positions only.
stiffplan: DE + NLP at the anchor, warm-started NLP waypoint by waypoint, smoothing QP, and
(not part of the thesis method) toppra/ruckig timing.

Both run in this process on the same path (200 mm line through point A, 1 mm spacing) with
the same stiffness model. Prints the wall-time ratios, the ratio of mean and minimum index,
and stiffplan's total planning time. Single-threaded BLAS for a fair comparison on one core.

    python benchmarks/bench_planner.py [--seed N]
"""
from __future__ import annotations

import argparse
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from dynamics.description import load_robot  # noqa: E402
from planner.paths import discretise, thesis_line  # noqa: E402
from planner.plan import Planner, PlanSettings, package_versions, plan_path  # noqa: E402
from planner.redundancy import global_search  # noqa: E402


def thesis_method(planner: Planner, wp, seed: int):
    """DE at every waypoint (thesis): returns (q (N,4), index (N,), wall time [s], nfev)."""
    ev = planner.ev
    robot = planner.robot
    N = wp.n
    ka = N // 2
    t0 = time.perf_counter()
    nfev0 = ev.nfev
    anchor = global_search(ev, wp.positions[ka], wp.rotations[ka], robot.lower, robot.upper, seed=seed)
    q = np.empty((N, robot.n_serial))
    idx = np.empty(N)
    q[ka], idx[ka] = anchor.q, anchor.index
    for k in range(N):
        if k == ka:
            continue
        r = global_search(ev, wp.positions[k], wp.rotations[k], robot.lower, robot.upper, seed=seed + k,
                          popsize=10, fixed={0: anchor.q[0]})
        q[k], idx[k] = r.q, (r.index if r.success else np.nan)
    return q, idx, time.perf_counter() - t0, ev.nfev - nfev0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    robot = load_robot("iwr")
    settings = PlanSettings(seed=args.seed)
    wp = discretise(thesis_line(), settings.spacing, settings.angle_spacing)
    t = time.perf_counter()
    planner = Planner(robot)
    build = time.perf_counter() - t

    plan_path(wp, robot, settings, planner=planner, discretised=True)  # warm-up (first-call costs)
    runs = []
    for _ in range(5):  # best of five: wall times on a shared virtual machine are noisy
        t = time.perf_counter()
        res = plan_path(wp, robot, settings, planner=planner, discretised=True)
        runs.append((time.perf_counter() - t, res))
        assert res.success, res.message
    runs.sort(key=lambda r: r[0])
    t_plan, res = runs[0]
    st = res.stage_times
    t_resolve = st["anchor_s"] + st["sweep_s"]

    de_runs = [thesis_method(planner, wp, args.seed) for _ in range(2)]  # best of two (each ~15 s)
    q_de, idx_de, t_de, nfev_de = min(de_runs, key=lambda r: r[2])

    v = package_versions()
    print("stiffplan planner benchmark: thesis case, 200 mm line through point A, 1 mm spacing "
          f"({wp.n} waypoints), index min-eig")
    print(f"  numpy {v['numpy']}, scipy {v['scipy']}, casadi {v['casadi']}, osqp {v['osqp']}, "
          f"toppra {v['toppra']}, ruckig {v['ruckig']}; seed {args.seed}; single-threaded BLAS")
    print(f"  model + solver build (once per robot/index): {build:.2f} s")
    print()
    print(f"{'':36s}{'wall [s]':>10s}{'stiffness evals':>18s}{'min index':>14s}{'mean index':>14s}")
    print(f"{'thesis: DE at every waypoint':36s}{t_de:10.2f}{nfev_de:18d}{np.nanmin(idx_de):14.6g}{np.nanmean(idx_de):14.6g}")
    print(f"{'stiffplan: resolution (anchor+sweep)*':36s}{t_resolve:10.2f}{'':18s}{res.index_resolved.min():14.6g}"
          f"{res.index_resolved.mean():14.6g}")
    print(f"{'stiffplan: full plan (+QP, timing)*':36s}{t_plan:10.2f}{res.nfev:18d}{res.index_min:14.6g}{res.index_mean:14.6g}")
    print()
    print(f"  * best of 5 runs ({', '.join(f'{r[0]:.2f}' for r in runs)} s), stage times of that run; thesis method "
          f"best of 2 ({', '.join(f'{r[2]:.2f}' for r in de_runs)} s); single-threaded sweep")
    print("  stage times [s]: " + ", ".join(f"{k[:-2]} {v:.2f}" for k, v in st.items()))
    print(f"  NLP iterations {res.nit} ({res.nit / wp.n:.1f} per waypoint), DE fallbacks {res.n_fallback}")
    r_res = t_de / t_resolve
    r_full = t_de / t_plan
    print(f"  wall-time ratio thesis / stiffplan: {r_res:.1f}x (resolution only), {r_full:.1f}x (full plan)"
          f"   target >= 30x: resolution {'PASS' if r_res >= 30 else 'MISS'}, full plan {'PASS' if r_full >= 30 else 'MISS'}")
    print(f"  mean-index ratio stiffplan / thesis: {res.index_mean / np.nanmean(idx_de):.5f} (planned), "
          f"{res.index_resolved.mean() / np.nanmean(idx_de):.5f} (before smoothing)   target >= 0.999: "
          f"{'PASS' if res.index_mean / np.nanmean(idx_de) >= 0.999 else 'MISS'}")
    print(f"  min-index ratio stiffplan / thesis:  {res.index_min / np.nanmin(idx_de):.5f} (planned), "
          f"{res.index_resolved.min() / np.nanmin(idx_de):.5f} (before smoothing)")
    print(f"  stiffplan total planning time: {t_plan:.2f} s (timed path {res.trajectory.duration:.1f} s)"
          f"   target < 10 s: {'PASS' if t_plan < 10 else 'MISS'}")
    dq = np.abs(np.diff(q_de[:, 1:], axis=0)).max(axis=0)
    dq_s = np.abs(np.diff(res.q[:, 1:], axis=0)).max(axis=0)
    print(f"  largest joint step between waypoints (l2 [mm], a3 [deg], a4 [deg]): thesis "
          f"{dq[0] * 1e3:.3f}, {np.degrees(dq[1]):.3f}, {np.degrees(dq[2]):.3f}; stiffplan "
          f"{dq_s[0] * 1e3:.3f}, {np.degrees(dq_s[1]):.3f}, {np.degrees(dq_s[2]):.3f}")


if __name__ == "__main__":
    main()
