"""Relocation of the carriage between two pieces of a cut: a null-space motion at a fixed tool pose.

The tool stops at the relocation waypoint; the carriage (the locked joint, l1 on the IWR) moves
from the first piece's position to the next piece's while the other serial joints move so that the
tool keeps its pose, the Stewart legs following by inverse kinematics (planner.carriage explains
why the thesis locks the carriage during a cut).

The joint path: the serial joints are a monotone cubic (PCHIP) in a parameter lambda in [0, 1] (the
carriage's fraction of its way) through the stiffest configurations at carriage positions one
sweep step apart (IPOPT continued from the first piece's configuration, the carriage fixed at each),
from the first piece's configuration to the next piece's, and through "via" configurations where a
blend between two of them would leave the feasible set; the legs are the exact inverse kinematics of the tool
pose at every grid point (so the tool pose is held exactly there; between grid points the timed
trajectory interpolates them with the same spline as the serial joints, planner.timing). A via is
the stiffest configuration at the blend's carriage position (IPOPT, planner.nlp, the carriage
fixed), inserted at the first grid point that violates a stroke, a joint bound or the singularity
margin; the path is re-checked until every grid point is feasible.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import PchipInterpolator

from dynamics import interrupt

from planner.carriage import reach_solver
from planner.pose import WarmStart

if TYPE_CHECKING:
    from planner.warm import Planner

MAX_VIAS = 24
FEAS_TOL = 1e-6  # m: as the sweep's own feasibility (the NLP holds the strokes to ~1e-8 m)
# ASSUMPTION: a grid point between two resolved configurations may enter the stroke margin by
# 0.1 mm. The stiffest configurations lie on a stroke limit, and a straight blend between two such
# points 10 mm of carriage apart leaves that curved boundary by ~20 um (measured on the IWR); the
# margin (20 mm on the IWR) exists for such slack, the physical strokes are checked by planner.verify.
CHORD_TOL = 1e-4
RAMP = 5  # continuation steps over which the ends' smoothing offsets fade
INSET = 1e-5  # m | rad kept from the joint bounds by the intermediate configurations


def _predicted(last: WarmStart | None, before: WarmStart | None) -> WarmStart | None:
    """The warm start of the next continuation step: the linear extrapolation of the last two
    primal-dual solutions (the carriage steps are equal), or the last one alone."""
    if last is None or before is None or last.kref != before.kref:
        return last
    return WarmStart(x=2.0 * last.x - before.x, lam_g=2.0 * last.lam_g - before.lam_g,
                     lam_x=2.0 * last.lam_x - before.lam_x, kref=last.kref)


@dataclass(frozen=True, eq=False)
class RelocationPath:
    """The untimed relocation: joint path q (M, n + 6) (serial joints, legs) over the parameter
    sigma (M,) [m, rad mixed: cumulative Euclidean norm of the serial joint steps], at the tool pose
    of waypoint ``waypoint`` (global index); ``n_via`` configurations inserted; success False with
    the reason when a via cannot be found."""

    success: bool
    message: str
    waypoint: int
    position_from: float
    position_to: float
    sigma: np.ndarray | None
    q: np.ndarray | None
    n_via: int
    time_s: float


def relocation_path(planner: Planner, p: np.ndarray, R: np.ndarray, qa: np.ndarray, qb: np.ndarray, joint: int,
                    step: np.ndarray, waypoint: int, lower: np.ndarray, upper: np.ndarray) -> RelocationPath:
    """Null-space path from serial joints qa to qb (both feasible at the pose p, R).

    ``step`` (n,) bounds the change of each serial joint between grid points (a quarter of the
    sweep's per-waypoint bound is used); ``lower``/``upper`` are the serial joint bounds.
    """
    t0 = time.perf_counter()
    n = planner.robot.n_serial
    check = reach_solver(planner, joint)  # its violation(): strokes, singularity margin, bounds
    qa, qb = np.asarray(qa, float)[:n], np.asarray(qb, float)[:n]
    # null-space continuation: the stiffest other joints at carriage positions one sweep step
    # apart, each IPOPT solve warm-started from the previous one (as the sweep, planner.stages.sweep),
    # from the first piece's position to the next piece's (both ends included)
    span = qb[joint] - qa[joint]
    m = max(int(np.ceil(abs(span) / step[joint])), 1)
    prev = prev2 = None
    guess = qa.copy()
    cont = []
    for i in range(0, m + 1):
        # bounds inset by INSET: the timing's cubic spline through a path that hugs a bound would
        # ring across it
        lo, hi = np.array(lower, float) + INSET, np.array(upper, float) - INSET
        warm = None if prev is None else _predicted(prev.warm, None if prev2 is None else prev2.warm)
        if warm is not None and prev2 is not None:
            guess = warm.x[:n].copy()
        lo[joint] = hi[joint] = guess[joint] = qa[joint] + span * i / m
        r = planner.nlp.solve(guess, p, R, lo, hi, warm=warm, exact=False)
        if r.success and check.violation(r.q, p, R) <= FEAS_TOL:
            cont.append((i / m, r.q))
            prev2, prev, guess = prev, r, r.q.copy()
        else:
            prev2 = None
    # The pieces' own configurations are smoothed (planner.stages.smooth), so they differ a little
    # from the stiffest ones: the continuation is shifted by the two differences, each fading out
    # linearly over RAMP continuation steps, so that the path starts and ends exactly at them
    # without a kink (a kink makes the timing's spline ring across a bound the path runs along)
    da = qa - cont[0][1] if cont and cont[0][0] == 0.0 else np.zeros(n)
    db = qb - cont[-1][1] if cont and cont[-1][0] == 1.0 else np.zeros(n)
    keys = [(0.0, qa)]
    inner_lo, inner_hi = np.asarray(lower, float) + INSET, np.asarray(upper, float) - INSET
    for lam_i, q_i in cont:
        if 0.0 < lam_i < 1.0:
            ramp = min(0.5, RAMP / m)
            wa, wb = max(0.0, 1.0 - lam_i / ramp), max(0.0, 1.0 - (1.0 - lam_i) / ramp)
            shifted = np.clip(q_i + wa * da + wb * db, inner_lo, inner_hi)
            shifted[joint] = q_i[joint]
            keys.append((lam_i, shifted))
    keys.append((1.0, qb))
    fine = np.asarray(step, float) / 4.0
    n_via = 0
    while True:
        interrupt.check()  # a cancelled job stops between via configurations (dynamics.interrupt.cancellable)
        lam_k = np.array([k[0] for k in keys])
        q_k = np.array([k[1] for k in keys])
        lam = [np.zeros(1)]
        for i in range(len(keys) - 1):  # grid per key interval: each joint moves <= fine per step
            m = int(max(2, np.ceil(np.max(np.abs(q_k[i + 1] - q_k[i]) / fine))))
            lam.append(np.linspace(lam_k[i], lam_k[i + 1], m + 1)[1:])
        lam = np.concatenate(lam)
        # monotone cubic (PCHIP) through the configurations: smooth, and never beyond two neighbouring
        # configurations (so within the joint bounds)
        Q = PchipInterpolator(lam_k, q_k, axis=0)(lam)
        viol = check.violations(Q, p, R)
        bad = np.flatnonzero(viol > CHORD_TOL)
        if bad.size == 0:
            break
        if n_via >= MAX_VIAS:
            return RelocationPath(False, f"no feasible null-space path after {n_via} via configurations",
                                  waypoint, float(qa[joint]), float(qb[joint]), None, None, n_via,
                                  time.perf_counter() - t0)
        b = int(bad[0])
        lo, hi = np.array(lower, float) + INSET, np.array(upper, float) - INSET
        lo[joint] = hi[joint] = Q[b, joint]
        via = planner.nlp.solve(Q[b], p, R, lo, hi)
        if not via.success or check.violation(via.q, p, R) > FEAS_TOL:
            return RelocationPath(False, f"no feasible configuration with the carriage at {Q[b, joint]:.4f} m "
                                  f"on the way from {qa[joint]:.4f} to {qb[joint]:.4f} m ({via.message})",
                                  waypoint, float(qa[joint]), float(qb[joint]), None, None, n_via,
                                  time.perf_counter() - t0)
        same = [i for i, k in enumerate(keys) if abs(k[0] - lam[b]) < 1e-12]
        if same and 0 < same[0] < len(keys) - 1:
            keys[same[0]] = (keys[same[0]][0], via.q)  # a key itself was infeasible: replace it
        elif same:
            return RelocationPath(False, f"a piece's own configuration is infeasible at the relocation pose "
                                  f"(violation {viol[b]:.3g})", waypoint, float(qa[joint]), float(qb[joint]),
                                  None, None, n_via, time.perf_counter() - t0)
        else:
            keys.append((float(lam[b]), via.q))
            keys.sort(key=lambda k: k[0])
        n_via += 1
    legs = planner.kin.legs(Q, np.broadcast_to(p, (len(Q), 3)), np.broadcast_to(R, (len(Q), 3, 3)))
    steps = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    keep = np.concatenate([[True], steps > 1e-12])  # drop repeated points (a key on the grid)
    Q, legs = Q[keep], legs[keep]
    sigma = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))])
    return RelocationPath(True, f"null-space path of {len(Q)} points, {n_via} via configuration(s)", waypoint,
                          float(qa[joint]), float(qb[joint]), sigma, np.hstack([Q, legs]), n_via,
                          time.perf_counter() - t0)
