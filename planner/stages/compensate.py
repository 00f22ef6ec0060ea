"""Stage 3b: deflection compensation (planner.compensation) of the smoothed plan.

The redundancy is planned on the path (stages 1-3: the stiffness-optimal serial joints); this
stage keeps those serial joints and re-solves only the legs (the Stewart platform's inverse
kinematics, exact) at the compensated tool poses, pose_cmd = pose_path - C(q, pose_cmd) w. The
time law and the limit check (stages 4-5) then run on the compensated legs as on any plan, so the
offset trajectory meets the strokes, velocity, acceleration and jerk limits by the same check.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from planner.compensation import CompensationResult, CompensationSpec, compensate_poses
from planner.result import SmoothResult
from planner.stages.problem import PlanProblem
from planner.warm import Planner


def compensate(planner: Planner, problem: PlanProblem, sm: SmoothResult,
               spec: CompensationSpec) -> tuple[CompensationResult, SmoothResult]:
    """(the compensation, the smoothed plan with the compensated legs and their index). Fails
    (success False, the waypoint and leg named) when the fixed point does not converge or a
    compensated leg leaves its stroke (the stage 5 check judges the timed samples too)."""
    from planner.validate import structural_compliance_function
    t0 = time.perf_counter()
    cf = structural_compliance_function(problem.robot)
    res = compensate_poses(lambda q, p, r: cf(q, p, r)[0], sm.q, problem.positions, problem.rotations, spec)
    idx, legs, _, _ = planner.ev(sm.q, res.positions, res.rotations)
    ok, msg = res.success, res.message
    leg = problem.robot.stewart.leg
    out = (legs < leg.length_min) | (legs > leg.length_max) | ~np.isfinite(legs)
    if ok and out.any():
        k, i = (int(v[0]) for v in np.nonzero(out))
        ok = False
        msg = (f"waypoint {k}: the compensated pose needs leg {i + 1} at {legs[k, i]:.6f} m, outside its stroke "
               f"{leg.length_min:.6f}..{leg.length_max:.6f} m")
    res = replace(res, success=ok, message=msg, legs=legs, time_s=time.perf_counter() - t0)
    return res, replace(sm, index=idx, legs=legs)
