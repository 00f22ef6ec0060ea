"""One U-joint frame for the foot MSA and the system model (thesis Eq. 18-35).

Independent route: the WHOLE foot -- the 6 bearing-house elements and the 7 U-joint elements --
is assembled as ONE matrix-structural-analysis model directly in the Stewart base frame X4 for a
given leg direction s (every node and element reference vector rotated there: the bearing house
by its frame b, the U-joint by its frame u, which turns about the shaft with the leg), the
shaft is a rigid body tying the U-joint's clamp (ground g0 of the U-joint table) to bearing-house
node 3 (thesis: "the shaft ... can be regarded as rigid", Eq. 23-24), and the model is condensed
onto the translations of U-joint node 6 (zero moments there: the leg applies a pure force). Its
3x3 compliance is compared with the system model's foot compliance (stiffness.expressions.
foot_compliance_casadi, the virtual-joint composition of the condensed k_u and k_m, Eq. 30-35).

The whole-foot MSA encodes the two load assumptions the thesis makes when it condenses the parts,
and nothing else of the VJM:
- Eq. 25: the bearing house carries no f_x (in frame b; "the force f_bearh,x acting on the base
  frame causes no deformation", publication II) and no m_y (free shaft rotation). The shaft is
  held along x_b by the base at m (so the bearing house never sees f_x), and the shaft rotation
  about y_b is locked to the bearing house: for forces at node 6, which lies on the shaft axis,
  the moment about that axis is zero, so locking it changes nothing (checked below by the
  in-plane equality, which would fail otherwise).
- Eq. 29: the force on node 6 lies in the x_u-z_u plane (the plane of the leg and the shaft,
  normal to the cross pin). The VJM therefore treats the U-joint as rigid along y_u (the pin
  axis); the whole-foot MSA does not. So the in-plane 2x2 block must agree exactly, and the full
  3x3 differs by exactly c_yy y_u y_u^T, c_yy the U-joint's own compliance along its pin at
  node 6 (the default fork is mirror-symmetric about x_u-z_u, so there is no x-y or z-y term).
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from dynamics.spatial import block_rotation
from stiffness.foot import foot_constants, load_foot_specs, ujoint_frame, ujoint_stiffness
from stiffness.expressions import foot_frames, foot_compliance_casadi
from stiffness.msa import Element, assemble, condense, section_from_spec
from stiffness.vjm import transport

APEX = 2  # bearing-house node 3 (0-based index), where the shaft bears (Eq. 21)
CROSS = 5  # U-joint node 6 (0-based index), the cross centre where the leg attaches


def _elements(spec, R, node_of, ground_of):
    """Elements of a BeamFrameSpec with their reference vectors rotated by R and their ends
    renumbered: node k -> node_of(k), ground "gk" -> ground_of(k) (an int node or a ground name)."""
    secs = {n: section_from_spec(s) for n, s in spec.sections.items()}
    out = []
    for e in spec.elements:
        ends = [node_of(v) if isinstance(v, int) else ground_of(int(v[1:])) for v in (e.i, e.j)]
        mat = spec.materials[e.material]
        out.append(Element(i=ends[0], j=ends[1], E=mat.E, G=mat.G, section=secs[e.section],
                           ref=tuple(R @ np.asarray(e.ref, float))))
    return out


def whole_foot_compliance(bh, uj, Rb: np.ndarray, Ru: np.ndarray) -> np.ndarray:
    """3x3 translational compliance [m/N] at U-joint node 6, in X4, of the assembled foot.

    bh, uj: BeamFrameSpecs of the bearing house (frame b) and the U-joint (frame u), both with
    their origin at the virtual point m; Rb, Ru: columns = the frame axes in X4. Nodes are
    placed at R p (m at the X4 origin: the compliance does not depend on where m is).
    """
    nb, nu, ng = len(bh.nodes), len(uj.nodes), len(uj.ground)
    nodes = np.vstack([np.asarray(bh.nodes) @ Rb.T, np.asarray(uj.nodes) @ Ru.T,
                       np.asarray(uj.ground) @ Ru.T])  # U-joint clamps become shaft nodes
    ground = np.asarray(bh.ground) @ Rb.T
    els = _elements(bh, Rb, lambda k: k, lambda k: f"g{k}")
    els += _elements(uj, Ru, lambda k: nb + k, lambda k: nb + nu + k)
    K = assemble(nodes, els, ground)
    # Rigid shaft: node 3 -> m (Eq. 24, r = m - p_3), held along x_b at m (Eq. 25), then m -> clamp.
    sel = np.diag([0.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    Tb = block_rotation(Rb, 2)
    S = Tb @ sel @ Tb.T @ transport(-nodes[APEX])
    n_free = 6 * (nb + nu)
    G = np.zeros((K.shape[0], n_free))
    G[:n_free, :n_free] = np.eye(n_free)
    for k in range(ng):
        p = nodes[nb + nu + k]
        G[6 * (nb + nu + k):6 * (nb + nu + k + 1), 6 * APEX:6 * APEX + 6] = transport(p) @ S
    Kr = G.T @ K @ G
    keep = [6 * (nb + CROSS) + d for d in range(3)]
    return np.linalg.inv(condense(Kr, keep))


def _legs_at_point_a(robot):
    """Leg unit vectors (6, 3) in X4 at point A with the thesis optimum joints (tests.conftest)."""
    from dynamics.hybrid import hybrid_ik_casadi
    from dynamics.reference import POINT_A_P, POINT_A_R, Q_A
    ik = hybrid_ik_casadi(robot, ca.DM(Q_A), ca.DM(POINT_A_P), ca.DM(POINT_A_R))
    return np.array(ca.evalf(ik.s)).T


def _directions(robot):
    rng = np.random.default_rng(7)
    extra = rng.normal(size=(4, 3))
    extra[:, 2] = np.abs(extra[:, 2]) + 0.3  # legs lean upwards from the base
    extra /= np.linalg.norm(extra, axis=1, keepdims=True)
    a = robot.stewart.a
    frames = foot_frames(a)
    legs = _legs_at_point_a(robot)
    cases = [(frames[i], legs[i]) for i in range(6)]
    cases += [(frames[i % 6], s) for i, s in enumerate(extra)]
    return cases


@pytest.fixture(scope="module")
def setup(robot):
    bh, uj = robot.stewart.foot.bearing_house, robot.stewart.foot.ujoint
    return bh, uj, foot_constants(bh, uj), _directions(robot)


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def test_whole_foot_msa_equals_system_model_in_the_leg_plane(setup):
    bh, uj, fc, cases = setup
    worst = 0.0
    for frame, s in cases:
        Rb = np.column_stack(frame)
        xu, yu, zu = ujoint_frame(frame, s)
        Ru = np.column_stack([xu, yu, zu])
        C_msa = whole_foot_compliance(bh, uj, Rb, Ru)
        C_sys = np.array(foot_compliance_casadi(fc, frame, ca.DM(s)))
        E = np.column_stack([xu, zu])  # the plane of the leg and the shaft (Eq. 29)
        worst = max(worst, _rel(E.T @ C_sys @ E, E.T @ C_msa @ E))
        # the quantity the Stewart model uses (Eq. 44-45): the foot's compliance along the leg
        assert s @ C_sys @ s == pytest.approx(s @ C_msa @ s, rel=1e-9)
    print(f"max relative difference of the in-plane 2x2 foot compliance: {worst:.2e}")
    assert worst < 1e-9


def test_whole_foot_msa_differs_only_by_the_pin_axis_compliance(setup):
    bh, uj, fc, cases = setup
    K6, _, _ = ujoint_stiffness(uj)
    c_yy = np.linalg.inv(K6)[1, 1]  # U-joint alone, node 6 along its pin y_u, all else unloaded
    for frame, s in cases:
        xu, yu, zu = ujoint_frame(frame, s)
        C_msa = whole_foot_compliance(bh, uj, np.column_stack(frame), np.column_stack([xu, yu, zu]))
        C_sys = np.array(foot_compliance_casadi(fc, frame, ca.DM(s)))
        assert _rel(C_sys + c_yy * np.outer(yu, yu), C_msa) < 1e-9


def test_ujoint_frame_follows_the_leg_about_the_shaft(setup):
    """x_u is the shaft y_b; the leg lies in the x_u-z_u plane, normal to the cross pin y_u;
    the frame is right-handed."""
    _, _, _, cases = setup
    for frame, s in cases:
        xu, yu, zu = ujoint_frame(frame, s)
        R = np.column_stack([xu, yu, zu])
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-14) and np.linalg.det(R) > 0
        assert np.allclose(xu, frame[1])
        assert abs(s @ yu) < 1e-14 and s @ zu > 0


def test_ujoint_node_6_lies_on_the_shaft(robot):
    """The cross centre lies on the shaft axis x_u (Eq. 30: r_u along the shaft), so forces at
    node 6 load neither the shaft's nor the pin's free rotation."""
    uj = robot.stewart.foot.ujoint
    p6 = np.asarray(uj.nodes[CROSS])
    assert np.allclose(p6[1:], 0.0) and p6[0] > 0.0
    g = np.asarray(uj.ground)
    assert np.allclose(g[:, 1:], 0.0) and np.all(g[:, 0] < 0.0)  # the shaft stub is on the axis


def test_snippet_and_robot_file_have_the_same_foot(robot):
    bh, uj = load_foot_specs()
    assert bh == robot.stewart.foot.bearing_house and uj == robot.stewart.foot.ujoint
