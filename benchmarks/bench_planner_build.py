"""Benchmark: building a `planner.warm.Planner` in a cold process, and that process's first plan.

Each repeat is a new Python process (modules' bytecode cached as Python does by default) that
builds `Planner(load_robot("iwr"), PlanSettings().resolution())` and plans
examples/paths/thesis_line.csv once. With every compiled library in the cache
(dynamics.function_source; `stiffplan cache build` first) the planner loads them by keys that need no
SX graph; the child reports the cache hits and misses and whether the symbolic model's graph was
built at all. Best of N is reported (this VM varies by +-20 %).

    STIFFPLAN_CACHE_DIR=DIR python benchmarks/bench_planner_build.py [--repeat N]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, time
from pathlib import Path
from dynamics.function_source import function_source
from dynamics.description import load_robot
from planner.paths import discretise, load_path
from planner.plan import plan_path
from planner.settings import PlanSettings
from planner.warm import Planner
robot = load_robot("iwr")
s = PlanSettings()
t0 = time.perf_counter()
p = Planner(robot, s.resolution())
t1 = time.perf_counter()
c = function_source()
hits, missing = c.hits, len(c.wanted)
wp = discretise(load_path(Path("examples/paths/thesis_line.csv")), s.spacing, s.angle_spacing)
t2 = time.perf_counter()
r = plan_path(wp, robot, s, planner=p, discretised=True)
t3 = time.perf_counter()
st = r.stage_times
print(json.dumps({"build": t1 - t0, "plan": t3 - t2, "success": r.success, "hits": hits, "missing": missing,
                  "graph": getattr(p.symbolic, "_graph", "eager") is not None,  # eager: before the lazy model
                  "stages": {k: getattr(st, k) for k in ("anchor_s", "sweep_s", "smoothing_s", "timing_s", "verify_s")}}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    runs = []
    for _ in range(args.repeat):
        out = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, env=env, capture_output=True, text=True,
                             check=True)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    r0 = runs[0]
    print(f"cache {os.environ.get('STIFFPLAN_CACHE_DIR', '(default)')}: {r0['hits']} hit(s), {r0['missing']} miss(es) "
          f"at the build; symbolic graph built by the end of the first plan: {r0['graph']}")
    builds = ", ".join(f"{r['build']:.4f}" for r in runs)
    print(f"cold Planner build: best {min(r['build'] for r in runs):.4f} s of {len(runs)} ({builds})")
    print(f"first plan in that process: best {min(r['plan'] for r in runs):.3f} s; stages (best of each): "
          + ", ".join(f"{k[:-2]} {min(r['stages'][k] for r in runs):.3f}" for k in r0["stages"]))


if __name__ == "__main__":
    main()
