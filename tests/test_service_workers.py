"""The worker pool under cancellation and worker deaths (issue 18 item 3), through the Supervisor on
a real ProcessBackend (one spawned, warmed worker) and a SQLite job store.

Facts: a worker that is not warm yet takes no job (the job stays queued); a running job cancelled
in the middle of its sweep ends ``cancelled`` and the SAME worker process lives on (it stopped
cooperatively, it was not killed); a worker killed by a signal while running a job does not fail
it: the job is queued again (attempt 2, as after a server death) and succeeds on the replacement.
"""
from __future__ import annotations

import os
import signal
import time

from service.executors import ProcessBackend, Supervisor
from service.store import JobStore, sqlite_url
from tests.service_support import LINE20, line


def _wait(pred, timeout: float, every: float = 0.02):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(every)
    raise TimeoutError(f"not reached within {timeout} s")


def _plan(path: dict, options: dict) -> dict:
    return {"robot": "iwr", "path": {"document": path}, "options": options}


def test_cancel_keeps_the_worker_and_a_dead_worker_is_retried(tmp_path):
    store = JobStore(sqlite_url(tmp_path / "jobs.db"))
    backend = ProcessBackend(1, warm=True)
    sup = Supervisor(store, backend, poll_interval=0.05)
    long_job, _ = store.create("plan", _plan(line(60.0), {"spacing": 0.2, "seed": 5}))  # 301 waypoints
    sup.start()
    try:
        assert backend.describe()["warm"] == 0
        time.sleep(0.5)
        if backend.describe()["warm"] == 0:  # still warming up: the job must not have been handed out
            assert store.get(long_job.id).state == "queued"
        _wait(lambda: store.get(long_job.id).stage == "waypoints", 120)
        pid = backend.workers[0].proc.pid
        t0 = time.monotonic()
        store.request_cancel(long_job.id)
        j = _wait(lambda: (lambda j: j if j.final else None)(store.get(long_job.id)), 10)
        took = time.monotonic() - t0
        assert j.state == "cancelled", j
        assert backend.workers[0].proc.pid == pid and backend.workers[0].proc.is_alive(), \
            f"the worker was replaced (the cancellation took {took:.2f} s)"

        short, _ = store.create("plan", _plan(LINE20, {"seed": 1}))
        sup.wake()
        _wait(lambda: store.get(short.id).state == "running", 30)
        os.kill(pid, signal.SIGKILL)
        j = _wait(lambda: (lambda j: j if j.final else None)(store.get(short.id)), 120)
        assert j.state == "succeeded" and j.attempts == 2, j
        assert backend.workers[0].proc.pid != pid
        assert store.artefact(short.id, "trajectory.csv") is not None
    finally:
        sup.stop()
        store.close()
    assert not backend.workers  # closed with the supervisor: no process left
