"""Smoothing of the redundant-joint path: a QP that trades a bounded index loss for smoothness.

Variables: the free serial joints at every waypoint, q_k (k = 0..N-1). The QP (OSQP) is

    minimise   sum_k |S^-1 (q_{k-1} - 2 q_k + q_{k+1})|^2 + sum_k mu_k |S^-1 (q_k - q*_k)|^2
    subject to joint limits, |q_k - q_{k-1}| <= dq_max, and the leg strokes linearised at q*_k,

with q*_k the stiffest joints found waypoint by waypoint and S the joint ranges (so metres and
radians are comparable). The weights mu_k start small (strong smoothing) and are raised (x100)
at each waypoint whose exact index loss (re-evaluated on the full model) exceeds the allowed
fraction or whose exact legs leave their strokes, until every waypoint satisfies both.
As mu_k grows q_k -> q*_k, so the iteration ends with every limit met.
"""
from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
import osqp
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from dynamics.batch import Batched
from dynamics import interrupt
from dynamics.solver_status import osqp_outcome

if TYPE_CHECKING:
    from stiffness.symbolic import SymbolicModel

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SmoothingResult:
    success: bool
    message: str
    q: np.ndarray  # (N, n) smoothed serial joints (locked joints unchanged)
    index_before: np.ndarray  # (N,)
    index_after: np.ndarray  # (N,)
    max_loss: float  # largest relative index loss
    roughness_before: float  # sum of squared scaled second differences
    roughness_after: float
    n_qp: int


def leg_jacobian_function(symbolic: SymbolicModel) -> Batched:
    """Batched (L (6), dL/dq (6 x n)) of the hybrid IK, from the robot's symbolic model."""
    return Batched(symbolic.compiled("legs_jacobian"))


def second_difference(N: int) -> sp.csc_matrix:
    return sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(N - 2, N)).tocsc()


def roughness(q: ArrayLike, scale: ArrayLike) -> float:
    d2 = np.diff(np.asarray(q) / scale, 2, axis=0)
    return float(np.sum(d2 * d2))


MU_PIN = 1e3  # weight above which a waypoint is pinned to its stiffest joints


def solve_qp(P: sp.spmatrix, qv: np.ndarray, A: sp.spmatrix, lo: np.ndarray, hi: np.ndarray,
             eps: float = 1e-7) -> tuple[np.ndarray | None, int, str]:
    """min 1/2 z^T P z + qv^T z  s.t.  lo <= A z <= hi (P sparse positive definite).

    A convex QP whose unconstrained minimiser (one sparse banded solve) satisfies every
    constraint is solved by it; otherwise OSQP solves the constrained problem from there.
    Returns (z or None, 1 if OSQP was needed, status). Any OSQP iterate is returned: the
    caller verifies the result on the exact model.
    """
    z = spla.spsolve(sp.csc_matrix(P), -qv)
    Az = A @ z
    if np.all(Az >= lo - 1e-12) and np.all(Az <= hi + 1e-12):
        return z, 0, "unconstrained minimiser feasible"
    prob = osqp.OSQP()
    prob.setup(P=sp.triu(P).tocsc(), q=qv, A=sp.csc_matrix(A), l=lo, u=hi, verbose=False, eps_abs=eps,
               eps_rel=eps, max_iter=4000, polishing=False)
    prob.warm_start(x=z)
    res = prob.solve(raise_error=False)
    osqp_outcome(res.info.status, "the smoothing QP")  # raises on an interrupt (OSQP catches SIGINT itself)
    if res.x is None or not np.all(np.isfinite(res.x)) or "infeasible" in res.info.status:
        return None, 1, res.info.status
    return res.x, 1, res.info.status


def smooth_path(q_star: ArrayLike, index_star: ArrayLike, free: Iterable[int], lower: ArrayLike, upper: ArrayLike,
                dq_max: ArrayLike, legs_jac: Batched, leg_lo: float | np.ndarray, leg_hi: float | np.ndarray,
                p_tool: np.ndarray, R_cols: np.ndarray,
                evaluate_index: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], max_loss: float = 0.01,
                mu0: float = 1e-10,
                max_rounds: int = 25, floor: np.ndarray | None = None) -> SmoothingResult:
    """Smooth the free joints of q_star (N, n) within ``max_loss`` relative index loss.

    ``evaluate_index(q (N,n)) -> (index (N,), legs (N,6))`` is the exact model;
    ``floor`` (N,) optionally raises the smallest index allowed at each waypoint above
    (1 - max_loss) index_star (the planner passes the index of the frozen anchor joints);
    ``legs_jac`` the batched leg Jacobian; R_cols the tool rotations as (N, 9) column vectors.
    """
    q_star = np.asarray(q_star, float)
    N, n = q_star.shape
    free = list(free)
    m = len(free)
    if N < 3:
        return SmoothingResult(True, "fewer than 3 waypoints: nothing to smooth", q_star, index_star,
                               index_star, 0.0, 0.0, 0.0, 0)
    scale = (np.asarray(upper) - np.asarray(lower))[free]
    Z = q_star[:, free] / scale  # scaled variables, waypoint-major: z[k*m + j]
    L0, JL = legs_jac(q_star, p_tool, R_cols)
    D2 = sp.kron(second_difference(N), sp.eye(m)).tocsc()
    D1 = sp.kron(sp.diags([-1.0, 1.0], [0, 1], shape=(N - 1, N)), sp.eye(m)).tocsc()
    # leg strokes: L0 + JL (q - q*) within [lo, hi]; in scaled variables dq = scale * dz
    blocks = JL[:, :, free] * scale  # (N, 6, m): block-diagonal leg Jacobian, built at once
    kk, ii, jj = np.meshgrid(np.arange(N), np.arange(6), np.arange(m), indexing="ij")
    A_leg = sp.csc_matrix((blocks.ravel(), ((kk * 6 + ii).ravel(), (kk * m + jj).ravel())), shape=(6 * N, m * N))
    z_star = Z.ravel()
    # 1 um inside the (already margin-shrunk) strokes absorbs the linearisation error, but never
    # tighter than q* itself, which must stay feasible (it may sit on the margin)
    leg_lo_v = (np.minimum(leg_lo + 1e-6, L0) - L0).ravel() + A_leg @ z_star
    leg_hi_v = (np.maximum(leg_hi - 1e-6, L0) - L0).ravel() + A_leg @ z_star
    lo_box = np.tile(np.asarray(lower)[free] / scale, N)
    hi_box = np.tile(np.asarray(upper)[free] / scale, N)
    dqs = np.tile(np.asarray(dq_max)[free] / scale, N - 1)
    A = sp.vstack([sp.eye(N * m), D1, A_leg]).tocsc()
    lo = np.concatenate([lo_box, -dqs, leg_lo_v])
    hi = np.concatenate([hi_box, dqs, leg_hi_v])
    mu = np.full(N, mu0)
    lowest = (1.0 - max_loss) * np.asarray(index_star, float)  # smallest index allowed per waypoint
    if floor is not None:
        lowest = np.maximum(lowest, floor)
    pinned = lowest >= np.asarray(index_star, float) * (1.0 - 1e-12)  # no loss allowed there
    r_before = roughness(q_star[:, free], scale)
    P_s = (D2.T @ D2).tocsc()
    n_osqp = 0
    q = q_star.copy()
    idx = np.asarray(index_star, float)
    for rnd in range(1, max_rounds + 1):
        interrupt.check()  # a cancelled job stops between rounds (the unconstrained solve calls no solver)
        Wm = sp.diags(np.repeat(mu, m))
        P = (P_s + Wm).tocsc() * 2.0
        qv = -2.0 * (Wm @ z_star)
        # pinned waypoints keep q* exactly: those that may lose nothing, and those whose weight
        # grew past MU_PIN; they are eliminated from the QP (z = S y + z_pin), not constrained
        pin = np.repeat(pinned, m)
        S = sp.eye(N * m, format="csc")[:, np.flatnonzero(~pin)]
        z_pin = np.where(pin, z_star, 0.0)
        shift = A @ z_pin
        y, used_osqp, status = solve_qp((S.T @ P @ S).tocsc(), S.T @ (P @ z_pin + qv), (A @ S).tocsc(),
                                        lo - shift, hi - shift)
        n_osqp += used_osqp
        if y is None:
            return SmoothingResult(False, f"OSQP: {status}", q_star, index_star, index_star,
                                   0.0, r_before, r_before, rnd)
        z = S @ y + z_pin
        lo_r = np.where(pin, z_star, lo_box)
        hi_r = np.where(pin, z_star, hi_box)
        z = np.clip(z, lo_r, hi_r)
        q = q_star.copy()
        q[:, free] = z.reshape(N, m) * scale
        idx, legs = evaluate_index(q)
        loss = 1.0 - idx / index_star
        bad_leg = np.any((legs < leg_lo - 1e-7) | (legs > leg_hi + 1e-7), axis=1)
        # relative 1e-9 slack: where the floor equals the optimum only q = q* satisfies it exactly
        bad = (idx < lowest - 1e-9 * np.abs(lowest)) | bad_leg | ~np.isfinite(idx)
        if not bad.any():
            return SmoothingResult(True, f"converged after {rnd} QP(s) ({n_osqp} needed OSQP)", q, index_star, idx,
                                   float(max(loss.max(), 0.0)), r_before,
                                   roughness(q[:, free], scale), rnd)
        log.info("smoothing QP %d: %d waypoint(s) lose too much index or leave a stroke; raising their weight",
                 rnd, int(bad.sum()))
        # raise the weight where violated (x100); past MU_PIN the waypoint is pinned to q*
        pinned |= bad & (mu >= MU_PIN)
        mu[bad] = np.minimum(mu[bad] * 100.0, MU_PIN)
    return SmoothingResult(False, f"index loss still above {max_loss:.3g} after {max_rounds} QPs; "
                           "kept the unsmoothed joints", q_star, index_star, index_star, 0.0,
                           r_before, r_before, max_rounds)
