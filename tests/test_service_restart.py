"""Restart recovery with a real server: kill -9 during a plan, start again, the job completes.

Facts: after SIGKILL of the server its worker processes exit too (none is left computing); the
restarted server finds the job ``running`` in the store, runs it again from its stored input
(attempt 2) and its result equals the library's; a result is never half-written.
"""
from __future__ import annotations

import os
import time

import httpx

from tests.service_support import Server, line, wait_final


def _children(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


def test_kill9_during_plan_then_restart(tmp_path):
    db = f"sqlite:///{tmp_path}/jobs.db"
    path = line(60.0)
    opts = {"spacing": 0.2, "seed": 5, "period": 20.0}  # 301 waypoints: seconds of work
    srv = Server(db, workers=1, log=tmp_path / "server1.log").start()
    try:
        workers = _children(srv.proc.pid)
        assert workers, "the server has no worker process"
        with httpx.Client(base_url=srv.url, timeout=30) as c:
            r = c.post("/v1/plans", json={"path": path, "options": opts})
            loc = r.headers["location"]
            t_end = time.monotonic() + 60
            while c.get(loc).json()["state"] != "running" and time.monotonic() < t_end:
                time.sleep(0.05)
            time.sleep(0.3)
            assert c.get(loc).json()["state"] == "running"
        srv.kill9()
        time.sleep(1.0)
        alive = [p for p in workers if os.path.exists(f"/proc/{p}") and
                 open(f"/proc/{p}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"]
        assert not alive, f"worker processes {alive} outlived the killed server"
    finally:
        srv.stop()
    srv2 = Server(db, workers=1, log=tmp_path / "server2.log").start()
    try:
        with httpx.Client(base_url=srv2.url, timeout=30) as c:
            st = wait_final(c, loc, timeout=300)
            assert st["state"] == "succeeded", st
            assert st["attempts"] == 2
            csv = c.get(f"{loc}/trajectory").content
    finally:
        srv2.stop()
    from service.usecases import PathInput, PlanOptions, PlanRequest, plan_job
    from planner.warm import PlannerCache
    lib = plan_job(PlanRequest("iwr", PathInput.from_document(path), PlanOptions(**opts)), cache=PlannerCache())
    assert csv == lib.trajectory_csv
