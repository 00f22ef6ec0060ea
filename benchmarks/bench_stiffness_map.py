"""Benchmark of ``stiffplan map`` (issue 19 item 3) against the thesis's DE per point.

Prints, measured in one run:
1. the whole command ``stiffplan map`` for the 41 x 41 grid (thesis Fig. 22: 200 x 200 mm around
   point A at 5 mm, l1 locked) in a fresh process (cold: interpreter, imports, model build,
   anchor DE, the map, CSV and plot written), the median of --repeat runs, per grid point;
2. the thesis's method per point: differential evolution at the thesis settings (NP = 30 for
   l2, a3, a4; F 0.8, CR 0.7, tol 1e-5; l1 at the anchor's value), timed at --samples grid points
   drawn with a seeded generator, median per point, on a warm model in this process;
3. the ratio (DE per point) / (command per point) -- goal >= 25 -- and, at the sampled points,
   the map's index over DE's (goal >= 0.998; also over DE refined by the NLP);
4. with --dask: a 201 x 201 map (200 mm at 1 mm) split into 41 x 41 tiles, --dask-tiles of them
   (default all 25) computed on a dask LocalCluster of 1 and then 2 worker processes (each worker
   warmed up on one tile first, so the planner build is not timed), the speed-up 1 -> 2, and each
   worker's CPU time over the tiles (their sum over the largest: the speed-up that two free cores
   would give; the wall-time speed-up needs a core that the machine's other load leaves free).

The load average of the machine (os.getloadavg) is printed with each figure.

    python benchmarks/bench_stiffness_map.py [--repeat 3] [--samples 12] [--dask] [--dask-tiles 25] [--dask-only]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common import command_env  # noqa: E402


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f}"


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def whole_command(repeat: int) -> tuple[list[float], list[float], dict]:
    """Wall and CPU times [s] of ``stiffplan map --out --plot --json`` in fresh processes; the last
    summary and CSV."""
    times, cpu, summary = [], [], {}
    env = command_env(PYTHONPATH=str(ROOT), STIFFPLAN_CACHE_DIR=os.environ.get("STIFFPLAN_CACHE_DIR", "off"),
                      MPLBACKEND="Agg")
    with tempfile.TemporaryDirectory(prefix="stiffplan-map-") as d:
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), _children_cpu()
            r = subprocess.run([sys.executable, "-m", "service.cli", "map", "--size-mm", "200", "--step-mm", "5",
                                "--out", f"{d}/map.csv", "--plot", f"{d}/map.png", "--json"],
                               capture_output=True, text=True, env=env, cwd=ROOT, check=False)
            times.append(time.perf_counter() - t0)
            cpu.append(_children_cpu() - c0)
            if r.returncode != 0:
                raise SystemExit(f"stiffplan map failed ({r.returncode}): {r.stderr[-2000:]}")
            summary = json.loads(r.stdout)
        rows = np.genfromtxt(f"{d}/map.csv", delimiter=",", names=True)
    return times, cpu, {"summary": summary, "csv": rows}


def de_reference(samples: int, csv_rows) -> dict:
    """DE (thesis settings) and DE + NLP at sampled grid points of the map; their times and indices."""
    from dynamics.description import load_robot
    from dynamics.spatial import rpy_to_matrix
    from planner.evaluator import ResolutionSettings
    from planner.global_search import global_search
    from planner.warm import Planner
    rb = load_robot("iwr")
    pl = Planner(rb, ResolutionSettings())
    R = rpy_to_matrix(np.radians([150.0, 0.0, -150.0]))
    l1 = float(csv_rows["l1_m"][0])
    lo, hi = rb.lower.copy(), rb.upper.copy()
    lo[0] = hi[0] = l1
    rng = np.random.default_rng(19)
    ks = rng.choice(len(csv_rows), size=samples, replace=False)
    global_search(pl.ev, np.array([1.5, 1.0, 0.0]), R, lo, hi, seed=0, fixed={0: l1})  # warm the model
    t_de, c_de, r_de, r_nlp = [], [], [], []
    for k in ks:
        p = np.array([csv_rows["x_m"][k], csv_rows["y_m"][k], csv_rows["z_m"][k]])
        t0, c0 = time.perf_counter(), time.process_time()
        d = global_search(pl.ev, p, R, lo, hi, seed=int(k), fixed={0: l1})
        t_de.append(time.perf_counter() - t0)
        c_de.append(time.process_time() - c0)
        n = pl.nlp.solve(d.q, p, R, lo, hi)
        best = max(d.index, n.index if n.success else -np.inf)
        r_de.append(csv_rows["index"][k] / d.index)
        r_nlp.append(csv_rows["index"][k] / best)
    return {"t_de": t_de, "c_de": c_de, "ratio_de": r_de, "ratio_de_nlp": r_nlp, "points": ks.tolist()}


def dask_speedup(n_tiles: int | None) -> None:
    from distributed import Client, LocalCluster

    from service.maps import StiffnessMapRequest
    from service.tasks import run_task
    from planner.stiffness_map import tiles
    req = StiffnessMapRequest(points_per_side=201, size_mm=200.0, tile=41).model_dump(mode="json")
    anchor = run_task("map_anchor", req).to_payload()
    boxes = tiles(201, 41)
    # the subset: the tiles nearest the centre first (the whole map when n_tiles >= 25)
    boxes.sort(key=lambda b: abs((b[0] + b[1]) / 2 - 100) + abs((b[2] + b[3]) / 2 - 100))
    subset = boxes[: n_tiles or len(boxes)]
    payloads = [{**req, "anchor": anchor, "box": list(b)} for b in subset]
    warm = {**req, "anchor": anchor, "box": [0, 5, 0, 5], "check_every": 0}
    points = sum((b[1] - b[0]) * (b[3] - b[2]) for b in subset)
    times = {}
    for workers in (1, 2):
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
                Client(cl) as client:
            ws = list(client.scheduler_info()["workers"])
            client.gather([client.submit(run_task, "map_chunk", warm, workers=[w], pure=False) for w in ws])
            cpu0 = client.run(time.process_time)
            t0 = time.perf_counter()
            out = client.gather([client.submit(run_task, "map_chunk", p, pure=False) for p in payloads])
            times[workers] = time.perf_counter() - t0
            cpu = [v - cpu0[w] for w, v in client.run(time.process_time).items()]
            ok = sum(sum(o.success) for o in out)
        print(f"4. dask, {workers} worker(s): {len(subset)} of 25 tiles (41 x 41) of the 201 x 201 map, {points} "
              f"points ({ok} reachable) in {times[workers]:.1f} s = {points / times[workers]:.0f} points/s; "
              f"CPU per worker {', '.join(f'{c:.1f}' for c in cpu)} s (the work's split: total / largest "
              f"{sum(cpu) / max(cpu):.2f}) ({load()})")
    print(f"   speed-up 1 -> 2 workers: {times[1] / times[2]:.2f}x")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--samples", type=int, default=12)
    ap.add_argument("--dask", action="store_true")
    ap.add_argument("--dask-tiles", type=int, default=None)
    ap.add_argument("--dask-only", action="store_true", help="only item 4")
    a = ap.parse_args()
    print(f"({load()} at the start; 2 cores)")
    if a.dask_only:
        dask_speedup(a.dask_tiles)
        return
    times, cpu, got = whole_command(a.repeat)
    npts = 41 * 41
    med, cmed = statistics.median(times), statistics.median(cpu)
    s = got["summary"]
    print(f"1. stiffplan map, 41 x 41 at 5 mm, whole command in a fresh process (cold): median of {len(times)} "
          f"{med:.2f} s wall (best {min(times):.2f}), {cmed:.2f} s CPU = {med / npts * 1e3:.2f} ms wall, "
          f"{cmed / npts * 1e3:.2f} ms CPU per point; in-process anchor + map {s['time_s']:.2f} s; counts "
          f"{s['counts']} ({load()})")
    ref = de_reference(a.samples, got["csv"])
    de, cde = statistics.median(ref["t_de"]), statistics.median(ref["c_de"])
    print(f"2. thesis DE per point (NP 30, tol 1e-5, warm model) at {a.samples} sampled points: median "
          f"{de * 1e3:.0f} ms wall (min {min(ref['t_de']) * 1e3:.0f}, max {max(ref['t_de']) * 1e3:.0f}), "
          f"{cde * 1e3:.0f} ms CPU ({load()})")
    print(f"3. cost ratio DE per point / command per point: {de / (med / npts):.1f}x wall, "
          f"{cde / (cmed / npts):.1f}x CPU (goal >= 25)")
    print(f"   index of the map / DE at the sampled points: min {min(ref['ratio_de']):.6f}, median "
          f"{statistics.median(ref['ratio_de']):.6f} (goal >= 0.998); / (DE + NLP): min "
          f"{min(ref['ratio_de_nlp']):.6f}")
    if a.dask:
        dask_speedup(a.dask_tiles)


if __name__ == "__main__":
    main()
