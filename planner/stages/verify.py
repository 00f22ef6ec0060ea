"""Stage 5: the library's own check of what goes to the machine (planner.verify).

Every sample of the timed trajectory is checked against the joint ranges and leg strokes, and by
finite differences against the velocity, acceleration and jerk limits; on the path the tool
speed from forward kinematics (serial FK + Newton Stewart FK of the sampled legs) is checked
against the feed. A plan that fails is not written by the use-case layer.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from dynamics.trajectory import ToolPoseSamples
from planner.result import TimingResult
from planner.stages.problem import PlanProblem
from planner.stages.timelaw import path_feed
from planner.verify import VerificationResult, tool_speed, verify_trajectory
from planner.warm import Planner

FK_TOLERANCE = 1e-9  # m: leg-length residual of the FK below which the tool poses are exact enough


def tool_poses(planner: Planner, problem: PlanProblem, timing: TimingResult) -> ToolPoseSamples:
    """Tool poses of every sample by forward kinematics (serial FK + Newton Stewart FK of the
    sampled legs, in time order: dynamics.hybrid.HybridKinematics.tool_poses)."""
    P, R, res = planner.kin.tool_poses(timing.timed().q)
    return ToolPoseSamples(positions=P, rotations=R, residual=res)


def verify(problem: PlanProblem, timing: TimingResult, tool: ToolPoseSamples) -> VerificationResult:
    """Check the timed trajectory (positions, velocity, acceleration, jerk, the tool speed on the
    path against the feed). A forward-kinematics residual above 1 nm fails the check too."""
    limits = problem.robot.limits()
    tr = timing.timed()
    res = verify_trajectory(tr, limits, feed=path_feed(problem),  # the requested feed
                            tool_speed=tool_speed(tool, tr))
    residual = tool.residual if tool.residual is not None else np.zeros(tool.n)
    worst = float(np.max(residual)) if tool.n else 0.0
    if not worst <= FK_TOLERANCE:  # NaN fails too
        k = int(np.nanargmax(np.where(np.isnan(residual), np.inf, residual)))
        seg = int(tr.segment[k])
        kind = tr.segment_kinds[seg].value if seg < len(tr.segment_kinds) else "?"
        res = replace(res, success=False,
                      message=f"the legs do not assemble the platform at sample {k} (t = {tr.t[k]:.3f} s, in the "
                              f"{kind} segment): forward kinematics did not converge (leg residual {worst:.3g} m), "
                              f"so the tool pose and speed cannot be checked; the joint limit check alone: "
                              f"{res.message}")
    return res
