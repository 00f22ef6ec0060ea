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


@pytest.fixture
def open_client(tmp_path):
    with make_client(tmp_path) as c:
        yield c


def _post_raw(c: TestClient, path: str, text: str | bytes):
    return c.post(path, content=text, headers={"content-type": "application/json"})


def test_bodies_that_broke_the_parser_are_422_naming_the_field(open_client):
    c = open_client
    import json
    wp = json.dumps(LINE20["waypoints"][0])
    cases = {  # body -> the field the answer must name
        "[" * 100_000: "body",
        '{"path": ' + '{"a": ' * 50_000 + "1" + "}" * 50_000 + "}": "body",
        '{"path": {"waypoints": [' + wp[:-1] + ', "x": ' + "9" * 401 + '}]}}': "path.waypoints[0].x",
        '{"path": {"waypoints": [' + wp[:-1] + ', "y": 1e999}]}}': "path.waypoints[0].y",
        '{"path": {"waypoints": [' + wp + "]}, \"options\": {\"seed\": NaN}}": "options.seed",
        '{"path": {"waypoints": [' + wp + ']}, "options": {"seed": 18446744073709551617}}': "options.seed",
        '{"path": {"units": {"\\ud800": 1}}}': "path.units",
        '{"path": {"name": "\\udfff"}}': "path.name",
        '{"robot": "iwr", "path": ' + "[" * 40 + "]" * 40 + "}": "path" + "[0]" * 31,
    }
    for body, field in cases.items():
        for endpoint in ("/v1/plans", "/v1/batches", "/v1/stiffness"):
            r = _post_raw(c, endpoint, body)
            assert r.status_code == 422, (endpoint, body[:60], r.status_code, r.text[:200])
            assert r.json()["code"] == "invalid_input" and r.json()["field"] == field, (body[:60], r.json())
    # invalid UTF-8 bytes, and the connection still serves the next request
    r = _post_raw(c, "/v1/plans", b'{"path": "\xff\xfe"}')
    assert r.status_code == 422 and r.json()["field"] == "body"
    assert c.get("/healthz").status_code == 200
    # a deep JSON path file uploaded as multipart: the same check, naming the part
    r = c.post("/v1/plans", files={"file": ("deep.json", b"[" * 100_000)})
    assert r.status_code == 422 and r.json()["field"] == "file", r.text
    r = c.post("/v1/plans", files={"file": ("p.json", json.dumps(LINE20).encode())},
               data={"options": '{"seed": ' + "7" * 401 + "}"})
    assert r.status_code == 422 and r.json()["field"] == "options.seed", r.text


def test_concurrent_submissions_with_one_key_make_one_job(keyed):
    import threading
    answers: list = []

    def post(path: str, body: dict) -> None:
        answers.append(keyed.post(path, json=body, headers={**A, "Idempotency-Key": "same"}))

    for path, body in (("/v1/batches", {"paths": [LINE20, LINE20]}), ("/v1/plans", {"path": LINE20})):
        answers.clear()
        ts = [threading.Thread(target=post, args=(path, body)) for _ in range(20)]
        [t.start() for t in ts]
        [t.join() for t in ts]
        assert sorted(r.status_code for r in answers) == [202] * 20, [r.text for r in answers if r.status_code != 202]
        assert len({r.json()["id"] for r in answers}) == 1
        assert sum("idempotent-replayed" not in r.headers for r in answers) == 1  # one created, 19 replays
    assert len(keyed.get("/v1/plans", headers=A).json()["jobs"]) == 3  # the batch's two and the plan


def test_no_exception_text_in_answers_and_a_request_id(tmp_path, caplog):
    with make_client(tmp_path) as c:
        r = c.get("/healthz")
        assert len(r.headers["x-request-id"]) == 32
        assert c.get("/healthz", headers={"X-Request-ID": "abc-123"}).headers["x-request-id"] == "abc-123"
        assert c.get("/healthz", headers={"X-Request-ID": "bad id\t"}).headers["x-request-id"] != "bad id\t"
        # the database is unreachable: a 500 without SQL or exception text; the log has it by the request id
        from service.api.deps import get_store
        broken = JobStore("sqlite:////nonexistent-dir/jobs.db", run_migrations=False)
        c.app.dependency_overrides[get_store] = lambda: broken
        with caplog.at_level("ERROR", logger="stiffplan.service"):
            r = c.get("/v1/plans")
        assert r.status_code == 500 and r.json()["code"] == "internal_error"
        rid = r.headers["x-request-id"]
        assert rid in r.json()["message"]
        for leak in ("select", "sqlite", "operationalerror", "nonexistent", "jobs."):
            assert leak not in r.text.lower(), leak
        assert any(rid in rec.getMessage() and rec.exc_info for rec in caplog.records)
        r = c.get("/readyz")
        assert r.status_code == 503 and "sqlite" not in r.text.lower() and "nonexistent" not in r.text
        assert r.headers["x-request-id"] in r.json()["message"]


def test_a_stalled_body_is_dropped(tmp_path):
    """Content-Length announced, the body never sent: 408 after the timeout (a real socket)."""
    import socket
    import threading
    import time
    import uvicorn
    from tests.service_support import free_port
    port = free_port()
    app = create_app(ServiceConfig(db_url=f"sqlite:///{tmp_path}/jobs.db", body_timeout_s=0.5),
                     executor=lambda store: NullExecutor())
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    try:
        t_end = time.monotonic() + 20
        while not srv.started and time.monotonic() < t_end:
            time.sleep(0.05)
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(b"POST /v1/plans HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                      b"Content-Length: 100\r\n\r\n{\"pa")
            t0 = time.monotonic()
            data = b""
            while chunk := s.recv(65536):
                data += chunk
            dt = time.monotonic() - t0
        assert data.startswith(b"HTTP/1.1 408"), data[:200]
        assert b"body_timeout" in data and 0.4 < dt < 5.0, dt  # answered, and the connection closed
    finally:
        srv.should_exit = True
        th.join(10)


def test_the_path_schema_is_the_path_files_model():
    """The request's path model (service.api.schemas.PathDocument) accepts every JSON path file of
    examples/ (which the library plans), and what it refuses the library refuses too."""
    import copy
    import json
    from pathlib import Path

    from pydantic import TypeAdapter, ValidationError

    from planner.paths import parse_path_document
    from planner.paths import PathError
    from service.api.schemas import PathDocument
    model = TypeAdapter(PathDocument)
    files = sorted((Path(__file__).resolve().parents[1] / "examples" / "paths").glob("*.json"))
    assert len(files) >= 3
    for f in files:
        doc = json.loads(f.read_text())
        model.validate_python(doc)
        parse_path_document(doc, f.name)  # the library reads it too
    wp = json.loads(files[[f.name for f in files].index("thesis_line.json")].read_text())
    bad = []
    for mutate in (lambda d: d["waypoints"][0].pop("x"), lambda d: d["waypoints"][1].update(q=1.0),
                   lambda d: d.update(units={"length": "inch"}), lambda d: d.update(waypoints=d["waypoints"][:1]),
                   lambda d: d["waypoints"][0].update(y="abc")):
        d = copy.deepcopy(wp)
        mutate(d)
        bad.append(d)
    for d in bad:
        with pytest.raises(ValidationError):
            model.validate_python(d)
        with pytest.raises(PathError):
            parse_path_document(d, "mutated")


def test_405_answers_name_every_method_of_the_path(keyed):
    """Allow lists exactly the methods the OpenAPI document gives the path (the router alone
    names only the first route's)."""
    doc = keyed.get("/openapi.json").json()
    assert {"APIKeyHeader", "HTTPBearer"} <= set(doc["components"]["securitySchemes"])
    checked = 0
    for path, ops in doc["paths"].items():
        methods = sorted(m.upper() for m in ops)
        concrete = path.replace("{job_id}", "0123").replace("{batch_id}", "0123").replace("{name}", "iwr")
        for m in {"GET", "POST", "DELETE", "PUT", "PATCH"} - set(methods):
            r = keyed.request(m, concrete, headers={**A, "content-type": "application/json"}, content=b"{}")
            assert r.status_code == 405, (m, path, r.status_code)
            assert sorted(x.strip() for x in r.headers["allow"].split(",")) == methods, (m, path, r.headers)
            checked += 1
        for m, op in ops.items():  # every operation documents the answers of the middleware and handlers
            assert {"400", "500"} <= set(op["responses"]), (m, path)
            if m == "post":
                assert {"401", "403", "408", "413", "415", "422"} <= set(op["responses"]), path
    assert checked > 40
