"""Stiffness constants of a Stewart-platform foot: bearing house + U-shape joint (thesis 3.2.1 A).

Frames (fixed for stiffplan; ``ujoint_frame`` is the one definition of frame u in X4):
- Bearing-house frame b: origin at the virtual point m on the U-joint shaft centreline; y_b is
  the shaft axis (rotation about y_b is the free U-joint rotation); the bearing house is an arch
  ground-1-2-3-4-5-ground of 6 elements in the x_b-z_b plane (thesis Fig. 11 (i)). Node 3 (the
  apex, where the shaft bears) is at -r_m, r_m being the vector from node 3 to m (Eq. 24).
- U-joint frame u: origin at its node 1 (coincident with m). x_u is the shaft axis (x_u = y_b):
  the thesis names the U-joint's reference frame X_1^u Y_1^u Z_1^u after element 1, which is the
  shaft (publication V: "the beam 1 (U-joint shaft)"), as it names X_1^b after element 1 of the
  bearing house ("X_i^b are the local reference frames ... of which X_1^b is chosen as the
  global reference frame"), and an element's local x runs along the element. The cross centre,
  node 6, lies on the shaft axis at h_u along +x_u (a Cardan joint: the shaft axis and the cross
  pin intersect there), the fork lies in the x_u-y_u plane with the cross pin along y_u, and the
  leg, being normal to the pin, lies in the x_u-z_u plane: z_u is the leg direction's component
  normal to the shaft. This is the plane "crossing the line O_1^u O_6^u and perpendicular to the
  U-joint plane" in which publications II and V confine the force on node 6, hence the kept DOFs
  [dx, dz] of Eq. 29, and frame u turns about the shaft with the leg (the configuration
  dependence of the foot). Element 1 (the shaft stub) clamps node 1 to ground on the -x_u axis;
  elements 2..7 form the fork 1-2, 1-3, 2-4, 3-5, 4-6, 5-6 (Eq. 28).
  ASSUMPTION (the figures are missing from the seed): this axis naming is inferred from the text
  as above; it also gives Table 6's ordering (k_x, along the shaft, stiffer than k_z, out of the
  fork plane), which a fork loaded through a cross pin shows whenever the pin's bending dominates.

Node numbers in the thesis are 1-based; in a ``BeamFrameSpec`` they are 0-based, so thesis node 3
of the bearing house is index 2, U-joint nodes 1 and 6 are indices 0 and 5 (the defaults below).

Default design: stiffness/foot_iwr_snippet.toml (tables [bearing_house] and [ujoint]), an
assumed steel foot for a ~50 mm bore water-hydraulic leg (every dimension there is an
assumption, see its comments). Its arch is symmetric about the x_b axis, apex on -x_b, feet on a
mounting face at x_b = +60 mm, so x_b points from the bore centre towards the mounting face:
derived from Table 5, whose only coupling is dy-thz (negative); an arch symmetric about z_b
would couple dy-thx instead. Result: k_m diag [3.85e8 N/m, 3.00e8 N/m, 7.18e5, 3.45e5 N m/rad],
k_m[dy, thz] = -1.68e6 N/rad; k_u = diag(2.23e8, 1.22e8) N/m (Table 6: 2.50e8, 1.39e8);
h_u = 45 mm; r_m = (40, 0, 0) mm.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from collections.abc import Sequence
from pathlib import Path

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from dynamics.expr import ArrayOrExpr, Expr
from dynamics.structures import BeamFrameSpec
from stiffness.msa import assemble_spec, condense, node_dofs
from stiffness.vjm import transport, vjm_stiffness

SNIPPET = Path(__file__).with_name("foot_iwr_snippet.toml")

#: Kept DOFs of Eq. 25 within [dx, dy, dz, thx, thy, thz]: dy, dz, thx, thz.
KM_DOFS = (1, 2, 3, 5)
#: Kept DOFs of Eq. 29: dx, dz.
KU_DOFS = (0, 2)


@dataclass(frozen=True)
class FootConstants:
    """Foot stiffness constants (SI).

    k_m: (4, 4) bearing-house stiffness at m in frame b, DOFs [dy, dz, thx, thz]
         (N/m, N/rad, N m/rad blocks), thesis Eq. 25 / Table 5.
    k_u: (2, 2) U-joint stiffness at node 6 in frame u, DOFs [dx, dz] (N/m), Eq. 29 / Table 6:
         dx along the shaft, dz normal to the shaft in the plane of the leg (``ujoint_frame``).
    h_u: distance [m] from node 1 (= m) to node 6 along +x_u, the shaft (|r_u| of Eq. 30).
    r_m: (3,) vector [m] in frame b from bearing-house node 3 to m (r of Eq. 24).
    """

    k_m: np.ndarray
    k_u: np.ndarray
    h_u: float
    r_m: np.ndarray


def _readonly(a: ArrayLike) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def ujoint_frame(frame_b: Sequence[ArrayLike],
                 s: ArrayOrExpr) -> tuple[np.ndarray, np.ndarray, np.ndarray] | tuple[Expr, Expr, Expr]:
    """Axes (x_u, y_u, z_u) of the U-joint frame in the base frame X4 (see the module doc).

    frame_b: the bearing-house axes (x_b, y_b, z_b) in X4, each a (3,) unit vector (numbers);
    s: the leg's unit direction in X4, a (3,) numpy array or a (3, 1) CasADi expression.
    x_u = y_b (the shaft; node 6 at m + h_u x_u), z_u = the component of s normal to the shaft,
    normalised (the U-joint's free rotation about the shaft follows the leg), y_u = z_u x x_u
    (the cross pin), a right-handed frame with s in the x_u-z_u plane (the force plane of
    Eq. 29). Returned as numpy (3,) arrays or CasADi (3, 1) expressions, like ``s``. Undefined
    for a leg along the shaft (ValueError for numbers).
    """
    yb = np.asarray(frame_b[1], dtype=float).reshape(3)
    if isinstance(s, (ca.SX, ca.MX, ca.DM)):
        x = ca.DM(yb)
        sp = s - ca.dot(s, x) * x
        z = sp / ca.norm_2(sp)
        return x, ca.cross(z, x), z
    s = np.asarray(s, dtype=float).reshape(3)
    sp = s - np.dot(s, yb) * yb
    n = np.linalg.norm(sp)
    if not n > 1e-12 * np.linalg.norm(s):
        raise ValueError(f"leg direction {s.tolist()} is along the U-joint shaft {yb.tolist()}: "
                         "the U-joint frame is undefined there")
    z = sp / n
    return yb.copy(), np.cross(z, yb), z


def bearing_house_stiffness(spec: BeamFrameSpec, apex_node: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K_m 6x6, k_m 4x4, r_m) of the bearing house at the virtual point m (frame b origin).

    1. MSA assembly of the arch (Eq. 18), 6n x 6n.
    2. Condensation onto node 3 (Eq. 19-22), zero load on the other nodes ("bT = 0"):
       bK_3 (6x6) in frame b at node 3.
    3. VJM transport from node 3 to m (Eq. 23-24): bK_m = (J_m bK_3^-1 J_m^T)^-1,
       J_m = [[I, -[r]x], [0, I]], r = r_m = m - p_3 = -p_3.
    4. Condensation of bK_m onto [dy, dz, thx, thz] (Eq. 25): the thesis states the load from
       the U-joint at m is fy, fz, mx, mz only, i.e. zero load on dx and thy (thy is the free
       shaft rotation), so the two eliminated DOFs are free and unloaded.
    """
    K = assemble_spec(spec)
    K3 = condense(K, node_dofs(apex_node))
    r_m = np.zeros(3) - np.asarray(spec.nodes[apex_node], dtype=float)  # no -0.0 entries
    K_m = vjm_stiffness([transport(r_m)], [K3])
    return K_m, condense(K_m, KM_DOFS), r_m


def ujoint_stiffness(spec: BeamFrameSpec, hub_node: int = 0, cross_node: int = 5,
                     tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray, float]:
    """(K_6 6x6, k_u 2x2, h_u) of the U-shape joint at node 6 in frame u.

    1. MSA assembly (Eq. 28), node 1 clamped to ground through element 1 (the shaft stub).
    2. Condensation onto node 6 (Eq. 26-27), zero load on nodes 1..5: uK_6 (6x6).
    3. Condensation onto [dx, dz] (Eq. 29): the thesis states the leg loads node 6 only along
       x and z (the joint's rotational DOFs carry no moment); zero load on dy, thx, thy, thz.
    Checks the frame convention: node 1 at the origin, node 6 on the +x_u axis, the shaft (h_u > 0).
    """
    p1 = np.asarray(spec.nodes[hub_node], dtype=float)
    p6 = np.asarray(spec.nodes[cross_node], dtype=float)
    scale = max(float(np.abs(np.asarray(spec.nodes)).max()), 1e-3)
    if np.linalg.norm(p1) > tol * scale:
        raise ValueError(f"U-joint node {hub_node} (thesis node 1) must be at the origin (= m), got {p1.tolist()}")
    if np.linalg.norm(p6[1:]) > tol * scale or not p6[0] > 0.0:
        raise ValueError(
            f"U-joint node {cross_node} (thesis node 6) must lie on +x_u (the shaft axis), "
            f"got {p6.tolist()}"
        )
    K = assemble_spec(spec)
    K6 = condense(K, node_dofs(cross_node))
    return K6, condense(K6, KU_DOFS), float(p6[0])


def foot_constants(bearing_house: BeamFrameSpec, ujoint: BeamFrameSpec) -> FootConstants:
    """FootConstants(k_m, k_u, h_u, r_m) of a bearing house and a U-joint (thesis Eq. 18-29)."""
    _, k_m, r_m = bearing_house_stiffness(bearing_house)
    _, k_u, h_u = ujoint_stiffness(ujoint)
    return FootConstants(k_m=_readonly(k_m), k_u=_readonly(k_u), h_u=h_u, r_m=_readonly(r_m))


def load_foot_specs(path: str | Path | None = None, table: str | None = None) -> tuple[BeamFrameSpec, BeamFrameSpec]:
    """(bearing_house, ujoint) BeamFrameSpecs from a TOML file.

    ``path`` defaults to the shipped snippet stiffness/foot_iwr_snippet.toml; ``table`` is the
    dotted name of the table holding [bearing_house] and [ujoint] (e.g. "stewart.foot" in a
    robot file; None = top level).
    """
    data = tomllib.loads(Path(path or SNIPPET).read_text())
    for key in (table.split(".") if table else []):
        data = data[key]
    return (
        BeamFrameSpec.model_validate(data["bearing_house"]),
        BeamFrameSpec.model_validate(data["ujoint"]),
    )


def default_foot_constants() -> FootConstants:
    """FootConstants of the default (assumed) IWR foot design in foot_iwr_snippet.toml."""
    return foot_constants(*load_foot_specs())
