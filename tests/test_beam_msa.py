"""Beam element, MSA assembly/condensation and the VJM variant (thesis Eq. 1-17, Tables 1-3).

Mixed-unit matrices (N/m, N, N m/rad) are compared entrywise after the scaling
D^-1/2 K D^-1/2 with D = diag(K_ref): |K_ij - K_ref_ij| <= tol * sqrt(K_ref_ii K_ref_jj), a
dimensionally consistent per-entry relative error (for an SPD matrix |K_ij| <= sqrt(K_ii K_jj)).
"""
from __future__ import annotations

import numpy as np
import pytest

from dynamics.spatial import block_rotation, skew
from stiffness.beam import (
    SectionProps,
    beam_frame,
    beam_stiffness_local,
    circle_section,
    rect_section,
    to_global,
    torsion_constant_rect,
    tube_section,
)
from stiffness.msa import Element, assemble, condense, node_dofs
from stiffness.vjm import transport, vjm_compliance, vjm_stiffness

E, G = 210e9, 80e9  # thesis Table 1
L1, L2 = 0.049, 0.041  # thesis Table 1 lengths [m]
SEC = rect_section(0.045, 0.018)  # thesis Table 1 section 45 x 18 mm: 45 along local y


def assert_scaled_close(K, K_ref, tol):
    K, K_ref = np.asarray(K), np.asarray(K_ref)
    s = np.sqrt(np.outer(np.abs(np.diag(K_ref)), np.abs(np.diag(K_ref))))
    err = np.abs(K - K_ref) / s
    assert err.max() <= tol, f"max scaled error {err.max():.3e} > {tol:.1e} at {np.unravel_index(err.argmax(), err.shape)}"


def tip_stiffness(nodes, elements, ground, tip):
    """MSA route: assemble (Eq. 4) and condense onto the tip node (Eq. 21-22)."""
    return condense(assemble(nodes, elements, ground), node_dofs(tip))


def closed_form_tip_compliance(E, G, s: SectionProps, L):
    """Cantilever along +x clamped at x = 0, load at the tip; DOFs [ux..thz] in the beam frame."""
    C = np.zeros((6, 6))
    C[0, 0] = L / (E * s.A)  # FL/EA
    C[3, 3] = L / (G * s.J)  # TL/GJ
    C[1, 1] = L**3 / (3 * E * s.Iz)  # Fy -> uy: FL^3/3EI (x-y plane)
    C[1, 5] = C[5, 1] = L**2 / (2 * E * s.Iz)  # Fy -> thz, Mz -> uy
    C[5, 5] = L / (E * s.Iz)  # ML/EI
    C[2, 2] = L**3 / (3 * E * s.Iy)  # Fz -> uz (x-z plane)
    C[2, 4] = C[4, 2] = -(L**2) / (2 * E * s.Iy)  # Fz turns the tip by thy = -FL^2/2EI
    C[4, 4] = L / (E * s.Iy)
    return C


def cantilever(n_el, L=L1, sec=SEC):
    nodes = [[L * (k + 1) / n_el, 0.0, 0.0] for k in range(n_el)]
    ends = ["g0"] + list(range(n_el))
    els = [Element(ends[k], ends[k + 1], E, G, sec, (0.0, 1.0, 0.0)) for k in range(n_el)]
    return nodes, els, [[0.0, 0.0, 0.0]]


# --- single beam -----------------------------------------------------------------------------

def test_cantilever_one_element_matches_closed_form_compliance():
    nodes, els, ground = cantilever(1)
    K = tip_stiffness(nodes, els, ground, 0)
    C = np.linalg.solve(K, np.eye(6))
    assert_scaled_close(C, closed_form_tip_compliance(E, G, SEC, L1), 1e-12)
    # the 18 mm side is along z: the beam is (45/18)^2 = 6.25 times softer along z than along y
    assert C[2, 2] / C[1, 1] == pytest.approx((0.045 / 0.018) ** 2, rel=1e-12)


def test_cantilever_split_in_four_elements_gives_same_tip_stiffness():
    K1 = tip_stiffness(*cantilever(1), 0)
    K4 = tip_stiffness(*cantilever(4), 3)
    assert_scaled_close(K4, K1, 1e-10)


def test_element_matrix_symmetric_with_six_rigid_body_modes():
    K = beam_stiffness_local(E, G, SEC.A, SEC.Iy, SEC.Iz, SEC.J, L1)
    assert np.array_equal(K, K.T)
    # rigid-body motions of the two-node element: translations and small rotations about node i
    p_j = np.array([L1, 0.0, 0.0])
    modes = []
    for k in range(3):
        t = np.zeros(12)
        t[k] = t[6 + k] = 1.0
        modes.append(t)
        w = np.eye(3)[k]
        r = np.zeros(12)
        r[3 + k] = r[9 + k] = 1.0
        r[6:9] = np.cross(w, p_j)
        modes.append(r)
    for m in modes:
        assert np.linalg.norm(K @ m) <= 1e-9 * np.linalg.norm(K) * np.linalg.norm(m)
    assert np.linalg.matrix_rank(K, tol=1e-9 * np.linalg.norm(K)) == 6


# --- frames and transformation ---------------------------------------------------------------

def test_beam_frame_axes_and_parallel_reference_error():
    R = beam_frame([0, 0, 0], [0, 0, 2.0], [1.0, 0.0, 0.3])
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, 0], [0, 0, 1]) and np.allclose(R[:, 1], [1, 0, 0])
    with pytest.raises(ValueError, match="parallel to the beam"):
        beam_frame([0, 0, 0], [0, 0, 2.0], [0.0, 0.0, -5.0])
    with pytest.raises(ValueError, match="zero-length"):
        beam_frame([1, 2, 3], [1, 2, 3], [0, 1, 0])


def l_shape(Q=np.eye(3), angle=np.pi / 2):
    """Two beams (Table 1): beam 1 (49 mm) ground -> node 0 along x, beam 2 (41 mm) turning by
    ``angle`` towards -z; 45 mm side along y. Everything rotated by Q."""
    p1 = np.array([L1, 0.0, 0.0])
    p2 = p1 + L2 * np.array([np.cos(angle), 0.0, -np.sin(angle)])
    ref = Q @ np.array([0.0, 1.0, 0.0])
    els = [Element("g0", 0, E, G, SEC, tuple(ref)), Element(0, 1, E, G, SEC, tuple(ref))]
    return [Q @ p1, Q @ p2], els, [Q @ np.zeros(3)]


def test_rotating_the_structure_gives_T_K_T_transpose():
    rng = np.random.default_rng(7)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))  # proper rotation
    K0 = tip_stiffness(*l_shape(), 1)
    KQ = tip_stiffness(*l_shape(Q), 1)
    T = block_rotation(Q, 2)
    assert_scaled_close(KQ, T @ K0 @ T.T, 1e-11)
    # and to_global of a 12x12 element equals rotating its 6x6 blocks (Eq. 3 vs Eq. 5)
    Ke = beam_stiffness_local(E, G, SEC.A, SEC.Iy, SEC.Iz, SEC.J, L1)
    K12 = to_global(Ke, Q)
    for a in (0, 6):
        for b in (0, 6):
            assert np.allclose(K12[a:a + 6, b:b + 6], to_global(Ke[a:a + 6, b:b + 6], Q), rtol=0, atol=1e-6)


# --- MSA vs VJM ------------------------------------------------------------------------------

def clamped_tip_stiffness_global(p_i, p_j, ref):
    """Stiffness of one beam clamped at p_i, at its end tip p_j: K_jj block of Eq. 2 in the
    global frame by Eq. 5 -- the virtual joint stiffness of Eq. 12 (no assembly involved)."""
    R = beam_frame(p_i, p_j, ref)
    Ke = beam_stiffness_local(E, G, SEC.A, SEC.Iy, SEC.Iz, SEC.J, float(np.linalg.norm(np.subtract(p_j, p_i))))
    return to_global(Ke[6:, 6:], R)


@pytest.mark.parametrize("angle_deg", [90.0, 45.0, 30.0])
def test_msa_and_vjm_agree_on_two_beam_structure(angle_deg):
    nodes, els, ground = l_shape(angle=np.radians(angle_deg))
    K_msa = tip_stiffness(nodes, els, ground, 1)
    p0, p1, p2 = np.zeros(3), np.asarray(nodes[0]), np.asarray(nodes[1])
    K1 = clamped_tip_stiffness_global(p0, p1, (0, 1, 0))
    K2 = clamped_tip_stiffness_global(p1, p2, (0, 1, 0))
    K_vjm = vjm_stiffness([transport(p2 - p1), np.eye(6)], [K1, K2])  # Eq. 10, 16-17
    assert_scaled_close(K_vjm, K_msa, 1e-10)
    assert np.array_equal(K_msa, K_msa.T)
    assert np.all(np.linalg.eigvalsh(K_msa) > 0.0)
    np.linalg.cholesky(K_vjm)


def test_assembled_matrix_symmetric_and_condensed_spd():
    nodes, els, ground = l_shape()
    K = assemble(nodes, els, ground)
    assert np.abs(K - K.T).max() <= 1e-12 * np.abs(K).max()
    np.linalg.cholesky(K)
    for keep in (node_dofs(1), node_dofs(0), node_dofs(1, (1, 2, 3, 5))):
        Kc = condense(K, keep)
        assert np.array_equal(Kc, Kc.T)
        assert np.all(np.linalg.eigvalsh(Kc) > 0.0)


def test_condense_equals_inverse_of_compliance_submatrix():
    # zero load on the eliminated DOFs <=> the kept block of the full compliance, inverted
    nodes, els, ground = l_shape(angle=np.radians(60))
    K = assemble(nodes, els, ground)
    keep = [6, 8, 10, 11, 1]
    C = np.linalg.inv(K)
    assert_scaled_close(condense(K, keep), np.linalg.inv(C[np.ix_(keep, keep)]), 1e-9)


def test_vjm_subset_joints_reproduce_the_cantilever_compliance():
    """Split one cantilever's tip compliance into independent virtual joints with 1 or 2 DOFs
    (6x1 and 6x2 Jacobians, 1x1 and 2x2 stiffnesses): axial, torsion, two bending planes."""
    s = SEC
    I6 = np.eye(6)
    J_ax, J_tor = I6[:, [0]], I6[:, [3]]
    J_xy, J_xz = I6[:, [1, 5]], I6[:, [2, 4]]
    K_xy = np.array([[12 * E * s.Iz / L1**3, -6 * E * s.Iz / L1**2], [-6 * E * s.Iz / L1**2, 4 * E * s.Iz / L1]])
    K_xz = np.array([[12 * E * s.Iy / L1**3, 6 * E * s.Iy / L1**2], [6 * E * s.Iy / L1**2, 4 * E * s.Iy / L1]])
    jac = [J_ax, J_tor, J_xy, J_xz]
    stiff = [np.array([[E * s.A / L1]]), np.array([[G * s.J / L1]]), K_xy, K_xz]
    C = vjm_compliance(jac, [np.linalg.inv(k) for k in stiff])
    assert_scaled_close(C, closed_form_tip_compliance(E, G, s, L1), 1e-12)
    K = vjm_stiffness(jac, stiff)
    assert_scaled_close(K, tip_stiffness(*cantilever(1), 0), 1e-10)
    with pytest.raises(np.linalg.LinAlgError):
        vjm_stiffness([J_ax], [stiff[0]])  # one axial spring cannot hold a 6-DOF tip
    with pytest.raises(ValueError, match="must be 2x2"):
        vjm_compliance([J_xy], [np.eye(3)])


def test_transport_is_rigid_body_motion():
    rng = np.random.default_rng(3)
    a, b, th = rng.normal(size=(3, 3))
    assert np.allclose(transport(a) @ transport(b), transport(a + b))
    # a small rotation th about point A moves point A + r by th x r
    tw = np.concatenate([np.zeros(3), th])
    assert np.allclose((transport(a) @ tw)[:3], np.cross(th, a))
    assert np.allclose(transport(a)[:3, 3:], -skew(a))


# --- section properties ----------------------------------------------------------------------

def test_torsion_constant_rectangle_published_values():
    a = 0.05
    assert torsion_constant_rect(a, a) / a**4 == pytest.approx(0.1406, abs=5e-5)  # square
    b = 0.02
    assert round(torsion_constant_rect(2 * b, b) / (2 * b * b**3), 3) == 0.229  # a = 2b
    assert round(torsion_constant_rect(b, 2 * b) / (2 * b * b**3), 3) == 0.229  # either order
    # thin strip: J -> a b^3 / 3, and Roark's a b^3 (1/3 - 0.21 (b/a)(1 - b^4/12a^4)) at a/b = 10
    assert torsion_constant_rect(1e4 * b, b) / (1e4 * b * b**3 / 3) == pytest.approx(1.0, abs=1e-4)
    roark = 10 * b * b**3 * (1 / 3 - 0.21 * 0.1 * (1 - 1e-4 / 12))
    assert torsion_constant_rect(10 * b, b) == pytest.approx(roark, rel=1e-3)


def test_torsion_constant_is_not_the_polar_moment():
    s = rect_section(0.045, 0.018)
    assert s.J < 0.45 * (s.Iy + s.Iz)  # the polar moment overstates a flat section's torsion
    assert rect_section(0.045, 0.018, J=1e-8).J == 1e-8  # explicit override
    c = circle_section(0.03)
    assert c.J == pytest.approx(c.Iy + c.Iz, rel=1e-15)
    t = tube_section(0.05, 0.04)
    assert t.J == pytest.approx(np.pi * (0.05**4 - 0.04**4) / 32, rel=1e-14)
    assert t.A == pytest.approx(np.pi * (0.05**2 - 0.04**2) / 4, rel=1e-14)
