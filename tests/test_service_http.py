"""The HTTP layer in this process (FastAPI's TestClient; an executor that runs nothing: a job is
finished by writing the store as the executor does). Fast: no worker, no planning.

Facts: with keys configured every endpoint with data needs one; a job is seen, downloaded and
cancelled only with the key that submitted it (an admin key sees all); Idempotency-Keys are
scoped per key; the Host header must name this server; a state-changing request must be JSON
or multipart and come from this origin (or a configured one).
"""
from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from service.api import create_app
from service.config import ServiceConfig, hash_key
from service.store import JobStore
from tests.service_support import LINE20

KEY_A, KEY_B, ADMIN = "key-a-5d1c", "key-b-9e02", "admin-77f0"
A, B, ROOT_H = {"X-API-Key": KEY_A}, {"X-API-Key": KEY_B}, {"X-API-Key": ADMIN}
CSV = b"# test\nt_s,x_m\n0,1.5\n"


class _Backend:
    def describe(self) -> dict:
        return {"kind": "none"}


class NullExecutor:
    """Runs nothing (jobs stay queued until a test finishes them through the store)."""

    backend = _Backend()

    def start(self) -> None: ...
    def stop(self) -> None: ...
    def wake(self) -> None: ...

    def ready(self) -> bool:
        return True


def make_client(tmp_path, **cfg) -> TestClient:
    base = dict(db_url=f"sqlite:///{tmp_path}/jobs.db", allowed_hosts=("testserver",))
    app = create_app(ServiceConfig(**{**base, **cfg}), executor=lambda store: NullExecutor())
    return TestClient(app, raise_server_exceptions=False)


@pytest.fixture
def keyed(tmp_path):
    cfg = dict(api_key_hashes=frozenset(hash_key(k) for k in (KEY_A, KEY_B, ADMIN)),
               admin_key_hashes=frozenset({hash_key(ADMIN)}))
    with make_client(tmp_path, **cfg) as c:
        yield c


def succeed(client: TestClient, job_id: str) -> None:
    """Finish a job as the executor does: claimed, then succeeded with its trajectory."""
    store: JobStore = client.app.state.store
    assert store.claim(job_id) is not None
    assert store.succeed(job_id, {"waypoints": 2}, [("trajectory.csv", "text/csv", CSV)])


def submit(client: TestClient, headers: dict, **extra) -> str:
    r = client.post("/v1/plans", json={"path": LINE20, **extra}, headers=headers)
    assert r.status_code == 202, r.text
    return r.json()["id"]


def test_every_endpoint_with_data_needs_a_key(keyed):
    jid = submit(keyed, A)
    for path in ("/v1/plans", f"/v1/plans/{jid}", f"/v1/plans/{jid}/trajectory", "/v1/robots", "/v1/robots/iwr",
                 "/v1/batches/0123", "/v1/stiffness-maps/0123", "/v1/simulations/0123"):
        r = keyed.get(path)
        assert r.status_code == 401 and r.json()["code"] == "unauthorized", path
        assert keyed.get(path, headers={"X-API-Key": "wrong"}).status_code == 401, path
    assert keyed.delete(f"/v1/plans/{jid}").status_code == 401
    assert keyed.get("/healthz").status_code == 200 and keyed.get("/readyz").status_code == 200  # probes
    assert keyed.get("/v1/robots", headers={"Authorization": f"Bearer {KEY_B}"}).status_code == 200


def test_a_job_belongs_to_its_key(keyed):
    ja = submit(keyed, A)
    succeed(keyed, ja)
    jb = submit(keyed, B)
    loc = f"/v1/plans/{ja}"
    assert keyed.get(loc, headers=A).json()["state"] == "succeeded"
    assert keyed.get(f"{loc}/trajectory", headers=A).content == CSV
    # another key: not found (its existence is not told), neither read, downloaded nor cancelled
    for path in (loc, f"{loc}/trajectory", f"{loc}/metadata", f"{loc}/plots", f"{loc}/report"):
        r = keyed.get(path, headers=B)
        assert r.status_code == 404 and r.json()["code"] == "not_found", path
    assert keyed.delete(f"/v1/plans/{jb}", headers=A).status_code == 404
    assert keyed.get(f"/v1/plans/{jb}", headers=B).json()["state"] == "queued"  # untouched
    assert [j["id"] for j in keyed.get("/v1/plans", headers=A).json()["jobs"]] == [ja]
    assert [j["id"] for j in keyed.get("/v1/plans", headers=B).json()["jobs"]] == [jb]
    # a simulation cannot take another key's plan either
    r = keyed.post("/v1/simulations", json={"plan_id": ja}, headers=B)
    assert r.status_code == 404
    # the admin key sees all and may cancel any
    assert {j["id"] for j in keyed.get("/v1/plans", headers=ROOT_H).json()["jobs"]} == {ja, jb}
    assert keyed.get(f"{loc}/trajectory", headers=ROOT_H).content == CSV
    r = keyed.delete(f"/v1/plans/{jb}", headers=ROOT_H)
    assert r.status_code == 200 and r.json()["state"] == "cancelled"


def test_batches_belong_to_their_key(keyed):
    r = keyed.post("/v1/batches", json={"paths": [LINE20]}, headers=A)
    assert r.status_code == 202, r.text
    loc = r.headers["location"]
    assert keyed.get(loc, headers=A).json()["counts"]["queued"] == 1
    assert keyed.get(loc, headers=B).status_code == 404
    assert keyed.get(loc, headers=ROOT_H).status_code == 200


def test_idempotency_keys_are_per_api_key(keyed):
    body = {"path": LINE20, "options": {"seed": 1}}
    a1 = keyed.post("/v1/plans", json=body, headers={**A, "Idempotency-Key": "k"})
    a2 = keyed.post("/v1/plans", json=body, headers={**A, "Idempotency-Key": "k"})
    assert a1.json()["id"] == a2.json()["id"] and a2.headers["idempotent-replayed"] == "true"
    # another key with the same Idempotency-Key: its own job, never the other's (nor a conflict)
    b1 = keyed.post("/v1/plans", json={**body, "options": {"seed": 2}}, headers={**B, "Idempotency-Key": "k"})
    assert b1.status_code == 202 and b1.json()["id"] != a1.json()["id"] and "idempotent-replayed" not in b1.headers
    b2 = keyed.post("/v1/plans", json=body, headers={**B, "Idempotency-Key": "k"})
    assert b2.status_code == 409  # B's own key with another body
    ba = keyed.post("/v1/batches", json={"paths": [LINE20]}, headers={**A, "Idempotency-Key": "b"})
    bb = keyed.post("/v1/batches", json={"paths": [LINE20]}, headers={**B, "Idempotency-Key": "b"})
    assert ba.status_code == bb.status_code == 202 and ba.json()["id"] != bb.json()["id"]


def test_host_header_must_name_the_server(tmp_path):
    with make_client(tmp_path) as c:
        assert c.get("/healthz").status_code == 200  # Host: testserver (allowed in make_client)
        r = c.get("/healthz", headers={"Host": "evil.example"})
        assert r.status_code == 400 and r.json()["code"] == "invalid_host" and r.json()["field"] == "Host"
        assert c.post("/v1/plans", json={"path": LINE20}, headers={"Host": "rebound.example:8000"}).status_code == 400
        assert c.get("/healthz", headers={"Host": "testserver:8000"}).status_code == 200  # any port
    from service.config import allowed_hosts
    assert set(allowed_hosts("127.0.0.1")) == {"127.0.0.1", "localhost", "::1"}
    assert "10.0.0.5" in allowed_hosts("10.0.0.5") and "planner.shop" in allowed_hosts("10.0.0.5", ["planner.shop"])
    import socket
    assert socket.gethostname().lower() in allowed_hosts("0.0.0.0")


def test_state_changing_requests_need_json_or_multipart_from_this_origin(tmp_path):
    with make_client(tmp_path, cors_origins=("https://cam.shop",)) as c:
        import json
        body = json.dumps({"path": LINE20})
        for ctype in ("text/plain", "application/x-www-form-urlencoded", None):
            h = {"content-type": ctype} if ctype else {}
            r = c.post("/v1/plans", content=body, headers=h)
            assert r.status_code == 415 and r.json()["field"] == "Content-Type", ctype
        r = c.post("/v1/plans", json={"path": LINE20}, headers={"Origin": "http://evil.example"})
        assert r.status_code == 403 and r.json()["code"] == "forbidden_origin" and r.json()["field"] == "Origin"
        jid = submit(c, {"Origin": "http://testserver"})  # same origin
        assert c.delete(f"/v1/plans/{jid}", headers={"Origin": "null"}).status_code == 403
        assert c.delete(f"/v1/plans/{jid}", headers={"Origin": "https://cam.shop"}).status_code == 200  # configured
        submit(c, {})  # no Origin (a command-line client): accepted
        assert c.get("/v1/plans", headers={"Origin": "http://evil.example"}).status_code == 200  # reads: CORS decides
