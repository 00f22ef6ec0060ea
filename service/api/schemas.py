"""Request and response models of the API. A job's status is the store's own model,
:class:`service.jobs.Job` (re-exported here as the response of every job endpoint)."""
from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag

from service.jobs import ErrorBody, Job

__all__ = ["BatchAccepted", "BatchStatus", "BatchSubmission", "ErrorBody", "Job", "JobAccepted", "JobList",
           "PlanSubmission", "SimulationSubmission", "StiffnessRequest"]


# ----------------------------------------------------------------------------- the path document
# What a JSON path file holds (docs/formats.md; planner.paths.parse_path_document reads it): the
# model the API validates a request's path with, so that the OpenAPI document describes real
# paths. Units as the file declares them (lengths m or mm, angles rad or deg, feed m/s or mm/s).

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Vector3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class PathUnits(BaseModel):
    model_config = ConfigDict(extra="forbid")
    length: Literal["m", "mm"] | None = None
    angle: Literal["rad", "deg"] | None = None
    feed: Literal["m/s", "mm/s", "m_s", "mm_s"] | None = None


class Pose(BaseModel):
    """A tool pose: position x, y, z (length unit) and roll, pitch, yaw about fixed axes (angle unit)."""

    model_config = ConfigDict(extra="forbid")
    x: Finite
    y: Finite
    z: Finite
    roll: Finite
    pitch: Finite
    yaw: Finite


class Waypoint(Pose):
    feed: Positive | None = Field(None, description="Tool feed to this waypoint (feed unit); all or none.")


class WaypointPath(BaseModel):
    """Waypoints joined by straight moves."""

    model_config = ConfigDict(extra="forbid")
    waypoints: list[Waypoint] = Field(..., min_length=2)
    units: PathUnits | None = None
    description: str | None = None


class LineSegment(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["line"]
    to: Pose


class ArcSegment(BaseModel):
    model_config = ConfigDict(extra="forbid")
    type: Literal["arc"]
    to: Pose
    center: Vector3 = Field(..., description="Centre of the arc (length unit).")
    normal: Vector3 | None = Field(None, description="Normal of the arc's plane (default +z).")
    direction: Literal["ccw", "cw"] | None = None


class SegmentPath(BaseModel):
    """A start pose and line or arc segments, discretised at the plan's spacing."""

    model_config = ConfigDict(extra="forbid")
    start: Pose
    segments: list[Annotated[LineSegment | ArcSegment, Field(discriminator="type")]] = Field(..., min_length=1)
    feed: Positive | None = None
    units: PathUnits | None = None
    description: str | None = None


WAYPOINT_TAG, SEGMENT_TAG = "waypoint path", "segment path"  # never keys of a document (spaces)


def _path_kind(doc: Any) -> str:
    if isinstance(doc, dict):
        return SEGMENT_TAG if "segments" in doc else WAYPOINT_TAG
    return SEGMENT_TAG if hasattr(doc, "segments") else WAYPOINT_TAG


PathDocument = Annotated[Annotated[WaypointPath, Tag(WAYPOINT_TAG)] | Annotated[SegmentPath, Tag(SEGMENT_TAG)],
                         Discriminator(_path_kind)]


class PlanSubmission(BaseModel):
    """A plan request: the robot, the path (exactly what a JSON path file holds) and the CLI's
    plan options by the same names and units (mm, deg, mm/s, ms, %)."""

    model_config = ConfigDict(extra="forbid")
    robot: str | dict[str, Any] = Field("iwr", description="Built-in robot name or a robot description "
                                        "(the TOML content as a JSON object); never a file name.")
    path: PathDocument = Field(..., description="A JSON path file's content (waypoints or segments).")
    options: dict[str, Any] = Field(default_factory=dict, description="`stiffplan plan` options by name.")


class JobAccepted(BaseModel):
    id: str
    state: str


class JobList(BaseModel):
    jobs: list[Job]


class BatchSubmission(BaseModel):
    model_config = ConfigDict(extra="forbid")
    robot: str | dict[str, Any] = "iwr"
    paths: list[PathDocument] = Field(..., min_length=1, description="Path documents, one job each.")
    options: dict[str, Any] = Field(default_factory=dict)


class BatchAccepted(BaseModel):
    id: str
    jobs: list[JobAccepted]


class BatchStatus(BaseModel):
    id: str
    state: str
    counts: dict[str, int]
    jobs: list[Job]


class SimulationSubmission(BaseModel):
    """As `stiffplan simulate`: the trajectory of a succeeded plan of this service (``plan_id``)
    or a trajectory CSV's text (``trajectory_csv``, as `stiffplan plan` writes it)."""

    model_config = ConfigDict(extra="forbid")
    robot: str | dict[str, Any] = "iwr"
    plan_id: str | None = Field(None, max_length=64)
    trajectory_csv: str | None = None
    controller: str = "phase-lag"
    disturbance: str = "none"


class StiffnessRequest(BaseModel):
    """As `stiffplan stiffness`: serial joints (prismatic m, revolute deg), the tool pose
    (x, y, z in m; roll, pitch, yaw in deg) and the tool load in N."""

    model_config = ConfigDict(extra="forbid")
    robot: str | dict[str, Any] = "iwr"
    joints: list[float] = Field(..., min_length=1, max_length=32)
    pose: list[float] = Field(..., min_length=6, max_length=6)
    load: float = Field(5000.0, gt=0, allow_inf_nan=False)
