"""Benchmark of the planning service through its HTTP API (a real uvicorn server on 127.0.0.1).

Prints, in one run (issue 18 item 5's goals in brackets):
1. the submit latency (p50, p99) of 50 concurrent clients x 4 POSTs while the workers plan
   (p99 <= 300 ms); the queued jobs are cancelled afterwards;
2. the end-to-end plan latency of the example (examples/paths/thesis_line.csv, 200 mm at 1 mm,
   the CLI's defaults) from POST to ``succeeded``, against the CLI's ``stiffplan plan`` without
   plots (the command's wall time, a fresh process each run) (ratio <= 1.3); median of --repeat
   runs after a warm-up run;
3. the ``/healthz`` latency (p50, p99, every 20 ms) while three clients download the example's
   trajectory as JSON at once (p99 <= 50 ms);
4. with --maps: the stiffness-map throughput on the pool and on a two-worker Dask LocalCluster.

    python benchmarks/bench_service.py [--workers 2] [--repeat 3] [--maps] [--grid 7]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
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

EXAMPLE = ROOT / "examples/paths/thesis_line.csv"


def _t(s: str) -> float:
    return datetime.fromisoformat(s.replace("Z", "+00:00")).timestamp()


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def plan_latency(c: httpx.Client, repeat: int) -> list[float]:
    """POST of the example (multipart upload, as `stiffplan submit`) to ``succeeded``."""
    data = EXAMPLE.read_bytes()
    out = []
    for k in range(repeat + 1):
        t0 = time.perf_counter()
        r = c.post("/v1/plans", files={"file": ("thesis_line.csv", data)}, data={"options": json.dumps({"seed": k})})
        st = wait_final(c, r.headers["location"], timeout=600, every=0.01)
        assert st["state"] == "succeeded", st
        if k:  # the first run may build a planner for a worker that has not planned yet
            out.append(time.perf_counter() - t0)
    return out


def cli_latency(repeat: int, tmp: Path) -> list[float]:
    """Wall time of ``stiffplan plan EXAMPLE --out X.csv`` (no --plots, no --report), fresh process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "STIFFPLAN_CACHE_DIR": "off"}
    out = []
    for k in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "service.cli", "plan", str(EXAMPLE), "--out", str(tmp / f"cli{k}.csv"),
                        "--seed", str(k + 1), "--quiet"], check=True, env=env, cwd=ROOT, capture_output=True)
        out.append(time.perf_counter() - t0)
    return out


def submit_latency(url: str, c: httpx.Client, clients: int = 50, per_client: int = 4) -> list[float]:
    # background load: plans running on every worker
    data = EXAMPLE.read_bytes()
    bg = [c.post("/v1/plans", files={"file": ("thesis_line.csv", data)},
                 data={"options": json.dumps({"spacing": 0.5})}).headers["location"] for _ in range(3)]
    time.sleep(1.0)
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


def healthz_during_downloads(url: str, c: httpx.Client, downloads: int = 3) -> tuple[list[float], int, float]:
    """/healthz every 20 ms while ``downloads`` clients fetch the example's trajectory as JSON, over and over."""
    r = c.post("/v1/plans", files={"file": ("thesis_line.csv", EXAMPLE.read_bytes())},
               data={"options": json.dumps({"seed": 99})})  # the example at the default 2 ms period
    loc = r.headers["location"]
    assert wait_final(c, loc, timeout=600)["state"] == "succeeded"
    size = len(c.get(f"{loc}/trajectory").content)
    stop = threading.Event()
    times: list[float] = []

    def download():
        with httpx.Client(base_url=url, timeout=300) as cc:
            while not stop.is_set():
                n = 0
                with cc.stream("GET", f"{loc}/trajectory", headers={"Accept": "application/json"}) as resp:
                    for chunk in resp.iter_bytes():
                        n += len(chunk)
                times.append(n)

    ts = [threading.Thread(target=download) for _ in range(downloads)]
    [t.start() for t in ts]
    time.sleep(0.5)
    lat = []
    with httpx.Client(base_url=url, timeout=30) as hc:
        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end:
            t0 = time.perf_counter()
            assert hc.get("/healthz").status_code == 200
            lat.append(time.perf_counter() - t0)
            time.sleep(0.02)
    stop.set()
    [t.join() for t in ts]
    return lat, size, len(times)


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
    ap.add_argument("--maps", action="store_true", help="also the stiffness-map throughput (pool and Dask)")
    ap.add_argument("--grid", type=int, default=7, help="points per side of the stiffness map")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="stiffplan-bench-") as d:  # the databases and logs go with it
        run(a, Path(d))


def run(a: argparse.Namespace, tmp: Path) -> None:
    print(f"load average at the start: {os.getloadavg()[0]:.1f} ({os.cpu_count()} cores)")
    srv = Server(f"sqlite:///{tmp}/jobs.db", workers=a.workers, log=tmp / "server.log").start()
    try:
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            sl = submit_latency(srv.url, c)
            print(f"1. submit latency, 50 concurrent clients x 4 POSTs while {a.workers} workers plan: "
                  f"p50 {pct(sl, 0.5) * 1e3:.1f} ms, p99 {pct(sl, 0.99) * 1e3:.1f} ms (max {max(sl) * 1e3:.1f} ms, "
                  f"n = {len(sl)}; goal p99 <= 300 ms)")
            t_end = time.monotonic() + 120  # the cancelled jobs have stopped
            while time.monotonic() < t_end and c.get("/readyz").json().get("executor", {}).get("busy"):
                time.sleep(0.2)
            lat = plan_latency(c, a.repeat)
            cli = cli_latency(a.repeat, tmp)
            ratio = statistics.median(lat) / statistics.median(cli)
            print(f"2. plan latency of the example (200 mm, 201 waypoints): service POST -> succeeded median "
                  f"{statistics.median(lat):.2f} s (best {min(lat):.2f}), CLI `plan --out` without plots median "
                  f"{statistics.median(cli):.2f} s (best {min(cli):.2f}), ratio {ratio:.2f} "
                  f"({len(lat)} runs each; goal <= 1.3)")
            hz, size, n = healthz_during_downloads(srv.url, c)
            print(f"3. /healthz during 3 concurrent JSON downloads of a {size / 1e6:.1f} MB trajectory CSV "
                  f"({n} downloads done): p50 {pct(hz, 0.5) * 1e3:.1f} ms, p99 {pct(hz, 0.99) * 1e3:.1f} ms, "
                  f"max {max(hz) * 1e3:.1f} ms (n = {len(hz)}; goal p99 <= 50 ms)")
            if a.maps:
                pps, n_pts, dt = map_throughput(c, a.grid)
                print(f"4a. stiffness map on the worker pool ({a.workers} processes): {pps:.2f} points/s "
                      f"({n_pts} points in {dt:.1f} s)")
    finally:
        srv.stop()
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")
    if not a.maps:
        return
    from distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        srv = Server(f"sqlite:///{tmp}/jobs-dask.db", log=tmp / "server-dask.log",
                     extra=["--dask-scheduler", cluster.scheduler_address]).start()
        try:
            with httpx.Client(base_url=srv.url, timeout=60) as c:
                time.sleep(3.0)  # the warm-up tasks on the Dask workers
                pps, n_pts, dt = map_throughput(c, a.grid)
                print(f"4b. stiffness map on a two-worker Dask LocalCluster: {pps:.2f} points/s "
                      f"({n_pts} points in {dt:.1f} s)")
        finally:
            srv.stop()


if __name__ == "__main__":
    main()
