"""``/v1/stiffness``: the stiffness at the tool for given joints and pose, answered at once."""
from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from service.api.deps import Authorized
from service.api.errors import ApiError, stiffplan_error
from service.api.schemas import ErrorBody, StiffnessRequest

router = APIRouter(prefix="/v1/stiffness", tags=["stiffness"])


@router.post("", responses={422: {"model": ErrorBody}})
def stiffness(req: StiffnessRequest, caller: Authorized) -> dict[str, Any]:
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
        raise stiffplan_error(e) from None
