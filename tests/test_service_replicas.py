"""Replicas (issue 18 item 4): two ``stiffplan serve`` processes on one PostgreSQL database.

40 short plan jobs are submitted to the first server; the second starts while the first is
running jobs (its start must not take them over), then the first is killed (-9) in the middle of
a job. Facts: every job succeeds; the jobs the killed server was running (its leases, read from
the database right after the kill) are the only ones run twice (attempts == 2, finished by the
other server once their lease expired); every other job ran exactly once (attempts == 1).
"""
from __future__ import annotations

import time

import httpx

from service.store import JobStore
from tests.service_support import PostgresServer, Server, line, pg_bin

N_JOBS = 40


def test_two_servers_one_database_kill9(tmp_path):
    assert pg_bin() is not None, "PostgreSQL is not installed (apt-get install postgresql)"
    pg = PostgresServer().start()
    a = b = None
    store = None
    try:
        a = Server(pg.url, workers=2, log=tmp_path / "a.log").start()
        store = JobStore(pg.url, run_migrations=False)
        with httpx.Client(base_url=a.url, timeout=30) as c:
            locs = []
            for k in range(N_JOBS):  # 2-3 mm lines at distinct places: short plans, distinct inputs
                r = c.post("/v1/plans", json={"path": line(2.0 + (k % 2), 1495.0 + 0.25 * k), "options": {"seed": k}})
                assert r.status_code == 202, r.text
                locs.append(r.headers["location"])
        ids = [loc.rsplit("/", 1)[1] for loc in locs]

        def jobs():  # one query for all (the poll must not load the machine the servers plan on)
            by_id = {j.id: j for j in store.list_jobs(limit=2 * N_JOBS)}
            return [by_id[i] for i in ids]

        def states() -> list[str]:
            return [j.state for j in jobs()]

        t_end = time.monotonic() + 60
        while "running" not in states() and time.monotonic() < t_end:
            time.sleep(0.1)
        b = Server(pg.url, workers=2, log=tmp_path / "b.log").start()  # starts while a runs jobs

        def of(srv: Server, o: str | None) -> bool:  # the supervisor's server id names its process
            return o is not None and f":{srv.proc.pid}:" in o

        def wait(pred, what: str, timeout: float = 60.0) -> None:
            t_end = time.monotonic() + timeout
            while not pred():
                assert time.monotonic() < t_end, what
                time.sleep(0.05)

        wait(lambda: any(of(b, j.claimed_by) for j in jobs()), "server b took no job")
        wait(lambda: any(j.state == "running" and of(a, j.claimed_by) for j in jobs()), "server a had no running job")
        a.kill9()
        in_flight = {j.id for j in jobs() if j.state == "running" and of(a, j.claimed_by)}
        with httpx.Client(base_url=b.url, timeout=30) as c:
            t_end = time.monotonic() + 420  # 40 plans and renders on 2 shared cores: minutes under load
            while time.monotonic() < t_end and not all(s in ("succeeded", "failed", "cancelled") for s in states()):
                time.sleep(0.5)
            done = jobs()
            assert [j.state for j in done] == ["succeeded"] * N_JOBS, [(j.state, j.attempts, j.claimed_by) for j in done]
            assert in_flight, "the kill hit no running job"
            assert {j.id for j in done if j.attempts == 2} == in_flight
            assert all(j.attempts == 1 for j in done if j.id not in in_flight)
            assert c.get(f"/v1/plans/{sorted(in_flight)[0]}/trajectory").status_code == 200
    finally:
        if store is not None:
            store.close()
        for srv in (a, b):
            if srv is not None:
                srv.stop()
        pg.stop()
