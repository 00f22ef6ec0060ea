"""Redundancy resolution: choose the serial joints that make the robot stiffest at a tool pose.

Two solvers over the same model (thesis section 3.3, Eq. 56-60; publication IV), in their own
modules and gathered here:
- :func:`planner.global_search.global_search`: scipy's differential_evolution at the thesis's
  settings, vectorised objective, seeded;
- :class:`planner.nlp.NLPRefiner`: CasADi + IPOPT with exact derivatives through the symbolic
  stiffness model (the epigraph formulation of the least eigenvalue), and its verified Newton
  continuation step between neighbouring waypoints;
both evaluate candidates with :class:`planner.evaluator.IndexEvaluator`.
"""
from planner.evaluator import IndexEvaluator, ResolutionSettings
from planner.global_search import GlobalCheck, global_search, index_against_global_search
from planner.nlp import NLPRefiner
from planner.pose import Method, PoseResult, WarmStart

__all__ = ["IndexEvaluator", "ResolutionSettings", "global_search", "index_against_global_search", "GlobalCheck",
           "NLPRefiner", "Method", "PoseResult", "WarmStart"]
