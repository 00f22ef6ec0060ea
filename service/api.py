"""The HTTP API of the planning service (FastAPI, versioned under /v1; OpenAPI at /openapi.json).

Jobs (plans, stiffness maps, batches of plans) are stored in the job store before the answer
(202 + Location) and run by the executor (service.executors); results are read back from the
store. Errors are JSON ``{"code", "message", "field", "line"}``; a user's mistake is a 4xx
(422 names the field or waypoint), never a 500.
"""
from __future__ import annotations

import base64
import csv
import json
import logging
import math
import time
from contextlib import asynccontextmanager
from typing import Any, Literal

from fastapi import Depends, FastAPI, Header, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import HTMLResponse, JSONResponse, Response
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.config import Limits, ServiceConfig, key_ok
from service.errors import error_dict
from service.executors import DaskBackend, ProcessBackend
from service.maps import StiffnessMapRequest
from service.store import STATES, IdempotencyConflict, Job, JobStore

log = logging.getLogger("stiffplan.service")


class ApiError(Exception):
    def __init__(self, status: int, code: str, message: str, field: str | None = None, line: int | None = None,
                 headers: dict | None = None):
        super().__init__(message)
        self.status, self.code, self.message, self.field, self.line = status, code, message, field, line
        self.headers = headers


# ----------------------------------------------------------------------------- models

class ErrorBody(BaseModel):
    code: str
    message: str
    field: str | None = None
    line: int | None = None


class PlanSubmission(BaseModel):
    """A plan request: the robot, the path (exactly what a JSON path file holds) and the CLI's
    plan options by the same names and units (mm, deg, mm/s, ms, %)."""

    model_config = ConfigDict(extra="forbid")
    robot: str | dict[str, Any] = Field("iwr", description="Built-in robot name or a robot description "
                                        "(the TOML content as a JSON object); never a file name.")
    path: dict[str, Any] = Field(..., description="A JSON path file's content (waypoints or segments).")
    options: dict[str, Any] = Field(default_factory=dict, description="`stiffplan plan` options by name.")


class JobAccepted(BaseModel):
    id: str
    state: str


class JobStatus(BaseModel):
    id: str
    kind: str
    state: Literal[STATES]  # the store's states, in their order
    progress: float
    stage: str | None
    created_at: str | None
    started_at: str | None
    finished_at: str | None
    updated_at: str | None
    attempts: int
    summary: dict[str, Any] | None
    error: ErrorBody | None
    batch_id: str | None = None
    links: dict[str, str] = {}


class JobList(BaseModel):
    jobs: list[JobStatus]


class BatchSubmission(BaseModel):
    model_config = ConfigDict(extra="forbid")
    robot: str | dict[str, Any] = "iwr"
    paths: list[dict[str, Any]] = Field(..., min_length=1, description="Path documents, one job each.")
    options: dict[str, Any] = Field(default_factory=dict)


class BatchAccepted(BaseModel):
    id: str
    jobs: list[JobAccepted]


class BatchStatus(BaseModel):
    id: str
    state: str
    counts: dict[str, int]
    jobs: list[JobStatus]


class SimulationSubmission(BaseModel):
    """As `stiffplan simulate`: the trajectory of a succeeded plan of this service (``plan_id``)
    or a trajectory CSV's text (``trajectory_csv``, as `stiffplan plan` writes it)."""

    model_config = ConfigDict(extra="forbid")
    robot: str | dict[str, Any] = "iwr"
    plan_id: str | None = Field(None, max_length=64)
    trajectory_csv: str | None = None
    controller: str = "phase-lag"
    disturbance: str = "none"


class StiffnessRequest(BaseModel):
    """As `stiffplan stiffness`: serial joints (prismatic m, revolute deg), the tool pose
    (x, y, z in m; roll, pitch, yaw in deg) and the tool load in N."""

    model_config = ConfigDict(extra="forbid")
    robot: str | dict[str, Any] = "iwr"
    joints: list[float] = Field(..., min_length=1, max_length=32)
    pose: list[float] = Field(..., min_length=6, max_length=6)
    load: float = Field(5000.0, gt=0, allow_inf_nan=False)


# ----------------------------------------------------------------------------- helpers

def _links(j: Job) -> dict:
    base = {"plan": "/v1/plans", "simulation": "/v1/simulations"}.get(j.kind, "/v1/stiffness-maps")
    out = {"self": f"{base}/{j.id}"}
    if j.state == "succeeded":
        if j.kind == "simulation":
            out.update(result=f"{base}/{j.id}/result")
        elif j.kind == "plan":
            out.update(trajectory=f"{base}/{j.id}/trajectory", metadata=f"{base}/{j.id}/metadata",
                       report=f"{base}/{j.id}/report")
        else:
            out.update(map=f"{base}/{j.id}/map.json", plot=f"{base}/{j.id}/map.png")
    return out


def status_of(j: Job) -> dict:
    """The JobStatus of a job: its fields of that name (the model's order) and the links."""
    return {**{k: getattr(j, k) for k in JobStatus.model_fields if k != "links"}, "links": _links(j)}


def _loc(e: dict) -> str | None:
    return ".".join(str(x) for x in e.get("loc", ()) if x != "body") or None


def _idempotency_conflict() -> ApiError:
    return ApiError(409, "idempotency_conflict", "this Idempotency-Key was used with a different request",
                    "Idempotency-Key")


def _validation_error(err: ValidationError, prefix: str) -> ApiError:
    errs = err.errors()
    first = errs[0]
    loc = ".".join(str(x) for x in first.get("loc", ()))
    field = f"{prefix}.{loc}" if loc else prefix
    def one(e):
        where = ".".join([prefix] + [str(x) for x in e.get("loc", ())])
        got = f" (got {e['input']!r})" if "input" in e and not isinstance(e["input"], (dict, list)) else ""
        return f"{where}: {e['msg']}{got}"

    msg = "; ".join(one(e) for e in errs[:5])
    return ApiError(422, "invalid_input", msg, field)


def _stiffplan_error(e) -> ApiError:
    """A library error as the API's error (status and body from service.errors)."""
    from service.errors import error_body, http_status
    b = error_body(e)
    return ApiError(http_status(e), b["code"], b["message"], b["field"], b["line"])


def check_plan_request(robot: str | dict, path_payload: dict, options: dict, limits: Limits) -> dict:
    """Check a plan request before it is queued, as the library does before planning (robot,
    options, path, size guard), plus the service's limits; returns the options as stored.
    ``force`` cannot lift the service's limits (the check runs without it). Raises ApiError."""
    from dynamics.errors import StiffplanError
    from service.tasks import check_plan
    if not isinstance(options, dict):
        raise ApiError(422, "invalid_input", "options: expected an object", "options")
    doc = path_payload.get("document")
    if doc is not None:
        n_in = max((len(v) for k in ("waypoints", "segments") if isinstance(v := doc.get(k), list)), default=0)
        if n_in > limits.max_input_waypoints:
            raise ApiError(422, "too_large", f"path: {n_in} waypoints or segments; at most "
                           f"{limits.max_input_waypoints} are accepted", "path")
    check = {k: v for k, v in options.items() if k != "force"}
    try:
        wp = check_plan({"robot": robot, "path": path_payload, "options": check})
    except StiffplanError as e:
        err = _stiffplan_error(e)
        from service.usecases import PlanOptions
        if err.field in PlanOptions.model_fields:  # a bare option name: say where it is in the request
            err.field = f"options.{err.field}"
        raise err from None
    except (ValueError, TypeError, KeyError, AttributeError, IndexError) as e:
        # input the library's checks did not name (a bug to fix there), still the user's input: 422
        log.warning("unnamed input error in a plan request: %r", e)
        raise ApiError(422, "invalid_input", f"path or options not understood: {type(e).__name__}: {e}",
                       "path") from None
    length = float(wp.s[-1])
    if length > limits.max_path_length_m:
        raise ApiError(422, "too_large", f"path: {length:.4g} m long; at most {limits.max_path_length_m:g} m are "
                       "accepted", "path")
    if wp.n > limits.max_waypoints:
        raise ApiError(422, "too_large", f"path: {wp.n} waypoints at the requested spacing; at most "
                       f"{limits.max_waypoints} are accepted (increase options.spacing)", "options.spacing")
    return dict(options)


def _csv_to_json(data: bytes) -> dict:
    text = data.decode()
    comments = [ln[1:].strip() for ln in text.splitlines() if ln.startswith("#")]
    rows = list(csv.reader(ln for ln in text.splitlines() if ln and not ln.startswith("#")))
    header, body = rows[0], rows[1:]

    def num(s):
        v = float(s)
        return v if math.isfinite(v) else None

    return {"comment": "\n".join(comments), "columns": header, "rows": [[num(x) for x in r] for r in body]}


# ----------------------------------------------------------------------------- the app

class _BodyLimit:
    """ASGI middleware: refuse bodies over ``limit`` bytes (declared or streamed) with 413."""

    def __init__(self, app, limit: int):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        for k, v in scope.get("headers", ()):
            if k == b"content-length":
                try:
                    n = int(v)
                except ValueError:
                    n = -1
                if n > self.limit or n < 0:
                    return await self._refuse(send, n)
        seen = [0]

        async def rcv():
            msg = await receive()
            if msg["type"] == "http.request":
                seen[0] += len(msg.get("body", b""))
                if seen[0] > self.limit:
                    raise _TooLarge()
            return msg

        try:
            await self.app(scope, rcv, send)
        except _TooLarge:
            await self._refuse(send, seen[0])

    async def _refuse(self, send, n):
        body = json.dumps(error_dict("too_large", f"request body of {n} bytes; at most {self.limit} are accepted"
                                if n >= 0 else "invalid Content-Length")).encode()
        await send({"type": "http.response.start", "status": 413 if n >= 0 else 400,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


class _TooLarge(Exception):
    pass


def create_app(config: ServiceConfig, backend: ProcessBackend | DaskBackend | None = None) -> FastAPI:
    """The FastAPI application; the job store is opened (and migrated) and the executor started
    in its lifespan. ``backend``: a ProcessBackend/DaskBackend to use instead of the config's."""
    from service.executors import Supervisor
    state: dict = {}

    @asynccontextmanager
    async def lifespan(app):
        store = JobStore(config.db_url)
        be = backend
        if be is None:
            be = DaskBackend(config.dask_scheduler, warm=config.warm) if config.dask_scheduler else \
                ProcessBackend(config.workers, warm=config.warm)
        sup = Supervisor(store, be)
        sup.start()
        state.update(store=store, supervisor=sup)
        try:
            yield
        finally:
            sup.stop()
            store.close()

    app = FastAPI(title="stiffplan planning service", version="1.0.0", lifespan=lifespan,
                  description="Stiffness-maximum trajectory planning for the IWR as jobs that survive a restart, "
                              "can be watched and cancelled. Mutating endpoints need an API key (header X-API-Key "
                              "or Authorization: Bearer) when the server has keys configured.",
                  responses={422: {"model": ErrorBody}, 401: {"model": ErrorBody}, 413: {"model": ErrorBody}})
    app.add_middleware(_BodyLimit, limit=config.limits.max_body_bytes)
    if config.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=list(config.cors_origins), allow_methods=["*"],
                           allow_headers=["*"], expose_headers=["Location"])
    limits = config.limits

    def store() -> JobStore:
        return state["store"]

    def supervisor():
        return state["supervisor"]

    @app.exception_handler(ApiError)
    async def _api_error(request, exc: ApiError):
        return JSONResponse(error_dict(exc.code, exc.message, exc.field, exc.line), status_code=exc.status,
                            headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _req_error(request, exc: RequestValidationError):
        errs = exc.errors()
        msg = "; ".join(f"{_loc(e) or 'body'}: {e.get('msg')}" for e in errs[:5])
        return JSONResponse(error_dict("invalid_input", msg, _loc(errs[0]) if errs else None), status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request, exc: StarletteHTTPException):
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        return JSONResponse(error_dict(code, str(exc.detail)), status_code=exc.status_code,
                            headers=getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _internal(request, exc: Exception):  # pragma: no cover - a bug, logged
        log.exception("internal error on %s", request.url.path)
        return JSONResponse(error_dict("internal_error", f"{type(exc).__name__}: {exc}"), status_code=500)

    def require_key(x_api_key: str | None = Header(None, description="API key"),
                    authorization: str | None = Header(None)):
        if not config.auth:
            return
        key = x_api_key
        if key is None and authorization and authorization.lower().startswith("bearer "):
            key = authorization[7:].strip()
        if not key_ok(key, config.api_key_hashes):
            raise ApiError(401, "unauthorized", "a valid API key is required (header X-API-Key or "
                           "Authorization: Bearer <key>)", headers={"WWW-Authenticate": "Bearer"})

    def get_job(job_id: str, kind: str) -> Job:
        j = store().get(job_id) if len(job_id) <= 64 else None
        if j is None or j.kind != kind:
            raise ApiError(404, "not_found", f"no {kind.replace('_', ' ')} job {job_id!r}", "id")
        return j

    def accepted(j: Job, base: str, created: bool) -> JSONResponse:
        supervisor().wake()
        headers = {"Location": f"{base}/{j.id}"}
        if not created:
            headers["Idempotent-Replayed"] = "true"
        return JSONResponse({"id": j.id, "state": j.state}, status_code=202, headers=headers)

    def create(kind, payload, key, base) -> JSONResponse:
        if key is not None and (len(key) > 200 or not key.strip()):
            raise ApiError(422, "invalid_input", "Idempotency-Key: 1..200 characters", "Idempotency-Key")
        try:
            j, created = store().create(kind, payload, idempotency_key=key)
        except IdempotencyConflict:
            raise _idempotency_conflict() from None
        return accepted(j, base, created)

    # ------------------------------------------------------------------ pages and health
    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def index():
        from service.web import INDEX_HTML
        return INDEX_HTML

    @app.get("/healthz", tags=["health"])
    def healthz() -> dict:
        """The process answers."""
        return {"status": "ok"}

    @app.get("/readyz", tags=["health"], responses={503: {"model": ErrorBody}})
    def readyz():
        """The store answers and the executor has a warm worker."""
        try:
            store().ping()
        except Exception as e:  # noqa: BLE001
            return JSONResponse(error_dict("not_ready", f"database: {e}"), status_code=503)
        sup = supervisor()
        if not sup.ready():
            return JSONResponse(error_dict("not_ready", "no worker is ready yet"), status_code=503)
        return {"status": "ready", "executor": sup.backend.describe(),
                "queued": store().count("queued"), "running": store().count("running")}

    # ------------------------------------------------------------------ robots, stiffness
    @app.get("/v1/robots", tags=["robots"])
    def robots() -> dict:
        """The built-in robot descriptions."""
        from dynamics.description import BUILTIN, load_robot
        out = []
        for name in BUILTIN:
            rb = load_robot(name)
            out.append({"name": name, "joints": rb.full_joint_names, "links": {"self": f"/v1/robots/{name}"}})
        return {"robots": out}

    @app.get("/v1/robots/{name}", tags=["robots"], responses={404: {"model": ErrorBody}})
    def robot(name: str) -> dict:
        """A built-in robot description (SI units) and its joint limits."""
        from dynamics.description import BUILTIN, load_robot
        if name not in BUILTIN:
            raise ApiError(404, "not_found", f"no built-in robot {name!r} (built-ins: {', '.join(BUILTIN)})", "name")
        rb = load_robot(name)
        lim = rb.limits()
        return {"name": name, "description": rb.model_dump(mode="json"),
                "limits": {"names": list(lim.names), "lower": lim.lower.tolist(), "upper": lim.upper.tolist(),
                           "velocity": lim.velocity.tolist(), "acceleration": lim.acceleration.tolist(),
                           "jerk": [v if math.isfinite(v) else None for v in lim.jerk.tolist()]}}

    @app.post("/v1/stiffness", tags=["stiffness"], dependencies=[Depends(require_key)],
              responses={422: {"model": ErrorBody}})
    def stiffness(req: StiffnessRequest) -> dict:
        """The stiffness at the tool for given joints and pose (the keys of `stiffplan stiffness --json`)."""
        from dynamics.errors import StiffplanError
        from service.tasks import resolve_robot, stiffness_summary
        try:
            rb = resolve_robot(req.robot)
            if len(req.joints) != rb.n_serial:
                raise ApiError(422, "invalid_input", f"joints: {len(req.joints)} values; {rb.name} has "
                               f"{rb.n_serial} serial joints ({', '.join(rb.joint_names)})", "joints")
            return stiffness_summary(rb, req.joints, req.pose, req.load)
        except StiffplanError as e:
            raise _stiffplan_error(e) from None

    # ------------------------------------------------------------------ plans
    plan_body = {"requestBody": {"required": True, "content": {
        "application/json": {"schema": PlanSubmission.model_json_schema(ref_template="#/components/schemas/{model}")},
        "multipart/form-data": {"schema": {"type": "object", "required": ["file"], "properties": {
            "file": {"type": "string", "format": "binary", "description": "A path file (.csv or .json)."},
            "robot": {"type": "string", "description": "Built-in name or a description as JSON text."},
            "options": {"type": "string", "description": "Plan options as JSON text."}}}}}}}

    @app.post("/v1/plans", tags=["plans"], status_code=202, dependencies=[Depends(require_key)],
              openapi_extra=plan_body, response_model=JobAccepted,
              responses={202: {"headers": {"Location": {"schema": {"type": "string"}}}},
                         409: {"model": ErrorBody}, 413: {"model": ErrorBody}, 422: {"model": ErrorBody}})
    async def submit_plan(request: Request, idempotency_key: str | None = Header(None)):
        """Queue a plan: a JSON body (robot, path document, options) or a multipart upload of a
        path file. 202 with the job id and a Location header."""
        ctype = request.headers.get("content-type", "")
        if ctype.startswith("multipart/form-data"):
            robot, path_payload, options = await _multipart(request)
        else:
            raw = await request.body()
            try:
                doc = json.loads(raw)
            except (ValueError, UnicodeDecodeError) as e:
                raise ApiError(422, "invalid_input", f"body: not JSON ({e})", "body") from None
            try:
                sub = PlanSubmission.model_validate(doc)
            except ValidationError as e:
                raise _validation_error(e, "body") from None
            robot, options = sub.robot, sub.options
            path_payload = {"document": sub.path, "name": "request"}
        from starlette.concurrency import run_in_threadpool
        opts = await run_in_threadpool(check_plan_request, robot, path_payload, options, limits)
        payload = {"robot": robot, "path": path_payload, "options": opts}
        return await run_in_threadpool(create, "plan", payload, idempotency_key, "/v1/plans")

    async def _multipart(request: Request):
        try:
            form = await request.form(max_files=1, max_fields=10, max_part_size=limits.max_body_bytes)
        except Exception as e:  # noqa: BLE001 - malformed multipart
            raise ApiError(422, "invalid_input", f"multipart body: {e}", "body") from None
        up = form.get("file")
        if up is None or isinstance(up, str):
            raise ApiError(422, "invalid_input", "multipart body: a 'file' part with the path file is required",
                           "file")
        data = await up.read()
        name = (up.filename or "upload").replace("\\", "/").rsplit("/", 1)[-1][:200] or "upload"
        robot = form.get("robot") or "iwr"
        if isinstance(robot, str) and robot.strip().startswith("{"):
            try:
                robot = json.loads(robot)
            except ValueError as e:
                raise ApiError(422, "invalid_input", f"robot: not JSON ({e})", "robot") from None
        elif not isinstance(robot, str):
            raise ApiError(422, "invalid_input", "robot: expected text", "robot")
        opts_text = form.get("options") or "{}"
        try:
            options = json.loads(opts_text) if isinstance(opts_text, str) else None
        except ValueError as e:
            raise ApiError(422, "invalid_input", f"options: not JSON ({e})", "options") from None
        if not isinstance(options, dict):
            raise ApiError(422, "invalid_input", "options: expected a JSON object", "options")
        return robot, {"bytes_b64": base64.b64encode(data).decode(), "filename": name}, options

    @app.get("/v1/plans", tags=["plans"], response_model=JobList)
    def list_plans(limit: int = Query(50, ge=1, le=500)):
        """The newest jobs (plans and stiffness maps), newest first."""
        return {"jobs": [status_of(j) for j in store().list_jobs(limit=limit)]}

    @app.get("/v1/plans/{job_id}", tags=["plans"], response_model=JobStatus, responses={404: {"model": ErrorBody}})
    def plan_status(job_id: str):
        """State, progress with the current stage, timestamps, the summary or the error."""
        return status_of(get_job(job_id, "plan"))

    def artefact(job_id: str, kind: str, name: str):
        j = get_job(job_id, kind)
        if j.state != "succeeded":
            raise ApiError(409, "not_ready", f"job {job_id} is {j.state}; results exist once it has succeeded",
                           "id")
        a = store().artefact(job_id, name)
        if a is None:
            raise ApiError(404, "not_found", f"job {job_id} has no {name}", "name")
        return a

    def served(job_id: str, kind: str, name: str) -> Response:
        """A succeeded job's artefact as a response of the media type it was stored with."""
        media, data = artefact(job_id, kind, name)
        return Response(data, media_type=media)

    @app.get("/v1/plans/{job_id}/trajectory", tags=["plans"],
             responses={200: {"content": {"text/csv": {}, "application/json": {}, "application/yaml": {}}},
                        404: {"model": ErrorBody}, 409: {"model": ErrorBody}})
    def trajectory(job_id: str, accept: str | None = Header(None)):
        """The trajectory CSV (SI; byte for byte the library's), or as JSON with Accept: application/json,
        or as a ROS 2 trajectory_msgs/msg/JointTrajectory YAML document with Accept: application/yaml
        (the document of stiffplan plan --ros2)."""
        media, data = artefact(job_id, "plan", "trajectory.csv")
        if accept and "application/yaml" in accept and "text/csv" not in accept:
            from service.tasks import resolve_robot
            from service.usecases import ros2_yaml_from_csv
            robot = resolve_robot(get_job(job_id, "plan").input["robot"])
            return Response(ros2_yaml_from_csv(data, robot), media_type="application/yaml")
        if accept and "application/json" in accept and "text/csv" not in accept:
            return JSONResponse(_csv_to_json(data))
        return Response(data, media_type="text/csv")

    @app.get("/v1/plans/{job_id}/metadata", tags=["plans"], responses={404: {"model": ErrorBody},
                                                                        409: {"model": ErrorBody}})
    def plan_metadata(job_id: str):
        """The metadata JSON the CLI writes beside the CSV."""
        return served(job_id, "plan", "metadata.json")

    @app.get("/v1/plans/{job_id}/plots", tags=["plans"])
    def plot_list(job_id: str) -> dict:
        """Names of the plan's plots."""
        artefact(job_id, "plan", "trajectory.csv")
        names = [n[6:-4] for n in store().artefact_names(job_id) if n.startswith("plots/")]
        return {"plots": names, "links": {n: f"/v1/plans/{job_id}/plots/{n}.png" for n in names}}

    @app.get("/v1/plans/{job_id}/plots/{name}.png", tags=["plans"],
             responses={200: {"content": {"image/png": {}}}, 404: {"model": ErrorBody}})
    def plot(job_id: str, name: str):
        """One plot (PNG)."""
        return served(job_id, "plan", f"plots/{name}.png")

    @app.get("/v1/plans/{job_id}/report", tags=["plans"], response_class=HTMLResponse,
             responses={404: {"model": ErrorBody}})
    def report(job_id: str):
        """The plan's report (HTML)."""
        return served(job_id, "plan", "report.html")

    async def _cancel(job_id: str, kind: str):
        from starlette.concurrency import run_in_threadpool
        import asyncio
        j = await run_in_threadpool(get_job, job_id, kind)
        if j.final:
            raise ApiError(409, "already_finished", f"job {job_id} is already {j.state}", "id")
        j = await run_in_threadpool(store().request_cancel, job_id)
        supervisor().wake()
        t_end = time.monotonic() + 1.5
        while not j.final and time.monotonic() < t_end:
            await asyncio.sleep(0.05)
            j = await run_in_threadpool(store().get, job_id)
        return JSONResponse(status_of(j), status_code=200 if j.final else 202)

    @app.delete("/v1/plans/{job_id}", tags=["plans"], dependencies=[Depends(require_key)], response_model=JobStatus,
                responses={404: {"model": ErrorBody}, 409: {"model": ErrorBody}})
    async def cancel_plan(job_id: str):
        """Cancel a queued or running plan (stopped within a second; 200 with the final status)."""
        return await _cancel(job_id, "plan")

    # ------------------------------------------------------------------ batches
    @app.post("/v1/batches", tags=["batches"], status_code=202, dependencies=[Depends(require_key)],
              response_model=BatchAccepted, responses={409: {"model": ErrorBody}, 422: {"model": ErrorBody}})
    def submit_batch(sub: BatchSubmission, idempotency_key: str | None = Header(None)):
        """Queue many paths (one plan job each, run in parallel across the workers)."""
        if len(sub.paths) > limits.max_batch:
            raise ApiError(422, "too_large", f"paths: {len(sub.paths)} paths; at most {limits.max_batch} per batch",
                           "paths")
        items = []
        for k, doc in enumerate(sub.paths):
            p = {"document": doc, "name": f"paths[{k}]"}
            try:
                opts = check_plan_request(sub.robot, p, sub.options, limits)
            except ApiError as e:
                if e.field and e.field.startswith("path"):
                    e.field = f"paths[{k}]" + e.field[4:]
                e.message = f"paths[{k}]: {e.message}"
                raise
            items.append(("plan", {"robot": sub.robot, "path": p, "options": opts}))
        try:
            bid, jobs, created = store().create_batch(items, idempotency_key=idempotency_key)
        except IdempotencyConflict:
            raise _idempotency_conflict() from None
        supervisor().wake()
        return JSONResponse({"id": bid, "jobs": [{"id": j.id, "state": j.state} for j in jobs]}, status_code=202,
                            headers={"Location": f"/v1/batches/{bid}"})

    @app.get("/v1/batches/{batch_id}", tags=["batches"], response_model=BatchStatus,
             responses={404: {"model": ErrorBody}})
    def batch_status(batch_id: str):
        """The batch's jobs; its state is the least advanced of theirs."""
        if len(batch_id) > 64 or not store().batch_exists(batch_id):
            raise ApiError(404, "not_found", f"no batch {batch_id!r}", "id")
        jobs = store().batch_jobs(batch_id)
        counts = {s: sum(j.state == s for j in jobs) for s in STATES}
        st = "running" if counts["running"] or (counts["queued"] and len(jobs) > counts["queued"]) else \
            "queued" if counts["queued"] else "finished"
        return {"id": batch_id, "state": st, "counts": counts, "jobs": [status_of(j) for j in jobs]}

    # ------------------------------------------------------------------ simulations
    @app.post("/v1/simulations", tags=["simulations"], status_code=202, dependencies=[Depends(require_key)],
              response_model=JobAccepted, responses={409: {"model": ErrorBody}, 422: {"model": ErrorBody}})
    def submit_simulation(sub: SimulationSubmission, idempotency_key: str | None = Header(None)):
        """Queue a closed-loop simulation (`stiffplan simulate`) of a plan's trajectory."""
        from dynamics.errors import StiffplanError
        from planner.validate import check_simulation_options
        from service.tasks import resolve_robot
        if (sub.plan_id is None) == (sub.trajectory_csv is None):
            raise ApiError(422, "invalid_input", "give exactly one of plan_id and trajectory_csv", "plan_id")
        try:
            check_simulation_options(sub.controller, sub.disturbance)
            resolve_robot(sub.robot)
        except StiffplanError as e:
            raise _stiffplan_error(e) from None
        if sub.plan_id is not None:
            data = artefact(sub.plan_id, "plan", "trajectory.csv")[1]
        else:
            data = sub.trajectory_csv.encode()
        payload = {"robot": sub.robot, "controller": sub.controller, "disturbance": sub.disturbance,
                   "plan_id": sub.plan_id, "trajectory_b64": base64.b64encode(data).decode()}
        return create("simulation", payload, idempotency_key, "/v1/simulations")

    @app.get("/v1/simulations/{job_id}", tags=["simulations"], response_model=JobStatus,
             responses={404: {"model": ErrorBody}})
    def simulation_status(job_id: str):
        """State and progress; the summary has the keys of `stiffplan simulate --json`."""
        return status_of(get_job(job_id, "simulation"))

    @app.get("/v1/simulations/{job_id}/result", tags=["simulations"],
             responses={404: {"model": ErrorBody}, 409: {"model": ErrorBody}})
    def simulation_result(job_id: str):
        """The validation JSON (tracking, tool error, valve saturation, pressures, pass or fail)."""
        return served(job_id, "simulation", "validation.json")

    @app.delete("/v1/simulations/{job_id}", tags=["simulations"], dependencies=[Depends(require_key)],
                response_model=JobStatus, responses={404: {"model": ErrorBody}, 409: {"model": ErrorBody}})
    async def cancel_simulation(job_id: str):
        return await _cancel(job_id, "simulation")

    # ------------------------------------------------------------------ stiffness maps
    @app.post("/v1/stiffness-maps", tags=["stiffness maps"], status_code=202, dependencies=[Depends(require_key)],
              response_model=JobAccepted, responses={409: {"model": ErrorBody}, 422: {"model": ErrorBody}})
    def submit_map(req: StiffnessMapRequest, idempotency_key: str | None = Header(None)):
        """Queue a stiffness map: the best index over a grid of tool positions with l1 locked at
        the centre's optimum (thesis Fig. 22); split into tasks across the workers."""
        from dynamics.errors import StiffplanError
        from service.maps import job_from_request
        if req.points_per_side ** 2 > limits.max_map_points:
            raise ApiError(422, "too_large", f"points_per_side: {req.points_per_side}^2 points; at most "
                           f"{limits.max_map_points}", "points_per_side")
        try:
            job_from_request(req)  # the map's own checks (service.maps): robot, lock names and values
        except StiffplanError as e:
            raise _stiffplan_error(e) from None
        return create("stiffness_map", req.model_dump(mode="json"), idempotency_key, "/v1/stiffness-maps")

    @app.get("/v1/stiffness-maps/{job_id}", tags=["stiffness maps"], response_model=JobStatus,
             responses={404: {"model": ErrorBody}})
    def map_status(job_id: str):
        return status_of(get_job(job_id, "stiffness_map"))

    @app.get("/v1/stiffness-maps/{job_id}/map.json", tags=["stiffness maps"],
             responses={404: {"model": ErrorBody}, 409: {"model": ErrorBody}})
    def map_json(job_id: str):
        """The grid (x, y in mm), the best index per point (row-major index[i_y][i_x]) and the joints."""
        return served(job_id, "stiffness_map", "map.json")

    @app.get("/v1/stiffness-maps/{job_id}/map.png", tags=["stiffness maps"],
             responses={200: {"content": {"image/png": {}}}, 404: {"model": ErrorBody}})
    def map_png(job_id: str):
        return served(job_id, "stiffness_map", "map.png")

    @app.delete("/v1/stiffness-maps/{job_id}", tags=["stiffness maps"], dependencies=[Depends(require_key)],
                response_model=JobStatus, responses={404: {"model": ErrorBody}, 409: {"model": ErrorBody}})
    async def cancel_map(job_id: str):
        return await _cancel(job_id, "stiffness_map")

    return app
