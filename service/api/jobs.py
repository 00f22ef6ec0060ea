"""Reading, creating and cancelling jobs: what the job routers (plans, simulations, stiffness
maps) share. Each function takes the store (and the executor) it works on."""
from __future__ import annotations

import asyncio
import time
from typing import Any

from fastapi import APIRouter
from fastapi.responses import JSONResponse, Response
from starlette.concurrency import run_in_threadpool

from service.api.deps import Authorized, Caller, Exec, Executor, Store
from service.api.errors import ApiError, idempotency_conflict
from service.jobs import ErrorBody
from service.jobs import RESOURCE, Job
from service.store import IdempotencyConflict, JobStore

CANCEL_WAIT_S = 1.5  # a DELETE waits this long for the job to reach its final state (then 202)


def get_job(store: JobStore, caller: Caller, job_id: str, kind: str) -> Job:
    """The job of this id and kind if the caller may see it (its own or an admin's), else 404
    (another key's job is not found, not forbidden: its existence is not told)."""
    j = store.get(job_id) if len(job_id) <= 64 else None
    if j is None or j.kind != kind or not caller.owns(j.owner):
        raise ApiError(404, "not_found", f"no {kind.replace('_', ' ')} job {job_id!r}", "id")
    return j


def artefact(store: JobStore, caller: Caller, job_id: str, kind: str, name: str) -> tuple[str, bytes]:
    """(media type, bytes) of a succeeded job's artefact; 409 before it has succeeded, 404 without it."""
    j = get_job(store, caller, job_id, kind)
    if j.state != "succeeded":
        raise ApiError(409, "not_ready", f"job {job_id} is {j.state}; results exist once it has succeeded", "id")
    a = store.artefact(job_id, name)
    if a is None:
        raise ApiError(404, "not_found", f"job {job_id} has no {name}", "name")
    return a


RENDER_WAIT_S = 60.0  # [s] how long a request for a plan's plots or report waits for their render


def rendered(store: JobStore, caller: Caller, job_id: str) -> None:
    """A succeeded plan whose plots and report are still being rendered (service.executors.supervisor):
    wait for them, in this thread-pool thread polling the store (the event loop stays free), up to
    :data:`RENDER_WAIT_S`; 409 when they are still pending then, or failed."""
    t_end = time.monotonic() + RENDER_WAIT_S
    j = get_job(store, caller, job_id, "plan")
    while j.state == "succeeded" and j.render_state == "pending" and time.monotonic() < t_end:
        time.sleep(0.1)
        j = get_job(store, caller, job_id, "plan")
    if j.render_state == "pending":
        raise ApiError(409, "not_ready", f"job {job_id}: its plots and report are still being rendered", "id")
    if j.render_state == "failed":
        raise ApiError(409, "render_failed", f"job {job_id}: rendering its plots and report failed", "id")


def served(store: JobStore, caller: Caller, job_id: str, kind: str, name: str) -> Response:
    """A succeeded job's artefact as a response of the media type it was stored with."""
    media, data = artefact(store, caller, job_id, kind, name)
    return Response(data, media_type=media)


def check_idempotency_key(key: str | None) -> None:
    if key is not None and (len(key) > 200 or not key.strip()):
        raise ApiError(422, "invalid_input", "Idempotency-Key: 1..200 characters", "Idempotency-Key")


def create(store: JobStore, executor: Executor, caller: Caller, kind: str, payload: dict[str, Any],
           key: str | None) -> JSONResponse:
    """Store a queued job (or find the one of this Idempotency-Key) and wake the executor: 202
    with ``{"id", "state"}``, ``Location`` and, for a replay, ``Idempotent-Replayed: true``."""
    check_idempotency_key(key)
    try:
        j, created = store.create(kind, payload, idempotency_key=key, owner=caller.key_hash)
    except IdempotencyConflict:
        raise idempotency_conflict() from None
    executor.wake()
    return accepted({"id": j.id, "state": j.state}, f"{RESOURCE[kind]}/{j.id}", created)


def accepted(body: dict[str, Any], location: str, created: bool) -> JSONResponse:
    """202 with ``Location`` and, when an Idempotency-Key found an earlier submission,
    ``Idempotent-Replayed: true``."""
    headers = {"Location": location}
    if not created:
        headers["Idempotent-Replayed"] = "true"
    return JSONResponse(body, status_code=202, headers=headers)


async def cancel(store: JobStore, executor: Executor, caller: Caller, job_id: str, kind: str) -> JSONResponse:
    """Cancel a queued or running job and wait up to CANCEL_WAIT_S for its final state: 200 with
    the final status, 202 if it is still stopping, 409 if it had already finished."""
    j = await run_in_threadpool(get_job, store, caller, job_id, kind)
    if j.final:
        raise ApiError(409, "already_finished", f"job {job_id} is already {j.state}", "id")
    got = await run_in_threadpool(store.request_cancel, job_id)
    j = got or j
    executor.wake()
    t_end = time.monotonic() + CANCEL_WAIT_S
    while not j.final and time.monotonic() < t_end:
        await asyncio.sleep(0.05)
        now: Job | None = await run_in_threadpool(store.get, job_id)
        j = now or j
    return JSONResponse(j.model_dump(mode="json"), status_code=200 if j.final else 202)


def add_status_and_cancel(router: APIRouter, kind: str, status_doc: str) -> None:
    """``GET /{job_id}`` (the job) and ``DELETE /{job_id}`` (cancel it) on a job kind's router."""
    noun = kind.replace("_", " ")
    err = {"model": ErrorBody}

    def status(job_id: str, caller: Authorized, store: Store) -> Job:
        return get_job(store, caller, job_id, kind)

    async def cancel_job(job_id: str, caller: Authorized, store: Store, executor: Exec) -> Response:
        return await cancel(store, executor, caller, job_id, kind)

    router.add_api_route("/{job_id}", status, methods=["GET"], response_model=Job, responses={404: err},
                         name=f"{kind}_status", description=status_doc, summary=f"Status of a {noun} job")
    router.add_api_route("/{job_id}", cancel_job, methods=["DELETE"], response_model=Job,
                         responses={404: err, 409: err}, name=f"cancel_{kind}", summary=f"Cancel a {noun} job",
                         description=f"Cancel a queued or running {noun} (stopped within a second; 200 with the "
                                     "final status, 202 while it is still stopping).")
