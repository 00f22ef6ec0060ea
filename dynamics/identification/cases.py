"""The thesis's identification case studies (sec. 4.3.3 A and B) as data and known parts.

A. Sinusoid through a partly known system: input t in [0, 4], the whole system's output
   sin(0.5 pi t); the known part is a 5th-order polynomial of the unknown part's output. The seed
   does not print the polynomial: ASSUMPTION, the Chebyshev polynomial T5(y) = 16 y^5 - 20 y^3 + 5 y,
   which maps [-1, 1] onto itself five times (the inverse "has multiple solutions", as the thesis
   requires); one smooth unknown part is y = cos(pi (t - 1) / 10). 10 neurons, 100 samples per
   batch, validated on 200 random inputs in 0..4 (RMS under 0.01 in the thesis).
B. Second-order system M x'' + C x' + K x = F with M = 1 kg known and C = 5 N s/m, K = 10 N/m
   unknown; F = 10 N sin(2 pi t / 20 s) from rest. The inverse dynamics F = M x'' + NN(x', x)
   (2 inputs, 1 output, 10 neurons). The samples (ASSUMPTION: the seed does not give them): t =
   0..20 s every 0.1 s. Validated on F = 10 sin(2 pi t / 40 s) and 10 cos(2 pi t / 20 s).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dynamics.identification.capaman import CaPaMan, Motion
from dynamics.identification.lm import LMSettings, TrainingResult, train_indirect
from dynamics.identification.network import Network, NetworkShape

SINE_T = (0.0, 4.0)  # s: the training domain of case A
SINE_SAMPLES = 100  # per batch (thesis)
SINE_VALIDATION = 200  # random inputs (thesis)
M_KG, C_NS_M, K_N_M = 1.0, 5.0, 10.0  # thesis case B
FORCE_N, PERIOD_S = 10.0, 20.0
SECOND_ORDER_DT = 0.1  # s, ASSUMPTION


def t5(y: np.ndarray) -> np.ndarray:
    """The known part of case A: Chebyshev T5(y) = 16 y^5 - 20 y^3 + 5 y (ASSUMPTION)."""
    return 16 * y**5 - 20 * y**3 + 5 * y


def t5_jacobian(y: np.ndarray) -> np.ndarray:
    """dT5/dy (N, 1, 1) = 80 y^4 - 60 y^2 + 5."""
    return (80 * y**4 - 60 * y**2 + 5)[:, :, None]


def sine_system(t: np.ndarray) -> np.ndarray:
    """The whole system of case A: sin(0.5 pi t) (N, 1)."""
    return np.sin(0.5 * np.pi * np.asarray(t, float)).reshape(-1, 1)


@dataclass(frozen=True)
class Response:
    """Sampled forward dynamics: time [s], force [N], position [m], velocity [m/s], acceleration [m/s^2]."""

    t: np.ndarray
    force: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray


def second_order_response(kind: str = "sin", period: float = PERIOD_S, duration: float = PERIOD_S,
                          dt: float = SECOND_ORDER_DT) -> Response:
    """Forward dynamics of case B from rest under F = 10 N sin (``kind`` "sin") or cos of the
    period [s], by scipy's DOP853 (rtol 1e-11); the acceleration from the equation of motion."""
    from scipy.integrate import solve_ivp
    w = 2 * np.pi / period
    trig = np.sin if kind == "sin" else np.cos

    def force(t):
        return FORCE_N * trig(w * t)

    def rhs(t, s):
        return [s[1], (force(t) - C_NS_M * s[1] - K_N_M * s[0]) / M_KG]

    t = np.arange(0.0, duration + 0.5 * dt, dt)
    sol = solve_ivp(rhs, (0.0, t[-1]), [0.0, 0.0], method="DOP853", t_eval=t, rtol=1e-11, atol=1e-13)
    if not sol.success:
        raise RuntimeError(f"second-order forward dynamics failed: {sol.message}")
    x, v = sol.y
    F = force(t)
    return Response(t, F, x, v, (F - C_NS_M * v - K_N_M * x) / M_KG)


RESTARTS = 5  # initial-weight seeds tried (seed .. seed + 4); the lowest training RMS wins


@dataclass(frozen=True)
class SineIdentification:
    """Case A identified: the training (best of the restarts), the validation on random inputs
    inside the domain, and the same outside it (t in 4..6 s). RMS in the output's unit (-)."""

    training: TrainingResult
    seed: int
    t_train: np.ndarray
    t_valid: np.ndarray
    t_outside: np.ndarray
    rms_valid: float
    rms_outside: float
    restart_rms: tuple[float, ...]


@dataclass(frozen=True)
class SecondOrderIdentification:
    """Case B identified: the training on the 20 s sine response, C and K estimated from the
    identified part (least squares of NN(x', x) on x', x over the training samples), and the
    inverse dynamics' RMS force error [N] on the training data and on the two other excitations."""

    training: TrainingResult
    seed: int
    response: Response
    c_estimate: float
    k_estimate: float
    rms_train: float
    validation: tuple[tuple[str, Response, float], ...]
    restart_rms: tuple[float, ...]


def _best(runs: list[TrainingResult], seed: int) -> tuple[TrainingResult, int]:
    k = int(np.argmin([r.rms[-1] for r in runs]))
    return runs[k], seed + k


def identify_sine(seed: int = 0, iterations: int = 100, validation_seed: int = 1) -> SineIdentification:
    """Thesis sec. 4.3.3 A: 10 neurons, 100 samples per batch over t in [0, 4], ``iterations``
    modified-LM iterations from RESTARTS seeded starts; validation on 200 uniform random inputs
    in [0, 4] (``validation_seed``) and on 50 inputs in [4, 6] outside the training domain."""
    t = np.linspace(*SINE_T, SINE_SAMPLES)[:, None]
    runs = [train_indirect(NetworkShape(1, 10, 1), t, sine_system(t[:, 0]), t5, t5_jacobian, seed=seed + i,
                           settings=LMSettings(max_iter=iterations)) for i in range(RESTARTS)]
    best, s = _best(runs, seed)
    tv = np.random.default_rng(validation_seed).uniform(*SINE_T, SINE_VALIDATION)[:, None]
    to = np.linspace(SINE_T[1], SINE_T[1] + 2.0, 50)[:, None]

    def rms(tt):
        return float(np.sqrt(np.mean((t5(best.network(tt)) - sine_system(tt[:, 0])) ** 2)))

    return SineIdentification(best, s, t[:, 0], tv[:, 0], to[:, 0], rms(tv), rms(to),
                              tuple(float(r.rms[-1]) for r in runs))


def _inverse_force(net: Network, r: Response) -> np.ndarray:
    """F = M x'' + NN(x', x) [N]: the identified inverse dynamics of case B."""
    return M_KG * r.a + net(np.column_stack([r.v, r.x]))[:, 0]


def identify_second_order(seed: int = 0, iterations: int = 60) -> SecondOrderIdentification:
    """Thesis sec. 4.3.3 B: NN(x', x) (2 inputs, 10 neurons, 1 output) for C x' + K x in the
    inverse dynamics F = M x'' + NN, trained on the response to 10 N sin(2 pi t / 20 s) (the known
    part's derivative dF/dNN = 1); validated on 10 N sin(2 pi t / 40 s) (40 s) and 10 N cos(2 pi t
    / 20 s) (20 s), both from rest."""
    r0 = second_order_response()
    X = np.column_stack([r0.v, r0.x])

    def known(y):
        return M_KG * r0.a[:, None] + y

    def jac(y):
        return np.ones((len(y), 1, 1))

    runs = [train_indirect(NetworkShape(2, 10, 1), X, r0.force, known, jac, seed=seed + i,
                           settings=LMSettings(max_iter=iterations)) for i in range(RESTARTS)]
    best, s = _best(runs, seed)
    y = best.network(X)[:, 0]
    (c, k), *_ = np.linalg.lstsq(X, y, rcond=None)
    val = []
    for name, kind, period in (("sin, 40 s period", "sin", 40.0), ("cos, 20 s period", "cos", 20.0)):
        rv = second_order_response(kind, period, duration=period)
        val.append((name, rv, float(np.sqrt(np.mean((_inverse_force(best.network, rv) - rv.force) ** 2)))))
    rms_train = float(np.sqrt(np.mean((_inverse_force(best.network, r0) - r0.force) ** 2)))
    return SecondOrderIdentification(best, s, r0, float(c), float(k), rms_train, tuple(val),
                                     tuple(float(r.rms[-1]) for r in runs))


CAPAMAN_PERIOD_S, CAPAMAN_AMPLITUDE = 4.0, 0.3  # ASSUMPTION: the crank motion of thesis Fig. 48 (not printed)
CAPAMAN_SAMPLES = 200  # thesis
CAPAMAN_NOISE_N_M = 0.05  # ASSUMPTION: RMS of the torque measurement noise (the thesis's data came from ADAMS)


def capaman_cranks(period: float = CAPAMAN_PERIOD_S,
                   amplitude: float = CAPAMAN_AMPLITUDE) -> Callable[[np.ndarray], np.ndarray]:
    """Crank angles theta(t) (N, 3) [rad]: legs 1 and 2 driven in opposition about pi/2 by
    ``amplitude`` sin(2 pi t / period) (the platform moves along y), leg 3 still (thesis sec. 4.3.3 C)."""
    def theta(t: np.ndarray) -> np.ndarray:
        d = amplitude * np.sin(2 * np.pi * np.asarray(t, float) / period)
        return np.column_stack([np.pi / 2 + d, np.pi / 2 - d, np.full_like(d, np.pi / 2)])
    return theta


@dataclass(frozen=True)
class CaPaManData:
    """One experiment on CaPaMan: the motion, the network's inputs (N, 4) [N, N, m/s, m/s], the
    measured torques of actuators 1 and 2 (N, 2) [N m] (the true torques plus the measurement
    noise), the true ones (rigid dynamics plus the sliders' friction) and the frictionless model's
    torques (N, 2)."""

    motion: Motion
    inputs: np.ndarray
    measured: np.ndarray
    true: np.ndarray
    rigid: np.ndarray


def capaman_experiment(cp: CaPaMan, period: float = CAPAMAN_PERIOD_S, amplitude: float = CAPAMAN_AMPLITUDE,
                       samples: int = CAPAMAN_SAMPLES, noise: float = CAPAMAN_NOISE_N_M, seed: int = 0) -> CaPaManData:
    """Sample one period of the crank motion: the torques the true system needs (simulated
    experiment: the inverse dynamics with the true friction), measured with Gaussian noise of RMS
    ``noise`` [N m] (seeded), and the network's inputs (the sliding joints' normal forces and
    velocities of legs 1 and 2)."""
    from dynamics.identification.capaman import (friction_forces, friction_torques, motion, rigid_torques,
                                                 slider_normal_forces)
    t = np.linspace(0.0, period, samples, endpoint=False)
    m = motion(cp, capaman_cranks(period, amplitude), t)
    normal = slider_normal_forces(cp, m)
    rigid = rigid_torques(cp, m)
    true = (rigid + friction_torques(m, friction_forces(cp, normal, m.vel.s)))[:, :2]
    x = np.column_stack([normal[:, :2], m.vel.s[:, :2]])
    measured = true + np.random.default_rng(seed).normal(0.0, noise, true.shape)
    return CaPaManData(m, x, measured, true, rigid[:, :2])


@dataclass(frozen=True)
class CaPaManIdentification:
    """Case C identified: the training; the torque RMS [N m] against the measured torques of the
    model with the identified friction (``rms_model``) and without any (``rms_rigid``), and against
    the true torques (``rms_true``); the same against the true torques of a faster motion
    (outside the training domain)."""

    training: TrainingResult
    seed: int
    data: CaPaManData
    rms_model: float
    rms_rigid: float
    rms_true: float
    rms_noise: float
    outside: CaPaManData
    rms_outside: float
    rms_outside_rigid: float
    restart_rms: tuple[float, ...]


def capaman_model(net: Network, d: CaPaManData) -> np.ndarray:
    """Torques (N, 2) [N m] of the inverse dynamics with the network's friction of sliders 1, 2."""
    Js = d.motion.jac.s[:, :2, :2]  # d s_l / d theta_k (l slider, k crank)
    return d.rigid + np.einsum("nlk,nl->nk", Js, net(d.inputs))


def identify_capaman(seed: int = 0, iterations: int = 30, cp: CaPaMan | None = None) -> CaPaManIdentification:
    """Thesis sec. 4.3.3 C: 4 inputs (normal forces and velocities of sliders 1, 2), 10 neurons, 2
    outputs (their friction forces), 200 samples, 30 iterations (the thesis stopped at about 30);
    the whole system's outputs are the torques of actuators 1 and 2, o = tau_rigid + J_s^T y (the
    known part, M = -J_s^T analytically). Outside the domain: the same motion in half the period
    (twice the slider speeds), against its true torques."""
    cp = cp or CaPaMan()
    d = capaman_experiment(cp)
    Js = d.motion.jac.s[:, :2, :2]

    def known(y):
        return d.rigid + np.einsum("nlk,nl->nk", Js, y)

    def jac(y):
        return np.swapaxes(Js, 1, 2)  # do_k / dy_l = J_s[l, k]

    runs = [train_indirect(NetworkShape(4, 10, 2), d.inputs, d.measured, known, jac, seed=seed + i,
                           settings=LMSettings(max_iter=iterations)) for i in range(RESTARTS)]
    best, s = _best(runs, seed)
    out = capaman_experiment(cp, period=CAPAMAN_PERIOD_S / 2, noise=0.0)

    def rms(a, b):
        return float(np.sqrt(np.mean((a - b) ** 2)))

    model = capaman_model(best.network, d)
    return CaPaManIdentification(best, s, d, rms(model, d.measured), rms(d.rigid, d.measured), rms(model, d.true),
                                 rms(d.measured, d.true), out, rms(capaman_model(best.network, out), out.true),
                                 rms(out.rigid, out.true), tuple(float(r.rms[-1]) for r in runs))
