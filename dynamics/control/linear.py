"""Per-leg linear position controllers of seed 000 section 5 (water-hydraulic practice).

- ``p``: proportional control with velocity feedforward, u = KP e + l'_d / K_qa.
- ``phase-lag``: phase-lag P-controller C(s) = KP / (tau s + 1) on the error (Eq. 14) with
  velocity feedforward, discretised exactly for a sampled error held over the period:
  y_{k+1} = a y_k + (1 - a) KP e_k, a = exp(-T / tau).
- ``acc-fb``: the phase-lag controller plus acceleration feedback (Eq. 19, Fig. 21) on the
  oil-column modes: u_a = -Phi diag(K_a,i) Phi^-1 (l''_est - l''_d,est), the accelerations backward
  differences of the sampled measured and reference leg velocities (the reference term keeps the
  feedback from braking a planned acceleration), K_a,i per mode from Eq. 19 for the damping the
  2 ms sampled loop can reach (gains.acceleration_gain_sampled): seed 000 feeds back one joint's
  acceleration because its CRO mode (1 Hz) is the only slow one; fed back per leg, Eq. 19's
  gain acts on every platform mode in proportion to its frequency and the IWR's 150 Hz modes,
  sampled at 2 ms, go unstable (a saturated 149 Hz oscillation on the approach).
Gains follow the direction of motion as seed 000's Table 2 (KP_p extending, KP_n retracting):
extending and retracting velocity gains differ for a differential cylinder.

Load feedforward (``load_ff``, on in ``p_controller`` and ``phase_lag_controller``): seed 000's
velocity feedforward l'_d / K_qa has no term that holds a load at rest. A critically centred
valve with null leakage (the IWR's) holds p1 = p2 ~ (ps + pt) / 2 at null, i.e. the force
(A1 - A2)(ps + pt) / 2, not the leg's load; the load then takes a steady spool offset s_hold,
which a P or phase-lag loop (no integrator) supplies only from a steady error e = s_hold / KP
(7.4 um mean tool error in z on the example line without any tool load). With ``load_ff`` the
feedforward is instead
    u_ff = s(l'_d, F_d) + u_rate(F_d'),
    F_d = M* l''_d + V* + G*   (seed 001 Eq. 4, 24, on the controller's model at the
                                reference pose and twist, no tool load),
s = control.gains.steady_command (seed 001 Eq. 20-25 with the valve's real edges: it carries
the leakage-holding offset and equals l'_d / K_qa(F_d) without leakage), and u_rate the command
that changes the leg forces at the rate F_d' through the oil columns at rest (thesis Eq. 78-80's
hydraulic part, control.force_rejection), F_d' the backward difference of F_d over one period.
The second term supplies the compressibility flow the inertial and gravity load changes need
(the pressures lag the acceleration of a stop without it). The seal friction F_fr(l'_d) of the
model-based controller's Eq. 24 is left to the loop: the smoothed law is steep at the slow,
reversing leg speeds of a cut (tanh width, Stribeck branch), and fed forward it excited the
legs' stick-slip (a 10 mm leg move: the tool error then moved 4 % with the integration step
instead of < 0.1 %, tests/test_convergence.py). ``unknown_force`` (the ``+nn`` controllers) adds
a model of it to F_d instead: the network identified on the plant by the thesis's chapter 4
method (dynamics.identification.leg_friction; what it changes: docs/validation.md).
No lead of the velocity term for the spool lag and the hold (l'_d + d l''_d, d = T/2 +
2 zeta_v / omega_v = 3.2 ms): it cut the lag of the example's path end by 3 um, but the leg
move of tests/test_convergence.py then had its largest tool error in the stick-slip ripple,
which moved 5 % with the integration step.
"""
from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from scipy.linalg import eigh

from dynamics.control.base import ControlContext, Controller, _View, measurement_view, reference_view
from dynamics.control.force_rejection import _leg_force_rate_command
from dynamics.control.gains import (acceleration_gain_sampled, hydraulic_stiffness, kp_rule_of_thumb,
                                    phase_lag_design, pole_damping, sampled_mode_poles, steady_command,
                                    velocity_gain)
from dynamics.mechanics.stewart_dynamics import inverse_dynamics_legs, leg_space_terms

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from dynamics.expr import Expr


@dataclass(frozen=True)
class LegPlantEstimate:
    """Per-leg linear plant figures at the reference start: K_qa extending / retracting [m/s per
    unit command], hydraulic natural frequency omega_n [rad/s], damping ratio delta_n; the
    leg-space mass matrix M* (6, 6) [kg] and the oil-column stiffnesses k_h (6,) [N/m] they
    come from."""

    k_qa_out: np.ndarray
    k_qa_in: np.ndarray
    omega_n: np.ndarray
    damping: np.ndarray
    mass_matrix: np.ndarray
    stiffness: np.ndarray


def estimate_leg_plant(ctx: ControlContext, ref0: np.ndarray, damping: float = 0.05) -> LegPlantEstimate:
    """K_qa (seed 001 Eq. 25 inverted, at the static leg loads of the start pose) and omega_n: the
    natural frequencies of the platform on its six oil columns, sqrt(eig(M*^-1 K_h)) (seed 000
    Eq. 10-12, with M* of seed 001 Eq. 5a and K_h = diag(A1^2/C1 + A2^2/C2)), sorted, one per
    mode (``omega_n[0]`` the lowest, which the phase-lag rule Eq. 14 needs).

    ASSUMPTION: delta_n = 0.05 by default (critically centred valve, little friction: TOOLCHAIN
    reports 0.01-0.02 for such an axis; the pressure-flow coefficient of the valve raises it)."""
    r = reference_view(ca.DM(ref0))
    Ms, Vs, Gs = leg_space_terms(ctx.model, r.R, r.p, ca.DM.zeros(6), r.g)
    F0 = np.asarray(Gs).ravel()
    x0 = np.asarray(r.l).ravel() - ctx.length_min
    kq_out = np.array([float(velocity_gain(ctx.cylinder, ctx.valve, ctx.supply, F0[i], True)) for i in range(6)])
    kq_in = np.array([float(velocity_gain(ctx.cylinder, ctx.valve, ctx.supply, F0[i], False)) for i in range(6)])
    kh = np.array([float(hydraulic_stiffness(ctx.cylinder, x0[i])) for i in range(6)])
    Ms = np.asarray(Ms)
    lam = np.linalg.eigvals(np.linalg.solve(Ms, np.diag(kh)))
    wn = np.sort(np.sqrt(np.abs(lam.real)))
    return LegPlantEstimate(kq_out, kq_in, wn, np.full(6, damping), Ms, kh)


def _dir(u, pos, neg):
    """Pick the extending (u >= 0) or the retracting value, elementwise."""
    return ca.if_else(u >= 0, pos, neg)


class LinearLegController(Controller):
    """P, phase-lag P and acceleration-feedback leg controllers with velocity feedforward.

    kp_out/kp_in (6,) [1/m]; tau [s] (0 = plain P); kff_out/kff_in (6,) [s/m] velocity
    feedforward gains (1 / K_qa); ka [s^2/m] acceleration feedback gain: (6,) per leg or (6, 6)
    a leg-space matrix (the modal feedback Phi diag(K_a,i) Phi^-1 of ``phase_lag_controller``).
    ``unknown_force``: with ``load_ff``, a model of the leg forces the rigid-body F_d leaves out,
    called on the desired leg speeds l'_d (6,) [m/s], returning (6,) [N] added to F_d (the
    identified seal friction of dynamics.identification.leg_friction); None: left to the loop.
    """

    def __init__(self, name: str, kp_out: ArrayLike, kp_in: ArrayLike, tau: float, kff_out: ArrayLike,
                 kff_in: ArrayLike, ka: ArrayLike | None = None, load_ff: bool = False,
                 unknown_force: Callable[[Expr], Expr] | None = None):
        self.name = name
        self.load_ff = bool(load_ff)
        self.unknown_force = unknown_force
        self.kp_out = np.broadcast_to(np.asarray(kp_out, float), (6,)).copy()
        self.kp_in = np.broadcast_to(np.asarray(kp_in, float), (6,)).copy()
        self.tau = float(tau)
        self.kff_out = np.broadcast_to(np.asarray(kff_out, float), (6,)).copy()
        self.kff_in = np.broadcast_to(np.asarray(kff_in, float), (6,)).copy()
        ka = np.zeros(6) if ka is None else np.asarray(ka, float)
        self.ka = np.diag(np.broadcast_to(ka, (6,))) if ka.ndim < 2 else ka.reshape(6, 6).copy()
        self._symbolic: Expr | None = None  # the gains vector of ``with_gain_vector`` (None: the numbers above)

    def n_state(self) -> int:
        # phase-lag filter output (6), previous sampled leg velocity (6), previous reference velocity (6),
        # previous F_d (6, load_ff)
        return 24 if self.load_ff else 18

    def initial_state(self, ctx: ControlContext, ref0: np.ndarray, meas0: np.ndarray) -> np.ndarray:
        m = measurement_view(np.asarray(meas0, float))
        r = reference_view(np.asarray(ref0, float))
        z = [np.zeros(6), np.asarray(m.ld, float), np.asarray(r.ld, float)]
        if self.load_ff:
            z.append(np.asarray(ca.evalf(self.load_force(ctx, reference_view(ca.DM(np.asarray(ref0, float)))))).ravel())
        return np.concatenate(z)

    def load_force(self, ctx: ControlContext, r: _View) -> Expr:
        """F_d (6,) [N]: the leg forces of the reference motion without tool load (seed 001 Eq. 4,
        24), without the seal friction or with its model ``unknown_force`` (module doc)."""
        F = inverse_dynamics_legs(ctx.model, r.R, r.p, r.xd, r.xdd, r.g, ca.DM.zeros(6))
        return F if self.unknown_force is None else F + self.unknown_force(r.ld)

    _GAIN_SIZES = (("kp_out", 6), ("kp_in", 6), ("a", 1), ("kff_out", 6), ("kff_in", 6), ("ka", 36))

    def gain_vector(self, ctx: ControlContext) -> np.ndarray | None:
        """[kp_out (6), kp_in (6), a = exp(-T / tau) (1; T = ctx.period, 0 for plain P), kff_out
        (6), kff_in (6), ka (36, column-major)]; the structure (tau > 0, any ka, load_ff) stays in
        the law. None with ``unknown_force`` (the ``+nn`` controllers: the identified network's
        weights, identified at the trajectory's start pose, stay constants of the law)."""
        if self.unknown_force is not None:
            return None
        a = float(np.exp(-ctx.period / self.tau)) if self.tau > 0 else 0.0
        return np.concatenate([self.kp_out, self.kp_in, [a], self.kff_out, self.kff_in, self.ka.ravel(order="F")])

    def with_gain_vector(self, g: Expr) -> LinearLegController:
        c = copy.copy(self)
        c._symbolic = g
        return c

    def _terms(self, ctx: ControlContext) -> tuple:
        """(kp_out, kp_in, a, kff_out, kff_in, ka): constants, or the slices of the gains vector
        of :meth:`with_gain_vector`."""
        g = self._symbolic
        if g is None:
            a = float(np.exp(-ctx.period / self.tau)) if self.tau > 0 else 0.0
            return ca.DM(self.kp_out), ca.DM(self.kp_in), a, ca.DM(self.kff_out), ca.DM(self.kff_in), ca.DM(self.ka)
        out, k = [], 0
        for _, n in self._GAIN_SIZES:
            out.append(g[k:k + n])
            k += n
        out[5] = ca.reshape(out[5], 6, 6)
        return tuple(out)

    def law(self, ctx: ControlContext, z: Expr, meas: Expr, ref: Expr) -> tuple[Expr, Expr]:
        m, r = measurement_view(meas), reference_view(ref)
        kp_out, kp_in, a, kff_out, kff_in, ka = self._terms(ctx)
        e = r.l - m.l
        kp = _dir(e, kp_out, kp_in)
        if self.tau > 0:
            y = a * z[0:6] + (1.0 - a) * kp * e
        else:
            y = kp * e
        if self.load_ff:
            F = self.load_force(ctx, r)
            ff = steady_command(ctx.cylinder, ctx.valve, ctx.supply, r.ld, F)
            ff = ff + _leg_force_rate_command(ctx, m, (F - z[18:24]) / ctx.period, m.l)
        else:
            ff = r.ld * _dir(r.ld, kff_out, kff_in)
        u = y + ff
        if np.any(self.ka):
            acc_err = ((m.ld - z[6:12]) - (r.ld - z[12:18])) / ctx.period
            u = u - ka @ acc_err
        z_next = ca.vertcat(y, m.ld, r.ld, F) if self.load_ff else ca.vertcat(y, m.ld, r.ld)
        return u, z_next


def p_controller(ctx: ControlContext, ref0: np.ndarray, kp: ArrayLike | None = None,
                 damping: float = 0.05, load_ff: bool = True) -> LinearLegController:
    """P + velocity feedforward (the load feedforward with ``load_ff``, module doc); default KP by
    seed 000's rule of thumb 2 delta_n omega_n / (3 K_qa)."""
    est = estimate_leg_plant(ctx, ref0, damping)
    if kp is None:
        kp_out = kp_rule_of_thumb(est.damping, est.omega_n[0], est.k_qa_out)
        kp_in = kp_rule_of_thumb(est.damping, est.omega_n[0], est.k_qa_in)
    else:
        kp_out = kp_in = kp
    return LinearLegController("p", kp_out, kp_in, 0.0, 1.0 / est.k_qa_out, 1.0 / est.k_qa_in, load_ff=load_ff)


def phase_lag_controller(ctx: ControlContext, ref0: np.ndarray, omega_min: float | None = None, damping: float = 0.05,
                         acc_feedback: bool = False, damping_target: float = 0.5,
                         load_ff: bool = True) -> LinearLegController:
    """Phase-lag P (seed 000 Eq. 14: tau = 2 / omega_n,min, KP = 1 / (5 K_qa tau)) + velocity
    feedforward (the load feedforward with ``load_ff``, module doc); with ``acc_feedback`` also the
    modal acceleration feedback (module doc, ``acc_fb_design``) and the loop gain raised by
    delta / delta_n of the lowest mode, as seed 000's "position loop gain is increased"
    (ASSUMPTION: in proportion to the damping gained, capped at 2 as the seed's "increased
    twice")."""
    est = estimate_leg_plant(ctx, ref0, damping)
    wmin = float(np.min(est.omega_n)) if omega_min is None else float(omega_min)
    kp_out, tau = phase_lag_design(wmin, est.k_qa_out)
    kp_in, _ = phase_lag_design(wmin, est.k_qa_in)
    if not acc_feedback:
        return LinearLegController("phase-lag", kp_out, kp_in, tau, 1.0 / est.k_qa_out, 1.0 / est.k_qa_in,
                                   load_ff=load_ff)
    d = acc_fb_design(ctx, est, tau, damping_target)
    return LinearLegController("acc-fb", kp_out * d.kp_factor, kp_in * d.kp_factor, tau, 1.0 / est.k_qa_out,
                               1.0 / est.k_qa_in, d.ka_matrix, load_ff=load_ff)


@dataclass(frozen=True)
class AccFbDesign:
    """Modal acceleration feedback: mode frequencies omega (6,) [rad/s] and shapes Phi (6, 6)
    (columns, leg space, Phi^T M* Phi = I); per-mode K_a,i (6,) [s^2/m]; the least closed-loop
    damping ratio of each mode's sampled loop without (zeta_pl) and with (zeta_af) the feedback
    at the raised loop gain; kp_factor (the loop gain's raise); ka_matrix = Phi diag(K_a) Phi^-1."""

    omega: np.ndarray
    Phi: np.ndarray
    ka: np.ndarray
    zeta_pl: np.ndarray
    zeta_af: np.ndarray
    kp_factor: float
    ka_matrix: np.ndarray


def acc_fb_design(ctx: ControlContext, est: LegPlantEstimate, tau: float, damping_target: float = 0.5) -> AccFbDesign:
    """Seed 000 Eq. 19 per oil-column mode (M* phi'' + K_h phi = 0 at the start pose): K_a,i =
    2 (delta_i - delta_n) / (K_qa omega_i) with delta_i the highest damping <= ``damping_target``
    the sampled loop reaches for that mode (gains.acceleration_gain_sampled: the phase-lag P of
    Eq. 14, the spool, the 2 ms hold and backward difference); K_qa the mean of the extending
    and retracting gains. The loop gain is then raised by min(2, zeta_af / zeta_pl) of the
    lowest mode (the seed's KP rule 2 delta omega / (3 K_qa) grows with delta)."""
    w2, Phi = eigh(np.diag(est.stiffness), est.mass_matrix)
    omega = np.sqrt(w2)
    kqa = float(np.mean(0.5 * (est.k_qa_out + est.k_qa_in)))
    kp = 1.0 / (kqa * 5.0 * tau)  # Eq. 14 on the mean K_qa
    args = (ctx.period, ctx.valve.spool_frequency_hz, ctx.valve.spool_damping)
    dn = float(est.damping[0])
    ka = np.zeros(6)
    zeta_pl = np.zeros(6)
    for i, w in enumerate(omega):
        zeta_pl[i] = np.min(pole_damping(sampled_mode_poles(w, dn, kqa, kp, tau, 0.0, *args)))
        ka[i], _ = acceleration_gain_sampled(damping_target, dn, kqa, w, kp, tau, *args)
    factor = 1.0
    z0 = np.min(pole_damping(sampled_mode_poles(omega[0], dn, kqa, kp, tau, ka[0], *args)))
    if ka[0] > 0:
        factor = float(min(2.0, z0 / zeta_pl[0]))
    zeta_af = np.array([np.min(pole_damping(sampled_mode_poles(w, dn, kqa, factor * kp, tau, ka[i], *args)))
                        for i, w in enumerate(omega)])
    return AccFbDesign(omega, Phi, ka, zeta_pl, zeta_af, factor, Phi @ np.diag(ka) @ np.linalg.inv(Phi))
