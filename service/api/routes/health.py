"""``/healthz`` (the process answers) and ``/readyz`` (the store answers, a worker is warm)."""
from __future__ import annotations

from typing import Any

import logging

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse

from service.api.deps import Exec, Store
from service.api.errors import request_id
from service.api.schemas import ErrorBody
from service.errors import error_dict

router = APIRouter(tags=["health"])
log = logging.getLogger("stiffplan.service")


@router.get("/healthz")
def healthz() -> dict[str, str]:
    """The process answers."""
    return {"status": "ok"}


@router.get("/readyz", responses={503: {"model": ErrorBody}})
def readyz(request: Request, store: Store, executor: Exec) -> Any:
    """The store answers and the executor has a warm worker."""
    try:
        store.ping()
    except Exception as e:  # noqa: BLE001 - any failure of the database: logged, not told
        rid = request_id(request)
        log.warning("readiness: the database does not answer (request %s): %r", rid, e)
        return JSONResponse(error_dict("not_ready", f"the database does not answer (request id {rid})"),
                            status_code=503)
    if not executor.ready():
        return JSONResponse(error_dict("not_ready", "no worker is ready yet"), status_code=503)
    return {"status": "ready", "executor": executor.backend.describe(),
            "queued": store.count("queued"), "running": store.count("running")}
