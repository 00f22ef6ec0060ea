"""Benchmark: stiffplan's planner against the thesis's method on the thesis case, warm and cold.

Thesis method (Li 2014, section 3.3.2; publication IV): differential evolution at every
waypoint -- NP = 40 over (l1, l2, a3, a4) at the first point, then NP = 30 over (l2, a3, a4) with
the carriage locked at that point's l1, F = 0.8, CR = 0.7, tolerance 1e-5 -- positions only. A
second variant locks l1 at the anchor (the middle waypoint), as stiffplan does.
stiffplan: DE + NLP at the anchor, Newton/NLP continuation, smoothing QP, jerk-limited timing and
the limit check of every sample (the thesis method has no timing and no check).

Printed in one run (wall times; this VM varies by +-20 % within minutes and by up to 1.8x between
periods of a day, so best-of-N is reported, and benchmarks/bench_baseline.py compares with the
issue's commit in the same minutes):
- the thesis method, both variants (l1 at waypoint 0: the best of two runs, as the planner
  benchmark of the issue's commit measured its "36x"; at the anchor: one run; ~10-18 s each);
- stiffplan in this process: a fresh Planner (model build + plan) and a reused Planner;
- the cold command line `stiffplan plan examples/paths/thesis_line.csv` in a new process, with the
  compiled-function cache warm (built first if needed) and cold (an empty cache directory), the
  modules' bytecode cached as Python does by default;
- the per-waypoint index ratio stiffplan / thesis (min and mean) and the ratio of the minima;
- a 2001-waypoint path (the same line at 0.1 mm spacing) on a reused Planner.

    python benchmarks/bench_planner.py [--seed N] [--repeat N]
"""
from __future__ import annotations

import argparse
import os

# single-threaded BLAS in this benchmark's own process (an explicit choice of this script, for steady
# in-process figures; the cold command lines below run without these variables, as a user runs them:
# common.command_env)
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from common import command_env  # noqa: E402

from dynamics.description import load_robot  # noqa: E402
from dynamics.versions import package_versions  # noqa: E402
from planner.global_search import global_search  # noqa: E402
from planner.paths import discretise, load_path  # noqa: E402
from planner.plan import plan_path  # noqa: E402
from planner.settings import PlanSettings  # noqa: E402
from planner.warm import Planner  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "paths" / "thesis_line.csv"


def thesis_method(planner: Planner, wp, seed: int, lock_at: int):
    """DE at every waypoint: the global search at waypoint ``lock_at`` (NP 40, 4 joints), then
    NP 30 over l2, a3, a4 at every other waypoint with l1 locked there. (q, index, wall s)."""
    ev, robot = planner.ev, planner.robot
    t0 = time.perf_counter()
    first = global_search(ev, wp.positions[lock_at], wp.rotations[lock_at], robot.lower, robot.upper, seed=seed)
    q = np.empty((wp.n, robot.n_serial))
    idx = np.empty(wp.n)
    q[lock_at], idx[lock_at] = first.q, first.index
    for k in range(wp.n):
        if k == lock_at:
            continue
        r = global_search(ev, wp.positions[k], wp.rotations[k], robot.lower, robot.upper, seed=seed + k, popsize=10,
                          fixed={0: first.q[0]})
        q[k], idx[k] = r.q, (r.index if r.success else np.nan)
    return q, idx, time.perf_counter() - t0


def best_of(n: int, fn):
    runs = [fn() for _ in range(n)]
    return min(runs, key=lambda r: r[0]), [r[0] for r in runs]


def cold_cli(cache_dir: str | None, repeat: int) -> list[float]:
    """Wall times of the whole command in new processes (a command never compiles: only
    ``stiffplan cache build`` does)."""
    env = command_env()  # as a user runs it: the modules' bytecode cached, no BLAS thread variables
    if cache_dir is not None:
        env["STIFFPLAN_CACHE_DIR"] = cache_dir
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "service.cli", "plan", str(EXAMPLE), "--out", f"{tmp}/t.csv"],
                           check=True, env=env, cwd=ROOT, stdout=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    robot = load_robot("iwr")
    settings = PlanSettings(seed=args.seed)
    wp = discretise(load_path(EXAMPLE), settings.spacing, settings.angle_spacing)
    v = package_versions()
    print("stiffplan planner benchmark: thesis case, 200 mm line through point A at 1 mm spacing "
          f"({wp.n} waypoints), index min-eig, seed {args.seed}")
    print(f"  numpy {v['numpy']}, scipy {v['scipy']}, casadi {v['casadi']}, osqp {v['osqp']}, ruckig {v['ruckig']}; "
          f"single-threaded BLAS; compiled-function cache: {os.environ.get('STIFFPLAN_CACHE_DIR', 'default')}")

    # in-process: a fresh Planner each time (model build + plan), then one reused Planner
    def fresh():
        t0 = time.perf_counter()
        p = Planner(robot, settings.resolution())
        r = plan_path(wp, robot, settings, planner=p, discretised=True)
        return time.perf_counter() - t0, r
    (t_fresh, _), fresh_runs = best_of(args.repeat, fresh)
    planner = Planner(robot, settings.resolution())
    plan_path(wp, robot, settings, planner=planner, discretised=True)  # first-call costs

    def reused():
        t0 = time.perf_counter()
        r = plan_path(wp, robot, settings, planner=planner, discretised=True)
        return time.perf_counter() - t0, r
    # 15+ runs: the best and the median are judged (this VM has bursts of ~30 % slowdown lasting seconds)
    (t_plan, res), plan_runs = best_of(max(3 * args.repeat, 15), reused)
    assert res.success, res.message
    st = res.stage_times
    t_resolve = st.anchor_s + st.sweep_s

    # the thesis method: l1 at waypoint 0 the best of two runs (the commit took its 36x as
    # the best of 5 plans against the best of 2 thesis runs), l1 at the anchor one run (~15 s each)
    first_runs = [thesis_method(planner, wp, args.seed, lock_at=0) for _ in range(2)]
    q_first, idx_first, t_first = min(first_runs, key=lambda r: r[2])
    q_mid, idx_mid, t_mid = thesis_method(planner, wp, args.seed, lock_at=wp.n // 2)

    # cold command lines
    from dynamics.cache_dir import default_directory
    warm_dir = os.environ.get("STIFFPLAN_CACHE_DIR") or str(default_directory())
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "service.cli", "cache", "build"], check=True, cwd=ROOT,  # also writes the bytecode
                   env=command_env(STIFFPLAN_CACHE_DIR=warm_dir), stdout=subprocess.DEVNULL)
    t_cache = time.perf_counter() - t0
    cli_warm = cold_cli(warm_dir, args.repeat)
    with tempfile.TemporaryDirectory() as empty:
        cli_cold = []
        for _ in range(args.repeat):  # an empty cache every time
            d = tempfile.mkdtemp(dir=empty)
            cli_cold += cold_cli(d, 1)
    cli_off = cold_cli("off", args.repeat)

    # 2001 waypoints (0.1 mm) on the reused planner
    s01 = PlanSettings(seed=args.seed, spacing=1e-4)
    wp01 = discretise(load_path(EXAMPLE), s01.spacing, s01.angle_spacing)

    def dense():
        t0 = time.perf_counter()
        r = plan_path(wp01, robot, s01, planner=planner, discretised=True)
        return time.perf_counter() - t0, r
    (t_dense, res01), dense_runs = best_of(args.repeat, dense)

    print()
    print(f"{'':44s}{'wall [s]':>10s}{'min index':>14s}{'mean index':>14s}")
    print(f"{'thesis method, l1 locked at waypoint 0':44s}{t_first:10.2f}{np.nanmin(idx_first):14.6g}"
          f"{np.nanmean(idx_first):14.6g}")
    print(f"{'thesis method, l1 locked at the anchor':44s}{t_mid:10.2f}{np.nanmin(idx_mid):14.6g}"
          f"{np.nanmean(idx_mid):14.6g}")
    print(f"{'stiffplan resolution (anchor + sweep)':44s}{t_resolve:10.3f}{res.index_resolved.min():14.6g}"
          f"{res.index_resolved.mean():14.6g}")
    print(f"{'stiffplan full plan, reused Planner':44s}{t_plan:10.3f}{res.index_min:14.6g}{res.index_mean:14.6g}")
    print(f"{'stiffplan full plan, fresh Planner':44s}{t_fresh:10.3f}")
    print()
    print(f"  reused Planner: best of {len(plan_runs)}, median {np.median(plan_runs):.3f} s "
          f"({', '.join(f'{t:.3f}' for t in plan_runs)} s); stage times "
          f"[s]: anchor {st.anchor_s:.3f}, sweep {st.sweep_s:.3f}, smoothing {st.smoothing_s:.3f}, "
          f"timing {st.timing_s:.3f}, verify {st.verify_s:.3f}")
    print(f"  fresh Planner (build + plan): best of {len(fresh_runs)} ({', '.join(f'{t:.3f}' for t in fresh_runs)} s)")
    for name, t_de, idx_de in (("l1 at waypoint 0", t_first, idx_first), ("l1 at the anchor", t_mid, idx_mid)):
        ratio = res.index / idx_de
        ok = np.isfinite(ratio)
        print(f"  vs thesis method ({name}): wall-time ratio {t_de / t_plan:.1f}x (full plan), "
              f"{t_de / t_resolve:.1f}x (resolution); per-waypoint index ratio min {np.min(ratio[ok]):.5f}, "
              f"mean {np.mean(ratio[ok]):.5f}; ratio of the minima {res.index_min / np.nanmin(idx_de):.5f}")
    r_mid = res.index / idx_mid
    speed = t_first / t_plan
    speed_med = t_first / float(np.median(plan_runs))
    print(f"  thesis method, l1 at waypoint 0: best of 2 runs ({', '.join(f'{r[2]:.2f}' for r in first_runs)} s)")
    ok_index = np.nanmin(r_mid) >= 0.998
    print(f"  target: >= 60x the thesis method (l1 at waypoint 0) at a per-waypoint index ratio >= 0.998 "
          f"(against l1 at the anchor): {speed:.1f}x with the best plan (the issue's convention: best plan against "
          f"the best thesis run) -> {'PASS' if speed >= 60 and ok_index else 'MISS'}; {speed_med:.1f}x with the "
          f"median plan -> {'PASS' if speed_med >= 60 and ok_index else 'MISS'}; index ratio {np.nanmin(r_mid):.5f}")
    print(f"  2001 waypoints (0.1 mm), reused Planner: {t_dense:.2f} s best of {len(dense_runs)} "
          f"({', '.join(f'{t:.2f}' for t in dense_runs)} s); success {res01.success}; "
          f"target < 1.5 s: {'PASS' if t_dense < 1.5 else 'MISS'}")
    print("  cold command line (new process, whole command incl. imports and writing the CSV/JSON):")
    print(f"    compiled-function cache warm: best {min(cli_warm):.2f} s ({', '.join(f'{t:.2f}' for t in cli_warm)}); "
          f"target < 1.2 s: {'PASS' if min(cli_warm) < 1.2 else 'MISS'}  (cache build/check took {t_cache:.1f} s)")
    print(f"    compiled-function cache empty: best {min(cli_cold):.2f} s ({', '.join(f'{t:.2f}' for t in cli_cold)}); "
          f"target < 2 s: {'PASS' if min(cli_cold) < 2 else 'MISS'}")
    print(f"    cache off: best {min(cli_off):.2f} s ({', '.join(f'{t:.2f}' for t in cli_off)})")


if __name__ == "__main__":
    main()
