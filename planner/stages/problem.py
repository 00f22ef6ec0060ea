"""The frozen description of one planning problem: waypoints, bounds, locked joints, anchor."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynamics.description import RobotDescription
from dynamics.errors import InputError
from planner.paths import ToolPath
from planner.settings import PlanSettings


@dataclass(frozen=True, eq=False)
class PlanProblem:
    """Everything the stages share about one plan (SI; arrays are not modified by any stage)."""

    robot: RobotDescription
    settings: PlanSettings
    path: ToolPath  # discretised waypoints
    lower: np.ndarray  # (n,) serial joint bounds
    upper: np.ndarray
    locked: tuple[int, ...]  # indices of the joints locked at their anchor value along the cut
    free: tuple[int, ...]
    step: np.ndarray  # (n,) largest change of each joint between neighbouring waypoints
    anchor: int  # waypoint of the global search

    @property
    def n_waypoints(self) -> int:
        return self.path.n

    @property
    def positions(self) -> np.ndarray:
        return self.path.positions

    @property
    def rotations(self) -> np.ndarray:
        return self.path.rotations


def make_problem(path: ToolPath, robot: RobotDescription, s: PlanSettings) -> PlanProblem:
    """Check the settings against the robot and the path; InputError names the setting."""
    names = robot.joint_names
    for name in s.locked:
        if name not in names:
            raise InputError(f"locked joint {name!r} is not a joint of {robot.name} ({', '.join(names)})",
                             field="locked")
    locked = tuple(names.index(nm) for nm in s.locked)
    n = robot.n_serial
    N = path.n
    ka = N // 2 if s.anchor is None else int(s.anchor)
    if not 0 <= ka < N:
        raise InputError(f"anchor waypoint {ka} outside the path's waypoints 0..{N - 1}", field="anchor")
    step = np.array([s.step_prismatic if j.type == "prismatic" else s.step_revolute for j in robot.serial.joints])
    return PlanProblem(robot=robot, settings=s, path=path, lower=robot.lower, upper=robot.upper, locked=locked,
                       free=tuple(k for k in range(n) if k not in locked), step=step, anchor=ka)
