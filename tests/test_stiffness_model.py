"""System-wide stiffness (thesis Eq. 36-55) against independent computations.

The Stewart and hybrid stiffness are checked by a route that shares none of the model's
algebra: every spring of the description is loaded in a nonlinear mechanism (pinocchio serial
FK, exact leg geometry, foot points free to move), a small wrench is applied at the TCP, the
static equilibrium is solved numerically (Newton on the total potential energy with
finite-difference derivatives of the geometry), and the TCP displacement is compared with K^-1 w.
"""
import math

import numpy as np
import pytest

from dynamics import stewart
from dynamics.kinematics import serial_fk
from dynamics.spatial import rpy_to_matrix, skew
from stiffness import indices
from stiffness.foot import ujoint_frame
from stiffness.limb import crank_geometry, crank_joint_stiffness, cylinder_stiffness
from stiffness.expressions import foot_frames
from dynamics.reference import POINT_A_P, POINT_A_R, Q_A


def test_limb_stiffness_hand_calculation_at_stroke_ends(robot):
    """Eq. 36 at x = 0 and x = stroke, written out by hand with the iwr leg's numbers."""
    c = robot.stewart.leg
    A1 = math.pi * 0.05**2 / 4
    A2 = math.pi * (0.05**2 - 0.028**2) / 4
    Bw, Bc, Bh = 2.2e9, 4.0e10, 1.0e9
    V0, Vh, s = 2.0e-5, 8.0e-5, 0.33
    # x = 0: chamber 1 holds only dead + hose volume, chamber 2 the full swept volume
    k0 = A1**2 / ((V0 + Vh) / Bw + V0 / Bc + Vh / Bh) + \
        A2**2 / ((A2 * s + V0 + Vh) / Bw + (A2 * s + V0) / Bc + Vh / Bh)
    ks = A1**2 / ((A1 * s + V0 + Vh) / Bw + (A1 * s + V0) / Bc + Vh / Bh) + \
        A2**2 / ((V0 + Vh) / Bw + V0 / Bc + Vh / Bh)
    assert cylinder_stiffness(c, 0.0) == pytest.approx(k0, rel=1e-12)
    assert cylinder_stiffness(c, s) == pytest.approx(ks, rel=1e-12)
    # mid stroke is softer than either end (convex in x: one chamber long, the other short)
    assert cylinder_stiffness(c, s / 2) < min(k0, ks)


def test_thesis_eq36_special_case(robot):
    """With no dead volume the generalised formula is exactly Eq. 36."""
    c = robot.stewart.leg.model_copy(update={"dead_volume": (0.0, 0.0), "hose_volume": (5e-5, 5e-5)})
    A1, A2, l, Vh = c.area_piston, c.area_rod_side, c.stroke, 5e-5
    Bw, Bc, Bh = c.bulk_modulus_fluid, c.bulk_modulus_cylinder, c.bulk_modulus_hose
    x = 0.12
    eq36 = A1**2 / ((A1 * x + Vh) / Bw + A1 * x / Bc + Vh / Bh) + \
        A2**2 / ((A2 * (l - x) + Vh) / Bw + A2 * (l - x) / Bc + Vh / Bh)
    assert cylinder_stiffness(c, x) == pytest.approx(eq36, rel=1e-13)


def test_tipping_lever_is_derivative_of_cylinder_length(robot):
    """Eq. 48: dc = d dtheta, so d must equal |dc/dtheta| (finite differences of the geometry)."""
    j = robot.serial.joints[3]
    f = lambda a: crank_geometry(j.stiffness, j.axis, a, math.sin, math.cos, math.sqrt)
    for a in np.radians([-88, -70, -42]):
        h = 1e-6
        dcda = (f(a + h)[0] - f(a - h)[0]) / (2 * h)
        assert f(a)[1] == pytest.approx(abs(dcda), rel=1e-7)
        k3 = crank_joint_stiffness(j.stiffness, j.axis, a, math.sin, math.cos, math.sqrt)
        c, d = f(a)
        assert k3 == pytest.approx(d**2 * cylinder_stiffness(j.stiffness.cylinder, c - 0.49), rel=1e-12)


def _exp(w):
    th = np.linalg.norm(w)
    K = skew(w)
    if th < 1e-15:
        return np.eye(3) + K
    return np.eye(3) + math.sin(th) / th * K + (1 - math.cos(th)) / th**2 * K @ K


def _log(R):
    c = np.clip((np.trace(R) - 1) / 2, -1, 1)
    th = math.acos(c)
    W = (R - R.T) / 2
    w = np.array([W[2, 1], W[0, 2], W[1, 0]])
    return w if th < 1e-12 else w * th / math.sin(th)


def _foot_compliance_numpy(fc, frame, s):
    """Foot compliance at the U-joint centre (Eq. 30-35), numpy, for the equilibrium model."""
    xb, yb, zb = frame
    xu, _, zu = ujoint_frame(frame, s)  # the one definition of the U-joint frame
    ru = fc.h_u * xu
    J = np.column_stack([xu, zu, yb, zb, np.cross(xb, ru), np.cross(zb, ru)])
    C = np.zeros((6, 6))
    C[:2, :2] = np.linalg.inv(fc.k_u)
    C[2:, 2:] = np.linalg.inv(fc.k_m)
    return J @ C @ J.T


class Mechanism:
    """The compliant hybrid robot at one configuration, for the equilibrium solution."""

    def __init__(self, robot, model, kin, q, p_tool, R_tool, serial_flexible=True):
        self.robot, self.kin, self.q = robot, kin, np.asarray(q, float)
        self.p_tool, self.R_tool = p_tool, R_tool
        self.flex = serial_flexible
        st = robot.stewart
        self.a, self.b = st.a, st.b
        Rt = rpy_to_matrix(robot.tool.rpy)
        self.pt5 = np.asarray(robot.tool.origin)
        self.Rt = Rt
        R4, p4 = serial_fk(kin.serial, self.q)
        R5 = R_tool @ Rt.T
        p5 = p_tool - R5 @ self.pt5
        self.R45, self.p45 = R4.T @ R5, R4.T @ (p5 - p4)
        self.L0, s = stewart.inverse_kinematics(self.a, self.b, self.R45, self.p45)
        res = model.evaluate(self.q[None], p_tool, R_tool)
        self.k_hy = res.k_hy[0]
        self.k_joint = res.k_joint[0]
        frames = foot_frames(self.a)
        self.K_ft = [np.linalg.inv(_foot_compliance_numpy(model.foot, frames[i], s[i])) for i in range(6)]
        n = robot.n_serial if serial_flexible else 0
        self.n = n
        self.nz = n + 6 + 18

    def split(self, z):
        n = self.n
        return z[:n], z[n:n + 3], z[n + 3:n + 6], z[n + 6:].reshape(6, 3)

    def tool_twist(self, z):
        dq, dp, dth, _ = self.split(z)
        q = self.q.copy()
        q[: self.n] += dq
        R4, p4 = serial_fk(self.kin.serial, q)
        R45 = _exp(dth) @ self.R45
        p45 = self.p45 + dp
        R5, p5 = R4 @ R45, p4 + R4 @ p45
        Rt, pt = R5 @ self.Rt, p5 + R5 @ self.pt5
        return np.concatenate([pt - self.p_tool, _log(Rt @ self.R_tool.T)])

    def deformations(self, z):
        dq, dp, dth, df = self.split(z)
        R45 = _exp(dth) @ self.R45
        up = self.p45 + dp + self.b @ R45.T
        ell = np.linalg.norm(up - (self.a + df), axis=1)
        return np.concatenate([dq, ell - self.L0, df.ravel()])

    def spring_matrix(self):
        from scipy.linalg import block_diag
        return block_diag(np.diag(self.k_joint[: self.n]) if self.n else np.zeros((0, 0)),
                          np.diag(self.k_hy), *self.K_ft)

    def solve(self, w, iters=6, h=1e-7):
        Kd = self.spring_matrix()
        z = np.zeros(self.nz)

        def jac(fun, z):
            cols = []
            for k in range(self.nz):
                e = np.zeros(self.nz)
                e[k] = h
                cols.append((fun(z + e) - fun(z - e)) / (2 * h))
            return np.column_stack(cols)

        for _ in range(iters):
            g = self.deformations(z)
            Jg = jac(self.deformations, z)
            Jd = jac(self.tool_twist, z)
            grad = Jg.T @ Kd @ g - Jd.T @ w
            H = Jg.T @ Kd @ Jg
            z = z - np.linalg.solve(H, grad)
        return self.tool_twist(z)


@pytest.mark.parametrize("serial_flexible", [False, True])
def test_stiffness_matches_static_equilibrium(robot, stiffness_model, kin, serial_flexible):
    q = Q_A + np.array([0.01, -0.02, 0.05, 0.03])
    mech = Mechanism(robot, stiffness_model, kin, q, POINT_A_P, POINT_A_R, serial_flexible)
    res = stiffness_model.evaluate(q[None], POINT_A_P, POINT_A_R)
    K = res.K[0] if serial_flexible else res.K_stewart[0]
    rng = np.random.default_rng(7)
    for _ in range(3):
        # ~1 N / 0.1 N m: deflections of ~1e-7 m, far in the linear range
        w = np.concatenate([rng.normal(0, 1.0, 3), rng.normal(0, 0.1, 3)])
        d_eq = mech.solve(w)
        d_K = np.linalg.solve(K, w)
        np.testing.assert_allclose(d_eq, d_K, rtol=2e-5, atol=2e-5 * np.abs(d_K).max())


def test_stiffness_symmetric_positive_definite(robot, stiffness_model):
    q = Q_A + np.random.default_rng(4).normal(0, 0.02, (50, 4))
    res = stiffness_model.evaluate(q, POINT_A_P, POINT_A_R)
    for K in (res.K, res.K_stewart):
        np.testing.assert_allclose(K, np.swapaxes(K, 1, 2), rtol=0, atol=1e-9 * np.abs(K).max())
        assert np.all(np.linalg.eigvalsh(K)[:, 0] > 0)
    # the serial joints only add compliance: K_stewart - K is positive semidefinite
    ev = np.linalg.eigvalsh(res.K_stewart - res.K)
    assert np.all(ev[:, 0] > -1e-8 * np.abs(res.K_stewart).max())


def test_serial_joint_springs(robot, stiffness_model):
    res = stiffness_model.evaluate(Q_A[None], POINT_A_P, POINT_A_R)
    kj = res.k_joint[0]
    assert kj[0] == pytest.approx(8.0e7)
    area = math.pi * 0.032**2 / 4
    assert kj[1] == pytest.approx(1 / (1 / 5e8 + (0.1 + Q_A[1]) / (2.1e11 * area)), rel=1e-12)
    assert kj[2] == pytest.approx(1.5e7)


def test_indices_against_compliance(robot, stiffness_model):
    res = stiffness_model.evaluate(Q_A[None], POINT_A_P, POINT_A_R)
    K = res.K
    C = np.linalg.inv(K[0])
    # translational index: the Schur complement is the inverse of the compliance's force block
    assert indices.translational(K)[0] == pytest.approx(1 / np.linalg.eigvalsh(C[:3, :3])[-1], rel=1e-9)
    w = indices.tool_wrench(POINT_A_R)
    assert np.linalg.norm(w[0:3] if w.ndim == 1 else w[0, :3]) == pytest.approx(5000.0)
    assert indices.deflection(K, w[None])[0] == pytest.approx(np.linalg.norm((C @ w)[:3]), rel=1e-10)
    assert indices.min_eig(K)[0] == pytest.approx(np.linalg.eigvalsh(K[0])[0])
