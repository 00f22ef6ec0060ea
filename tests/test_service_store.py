"""The job store (service.store) on SQLite and on a real PostgreSQL server: the same suite.

Facts checked: the Alembic migration creates the schema at its head revision; an idempotency key
returns the same job and refuses a different request; a job is claimed by exactly one of many
concurrent claimers; a result is stored with its job's state in one transaction (a cancelled job
gets no result); a job left running by a dead server is queued again once and failed after its
second death; with leases (replicas), only a job whose lease expired is taken over, and a server
that lost its lease can no longer write the job; cancelling a queued job is immediate.
"""
from __future__ import annotations

import threading

import pytest

from service.store import IdempotencyConflict, JobStore, sqlite_url
from tests.service_support import PostgresServer, pg_bin


@pytest.fixture(scope="module")
def pg():
    if pg_bin() is None:
        pytest.fail("PostgreSQL is not installed (apt-get install postgresql; .ci/run does it)")
    server = PostgresServer().start()
    yield server
    server.stop()


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request, tmp_path):
    if request.param == "sqlite":
        url = sqlite_url(tmp_path / "jobs.db")
    else:
        pg = request.getfixturevalue("pg")
        url = pg.url
    st = JobStore(url)
    if request.param == "postgresql":  # one database for the module: start each test empty
        with st.engine.begin() as c:
            c.exec_driver_sql("DELETE FROM artefacts; DELETE FROM jobs; DELETE FROM batches")
    yield st
    st.close()


def test_migration_at_head(store):
    from alembic.runtime.migration import MigrationContext
    from alembic.script import ScriptDirectory
    from alembic.config import Config
    from pathlib import Path
    import service.store as mod
    cfg = Config()
    cfg.set_main_option("script_location", str(Path(mod.__file__).with_name("migrations")))
    head = ScriptDirectory.from_config(cfg).get_current_head()
    with store.engine.connect() as c:
        assert MigrationContext.configure(c).get_current_revision() == head == "0003"
    JobStore(store.url).close()  # a second start migrates nothing and does not fail


def test_idempotency(store):
    a, created = store.create("plan", {"path": 1}, idempotency_key="k1")
    b, again = store.create("plan", {"path": 1}, idempotency_key="k1")
    assert created and not again and a.id == b.id
    with pytest.raises(IdempotencyConflict):
        store.create("plan", {"path": 2}, idempotency_key="k1")
    c, created = store.create("plan", {"path": 1})
    assert created and c.id != a.id
    assert store.count() == 2


def test_claim_exactly_once(store):
    job, _ = store.create("plan", {"p": 0})
    wins = []
    barrier = threading.Barrier(8)

    def claim():
        barrier.wait()
        r = store.claim(job.id)
        if r is not None:
            wins.append(r)

    ts = [threading.Thread(target=claim) for _ in range(8)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    assert len(wins) == 1 and wins[0].state == "running" and wins[0].attempts == 1
    assert store.get(job.id).started_at is not None


def test_result_with_state(store):
    job, _ = store.create("plan", {"p": 1})
    store.claim(job.id)
    store.set_progress(job.id, "waypoints", 0.5)
    j = store.get(job.id)
    assert (j.stage, j.progress) == ("waypoints", 0.5)
    data = bytes(range(256)) * 100
    assert store.succeed(job.id, {"index_min": 1.5}, [("trajectory.csv", "text/csv", data)])
    j = store.get(job.id)
    assert j.state == "succeeded" and j.summary == {"index_min": 1.5} and j.progress == 1.0
    assert store.artefact(job.id, "trajectory.csv") == ("text/csv", data)
    # a job cancelled while running gets no result
    k, _ = store.create("plan", {"p": 2})
    store.claim(k.id)
    assert store.fail(k.id, {"code": "cancelled", "message": "x"}, state="cancelled")
    assert not store.succeed(k.id, {}, [("trajectory.csv", "text/csv", b"x")])
    assert store.get(k.id).state == "cancelled" and store.artefact(k.id, "trajectory.csv") is None


def test_cancel_queued_and_running(store):
    q, _ = store.create("plan", {"p": 3})
    assert store.request_cancel(q.id).state == "cancelled"
    assert store.claim(q.id) is None
    r, _ = store.create("plan", {"p": 4})
    store.claim(r.id)
    j = store.request_cancel(r.id)
    assert j.state == "running" and j.cancel_requested
    assert store.cancel_requested() == [r.id]


def test_recovery_after_one_and_two_deaths(store):
    job, _ = store.create("plan", {"p": 5})
    store.claim(job.id)  # attempt 1 ... the server dies
    assert store.recover() == ([job.id], [])
    j = store.get(job.id)
    assert j.state == "queued" and j.attempts == 1
    store.claim(job.id)  # attempt 2 ... dies again
    assert store.recover() == ([], [job.id])
    j = store.get(job.id)
    assert j.state == "failed" and j.error.code == "server_died" and "2 times" in j.error.message


def test_leases_expire_and_guard_the_writes(store):
    import time
    live, _ = store.create("plan", {"p": 6})
    dead, _ = store.create("plan", {"p": 7})
    assert store.claim(live.id, "server-a", lease_s=30.0).claimed_by == "server-a"
    assert store.claim(dead.id, "server-b", lease_s=0.05) is not None
    time.sleep(0.1)
    assert store.heartbeat("server-a", [live.id, dead.id], lease_s=30.0) == {live.id}  # b's job is not a's
    assert store.expire_leases() == ([dead.id], [])  # only the expired lease is taken over
    assert store.get(live.id).state == "running" and store.get(dead.id).state == "queued"
    assert store.claim(dead.id, "server-c") is not None
    # server b comes back from its stall: its writes to the job it lost are refused
    assert store.heartbeat("server-b", [dead.id]) == set()
    assert not store.succeed(dead.id, {}, [("trajectory.csv", "text/csv", b"x")], claimed_by="server-b")
    assert not store.fail(dead.id, {"code": "x", "message": "x"}, claimed_by="server-b")
    assert store.succeed(dead.id, {"ok": 1}, [], claimed_by="server-c")
    j = store.get(dead.id)
    assert j.state == "succeeded" and j.attempts == 2 and j.summary == {"ok": 1}
    store.request_cancel(live.id)
    assert store.cancel_requested(claimed_by="server-b") == [] and store.cancel_requested(claimed_by="server-a") == [live.id]


def test_batch(store):
    bid, jobs, created = store.create_batch([("plan", {"p": k}) for k in range(3)], idempotency_key="b")
    assert created and len(jobs) == 3
    bid2, jobs2, created2 = store.create_batch([("plan", {"p": k}) for k in range(3)], idempotency_key="b")
    assert bid2 == bid and not created2 and sorted(j.id for j in jobs2) == sorted(j.id for j in jobs)
    assert {j.batch_id for j in store.batch_jobs(bid)} == {bid}
    assert [j.id for j in store.queued()][:3] == [j.id for j in store.batch_jobs(bid)]


def test_concurrent_submissions_with_one_idempotency_key(store):
    """20 threads submit one batch (and one job) with the same key: one is created, 19 replay it
    (the unique scope column decides the race; before, the losers' IntegrityError was a 500)."""
    items = [("plan", {"path": k}) for k in range(3)]
    out: list = []

    def batch() -> None:
        out.append(store.create_batch(items, idempotency_key="race", owner="o1"))

    def job() -> None:
        out.append(store.create("plan", {"path": "one"}, idempotency_key="race", owner="o1"))

    for target in (batch, job):
        out.clear()
        ts = [threading.Thread(target=target) for _ in range(20)]
        [t.start() for t in ts]
        [t.join() for t in ts]
        assert len(out) == 20
        ids = {(r[0] if target is batch else r[0].id) for r in out}
        assert len(ids) == 1 and sum(r[-1] for r in out) == 1
    assert store.count() == 3 + 1
    # the same Idempotency-Key of another owner is another scope
    other, created = store.create("plan", {"path": "one"}, idempotency_key="race", owner="o2")
    assert created and other.id not in ids
