"""Benchmark: this code against an earlier commit in the same minutes (default 5965152, the code
issue 6 was filed against), so that the VM's changing speed cancels out.

This VM's speed changes by up to 1.8x between periods of one day: an absolute figure ("under
1.2 s here", stated when that commit's cold command took 2.3 s) holds only for the period it was
measured in. This script extracts the earlier commit (``git archive`` into a temporary
directory), runs it with this checkout's virtual environment, and alternates it with this code:

- the cold command ``stiffplan plan examples/paths/thesis_line.csv`` in a new process (this code
  with the compiled-function cache warm, and with an empty cache directory), the modules'
  bytecode cached as Python does by default;
- in-process: the 2001-waypoint path (the example line at 0.1 mm) and the 201-waypoint example
  on a reused Planner, the best of 3 plans each in one process per tree.

It prints every pair, the ratio this / earlier (min and median), and the issue's targets as ratios
of the baseline figures it quoted: cold 1.2 / 2.3 = 0.52, empty cache 2 / 2.3 = 0.87, 2001
waypoints 1.5 / 2.5 = 0.60. (The 60x target is a ratio measured in one run of bench_planner.py;
the 201-waypoint pair here is printed without a verdict: the thesis method's implementation there
uses stiffplan's evaluator, which has become faster since that commit too.)

    python benchmarks/bench_baseline.py [--baseline REV] [--repeat N]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path

from common import command_env

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = "examples/paths/thesis_line.csv"
ISSUE_BASELINE = "5965152"
TARGETS = {"cold command, cache warm": 1.2 / 2.3, "cold command, cache empty": 2.0 / 2.3,
           "2001 waypoints, reused Planner": 1.5 / 2.5}

# the 2001-waypoint plan in a fresh interpreter, for either tree (the earlier commit's Planner
# takes the robot and the index; this code's the robot and the resolution settings)
DENSE = """
import inspect, json, os, time
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from dynamics.description import load_robot
from planner.paths import discretise, load_path
from planner.plan import Planner, plan_path
try:
    from planner.settings import PlanSettings
except ImportError:
    from planner.plan import PlanSettings
robot = load_robot("iwr")
out = {}
p = None
for spacing in (1e-4, 1e-3):
    s = PlanSettings(seed=0, spacing=spacing)
    wp = discretise(load_path("examples/paths/thesis_line.csv"), s.spacing, s.angle_spacing)
    if p is None:
        p = Planner(robot) if "index" in inspect.signature(Planner).parameters else Planner(robot, s.resolution())
    plan_path(wp, robot, s, planner=p, discretised=True)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        r = plan_path(wp, robot, s, planner=p, discretised=True)
        times.append(time.perf_counter() - t0)
        assert r.success, r.message
    out[str(wp.n)] = min(times)
print(json.dumps(out))
"""


def extract(rev: str, into: Path) -> Path:
    """The tree of ``rev`` (git archive) in ``into``/tree."""
    data = subprocess.run(["git", "archive", "--format=tar", rev], cwd=ROOT, check=True, capture_output=True).stdout
    tree = into / "tree"
    tree.mkdir()
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(tree, filter="data")
    return tree


def environment(tree: Path, cache: str | None) -> dict[str, str]:
    """As a user runs a command (common.command_env), with ``tree`` first on the path
    (STIFFPLAN_CACHE_COMPILE=off: an earlier commit would otherwise fork gcc after its command)."""
    env = command_env(PYTHONPATH=str(tree), STIFFPLAN_CACHE_COMPILE="off")
    if cache is not None:
        env["STIFFPLAN_CACHE_DIR"] = cache
    return env


def cold(tree: Path, out: Path, cache: str | None) -> float:
    """Wall time of the whole plan command in a new process run in ``tree``."""
    t0 = time.perf_counter()  # python -m service.cli: the command's entry in every tree, old and new
    subprocess.run([sys.executable, "-m", "service.cli", "plan", EXAMPLE, "--out", str(out)], cwd=tree, env=environment(tree, cache), check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def in_process(tree: Path, cache: str | None) -> dict[str, float]:
    """Best-of-3 plan times [s] on a reused Planner by waypoint count ("2001", "201")."""
    out = subprocess.run([sys.executable, "-c", DENSE], cwd=tree, env=environment(tree, cache), check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def report(name: str, pairs: list[tuple[float, float]]) -> None:
    ratios = [ours / base for base, ours in pairs]
    print(f"  {name}: " + ", ".join(f"{b:.3f} / {o:.3f}" for b, o in pairs) + " s (earlier / this)")
    if name not in TARGETS:
        print(f"    ratio this / earlier: min {min(ratios):.3f}, median {statistics.median(ratios):.3f}")
        return
    verdict = "PASS" if statistics.median(ratios) <= TARGETS[name] else "MISS"
    print(f"    ratio this / earlier: min {min(ratios):.3f}, median {statistics.median(ratios):.3f}; the issue's "
          f"target as a ratio {TARGETS[name]:.2f} -> {verdict} (judged on the median)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default=ISSUE_BASELINE, help="the earlier commit (default: issue 6's)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--cache", default=os.environ.get("STIFFPLAN_CACHE_DIR"),
                    help="this code's compiled-function cache (built first; default $STIFFPLAN_CACHE_DIR)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        base = extract(args.baseline, tmp)
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, check=True, capture_output=True,
                             text=True).stdout.strip()
        warm = args.cache or str(tmp / "cache")
        subprocess.run([sys.executable, "-m", "service.cli", "cache", "build"], cwd=ROOT, check=True,
                       env=environment(ROOT, warm), stdout=subprocess.DEVNULL)
        print(f"this code ({rev}) against {args.baseline}, alternating, {args.repeat} pairs each; wall times")
        cold(base, tmp / "b.csv", None)  # first runs write the bytecode of both trees
        cold(ROOT, tmp / "t.csv", warm)
        warm_pairs, empty_pairs = [], []
        for i in range(args.repeat):
            warm_pairs.append((cold(base, tmp / "b.csv", None), cold(ROOT, tmp / "t.csv", warm)))
            empty = tmp / f"empty{i}"
            empty_pairs.append((cold(base, tmp / "b.csv", None), cold(ROOT, tmp / "t.csv", str(empty))))
        runs = [(in_process(base, None), in_process(ROOT, warm)) for _ in range(max(1, args.repeat // 2))]
        report("cold command, cache warm", warm_pairs)
        report("cold command, cache empty", empty_pairs)
        report("2001 waypoints, reused Planner", [(b["2001"], o["2001"]) for b, o in runs])
        report("201 waypoints, reused Planner", [(b["201"], o["201"]) for b, o in runs])


if __name__ == "__main__":
    main()
