"""Smoothing QP: OSQP (stiffplan's solver) against cvxpy with CLARABEL (a second method)."""
import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from planner.smoothing import second_difference, roughness, solve_qp


def _problem(N=40, seed=0, tight=True):
    rng = np.random.default_rng(seed)
    z_star = np.cumsum(rng.normal(0, 0.01, N))  # a rough 1-D joint path (scaled units)
    D2 = second_difference(N)
    mu = 0.05  # well conditioned, so two solvers can agree tightly
    P = 2.0 * (D2.T @ D2 + mu * sp.eye(N)).tocsc()
    qv = -2.0 * mu * z_star
    A = sp.eye(N).tocsc()
    lo = z_star - (0.002 if tight else 1.0)
    hi = z_star + (0.002 if tight else 1.0)
    return P, qv, A, lo, hi, z_star


def _cvxpy(P, qv, A, lo, hi):
    z = cp.Variable(P.shape[0])
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(P.toarray())) + qv @ z),
                      [A @ z >= lo, A @ z <= hi])
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    return z.value


def test_constrained_qp_matches_cvxpy():
    P, qv, A, lo, hi, z_star = _problem(tight=True)
    z, used, status = solve_qp(P, qv, A, lo, hi, eps=1e-9)
    assert used == 1  # the bounds are active, so OSQP was needed
    zc = _cvxpy(P, qv, A, lo, hi)
    np.testing.assert_allclose(z, zc, atol=1e-6)
    f = lambda v: 0.5 * v @ (P @ v) + qv @ v  # noqa: E731
    assert f(z) <= f(zc) + 1e-10
    assert roughness(z[:, None], 1.0) < roughness(z_star[:, None], 1.0)


def test_unconstrained_shortcut_matches_cvxpy():
    P, qv, A, lo, hi, _ = _problem(tight=False)
    z, used, _ = solve_qp(P, qv, A, lo, hi)
    assert used == 0
    np.testing.assert_allclose(z, _cvxpy(P, qv, A, lo, hi), atol=1e-7)
