"""Variant of the virtual joint method (thesis section 3.1.2 B, Eq. 9-17; reused in Eq. 23-24,
34-35 and 55).

A virtual joint sits at the end tip of a flexible link (not at its start, as in Gosselin's lumped
model) and carries that link's tip deformation [Delta; Theta] (m, rad). Links are rigid between
virtual joints, so the deformation seen at the structure's tip is a linear map J of the joint
deformations (Eq. 11), and with the virtual-work principle (Eq. 12-14) the tip compliance is
C = J blockdiag(K_k^-1) J^T (Eq. 16), the stiffness K = C^-1 (Eq. 17).
Twists are ordered [translation; rotation], wrenches [force; moment].
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from dynamics.spatial import skew


def transport(r: ArrayLike) -> np.ndarray:
    """6x6 map of a small deformation [Delta; Theta] at a point A to a point A + r (r in m).

    [[I, -[r]x], [0, I]] (thesis Eq. 10 and 24): Delta_B = Delta_A + Theta_A x r, Theta_B =
    Theta_A. For Eq. 24, r is the vector from node 3 of the bearing house to the point m; for
    Eq. 10, r_2 is the vector from the end tip of link 1 to the end tip of link 2.
    """
    J = np.eye(6)
    J[:3, 3:] = -skew(np.asarray(r, dtype=float).reshape(3))
    return J


def _pairs(jacobians: Sequence[ArrayLike], mats: Sequence[ArrayLike], what: str) -> list[tuple[np.ndarray, np.ndarray]]:
    if len(jacobians) != len(mats):
        raise ValueError(f"{len(jacobians)} Jacobians but {len(mats)} {what} matrices")
    out = []
    for k, (Jk, Mk) in enumerate(zip(jacobians, mats)):
        Jk = np.atleast_2d(np.asarray(Jk, dtype=float))
        Mk = np.atleast_2d(np.asarray(Mk, dtype=float))
        nk = Jk.shape[1]
        if Mk.shape != (nk, nk):
            raise ValueError(
                f"virtual joint {k}: Jacobian is {Jk.shape}, so its {what} must be "
                f"{nk}x{nk}, got {Mk.shape}"
            )
        out.append((Jk, Mk))
    if len({Jk.shape[0] for Jk, _ in out}) > 1:
        raise ValueError("all Jacobians must have the same number of rows (the tip twist size)")
    return out


def vjm_compliance(jacobians: Sequence, compliances: Sequence) -> np.ndarray:
    """Tip compliance C = sum_k J_k C_k J_k^T (thesis Eq. 16; also Eq. 34 and 55).

    jacobians: J_k (m x k_k) mapping virtual joint k's deformation (k_k DOFs: 6 for a full
    '2 DOF' joint [Delta; Theta], fewer for a joint with a subset of DOFs, e.g. 2 for the U-joint
    node 6 [dx, dz] or 1 for a hydraulic limb along its axis) to the tip twist (m rows);
    compliances: C_k (k_k x k_k). This equals J blockdiag(C_k) J^T with J = [J_1 ... J_K],
    the block-diagonal form of the thesis (the joints are independent in Eq. 12).
    """
    pairs = _pairs(jacobians, compliances, "compliance")
    C = sum(Jk @ Ck @ Jk.T for Jk, Ck in pairs)
    return 0.5 * (C + C.T)


def vjm_stiffness(jacobians: Sequence, stiffnesses: Sequence) -> np.ndarray:
    """Tip stiffness K = (sum_k J_k K_k^-1 J_k^T)^-1 (thesis Eq. 17; also Eq. 23, 35).

    stiffnesses: K_k (k_k x k_k), each SPD. Both inversions are linear solves. Raises
    numpy.linalg.LinAlgError if the virtual joints do not span the tip twist (C singular: the
    tip then has a rigid mode, infinite compliance is not representable as a stiffness).
    """
    pairs = _pairs(jacobians, stiffnesses, "stiffness")
    comps = [np.linalg.solve(Kk, np.eye(Kk.shape[0])) for _, Kk in pairs]
    C = vjm_compliance([Jk for Jk, _ in pairs], comps)
    K = np.linalg.solve(C, np.eye(C.shape[0]))
    return 0.5 * (K + K.T)
