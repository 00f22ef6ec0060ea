"""The stages of a plan, each a function from frozen inputs to a frozen result.

1. :func:`planner.stages.anchor.resolve_anchor` -- global search + NLP at the anchor waypoint;
2. :func:`planner.stages.sweep.sweep` -- continuation from the anchor to both path ends;
3. :func:`planner.stages.smooth.smooth` -- the smoothing QP within a bounded index loss;
4. :func:`planner.stages.timelaw.time_law` -- path timing and the moves to and from the path;
5. :func:`planner.stages.verify.verify` -- the library's own check of the sampled trajectory.
:func:`planner.plan.plan_path` runs them in this order over a :class:`PlanProblem`.
"""
from planner.stages.problem import PlanProblem, make_problem

__all__ = ["PlanProblem", "make_problem"]
