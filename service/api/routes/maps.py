"""``/v1/stiffness-maps``: the best index over a grid around a point with joints locked (thesis
Fig. 22), split into tasks across the workers (planner/stiffness_map.py)."""
from __future__ import annotations

from fastapi import APIRouter, Header
from fastapi.responses import JSONResponse, Response

from service.api import jobs
from service.api.deps import Authorized, Exec, Settings, Store
from service.api.errors import ApiError, stiffplan_error
from service.api.schemas import ErrorBody, JobAccepted
from service.maps import StiffnessMapRequest

router = APIRouter(prefix="/v1/stiffness-maps", tags=["stiffness maps"])
_ERR = {"model": ErrorBody}


@router.post("", status_code=202, response_model=JobAccepted, responses={409: _ERR, 422: _ERR})
def submit_map(req: StiffnessMapRequest, caller: Authorized, settings: Settings, store: Store, executor: Exec,
               idempotency_key: str | None = Header(None)) -> JSONResponse:
    """Queue a stiffness map: the best index over a grid of tool positions with l1 locked at
    the centre's optimum (thesis Fig. 22); split into tasks across the workers."""
    from dynamics.errors import StiffplanError
    from service.maps import job_from_request
    limits = settings.limits
    if req.points_per_side ** 2 > limits.max_map_points:
        raise ApiError(422, "too_large", f"points_per_side: {req.points_per_side}^2 points; at most "
                       f"{limits.max_map_points}", "points_per_side")
    try:
        job_from_request(req)  # the map's own checks (service.maps): robot, lock names and values
    except StiffplanError as e:
        raise stiffplan_error(e) from None
    return jobs.create(store, executor, caller, "stiffness_map", req.model_dump(mode="json"), idempotency_key)



@router.get("/{job_id}/map.json", responses={404: _ERR, 409: _ERR})
def map_json(job_id: str, caller: Authorized, store: Store) -> Response:
    """The grid (x, y in mm), the best index per point (row-major index[i_y][i_x]) and the joints."""
    return jobs.served(store, caller, job_id, "stiffness_map", "map.json")


@router.get("/{job_id}/map.png", responses={200: {"content": {"image/png": {}}}, 404: _ERR, 409: _ERR})
def map_png(job_id: str, caller: Authorized, store: Store) -> Response:
    """The map as an image."""
    return jobs.served(store, caller, job_id, "stiffness_map", "map.png")


jobs.add_status_and_cancel(router, "stiffness_map",
                           "State and progress of a stiffness map, its summary or error.")
