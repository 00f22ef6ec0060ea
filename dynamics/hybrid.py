"""Hybrid robot kinematics: tool pose + redundant serial joints -> six leg lengths.

The serial chain (carriage) places the Stewart base frame X4; the tool pose fixes the
end-effector frame X5 through the tool mount; the Stewart's closed-form inverse kinematics
(thesis Eq. 37) then gives the legs. Written once as CasADi expressions
(:func:`hybrid_ik_casadi`, used by the stiffness model and the NLP) and evaluated numerically in
batches by :class:`HybridKinematics`.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from dynamics.batch import Batched
from dynamics.description import RobotDescription
from dynamics.errors import UnreachableError
from dynamics.expr import Expr
from dynamics.kinematics import SerialModel, chain_frame_cols, serial_fk_casadi
from dynamics.spatial import rot_cols, rpy_to_matrix
from dynamics.stewart import nominal_pose
from dynamics.stewart_path import forward_kinematics_path


@dataclass(frozen=True)
class HybridIKExpressions:
    """CasADi expressions of the hybrid IK of one configuration (see :func:`hybrid_ik_casadi`)."""

    R4: Expr
    p4: Expr
    R45: Expr
    p45: Expr
    r: Expr
    L: Expr
    s: Expr
    rb_tool: Expr
    p_tool4: Expr
    axes: list
    origins: list
    RB: Expr


def hybrid_ik_casadi(robot: RobotDescription, q: Expr, p_tool: Expr, R_tool: Expr) -> HybridIKExpressions:
    """CasADi expressions of the hybrid inverse kinematics for one configuration.

    q: serial joints (n x 1); p_tool (3 x 1) [m] and R_tool (3 x 3) tool pose in the global frame.
    Returns, in the base frame X4 unless said otherwise:
      R4, p4        Stewart base pose in the global frame (serial FK)
      R45, p45      end-effector frame X5 relative to X4
      r (3x6), L (6x1), s (3x6)   leg vectors, lengths, unit vectors (Eq. 37)
      rb_tool (3x6) vectors from the tool point to the upper joints (moment arms about the TCP)
      p_tool4 (3x1) tool point in X4
      axes, origins joint axes and origins of the serial joints, global frame
    """
    R4, p4, axes, origins = serial_fk_casadi(robot, q)
    st = robot.stewart
    tool = robot.tool
    R5t = ca.DM(rpy_to_matrix(tool.rpy))
    p5t = ca.DM(np.asarray(tool.origin, float))
    R5 = R_tool @ R5t.T
    p5 = p_tool - R5 @ p5t
    R45 = R4.T @ R5
    p45 = R4.T @ (p5 - p4)
    A = ca.DM(st.a.T)  # 3x6
    B = ca.DM(st.b.T)
    RB = R45 @ B
    r = ca.repmat(p45, 1, 6) + RB - A
    L = ca.sqrt(ca.sum1(r * r)).T
    s = r / ca.repmat(L.T, 3, 1)
    p_tool4 = R4.T @ (p_tool - p4)
    rb_tool = ca.repmat(p45 - p_tool4, 1, 6) + RB
    return HybridIKExpressions(R4=R4, p4=p4, R45=R45, p45=p45, r=r, L=L, s=s, rb_tool=rb_tool,
                               p_tool4=p_tool4, axes=axes, origins=origins, RB=RB)


def stewart_singularity_measure_casadi(ik: HybridIKExpressions, scale: float) -> Expr:
    """det of the Stewart kinematic Jacobian J_x (Eq. 40) with the rotation columns scaled
    by a length ``scale`` [m] so the measure is dimensionless; it vanishes at singularities."""
    s = ik.s
    rows = []
    for i in range(6):
        si = s[:, i]
        rows.append(ca.horzcat(si.T, ca.cross(ik.RB[:, i], si).T / scale))
    return ca.det(ca.vertcat(*rows))


@dataclass(frozen=True)
class IKResult:
    """Batched hybrid IK result; arrays have a leading batch dimension N."""

    legs: np.ndarray  # (N, 6) leg lengths [m]
    stroke_margin: np.ndarray  # (N, 6) distance to the nearer stroke end [m] (< 0: outside)
    reachable: np.ndarray  # (N,) bool: every leg within its stroke
    reasons: list  # (N,) '' or a sentence naming the leg(s)


class HybridKinematics:
    """Numerical hybrid kinematics of a robot description (batched through CasADi)."""

    def __init__(self, robot: RobotDescription):
        self.robot = robot

    @cached_property
    def _ik(self) -> Batched:
        """Batched legs of the hybrid IK (its SX graph built on first use: ~13 ms for the IWR)."""
        n = self.robot.n_serial
        q = ca.SX.sym("q", n)
        pt = ca.SX.sym("p_tool", 3)
        Rv = ca.SX.sym("R_tool", 9)
        ik = hybrid_ik_casadi(self.robot, q, pt, ca.reshape(Rv, 3, 3))
        return Batched(ca.Function("hybrid_ik", [q, pt, Rv], [ik.L]))

    @cached_property
    def serial(self) -> SerialModel:
        """pinocchio model of the serial chain (built, and pinocchio imported, on first use)."""
        from dynamics.kinematics import build_model
        return build_model(self.robot)

    @cached_property
    def leg_range(self) -> tuple[float, float]:
        leg = self.robot.stewart.leg
        return leg.length_min, leg.length_max

    def legs(self, q: ArrayLike, p_tool: ArrayLike, R_tool: ArrayLike) -> np.ndarray:
        """Leg lengths (N, 6) for serial joints q (N, n) and tool poses p (N,3), R (N,3,3)."""
        return self._ik(q, p_tool, rot_cols(R_tool))[0]

    def inverse(self, q: ArrayLike, p_tool: ArrayLike, R_tool: ArrayLike, margin: float = 0.0) -> IKResult:
        """Hybrid IK with stroke checks; ``margin`` [m] is kept clear of both stroke ends."""
        q = np.atleast_2d(np.asarray(q, float))
        L = self.legs(q, p_tool, R_tool)
        lo, hi = self.leg_range
        m = np.minimum(L - lo, hi - L)
        qlo, qhi = self.robot.lower, self.robot.upper
        q_ok = np.all((q >= qlo - 1e-12) & (q <= qhi + 1e-12), axis=1)
        q_ok = np.broadcast_to(q_ok, (len(L),))
        ok = np.all(m >= margin, axis=1) & np.all(np.isfinite(L), axis=1) & q_ok
        reasons = []
        qb = np.broadcast_to(q, (len(L), q.shape[1]))
        for k in range(len(L)):
            if ok[k]:
                reasons.append("")
                continue
            bad = [f"joint {j.name} = {qb[k, i]:.6g} outside [{qlo[i]:.6g}, {qhi[i]:.6g}] (SI)"
                   for i, j in enumerate(self.robot.serial.joints) if not qlo[i] - 1e-12 <= qb[k, i] <= qhi[i] + 1e-12]
            bad += [f"leg {i + 1} length {L[k, i]:.4f} m outside [{lo + margin:.4f}, {hi - margin:.4f}] m"
                    for i in range(6) if not m[k, i] >= margin]
            reasons.append("; ".join(bad))
        return IKResult(legs=L, stroke_margin=m, reachable=ok, reasons=reasons)

    @cached_property
    def _fk_frames(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The Stewart's joints in the frames tool_poses solves in: base joints a_J (6, 3) in the
        last serial joint's frame J (X4 = J placed by the mount (R_m, p_m): a_J = R_m a + p_m),
        platform joints b_T (6, 3) in the tool frame (X5 -> tool by (R_t, p_t): b_T = R_t^T (b - p_t));
        and the nominal platform pose (Eq. 37 at mid stroke, unrotated in X4) in those frames."""
        st, mount, tool = self.robot.stewart, self.robot.serial.stewart_base, self.robot.tool
        Rm, pm = rpy_to_matrix(mount.rpy), np.asarray(mount.origin, float)
        Rt, pt = rpy_to_matrix(tool.rpy), np.asarray(tool.origin, float)
        a_J = st.a @ Rm.T + pm
        b_T = (st.b - pt) @ Rt
        lo, hi = self.leg_range
        p45 = nominal_pose(st.a, st.b, 0.5 * (lo + hi))
        return a_J, b_T, Rm @ Rt, pm + Rm @ (p45 + pt)

    def tool_poses(self, q_full: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Forward kinematics of the hybrid robot along a sampled trajectory: tool positions
        (K, 3) [m], rotations (K, 3, 3) and the leg residual (K,) [m] from full joint vectors
        (K, n + 6) (serial joints, then legs), in time order. The positions and rotations are views
        of component-first arrays (Fortran order along the sample axis).

        The Stewart FK (thesis Eq. 37, 40) of all samples at once
        (:func:`dynamics.stewart_path.forward_kinematics_path`, residual below 1e-12 m wherever it
        converges) solved between the last serial joint's frame J and the tool frame (see
        :attr:`_fk_frames`), so it gives the tool pose in J; the serial FK of all samples at once
        (:func:`dynamics.kinematics.chain_frame_cols`) places J: tool = J (R_Jt, p_Jt).
        """
        q_full = np.atleast_2d(np.asarray(q_full, float))
        n = self.robot.n_serial
        a_J, b_T, R0, p0 = self._fk_frames
        fk = forward_kinematics_path(a_J, b_T, q_full[:, n:], R0=R0, p0=p0)
        K = q_full.shape[0]
        R, p = np.empty((9, K)), np.empty((3, K))
        chain_frame_cols(self.robot, q_full[:, :n], fk.R_cols, fk.p_cols, R, p)
        # (K, 3) and (K, 3, 3) views of the component-first arrays (Fortran-ordered, no copy)
        P, Rt = p.T, R.T.reshape(K, 3, 3)
        return P, Rt, fk.residual

    def check(self, q: ArrayLike, p_tool: ArrayLike, R_tool: ArrayLike, margin: float = 0.0) -> np.ndarray:
        """Leg lengths for one configuration; raises UnreachableError naming the legs."""
        res = self.inverse(np.atleast_2d(q), np.atleast_2d(p_tool), np.asarray(R_tool).reshape(1, 3, 3), margin)
        if not res.reachable[0]:
            raise UnreachableError(f"pose not reachable with joints {np.round(np.atleast_2d(q)[0], 6).tolist()}: "
                                   f"{res.reasons[0]}")
        return res.legs[0]
