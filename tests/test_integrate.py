"""The reusable integrator (dynamics.integrate) against exact solutions and against itself
(issue 8, item 6): CVODES and the implicit trapezoid on a linear system with a closed-form
solution, the mapaccum closed loop against a plain loop, tolerance halving on the axis example
(< 1 % change of the tracking error) and the fixed-step trapezoid against a tight CVODES run."""
import math

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from dynamics.axis import load_axis, simulate_axis
from dynamics.integrate import Cvodes, Trapezoid, closed_loop, period_step, run_segments

W, Z = 2 * math.pi * 60.0, 0.02  # a lightly damped 60 Hz mode, as a hydraulic axis has


def _oscillator():
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("p", 1)
    A = np.array([[0, 1], [-W**2, -2 * Z * W]])
    xdot = ca.mtimes(ca.DM(A), x) + ca.vertcat(0, p[0] * u)
    return ca.Function("osc", [x, u, p], [xdot]), A


def _exact(A, x0, b, u, t):
    """x(t) = e^{At} x0 + A^-1 (e^{At} - I) b u (constant input)."""
    E = expm(A * t)
    return E @ x0 + np.linalg.solve(A, (E - np.eye(2)) @ b) * u


@pytest.mark.parametrize("method, tol", [(Cvodes(abstol=1e-10, reltol=1e-10), 1e-7), (Trapezoid(substeps=4), 3e-3)])
def test_period_step_matches_the_exact_solution(method, tol):
    f, A = _oscillator()
    step = period_step(f, 0.002, 20, method)
    x0 = np.array([1e-3, 0.0])
    xf, X = step(x0, 0.5, 2.0)
    X = np.array(X)
    for k in range(20):
        ex = _exact(A, x0, np.array([0, 2.0]), 0.5, 0.002 * (k + 1) / 20)
        assert np.allclose(X[:, k], ex, rtol=0, atol=tol * np.abs(ex).max())
    assert np.allclose(np.array(xf).ravel(), X[:, -1])


def test_trapezoid_is_second_order():
    f, A = _oscillator()
    x0 = np.array([1e-3, 0.0])
    errs = []
    for sub in (1, 2, 4):
        X, _ = run_segments(f, x0, [(200, [0.0])], 1e-4, Trapezoid(substeps=sub), p=[1.0])
        errs.append(np.abs(X[0, -1] - _exact(A, x0, np.zeros(2), 0.0, 0.02)[0]))
    print("trapezoid errors at dt = 1e-4, 5e-5, 2.5e-5:", errs)
    assert errs[0] / errs[1] == pytest.approx(4, rel=0.1) and errs[1] / errs[2] == pytest.approx(4, rel=0.1)


@pytest.mark.parametrize("method", [Cvodes(), Trapezoid()])
def test_closed_loop_mapaccum_equals_a_python_loop(method):
    f, _ = _oscillator()
    step = period_step(f, 0.002, 4, method)
    xs, rs, ps = ca.SX.sym("x", 2), ca.SX.sym("r"), ca.SX.sym("p", 1)
    ctrl = ca.Function("c", [xs, rs, ps], [500.0 * (rs - xs[0]) - 2.0 * xs[1]])
    sim = closed_loop(step, ctrl, 30)
    R = np.linspace(0, 1e-3, 30)[None, :]
    X, U = sim([0.0, 0.0], R, 3.0)
    x = np.zeros(2)
    cols, us = [], []
    for k in range(30):
        u = float(ctrl(x, R[0, k], 3.0))
        xf, Xk = step(x, u, 3.0)
        cols.append(np.array(Xk))
        us.append(u)
        x = np.array(xf).ravel()
    assert np.allclose(np.array(X), np.hstack(cols), rtol=1e-12, atol=1e-15)
    assert np.allclose(np.array(U).ravel(), us, rtol=1e-12)


EXAMPLE = "examples/axis/moog_30_417.toml"


def _run(spec, **solver):
    s = spec.model_copy(update={"solver": spec.solver.model_copy(update=solver)})
    return simulate_axis(s, 1.0)


def test_halving_the_tolerances_changes_the_tracking_error_by_less_than_one_percent():
    spec = load_axis(EXAMPLE)
    a = _run(spec, abstol=1e-8, reltol=1e-8)
    b = _run(spec, abstol=5e-9, reltol=5e-9)
    ea, eb = a.metrics.tracking_error_rms_m, b.metrics.tracking_error_rms_m
    print(f"tracking error rms: tol 1e-8 {ea:.9e} m, tol 5e-9 {eb:.9e} m, change {abs(ea - eb) / eb:.2e}")
    assert abs(ea - eb) < 0.01 * eb
    assert np.max(np.abs(a.position - b.position)) < 1e-6


def test_fixed_step_trapezoid_against_tight_cvodes():
    spec = load_axis(EXAMPLE)
    ref = _run(spec, abstol=1e-11, reltol=1e-11)
    tr = _run(spec, method="trapezoid")
    step = spec.control.step_to_m - spec.x0
    dx = np.max(np.abs(tr.position - ref.position)) / step
    dp = max(np.max(np.abs(tr.p_piston - ref.p_piston)), np.max(np.abs(tr.p_rod - ref.p_rod))) / spec.supply.pressure_pa
    de = abs(tr.metrics.tracking_error_rms_m - ref.metrics.tracking_error_rms_m) / ref.metrics.tracking_error_rms_m
    print(f"trapezoid (1e-4 s steps) vs CVODES 1e-11: position {dx:.2e} of the step, pressure {dp:.2e} of p_s, "
          f"tracking error {de:.2e}")
    assert dx < 1e-3 and dp < 1e-3 and de < 1e-3


def test_jit_compiled_trapezoid_equals_the_interpreted_one():
    f, _ = _oscillator()
    x0 = np.array([1e-3, 0.0])
    a, _ = run_segments(f, x0, [(50, [0.3])], 1e-4, Trapezoid(), p=[1.0])
    b, _ = run_segments(f, x0, [(50, [0.3])], 1e-4, Trapezoid(jit=True), p=[1.0])
    assert np.allclose(a, b, rtol=1e-12, atol=1e-18)
