"""Global search of the redundant joints at one tool pose: scipy's differential evolution at the
thesis's settings (thesis section 3.3, Eq. 59-60; publication IV: NP = 40 for 4 variables,
F = 0.8, CR = 0.7, tolerance 1e-5), vectorised objective, seeded."""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from dynamics import interrupt
from planner.evaluator import IndexEvaluator
from planner.pose import Method, PoseResult

if TYPE_CHECKING:
    from planner.nlp import NLPRefiner


def global_search(ev: IndexEvaluator, p_tool: ArrayLike, R_tool: ArrayLike, lower: ArrayLike, upper: ArrayLike,
                  seed: int, popsize: int | None = None,
                  fixed: dict | None = None, tol: float | None = None) -> PoseResult:
    """Differential evolution over the free serial joints (thesis Eq. 59-60).

    ``fixed`` maps joint index -> value for locked joints (the carriage l1 after the anchor).
    Infeasible candidates score 1 + violation [m], worse than any feasible one (-index/scale).
    ``tol`` (default: the settings' thesis value 1e-5) is scipy's relative convergence tolerance
    of the population's objective spread; a search that an NLP polishes needs only the basin.
    """
    s = ev.settings
    n = ev.robot.n_serial
    fixed = fixed or {}
    free = [k for k in range(n) if k not in fixed]
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    scale: list[float | None] = [None]

    def full(xf: np.ndarray) -> np.ndarray:
        X = np.empty((xf.shape[1], n))
        for k, v in fixed.items():
            X[:, k] = v
        X[:, free] = xf.T
        return X

    def objective(xf: np.ndarray) -> np.ndarray:
        X = full(np.atleast_2d(xf) if xf.ndim == 2 else xf[:, None])
        idx, _, viol, _ = ev(X, p_tool, R_tool)
        s0 = scale[0]
        if s0 is None:
            good = idx[(viol == 0) & np.isfinite(idx) & (idx > 0)]
            s0 = scale[0] = float(np.median(good)) if good.size else 1.0
        return np.where((viol == 0) & np.isfinite(idx), -idx / s0, 1.0 + viol)

    nfev0 = ev.nfev
    if not free:  # every joint locked: the one configuration there is (no search space)
        q = full(np.zeros((0, 1)))[0]
        idx, L, viol, _ = ev(q[None], p_tool, R_tool)
        ok = bool(viol[0] == 0 and np.isfinite(idx[0]))
        msg = ("every joint locked: the locked configuration" if ok else
               f"every joint locked and the locked configuration is infeasible (leg stroke violation {viol[0]:.4g} m)")
        return PoseResult(ok, msg, q, float(idx[0]), L[0], Method.DE, nit=0, nfev=ev.nfev - nfev0, status=msg)
    from scipy.optimize import differential_evolution  # lazy: scipy.optimize takes ~0.1 s to import

    res = differential_evolution(
        objective, bounds=list(zip(lo[free], hi[free])), strategy="rand1bin",
        popsize=s.de_popsize if popsize is None else popsize, mutation=s.de_mutation,
        recombination=s.de_recombination, tol=s.de_tol if tol is None else tol, maxiter=s.de_maxiter,
        seed=seed % 2**32,  # derived seeds (seed + waypoint) may pass numpy's legacy range
        polish=False, init="latinhypercube", vectorized=True, updating="deferred", callback=_stop_on_interrupt)
    interrupt.check()  # the callback stopped the search on a signal: no result is taken from it
    q = full(res.x[:, None])[0]
    idx, L, viol, _ = ev(q[None], p_tool, R_tool)
    ok = bool(viol[0] == 0 and np.isfinite(idx[0]))
    msg = res.message if ok else f"no feasible configuration found (leg stroke violation {viol[0]:.4g} m)"
    return PoseResult(ok, msg, q, float(idx[0]), L[0], Method.DE, nit=int(res.nit), nfev=ev.nfev - nfev0,
                      status=str(res.message))


def _stop_on_interrupt(intermediate_result) -> None:
    """scipy's per-generation callback: stop the search once a signal arrived (dynamics.interrupt)."""
    if interrupt.requested():
        raise StopIteration


@dataclass(frozen=True, eq=False)
class GlobalCheck:
    """A plan's per-waypoint index against a global search at sample waypoints (SI index units).

    waypoints (m,): the samples; planned, reference (m,): the plan's index and the best of DE and
    IPOPT from DE's result with the plan's locked joints (the carriage) at the plan's values;
    ratio = planned / reference (NaN where the global search found nothing feasible); q_reference
    (m, n): the configurations of the reference (NaN rows where none)."""

    waypoints: np.ndarray
    planned: np.ndarray
    reference: np.ndarray
    ratio: np.ndarray
    q_reference: np.ndarray
    time_s: float


def index_against_global_search(ev: IndexEvaluator, nlp: NLPRefiner, positions: np.ndarray, rotations: np.ndarray,
                                q: np.ndarray, index: np.ndarray, locked: tuple[int, ...], samples: int,
                                seed: int) -> GlobalCheck:
    """The index of the planned joints ``q`` (N, n) at ``samples`` waypoints spread evenly over
    the path (both ends included) against a global search there (thesis Eq. 59-60 at the thesis's
    settings, seed ``seed + k``) over the free joints' full ranges with the joints ``locked`` fixed
    at the plan's values, refined by IPOPT from its result (planner.nlp); the larger counts."""
    t0 = time.perf_counter()
    N = len(q)
    ks = np.unique(np.round(np.linspace(0, N - 1, min(samples, N))).astype(int))
    lo, hi = ev.robot.lower, ev.robot.upper
    ref = np.full(len(ks), np.nan)
    q_ref = np.full((len(ks), q.shape[1]), np.nan)
    for i, k in enumerate(ks):
        fixed = {j: float(q[k, j]) for j in locked}
        d = global_search(ev, positions[k], rotations[k], lo, hi, seed=seed + int(k), fixed=fixed)
        if not d.success:
            continue
        blo, bhi = lo.copy(), hi.copy()
        for j, v in fixed.items():
            blo[j] = bhi[j] = v
        r = nlp.solve(d.q, positions[k], rotations[k], blo, bhi)
        best = r if r.success and r.index > d.index else d
        ref[i], q_ref[i] = best.index, best.q
    planned = np.asarray(index, float)[ks]
    return GlobalCheck(ks, planned, ref, planned / ref, q_ref, time.perf_counter() - t0)
