"""The carriage's part of a plan's JSON metadata: pieces, relocations, index cost (SI)."""
from __future__ import annotations

from planner.result import PlanResult


def carriage_metadata(result: PlanResult) -> dict | None:
    """JSON-ready record of ``result.carriage`` (None for a plan in one cut without relocation).

    A renderer's output (like the rest of the metadata document), not an interface between modules.
    """
    c = result.carriage
    if c is None:
        return None
    cost = c.index_cost
    return {
        "success": c.success, "message": c.message, "joint": c.joint, "margin_m": c.margin,
        "pieces": [{"first_waypoint": p.first, "last_waypoint": p.last, "position_m": p.position,
                    "interval_m": list(p.interval), "anchor_waypoint": p.anchor, "index_min": p.index_min,
                    "index_mean": p.index_mean} for p in c.pieces],
        "relocations": [{"waypoint": r.waypoint, "from_m": r.position_from, "to_m": r.position_to,
                         "duration_s": r.duration_s, "n_via": r.n_via} for r in c.relocations],
        "index_cost": None if cost is None else {
            "reference": cost.reference, "waypoints": list(cost.waypoints), "planned": list(cost.planned),
            "carriage_free": list(cost.unlocked), "ratio_min": cost.ratio_min, "ratio_mean": cost.ratio_mean},
        "time_s": c.time_s,
    }
