"""The checks of a plan request before it is queued (service.api.routes.plans and .batches)."""
from __future__ import annotations

import logging
from typing import Any

from service.api.errors import ApiError, stiffplan_error
from service.config import Limits

log = logging.getLogger("stiffplan.service")


def check_plan_request(robot: str | dict[str, Any], path_payload: dict[str, Any], options: dict[str, Any],
                       limits: Limits) -> dict[str, Any]:
    """The cheap checks of a plan request before it is queued (robot, options, the path parsed:
    service.tasks.check_plan_input) and the service's limits on its length and estimated waypoints;
    returns the options as stored. The reach and the discretisation are the worker's (the job fails
    with the same error body). ``force`` cannot lift the service's limits. Raises ApiError."""
    from dynamics.errors import StiffplanError
    from service.tasks import check_plan_input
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
        path, n_est = check_plan_input({"robot": robot, "path": path_payload, "options": check})
    except StiffplanError as e:
        err = stiffplan_error(e)
        from service.usecases import PlanOptions
        if err.field in PlanOptions.model_fields:  # a bare option name: say where it is in the request
            err.field = f"options.{err.field}"
        raise err from None
    except (ValueError, TypeError, KeyError, AttributeError, IndexError, RecursionError) as e:
        # input the library's checks did not name (a bug to fix there), still the user's input: 422;
        # the exception's text goes to the log, not to the client
        log.warning("unnamed input error in a plan request: %r", e)
        raise ApiError(422, "invalid_input", "path or options not understood (the path file or an option has a "
                       "value the planner cannot use)", "path") from None
    length = float(path.s[-1])
    if length > limits.max_path_length_m:
        raise ApiError(422, "too_large", f"path: {length:.4g} m long; at most {limits.max_path_length_m:g} m are "
                       "accepted", "path")
    if n_est > limits.max_waypoints:
        raise ApiError(422, "too_large", f"path: about {n_est} waypoints at the requested spacing; at most "
                       f"{limits.max_waypoints} are accepted (increase options.spacing)", "options.spacing")
    return dict(options)
