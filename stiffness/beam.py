"""3D Euler-Bernoulli frame element for matrix structural analysis (thesis section 3.1.1).

Conventions (used by stiffness.msa, stiffness.vjm and stiffness.foot):
- DOF order per node [ux, uy, uz, thx, thy, thz] (m, rad); for an element, node i then node j,
  so the element vector is [u_i(6), u_j(6)] and the load vector is [f_i, m_i, f_j, m_j] (N, N m).
- Local frame of an element: x along the beam from node i to node j, y and z the principal
  axes of the cross-section (see ``beam_frame``).
- Section properties: A [m^2]; Iy = integral of z^2 dA [m^4] (bending in the local x-z plane,
  i.e. the uz / thy DOFs); Iz = integral of y^2 dA [m^4] (bending in the x-y plane, uy / thz);
  J = Saint-Venant torsion constant [m^4] (torsional stiffness G J / L).

The thesis (Eq. 1) names "I_p, the polar moment" for the torsion term. For a circle or a tube
J equals the polar moment Iy + Iz; for any other section it does not (a 45 x 18 mm rectangle:
Iy + Iz = 1.59e-7 m^4 against J = 6.54e-8 m^4), so the rectangle uses the Saint-Venant series.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from dynamics.spatial import block_rotation


@dataclass(frozen=True)
class SectionProps:
    """Cross-section properties of a prismatic beam: A [m^2], Iy, Iz, J [m^4] (see module doc)."""

    A: float
    Iy: float
    Iz: float
    J: float

    def __post_init__(self) -> None:
        for name in ("A", "Iy", "Iz", "J"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise ValueError(f"section property {name} must be finite and > 0, got {v!r}")


def torsion_constant_rect(b: float, h: float, n_terms: int = 50) -> float:
    """Saint-Venant torsion constant J [m^4] of a solid b x h rectangle [m].

    With a = max(b, h), c = min(b, h) (Timoshenko & Goodier, the series solution of the
    Prandtl stress function):
        J = (1/3) a c^3 [1 - (192/pi^5)(c/a) sum_{n=1,3,5,...} tanh(n pi a / (2 c)) / n^5].
    Checks: square 0.1406 a^4, a = 2c: 0.229 a c^3, a >> c: a c^3 / 3.
    ``n_terms`` odd terms are summed; the tail after 50 terms is below 1e-12 relative.
    """
    b, h = float(b), float(h)
    if not (b > 0.0 and h > 0.0):
        raise ValueError(f"rectangle sides must be > 0, got b={b!r}, h={h!r}")
    a, c = max(b, h), min(b, h)
    n = 2.0 * np.arange(n_terms) + 1.0
    series = np.sum(np.tanh(n * np.pi * a / (2.0 * c)) / n**5)
    return a * c**3 / 3.0 * (1.0 - 192.0 / np.pi**5 * (c / a) * series)


def rect_section(b: float, h: float, J: float | None = None) -> SectionProps:
    """Solid rectangle, side b [m] along local y and h [m] along local z.

    A = b h, Iy = b h^3 / 12, Iz = h b^3 / 12, J = Saint-Venant series (``torsion_constant_rect``)
    unless an explicit J [m^4] override is given.
    """
    b, h = float(b), float(h)
    Jv = torsion_constant_rect(b, h) if J is None else float(J)
    return SectionProps(A=b * h, Iy=b * h**3 / 12.0, Iz=h * b**3 / 12.0, J=Jv)


def circle_section(d: float, J: float | None = None) -> SectionProps:
    """Solid circle of diameter d [m]: A = pi d^2/4, Iy = Iz = pi d^4/64, J = pi d^4/32 (exact)."""
    d = float(d)
    if not d > 0.0:
        raise ValueError(f"circle diameter must be > 0, got d={d!r}")
    I = np.pi * d**4 / 64.0  # noqa: E741 - I is the second moment of area (textbook symbol)
    return SectionProps(A=np.pi * d**2 / 4.0, Iy=I, Iz=I, J=2.0 * I if J is None else float(J))


def tube_section(d_out: float, d_in: float, J: float | None = None) -> SectionProps:
    """Circular tube, outer / inner diameter [m]: J = pi (d_out^4 - d_in^4)/32 (exact, = Iy + Iz)."""
    d_out, d_in = float(d_out), float(d_in)
    if not (d_out > d_in >= 0.0):
        raise ValueError(f"tube needs d_out > d_in >= 0, got d_out={d_out!r}, d_in={d_in!r}")
    I = np.pi * (d_out**4 - d_in**4) / 64.0  # noqa: E741 - the second moment of area
    A = np.pi * (d_out**2 - d_in**2) / 4.0
    return SectionProps(A=A, Iy=I, Iz=I, J=2.0 * I if J is None else float(J))


def generic_section(A: float, Iy: float, Iz: float, J: float) -> SectionProps:
    """Section with given A [m^2], Iy, Iz, J [m^4] (principal axes = local y, z)."""
    return SectionProps(A=float(A), Iy=float(Iy), Iz=float(Iz), J=float(J))


def beam_stiffness_local(E: float, G: float, A: float, Iy: float, Iz: float, J: float, L: float) -> np.ndarray:
    """12x12 stiffness K_ij of a 3D Euler-Bernoulli beam in its local frame (thesis Eq. 1-2).

    E, G [Pa], A [m^2], Iy, Iz, J [m^4] (module doc), L [m]. Returns K with
    [F_i; F_j] = K [dX_i; dX_j], DOFs [ux, uy, uz, thx, thy, thz] of node i then node j
    (load in N, N m; displacement in m, rad). The four 6x6 blocks are K_ii, K_ij, K_ji, K_jj of
    thesis Eq. 2. No shear deformation (Euler-Bernoulli), no warping, no axial-bending coupling.
    """
    if not L > 0.0:
        raise ValueError(f"beam length must be > 0, got L={L!r}")
    K = np.zeros((12, 12))
    # axial (ux) and torsion (thx)
    for dof, k in ((0, E * A / L), (3, G * J / L)):
        K[dof, dof] = K[dof + 6, dof + 6] = k
        K[dof, dof + 6] = K[dof + 6, dof] = -k
    # bending in the x-y plane (uy, thz), EIz: positive thz turns x towards +y
    a, b, c, d = 12 * E * Iz / L**3, 6 * E * Iz / L**2, 4 * E * Iz / L, 2 * E * Iz / L
    idx = (1, 5, 7, 11)
    Kb = np.array([[a, b, -a, b], [b, c, -b, d], [-a, -b, a, -b], [b, d, -b, c]])
    K[np.ix_(idx, idx)] = Kb
    # bending in the x-z plane (uz, thy), EIy: positive thy turns x towards -z (sign flips)
    a, b, c, d = 12 * E * Iy / L**3, 6 * E * Iy / L**2, 4 * E * Iy / L, 2 * E * Iy / L
    idx = (2, 4, 8, 10)
    Kb = np.array([[a, -b, -a, -b], [-b, c, b, d], [-a, b, a, b], [-b, d, b, c]])
    K[np.ix_(idx, idx)] = Kb
    return K


def beam_frame(p_i: ArrayLike, p_j: ArrayLike, ref: ArrayLike, tol: float = 1e-9) -> np.ndarray:
    """Rotation R (3x3) whose columns are the element's local axes expressed in the global frame.

    x = (p_j - p_i) / |p_j - p_i| (points in m); y = ``ref`` with its x component removed,
    normalised (``ref`` is any vector in the local x-y plane, i.e. it fixes the direction of the
    section side b of ``rect_section``); z = x cross y. Raises ValueError for a zero-length beam
    or a reference vector parallel (within ``tol`` of sin(angle)) to the beam.
    """
    p_i, p_j, ref = (np.asarray(v, dtype=float).reshape(3) for v in (p_i, p_j, ref))
    d = p_j - p_i
    L = np.linalg.norm(d)
    if not L > 0.0:
        raise ValueError(f"zero-length beam: p_i = p_j = {p_i.tolist()}")
    x = d / L
    nr = np.linalg.norm(ref)
    if not nr > 0.0:
        raise ValueError("reference vector is zero; give a vector in the local x-y plane")
    y = ref - (ref @ x) * x
    ny = np.linalg.norm(y)
    if ny <= tol * nr:
        raise ValueError(
            f"reference vector {ref.tolist()} is parallel to the beam axis {x.tolist()}; "
            "choose a ref not along the beam (it sets the local y axis)"
        )
    y = y / ny
    return np.column_stack([x, y, np.cross(x, y)])


def to_global(K_local: ArrayLike, R: ArrayLike) -> np.ndarray:
    """Stiffness in the global frame: T K T^T with T = blockdiag(R, ..., R) (thesis Eq. 3 and 5).

    R: 3x3, columns = local axes in global coordinates (``beam_frame``). Works for a 12x12
    element matrix (T with 4 blocks, Eq. 3) and a 6x6 nodal block (2 blocks, Eq. 5), in general
    any (3n x 3n). The seed prints T K T^-1, equal to T K T^T because T is orthogonal.
    """
    K_local = np.asarray(K_local, dtype=float)
    n = K_local.shape[0]
    if K_local.shape != (n, n) or n % 3:
        raise ValueError(f"K_local must be square with size a multiple of 3, got {K_local.shape}")
    T = block_rotation(R, n // 3)
    return T @ K_local @ T.T
