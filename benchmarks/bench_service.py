"""Benchmark of the planning service through its HTTP API (a real uvicorn server on 127.0.0.1).

Prints:
1. the warm plan latency of the example (examples/paths/thesis_line.csv, 200 mm at 1 mm, the
   CLI's defaults) from POST to ``succeeded`` (best and median of --repeat runs after a warm-up);
2. the submit latency (p50, p99) of 50 concurrent clients POSTing plans while plans run (the
   queued jobs are cancelled afterwards);
3. the stiffness-map throughput (grid points per second, from the job's started/finished
   times) on the worker pool (--workers) and on a two-worker Dask LocalCluster
   (``stiffplan serve --dask-scheduler``).

    python benchmarks/bench_service.py [--workers 2] [--repeat 3] [--grid 7]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.service_support import Server, line, wait_final  # noqa: E402


def _t(s: str) -> float:
    return datetime.fromisoformat(s.replace("Z", "+00:00")).timestamp()


def plan_latency(c: httpx.Client, repeat: int) -> list[float]:
    data = (ROOT / "examples/paths/thesis_line.csv").read_bytes()
    out = []
    for k in range(repeat + 1):
        t0 = time.perf_counter()
        r = c.post("/v1/plans", files={"file": ("thesis_line.csv", data)}, data={"options": json.dumps({"seed": k})})
        st = wait_final(c, r.headers["location"], timeout=600, every=0.02)
        assert st["state"] == "succeeded", st
        if k:  # the first run may build a planner for a worker that has not planned yet
            out.append(time.perf_counter() - t0)
    return out


def submit_latency(url: str, c: httpx.Client, clients: int = 50, per_client: int = 4) -> list[float]:
    # background load: plans running on every worker
    data = (ROOT / "examples/paths/thesis_line.csv").read_bytes()
    bg = [c.post("/v1/plans", files={"file": ("thesis_line.csv", data)},
                 data={"options": json.dumps({"spacing": 0.5})}).headers["location"] for _ in range(3)]
    time.sleep(1.0)
    single = []
    for j in range(20):  # one client alone, for comparison
        t0 = time.perf_counter()
        r = c.post("/v1/plans", json={"path": line(2.0, 1440.0 + 0.1 * j)})
        single.append(time.perf_counter() - t0)
        c.delete(r.headers["location"])
    print(f"   (one client alone while plans run: median {statistics.median(single) * 1e3:.1f} ms per POST)")
    lat, locs, lock = [], [], threading.Lock()
    barrier = threading.Barrier(clients)

    def one(i):
        with httpx.Client(base_url=url, timeout=60) as cc:
            barrier.wait()
            for j in range(per_client):
                t0 = time.perf_counter()
                r = cc.post("/v1/plans", json={"path": line(2.0, 1450.0 + i + 0.1 * j)})
                dt = time.perf_counter() - t0
                assert r.status_code == 202, r.text
                with lock:
                    lat.append(dt)
                    locs.append(r.headers["location"])

    ts = [threading.Thread(target=one, args=(i,)) for i in range(clients)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    running = c.get("/readyz").json()
    for loc in locs + bg:
        c.delete(loc)
    print(f"   (during the run: {running['running']} running, {running['queued']} queued)")
    return lat


def map_throughput(c: httpx.Client, grid: int) -> tuple[float, int, float]:
    r = c.post("/v1/stiffness-maps", json={"points_per_side": grid, "tile": max(1, (grid + 1) // 2)})
    assert r.status_code == 202, r.text
    st = wait_final(c, r.headers["location"], timeout=1800, every=0.2)
    assert st["state"] == "succeeded", st
    dt = _t(st["finished_at"]) - _t(st["started_at"])
    return grid * grid / dt, grid * grid, dt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--grid", type=int, default=7, help="points per side of the stiffness map")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="stiffplan-bench-"))
    srv = Server(f"sqlite:///{tmp}/jobs.db", workers=a.workers, log=tmp / "server.log").start()
    try:
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            lat = plan_latency(c, a.repeat)
            print(f"1. warm plan latency of the example through the API (200 mm, 201 waypoints, {a.workers} workers): "
                  f"best {min(lat):.2f} s, median {statistics.median(lat):.2f} s over {len(lat)} runs")
            sl = sorted(submit_latency(srv.url, c))
            p = lambda q: sl[min(len(sl) - 1, int(round(q * (len(sl) - 1))))]  # noqa: E731
            print(f"2. submit latency, 50 concurrent clients x 4 POSTs while plans run: p50 {p(0.5) * 1e3:.1f} ms, "
                  f"p99 {p(0.99) * 1e3:.1f} ms (max {sl[-1] * 1e3:.1f} ms, n = {len(sl)})")
            t_end = time.monotonic() + 120  # all workers idle and warm again (cancelled ones are replaced)
            while time.monotonic() < t_end:
                r = c.get("/readyz")
                ex = r.json().get("executor", {}) if r.status_code == 200 else {}
                if ex.get("busy") == 0 and ex.get("warm") == a.workers:
                    break
                time.sleep(0.5)
            pps, n, dt = map_throughput(c, a.grid)
            print(f"3a. stiffness map on the worker pool ({a.workers} processes): {pps:.2f} points/s "
                  f"({n} points in {dt:.1f} s)")
    finally:
        srv.stop()
    from distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        srv = Server(f"sqlite:///{tmp}/jobs-dask.db", log=tmp / "server-dask.log",
                     extra=["--dask-scheduler", cluster.scheduler_address]).start()
        try:
            with httpx.Client(base_url=srv.url, timeout=60) as c:
                time.sleep(3.0)  # the warm-up tasks on the Dask workers
                pps, n, dt = map_throughput(c, a.grid)
                print(f"3b. stiffness map on a two-worker Dask LocalCluster: {pps:.2f} points/s "
                      f"({n} points in {dt:.1f} s)")
        finally:
            srv.stop()


if __name__ == "__main__":
    main()
