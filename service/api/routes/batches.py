"""``/v1/batches``: many paths, one plan job each, run in parallel across the workers."""
from __future__ import annotations

from fastapi import APIRouter, Header
from fastapi.responses import JSONResponse

from service.api.checks import check_plan_request
from service.api.deps import Authorized, Exec, Settings, Store
from service.api.errors import ApiError, idempotency_conflict
from service.api.jobs import accepted, check_idempotency_key
from service.api.schemas import BatchAccepted, BatchStatus, BatchSubmission, ErrorBody
from service.jobs import STATES
from service.store import IdempotencyConflict

router = APIRouter(prefix="/v1/batches", tags=["batches"])
_ERR = {"model": ErrorBody}


@router.post("", status_code=202, response_model=BatchAccepted, responses={409: _ERR, 422: _ERR})
def submit_batch(sub: BatchSubmission, caller: Authorized, settings: Settings, store: Store, executor: Exec,
                 idempotency_key: str | None = Header(None)) -> JSONResponse:
    """Queue many paths (one plan job each, run in parallel across the workers)."""
    limits = settings.limits
    check_idempotency_key(idempotency_key)
    if len(sub.paths) > limits.max_batch:
        raise ApiError(422, "too_large", f"paths: {len(sub.paths)} paths; at most {limits.max_batch} per batch",
                       "paths")
    items = []
    for k, path in enumerate(sub.paths):
        p = {"document": path.model_dump(mode="json", exclude_unset=True), "name": f"paths[{k}]"}
        try:
            opts = check_plan_request(sub.robot, p, sub.options, limits)
        except ApiError as e:
            if e.field and e.field.startswith("path"):
                e.field = f"paths[{k}]" + e.field[4:]
            e.message = f"paths[{k}]: {e.message}"
            raise
        items.append(("plan", {"robot": sub.robot, "path": p, "options": opts}))
    try:
        bid, jobs, created = store.create_batch(items, idempotency_key=idempotency_key, owner=caller.key_hash)
    except IdempotencyConflict:
        raise idempotency_conflict() from None
    executor.wake()
    return accepted({"id": bid, "jobs": [{"id": j.id, "state": j.state} for j in jobs]}, f"/v1/batches/{bid}",
                    created)


@router.get("/{batch_id}", response_model=BatchStatus, responses={404: _ERR})
def batch_status(batch_id: str, caller: Authorized, store: Store) -> BatchStatus:
    """The batch's jobs; its state is the least advanced of theirs."""
    owner = store.batch_owner(batch_id) if len(batch_id) <= 64 else None
    if owner is None or not caller.owns(owner):
        raise ApiError(404, "not_found", f"no batch {batch_id!r}", "id")
    jobs = store.batch_jobs(batch_id)
    counts = {s: sum(j.state == s for j in jobs) for s in STATES}
    st = "running" if counts["running"] or (counts["queued"] and len(jobs) > counts["queued"]) else \
        "queued" if counts["queued"] else "finished"
    return BatchStatus(id=batch_id, state=st, counts=counts, jobs=jobs)
