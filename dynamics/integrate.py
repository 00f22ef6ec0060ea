"""Stiff integration of a CasADi ODE between control samples, and closed loops run with mapaccum.

The plant is a CasADi Function ``rhs(x, u, p) -> xdot`` (x: nx states, u: nu inputs held
constant over a control period = zero-order hold, p: np parameters, np may be 0). Two schemes:

- :class:`Cvodes` (default): SUNDIALS CVODES (variable-order BDF, Newton with the exact
  Jacobian CasADi derives from ``rhs``), tolerances abstol = reltol = 1e-8 by default.
  Accurate, but every control period restarts the multistep method: about 0.2 ms per 2 ms
  period for the 6-state servo axis (about 10x real time, benchmarks/bench_simulation.py).
- :class:`Trapezoid`: fixed-step implicit trapezoid (A-stable, 2nd order) with ``substeps``
  steps per output sample and ``newton_iterations`` full Newton iterations per step (exact
  Jacobian, Euler predictor, linear systems by ``sparse_gauss_solve``), built in SX;
  ``jit=True`` compiles the sample step with gcc (in the system temporary directory). On the
  axis with 1e-4 s steps: about 30x real time interpreted, 50-100x compiled; within 2e-5 of
  the step in position and 2e-4 of p_s in pressure of a CVODES run at 1e-11
  (tests/test_integrate.py). Its step must resolve the fastest lightly damped mode
  (1e-4 s for 40-60 Hz hydraulic modes: a 5e-4 s step drifts by 2 % in 0.2 s).

API
---
``period_step(rhs, period, n_samples, method) -> step``
    ``step(x0, u, p) -> (xf, X)``: one control period of length ``period`` [s] with u held;
    X (nx x n_samples) holds the states at period * (k + 1) / n_samples, k = 0..n_samples-1
    (so X[:, -1] == xf).
``closed_loop(step, controller, n_periods) -> sim``
    ``controller(x, r, p) -> u`` (a CasADi Function, evaluated at the start of each period on
    the state there = sampled control with zero-order hold); ``sim(x0, R, p) -> (X, U)`` with R
    (nr x n_periods) the reference of each period, X (nx x n_periods * n_samples) the sampled
    states (time period * (j + 1) / n_samples for column j) and U (nu x n_periods) the held
    inputs. Built with ``Function.mapaccum``: no Python loop over periods.
``run_segments(rhs, x0, segments, sample_period, method, p) -> (X, U)``
    Continuous-time runs (controller inside ``rhs``): ``segments`` is a sequence of
    (n_samples, u) pairs, u held over n_samples * sample_period; one CVODES call per segment
    (or one mapaccum of trapezoid samples). Returns X (nx x total samples, the state at the end
    of each sample) and U (nu x total samples).

``trapezoid_sample(rhs, h, method) -> sample``, ``sparse_gauss_solve(A, b)``: the pieces of the
    trapezoid, reusable on their own.

CasADi 3.8.2 note: a mapped function with an empty (0 x 1) input makes ``mapaccum``'s
construction superlinear in N (1.5 s at N = 1500); ``closed_loop`` and ``run_segments`` leave
an empty p out of the mapped function.
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from collections.abc import Sequence

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from dynamics.solver_status import integrator_failed


@dataclass(frozen=True)
class Cvodes:
    """CVODES settings: absolute/relative tolerance, step budget per call."""

    abstol: float = 1e-8
    reltol: float = 1e-8
    max_num_steps: int = 100000

    def options(self) -> dict:
        return {"abstol": self.abstol, "reltol": self.reltol, "max_num_steps": self.max_num_steps,
                "show_eval_warnings": False}


@dataclass(frozen=True)
class Trapezoid:
    """Implicit trapezoid settings: steps per output sample, Newton iterations per step, jit."""

    substeps: int = 1
    newton_iterations: int = 2
    jit: bool = False
    linear_solver: str = "gauss"  # "gauss" (see sparse_gauss_solve) | "qr" (CasADi's symbolic solve)

    def __post_init__(self) -> None:
        if self.substeps < 1 or self.newton_iterations < 1:
            raise ValueError("Trapezoid needs substeps >= 1 and newton_iterations >= 1")
        if self.linear_solver not in ("gauss", "qr"):
            raise ValueError(f"Trapezoid.linear_solver must be 'gauss' or 'qr', got {self.linear_solver!r}")


def sparse_gauss_solve(A: ca.SX, b: ca.SX) -> ca.SX:
    """Solve A x = b symbolically by Gaussian elimination without pivoting, skipping structural
    zeros. For the Newton matrix I - dt/2 df/dx of a small step the diagonal dominates, so no
    pivoting is needed; on the hydraulic axis it has 292 operations against 654 for CasADi's
    symbolic QR solve, and it is more accurate when rows have very different scales (pressures in
    Pa next to positions in m: the QR solve lost 4 digits there, this one matches LAPACK's LU).
    """
    n = A.shape[0]
    a = [[A[i, j] for j in range(n)] for i in range(n)]
    nz = [[not ca.SX(a[i][j]).is_zero() for j in range(n)] for i in range(n)]
    y = [b[i] for i in range(n)]
    for k in range(n):
        for i in range(k + 1, n):
            if not nz[i][k]:
                continue
            m = a[i][k] / a[k][k]
            for j in range(k + 1, n):
                if nz[k][j]:
                    a[i][j] = a[i][j] - m * a[k][j]
                    nz[i][j] = True
            y[i] = y[i] - m * y[k]
    x = [None] * n
    for i in reversed(range(n)):
        acc = y[i]
        for j in range(i + 1, n):
            if nz[i][j]:
                acc = acc - a[i][j] * x[j]
        x[i] = acc / a[i][i]
    return ca.vertcat(*x)


Method = Cvodes | Trapezoid


def _sizes(rhs: ca.Function) -> tuple[int, int, int]:
    if rhs.n_in() != 3 or rhs.n_out() != 1:
        raise ValueError(f"rhs must be a Function (x, u, p) -> xdot, got {rhs.n_in()} inputs / {rhs.n_out()} outputs")
    return rhs.size1_in(0), rhs.size1_in(1), rhs.size1_in(2)


def trapezoid_sample(rhs: ca.Function, h: float, method: Trapezoid) -> ca.Function:
    """One output sample of length h [s]: ``method.substeps`` implicit trapezoid steps of h/substeps,
    x_{k+1} = x_k + dt/2 (f(x_k) + f(x_{k+1})), each solved by Newton from an explicit Euler
    predictor. Returns ``sample(x, u, p) -> x_next`` (SX, optionally jit-compiled)."""
    nx, nu, npar = _sizes(rhs)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    p = ca.SX.sym("p", npar)
    dt = h / method.substeps
    y = ca.SX.sym("y", nx)
    fy = rhs(y, u, p)
    newton = ca.Function("trap_newton", [y, u, p], [ca.SX.eye(nx) - 0.5 * dt * ca.jacobian(fy, y), fy])
    xk = x
    for _ in range(method.substeps):
        fk = rhs(xk, u, p)
        xn = xk + dt * fk
        for _ in range(method.newton_iterations):
            J, fn = newton(xn, u, p)
            res = xn - xk - 0.5 * dt * (fk + fn)
            xn = xn - (sparse_gauss_solve(J, res) if method.linear_solver == "gauss" else ca.solve(J, res))
        xk = xn
    # the generated C source and object go to the system temporary directory, not the cwd
    opts = {"jit": True, "compiler": "shell", "jit_name": "stiffplan_jit",
            "jit_options": {"flags": ["-O2"], "verbose": False, "directory": tempfile.gettempdir() + os.sep}} \
        if method.jit else {}
    return ca.Function("trapezoid_sample", [x, u, p], [xk], opts)


def period_step(rhs: ca.Function, period: float, n_samples: int, method: Method = Cvodes()) -> ca.Function:
    """One control period with the input held: ``step(x0, u, p) -> (xf, X)`` (see module doc)."""
    nx, nu, npar = _sizes(rhs)
    if not period > 0 or n_samples < 1:
        raise ValueError(f"period must be > 0 and n_samples >= 1, got {period}, {n_samples}")
    x0 = ca.MX.sym("x0", nx)
    u = ca.MX.sym("u", nu)
    p = ca.MX.sym("p", npar)
    if isinstance(method, Cvodes):
        xs = ca.MX.sym("x", nx)
        us = ca.MX.sym("u", nu + npar)
        ode = rhs(xs, us[:nu], us[nu:])
        grid = [period * (k + 1) / n_samples for k in range(n_samples)]
        integ = ca.integrator("cvodes_period", "cvodes", {"x": xs, "p": us, "ode": ode}, 0.0, grid, method.options())
        X = integ(x0=x0, p=ca.vertcat(u, p))["xf"]
    else:
        sample = trapezoid_sample(rhs, period / n_samples, method)
        cols, xk = [], x0
        for _ in range(n_samples):
            xk = sample(xk, u, p)
            cols.append(xk)
        X = ca.horzcat(*cols)
    return ca.Function("period_step", [x0, u, p], [X[:, -1], X], ["x0", "u", "p"], ["xf", "X"])


def closed_loop(step: ca.Function, controller: ca.Function, n_periods: int) -> ca.Function:
    """Sampled closed loop over ``n_periods`` periods with mapaccum: ``sim(x0, R, p) -> (X, U)``."""
    nx = step.size1_in(0)
    nr = controller.size1_in(1)
    npar = step.size1_in(2)
    x = ca.MX.sym("x", nx)
    r = ca.MX.sym("r", nr)
    p = ca.MX.sym("p", npar)
    u = controller(x, r, p)
    xf, X = step(x, u, p)
    x0 = ca.MX.sym("x0", nx)
    R = ca.MX.sym("R", nr, n_periods)
    if npar == 0:
        # an empty parameter input makes mapaccum's construction superlinear in N (1.5 s at
        # N = 1500 against 0.07 s without it in CasADi 3.8.2): leave it out of the mapped function
        one = ca.Function("one_period", [x, r], [xf, X, u], {"allow_free": True})
        acc = one.mapaccum("closed_loop_acc", n_periods, [0], [0])
        _, Xs, Us = acc(x0, R)
    else:
        one = ca.Function("one_period", [x, r, p], [xf, X, u])
        acc = one.mapaccum("closed_loop_acc", n_periods, [0], [0])
        _, Xs, Us = acc(x0, R, ca.repmat(p, 1, n_periods))
    return ca.Function("closed_loop", [x0, R, p], [Xs, Us], ["x0", "R", "p"], ["X", "U"])


def run_segments(rhs: ca.Function, x0: ArrayLike, segments: Sequence[tuple[int, Sequence[float]]], sample_period: float,
                 method: Method = Cvodes(), p: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time run with piecewise-constant input (see module doc): returns (X, U) arrays."""
    nx, nu, npar = _sizes(rhs)
    p = np.zeros(npar) if p is None else np.asarray(p, dtype=float).reshape(npar)
    x = np.asarray(x0, dtype=float).reshape(nx)
    Xs, Us = [], []
    sample = trapezoid_sample(rhs, sample_period, method) if isinstance(method, Trapezoid) else None
    for n, u in segments:
        if n <= 0:
            continue
        u = np.asarray(u, dtype=float).reshape(nu)
        if sample is None:
            grid = [sample_period * (k + 1) for k in range(n)]
            xs = ca.MX.sym("x", nx)
            us = ca.MX.sym("u", nu + npar)
            integ = ca.integrator("cvodes_segment", "cvodes", {"x": xs, "p": us, "ode": rhs(xs, us[:nu], us[nu:])},
                                  0.0, grid, method.options())
            try:
                X = np.array(integ(x0=x, p=np.concatenate([u, p]))["xf"])
            except RuntimeError as e:  # an interrupt inside CVODES arrives as one (dynamics.solver_status)
                raise integrator_failed(e, f"CVODES failed in a segment of {n} samples") from None
        else:
            if npar == 0:  # see closed_loop: no empty input in a mapaccum
                xs_, us_ = ca.MX.sym("x", nx), ca.MX.sym("u", nu)
                acc = ca.Function("sample_np", [xs_, us_],
                                  [sample(xs_, us_, ca.MX(0, 1))]).mapaccum("samples", n, [0], [0])
                X = np.array(acc(x, np.tile(u[:, None], (1, n))))
            else:
                acc = sample.mapaccum("samples", n, [0], [0])
                X = np.array(acc(x, np.tile(u[:, None], (1, n)), np.tile(p[:, None], (1, n))))
        X = X.reshape(nx, n)
        Xs.append(X)
        Us.append(np.tile(u[:, None], (1, n)))
        x = X[:, -1]
    if not Xs:
        return np.zeros((nx, 0)), np.zeros((nu, 0))
    return np.hstack(Xs), np.hstack(Us)
