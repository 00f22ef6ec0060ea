"""``/v1/plans``: submit a plan (JSON or a multipart upload), list jobs, a job's status, its
trajectory (CSV or JSON), metadata, plots and report, cancel."""
from __future__ import annotations

import base64
import csv
import json
import math
from collections.abc import Iterator
from typing import Any

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import Response, StreamingResponse
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from service.api import jobs
from service.api.body import BodyRejected, parse_json
from service.api.checks import check_plan_request
from service.api.deps import Authorized, Exec, Settings, Store
from service.api.errors import ApiError, validation_error
from service.api.schemas import ErrorBody, JobAccepted, JobList, PlanSubmission
from service.config import Limits

router = APIRouter(prefix="/v1/plans", tags=["plans"])

_ERR = {"model": ErrorBody}
_PLAN_BODY = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": PlanSubmission.model_json_schema(ref_template="#/components/schemas/{model}")},
    "multipart/form-data": {"schema": {"type": "object", "required": ["file"], "properties": {
        "file": {"type": "string", "format": "binary", "description": "A path file (.csv or .json)."},
        "robot": {"type": "string", "description": "Built-in name or a description as JSON text."},
        "options": {"type": "string", "description": "Plan options as JSON text."}}}}}}}


@router.post("", status_code=202, openapi_extra=_PLAN_BODY, response_model=JobAccepted,
             responses={202: {"headers": {"Location": {"schema": {"type": "string"}}}},
                        409: _ERR, 413: _ERR, 422: _ERR})
async def submit_plan(request: Request, caller: Authorized, settings: Settings, store: Store, executor: Exec,
                      idempotency_key: str | None = Header(None)) -> Response:
    """Queue a plan: a JSON body (robot, path document, options) or a multipart upload of a
    path file. 202 with the job id and a Location header."""
    limits = settings.limits
    if request.headers.get("content-type", "").startswith("multipart/form-data"):
        robot, path_payload, options = await _multipart(request, limits)
    else:
        doc = await run_in_threadpool(_json_part, await request.body(), "body")
        try:
            sub = PlanSubmission.model_validate(doc)
        except ValidationError as e:
            raise validation_error(e, "") from None
        robot, options = sub.robot, sub.options
        path_payload = {"document": doc["path"], "name": "request"}  # as sent (the model checked it)
    opts = await run_in_threadpool(check_plan_request, robot, path_payload, options, limits)
    payload = {"robot": robot, "path": path_payload, "options": opts}
    return await run_in_threadpool(jobs.create, store, executor, caller, "plan", payload, idempotency_key)


async def _multipart(request: Request, limits: Limits) -> tuple[str | dict[str, Any], dict[str, Any], dict[str, Any]]:
    """(robot, path payload, options) of a multipart upload: ``file`` (the path file's bytes,
    kept base64), optional ``robot`` (a name or JSON text) and ``options`` (JSON text)."""
    try:
        form = await request.form(max_files=1, max_fields=10, max_part_size=limits.max_body_bytes)
    except Exception as e:  # noqa: BLE001 - malformed multipart
        raise ApiError(422, "invalid_input", f"multipart body: {e}", "body") from None
    up = form.get("file")
    if up is None or isinstance(up, str):
        raise ApiError(422, "invalid_input", "multipart body: a 'file' part with the path file is required", "file")
    data = await up.read()
    name = (up.filename or "upload").replace("\\", "/").rsplit("/", 1)[-1][:200] or "upload"
    if name.lower().endswith(".json"):  # the planner parses it: checked as a JSON body is
        await run_in_threadpool(_json_part, data, "file")
    robot: Any = form.get("robot") or "iwr"
    if isinstance(robot, str) and robot.strip().startswith("{"):
        robot = await run_in_threadpool(_json_part, robot, "robot")
    elif not isinstance(robot, str):
        raise ApiError(422, "invalid_input", "robot: expected text", "robot")
    opts_text = form.get("options") or "{}"
    options = await run_in_threadpool(_json_part, opts_text, "options") if isinstance(opts_text, str) else None
    if not isinstance(options, dict):
        raise ApiError(422, "invalid_input", "options: expected a JSON object", "options")
    return robot, {"bytes_b64": base64.b64encode(data).decode(), "filename": name}, options


@router.get("", response_model=JobList)
def list_plans(caller: Authorized, store: Store, limit: int = Query(50, ge=1, le=500)) -> JobList:
    """The caller's newest jobs (plans, stiffness maps, simulations; an admin key: everyone's), newest first."""
    return JobList(jobs=store.list_jobs(limit=limit, owner=caller.scope))



def _json_part(data: bytes | str, field: str) -> Any:
    """A JSON part of the request, parsed and checked (service.api.body.parse_json), else 422."""
    try:
        return parse_json(data, field)
    except BodyRejected as e:
        raise ApiError(422, "invalid_input", e.message, e.field) from None


JSON_ROWS_PER_CHUNK = 500  # rows per piece of a streamed JSON trajectory (a few ms of work each)


def csv_to_json_chunks(data: bytes) -> Iterator[bytes]:
    """A trajectory CSV as the JSON document ``{"comment", "columns", "rows"}`` (NaN and
    infinities as null), produced in pieces: a streaming response sends each as it is made, so no
    request holds the interpreter for the whole document (a 37 MB trajectory took seconds as one dump)."""
    lines = data.decode().splitlines()
    comments = [ln[1:].strip() for ln in lines if ln.startswith("#")]
    rows = [ln for ln in lines if ln and not ln.startswith("#")]
    header = next(csv.reader(rows[:1]))

    def num(s: str) -> float | None:
        v = float(s)
        return v if math.isfinite(v) else None

    yield (json.dumps({"comment": "\n".join(comments), "columns": header})[:-1] + ', "rows": [').encode()
    for k in range(1, len(rows), JSON_ROWS_PER_CHUNK):
        part = [[num(x) for x in r] for r in csv.reader(rows[k:k + JSON_ROWS_PER_CHUNK])]
        yield ((", " if k > 1 else "") + json.dumps(part)[1:-1]).encode()
    yield b"]}"


@router.get("/{job_id}/trajectory",
            responses={200: {"content": {"text/csv": {}, "application/json": {}, "application/yaml": {}}},
                       404: _ERR, 409: _ERR})
def trajectory(job_id: str, caller: Authorized, store: Store, accept: str | None = Header(None)) -> Response:
    """The trajectory CSV (SI; byte for byte the library's), or as JSON with Accept: application/json,
    or as a ROS 2 trajectory_msgs/msg/JointTrajectory YAML document with Accept: application/yaml
    (the document of stiffplan plan --ros2)."""
    media, data = jobs.artefact(store, caller, job_id, "plan", "trajectory.csv")
    if accept and "application/yaml" in accept and "text/csv" not in accept:
        from service.tasks import resolve_robot
        from service.usecases import ros2_yaml_from_csv
        robot = resolve_robot(jobs.get_job(store, caller, job_id, "plan").input["robot"])
        return Response(ros2_yaml_from_csv(data, robot), media_type="application/yaml")
    if accept and "application/json" in accept and "text/csv" not in accept:
        return StreamingResponse(csv_to_json_chunks(data), media_type="application/json")
    return Response(data, media_type="text/csv")


@router.get("/{job_id}/metadata", responses={404: _ERR, 409: _ERR})
def plan_metadata(job_id: str, caller: Authorized, store: Store) -> Response:
    """The metadata JSON the CLI writes beside the CSV."""
    return jobs.served(store, caller, job_id, "plan", "metadata.json")


@router.get("/{job_id}/plots", responses={404: _ERR, 409: _ERR})
def plot_list(job_id: str, caller: Authorized, store: Store) -> dict[str, Any]:
    """Names of the plan's plots (rendered after the job succeeded: this waits for them)."""
    jobs.artefact(store, caller, job_id, "plan", "trajectory.csv")
    jobs.rendered(store, caller, job_id)
    names = [n[6:-4] for n in store.artefact_names(job_id) if n.startswith("plots/")]
    return {"plots": names, "links": {n: f"/v1/plans/{job_id}/plots/{n}.png" for n in names}}


@router.get("/{job_id}/plots/{name}.png", responses={200: {"content": {"image/png": {}}}, 404: _ERR, 409: _ERR})
def plot(job_id: str, name: str, caller: Authorized, store: Store) -> Response:
    """One plot (PNG)."""
    jobs.artefact(store, caller, job_id, "plan", "trajectory.csv")
    jobs.rendered(store, caller, job_id)
    return jobs.served(store, caller, job_id, "plan", f"plots/{name}.png")


@router.get("/{job_id}/report", responses={200: {"content": {"text/html": {}}}, 404: _ERR, 409: _ERR})
def report(job_id: str, caller: Authorized, store: Store) -> Response:
    """The plan's report (HTML)."""
    jobs.artefact(store, caller, job_id, "plan", "trajectory.csv")
    jobs.rendered(store, caller, job_id)
    return jobs.served(store, caller, job_id, "plan", "report.html")


jobs.add_status_and_cancel(router, "plan",
                           "State, progress with the current stage, timestamps, the summary or the error.")
