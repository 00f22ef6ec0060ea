"""Stiffness report at one configuration: the matrix, its eigenvalues, the indices and the legs."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from dynamics.description import RobotDescription
from dynamics.hybrid import HybridKinematics
from dynamics.versions import package_versions
from stiffness import indices
from stiffness.model import StiffnessModel


@dataclass(frozen=True)
class StiffnessReport:
    robot: str
    q: np.ndarray  # serial joints [m, rad]
    p_tool: np.ndarray  # [m]
    R_tool: np.ndarray
    K: np.ndarray  # (6,6) at the TCP, global axes
    K_stewart: np.ndarray  # (6,6), serial part rigid
    eigenvalues: np.ndarray  # ascending
    index_min_eig: float
    index_translational: float  # N/m
    deflection_m: float  # under the tool load
    tool_load_n: float
    legs: np.ndarray  # (6,) m
    stroke_margin: np.ndarray  # (6,) m to the nearer stroke end
    k_hy: np.ndarray
    k_joint: np.ndarray
    provenance: dict
    versions: dict

    def to_dict(self) -> dict:
        return {
            "robot": self.robot,
            "joints_si": self.q.tolist(),
            "tool_position_m": self.p_tool.tolist(),
            "K": self.K.tolist(),
            "eigenvalues": self.eigenvalues.tolist(),
            "index_min_eig": self.index_min_eig,
            "index_translational": self.index_translational,
            "deflection_m": self.deflection_m,
            "tool_load_N": self.tool_load_n,
            "leg_lengths_m": self.legs.tolist(),
            "leg_stroke_margins_m": self.stroke_margin.tolist(),
            "leg_stiffness_N_per_m": self.k_hy.tolist(),
            "joint_stiffness": self.k_joint.tolist(),
            "K_stewart": self.K_stewart.tolist(),
            "robot_description": self.provenance,
            "package_versions": self.versions,
        }


def stiffness_report(robot: RobotDescription, q: ArrayLike, p_tool: ArrayLike, R_tool: ArrayLike,
                     tool_load: float = indices.DEFAULT_TOOL_LOAD,
                     model: StiffnessModel | None = None, kin: HybridKinematics | None = None) -> StiffnessReport:
    """Evaluate the model at one configuration; raises UnreachableError (naming the joint or leg)
    when the joints are outside their ranges or a leg leaves its stroke."""
    model = model or StiffnessModel(robot)
    kin = kin or HybridKinematics(robot)
    q = np.asarray(q, float)
    p_tool = np.asarray(p_tool, float)
    R_tool = np.asarray(R_tool, float)
    kin.check(q, p_tool, R_tool)
    res = model.evaluate(q[None], p_tool, R_tool)
    K = res.K[0]
    w = indices.tool_wrench(R_tool, tool_load)
    lo, hi = kin.leg_range
    legs = res.legs[0]
    return StiffnessReport(
        robot=robot.name, q=q, p_tool=p_tool, R_tool=R_tool, K=K, K_stewart=res.K_stewart[0],
        eigenvalues=indices.eigenvalues(K), index_min_eig=float(indices.min_eig(K)),
        index_translational=float(indices.translational(K)), deflection_m=float(indices.deflection(K, w)),
        tool_load_n=tool_load, legs=legs, stroke_margin=np.minimum(legs - lo, hi - legs),
        k_hy=res.k_hy[0], k_joint=res.k_joint[0], provenance=robot.provenance, versions=package_versions())
