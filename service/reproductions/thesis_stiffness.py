"""Reproductions of the thesis's chapter 3 stiffness numbers (Li 2014): Tables 2-6, Eq. 36, Fig. 18.

- Tables 2-3: the two-beam structure of Fig. 4 (Table 1: 49 mm and 41 mm beams, 45 x 18 mm, E =
  210 GPa, G = 80 GPa) by MSA (Eq. 1-5) and by the variant of the VJM (Eq. 9-17), against the
  printed matrices. The figure is missing from the seed; the structure is reconstructed from
  Table 2: beam 1 along +x from a clamp, beam 2 turned 45 deg towards -z, the 45 mm side normal
  to the plane (y), torsion constant J = 0.249 a b^3 (Saint-Venant's tabulated coefficient at
  a/b = 2.5).
- Table 4: MSA and VJM agree to rounding (its largest |dK| is 10.133e-7 on entries up to 9.75e8).
- Tables 5-6: the Stewart foot (bearing house, U-joint) by MSA and static condensation (Eq.
  18-29) from the reconstructed foot design of dynamics/robots/iwr.toml (the drawings are missing:
  ASSUMPTION), so only the order of magnitude (a factor 1.5) and the sign pattern are claimed.
- Eq. 36: the hydraulic cylinder stiffness at mid stroke written out by hand.
- Fig. 18: the 200 mm cube workspace 450..650 mm above the Stewart base, serial joints still,
  5 kN along the tool axis: the deformation of the cube's borders with the serial part rigid and
  flexible.
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from service.reproductions.case import Case, Detail, Outcome, Tolerance
from service.reproductions.plots import figure, png

if TYPE_CHECKING:
    from stiffness.beam import SectionProps
    from stiffness.msa import Element

E, G = 210e9, 80e9  # thesis Table 1 [Pa]
L1, L2 = 0.049, 0.041  # thesis Table 1 lengths [m]

TABLE2 = {  # thesis Table 2 (MSA), upper triangle as printed; N/m, N, N m/rad
    (0, 0): 9.751958551684694e8, (1, 1): 4.788952285024700e8, (2, 2): 1.951195464684377e8,
    (3, 3): 4.610798663224975e5, (4, 4): 2.949294709930832e5, (5, 5): 6.659904969667222e5,
    (0, 2): -3.087681914430521e8, (0, 4): 1.080121556617323e7, (1, 3): -1.349618697221210e7,
    (1, 5): -1.528232314069286e7, (2, 4): 5.833636585134454e4, (3, 5): 4.715075609541766e5,
}
TABLE3 = {  # thesis Table 3 (variant of the VJM), upper triangle
    (0, 0): 9.751958551684697e8, (1, 1): 4.788952285024690e8, (2, 2): 1.951195464684374e8,
    (3, 3): 4.610798663224979e5, (4, 4): 2.949294709930830e5, (5, 5): 6.659904969667220e5,
    (0, 2): -3.087681914430522e8, (0, 4): 1.080121556617323e7, (1, 3): -1.349618697221207e7,
    (1, 5): -1.528232314069283e7, (2, 4): 5.833636585133802e4, (3, 5): 4.715075609541766e5,
}
TABLE4_MAX = 10.133e-7  # thesis Table 4: the largest |K_MSA - K_VJM| entry (units of the entry)
TABLE5_DIAG = 1e5 * np.array([3718.85, 2914.30, 8.37, 3.28])  # bearing house at m [dy, dz, thx, thz]
TABLE5_DY_THZ = -66.96e5  # its only coupling
TABLE6_DIAG = 1e8 * np.array([2.50, 1.39])  # U-joint node 6 [dx, dz] [N/m]
ORDER_FACTOR = 1.5  # ASSUMPTION: a reconstructed design is claimed to a factor 1.5 of Tables 5-6


def _full(table: dict) -> np.ndarray:
    K = np.zeros((6, 6))
    for (i, j), v in table.items():
        K[i, j] = K[j, i] = v
    return K


def fig4_structure() -> tuple[list[np.ndarray], list[Element], list[list[float]], SectionProps]:
    """The Fig. 4 two-beam structure reconstructed from Table 2: (nodes, elements, ground, section)."""
    from stiffness.beam import rect_section
    from stiffness.msa import Element
    sec = rect_section(0.045, 0.018, J=0.249 * 0.045 * 0.018**3)
    p1 = np.array([L1, 0.0, 0.0])
    p2 = p1 + L2 * np.array([math.cos(math.pi / 4), 0.0, -math.sin(math.pi / 4)])
    els = [Element("g0", 0, E, G, sec, (0.0, 1.0, 0.0)), Element(0, 1, E, G, sec, (0.0, 1.0, 0.0))]
    return [p1, p2], els, [[0.0, 0.0, 0.0]], sec


@lru_cache(maxsize=1)
def fig4_msa() -> np.ndarray:
    """Tip stiffness of Fig. 4 by MSA: assembly (Eq. 4-5) and condensation onto the free end."""
    from stiffness.msa import assemble, condense, node_dofs
    nodes, els, ground, _ = fig4_structure()
    return condense(assemble(nodes, els, ground), node_dofs(1))


@lru_cache(maxsize=1)
def fig4_vjm() -> np.ndarray:
    """Tip stiffness of Fig. 4 by the variant of the VJM (Eq. 10, 16-17), each beam's end block
    of Eq. 2 moved to the global frame by Eq. 5."""
    from stiffness.beam import beam_frame, beam_stiffness_local, to_global
    from stiffness.vjm import transport, vjm_stiffness
    nodes, _, _, sec = fig4_structure()
    p1, p2 = nodes
    K_j = []
    for a, b in ((np.zeros(3), p1), (p1, p2)):
        Ke = beam_stiffness_local(E, G, sec.A, sec.Iy, sec.Iz, sec.J, float(np.linalg.norm(b - a)))
        K_j.append(to_global(Ke[6:, 6:], beam_frame(a, b, (0, 1, 0))))
    return vjm_stiffness([transport(p2 - p1), np.eye(6)], K_j)


def _table_outcome(K: np.ndarray, table: dict) -> Outcome:
    """Largest relative deviation over the printed non-zero entries; the printed zeros as details."""
    rel = {ij: abs(K[ij] - v) / abs(v) for ij, v in table.items()}
    worst = max(rel, key=rel.__getitem__)
    T = _full(table)
    zero_dev = float(np.abs(K[T == 0.0]).max() / np.abs(T).max())
    details = tuple(Detail(f"K[{i + 1},{j + 1}]", f"{v:.15e}", f"{K[i, j]:.15e}", bool(rel[(i, j)] <= 1e-11))
                    for (i, j), v in table.items())
    details += (Detail("printed zeros: largest |K_ij| / max |K|", "0", f"{zero_dev:.2e}", bool(zero_dev <= 1e-14)),)
    return Outcome(rel[worst], 0.0, details, note=f"worst entry K[{worst[0] + 1},{worst[1] + 1}]")


def _table2(plot: bool) -> Outcome:
    return _table_outcome(fig4_msa(), TABLE2)


def _table3(plot: bool) -> Outcome:
    return _table_outcome(fig4_vjm(), TABLE3)


def _table4(plot: bool) -> Outcome:
    d = np.abs(fig4_msa() - fig4_vjm())
    scale = float(np.abs(_full(TABLE2)).max())
    return Outcome(float(d.max() / scale), TABLE4_MAX / scale,
                   (Detail("largest |K_MSA - K_VJM| [entry units]", f"{TABLE4_MAX:.3e}", f"{d.max():.3e}", None),),
                   note="both methods agree to floating-point rounding, as the thesis's Table 4 shows")


@lru_cache(maxsize=1)
def _foot():
    from stiffness.foot import default_foot_constants
    return default_foot_constants()


def _worst_factor(values: np.ndarray, printed: np.ndarray) -> float:
    return float(np.exp(np.max(np.abs(np.log(values / printed)))))


def _table5(plot: bool) -> Outcome:
    km = _foot().k_m
    diag = np.diag(km)
    s = np.sqrt(np.outer(diag, diag))
    zero = np.ones((4, 4), bool)
    zero[np.diag_indices(4)] = zero[0, 3] = zero[3, 0] = False
    names = ("dy", "dz", "thx", "thz")
    details = tuple(Detail(f"k_m[{n},{n}]", f"{p:.4g}", f"{v:.4g}", None) for n, p, v in zip(names, TABLE5_DIAG, diag))
    details += (Detail("k_m[dy,thz] sign (the only coupling)", f"{TABLE5_DY_THZ:.4g} (< 0)", f"{km[0, 3]:.4g}",
                       bool(km[0, 3] < 0.0)),
                Detail("other couplings / sqrt(k_ii k_jj)", "0", f"{np.abs(km[zero] / s[zero]).max():.1e}",
                       bool(np.abs(km[zero] / s[zero]).max() <= 1e-12)))
    return Outcome(_worst_factor(diag, TABLE5_DIAG), 1.0, details)


def _table6(plot: bool) -> Outcome:
    ku = _foot().k_u
    diag = np.diag(ku)
    details = tuple(Detail(f"k_u[{n},{n}] [N/m]", f"{p:.3g}", f"{v:.3g}", None)
                    for n, p, v in zip(("dx", "dz"), TABLE6_DIAG, diag))
    details += (Detail("k_u[dx,dz] / sqrt(k_xx k_zz)", "0", f"{abs(ku[0, 1]) / math.sqrt(diag[0] * diag[1]):.1e}",
                       bool(abs(ku[0, 1]) <= 1e-12 * math.sqrt(diag[0] * diag[1]))),
                Detail("k_x (along the shaft) > k_z", "2.50e8 > 1.39e8", f"{diag[0]:.3g} > {diag[1]:.3g}",
                       bool(diag[0] > diag[1])))
    return Outcome(_worst_factor(diag, TABLE6_DIAG), 1.0, details)


@lru_cache(maxsize=1)
def _robot():
    from dynamics.description import load_robot
    return load_robot("iwr")


def _eq36(plot: bool) -> Outcome:
    """Eq. 36 at mid stroke by hand: k = A1^2 / C1 + A2^2 / C2, each chamber's compliance the
    fluid, the cylinder wall and the hose in series (dead volume V0 per chamber)."""
    from stiffness.limb import cylinder_stiffness
    c = _robot().stewart.leg
    A1, A2, s = c.area_piston, c.area_rod_side, c.stroke
    (V01, V02), (Vh1, Vh2) = c.dead_volume, c.hose_volume
    Bw, Bc, Bh = c.bulk_modulus_fluid, c.bulk_modulus_cylinder, c.bulk_modulus_hose
    x = s / 2
    C1 = (A1 * x + V01 + Vh1) / Bw + (A1 * x + V01) / Bc + Vh1 / Bh
    C2 = (A2 * (s - x) + V02 + Vh2) / Bw + (A2 * (s - x) + V02) / Bc + Vh2 / Bh
    hand = A1**2 / C1 + A2**2 / C2
    k0, ks, mid = (float(np.asarray(cylinder_stiffness(c, xx), float)) for xx in (0.0, s, x))
    return Outcome(mid, hand, (Detail("mid stroke softer than both ends", f"< min({k0:.4g}, {ks:.4g})",
                                      f"{mid:.4g}", bool(mid < min(k0, ks))),),
                   note=f"iwr leg: bore {c.bore * 1e3:g} mm, rod {c.rod * 1e3:g} mm, stroke {s * 1e3:g} mm")


CUBE_Z = (0.45, 0.65)  # thesis Fig. 17: the cube 450..650 mm above the Stewart base [m]
CUBE_HALF = 0.1  # m
EDGE_POINTS = 9


def cube_faces() -> dict[str, np.ndarray]:
    """The six faces' border loops (4 (EDGE_POINTS - 1) + 1 points, Stewart base frame [m])."""
    z0, z1 = CUBE_Z
    h = CUBE_HALF
    t = np.linspace(0.0, 1.0, EDGE_POINTS)

    def loop(c0, c1, c2, c3):
        pts = [np.outer(1 - t[:-1], a) + np.outer(t[:-1], b) for a, b in ((c0, c1), (c1, c2), (c2, c3), (c3, c0))]
        return np.vstack(pts + [np.asarray(c0)[None]])

    sq = [(-h, -h), (h, -h), (h, h), (-h, h)]
    return {
        "bottom": loop(*[(x, y, z0) for x, y in sq]), "top": loop(*[(x, y, z1) for x, y in sq]),
        "left": loop(*[(-h, y, z) for y, z in ((-h, z0), (h, z0), (h, z1), (-h, z1))]),
        "right": loop(*[(h, y, z) for y, z in ((-h, z0), (h, z0), (h, z1), (-h, z1))]),
        "front": loop(*[(x, -h, z) for x, z in ((-h, z0), (h, z0), (h, z1), (-h, z1))]),
        "back": loop(*[(x, h, z) for x, z in ((-h, z0), (h, z0), (h, z1), (-h, z1))]),
    }


def workspace_deflections(pts_base: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Tool deflections (N, 3) [m] in the Stewart base frame under 5 kN along the tool axis
    (stiffness.indices.tool_wrench) at platform positions ``pts_base`` (N, 3) [m] of the
    Stewart base frame, platform unrotated, serial joints at dynamics.reference.Q_A:
    (whole robot, serial part rigid)."""
    from dynamics import stewart
    from dynamics.hybrid import HybridKinematics
    from dynamics.kinematics import serial_fk
    from dynamics.reference import Q_A
    from stiffness.indices import tool_wrench
    rb = _robot()
    kin = HybridKinematics(rb)
    L, _ = stewart.inverse_kinematics(rb.stewart.a, rb.stewart.b, np.eye(3), pts_base)
    q = np.column_stack([np.tile(Q_A, (len(L), 1)), L])
    P, R, _ = kin.tool_poses(q)
    res = _stiffness_model().evaluate(q[:, :4], np.ascontiguousarray(P), np.ascontiguousarray(R))
    w = tool_wrench(np.asarray(R))
    R4 = serial_fk(kin.serial, Q_A)[0]
    d = np.linalg.solve(res.K, w[..., None])[..., :3, 0] @ R4  # rows: R4^T d
    d_st = np.linalg.solve(res.K_stewart, w[..., None])[..., :3, 0] @ R4
    along = (np.einsum("ni,ni->n", np.linalg.solve(res.K, w[..., None])[..., 0], w),
             np.einsum("ni,ni->n", np.linalg.solve(res.K_stewart, w[..., None])[..., 0], w))
    return d, d_st, along


@lru_cache(maxsize=1)
def _stiffness_model():
    from stiffness.model import StiffnessModel
    return StiffnessModel(_robot())


def _fig18(plot: bool) -> Outcome:
    faces = cube_faces()
    pts = np.vstack(list(faces.values()))
    d, d_st, (e_whole, e_st) = workspace_deflections(pts)
    some_smaller = np.any(np.abs(d_st) > np.abs(d) * (1 + 1e-9), axis=1)
    n = int(some_smaller.sum())
    energy_ok = bool(np.all(e_whole >= e_st * (1 - 1e-12)))
    details = (
        Detail("compliance along the load w^T C w, whole robot >= serial rigid (every point)",
               "closed form: serial springs in series only add compliance",
               f"min ratio {np.min(e_whole / e_st):.4f}", energy_ok),
        Detail("largest deflection, whole robot [mm]", "-", f"{np.linalg.norm(d, axis=1).max() * 1e3:.4f}", None),
        Detail("largest deflection, serial part rigid [mm]", "-", f"{np.linalg.norm(d_st, axis=1).max() * 1e3:.4f}",
               None),
    )
    img = _fig18_plot(faces, d, d_st) if plot else None
    return Outcome(float(n), 1.0, details, img,
                   note=f"{len(pts)} border points of the six faces (some shared corners counted per face)")


def _fig18_plot(faces: dict[str, np.ndarray], d: np.ndarray, d_st: np.ndarray) -> bytes:
    axes_of = {"bottom": (0, 1), "top": (0, 1), "left": (1, 2), "right": (1, 2), "front": (0, 2), "back": (0, 2)}
    scale = 0.25 * 2 * CUBE_HALF / max(np.abs(d).max(), np.abs(d_st).max())
    fig, axs = figure(2, 3, figsize=(12, 7.5))
    k = 0
    names = "xyz"
    for ax, (face, loop) in zip(axs.ravel(), faces.items()):
        i, j = axes_of[face]
        sl = slice(k, k + len(loop))
        k += len(loop)
        mm = 1e3
        ax.plot(loop[:, i] * mm, loop[:, j] * mm, "-", color="0.2", lw=1, label="unloaded border")
        ax.plot((loop[:, i] + scale * d_st[sl, i]) * mm, (loop[:, j] + scale * d_st[sl, j]) * mm, "*-", ms=4, lw=0.8,
                label="serial part rigid")
        ax.plot((loop[:, i] + scale * d[sl, i]) * mm, (loop[:, j] + scale * d[sl, j]) * mm, "o-", ms=3, lw=0.8,
                mfc="none", label="whole robot")
        ax.set_title(f"{face} plane", fontsize=9)
        ax.set_xlabel(f"{names[i]} (Stewart base) [mm]", fontsize=8)
        ax.set_ylabel(f"{names[j]} [mm]", fontsize=8)
        ax.set_aspect("equal", adjustable="datalim")
    axs[0, 0].legend(fontsize=7)
    fig.suptitle(f"Deformation of the workspace borders under 5 kN along the tool axis (cf. thesis Fig. 18); "
                 f"deflections magnified x{scale:.0f}", fontsize=10)
    return png(fig)


CASES = (
    Case("thesis-table2-msa", "thesis Table 2 (Fig. 4, Eq. 1-5)",
         "largest relative deviation of the 12 printed non-zero stiffness entries (MSA)", "-",
         "printed in the seed", "Table 2, the two-beam structure's tip stiffness by MSA (N/m, N, N m/rad entries)",
         Tolerance("at_most", 1e-11), _table2),
    Case("thesis-table3-vjm", "thesis Table 3 (Eq. 9-17)",
         "largest relative deviation of the 12 printed non-zero stiffness entries (VJM variant)", "-",
         "printed in the seed", "Table 3, the same structure by the variant of the virtual joint method",
         Tolerance("at_most", 1e-11), _table3),
    Case("thesis-table4-msa-vs-vjm", "thesis Table 4",
         "largest |K_MSA - K_VJM| relative to the largest entry", "-",
         "printed in the seed", "Table 4's largest difference 10.133e-7 over Table 2's largest entry 9.75e8 "
         "(agreement to rounding; the margin allows a few hundred rounding steps)",
         Tolerance("at_most", 1e-13), _table4),
    Case("thesis-table5-bearing-house", "thesis Table 5 (Eq. 18-25)",
         "worst factor between the bearing house's diagonal stiffness at m and Table 5", "x",
         "printed in the seed", "Table 5 diagonal [dy, dz, thx, thz]; the foot design is reconstructed (ASSUMPTION)",
         Tolerance("at_most", ORDER_FACTOR - 1.0), _table5),
    Case("thesis-table6-ujoint", "thesis Table 6 (Eq. 26-29)",
         "worst factor between the U-joint's node-6 stiffness and Table 6", "x",
         "printed in the seed", "Table 6 diagonal [dx, dz] N/m; the U-joint design is reconstructed (ASSUMPTION)",
         Tolerance("at_most", ORDER_FACTOR - 1.0), _table6),
    Case("thesis-eq36-cylinder", "thesis Eq. 36",
         "hydraulic leg stiffness at mid stroke", "N/m",
         "closed form", "Eq. 36 written out by hand with the iwr leg's areas, volumes and bulk moduli",
         Tolerance("rel", 1e-12, "N/m"), _eq36),
    Case("thesis-fig18-deformation", "thesis Fig. 18 (sec. 3.2.3)",
         "border points where a component of the serial-rigid deflection exceeds the whole robot's", "points",
         "printed in the seed", "the thesis's text on Fig. 18 (iv), (v): in some parts the rigid-serial deformation "
         "is larger in some directions (at least one point)",
         Tolerance("at_least", 0.0, "points"), _fig18, figure="Fig. 18"),
)
