"""The carriage's reach: for each waypoint, the interval of carriage positions (the locked joint,
l1 on the IWR) for which the other joints can hold the tool there.

The thesis locks the carriage during a cut because the track's position control is not accurate
enough for machining (Li 2014, section 3.3.2, before Eq. 60). A path longer than the Stewart
platform's reach is then cut into pieces, each planned with the carriage locked, and the carriage
is moved between them (planner.stages.pieces).

The reach at a tool pose (p, R) is the projection on the locked joint of the feasible set
{q : leg_lo <= L(q, p, R) <= leg_hi, det_ratio(q, p, R) >= singularity margin, q in its bounds}
(legs with the stroke margin, the Stewart's Jacobian determinant ratio: the NLP's own constraints,
planner.nlp). Its ends are two small NLPs, min q_j and max q_j subject to these constraints
(IPOPT, exact derivatives of the robot's one symbolic model), continued from waypoint to waypoint
warm-started from the neighbour's extreme configuration. Each end comes with the configuration
that attains it (a certificate, checked numerically).

ASSUMPTION: the reach at a pose is one interval (the feasible set's projection is connected). For
the IWR along the track this holds (the reach is the Stewart's stroke along x, a few tenths of a
metre wide); a piece whose waypoints then fail anyway is reported by the sweep as unreachable.
"""
from __future__ import annotations

import functools
import logging
import time
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from dynamics.batch import Batched
from dynamics.function_keys import model_key
from dynamics.function_source import function_source
from dynamics.solver_status import ipopt_outcome
from dynamics.spatial import rot_cols, rpy_to_matrix
from planner.nlp import SOURCE_PACKAGES

if TYPE_CHECKING:
    from planner.evaluator import ResolutionSettings
    from planner.warm import Planner
    from stiffness.symbolic import SymbolicModel

log = logging.getLogger(__name__)

FEAS_TOL = 1e-7  # m / (-): constraint violation accepted for a certificate (IPOPT's tolerance scale)


@dataclass(frozen=True, eq=False)
class ReachResult:
    """Reach of the locked joint ``joint`` (index) at every waypoint (SI).

    lo, hi : (N,) smallest and largest feasible value (NaN where the waypoint is unreachable for
    every value); q_lo, q_hi : (N, n) the configurations attaining them; reachable : (N,) bool.
    """

    success: bool
    message: str
    joint: int
    lo: np.ndarray
    hi: np.ndarray
    q_lo: np.ndarray
    q_hi: np.ndarray
    reachable: np.ndarray
    n_solves: int
    time_s: float
    solved: np.ndarray | None = None  # (N,) bool: waypoints whose reach NLPs ran (others interpolated)

    @property
    def unreachable(self) -> np.ndarray:
        """Waypoints where the reach NLPs ran and found no feasible carriage position."""
        solved = np.ones(len(self.lo), bool) if self.solved is None else self.solved
        return np.flatnonzero(solved & ~np.isfinite(self.q_lo[:, 0]))




def reach_key(sym: SymbolicModel, settings: ResolutionSettings, joint: int) -> str | None:
    """Key of the reach NLP's compiled library for ``joint``, computed without its graph
    (dynamics.function_keys.model_key): the symbolic model's key, the resolution settings, the
    joint and the planner's source. None: nothing is cached."""
    if sym.key is None:
        return None
    return model_key("nlpsol", "nlp_reach", [sym.key, settings.cache_token(), f"joint={joint}"], SOURCE_PACKAGES)


def _reach_constraints(sym: SymbolicModel) -> ca.SX:
    """The reach NLP's constraints: the legs (6) and the determinant ratio."""
    return ca.vertcat(sym.expr.L, sym.det_ratio)


def _reach_problem(sym: SymbolicModel, joint: int) -> ca.Function:
    """(x = q, p = (p_tool, R_tool, sign)) -> (f = sign q_joint, g): the reach NLP's SX graph."""
    sign = ca.SX.sym("sign")
    q = sym.q
    par = ca.vertcat(sym.p_tool, sym.R_tool, sign)
    return ca.Function("nlp_reach", [q, par], [sign * q[joint], _reach_constraints(sym)], ["x", "p"], ["f", "g"])


class ReachSolver:
    """min / max of one joint subject to the leg strokes and the singularity margin (IPOPT)."""

    def __init__(self, planner: Planner, joint: int):
        sym = planner.symbolic
        ev = planner.ev
        self.planner = planner
        self.joint = joint
        self.n = planner.robot.n_serial
        self._lbg = np.concatenate([np.full(6, ev.leg_lo), [ev.settings.singularity_margin]])
        self._ubg = np.concatenate([np.full(6, ev.leg_hi), [np.inf]])
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-9,
                "ipopt.max_iter": 200, "ipopt.constr_viol_tol": 1e-9,
                "ipopt.hessian_approximation": "limited-memory"}
        # compiled C from the on-disk cache when there (dynamics.function_source), else the SX problem
        cache = function_source()
        key = reach_key(sym, planner.res_settings, joint) if cache.enabled else None
        problem = functools.cache(lambda: _reach_problem(sym, joint))  # on a miss: built once for both solvers
        self._solver = cache.nlpsol_keyed("carriage_reach", "nlp_reach", key, problem, opts)
        # from a neighbour's primal-dual solution (as planner.nlp's warm solver): 2-4 iterations
        wopts = dict(opts)
        wopts.update({"ipopt.mu_init": 1e-7, "ipopt.warm_start_init_point": "yes",
                      "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_mult_bound_push": 1e-9,
                      "ipopt.warm_start_slack_bound_push": 1e-9})
        self._warm = cache.nlpsol_keyed("carriage_reach_warm", "nlp_reach", key, problem, wopts)
        self.nit = 0
        self._g = cache.derived("reach_g", key, lambda: ca.Function("reach_g", sym.inputs, [_reach_constraints(sym)]))
        self._g_batch: Batched | None = None  # _g mapped over configurations (built on first use)

    def violation(self, q: np.ndarray, p: np.ndarray, R: np.ndarray) -> float:
        """Largest constraint violation of q at the pose (legs [m], determinant ratio [-], bounds)."""
        g = np.asarray(self._g(q, p, rot_cols(R)[0])).ravel()
        rob = self.planner.robot
        return float(max(np.max(self._lbg - g), np.max(g - self._ubg), np.max(rob.lower - q), np.max(q - rob.upper),
                         0.0))

    def violations(self, Q: np.ndarray, p: np.ndarray, R: np.ndarray) -> np.ndarray:
        """:meth:`violation` of each row of Q (M, n) at one pose, in one mapped call (M,)."""
        if self._g_batch is None:
            self._g_batch = Batched(self._g)
        Q = np.atleast_2d(np.asarray(Q, float))
        g = self._g_batch(Q, np.asarray(p, float)[None], rot_cols(R)[0][None])[0]
        rob = self.planner.robot
        worst = np.max(np.concatenate([self._lbg - g, g - self._ubg, rob.lower - Q, Q - rob.upper], axis=1), axis=1)
        return np.maximum(worst, 0.0)

    def extreme(self, q0: np.ndarray, p: np.ndarray, R: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                sign: float, warm: tuple | None = None) -> tuple[bool, np.ndarray, tuple]:
        """(success, q, warm): the configuration minimising sign * q_joint from q0 (sign = +1: the
        smallest value); ``warm`` = (lam_g, lam_x) of a neighbour's solve warm-starts IPOPT."""
        args = dict(x0=np.clip(q0, lower, upper), p=np.concatenate([p, rot_cols(R)[0], [sign]]),
                    lbx=lower, ubx=upper, lbg=self._lbg, ubg=self._ubg)
        solver = self._solver
        if warm is not None:
            solver = self._warm
            args.update(lam_g0=warm[0], lam_x0=warm[1])
        res = solver(**args)
        stats = solver.stats()
        converged, _ = ipopt_outcome(stats, "the carriage reach NLP")  # raises on an interrupt or an abort
        q = np.asarray(res["x"]).ravel()
        self.nit += int(stats.get("iter_count", 0))
        ok = converged and self.violation(q, p, R) <= FEAS_TOL
        return ok, q, (np.asarray(res["lam_g"]).ravel(), np.asarray(res["lam_x"]).ravel())


_SOLVERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def reach_solver(planner: Planner, joint: int) -> ReachSolver:
    """The planner's reach solver for a joint (built once per planner: ~0.1 s)."""
    per = _SOLVERS.setdefault(planner, {})
    if joint not in per:
        per[joint] = ReachSolver(planner, joint)
    return per[joint]


def _checked_waypoints(sigma: np.ndarray, stride: float, start: int) -> np.ndarray:
    """Waypoints at most ``stride`` apart in the path parameter (both ends and ``start`` included)."""
    N = len(sigma)
    if stride <= 0 or N <= 2:
        return np.arange(N)
    keep = [0]
    for k in range(1, N):
        if sigma[k] - sigma[keep[-1]] > stride + 1e-12:
            keep.append(k - 1 if k - 1 > keep[-1] else k)
    return np.unique(np.array(keep + [N - 1, start]))


def carriage_reach(planner: Planner, positions: np.ndarray, rotations: np.ndarray, joint: int, lower: np.ndarray,
                   upper: np.ndarray, start: int, q_start: np.ndarray, sigma: np.ndarray | None = None,
                   stride: float = 0.0) -> ReachResult:
    """The reach interval of joint ``joint`` at every waypoint, continued from waypoint ``start``
    (where ``q_start`` is feasible) in both directions, each solve warm-started from the neighbour's
    extreme configuration (and cold from it, then from the other extreme, when that fails).

    With ``stride`` > 0 [m of the path parameter ``sigma``] the two NLPs are solved only at waypoints
    at most that far apart and the ends are interpolated linearly in sigma between them (exact for
    a line at a constant orientation, where the reach moves with the tool; the plan's margin absorbs
    the interpolation elsewhere, and the sweep of each piece checks every waypoint anyway).
    """
    t0 = time.perf_counter()
    solver = reach_solver(planner, joint)
    N = len(positions)
    n = solver.n
    sigma = np.arange(N, dtype=float) if sigma is None else np.asarray(sigma, float)
    checked = _checked_waypoints(sigma, stride, start)
    lo, hi = np.full(N, np.nan), np.full(N, np.nan)
    qlo, qhi = np.full((N, n), np.nan), np.full((N, n), np.nan)
    n_solves = 0
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    i0 = int(np.searchsorted(checked, start))
    for direction in (-1, 1):
        guess = [np.asarray(q_start, float)] * 2  # (smallest, largest) configurations of the neighbour
        warm = [None, None]
        before = None  # (sigma, configurations) of the waypoint solved before the neighbour
        last = None  # (sigma, configurations) of the neighbour
        order = checked[i0::-1] if direction == -1 else checked[i0 + 1:]
        for k in order:
            p, R = positions[k], rotations[k]
            found = [None, None]
            # the warm solve starts from the linear extrapolation of the last two solutions in the
            # path parameter (on a line along the track the extreme configurations translate with
            # the tool: the prediction is then exact and IPOPT needs fewer iterations)
            pred = guess
            if before is not None and last is not None and last[0] != before[0]:
                f = (sigma[k] - last[0]) / (last[0] - before[0])
                pred = [np.clip(a + f * (a - b), lower, upper) for a, b in zip(last[1], before[1])]
            for i, sign in ((0, 1.0), (1, -1.0)):
                for g0, w0 in ((pred[i], warm[i]), (guess[i], None), (guess[1 - i], None)):
                    ok, q, w = solver.extreme(g0, p, R, lower, upper, sign, w0)
                    n_solves += 1
                    if ok:
                        found[i] = q
                        warm[i] = w
                        break
            if found[0] is not None and found[1] is not None:
                qlo[k], qhi[k] = found
                lo[k], hi[k] = found[0][joint], found[1][joint]
                guess = found
                before, last = last, (sigma[k], found)
            else:
                log.info("waypoint %d: no feasible carriage position found", k)
                warm = [None, None]
                before = last = None
    ok_checked = np.isfinite(lo[checked])
    reachable = np.isfinite(lo)
    if len(checked) < N:
        # a waypoint between two solved ones is interpolated when both are reachable
        pos = np.searchsorted(checked, np.arange(N))
        left = checked[np.clip(pos - 1, 0, len(checked) - 1)]
        right = checked[np.clip(pos, 0, len(checked) - 1)]
        between = np.isfinite(lo[left]) & np.isfinite(lo[right])
        fill = ~np.isin(np.arange(N), checked) & between
        good = checked[ok_checked]
        if good.size:
            lo[fill] = np.interp(sigma[fill], sigma[good], lo[good])
            hi[fill] = np.interp(sigma[fill], sigma[good], hi[good])
        reachable = np.isfinite(lo)
    msg = "reach found at every waypoint" if reachable.all() else (
        f"waypoint(s) {', '.join(map(str, checked[~ok_checked][:5]))} unreachable for every carriage position")
    solved = np.isin(np.arange(N), checked)
    return ReachResult(bool(reachable.all()), msg, joint, lo, hi, qlo, qhi, reachable, n_solves,
                       time.perf_counter() - t0, solved)


def exceeds_one_position(planner: Planner, positions: np.ndarray, rotations: np.ndarray, joint: int,
                         lower: np.ndarray, upper: np.ndarray, start: int, q_start: np.ndarray) -> bool:
    """Whether the path is predicted to need more than one carriage position: the locked joint is
    the chain's first joint and prismatic (moving it translates the whole robot along its axis e,
    so on a path at a constant orientation each waypoint's reach is the start's shifted by the
    waypoint's travel along e) and the path's extent along e exceeds the width of the reach at
    waypoint ``start`` (two reach NLPs from ``q_start``, feasible there). A prediction only: the
    plan then solves the reach at every waypoint, which decides (one position or pieces); a path
    predicted to fit is swept with the carriage at the anchor's value first, as before. False when
    the joint is not such a carriage or a reach NLP fails."""
    robot = planner.robot
    jt = robot.serial.joints[joint]
    if joint != 0 or jt.type != "prismatic":
        return False
    e = rpy_to_matrix(np.radians(jt.rpy_deg)) @ np.asarray(jt.axis, float)
    travel = np.asarray(positions, float) @ e
    solver = reach_solver(planner, joint)
    p, R = positions[start], rotations[start]
    ok_lo, q_lo, _ = solver.extreme(q_start, p, R, lower, upper, 1.0)
    ok_hi, q_hi, _ = solver.extreme(q_start, p, R, lower, upper, -1.0)
    if not (ok_lo and ok_hi):
        return False
    return bool(np.ptp(travel) > q_hi[joint] - q_lo[joint])


@dataclass(frozen=True)
class Piece:
    """Waypoints first..last (inclusive) share the carriage interval [lo, hi] (SI)."""

    first: int
    last: int
    lo: float
    hi: float


def cover(lo: np.ndarray, hi: np.ndarray, margin: float) -> tuple[Piece, ...]:
    """The fewest runs of consecutive waypoints that each share a carriage position at least
    ``margin`` inside every waypoint's reach [lo_k, hi_k], consecutive runs sharing their end
    waypoint (the tool stops there while the carriage moves).

    Greedy: extend a run while the intersection of the shrunk intervals is not empty. For
    intervals this is optimal: a sub-run of a feasible run is feasible, so a run that ends
    earlier never lets the remaining runs end later (the exchange argument of interval covering).
    ValueError when a waypoint's reach is narrower than 2 margin or two neighbours share no position.
    """
    a, b = np.asarray(lo, float) + margin, np.asarray(hi, float) - margin
    N = len(a)
    bad = np.flatnonzero(~(a <= b))
    if bad.size:
        k = int(bad[0])
        raise ValueError(f"waypoint {k}: the carriage reach [{lo[k]:.4f}, {hi[k]:.4f}] m is narrower than twice "
                         f"the margin {margin:g} m")
    pieces = []
    i = 0
    while True:
        # the run from i extends while the running intersection [max a, min b] is not empty
        lo_run, hi_run = np.maximum.accumulate(a[i:]), np.minimum.accumulate(b[i:])
        j = i + int(np.argmin(lo_run <= hi_run)) - 1 if not np.all(lo_run <= hi_run) else N - 1
        pieces.append(Piece(i, j, float(lo_run[j - i]), float(hi_run[j - i])))
        if j == N - 1:
            return tuple(pieces)
        if j == i:
            raise ValueError(f"waypoints {i} and {i + 1} share no carriage position (reach [{lo[i]:.4f}, {hi[i]:.4f}] "
                             f"and [{lo[i + 1]:.4f}, {hi[i + 1]:.4f}] m): use a smaller spacing")
        i = j


def balanced_cover(lo: np.ndarray, hi: np.ndarray, margin: float, share: float = 0.9,
                   tol: float = 1e-4) -> tuple[tuple[Piece, ...], float]:
    """The fewest pieces (:func:`cover` at ``margin``), then the largest margin that keeps that
    count (bisection to ``tol`` m): the carriage then stays as far inside every waypoint's reach
    as the count allows -- the Stewart legs furthest from their stroke ends, which is also where
    the IWR is stiffest. The pieces are those of ``margin + share (largest - margin)``, leaving the
    anchor's global search a little room (1 - share) for the carriage position. Returns (pieces,
    margin used)."""
    base = cover(lo, hi, margin)
    m = len(base)
    a, b = margin, margin + 0.5 * float(np.max(np.asarray(hi) - np.asarray(lo)))
    while b - a > tol:
        c = 0.5 * (a + b)
        try:
            ok = len(cover(lo, hi, c)) == m
        except ValueError:
            ok = False
        a, b = (c, b) if ok else (a, c)
    used = margin + share * (a - margin)
    return cover(lo, hi, used), used
