"""A finished plan as the front ends hand it on: its summary (the JSON fields of ``plan --json``
and of the service's job result) and :class:`PlanArtefacts`, the result with its rendered files.
Below service.usecases (which makes them) and service.report (which renders them)."""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import BaseModel, ConfigDict

from dynamics.description import RobotDescription
from planner.result import PlanResult

if TYPE_CHECKING:
    import polars as pl

    from planner.validate import ValidationReport


class PlanSummary(BaseModel):
    """The plan's summary: ``stiffplan plan --json`` prints it; the HTTP API returns it."""

    model_config = ConfigDict(frozen=True)

    success: bool
    status: str
    message: str
    robot: str
    robot_sha256: str
    waypoints: int
    index: str
    index_unit: str
    index_min: float
    index_mean: float
    anchor_waypoint: int
    anchor_joints: list[float]
    duration_s: float
    segment_durations_s: list[float]
    segment_kinds: list[str]
    feed_m_s: float
    plan_time_s: float
    n_fallback: int
    seed: int
    locked_joints: list[str]  # held at their anchor value along the cut (--lock, --unlock)
    default_locked_joints: list[str]  # what the robot locks unless told otherwise (the IWR: l1)
    limit_check: str
    # the largest distance [m] of a sampled tool position from the path and its tolerance (planner.fidelity)
    path_deviation_m: float | None = None
    path_tolerance_m: float | None = None
    validation: dict | None = None  # the closed-loop validation's figures (``--validate``)


@dataclass(frozen=True, eq=False)
class PlanArtefacts:
    """A finished plan: the result, its summary and its rendered files."""

    result: PlanResult
    robot: RobotDescription
    summary: PlanSummary
    metadata_json: bytes = field(repr=False)
    validation: ValidationReport | None = field(default=None, repr=False)

    @cached_property
    def trajectory_csv(self) -> bytes:
        """The trajectory CSV's bytes (rendered on first use; a file is better written directly by
        :meth:`write_trajectory_csv`)."""
        from planner.output import trajectory_csv_text
        return trajectory_csv_text(self.result, self.robot).encode()

    def write_trajectory_csv(self, path: Path) -> None:
        """Write the trajectory CSV to ``path`` (planner.output.write_trajectory_csv), the same
        bytes as :attr:`trajectory_csv` without holding them in memory."""
        from planner.output import write_trajectory_csv
        write_trajectory_csv(self.result, self.robot, path)

    def ros2_yaml(self) -> bytes:
        """The trajectory as a ROS 2 JointTrajectory YAML document (planner.ros2), from the same
        rounded table as the CSV."""
        from planner.output import trajectory_frame
        return ros2_yaml(trajectory_frame(self.result, self.robot), self.robot)

    def render_plots(self) -> dict[str, bytes]:
        """PNG plots, name -> bytes (rendered on demand: ~1 s); with a validation, its plots too."""
        from planner.output import render_plots
        plots = render_plots(self.result, self.robot)
        if self.validation is not None:
            from planner.validate import render_validation_plots
            plots.update({f"validation_{name}": png for name, png in render_validation_plots(self.validation).items()})
        return plots


def ros2_yaml(table: pl.DataFrame, robot: RobotDescription) -> bytes:
    """The JointTrajectory YAML (planner.ros2) of a trajectory CSV's table."""
    from planner.ros2 import joint_trajectory, joint_trajectory_yaml
    return joint_trajectory_yaml(joint_trajectory(table, robot)).encode()
