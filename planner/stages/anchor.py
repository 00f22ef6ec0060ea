"""Stage 1: the anchor -- a global search over all redundant joints, then the NLP (thesis
section 3.3: DE at the first point, here the anchor; Eq. 59-60)."""
from __future__ import annotations

import time

from planner.global_search import global_search
from planner.result import AnchorResult
from planner.stages.problem import PlanProblem
from planner.warm import Planner


def resolve_anchor(planner: Planner, problem: PlanProblem) -> AnchorResult:
    """DE (seeded with the settings' seed, to the settings' ``anchor_tol``) at the anchor waypoint,
    refined by IPOPT; the better wins."""
    t0 = time.perf_counter()
    ka = problem.anchor
    p, R = problem.positions[ka], problem.rotations[ka]
    de = global_search(planner.ev, p, R, problem.lower, problem.upper, seed=problem.settings.seed,
                       tol=problem.settings.anchor_tol)
    if not de.success:
        return AnchorResult(False, f"anchor waypoint {ka} unreachable: {de.message}", ka, de, None, de,
                            time.perf_counter() - t0)
    an = planner.nlp.solve(de.q, p, R, problem.lower, problem.upper)
    best = an if (an.success and an.index >= de.index) else de
    return AnchorResult(True, "anchor resolved", ka, de, an, best, time.perf_counter() - t0)
