"""Benchmark: long cuts cost per waypoint what short ones do (issue 7 item 3, issue 19 item 1).

One warm planner (the model built once, as a service holds it; a first plan of the example builds
the solvers), then in one run, each case planned ``--repeat`` times (median reported):

- the thesis example (examples/paths/thesis_line.csv: 200 mm through point A, 201 waypoints);
- lines along the track through point A's orientation (1 m and 2 m at feed 2 mm/s, 1001 and 2001
  waypoints at the CLI's default 1 mm spacing);

each with the carriage l1 locked per piece and relocated between pieces (the default) and with
l1 unlocked (``--unlock l1``). Printed: wall and process CPU time per plan with its stages, the
ratios t(1 m) / t(200 mm) and t(2 m) / t(200 mm) (goal <= 8 and <= 16, both modes; the CPU-time
ratios are the steadier figures on a shared machine), the pieces and relocations, and the
per-waypoint index of the resolution (stage 2, before the smoothing trades up to
PlanSettings.smoothing_loss of it) against a global search (DE, thesis settings, refined by IPOPT;
planner.global_search) with the same carriage position at ``--samples`` waypoints of the 2 m
relocated plan (goal >= 0.998). Single-threaded BLAS.

With ``--sector-joint`` it also times the real cut of issue 19 item 2 as a user runs it, in a new
process: ``stiffplan plan examples/paths/sector_joint.csv --validate`` (3 m along the vessel's wall,
about 3200 waypoints, the closed-loop validation of the whole trajectory), its wall and CPU time and the
plan's and the validation's figures from its JSON summary.

    python benchmarks/bench_relocation.py [--repeat 3] [--lengths 1 2] [--samples 20] [--seed 0] [--sector-joint]
"""
from __future__ import annotations

import argparse
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from common import EXAMPLE, command_env  # noqa: E402

from dynamics.description import load_robot  # noqa: E402
from planner.paths import THESIS_POINT_A, ToolPath, discretise, load_path  # noqa: E402
from planner.plan import Planner, PlanSettings, plan_path  # noqa: E402
from planner.redundancy import index_against_global_search  # noqa: E402


def line(length: float) -> ToolPath:
    """A line of ``length`` [m] along the track (x) centred on point A at its orientation, feed 2 mm/s."""
    a, rpy = THESIS_POINT_A
    pos = np.tile(a, (2, 1))
    pos[:, 0] = a[0] + np.array([-0.5, 0.5]) * length
    return ToolPath.from_poses(pos, np.tile(rpy, (2, 1)), 2e-3, source=f"{length} m line along the track")


def timed_plans(planner: Planner, robot, wp, settings: PlanSettings, repeat: int):
    """(median wall [s], median CPU [s], all walls, last result) of ``repeat`` plans."""
    walls, cpus, res = [], [], None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        res = plan_path(wp, robot, settings, planner=planner, discretised=True)
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return float(np.median(walls)), float(np.median(cpus)), walls, res


def describe(res) -> list[str]:
    st = res.stage_times
    out = [f"      stages [s]: anchor {st.anchor_s:.2f}, sweep {st.sweep_s:.2f}, smoothing {st.smoothing_s:.2f}, "
           f"timing {st.timing_s:.2f}, verify {st.verify_s:.2f}"]
    c = res.carriage
    if c is not None and c.success:
        out.append(f"      {c.n_pieces} pieces: " + "; ".join(
            f"waypoints {p.first}-{p.last} at l1 = {p.position:.4f} m" for p in c.pieces))
        out.append("      relocations: " + "; ".join(
            f"waypoint {r.waypoint}: {r.position_from:.4f} -> {r.position_to:.4f} m in {r.duration_s:.1f} s"
            for r in c.relocations) + f"; carriage stages {c.time_s:.2f} s")
    if res.success:
        out.append(f"      index min {res.index_min:.6g}, mean {res.index_mean:.6g}; trajectory "
                   f"{res.trajectory.duration:.1f} s")
    return out


SECTOR_JOINT = Path(__file__).resolve().parents[1] / "examples" / "paths" / "sector_joint.csv"


def sector_joint_command() -> None:
    """``stiffplan plan examples/paths/sector_joint.csv --validate --json`` in a new process."""
    with tempfile.TemporaryDirectory() as tmp:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "service.cli", "plan", str(SECTOR_JOINT), "--validate", "--json",
                               "--out", f"{tmp}/sector_joint.csv"], env=command_env(), cwd=SECTOR_JOINT.parents[2],
                              capture_output=True, text=True)
        wall = time.perf_counter() - t
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    print(f"stiffplan plan examples/paths/sector_joint.csv --validate: exit {done.returncode}, wall {wall:.1f} s, "
          f"CPU {cpu:.1f} s (new process, imports and writing included)")
    if done.returncode not in (0, 3):
        print(done.stderr[-2000:])
        return
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    v = summary.get("validation") or {}
    kinds = summary["segment_kinds"]
    print(f"  plan: {summary['status']}, {summary['waypoints']} waypoints planned in {summary['plan_time_s']:.1f} s, "
          f"{kinds.count('path')} path segment(s), {kinds.count('relocation')} relocation(s), trajectory "
          f"{summary['duration_s']:.1f} s; index min {summary['index_min']:.6g}, mean {summary['index_mean']:.6g}; "
          f"path deviation {summary['path_deviation_m']}")
    print("  validation: " + ", ".join(f"{k} {v[k]}" for k in ("passed", "max_leg_error_m", "max_tool_error_m",
                                                                "max_tool_error_path_m", "real_time_factor")
                                       if k in v))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--lengths", type=float, nargs="+", default=[1.0, 2.0])
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sector-joint", action="store_true", help="also time the sector joint example's command")
    args = ap.parse_args()
    robot = load_robot("iwr")
    t0 = time.perf_counter()
    planner = Planner(robot, PlanSettings().resolution())
    example = load_path(EXAMPLE)
    plan_path(example, robot, PlanSettings(seed=args.seed), planner=planner)  # builds the solvers
    plan_path(example, robot, PlanSettings(seed=args.seed, locked=()), planner=planner)
    print(f"planner built and first plans in {time.perf_counter() - t0:.2f} s; load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}; median of {args.repeat} plans per case, 1 mm spacing")
    cases = [("200 mm example", example)] + [(f"{L:g} m line", line(L)) for L in args.lengths]
    results = {}
    for locked, mode in ((("l1",), "relocated"), ((), "unlock l1")):
        s = PlanSettings(seed=args.seed, locked=locked)
        for name, path in cases:
            wp = discretise(path, s.spacing, s.angle_spacing)
            wall, cpu, walls, res = timed_plans(planner, robot, wp, s, args.repeat)
            results[mode, name] = (wall, cpu, res, wp)
            print(f"  {name} ({wp.n} waypoints), {mode}: {res.status.value}; wall {wall:.2f} s "
                  f"({', '.join(f'{w:.2f}' for w in walls)}), CPU {cpu:.2f} s")
            for line_ in describe(res):
                print(line_)
    print("ratios to the 200 mm example (goal: 1 m <= 8, 2 m <= 16):")
    goals = {1.0: 8.0, 2.0: 16.0}
    for mode in ("relocated", "unlock l1"):
        w0, c0 = results[mode, "200 mm example"][:2]
        for L in args.lengths:
            w, c, res, wp = results[mode, f"{L:g} m line"]
            goal = goals.get(L, 8.0 * L)
            verdict = "PASS" if c / c0 <= goal and res.success else "MISS"
            print(f"  {mode:10s} {L:g} m: wall {w / w0:5.1f}x, CPU {c / c0:5.1f}x (goal <= {goal:g}; by CPU: {verdict})")
    # the per-waypoint index against DE with the same carriage position
    L = max(args.lengths)
    _, _, res, wp = results["relocated", f"{L:g} m line"]
    if res.success:
        t = time.perf_counter()
        chk = index_against_global_search(planner.ev, planner.nlp, res.path.positions, res.path.rotations, res.sweep.q,
                                          res.sweep.index, (0,), args.samples, seed=args.seed)
        print(f"per-waypoint index of the {L:g} m relocated plan's resolution / global search (DE + IPOPT, the same "
              f"carriage position) at {len(chk.waypoints)} waypoints: min {chk.ratio.min():.5f}, mean "
              f"{chk.ratio.mean():.5f} (goal >= 0.998: {'PASS' if chk.ratio.min() >= 0.998 else 'MISS'}); "
              f"{time.perf_counter() - t:.1f} s")
        print("  waypoints: " + ", ".join(f"{k}: {r:.5f}" for k, r in zip(chk.waypoints, chk.ratio)))
    if args.sector_joint:
        sector_joint_command()


if __name__ == "__main__":
    main()
