"""Benchmark: what the cold `stiffplan plan` spends on imports and on writing its files.

Prints
- the import breakdown of `stiffplan plan examples/paths/thesis_line.csv` in a new process
  (python -X importtime; the run with the smallest total of --repeat): the total, the top-level
  imports and the costliest modules by cumulative time;
- the time to write the trajectory CSV (planner.output: the columns, the rounded polars table, the
  file) and the metadata JSON of the example's plan, in-process, best of 3, and the time to import
  polars in a new process (it is imported only when a CSV is written).

Run: PYTHONPATH=$PWD python benchmarks/bench_cli_io.py [--repeat 3]
(STIFFPLAN_CACHE_DIR as for the command; a warm compiled-function cache gives the figures of a
normal run.) The machine's other load shows in every figure: compare runs made together.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).parents[1]
EXAMPLE = ROOT / "examples" / "paths" / "thesis_line.csv"
LINE = re.compile(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)")


def import_profile(tmp: str) -> list[tuple[int, int, int, str]]:
    """(self us, cumulative us, depth, module) of every import of one cold plan command."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "service.cli", "plan", str(EXAMPLE), "--out",
                        f"{tmp}/t.csv"], env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       text=True, check=True)
    rows = []
    for line in r.stderr.splitlines():
        m = LINE.match(line)
        if m:
            rows.append((int(m.group(1)), int(m.group(2)), len(m.group(3)) // 2, m.group(4)))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        runs = [import_profile(tmp) for _ in range(args.repeat)]
    rows = min(runs, key=lambda rs: sum(c for _, c, d, _ in rs if d == 0))
    top = sorted(((c, n) for _, c, d, n in rows if d == 0), reverse=True)
    print(f"imports of the cold plan command (least total of {args.repeat}): "
          f"{sum(c for c, _ in top) / 1e3:.0f} ms")
    print("  top level: " + ", ".join(f"{n} {c / 1e3:.0f} ms" for c, n in top[:12]))
    print("  costliest modules (cumulative):")
    for s, c, d, n in sorted(rows, key=lambda r: -r[1])[:15]:
        print(f"    {c / 1e3:7.1f} ms  (self {s / 1e3:5.1f})  {'  ' * d}{n}")
    heavy = [n for n in ("sqlalchemy", "fastapi", "uvicorn", "matplotlib", "toppra") if any(r[3] == n for r in rows)]
    print(f"  service/plotting packages imported: {', '.join(heavy) or 'none'}")

    r = subprocess.run([sys.executable, "-c", "import time; t = time.perf_counter(); import polars; "
                        "print(time.perf_counter() - t)"], capture_output=True, text=True, check=True)
    print(f"import polars in a new process: {float(r.stdout) * 1e3:.0f} ms")

    os.environ.setdefault("STIFFPLAN_CACHE_DIR", "off")
    from common import best_of
    from dynamics.description import load_robot
    from planner import PlanSettings, plan_path
    from planner.output import metadata_json_text, trajectory_columns, trajectory_frame, write_trajectory_csv
    from planner.paths import load_path
    robot = load_robot("iwr")
    res = plan_path(load_path(EXAMPLE), robot, PlanSettings(seed=0))
    header, data = trajectory_columns(res, robot)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.csv"
        t_cols = best_of(3, lambda: trajectory_columns(res, robot))
        t_frame = best_of(3, lambda: trajectory_frame(res, robot))
        t_write = best_of(3, lambda: write_trajectory_csv(res, robot, path))
        size = path.stat().st_size
    t_json = best_of(3, lambda: metadata_json_text(res, robot))
    print(f"trajectory CSV of the example ({data.shape[0]:,} x {data.shape[1]}, {size / 1e6:.1f} MB): columns "
          f"{t_cols * 1e3:.0f} ms, rounded polars table {t_frame * 1e3:.0f} ms, whole file {t_write * 1e3:.0f} ms "
          f"(polars already imported); metadata JSON {t_json * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
