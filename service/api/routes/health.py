"""``/healthz`` (the process answers) and ``/readyz`` (the store answers, a worker is warm)."""
from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from service.api.deps import Exec, Store
from service.api.schemas import ErrorBody
from service.errors import error_dict

router = APIRouter(tags=["health"])


@router.get("/healthz")
def healthz() -> dict[str, str]:
    """The process answers."""
    return {"status": "ok"}


@router.get("/readyz", responses={503: {"model": ErrorBody}})
def readyz(store: Store, executor: Exec) -> Any:
    """The store answers and the executor has a warm worker."""
    try:
        store.ping()
    except Exception as e:  # noqa: BLE001
        return JSONResponse(error_dict("not_ready", f"database: {e}"), status_code=503)
    if not executor.ready():
        return JSONResponse(error_dict("not_ready", "no worker is ready yet"), status_code=503)
    return {"status": "ready", "executor": executor.backend.describe(),
            "queued": store.count("queued"), "running": store.count("running")}
