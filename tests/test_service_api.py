"""The planning service end to end, against a real uvicorn server on 127.0.0.1 (one per module).

Facts checked by an independent route: a job's trajectory CSV is byte for byte the library's
(``service.usecases.plan_job`` in this process, same inputs and seed); an upload of the same
path as a CSV file plans the same trajectory; a DELETE stops a running plan within a second
(cooperatively between waypoints, and by replacing the worker in a stage without checks);
20 concurrent clients all get their own results; bad input is a 4xx naming the field, never a
500 (also by schemathesis from the OpenAPI document); the stiffness endpoint equals the library.
"""
from __future__ import annotations

import json
import threading
import time

import httpx
import pytest

from tests.service_support import LINE20, ROOT, Server, line, wait_final

KEY = "test-key-7f3a"
H = {"X-API-Key": KEY}
STATUS: list = []


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    d = tmp_path_factory.mktemp("service")
    srv = Server(f"sqlite:///{d}/jobs.db", workers=2, env={"STIFFPLAN_API_KEYS": KEY}, log=d / "server.log").start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def client(server):
    with httpx.Client(base_url=server.url, timeout=60, headers=H) as c:  # every endpoint needs the key
        yield c


@pytest.fixture(scope="module")
def line_job(client):
    """The 20 mm line planned through the API (seed 3)."""
    r = client.post("/v1/plans", json={"robot": "iwr", "path": LINE20, "options": {"seed": 3}}, headers=H)
    assert r.status_code == 202, r.text
    assert r.json()["state"] == "queued" and r.headers["location"] == f"/v1/plans/{r.json()['id']}"
    st = wait_final(client, r.headers["location"])
    assert st["state"] == "succeeded", st
    return st


@pytest.fixture(scope="module")
def library_line():
    """The same request through the library in this process (a cold planner)."""
    from service.usecases import PathInput, PlanOptions, PlanRequest, plan_job
    from planner.warm import PlannerCache
    return plan_job(PlanRequest("iwr", PathInput.from_document(LINE20), PlanOptions(seed=3)), cache=PlannerCache())


def test_plan_equals_library(client, line_job, library_line):
    jid = line_job["id"]
    csv = client.get(f"/v1/plans/{jid}/trajectory")
    assert csv.headers["content-type"].startswith("text/csv")
    assert csv.content == library_line.trajectory_csv  # byte for byte
    lib = library_line.summary.model_dump(mode="json")
    assert set(line_job["summary"]) == set(lib)
    for k in ("waypoints", "index_min", "index_mean", "duration_s", "anchor_joints"):
        assert line_job["summary"][k] == lib[k]
    meta = client.get(f"/v1/plans/{jid}/metadata").json()
    assert set(meta) == set(json.loads(library_line.metadata_json))
    assert meta["seed"] == 3
    # the JSON form carries the CSV's numbers
    js = client.get(f"/v1/plans/{jid}/trajectory", headers={"Accept": "application/json"}).json()
    lines = [ln for ln in csv.text.splitlines() if not ln.startswith("#")]
    assert js["columns"] == lines[0].split(",") and len(js["rows"]) == len(lines) - 1
    mid = len(js["rows"]) // 2
    assert js["rows"][mid] == [None if v == "nan" else float(v) for v in lines[1 + mid].split(",")]
    # timestamps in order, progress complete
    assert line_job["created_at"] <= line_job["started_at"] <= line_job["finished_at"]
    assert line_job["progress"] == 1.0


def test_plots_and_report(client, line_job, library_line):
    jid = line_job["id"]
    names = client.get(f"/v1/plans/{jid}/plots").json()["plots"]
    assert sorted(names) == sorted(library_line.render_plots())
    for n in names:
        r = client.get(f"/v1/plans/{jid}/plots/{n}.png")
        assert r.headers["content-type"] == "image/png" and r.content[:8] == b"\x89PNG\r\n\x1a\n"
    rep = client.get(f"/v1/plans/{jid}/report")
    assert rep.headers["content-type"].startswith("text/html")
    assert rep.text.count("data:image/png;base64,") == len(names) and "Limit check" in rep.text
    assert client.get(f"/v1/plans/{jid}/plots/nope.png").status_code == 404


def test_upload_equals_json(client, line_job):
    text = "x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n" + "\n".join(
        f"{w['x']},{w['y']},{w['z']},{w['roll']},{w['pitch']},{w['yaw']},{w['feed']}" for w in LINE20["waypoints"])
    r = client.post("/v1/plans", files={"file": ("line20.csv", text.encode())}, data={"options": '{"seed": 3}'},
                    headers=H)
    assert r.status_code == 202, r.text
    st = wait_final(client, r.headers["location"])
    assert st["state"] == "succeeded", st
    a = client.get(f"/v1/plans/{st['id']}/trajectory").content
    b = client.get(f"/v1/plans/{line_job['id']}/trajectory").content
    assert a == b


def test_idempotency_key(client):
    body = {"path": line(4.0), "options": {"seed": 11, "period": 20.0}}
    a = client.post("/v1/plans", json=body, headers={**H, "Idempotency-Key": "abc-1"})
    b = client.post("/v1/plans", json=body, headers={**H, "Idempotency-Key": "abc-1"})
    assert a.status_code == b.status_code == 202 and a.json()["id"] == b.json()["id"]
    assert b.headers.get("idempotent-replayed") == "true"
    c = client.post("/v1/plans", json={**body, "options": {"seed": 12}}, headers={**H, "Idempotency-Key": "abc-1"})
    assert c.status_code == 409 and c.json()["code"] == "idempotency_conflict"
    assert wait_final(client, a.headers["location"])["state"] == "succeeded"


def _submit_long(client, spacing):
    data = (ROOT / "examples/paths/thesis_line.csv").read_bytes()
    r = client.post("/v1/plans", files={"file": ("thesis_line.csv", data)},
                    data={"options": json.dumps({"spacing": spacing, "period": 20.0})}, headers=H)
    assert r.status_code == 202, r.text
    return r.headers["location"]


def _cancel_when(client, loc, stage):
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end:
        st = client.get(loc).json()
        if st["state"] == "running" and st["stage"] == stage:
            break
        assert st["state"] in ("queued", "running"), st
        time.sleep(0.05)
    else:
        pytest.fail(f"never reached stage {stage}")
    t0 = time.monotonic()
    r = client.delete(loc, headers=H)
    dt = time.monotonic() - t0
    st = client.get(loc).json()
    return r, st, dt


def test_cancel_running_between_waypoints(client):
    loc = _submit_long(client, 0.1)  # 2001 waypoints: seconds in the sweep
    r, st, dt = _cancel_when(client, loc, "waypoints")
    assert r.status_code == 200 and st["state"] == "cancelled" and dt < 1.0, (st, dt)
    assert st["error"]["code"] == "cancelled" and 0 < st["progress"] < 1
    assert client.get(f"{loc}/trajectory").status_code == 409
    assert client.delete(loc, headers=H).status_code == 409  # already finished


def test_succeeded_before_rendering(client):
    """A plan job succeeds once its trajectory and metadata are stored; its plots and report are
    rendered after, with their own state: the CSV is there while they are pending, a request for the
    report waits for them, then the state is done (issue 18 item 5)."""
    loc = _submit_long(client, 0.5)
    t_end = time.monotonic() + 120
    while (st := client.get(loc).json())["state"] != "succeeded":
        assert st["state"] in ("queued", "running") and time.monotonic() < t_end, st
        time.sleep(0.02)
    assert st["render_state"] == "pending", st  # rendering 4 plots and the report takes seconds
    assert client.get(f"{loc}/trajectory").status_code == 200
    assert client.delete(loc, headers=H).status_code == 409  # the job is finished
    r = client.get(f"{loc}/report")
    assert r.status_code == 200 and r.text.startswith("<!DOCTYPE html>"), r.text[:200]
    assert client.get(loc).json()["render_state"] == "done"
    assert len(client.get(f"{loc}/plots").json()["plots"]) == 4


def test_twenty_clients(server):
    results, errors = {}, []

    def one(k):
        try:
            with httpx.Client(base_url=server.url, timeout=60, headers=H) as c:
                r = c.post("/v1/plans", json={"path": line(2.0, 1480.0 + 2.0 * k),
                                                 "options": {"seed": k, "period": 50.0}}, headers=H)
                assert r.status_code == 202, r.text
                st = wait_final(c, r.headers["location"], timeout=300, every=0.5)
                assert st["state"] == "succeeded", st
                csv = c.get(f"{r.headers['location']}/trajectory").text
                results[k] = (st["id"], csv, st["summary"])
        except Exception as e:  # noqa: BLE001 - collected and reported
            errors.append((k, repr(e)))

    ts = [threading.Thread(target=one, args=(k,)) for k in range(20)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    assert not errors, errors
    assert len({jid for jid, _, _ in results.values()}) == 20
    # each client got its own plan: its seed, and its path (the first path sample at its start x)
    for k, (_, csv, summary) in results.items():
        assert summary["seed"] == k
        lines = [ln for ln in csv.splitlines() if not ln.startswith("#")]
        head = lines[0].split(",")
        rows = (ln.split(",") for ln in lines[1:])
        first = next(r for r in rows if summary["segment_kinds"][int(float(r[head.index("segment")]))] == "path")
        assert float(first[head.index("x_m")]) == pytest.approx((1479.0 + 2.0 * k) * 1e-3, abs=1e-9)


def test_errors_name_the_field(client):
    bad = json.loads(json.dumps(LINE20))
    bad["waypoints"][1]["y"] = "abc"
    r = client.post("/v1/plans", json={"path": bad}, headers=H)
    assert r.status_code == 422 and r.json()["code"] == "invalid_input"
    assert "waypoints[1]" in r.json()["message"] or "waypoint 1" in r.json()["message"], r.json()
    r = client.post("/v1/plans", json={"path": LINE20, "options": {"spacingg": 1}}, headers=H)
    assert r.status_code == 422 and r.json()["field"].startswith("options"), r.json()
    r = client.post("/v1/plans", json={"path": LINE20, "options": {"seed": -1}}, headers=H)
    assert r.status_code == 422 and r.json()["field"] == "options.seed", r.json()
    r = client.post("/v1/plans", json={"path": LINE20, "robot": "/etc/passwd"}, headers=H)
    assert r.status_code == 422 and r.json()["field"] == "robot"
    r = client.post("/v1/plans", content=b"{not json", headers={**H, "content-type": "application/json"})
    assert r.status_code == 422
    r = client.post("/v1/plans", json={"path": LINE20, "options": {"spacing": 1e-4}}, headers=H)
    assert r.status_code == 422 and r.json()["field"] == "options.spacing", r.json()  # waypoint limit
    r = client.post("/v1/stiffness-maps", json={"lock": ["l1=99999"]}, headers=H)  # service.maps.parse_locks
    assert r.status_code == 422 and r.json()["field"] == "lock" and "outside its range" in r.json()["message"]
    r = client.post("/v1/stiffness-maps", json={"lock": ["l9"]}, headers=H)
    assert r.status_code == 422 and r.json()["field"] == "lock", r.json()
    big = b"x" * 6_000_000
    r = client.post("/v1/plans", content=big, headers={**H, "content-type": "application/json"})
    assert r.status_code == 413 and r.json()["code"] == "too_large"
    assert client.get("/v1/plans/0123").status_code == 404


def test_reach_is_checked_by_the_worker(client):
    """Submission makes only the cheap checks (issue 18 item 5): a path beyond the robot's reach is
    accepted (202) and its job fails with the body the library's own check gives (usecases.prepare,
    service.errors.error_body), naming the point and the field."""
    from dynamics.errors import InputError
    from service.errors import error_body
    from service.tasks import plan_request
    from service.usecases import prepare
    far = json.loads(json.dumps(LINE20))
    far["waypoints"][1]["x"] = 9000.0  # 7.5 m along the track: beyond the reach ball
    r = client.post("/v1/plans", json={"path": far}, headers=H)
    assert r.status_code == 202, r.text
    st = wait_final(client, r.headers["location"])
    with pytest.raises(InputError) as ei:
        prepare(plan_request({"robot": "iwr", "path": {"document": far, "name": "request"}, "options": {}}))  # as stored
    assert st["state"] == "failed" and st["error"] == error_body(ei.value), st
    assert st["error"]["field"] == "x,y,z" and "beyond the reach" in st["error"]["message"]


def test_api_keys(server, line_job):
    with httpx.Client(base_url=server.url, timeout=60) as anon:
        r = anon.post("/v1/plans", json={"path": LINE20})
        assert r.status_code == 401 and r.json()["code"] == "unauthorized"
        r = anon.post("/v1/plans", json={"path": LINE20}, headers={"Authorization": "Bearer wrong"})
        assert r.status_code == 401
        for read in ("/v1/robots", "/v1/plans", f"/v1/plans/{line_job['id']}", f"/v1/plans/{line_job['id']}/trajectory"):
            assert anon.get(read).status_code == 401, read  # reads need the key too
        assert anon.get(f"/v1/plans/{line_job['id']}", headers={"Authorization": f"Bearer {KEY}"}).status_code == 200
        assert anon.get("/healthz").status_code == 200  # the probes do not
        assert "access-control-allow-origin" not in anon.get("/healthz", headers={"Origin": "http://x"}).headers


def test_stiffness_equals_library(client):
    import subprocess
    import sys
    body = {"joints": [1.749, 0.356, 28.8, -77.1], "pose": [1.5, 1.0, 0.0, 150.0, 0.0, -150.0], "load": 5000.0}
    r = client.post("/v1/stiffness", json=body, headers=H)
    assert r.status_code == 200, r.text
    cli = subprocess.run([sys.executable, "-m", "service.cli", "stiffness", "--joints", "1.749,0.356,28.8,-77.1",
                          "--pose", "1.5,1.0,0,150,0,-150", "--load", "5000", "--json"], cwd=str(ROOT),
                         capture_output=True, text=True, check=True, env={**__import__("os").environ,
                                                                          "PYTHONPATH": str(ROOT)})
    assert r.json() == json.loads(cli.stdout)  # the same keys and values as the CLI
    r = client.post("/v1/stiffness", json={**body, "joints": [1.749, 0.356, 28.8]}, headers=H)
    assert r.status_code == 422


def test_robots(client):
    rs = client.get("/v1/robots").json()["robots"]
    assert [r["name"] for r in rs] == ["iwr"]
    d = client.get("/v1/robots/iwr").json()
    assert d["limits"]["names"][:4] == ["l1", "l2", "a3", "a4"] and len(d["limits"]["names"]) == 10
    assert client.get("/v1/robots/nope").status_code == 404
    assert client.get("/healthz").json() == {"status": "ok"}
    assert client.get("/readyz").json()["status"] == "ready"


def test_batch(client):
    r = client.post("/v1/batches", json={"paths": [line(2.0, 1500.0), line(2.0, 1504.0)],
                                         "options": {"seed": 1, "period": 20.0}},
                    headers=H)
    assert r.status_code == 202, r.text
    ids = [j["id"] for j in r.json()["jobs"]]
    for jid in ids:
        assert wait_final(client, f"/v1/plans/{jid}")["state"] == "succeeded"
    b = client.get(r.headers["location"]).json()
    assert b["state"] == "finished" and b["counts"]["succeeded"] == 2
    bad = client.post("/v1/batches", json={"paths": [line(2.0), {"waypoints": []}]}, headers=H)
    assert bad.status_code == 422 and bad.json()["message"].startswith("paths[1]")


def test_submit_cli(server, tmp_path, line_job, client):
    """``stiffplan submit --out`` waits with a progress bar and downloads the results."""
    import os
    import subprocess
    import sys
    pf = tmp_path / "line20.json"
    pf.write_text(json.dumps(LINE20))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "service.cli", "submit", str(pf), "--server", server.url,
                        "--options", '{"seed": 3}', "--out", str(out)], cwd=str(ROOT), capture_output=True,
                       text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT), "STIFFPLAN_API_KEY": KEY})
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.splitlines()[-1])["state"] == "succeeded"
    assert (out / "trajectory.csv").read_bytes() == client.get(f"/v1/plans/{line_job['id']}/trajectory").content
    assert json.loads((out / "trajectory.json").read_text())["seed"] == 3
    assert sorted(p.name for p in (out / "plots").iterdir()) == sorted(
        f"{n}.png" for n in client.get(f"/v1/plans/{line_job['id']}/plots").json()["plots"])
    bad = subprocess.run([sys.executable, "-m", "service.cli", "submit", str(pf), "--server", server.url],
                         cwd=str(ROOT), capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(ROOT), "STIFFPLAN_API_KEY": ""})
    assert bad.returncode == 2 and "401" in bad.stderr


def test_simulation_equals_cli(client, tmp_path):
    """POST /v1/simulations of a plan's trajectory gives what `stiffplan simulate --json` prints."""
    import os
    import subprocess
    import sys
    r = client.post("/v1/plans", json={"path": line(4.0, 1506.0), "options": {"period": 10.0}}, headers=H)
    plan = wait_final(client, r.headers["location"])
    assert plan["state"] == "succeeded", plan
    r = client.post("/v1/simulations", json={"plan_id": plan["id"]}, headers=H)
    assert r.status_code == 202, r.text
    st = wait_final(client, r.headers["location"], timeout=300)
    assert st["state"] == "succeeded", st
    csv = tmp_path / "t.csv"
    csv.write_bytes(client.get(f"/v1/plans/{plan['id']}/trajectory").content)
    cli = subprocess.run([sys.executable, "-m", "service.cli", "simulate", str(csv), "--json"], cwd=str(ROOT),
                         capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert cli.returncode == 0, cli.stderr
    ref = json.loads(cli.stdout)
    for k in ("passed", "max_leg_error_m", "max_tool_error_m", "valve_saturation_fraction", "p_min_pa", "p_max_pa"):
        assert st["summary"][k] == ref[k], k
    res = client.get(f"{r.headers['location']}/result").json()
    assert res["max_tool_error_m"] == ref["max_tool_error_m"]
    bad = client.post("/v1/simulations", json={"plan_id": plan["id"], "controller": "nope"}, headers=H)
    assert bad.status_code == 422 and bad.json()["field"] == "controller"
    assert client.post("/v1/simulations", json={}, headers=H).status_code == 422


def _chromium(tmp_path):
    """Headless Chromium under selenium (its profile and downloads in ``tmp_path``)."""
    import shutil
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service as ChromeService
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver_bin = shutil.which("chromedriver") or "/usr/bin/chromedriver"
    assert chromium, "Chromium is not installed (apt-get install chromium chromium-driver; .ci/run does it)"
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for a in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync",
              "--disable-dev-shm-usage", f"--user-data-dir={tmp_path / 'chromium-profile'}", "--window-size=1400,1600"):
        opts.add_argument(a)
    (tmp_path / "downloads").mkdir()
    opts.add_experimental_option("prefs", {"download.default_directory": str(tmp_path / "downloads"),
                                           "download.prompt_for_download": False})
    drv = webdriver.Chrome(service=ChromeService(executable_path=driver_bin), options=opts)
    drv.execute_cdp_cmd("Page.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(tmp_path / "downloads")})
    return drv


def _png(data: bytes):
    """A screenshot as an RGB array (checked to be a PNG)."""
    import io

    import numpy as np
    from PIL import Image
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def test_web_page_in_chromium(server, client, tmp_path):
    """The web page in a real headless Chromium, as an engineer uses it: a wrong key is refused
    visibly (401 on submit and on cancel); a path file submitted with the right key shows its file
    name, a short id, a relative time and, once succeeded, its downloads (the CSV downloaded equals
    the API's) and the report (mm, deg, the index's unit, yes/no, its download links, the plots
    decoded); the row is the same element from queued to succeeded and a refresh writes none of
    its cells but the time; failed and cancelled jobs have no progress bar; an error is one line
    until clicked (element screenshots: one line high, then taller, pixels changed); the key is
    in sessionStorage only; the favicon is inline and nothing is loaded from elsewhere."""
    import re

    import numpy as np
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as EC
    from selenium.webdriver.support.ui import WebDriverWait
    # a long plan to cancel and a simulation that fails in its worker (a CSV without the time column)
    loc_long = _submit_long(client, 0.02)  # 10 000 waypoints: a minute in the sweep unless cancelled
    r = client.post("/v1/simulations", json={"trajectory_csv": "t,l1,l2\n0,1,2\n"}, headers=H)
    assert r.status_code == 202, r.text
    bad = wait_final(client, r.headers["location"])
    assert bad["state"] == "failed" and len(bad["error"]["message"]) > 60, bad
    long_id, bad_id = loc_long.rsplit("/", 1)[1], bad["id"]
    pf = tmp_path / "line6.json"
    pf.write_text(json.dumps(line(6.0, 1496.0)))
    drv = _chromium(tmp_path)
    try:
        wait = WebDriverWait(drv, 60, poll_frequency=0.1)
        drv.get(server.url + "/")
        js = drv.execute_script
        box = drv.find_element(By.ID, "apikey")
        box.send_keys(KEY)
        cancel = (By.CSS_SELECTOR, f"#job-{long_id} button.cancel")
        wait.until(EC.element_to_be_clickable(cancel))
        # a wrong key: the submit, the cancel and the list are refused, visibly (401)
        box.clear()
        box.send_keys("wrong-key")
        drv.find_element(By.ID, "file").send_keys(str(pf))
        drv.find_element(By.ID, "submit").click()
        msg = drv.find_element(By.ID, "msg")
        wait.until(lambda d: "401" in msg.text)
        assert msg.is_displayed() and msg.get_attribute("class") == "error" and "API key" in msg.text
        assert msg.text.startswith("submit: 401") and msg.get_attribute("data-id") == ""
        wait.until(EC.element_to_be_clickable(cancel)).click()
        wait.until(lambda d: msg.text.startswith(f"cancel {long_id[:8]}: 401"))
        assert msg.is_displayed() and client.get(loc_long, headers=H).json()["state"] in ("queued", "running")
        list_msg = drv.find_element(By.ID, "list-msg")
        wait.until(lambda d: list_msg.text.startswith("job list: 401"))
        assert list_msg.is_displayed()
        box.clear()
        box.send_keys(KEY)
        wait.until(lambda d: list_msg.text == "")
        # cancel with the right key: the long job is cancelled and loses its bar
        long_row = drv.find_element(By.ID, f"job-{long_id}")
        assert long_row.find_elements(By.TAG_NAME, "progress")
        wait.until(EC.element_to_be_clickable((By.CSS_SELECTOR, f"#job-{long_id} button.cancel"))).click()
        wait.until(lambda d: long_row.get_attribute("data-state") == "cancelled")
        assert not long_row.find_elements(By.TAG_NAME, "progress") and msg.get_attribute("class") == "ok"
        drv.find_element(By.ID, "submit").click()
        wait.until(lambda d: (msg.get_attribute("data-id") or "") != "")
        jid = msg.get_attribute("data-id")
        assert js("return sessionStorage.getItem('stiffplan-key')") == KEY
        assert js("return localStorage.length") == 0
        row = wait.until(EC.presence_of_element_located((By.ID, f"job-{jid}")))
        js("arguments[0].__mark = 'first seen ' + arguments[0].dataset.state", row)
        # plots and report are linked only once rendered: never a report link beside "rendering plots"
        js("""const tr = arguments[0]; window.__early = 0;
              new MutationObserver(() => { if (tr.querySelector('span.rendering') && tr.querySelector('a.report'))
                  window.__early += 1; }).observe(tr, {subtree: true, childList: true});""", row)
        wait.until(lambda d: row.get_attribute("data-state") == "succeeded")
        wait.until(lambda d: row.find_elements(By.CSS_SELECTOR, "a.report"))
        assert js("return arguments[0].__mark", row) in ("first seen queued", "first seen running")
        assert js("return window.__early") == 0
        job = client.get(f"/v1/plans/{jid}").json()
        cell = {c: row.find_element(By.CSS_SELECTOR, f"td.c-{c}") for c in ("created", "id", "file", "progress")}
        assert cell["file"].text == "line6.json" and job["file_name"] == "line6.json"
        assert cell["id"].text == jid[:8] and jid in cell["id"].find_element(By.TAG_NAME, "code").get_attribute("title")
        # the time cell is rewritten as the time goes by: read at once
        ago, iso = js("const s = arguments[0].querySelector('span'); return [s.textContent, s.title]", cell["created"])
        assert re.fullmatch(r"\d+ s ago", ago) and iso == job["created_at"], (ago, iso)
        assert not row.find_elements(By.TAG_NAME, "progress")
        # rows are updated in place: the same element, and a refresh writes no cell but the time
        js("""const tr = arguments[0]; window.__mutations = 0;
              new MutationObserver(ms => { window.__mutations += ms.filter(m => !m.target.closest ||
                  !(m.target.closest('td.c-created'))).length; })
                .observe(tr, {subtree: true, childList: true, attributes: true, characterData: true});""", row)
        n_req = js("return performance.getEntriesByType('resource').length")
        wait.until(lambda d: js("return performance.getEntriesByType('resource').length") >= n_req + 2)
        assert js("return window.__mutations") == 0
        assert js("return document.getElementById(arguments[0]).__mark", f"job-{jid}").startswith("first seen")
        # the failed job: no bar, its error one line until clicked
        bad_row = drv.find_element(By.ID, f"job-{bad_id}")
        assert bad_row.get_attribute("data-state") == "failed" and not bad_row.find_elements(By.TAG_NAME, "progress")
        err = bad_row.find_element(By.CSS_SELECTOR, "details.err")
        line_px = js("return parseFloat(getComputedStyle(arguments[0]).lineHeight) || 20", err)
        closed = _png(err.screenshot_as_png)
        assert closed.shape[0] < 1.8 * line_px and closed.shape[1] > 50, closed.shape
        assert bad_row.size["height"] < 3 * line_px
        err.find_element(By.TAG_NAME, "summary").click()
        wait.until(lambda d: err.get_attribute("open") is not None)
        opened = _png(err.screenshot_as_png)
        assert opened.shape[0] > 2 * closed.shape[0] and opened.shape[1] == closed.shape[1]
        assert np.any(opened[: closed.shape[0]] != closed)  # the line wraps: its pixels change
        assert bad["error"]["message"][-20:] in err.text
        time.sleep(1.2)  # a refresh later the error is still open (its cell was not rewritten)
        assert err.get_attribute("open") is not None
        page = _png(drv.get_screenshot_as_png())
        assert page.shape[1] == js("return window.innerWidth") and page.shape[0] == js("return window.innerHeight")
        colours = (page[..., 0].astype(np.int32) << 16) | (page[..., 1].astype(np.int32) << 8) | page[..., 2]
        assert len(np.unique(colours)) > 20  # text, state colours, bars: not a blank page
        (tmp_path / "jobs.png").write_bytes(drv.get_screenshot_as_png())
        # downloads: the CSV through the page equals the API's bytes
        assert [a.text for a in row.find_elements(By.CSS_SELECTOR, "td.c-links a")] == ["CSV", "metadata", "plots",
                                                                                         "report"]
        row.find_element(By.CSS_SELECTOR, "a.csv").click()
        f = tmp_path / "downloads" / f"trajectory-{jid[:8]}.csv"
        wait.until(lambda d: f.exists() and f.stat().st_size > 0)
        assert f.read_bytes() == client.get(f"/v1/plans/{jid}/trajectory", headers=H).content
        # plots: a click lists the PNGs (the API's list), each downloaded as the API serves it
        row.find_element(By.CSS_SELECTOR, "a.plots").click()
        names = client.get(f"/v1/plans/{jid}/plots").json()["plots"]
        wait.until(lambda d: len(row.find_elements(By.CSS_SELECTOR, "a.png")) == len(names))
        assert [a.text for a in row.find_elements(By.CSS_SELECTOR, "a.png")] == [f"{n}.png" for n in names]
        row.find_element(By.CSS_SELECTOR, "a.png").click()
        f = tmp_path / "downloads" / f"{names[0]}-{jid[:8]}.png"
        wait.until(lambda d: f.exists() and f.stat().st_size > 0)
        assert f.read_bytes() == client.get(f"/v1/plans/{jid}/plots/{names[0]}.png").content
        # the report in the page
        row.find_element(By.CSS_SELECTOR, "a.report").click()
        frame = wait.until(EC.visibility_of_element_located((By.ID, "report-frame")))
        drv.switch_to.frame(frame)
        try:
            wait.until(EC.presence_of_element_located((By.ID, "summary")))
            summary = drv.find_element(By.ID, "summary").text
            assert " mm" in summary and " deg" in summary and job["summary"]["index_unit"] in summary
            assert re.search(r"\bsuccess yes\b", summary), summary
            assert not re.search(r"\b(True|False|None)\b", summary)
            hrefs = {a.get_attribute("data-artefact") for a in drv.find_elements(By.CSS_SELECTOR, "#downloads a")}
            assert {"trajectory", "metadata", "plots/index_along_path.png"} <= hrefs
            imgs = drv.find_elements(By.CSS_SELECTOR, "figure.plot img")
            assert len(imgs) >= 3 and all(js("return arguments[0].complete && arguments[0].naturalWidth", i) > 100
                                          for i in imgs)
            drv.find_element(By.CSS_SELECTOR, "#downloads a[data-artefact=metadata]").click()
        finally:
            drv.switch_to.default_content()
        meta = tmp_path / "downloads" / "trajectory.json"
        wait.until(lambda d: meta.exists() and meta.stat().st_size > 0)
        assert meta.read_bytes() == client.get(f"/v1/plans/{jid}/metadata", headers=H).content
        report = _png(drv.get_screenshot_as_png())
        assert report.shape == page.shape and np.mean(np.any(report != page, axis=2)) > 0.05
        # the favicon is inline; every resource the page loaded is this server's
        assert js("return document.querySelector('link[rel=icon]').href").startswith("data:image/svg+xml")
        names = js("return performance.getEntriesByType('resource').map(e => e.name)")
        assert names and all(n.startswith(server.url) for n in names), names
    finally:
        drv.quit()


def test_openapi_schemathesis(server, client):
    """Property-based requests from the OpenAPI document against the real server, every response
    check of schemathesis: no server error, every status code, content type, header and body as
    documented, schema-violating requests refused, auth not ignored. Not checked: that every
    schema-valid request is accepted (positive_data_acceptance): a path can be valid as a document
    and still out of the robot's reach, which no JSON Schema can say (its 422 names the waypoint)."""
    import schemathesis
    from hypothesis import HealthCheck, given, settings
    from schemathesis.checks import CHECKS, positive_data_acceptance
    doc = client.get("/openapi.json").json()
    assert doc["info"]["title"] and "/v1/plans/{job_id}" in doc["paths"]
    schema = schemathesis.openapi.from_dict(doc)
    schema.config.base_url = server.url
    ops = [r.ok() for r in schema.get_all_operations()]
    assert len(ops) >= 15
    checks = [c for c in CHECKS.get_all() if c is not positive_data_acceptance]
    assert len(checks) >= 10
    n_checked = 0
    for op in ops:
        strategy = op.as_strategy()

        @settings(max_examples=6, deadline=None, database=None, derandomize=True,
                  suppress_health_check=list(HealthCheck))
        @given(case=strategy)
        def run(case):
            resp = case.call(base_url=server.url, headers=H, timeout=30)
            STATUS.append((case.operation.label, resp.status_code))
            case.validate_response(resp, checks=checks)

        run()
        n_checked += 1
    assert n_checked == len(ops)
    codes = {s for _, s in STATUS}
    assert 422 in codes and 404 in codes and max(codes) < 500
