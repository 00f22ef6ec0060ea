"""A plan as a ROS 2 ``trajectory_msgs/msg/JointTrajectory`` document (YAML).

Built from the trajectory CSV's table (the same rounded numbers the CSV holds, so the machine
joints' positions, velocities and accelerations equal the CSV's columns exactly) at every sample
time of the plan (t_k = k dt, the control period):

- the machine's joints: the serial joints (``l1, l2, a3, a4`` for the IWR) and ``leg1..leg6``,
  from the CSV's ``<joint>_m|rad``, ``..._s`` and ``..._s2`` columns;
- the six virtual platform joints of the URDF export (:mod:`dynamics.urdf`: ``platform_x, _y,
  _z, _roll, _pitch, _yaw``, X5 in the Stewart base frame X4) for visualisation, their positions from
  the CSV's serial joints and tool pose (:func:`dynamics.urdf.platform_joint_values`), their
  velocities and accelerations by second-order central differences of those positions in time
  (numpy.gradient; one-sided second order at the ends), an O(dt^2) approximation.

The YAML is written by hand for the numbers (every value a float with a decimal point, so that
YAML 1.1 and 1.2 readers both take it as a float; non-finite values are refused) and by PyYAML's
safe dumper for the names.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dynamics.description import RobotDescription
from dynamics.spatial import rpy_to_matrix
from dynamics.trajectory_io import TOOL_COLUMNS
from dynamics.urdf import PLATFORM_JOINTS, ROOT_LINK, platform_joint_values

if TYPE_CHECKING:
    import polars as pl

NS_PER_S = 1_000_000_000


@dataclass(frozen=True, eq=False)
class JointTrajectory:
    """The message's content: frame, joint names and the points (SI: m, rad, s).

    t (K,) [s] time from start; positions, velocities, accelerations (K, J) in the order of
    joint_names; n_machine: the first n_machine joints are the machine's, the rest virtual.
    """

    frame_id: str
    joint_names: tuple[str, ...]
    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    n_machine: int


def machine_joint_columns(robot: RobotDescription) -> list[str]:
    """The CSV position columns of the machine's joints (serial joints, then legs): ``l1_m`` .."""
    return [f"{j.name}_{'m' if j.type == 'prismatic' else 'rad'}" for j in robot.serial.joints] + \
        [f"leg{i + 1}_m" for i in range(6)]


def _rates(values: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and second time derivatives of (K, m) samples by central differences (second order;
    zeros for a single sample)."""
    if len(t) < 2:
        return np.zeros_like(values), np.zeros_like(values)
    if len(t) >= 3:
        v = np.asarray(np.gradient(values, t, axis=0, edge_order=2))
        return v, np.asarray(np.gradient(v, t, axis=0, edge_order=2))
    v = np.asarray(np.gradient(values, t, axis=0, edge_order=1))
    return v, np.asarray(np.gradient(v, t, axis=0, edge_order=1))


def joint_trajectory(table: pl.DataFrame, robot: RobotDescription) -> JointTrajectory:
    """The JointTrajectory of a trajectory CSV's table (polars, the CSV's column names) for ``robot``.

    Raises KeyError naming a missing column.
    """
    def col(name: str) -> np.ndarray:
        if name not in table.columns:
            raise KeyError(f"the trajectory table has no column {name!r}")
        return table[name].to_numpy().astype(float)

    pos_cols = machine_joint_columns(robot)
    names = [c.rsplit("_", 1)[0] for c in pos_cols]
    t = col("t_s")
    q = np.column_stack([col(c) for c in pos_cols])
    qd = np.column_stack([col(f"{c}_s") for c in pos_cols])
    qdd = np.column_stack([col(f"{c}_s2") for c in pos_cols])
    pose = np.column_stack([col(c) for c in TOOL_COLUMNS])
    n = robot.n_serial
    plat = platform_joint_values(robot, q[:, :n], pose[:, :3], rpy_to_matrix(pose[:, 3:]))
    pv, pa = _rates(plat, t)
    return JointTrajectory(frame_id=ROOT_LINK, joint_names=tuple(names) + PLATFORM_JOINTS, t=t,
                           positions=np.hstack([q, plat]), velocities=np.hstack([qd, pv]),
                           accelerations=np.hstack([qdd, pa]), n_machine=len(names))


def _float(x: float) -> str:
    """A float as a YAML scalar every reader takes as a float (a decimal point always: 1.0e-05)."""
    if not np.isfinite(x):
        raise ValueError(f"non-finite value {x} in a JointTrajectory")
    s = repr(float(x))
    if "e" in s and "." not in s:
        m, e = s.split("e")
        s = f"{m}.0e{e}"
    return s


def _seq(row: np.ndarray) -> str:
    return "[" + ", ".join(map(_float, row.tolist())) + "]"


def joint_trajectory_yaml(jt: JointTrajectory) -> str:
    """The YAML document of a ``trajectory_msgs/msg/JointTrajectory`` (header with a zero stamp:
    start on receipt; joint_names; points with positions, velocities, accelerations, an empty
    effort and time_from_start {sec, nanosec})."""
    import yaml  # PyYAML: the names are quoted by its safe dumper

    head = yaml.safe_dump({"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": jt.frame_id},
                           "joint_names": list(jt.joint_names)}, sort_keys=False, default_flow_style=False)
    ns = np.rint(np.asarray(jt.t, float) * NS_PER_S).astype(np.int64)
    parts = [head, "points:\n"]
    for k in range(len(ns)):
        sec, nsec = divmod(int(ns[k]), NS_PER_S)
        parts.append(f"- positions: {_seq(jt.positions[k])}\n"
                     f"  velocities: {_seq(jt.velocities[k])}\n"
                     f"  accelerations: {_seq(jt.accelerations[k])}\n"
                     f"  effort: []\n"
                     f"  time_from_start:\n    sec: {sec}\n    nanosec: {nsec}\n")
    if len(ns) == 0:
        parts[-1] = "points: []\n"
    return "".join(parts)
