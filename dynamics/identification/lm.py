"""Modified Levenberg-Marquardt training of a network for the unknown part of a system from the
whole system's input-output data (thesis sec. 4.3.2, Eq. 81-92).

The whole system's model is o = f(y) with y = NN(x) the unknown part's outputs and f the known
part (closing over each sample's own data). The error of the whole system E_o = o^t - o (Eq. 83
with the system's outputs), M = d(o^t - o)/dy = -df/dy (Eq. 86, analytic when f gives it, else by
central differences of f: "computed discretely"), J_Y = dy/dw (Eq. 87), J_o = M J_Y (Eq. 89); the
batch stacks E_o and J_o of every sample (Eq. 91-92) and the weights move by Eq. 90,

    W_{k+1} = W_k - (J_B^T J_B + mu I)^-1 J_B^T E_B.

The damping mu follows the Levenberg-Marquardt rule (sec. 4.3.2 A: "when the updating error
increases, the combination coefficient mu increases"): a step that lowers the batch's sum of
squared errors is taken and mu is divided by 10; one that does not is refused and mu is
multiplied by 10 and the step tried again. Training stops when mu exceeds its maximum 1e15 (the
thesis's stop, sec. 4.3.3 C), after ``max_iter`` iterations, or at ``rms_goal``.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dynamics.identification.network import Network, NetworkShape, initial_weights, output_jacobian, forward

KnownPart = Callable[[np.ndarray], np.ndarray]  # y (N, n_out) -> o (N, m)
KnownJacobian = Callable[[np.ndarray], np.ndarray]  # y (N, n_out) -> do/dy (N, m, n_out)


@dataclass(frozen=True)
class LMSettings:
    """Damping start, factors and maximum (thesis: 1e15), iteration limit, RMS goal [output unit]."""

    mu0: float = 1e-3
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e15
    max_iter: int = 100
    rms_goal: float = 0.0


@dataclass(frozen=True)
class TrainingResult:
    """Outcome of :func:`train_indirect` (scipy.optimize style): ``rms`` (nit + 1,) the batch RMS
    of the whole system's error before each iteration and after the last, ``mu`` (nit,) the damping
    of each taken step, ``nfev`` evaluations of the known part."""

    success: bool
    message: str
    network: Network
    nit: int
    rms: np.ndarray
    mu: np.ndarray
    nfev: int


def _fd_jacobian(f: KnownPart, y: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """df/dy (N, m, n_out) by central differences, per sample (the samples are independent)."""
    cols = []
    for j in range(y.shape[1]):
        e = np.zeros_like(y)
        e[:, j] = h * np.maximum(1.0, np.abs(y[:, j]))
        cols.append((f(y + e) - f(y - e)) / (2 * e[:, j:j + 1]))
    return np.stack(cols, axis=-1)


def train_indirect(shape: NetworkShape, x: np.ndarray, target: np.ndarray, known: KnownPart,
                   known_jacobian: KnownJacobian | None = None, seed: int = 0,
                   settings: LMSettings = LMSettings(), x_scale: np.ndarray | None = None) -> TrainingResult:
    """Train the network y = NN(x) for inputs x (N, n_in) so that the whole system's model
    known(y) (N, m) matches the measured outputs ``target`` (N, m) (thesis Eq. 88-92). ``x_scale``
    (n_in,) divides the inputs (default: their largest magnitude in x); ``seed`` seeds the
    initial weights."""
    x = np.atleast_2d(np.asarray(x, float))
    target = np.asarray(target, float).reshape(len(x), -1)
    scale = np.max(np.abs(x), axis=0) if x_scale is None else np.asarray(x_scale, float)
    scale = np.where(scale > 0, scale, 1.0)
    xs = x / scale
    w = initial_weights(shape, seed)
    nfev = 0

    def errors(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nonlocal nfev
        y = forward(shape, w, xs)
        nfev += 1
        return y, (target - known(y)).ravel()

    y, E = errors(w)
    sse = float(E @ E)
    rms = [np.sqrt(sse / E.size)]
    mus: list[float] = []
    mu = settings.mu0
    message = f"stopped after {settings.max_iter} iterations"
    success = True
    nit = 0
    eye = np.eye(shape.n_weights)
    while nit < settings.max_iter:
        if rms[-1] <= settings.rms_goal:
            message = f"RMS goal {settings.rms_goal:g} reached"
            break
        dody = known_jacobian(y) if known_jacobian is not None else _fd_jacobian(known, y)
        if known_jacobian is None:
            nfev += 2 * shape.n_out
        M = -dody  # Eq. 86
        J = np.einsum("nmo,now->nmw", M, output_jacobian(shape, w, xs)).reshape(-1, shape.n_weights)  # Eq. 89, 92
        JtJ, JtE = J.T @ J, J.T @ E
        while True:
            try:
                dw = np.linalg.solve(JtJ + mu * eye, JtE)  # Eq. 90
            except np.linalg.LinAlgError:
                dw = None
            if dw is not None:
                w_new = w - dw
                y_new, E_new = errors(w_new)
                sse_new = float(E_new @ E_new)
                if np.isfinite(sse_new) and sse_new < sse:
                    w, y, E, sse = w_new, y_new, E_new, sse_new
                    mus.append(mu)
                    mu = max(mu * settings.mu_dec, 1e-20)
                    break
            mu *= settings.mu_inc
            if mu > settings.mu_max:
                break
        if mu > settings.mu_max:
            message = f"the damping mu exceeded {settings.mu_max:g} (no step lowers the error)"
            break
        nit += 1
        rms.append(np.sqrt(sse / E.size))
    if not np.isfinite(sse):
        success, message = False, "the error is not finite"
    return TrainingResult(success, message, Network(shape, w, scale), nit, np.array(rms), np.array(mus), nfev)
