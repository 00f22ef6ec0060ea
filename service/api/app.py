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

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware

from service.api.deps import Executor
from service.api.errors import install_handlers
from service.api.body import BodyGuard
from service.api.middleware import RequestGuard, RequestId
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
                  description="Stiffness-maximum trajectory planning for the IWR as jobs that survive a restart, "
                              "can be watched and cancelled. With keys configured every /v1 endpoint needs one "
                              "(header X-API-Key or Authorization: Bearer) and a job belongs to the key that "
                              "submitted it (an admin key sees all).",
                  responses={422: {"model": ErrorBody}, 401: {"model": ErrorBody}, 413: {"model": ErrorBody}})
    app.state.config = config
    # middleware, innermost first: the body (size, time, JSON checks), Host/Origin/Content-Type, CORS, request id
    app.add_middleware(BodyGuard, limit=config.limits.max_body_bytes, timeout_s=config.body_timeout_s)
    app.add_middleware(RequestGuard, allowed=config.allowed_hosts, origins=config.cors_origins)
    if config.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=list(config.cors_origins), allow_methods=["*"],
                           allow_headers=["*"], expose_headers=["Location", "X-Request-ID"])
    app.add_middleware(RequestId)
    install_handlers(app)
    for r in (page, health, robots, stiffness, plans, batches, simulations, maps):
        app.include_router(r.router)
    return app
