"""Matrix structural analysis: assembly by superposition and static condensation.

Thesis section 3.1.1 C (Eq. 4), the bearing house (Eq. 18-22) and the U-shape joint (Eq. 26-28).
DOFs of the assembled structure: node k owns rows/columns 6k .. 6k+5, ordered
[ux, uy, uz, thx, thy, thz] (m, rad) in the global frame of the structure; loads in N, N m.
An element end attached to "ground" is a clamped point with given coordinates: its DOFs are
fixed (zero displacement), so they are simply not assembled.
"""
from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from stiffness.beam import (
    SectionProps,
    beam_frame,
    beam_stiffness_local,
    circle_section,
    generic_section,
    rect_section,
    to_global,
    tube_section,
)

if TYPE_CHECKING:
    from dynamics.structures import BeamFrameSpec, Section


@dataclass(frozen=True)
class Element:
    """One beam element between end i and end j.

    i, j: node index (int, 0-based) or ground point name "g<k>" (index k into the ``ground``
    list of ``assemble``); at most one end may be ground. E, G [Pa]; section: SectionProps;
    ref: reference vector fixing the local y axis (``stiffness.beam.beam_frame``).
    """

    i: int | str
    j: int | str
    E: float
    G: float
    section: SectionProps
    ref: tuple[float, float, float]


def _ground_index(end: object) -> int:
    if not (isinstance(end, str) and len(end) > 1 and end[0] == "g" and end[1:].isdigit()):
        raise ValueError(f"element end {end!r} is neither a node index nor a ground name 'g<k>'")
    return int(end[1:])


def _end_point(end: int | np.integer | str, nodes: np.ndarray, ground: np.ndarray) -> tuple[np.ndarray, int | None]:
    """(coordinates, node index or None for ground) of one element end."""
    if isinstance(end, (int, np.integer)) and not isinstance(end, bool):
        if not 0 <= end < len(nodes):
            raise ValueError(f"node index {end} out of range 0..{len(nodes) - 1}")
        return nodes[end], int(end)
    k = _ground_index(end)
    if not 0 <= k < len(ground):
        raise ValueError(f"ground point {end!r} out of range g0..g{len(ground) - 1}")
    return ground[k], None


def element_global(el: Element, nodes: ArrayLike, ground: ArrayLike = ()) -> tuple[np.ndarray, int | None, int | None]:
    """12x12 stiffness of one element in the structure frame (thesis Eq. 1-3) and its node ids."""
    nodes = np.asarray(nodes, dtype=float).reshape(-1, 3)
    ground = np.asarray(ground, dtype=float).reshape(-1, 3)
    p_i, n_i = _end_point(el.i, nodes, ground)
    p_j, n_j = _end_point(el.j, nodes, ground)
    if n_i is None and n_j is None:
        raise ValueError(f"element {el.i!r}-{el.j!r} connects ground to ground")
    R = beam_frame(p_i, p_j, el.ref)
    L = float(np.linalg.norm(p_j - p_i))
    s = el.section
    K = beam_stiffness_local(el.E, el.G, s.A, s.Iy, s.Iz, s.J, L)
    return to_global(K, R), n_i, n_j


def assemble(nodes: ArrayLike, elements: Sequence[Element], ground: ArrayLike = ()) -> np.ndarray:
    """Global stiffness (6n x 6n) of a frame of n nodes by superposition (thesis Eq. 4, 18, 28).

    nodes: (n, 3) coordinates [m]; elements: ``Element`` list; ground: (g, 3) coordinates [m]
    of the clamped points named "g0", "g1", ... Each element's global 12x12 matrix (Eq. 3) is
    split into its 6x6 blocks K_ii, K_ij, K_ji, K_jj (Eq. 2, 5) and added at the node pairs;
    blocks that belong to a ground end are dropped (clamped DOFs). The result is singular if the
    structure is not grounded (free rigid-body motion).
    """
    nodes = np.asarray(nodes, dtype=float).reshape(-1, 3)
    n = len(nodes)
    K = np.zeros((6 * n, 6 * n))
    for el in elements:
        Ke, a, b = element_global(el, nodes, ground)
        for loc_r, nr in ((0, a), (6, b)):
            if nr is None:
                continue
            for loc_c, nc in ((0, a), (6, b)):
                if nc is None:
                    continue
                K[6 * nr:6 * nr + 6, 6 * nc:6 * nc + 6] += Ke[loc_r:loc_r + 6, loc_c:loc_c + 6]
    return K


def condense(K: ArrayLike, keep: Sequence[int]) -> np.ndarray:
    """Static condensation (Guyan reduction) onto the kept DOFs (thesis Eq. 21-22, 25, 26, 29).

    K_red = K_kk - K_ko K_oo^-1 K_ok, rows/columns in the order of ``keep`` (DOF indices into K).
    Exact (not an approximation) under the assumption the thesis states: zero load on every
    eliminated DOF ("bT equals zero vectors", Eq. 21), i.e. the eliminated DOFs are free and
    unloaded, found from K_oo u_o = -K_ok u_k. K_oo is factorised with a linear solve (no
    explicit inverse); the result is symmetrised to remove round-off asymmetry.
    """
    K = np.asarray(K, dtype=float)
    n = K.shape[0]
    keep = np.asarray(keep, dtype=int).reshape(-1)
    if keep.size and (keep.min() < 0 or keep.max() >= n):
        raise ValueError(f"kept DOF indices must be within 0..{n - 1}, got {keep.tolist()}")
    if len(set(keep.tolist())) != keep.size:
        raise ValueError(f"kept DOF indices repeat: {keep.tolist()}")
    other = np.setdiff1d(np.arange(n), keep)
    Kkk = K[np.ix_(keep, keep)]
    if other.size == 0:
        return Kkk.copy()
    Kko = K[np.ix_(keep, other)]
    Koo = K[np.ix_(other, other)]
    X = np.linalg.solve(Koo, Kko.T)
    Kr = Kkk - Kko @ X
    return 0.5 * (Kr + Kr.T)


def node_dofs(node: int, which: Sequence[int] = range(6)) -> list[int]:
    """Global DOF indices of ``node`` (0-based), local DOF numbers ``which`` in [ux..thz] = 0..5."""
    return [6 * int(node) + int(w) for w in which]


def section_from_spec(sec: Section) -> SectionProps:
    """SectionProps from a ``dynamics.structures`` section model (rect/circle/tube/generic)."""
    J = getattr(sec, "J", None)
    if sec.shape == "rect":
        return rect_section(sec.b, sec.h, J)
    if sec.shape == "circle":
        return circle_section(sec.d, J)
    if sec.shape == "tube":
        return tube_section(sec.d_out, sec.d_in, J)
    if sec.shape == "generic":
        return generic_section(sec.A, sec.Iy, sec.Iz, sec.J)
    raise ValueError(f"unknown section shape {sec.shape!r}")


def frame_from_spec(spec: BeamFrameSpec) -> tuple[np.ndarray, list[Element], np.ndarray]:
    """(nodes (n,3), elements, ground (g,3)) from a validated ``dynamics.structures.BeamFrameSpec``."""
    sections = {name: section_from_spec(s) for name, s in spec.sections.items()}
    elements = [
        Element(
            i=e.i,
            j=e.j,
            E=spec.materials[e.material].E,
            G=spec.materials[e.material].G,
            section=sections[e.section],
            ref=tuple(e.ref),
        )
        for e in spec.elements
    ]
    nodes = np.asarray(spec.nodes, dtype=float).reshape(-1, 3)
    ground = np.asarray(spec.ground, dtype=float).reshape(-1, 3)
    return nodes, elements, ground


def assemble_spec(spec: BeamFrameSpec) -> np.ndarray:
    """Global stiffness (6n x 6n) of a ``BeamFrameSpec`` (thesis Eq. 4, 18, 28)."""
    nodes, elements, ground = frame_from_spec(spec)
    return assemble(nodes, elements, ground)
