"""``create_app``: the FastAPI application of the planning service.

Jobs (plans, stiffness maps, batches of plans, simulations) are stored in the job store before
the answer (202 + Location) and run by the executor (service.executors); results are read back
from the store. Errors are JSON ``{"code", "message", "field", "line"}``; a user's mistake is a
4xx (422 names the field or waypoint), never a 500.
"""
from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import APIRouter, Depends, FastAPI
from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute
from fastapi.middleware.cors import CORSMiddleware

from service.api.deps import Executor, require_key, same_site
from service.api.errors import install_handlers
from service.api.body import BodyGuard
from service.api.middleware import HostGuard, RequestId
from service.api.routes import batches, health, maps, page, plans, robots, simulations, stiffness
from service.api.schemas import ErrorBody
from service.config import ServiceConfig
from service.store import JobStore

ExecutorFactory = Callable[[JobStore], Executor]


def default_executor(config: ServiceConfig, backend: Any = None) -> ExecutorFactory:
    """The executor of the settings: a Supervisor over ``backend``, or over the Dask cluster
    (``dask_scheduler``) or the process pool (``workers``)."""

    def make(store: JobStore) -> Executor:
        from service.executors import DaskBackend, ProcessBackend, Supervisor
        be = backend
        if be is None:
            be = DaskBackend(config.dask_scheduler, warm=config.warm) if config.dask_scheduler else \
                ProcessBackend(config.workers, warm=config.warm)
        return Supervisor(store, be)

    return make


def create_app(config: ServiceConfig, backend: Any = None, executor: ExecutorFactory | None = None) -> FastAPI:
    """The FastAPI application; the job store is opened (and migrated) and the executor started
    in its lifespan. ``backend``: a ProcessBackend/DaskBackend to use instead of the config's;
    ``executor``: a factory of the executor from the store (instead of the Supervisor)."""
    make_executor = executor or default_executor(config, backend)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = JobStore(config.db_url)
        ex = make_executor(store)
        ex.start()
        app.state.store, app.state.executor = store, ex
        try:
            yield
        finally:
            ex.stop()
            store.close()

    app = FastAPI(title="stiffplan planning service", version="1.0.0", lifespan=lifespan,
                  dependencies=[Depends(same_site)],
                  description="Stiffness-maximum trajectory planning for the IWR as jobs that survive a restart, "
                              "can be watched and cancelled. With keys configured every /v1 endpoint needs one "
                              "(header X-API-Key or Authorization: Bearer) and a job belongs to the key that "
                              "submitted it (an admin key sees all).")
    app.state.config = config
    # middleware, innermost first: the body (size, time, JSON checks), Host, CORS, request id
    app.add_middleware(BodyGuard, limit=config.limits.max_body_bytes, timeout_s=config.body_timeout_s)
    app.add_middleware(HostGuard, allowed=config.allowed_hosts)
    if config.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=list(config.cors_origins), allow_methods=["*"],
                           allow_headers=["*"], expose_headers=["Location", "X-Request-ID"])
    app.add_middleware(RequestId)
    install_handlers(app)
    table = []
    for r in (page, health, robots, stiffness, plans, batches, simulations, maps):
        document_statuses(r.router)
        app.include_router(r.router)
        table += [(route.path_regex, frozenset(route.methods or ())) for route in r.router.routes
                  if isinstance(route, APIRoute)]
    app.state.methods_by_path = table  # for the Allow header of a 405 (service.api.errors)
    return app


def _needs_key(dep: Dependant) -> bool:
    return dep.call is require_key or any(_needs_key(d) for d in dep.dependencies)


def _has_params(dep: Dependant) -> bool:
    own = dep.path_params or dep.query_params or dep.header_params or dep.body_params
    return bool(own) or any(_has_params(d) for d in dep.dependencies if d.call is not require_key)


def document_statuses(router: APIRouter) -> None:
    """Add to each operation of the OpenAPI document the answers the middleware and the handlers
    give besides the route's own: 400 (Host), 401 (a route taking the key), 403/408/413/415
    (state-changing requests: Origin, body time, body size, Content-Type), 422 (parameters or
    body), 500 (an internal error, without its text). Each is the JSON error body."""
    for route in router.routes:
        if not isinstance(route, APIRoute) or not route.include_in_schema:
            continue
        methods = route.methods or set()
        add = {400: "The Host header does not name this server (or a Content-Length is not a number)."}
        if _needs_key(route.dependant):
            add[401] = "No valid API key (X-API-Key or Authorization: Bearer)."
        if methods & {"POST", "PUT", "PATCH", "DELETE"}:
            add[403] = "The Origin is neither this server's nor a configured one."
            add[408] = "The request body did not arrive in time (serve --body-timeout)."
            add[413] = "The request body is over the limit (serve --max-body)."
        if "POST" in methods:
            add[415] = "The body is neither application/json nor multipart/form-data."
        if _has_params(route.dependant) or methods & {"POST", "PUT", "PATCH"}:
            add[422] = "A parameter or the body is not accepted; the body names the field."
        add[500] = "An internal error (its request id in the message and X-Request-ID; no details)."
        for code, text in add.items():
            route.responses.setdefault(code, {})
            route.responses[code].setdefault("model", ErrorBody)
            route.responses[code].setdefault("description", text)
