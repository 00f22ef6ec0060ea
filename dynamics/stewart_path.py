"""Stewart forward kinematics of a whole sampled trajectory at once (thesis Eq. 37, 40).

:func:`forward_kinematics_path` solves the loop closure (thesis Eq. 37, seed 004)
    l_i = |p + R b_i - a_i|,  i = 1..6,
for the platform pose (R, p) of every sample of a leg-length trajectory (K, 6), vectorised over
all samples, in three steps:

1. coarse: one sample in the middle of each group of ``stride`` consecutive samples is solved,
   by Newton's method (:func:`dynamics.stewart.forward_kinematics_batch`, Jacobian J_x of
   Eq. 40) from the platform's nominal pose when there are few groups, else by this same
   function applied to the coarse samples (a coarser level); J_x^-1 is kept at each coarse pose;
2. fine: every sample starts from its group's coarse pose and takes chord (simplified Newton)
   steps x <- x - G (l(x) - l), the rotation updated on the left (R <- exp([dtheta]x) R, the
   convention of Eq. 39-40), with G the inverse Jacobian interpolated linearly in time between
   the coarse poses (G = G_g + tau (G_g+1 - G_g-1) / 2, tau the offset from the group's middle in
   groups). G then differs from J_x(x)^-1 by O(h^2) (h the group spacing) plus O(|x - x*|), so
   after the first step, whose error is the O(|x* - x_g|^2) curvature of Eq. 37, one or two more
   steps reach 1e-12 m. On the IWR example (groups of 64 samples of 2 ms) the residual after the
   first step is at most 1.5e-8 m on the path and 1e-6 m on the approach and retreat, after the
   second 4e-16 m and 8e-11 m, after the third 1e-13 m. The first step needs no evaluation of
   l(x): at the coarse pose it is the coarse sample's legs;
3. fallback: samples that have not converged after ``maxiter`` chord steps (a jump in the legs
   between samples of one group, a pose far from the coarse one) are solved by Newton's method
   with their own Jacobian from the coarse pose and then, if still needed, from the start pose.

The residual max_i |l_i(R, p) - l_i| [m] of the returned pose is reported for every sample;
nothing that did not converge is hidden (``success`` is False and the residual shows it; a
pose that ran away reports an infinite residual).

ASSUMPTION: Eq. 37 has several solutions (assembly modes). Newton from the nominal pose lands on
the working one everywhere in the stroke-limited workspace of the IWR (checked against
per-sample Newton from the unrotated start in tests/test_hybrid_fk.py), as the block-wise
Newton before this module assumed for its first block; a pose of another mode would still
satisfy Eq. 37, so the residual cannot tell.

Arrays inside are component-first ("columns": R as (9, K) row-major entries, p as (3, K)) so that
every numpy operation runs over the K samples, and the leg lengths come from the expanded loop
closure, a matrix product (see :func:`leg_lengths_cols`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from dynamics.stewart import forward_kinematics, forward_kinematics_batch, kinematic_jacobian, nominal_pose


@dataclass(frozen=True)
class LegGeometry:
    """Constants of the expanded loop closure (see :func:`leg_lengths_cols`): W (6, 15), c (6,)."""

    W: np.ndarray
    c: np.ndarray

    @classmethod
    def of(cls, a: ArrayLike, b: ArrayLike) -> LegGeometry:
        """From the base joints a (6, 3) [m] in X4 and the platform joints b (6, 3) [m] in X5."""
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        W = np.empty((6, 15))
        W[:, 0:3] = -2.0 * a
        W[:, 3:12] = -2.0 * (a[:, :, None] * b[:, None, :]).reshape(6, 9)  # a_ir b_ic at 3 r + c
        W[:, 12:15] = 2.0 * b
        return cls(W=W, c=np.sum(a * a, axis=1) + np.sum(b * b, axis=1))


def leg_lengths_cols(geom: LegGeometry, X: np.ndarray, out: np.ndarray | None = None,
                     tmp: np.ndarray | None = None) -> np.ndarray:
    """Leg lengths (6, m) [m] of platform poses stored as columns of X (15, m).

    X rows 0-2 hold p, rows 3-11 the entries R_rc of R (row-major, at 3 + 3 r + c); rows 12-14 are
    overwritten with u = R^T p. Eq. 37 expanded with |R b_i| = |b_i| (R orthonormal):
        l_i^2 = |p|^2 + |a_i|^2 + |b_i|^2 - 2 a_i.p - 2 a_i^T R b_i + 2 b_i.(R^T p),
    every term but |p|^2 linear in X, so l^2 = W X + c + |p|^2 is one matrix product.
    ``out`` (6, m) and ``tmp`` (m,): optional buffers (no allocation when given).
    """
    m = X.shape[1]
    out = np.empty((6, m)) if out is None else out
    tmp = np.empty(m) if tmp is None else tmp
    p0, p1, p2 = X[0], X[1], X[2]
    for c in range(3):  # u_c = sum_r R_rc p_r
        u = X[12 + c]
        np.multiply(X[3 + c], p0, out=u)
        u += np.multiply(X[6 + c], p1, out=tmp)
        u += np.multiply(X[9 + c], p2, out=tmp)
    np.matmul(geom.W, X, out=out)
    np.multiply(p0, p0, out=tmp)
    out += tmp
    out += np.multiply(p1, p1, out=tmp)
    out += np.multiply(p2, p2, out=tmp)
    out += geom.c[:, None]
    return np.sqrt(out, out=out)


_ROT_WORK = 31  # rows of the scratch buffer of rotate_left_cols


def rotate_left_cols(R9: np.ndarray, w: np.ndarray, work: np.ndarray | None = None,
                     base: np.ndarray | None = None) -> None:
    """R <- exp([w]x) R in place for rotations R9 (9, m) (row-major entries) and rotation vectors
    w (3, m) [rad] in the base frame (Eq. 39-40's left perturbation). Rodrigues:
    exp([w]x) = I + c1 [w]x + c2 (w w^T - |w|^2 I), c1 = sin|w| / |w|, c2 = (1 - cos|w|) / |w|^2,
    as series below |w| = 1e-2 (truncated where the next term is below 1e-17). When every |w| < 1e-7
    (the last chord steps), R + [w]x R: the dropped term is below |w|^2 / 2 < 5e-15 (in R, and
    in R^T R - I). ``work`` (31, m): optional scratch buffer (no allocation when given).
    ``base`` (9, g): when given, the rotations rotated are these, each the same for a group of
    m / g consecutive columns (R9 is then only written: R9 = exp([w]x) base)."""
    m = R9.shape[1]
    work = np.empty((_ROT_WORK, m)) if work is None else work[:, :m]
    w0, w1, w2 = w[0], w[1], w[2]
    th2, c1, c2, d, A, S, B = work[0], work[1], work[2], work[3], work[4], work[5], work[6]
    E, old, T3 = work[7:16], work[16:25], work[25:28]
    np.multiply(w0, w0, out=th2)
    th2 += np.multiply(w1, w1, out=A)
    th2 += np.multiply(w2, w2, out=A)
    big = float(th2.max()) if m else 0.0
    if base is None:  # rows of the rotations before the update, each (3, *shape), and how to view
        np.copyto(old, R9)  # an (m,) row of coefficients against them
        shape: tuple[int, ...] = (m,)
        src = (old[0:3], old[3:6], old[6:9])
    else:
        g = base.shape[1]
        shape = (g, m // g)
        src = (base[0:3, :, None], base[3:6, :, None], base[6:9, :, None])
    T3 = T3.reshape((3,) + shape)

    def row(A: np.ndarray, i: int) -> np.ndarray:
        return A[3 * i:3 * i + 3].reshape((3,) + shape)

    if big < 1e-14:  # R + [w]x R, rows of [w]x R: w1 R2 - w2 R1, w2 R0 - w0 R2, w0 R1 - w1 R0
        O0, O1, O2 = src
        for i, (wa, Ra, wb, Rb) in enumerate(((w1, O2, w2, O1), (w2, O0, w0, O2), (w0, O1, w1, O0))):
            Ri = row(R9, i)
            np.multiply(Ra, wa.reshape(shape), out=Ri)
            Ri -= np.multiply(Rb, wb.reshape(shape), out=T3)
            Ri += src[i]
        return
    if big < 1e-4:  # |w| < 1e-2: c1 = 1 - t/6 + t^2/120 - ..., c2 = 1/2 - t/24 + t^2/720 - ..., t = |w|^2,
        # as many terms as make the first one left out below 1e-17 (times |w| in E)
        n = next(k for k in range(1, 5) if big ** (k + 0.5) / math.factorial(2 * k + 1) < 1e-17)
        for cc, first in ((c1, 1), (c2, 2)):  # Horner: c = sum_k (-t)^k / (2k + first)!
            cc.fill(1.0 / math.factorial(2 * n + first))
            for k in range(n - 1, -1, -1):
                cc *= th2
                np.subtract(1.0 / math.factorial(2 * k + first), cc, out=cc)
    else:
        th = np.sqrt(th2)
        small = th < 1e-8
        ths = np.where(small, 1.0, th)
        c1[:] = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
        c2[:] = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / (ths * ths))
    np.multiply(c2, th2, out=d)
    np.subtract(1.0, d, out=d)  # d = 1 - c2 |w|^2
    # E_kk = d + c2 w_k^2; E_ij = c2 w_i w_j -+ c1 w_k (i, j, k cyclic: - above the diagonal)
    for i, wi in enumerate((w0, w1, w2)):
        np.multiply(c2, wi, out=A)
        np.multiply(A, wi, out=E[4 * i])
        E[4 * i] += d
        for j, wj in ((j, (w0, w1, w2)[j]) for j in range(i + 1, 3)):
            k = 3 - i - j
            np.multiply(A, wj, out=S)
            np.multiply(c1, (w0, w1, w2)[k], out=B)
            sign = 1.0 if (j - i) % 3 == 1 else -1.0  # [w]x_ij = -w_k for (i, j, k) cyclic
            if sign > 0:
                np.subtract(S, B, out=E[3 * i + j])
                np.add(S, B, out=E[3 * j + i])
            else:
                np.add(S, B, out=E[3 * i + j])
                np.subtract(S, B, out=E[3 * j + i])
    for i in range(3):  # row i of E R = sum_k E_ik (row k of R)
        Ri = row(R9, i)
        np.multiply(src[0], E[3 * i].reshape(shape), out=Ri)
        Ri += np.multiply(src[1], E[3 * i + 1].reshape(shape), out=T3)
        Ri += np.multiply(src[2], E[3 * i + 2].reshape(shape), out=T3)


@dataclass(frozen=True)
class StewartPathFKResult:
    """Result of :func:`forward_kinematics_path` (scipy.optimize style).

    success : every sample's residual below tol; message : summary. R_cols (9, K): row-major
    entries of the platform rotations; p_cols (3, K) [m]: positions (of the platform frame of b
    in the base frame of a);
    residual (K,) [m]: max_i |l_i(R, p) - l_i| (inf where not finite). nit : most chord steps of
    a chunk;
    n_coarse : coarse samples (all levels); n_fallback : samples solved by Newton at the end
    (all levels).
    """

    success: bool
    message: str
    R_cols: np.ndarray
    p_cols: np.ndarray
    residual: np.ndarray
    nit: int
    n_coarse: int
    n_fallback: int

    @property
    def R(self) -> np.ndarray:
        """(K, 3, 3) rotations (a view)."""
        return self.R_cols.T.reshape(-1, 3, 3)

    @property
    def p(self) -> np.ndarray:
        """(K, 3) positions [m] (a view)."""
        return self.p_cols.T


def forward_kinematics_path(a: ArrayLike, b: ArrayLike, lengths: ArrayLike, *, R0: ArrayLike | None = None,
                            p0: ArrayLike | None = None, stride: int = 64, tol: float = 1e-12, maxiter: int = 6,
                            full_fraction: float = 0.25, chunk: int = 8192, direct: int = 128,
                            coarse_stride: int = 32) -> StewartPathFKResult:
    """Platform poses (R, p) of the Stewart for leg lengths (K, 6) [m] of consecutive samples
    (thesis Eq. 37; Newton and chord steps with J_x of Eq. 40; see the module docstring).

    a (6, 3): base joints in the base frame; b (6, 3): platform joints in the platform frame. Any
    frames fixed to the base and to the platform will do (the legs' lengths do not depend on
    them; Newton's method is invariant under the change), e.g. a frame further down the serial
    chain and the tool frame, which then gives the tool pose directly.
    R0 (3, 3), p0 (3,) [m]: the pose the coarse Newton starts from (default: the nominal pose,
    unrotated, at the mean leg length of the first sample, :func:`dynamics.stewart.nominal_pose`).

    stride : samples per group sharing one coarse solution. tol [m] : leg-length residual at
    which a sample counts as solved. maxiter : chord steps before the Newton fallback.
    full_fraction : while more than this fraction of a chunk's samples is unsolved, the chord
    step runs over the whole chunk (grouped matrix products), else over the unsolved ones only.
    chunk : samples processed together (cache-sized: 8192 x 15 doubles = 1 MB). direct : up to
    this many groups the coarse samples are solved by Newton from the nominal pose, above by a
    coarser level of this function (with ``coarse_stride`` samples per group).
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    legs = np.atleast_2d(np.asarray(lengths, float))
    K = legs.shape[0]
    if legs.shape != (K, 6):
        raise ValueError(f"lengths must have shape (K, 6), got {legs.shape}")
    if K == 0:
        return StewartPathFKResult(True, "no samples", np.zeros((9, 0)), np.zeros((3, 0)), np.zeros(0), 0, 0, 0)
    stride = max(1, min(int(stride), K))
    geom = LegGeometry.of(a, b)
    ng = -(-K // stride)
    # 1. coarse: the middle sample of each group (the last group's middle may lie past the end:
    # the samples are padded with the last one, so the coarse samples are evenly spaced)
    R0 = np.eye(3) if R0 is None else np.asarray(R0, float)
    p0 = nominal_pose(a, b, float(np.mean(legs[0]))) if p0 is None else np.asarray(p0, float)
    lcoarse = legs[np.minimum(np.arange(ng) * stride + stride // 2, K - 1)]
    if ng > max(direct, stride):
        sub = forward_kinematics_path(a, b, lcoarse, R0=R0, p0=p0, stride=coarse_stride, tol=tol,
                                      maxiter=maxiter, full_fraction=full_fraction, chunk=chunk, direct=direct)
        Rc, pc = np.ascontiguousarray(sub.R), np.ascontiguousarray(sub.p)
        n_coarse, n_sub_fallback = sub.n_coarse + ng, sub.n_fallback
    else:
        Rc, pc, _ = _newton(a, b, lcoarse, np.broadcast_to(R0, (ng, 3, 3)), np.broadcast_to(p0, (ng, 3)), tol)
        n_coarse, n_sub_fallback = ng, 0
    G = _inverse_jacobians(a, b, Rc, pc)  # (ng, 6, 6); NaN where J_x is singular
    GD = np.concatenate([G, _central_difference(G)], axis=1)  # (ng, 12, 6): G_g and dG/dg
    Lc0 = _legs_aos(a, b, Rc, pc)  # (ng, 6): l(x) at the coarse poses
    Rc9, pc3 = np.ascontiguousarray(Rc.reshape(ng, 9).T), np.ascontiguousarray(pc.T)
    # 2. fine: chord steps from the coarse pose of each sample's group, one cache-sized chunk of
    # whole groups at a time (its arrays stay in the processor cache over its steps)
    Xall, res = np.empty((15, ng * stride)), np.empty(K)  # poses as columns (see leg_lengths_cols)
    tau = (np.arange(stride) - stride // 2) / stride  # offset from the group's middle [groups]
    gpc = max(1, chunk // stride)  # groups per chunk
    wk = _Work(gpc * stride, gpc)
    todo_all, nit = [], 0
    for g0 in range(0, ng, gpc):
        g1 = min(g0 + gpc, ng)
        s0, m = g0 * stride, (g1 - g0) * stride
        n_in = min(m, K - s0)  # samples of the chunk inside the data (the rest is padding)
        wk.lc[:, :n_in] = legs[s0:s0 + n_in].T
        wk.lc[:, n_in:m] = legs[-1][:, None]
        todo, it = _chord_chunk(geom, Xall[:, s0:s0 + m], wk, m, Rc9[:, g0:g1], pc3[:, g0:g1], Lc0[g0:g1],
                                GD[g0:g1], tau, tol, maxiter, full_fraction)
        res[s0:s0 + n_in] = wk.res[:n_in]
        todo_all.append(todo[todo < n_in] + s0)
        nit = max(nit, it)
    R_out, p_out = Xall[3:12, :K], Xall[0:3, :K]
    todo = np.concatenate(todo_all)
    # 3. fallback: Newton with each sample's own Jacobian, from the coarse pose, then the start pose
    n_fallback = int(todo.size)
    if n_fallback:
        g = todo // stride
        Rn, pn, rn = _newton(a, b, legs[todo], Rc[g], pc[g], tol)
        bad = ~(rn < tol)
        if np.any(bad):
            nb = int(bad.sum())
            R2, p2, r2 = _newton(a, b, legs[todo[bad]], np.broadcast_to(R0, (nb, 3, 3)),
                                 np.broadcast_to(p0, (nb, 3)), tol)
            better = r2 < rn[bad]
            idx = np.flatnonzero(bad)[better]
            Rn[idx], pn[idx], rn[idx] = R2[better], p2[better], r2[better]
        R_out[:, todo] = Rn.reshape(-1, 9).T
        p_out[:, todo] = pn.T
        res[todo] = rn
    res[~np.isfinite(res)] = np.inf  # a pose that ran away (NaN) counts as unsolved, visibly
    worst = float(np.max(res))
    ok = bool(worst < tol)
    if ok:
        msg = f"converged: {K} samples, residual below {tol:g} m"
    else:
        k = int(np.argmax(res))
        msg = (f"{int(np.sum(~(res < tol)))} of {K} samples did not converge (worst residual {worst:.3g} m at "
               f"sample {k})")
    return StewartPathFKResult(success=ok, message=msg, R_cols=R_out, p_cols=p_out, residual=res, nit=nit,
                               n_coarse=n_coarse, n_fallback=n_fallback + n_sub_fallback)


def _newton(a: np.ndarray, b: np.ndarray, legs: np.ndarray, R0: np.ndarray, p0: np.ndarray,
            tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Newton's method (Eq. 37, 40) for each row of legs (m, 6) from R0 (m, 3, 3), p0 (m, 3):
    batched, or sample by sample when a singular J_x stops the batch (its sample then keeps the
    pose it reached, with its residual). Returns (R, p, residual [m]), residual inf if not finite."""
    try:
        R, p, r = forward_kinematics_batch(a, b, legs, R0, p0, tol=tol, maxiter=50)
    except np.linalg.LinAlgError:
        out = [forward_kinematics(a, b, lk, Rk, pk, tol=tol, maxiter=50) for lk, Rk, pk in zip(legs, R0, p0)]
        R = np.array([o.R for o in out]).reshape(-1, 3, 3)
        p = np.array([o.p for o in out]).reshape(-1, 3)
        r = np.array([o.residual for o in out], float)
    r = np.where(np.isfinite(r), r, np.inf)
    return R, p, r


def _legs_aos(a: np.ndarray, b: np.ndarray, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Leg lengths (m, 6) of poses R (m, 3, 3), p (m, 3) by Eq. 37 directly."""
    r = p[:, None, :] + np.swapaxes(R @ b.T, -1, -2) - a
    return np.sqrt(np.sum(r * r, axis=-1))


def _inverse_jacobians(a: np.ndarray, b: np.ndarray, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """J_x^-1 (m, 6, 6) (Eq. 40) at poses R (m, 3, 3), p (m, 3); NaN where J_x is singular (the
    chord steps of such a group then fail and its samples go to the Newton fallback)."""
    J = kinematic_jacobian(a, b, R, p)
    try:
        return np.linalg.inv(J)
    except np.linalg.LinAlgError:
        G = np.full_like(J, np.nan)
        for k in range(len(J)):
            try:
                G[k] = np.linalg.inv(J[k])
            except np.linalg.LinAlgError:
                pass
        return G


def _central_difference(G: np.ndarray) -> np.ndarray:
    """dG/dg (n, ...) per group: central differences inside, one-sided at the ends, 0 for n = 1."""
    D = np.zeros_like(G)
    if len(G) > 2:
        D[1:-1] = 0.5 * (G[2:] - G[:-2])
    if len(G) > 1:
        D[0], D[-1] = G[1] - G[0], G[-1] - G[-2]
    return D


class _Work:
    """Scratch buffers of the chord steps for chunks of up to m samples (allocated once: the
    allocations of fresh temporaries cost more than the arithmetic at this size)."""

    def __init__(self, m: int, ng: int):
        self.lc = np.empty((6, m))
        self.err = np.empty((6, m))
        self.L = np.empty((6, m))
        self.w = np.empty((3, m))
        self.res = np.empty(m)
        self.tmp = np.empty(m)
        self.ok = np.empty(m, bool)
        self.rot = np.empty((_ROT_WORK, m))
        self.gd = np.empty((ng, 12, m // max(ng, 1)))
        self.eg = np.empty((ng, 6, m // max(ng, 1)))


def _chord_chunk(geom: LegGeometry, X: np.ndarray, wk: _Work, m: int, Rc: np.ndarray, pc: np.ndarray,
                 Lc0: np.ndarray, GD: np.ndarray, tau: np.ndarray, tol: float, maxiter: int,
                 full_fraction: float) -> tuple[np.ndarray, int]:
    """Chord steps x <- x - G (l(x) - l) (Eq. 37, 40) for the m samples of consecutive groups in
    X and the buffers of ``wk``, in place.

    X (15, m): the poses as columns (:func:`leg_lengths_cols`), each group's samples
    starting at its coarse pose, whose legs are Lc0 (groups, 6); wk.lc[:, :m] the legs to reach;
    GD (groups, 12, 6) J_x^-1 at the coarse poses (rows 0-5) and its derivative per group
    (rows 6-11); tau (stride,) the samples' offsets from the middle of their group [groups]
    (G = G_g + tau dG/dg). wk.res[:m] receives the residuals [m]. Returns the indices (in the
    chunk) of the samples still above tol, and the steps taken.
    """
    ng, stride = GD.shape[0], tau.size
    lc, err, L, w, res = wk.lc[:, :m], wk.err[:, :m], wk.L[:, :m], wk.w[:, :m], wk.res[:m]
    tmp, ok, gd, eg = wk.tmp[:m], wk.ok[:m], wk.gd[:ng], wk.eg[:ng]
    # l(x) - l at the start: the coarse poses' legs, no evaluation needed
    np.subtract(Lc0.T[:, :, None], lc.reshape(6, ng, stride), out=err.reshape(6, ng, stride))
    nit = 0
    while True:  # over all samples of the chunk: grouped matrix products
        np.copyto(eg, err.reshape(6, ng, stride).transpose(1, 0, 2))  # (ng, 6, stride), contiguous
        np.matmul(GD, eg, out=gd)  # (ng, 12, stride): G_g e and dG/dg e
        np.multiply(gd[:, 6:], tau, out=eg)
        eg += gd[:, :6]  # dx = (G_g + tau dG/dg) e
        dxT = eg.transpose(1, 0, 2)  # (6, ng, stride)
        np.negative(dxT[3:6], out=w.reshape(3, ng, stride))
        if nit == 0:  # from the coarse poses
            np.subtract(pc[:, :, None], dxT[0:3], out=X[0:3].reshape(3, ng, stride))
            rotate_left_cols(X[3:12], w, wk.rot, base=Rc)
        else:
            X[0:3].reshape(3, ng, stride)[...] -= dxT[0:3]
            rotate_left_cols(X[3:12], w, wk.rot)
        nit += 1
        leg_lengths_cols(geom, X, L, tmp)
        np.subtract(L, lc, out=err)
        np.abs(err, out=L)
        np.max(L, axis=0, out=res)
        np.less(res, tol, out=ok)
        if ok.all():
            return np.zeros(0, int), nit
        todo = np.flatnonzero(~ok)
        if todo.size <= full_fraction * m or nit >= maxiter:
            break
    grp = todo // stride
    while todo.size and nit < maxiter:  # over the unsolved samples only
        Xs, es = X[:, todo], err[:, todo]
        Gs = GD[grp, :6] + tau[todo % stride, None, None] * GD[grp, 6:]
        dxs = np.einsum("mij,jm->im", Gs, es)
        Xs[0:3] -= dxs[0:3]
        rotate_left_cols(Xs[3:12], -dxs[3:6])
        es = leg_lengths_cols(geom, Xs) - lc[:, todo]
        X[:, todo], err[:, todo] = Xs, es
        rs = np.max(np.abs(es), axis=0)
        res[todo] = rs
        keep = ~(rs < tol)
        todo, grp = todo[keep], grp[keep]
        nit += 1
    return todo, nit
