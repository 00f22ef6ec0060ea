"""Request and response models of the API. A job's status is the store's own model,
:class:`service.jobs.Job` (re-exported here as the response of every job endpoint)."""
from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from service.jobs import ErrorBody, Job

__all__ = ["BatchAccepted", "BatchStatus", "BatchSubmission", "ErrorBody", "Job", "JobAccepted", "JobList",
           "PlanSubmission", "SimulationSubmission", "StiffnessRequest"]


class PlanSubmission(BaseModel):
    """A plan request: the robot, the path (exactly what a JSON path file holds) and the CLI's
    plan options by the same names and units (mm, deg, mm/s, ms, %)."""

    model_config = ConfigDict(extra="forbid")
    robot: str | dict[str, Any] = Field("iwr", description="Built-in robot name or a robot description "
                                        "(the TOML content as a JSON object); never a file name.")
    path: dict[str, Any] = Field(..., description="A JSON path file's content (waypoints or segments).")
    options: dict[str, Any] = Field(default_factory=dict, description="`stiffplan plan` options by name.")


class JobAccepted(BaseModel):
    id: str
    state: str


class JobList(BaseModel):
    jobs: list[Job]


class BatchSubmission(BaseModel):
    model_config = ConfigDict(extra="forbid")
    robot: str | dict[str, Any] = "iwr"
    paths: list[dict[str, Any]] = Field(..., min_length=1, description="Path documents, one job each.")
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
