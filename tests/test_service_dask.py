"""Stiffness maps split into tasks: a Dask LocalCluster gives the same map as the worker pool.

The same stored job (a 3 x 3 grid of 20 mm around point A, l1 locked, tiles of 2 points per side:
4 tasks) runs once through the Supervisor on a ProcessBackend (2 worker processes) and once on a
DaskBackend (LocalCluster, 2 worker processes); the grids must be identical, and equal to the
library's stiffness_map over the whole grid in one call (the split changes nothing).
"""
from __future__ import annotations

import json
import time

import pytest

from service.executors import DaskBackend, ProcessBackend, Supervisor
from service.maps import StiffnessMapRequest
from service.store import JobStore, sqlite_url

REQ = StiffnessMapRequest(points_per_side=3, size_mm=20.0, tile=2, seed=2).model_dump(mode="json")


def _run_map(store, backend, timeout=300.0):
    job, _ = store.create("stiffness_map", REQ)
    sup = Supervisor(store, backend)
    sup.start()
    try:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            j = store.get(job.id)
            if j.final:
                break
            time.sleep(0.1)
        assert j.state == "succeeded", j.error
        return j, json.loads(store.artefact(job.id, "map.json")[1])
    finally:
        sup.stop()


@pytest.fixture(scope="module")
def pool_map(tmp_path_factory):
    st = JobStore(sqlite_url(tmp_path_factory.mktemp("pool") / "jobs.db"))
    try:
        return _run_map(st, ProcessBackend(2, warm=False))
    finally:
        st.close()


def test_dask_equals_pool(pool_map, tmp_path):
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        st = JobStore(sqlite_url(tmp_path / "jobs.db"))
        try:
            job, doc = _run_map(st, DaskBackend(client, warm=False))
        finally:
            st.close()
    pjob, pdoc = pool_map
    assert doc["index"] == pdoc["index"] and doc["joints_si"] == pdoc["joints_si"]
    untimed = lambda s: {k: v for k, v in s.items() if k != "time_s"}  # noqa: E731 - the tiles' compute time
    assert untimed(job.summary) == untimed(pjob.summary)
    assert job.progress == 1.0 and st is not None


def test_pool_equals_library(pool_map):
    from planner.stiffness_map import stiffness_map
    from planner.warm import Planner
    from service.maps import job_from_request, resolution_settings, run_anchor
    _, doc = pool_map
    job = job_from_request(REQ)
    pl = Planner(job.robot, resolution_settings(job))
    a = run_anchor(pl, job)
    r = stiffness_map(pl, job.grid, a, job.settings)
    assert [v for row in doc["index"] for v in row] == r.index.tolist()
    assert doc["joints_si"] == r.q.tolist()
    assert doc["anchor"]["q_si"] == a.q.tolist()
