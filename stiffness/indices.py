"""Stiffness performance indices of a 6x6 Cartesian stiffness matrix (batched numpy).

- ``min_eig``: the thesis's index, the least eigenvalue of K (thesis Eq. 56-58). It mixes
  N/m with N m/rad (its value depends on the length unit), kept for fidelity.
- ``translational``: the least eigenvalue [N/m] of the translational stiffness with the
  rotations free, i.e. the Schur complement K_tt - K_tr K_rr^-1 K_rt (= (C_tt)^-1, the
  inverse of the translational block of the compliance). Dimensionally consistent.
- ``deflection``: the TCP deflection [m] under a given wrench; the planner maximises the
  effective stiffness |f| / |d| [N/m] along it.
All indices are "larger is stiffer" except ``deflection`` itself.
"""
from __future__ import annotations

import numpy as np

INDEX_NAMES = ("min-eig", "translational", "deflection")
DEFAULT_TOOL_LOAD = 5000.0  # N along the tool axis, as in the thesis's numerical example


def eigenvalues(K) -> np.ndarray:
    """Ascending eigenvalues (..., 6) of symmetric K (..., 6, 6) (thesis Eq. 56)."""
    return np.linalg.eigvalsh(K)


def min_eig(K) -> np.ndarray:
    """Least eigenvalue of K (thesis Eq. 57)."""
    return np.linalg.eigvalsh(K)[..., 0]


def translational_stiffness(K) -> np.ndarray:
    """Schur complement K_tt - K_tr K_rr^-1 K_rt (..., 3, 3) [N/m]."""
    K = np.asarray(K, float)
    Ktt, Ktr, Krr = K[..., :3, :3], K[..., :3, 3:], K[..., 3:, 3:]
    return Ktt - Ktr @ np.linalg.solve(Krr, np.swapaxes(Ktr, -1, -2))


def translational(K) -> np.ndarray:
    """Least eigenvalue [N/m] of the translational Schur complement."""
    return np.linalg.eigvalsh(translational_stiffness(K))[..., 0]


def tool_wrench(R_tool, load: float = DEFAULT_TOOL_LOAD) -> np.ndarray:
    """Wrench (..., 6) at the TCP: a force of ``load`` N along the tool axis pressing the tool
    back into the robot (-z of the tool frame, as a workpiece reacts on a pressed tool;
    thesis section 3.2.3), no moment. The model is linear, so only the sign depends on this."""
    R = np.asarray(R_tool, float)
    w = np.zeros(R.shape[:-2] + (6,))
    w[..., :3] = -load * R[..., :, 2]
    return w


def deflection(K, wrench) -> np.ndarray:
    """TCP translational deflection |d| [m] under the wrench: [d; theta] = K^-1 w."""
    u = np.linalg.solve(K, np.asarray(wrench, float)[..., None])[..., 0]
    return np.linalg.norm(u[..., :3], axis=-1)


def deflection_index(K, wrench) -> np.ndarray:
    """Effective stiffness along the load, |f| / |d| [N/m] (larger is stiffer)."""
    f = np.linalg.norm(np.asarray(wrench, float)[..., :3], axis=-1)
    return f / deflection(K, wrench)


def index_value(name: str, K, wrench=None) -> np.ndarray:
    """Dispatch by index name (one of INDEX_NAMES)."""
    if name == "min-eig":
        return min_eig(K)
    if name == "translational":
        return translational(K)
    if name == "deflection":
        if wrench is None:
            raise ValueError("the deflection index needs a wrench")
        return deflection_index(K, wrench)
    raise ValueError(f"unknown index {name!r}; allowed: {', '.join(INDEX_NAMES)}")
