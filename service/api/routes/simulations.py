"""``/v1/simulations``: the closed-loop simulation (`stiffplan simulate`) of a plan's trajectory."""
from __future__ import annotations

import base64

from fastapi import APIRouter, Header
from fastapi.responses import JSONResponse, Response

from service.api import jobs
from service.api.deps import Authorized, Exec, Store
from service.api.errors import ApiError, stiffplan_error
from service.api.schemas import ErrorBody, JobAccepted, SimulationSubmission

router = APIRouter(prefix="/v1/simulations", tags=["simulations"])
_ERR = {"model": ErrorBody}


@router.post("", status_code=202, response_model=JobAccepted, responses={404: _ERR, 409: _ERR, 422: _ERR})
def submit_simulation(sub: SimulationSubmission, caller: Authorized, store: Store, executor: Exec,
                      idempotency_key: str | None = Header(None)) -> JSONResponse:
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
        raise stiffplan_error(e) from None
    if sub.plan_id is not None:
        data = jobs.artefact(store, caller, sub.plan_id, "plan", "trajectory.csv")[1]
    else:
        data = (sub.trajectory_csv or "").encode()
    payload = {"robot": sub.robot, "controller": sub.controller, "disturbance": sub.disturbance,
               "plan_id": sub.plan_id, "trajectory_b64": base64.b64encode(data).decode()}
    return jobs.create(store, executor, caller, "simulation", payload, idempotency_key)



@router.get("/{job_id}/result", responses={404: _ERR, 409: _ERR})
def simulation_result(job_id: str, caller: Authorized, store: Store) -> Response:
    """The validation JSON (tracking, tool error, valve saturation, pressures, pass or fail)."""
    return jobs.served(store, caller, job_id, "simulation", "validation.json")


jobs.add_status_and_cancel(router, "simulation",
                           "State and progress; the summary has the keys of `stiffplan simulate --json`.")
