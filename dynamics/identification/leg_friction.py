"""The IWR legs' seal friction identified by the thesis's chapter 4 method (issue 20 item 3's
last part): the unknown part of a leg's dynamics that the load feedforward of the linear leg
controllers leaves out (dynamics.control.linear, ``load_ff``: F_d = M* l''_d + V* + G*, no seal
friction).

Simulated experiment (the "measured" data): the closed loop (the plant with the ``phase-lag``
controller, dynamics.simulate) at a given pose (planner.validate: the trajectory's first), each
leg driven by a seeded sum of ``N_SINES`` sines (random frequencies in ``FREQ_HZ``, phases, and
amplitudes scaled so that the leg's peak reference speed is ``V_MAX_M_S``). At ``SAMPLES`` evenly
spaced control samples the "sensors" give the leg speeds l', the chamber pressures p1, p2 and the
platform's pose, twist and acceleration (the acceleration of the plant's own equations at the
sampled state, as an accelerometer would). The whole system's output is the hydraulic leg force A1
p1 - A2 p2 (seed 001 Eq. 9c); its known part is the rigid-body leg force F_rigid = J^-T (M x'' + h
- w_g) (seed 001 Eq. 4 on the controller's platform model); the unknown part y = NN(l') (one
input, 10 tanh neurons, one output, shared by the six identical legs), so
    A1 p1 - A2 p2 = F_rigid + NN(l')                        (seed 001 Eq. 9c, 4 with F_fr = NN)
and the network is trained by the modified Levenberg-Marquardt method of thesis Eq. 88-92
(dynamics.identification.lm.train_indirect, dF/dNN = 1), exactly as the thesis's case B.
Training domain: the reference's leg speeds reach ``V_MAX_M_S``, the closed loop's (with its
stick-slip ripple) up to about twice that; the domain is the largest |l'| of the training samples
(``FrictionIdentification.domain_m_s``). The network is not trusted outside it (thesis sec. 4.4:
the case's figures show it), and the feedforward clips its input to the domain.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from dynamics.identification.lm import LMSettings, TrainingResult, train_indirect
from dynamics.identification.network import Network, NetworkShape, unpack

if TYPE_CHECKING:
    from dynamics.expr import Expr
    from dynamics.simulate import StewartPlant

V_MAX_M_S = 0.02  # ASSUMPTION: the training domain's peak leg speed (the example's path legs: < 5 mm/s)
FREQ_HZ = (0.3, 1.5)  # ASSUMPTION: the excitation's frequency band (below the 2 ms loop's bandwidth)
N_SINES = 3
DURATION_S = 4.0
SAMPLES = 200  # sample instants (x 6 legs = 1200 training samples); the thesis's CaPaMan case: 200
NEURONS = 10
ITERATIONS = 60
RESTARTS = 5


@dataclass(frozen=True)
class FrictionData:
    """The experiment at the chosen samples: leg speeds v (N, 6) [m/s], hydraulic leg forces
    (N, 6) [N], rigid-body leg forces (N, 6) [N] (the known part), the plant's true friction
    F_fr(v) (N, 6) [N] (for the check only, never used in training), the seed."""

    v: np.ndarray
    hydraulic: np.ndarray
    rigid: np.ndarray
    true_friction: np.ndarray
    seed: int


def excitation(seed: int, t: np.ndarray, legs0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leg reference (l, l', l'') (K, 6) [m, m/s, m/s^2]: ``legs0`` plus a seeded sum of sines per
    leg whose peak speed is ``V_MAX_M_S``; a quintic ramp over the first 0.5 s starts from rest."""
    rng = np.random.default_rng(seed)
    w = 2 * np.pi * rng.uniform(*FREQ_HZ, (N_SINES, 6))
    ph = rng.uniform(0, 2 * np.pi, (N_SINES, 6))
    a = rng.uniform(0.3, 1.0, (N_SINES, 6))
    a = a * V_MAX_M_S / np.sum(a * w, axis=0)  # sum of the sines' peak speeds = V_MAX
    arg = t[:, None, None] * w + ph
    x, xd, xdd = (np.sum(a * np.sin(arg), 1) - np.sum(a * np.sin(ph), 0), np.sum(a * w * np.cos(arg), 1),
                  -np.sum(a * w * w * np.sin(arg), 1))
    s = np.clip(t / 0.5, 0, 1)[:, None]
    r, rd, rdd = s**3 * (10 - 15 * s + 6 * s**2), 60 * s**2 * (1 - s)**2, 240 * s * (1 - s) * (1 - 2 * s)
    rd, rdd = np.where(s < 1, rd, 0.0), np.where(s < 1, rdd, 0.0)
    return legs0 + r * x, r * xd + rd * x, r * xdd + 2 * rd * xd + rdd * x


def friction_experiment(plant: StewartPlant, legs0: np.ndarray, g: np.ndarray, seed: int = 0) -> FrictionData:
    """Run the simulated experiment on ``plant`` from the leg lengths ``legs0`` (6,) [m] under the
    gravity ``g`` (3,) [m/s^2, platform base axes] (module doc)."""
    from dynamics.control.registry import make_controller
    from dynamics.hydraulics import friction_force
    from dynamics.mechanics.stewart_dynamics import inverse_dynamics_legs, quat_to_matrix
    from dynamics.simulate import SimSettings, StatePacking, plant_rhs, reference_from_legs, simulate
    from dynamics.disturbances import ToolLoad
    settings = SimSettings()
    t = np.arange(0.0, DURATION_S, settings.period)
    ref = reference_from_legs(plant.model, t, *excitation(seed, t, np.asarray(legs0, float)), g)
    ctrl = make_controller("phase-lag", plant.context(settings.period), ref.packed()[:, 0])
    res = simulate(plant, ctrl, ref, settings=settings)
    if not res.success:
        raise RuntimeError(f"the friction experiment's simulation failed: {res.message}")
    k = np.linspace(int(1.0 / settings.period), len(res.t) - 1, SAMPLES).astype(int)  # after the ramp
    sp = StatePacking(plant)
    rhs = plant_rhs(plant, ToolLoad())
    cyl = plant.cylinder
    v, hyd, rigid = res.leg_rates[k], np.empty((SAMPLES, 6)), np.empty((SAMPLES, 6))
    for i, kk in enumerate(k):
        x = res.x[kk]
        opening = x[sp.s] if sp.spool else res.u[kk]
        xdot = np.asarray(rhs(x[:sp.n_core], np.concatenate([opening, g]), np.zeros(0))).ravel()
        R = quat_to_matrix(ca.DM(x[sp.q]))
        rigid[i] = np.asarray(inverse_dynamics_legs(plant.model, R, ca.DM(x[sp.p]), ca.DM(x[sp.xd]),
                                                    ca.DM(xdot[sp.xd]), ca.DM(g), ca.DM.zeros(6))).ravel()
        hyd[i] = cyl.piston_area_m2 * x[sp.p1] - cyl.rod_side_area_m2 * x[sp.p2]
    true = np.asarray(friction_force(cyl.friction, ca.DM(v.ravel()))).reshape(v.shape)
    return FrictionData(v, hyd, rigid, true, seed)


@dataclass(frozen=True)
class FrictionIdentification:
    """The identified friction: the training (best of the seeded restarts), its data, the
    training domain (largest |l'| of the samples) [m/s], the RMS of the whole system's force
    error [N] after training and without the network (the known part alone), the RMS against the
    plant's true friction inside the domain and on |v| in (domain, 3 domain] outside it [N]; the
    initial-weight seed of the best restart."""

    training: TrainingResult
    data: FrictionData
    domain_m_s: float
    rms_model: float
    rms_rigid: float
    rms_true_inside: float
    rms_true_outside: float
    restart_rms: tuple[float, ...]
    seed: int

    @property
    def network(self) -> Network:
        return self.training.network


def identify_leg_friction(plant: StewartPlant, legs0: np.ndarray, g: np.ndarray,
                          seed: int = 0) -> FrictionIdentification:
    """Experiment (``seed``) and training (restart seeds ``seed`` .. ``seed`` + 4), module doc."""
    from dynamics.hydraulics import friction_force
    d = friction_experiment(plant, legs0, g, seed)
    x = d.v.reshape(-1, 1)
    target = d.hydraulic.reshape(-1, 1)
    rigid = d.rigid.reshape(-1, 1)

    def known(y: np.ndarray) -> np.ndarray:
        return rigid + y

    def jac(y: np.ndarray) -> np.ndarray:
        return np.ones((len(y), 1, 1))

    runs = [train_indirect(NetworkShape(1, NEURONS, 1), x, target, known, jac, seed=seed + i,
                           settings=LMSettings(max_iter=ITERATIONS), x_scale=np.array([V_MAX_M_S]))
            for i in range(RESTARTS)]
    k = int(np.argmin([r.rms[-1] for r in runs]))
    best = runs[k]
    net = best.network

    def rms(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(a**2)))

    dom = float(np.max(np.abs(x)))
    vi = np.linspace(-dom, dom, 401)
    vo = np.concatenate([np.linspace(-3 * dom, -1.01 * dom, 100),
                         np.linspace(1.01 * dom, 3 * dom, 100)])

    def true(v: np.ndarray) -> np.ndarray:
        return np.asarray(friction_force(plant.cylinder.friction, ca.DM(v))).ravel()

    return FrictionIdentification(best, d, dom, rms(known(net(x)) - target), rms(rigid - target),
                                  rms(net(vi[:, None])[:, 0] - true(vi)), rms(net(vo[:, None])[:, 0] - true(vo)),
                                  tuple(float(r.rms[-1]) for r in runs), seed + k)


def network_expr(net: Network, v: Expr, clip: float | None = None) -> Expr:
    """The network's output for each entry of the CasADi column ``v`` (n,) (one input, one output:
    y_i = W2 tanh(W1 v_i / s + b1) + b2, network.forward written in CasADi), the inputs clipped
    to [-clip, clip] (the training domain) unless ``clip`` is None."""
    if net.shape.n_in != 1 or net.shape.n_out != 1:
        raise ValueError(f"network_expr needs a 1-input, 1-output network, got {net.shape}")
    W1, b1, W2, b2 = unpack(net.shape, np.asarray(net.weights, float))
    x = v if clip is None else ca.fmin(ca.fmax(v, -clip), clip)
    n = x.shape[0]
    pre = ca.mtimes(x / float(net.x_scale[0]), ca.DM(W1.T)) + ca.repmat(ca.DM(b1).T, n, 1)
    return ca.mtimes(ca.tanh(pre), ca.DM(W2.T)) + float(b2[0])


@dataclass(frozen=True)
class IdentifiedFriction:
    """The feedforward's unknown-dynamics term: the identified seal friction F_fr(l') [N] of each
    leg (``network_expr``) with its input clipped to the training domain ``domain_m_s`` [m/s]."""

    network: Network
    domain_m_s: float

    def __call__(self, v: Expr) -> Expr:
        return network_expr(self.network, v, self.domain_m_s)

    @classmethod
    def of(cls, ident: FrictionIdentification) -> IdentifiedFriction:
        return cls(ident.network, ident.domain_m_s)
