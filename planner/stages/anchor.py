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
    refined by IPOPT; the better wins. With ``anchor_restarts`` = m the search runs m times (seeds
    seed .. seed + m - 1) and the stiffest refined result wins."""
    t0 = time.perf_counter()
    ka = problem.anchor
    p, R = problem.positions[ka], problem.rotations[ka]
    s = problem.settings
    best_pair = None
    for i in range(max(1, s.anchor_restarts)):
        de = global_search(planner.ev, p, R, problem.lower, problem.upper, seed=s.seed + i, tol=s.anchor_tol)
        if not de.success:
            continue
        an = planner.nlp.solve(de.q, p, R, problem.lower, problem.upper)
        best = an if (an.success and an.index >= de.index) else de
        if best_pair is None or best.index > best_pair[2].index:
            best_pair = (de, an, best)
    if best_pair is None:
        return AnchorResult(False, f"anchor waypoint {ka} unreachable: {de.message}", ka, de, None, de,
                            time.perf_counter() - t0)
    de, an, best = best_pair
    if best is an:
        message = "anchor resolved (the global search refined by IPOPT)"
    elif not an.success:
        # said in the plan's message: the index at the anchor is the unpolished DE point's
        message = f"anchor not refined: IPOPT ended with {an.status}; the global search's point is used"
    else:
        message = (f"anchor not refined: IPOPT ended at a lower index ({an.index:.6g} < {de.index:.6g}); the global "
                   "search's point is used")
    return AnchorResult(True, message, ka, de, an, best, time.perf_counter() - t0)
