"""``/v1/robots``: the built-in robot descriptions and their joint limits."""
from __future__ import annotations

import math
from typing import Any

from fastapi import APIRouter, Depends

from service.api.deps import require_key
from service.api.errors import ApiError
from service.api.schemas import ErrorBody

router = APIRouter(prefix="/v1/robots", tags=["robots"], dependencies=[Depends(require_key)])


@router.get("")
def robots() -> dict[str, Any]:
    """The built-in robot descriptions."""
    from dynamics.description import BUILTIN, load_robot
    out = []
    for name in BUILTIN:
        rb = load_robot(name)
        out.append({"name": name, "joints": rb.full_joint_names, "links": {"self": f"/v1/robots/{name}"}})
    return {"robots": out}


@router.get("/{name}", responses={404: {"model": ErrorBody}})
def robot(name: str) -> dict[str, Any]:
    """A built-in robot description (SI units) and its joint limits."""
    from dynamics.description import BUILTIN, load_robot
    if name not in BUILTIN:
        raise ApiError(404, "not_found", f"no built-in robot {name!r} (built-ins: {', '.join(BUILTIN)})", "name")
    rb = load_robot(name)
    lim = rb.limits()
    return {"name": name, "description": rb.model_dump(mode="json"),
            "limits": {"names": list(lim.names), "lower": lim.lower.tolist(), "upper": lim.upper.tolist(),
                       "velocity": lim.velocity.tolist(), "acceleration": lim.acceleration.tolist(),
                       "jerk": [v if math.isfinite(v) else None for v in lim.jerk.tolist()]}}
