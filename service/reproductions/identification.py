"""Reproductions of the thesis's chapter 4 identification (sec. 4.3.3 A and B, Eq. 81-92): a BP
network for the unknown part of a system trained on the whole system's data by the modified
Levenberg-Marquardt method (dynamics.identification), and the thesis's finding (sec. 4.4) that
the identified model is accurate only inside the training domain."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from dynamics.identification.cases import (CaPaManIdentification, SecondOrderIdentification, SineIdentification,
                                           identify_capaman, identify_second_order, identify_sine, sine_system, t5)
from service.reproductions.case import Case, Detail, Outcome, Tolerance
from service.reproductions.plots import figure, png

OUTSIDE_FACTOR = 3.0  # ASSUMPTION: "degenerates" outside the training domain read as an RMS at least 3x larger


@lru_cache(maxsize=1)
def sine() -> SineIdentification:
    return identify_sine()


@lru_cache(maxsize=1)
def second_order() -> SecondOrderIdentification:
    return identify_second_order()


@lru_cache(maxsize=1)
def capaman() -> CaPaManIdentification:
    return identify_capaman()


def _label(ax: Any, xlabel: str, ylabel: str, title: str, legend: bool = True) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    if legend:
        ax.legend(fontsize=7)


def _training_figure(rms: np.ndarray, ylabel: str, title: str) -> tuple[Any, Any]:
    """A two-panel figure, the batch RMS per iteration on a log axis on the left; (figure, right axis)."""
    fig, (ax1, ax2) = figure(1, 2, figsize=(11, 4))
    ax1.semilogy(rms, "o-", ms=3)
    _label(ax1, "iteration", ylabel, title, legend=False)
    return fig, ax2


def sine_plot(a: SineIdentification) -> bytes:
    """Training RMS per iteration (cf. thesis Fig. 39) and the model against the system on the
    random inputs and outside the domain (cf. Figs 40-41)."""
    fig, ax2 = _training_figure(a.training.rms, "RMS of the batch error [-]", "Training (cf. thesis Fig. 39)")
    net = a.training.network
    tt = np.linspace(0.0, a.t_outside[-1], 400)
    ax2.plot(tt, sine_system(tt)[:, 0], "-", color="0.3", lw=1, label="system sin(0.5 pi t)")
    ax2.plot(a.t_valid, t5(net(a.t_valid[:, None]))[:, 0], ".", ms=4, label="model, 200 random inputs")
    ax2.plot(a.t_outside, t5(net(a.t_outside[:, None]))[:, 0], "x", ms=4, label="model outside the training domain")
    ax2.axvspan(a.t_outside[0], a.t_outside[-1], color="0.92")
    ax2.set_ylim(-1.6, 1.6)
    _label(ax2, "input t", "output", "Model against the system (cf. thesis Figs 40-41)")
    return png(fig)


def second_order_plot(b: SecondOrderIdentification) -> bytes:
    """Training RMS (cf. thesis Fig. 44 (a)), the force error on the training data (Fig. 44 (c))
    and on the two other excitations (Fig. 45 (b), (d))."""
    from dynamics.identification.cases import M_KG
    fig, ax2 = _training_figure(b.training.rms, "RMS force error [N]", "Training (cf. thesis Fig. 44 (a))")
    net = b.training.network
    for name, r in (("training: sin, 20 s period", b.response),) + tuple((n, r) for n, r, _ in b.validation):
        F = M_KG * r.a + net(np.column_stack([r.v, r.x]))[:, 0]
        ax2.plot(r.t, F - r.force, label=name)
    _label(ax2, "time [s]", "model force - applied force [N]",
           "Inverse-dynamics error (cf. thesis Figs 44 (c), 45 (b), (d))")
    return png(fig)


def _restarts(rms: tuple[float, ...], seed: int) -> Detail:
    return Detail("final training RMS of the 5 seeded starts (the lowest is used)", "-",
                  ", ".join(f"{v:.3g}" for v in rms) + f" (seed {seed})", None)


def capaman_plot(c: CaPaManIdentification) -> bytes:
    """Training RMS (cf. thesis Fig. 49 (a)) and actuator 1's torque: measured, the model with the
    identified friction, the model without friction (cf. Fig. 49 (b), (c))."""
    from dynamics.identification.cases import capaman_model
    fig, ax2 = _training_figure(c.training.rms, "RMS torque error [N m]", "Training (cf. thesis Fig. 49 (a))")
    d = c.data
    t = d.motion.t
    ax2.plot(t, d.measured[:, 0], ".", ms=3, color="0.5", label="measured (with noise)")
    ax2.plot(t, capaman_model(c.training.network, d)[:, 0], "-", label="model with the identified friction")
    ax2.plot(t, d.rigid[:, 0], "--", label="model without friction")
    _label(ax2, "time [s]", "actuator 1 torque [N m]", "CaPaMan's inverse dynamics (cf. thesis Fig. 49 (b))")
    return png(fig)


def _capaman(plot: bool) -> Outcome:
    c = capaman()
    r = c.training
    details = (Detail("RMS against the measured torques, model without friction [N m]", "-",
                      f"{c.rms_rigid:.3g}", None),
               Detail("RMS against the true (noise-free) torques [N m]", f"< noise RMS {c.rms_noise:.3g}",
                      f"{c.rms_true:.3g}", bool(c.rms_true < c.rms_noise)),
               Detail("the thesis: RMS 0.065 at about 30 iterations, stopped by mu reaching 1e15", "0.065, mu stop",
                      f"{c.rms_model:.3g} after {r.nit}: {r.message}", None),
               _restarts(c.restart_rms, c.seed))
    return Outcome(c.rms_model, c.rms_noise, details, capaman_plot(c) if plot else None,
                   note="CaPaMan's dimensions, masses, payload, friction law and noise are ASSUMPTION values "
                        "(dynamics/identification/capaman.py)")


def _outside(inside: float, outside: float, what: str, *extra: Detail) -> Outcome:
    """The degradation outside the training domain: outside RMS over inside RMS, against OUTSIDE_FACTOR."""
    head = Detail(what, "-", f"{inside:.3g} / {outside:.3g}", None)
    return Outcome(outside / inside, OUTSIDE_FACTOR, (head, *extra))


def _capaman_outside(plot: bool) -> Outcome:
    c = capaman()
    return _outside(c.rms_true, c.rms_outside, "RMS against the true torques, training motion / twice as fast [N m]",
                    Detail("twice as fast, model without friction [N m]", "-", f"{c.rms_outside_rigid:.3g}", None))


def _sine_valid(plot: bool) -> Outcome:
    a = sine()
    r = a.training
    details = (Detail("training RMS after the last iteration (thesis: about 1e-3 after 100)", "about 1e-3",
                      f"{r.rms[-1]:.3g} after {r.nit}", None),
               Detail("training RMS after 10 iterations (thesis: stable after about 10)", "-",
                      f"{r.rms[min(10, r.nit)]:.3g}", None),
               _restarts(a.restart_rms, a.seed))
    return Outcome(a.rms_valid, 0.01, details, sine_plot(a) if plot else None,
                   note="known part: Chebyshev T5(y) = 16 y^5 - 20 y^3 + 5 y "
                        "(the seed prints no polynomial: ASSUMPTION)")


def _sine_outside(plot: bool) -> Outcome:
    a = sine()
    return _outside(a.rms_valid, a.rms_outside, "RMS inside (200 random t in 0..4) / outside (t in 4..6)")


def _second_order_c(plot: bool) -> Outcome:
    b = second_order()
    r = b.training
    details = (Detail("K estimated from the identified part [N/m]", "10", f"{b.k_estimate:.6g}",
                      bool(abs(b.k_estimate - 10.0) <= 1e-3 * 10.0)),
               Detail("training RMS force error [N] (thesis: 1e-3 after 10 iterations)", "about 1e-3",
                      f"{r.rms[min(10, r.nit)]:.3g} after 10, {r.rms[-1]:.3g} after {r.nit}", None))
    return Outcome(b.c_estimate, 5.0, details, second_order_plot(b) if plot else None,
                   note="C and K: least squares of the identified NN(x', x) on x' and x over the training samples")


def _second_order_outside(plot: bool) -> Outcome:
    b = second_order()
    worst = min(v for _, _, v in b.validation)
    details = tuple(Detail(f"RMS force error, {n} [N]", "-", f"{v:.3g}", None) for n, _, v in b.validation)
    details += (Detail("RMS force error on the training excitation [N]", "-", f"{b.rms_train:.3g}", None),)
    return Outcome(worst / b.rms_train, OUTSIDE_FACTOR, details)


CASES = (
    Case("identification-sine", "identification (thesis sec. 4.3.3 A, Eq. 88-92, Figs 39-41)",
         "RMS error of the identified system on 200 random inputs in 0..4", "-",
         "printed in the seed", "the thesis: 'under 0.01' (10 neurons, 100 samples per batch, 100 iterations)",
         Tolerance("at_most", 0.0), _sine_valid, figure="Figs 39-41"),
    Case("identification-sine-outside", "identification (thesis sec. 4.4, case A)",
         "RMS outside the training domain (t in 4..6) over the RMS inside", "x",
         "printed in the seed", "the thesis: accuracy 'started to degenerate' outside the training range "
         "(read as at least 3x: ASSUMPTION)", Tolerance("at_least", 0.0), _sine_outside),
    Case("identification-second-order", "identification (thesis sec. 4.3.3 B, Figs 43-44)",
         "damping C estimated from the identified unknown part C x' + K x", "N s/m",
         "independent model", "the forward dynamics simulated with M = 1 kg, C = 5 N s/m, K = 10 N/m under "
         "10 N of 20 s period", Tolerance("rel", 1e-3, "N s/m"), _second_order_c, figure="Figs 44-45"),
    Case("identification-second-order-outside", "identification (thesis sec. 4.3.3 B, Fig. 45)",
         "smaller RMS force error of the two other excitations over the training RMS", "x",
         "printed in the seed", "the thesis's Fig. 45: 'less accuracy' for a 40 s sine and a 20 s cosine "
         "(read as at least 3x: ASSUMPTION)", Tolerance("at_least", 0.0), _second_order_outside),
    Case("identification-capaman", "identification (thesis sec. 4.3.3 C, Figs 46-49)",
         "RMS torque error of CaPaMan's inverse dynamics with the identified slider friction (actuators 1, 2)", "N m",
         "independent model", "the RMS of the torque measurement noise of the simulated experiment (the floor a "
         "model of the true system reaches)", Tolerance("rel", 0.1, "N m"), _capaman, figure="Fig. 49"),
    Case("identification-capaman-outside", "identification (thesis sec. 4.4, case C)",
         "RMS against the true torques, the motion twice as fast over the training motion", "x",
         "printed in the seed", "the thesis: accuracy 'started to degenerate' outside the training range "
         "(read as at least 3x: ASSUMPTION)", Tolerance("at_least", 0.0), _capaman_outside),
)


# ----------------------------------------------------------------------------------------------
# The identified model as the IWR feedforward's unknown-dynamics term (issue 20 item 3, last part)
# ----------------------------------------------------------------------------------------------
SHORT_PATH_S, SHORT_PATH_AMPLITUDE_M = 2.0, 0.002  # ASSUMPTION: the short leg path of the case
FEEDFORWARD_GAIN_BOUND = 0.75  # ASSUMPTION: "worth having" read as a max tool error at least 25 % smaller
SHORT_PATH_SHAPE = (1.0, -0.6, 0.8, -1.0, 0.4, 0.7)  # the six legs' share of the amplitude


def short_leg_path(robot: Any, period: float = 0.002) -> Any:
    """A short path from the robot's home (serial joints fixed): each leg moves out and back by
    SHORT_PATH_AMPLITUDE_M x SHORT_PATH_SHAPE along s = (1 - cos(w t))^2 / 4, w = 2 pi / D, over
    D = SHORT_PATH_S (peak leg speed 4 mm/s, the planned example's path legs' order, reversing at
    D/2; speed, acceleration and jerk zero at both ends, the jerk below w^3 A 1.6 = 0.1 m/s^3),
    then holds 0.4 s.
    A dynamics.trajectory.Trajectory sampled at ``period``."""
    from dynamics.trajectory import leg_move
    t = np.arange(0.0, SHORT_PATH_S + 0.4, period)
    w = 2 * np.pi / SHORT_PATH_S
    on = t <= SHORT_PATH_S
    c, si = np.cos(w * t), np.sin(w * t)
    s = np.where(on, 0.25 * (1 - c) ** 2, 0.0)
    sd = np.where(on, 0.5 * w * (1 - c) * si, 0.0)
    sdd = np.where(on, 0.5 * w * w * (si * si + (1 - c) * c), 0.0)
    return leg_move(robot.home, robot.n_serial, robot.full_joint_names, t, s, sd, sdd,
                    SHORT_PATH_AMPLITUDE_M * np.asarray(SHORT_PATH_SHAPE), period)


@dataclass(frozen=True)
class FeedforwardComparison:
    """The short path validated under ``phase-lag`` and ``phase-lag+nn`` (the identified seal
    friction in the load feedforward), and the identification itself (dynamics.identification.
    leg_friction)."""

    without: Any  # planner.validate.ValidationReport
    with_nn: Any
    identification: Any  # dynamics.identification.leg_friction.FrictionIdentification


@lru_cache(maxsize=1)
def feedforward_comparison() -> FeedforwardComparison:
    from dynamics.description import load_robot
    from dynamics.hybrid_plant import hybrid_reference, iwr_plant, load_platform_dynamics
    from planner.validate import ValidationSettings, leg_friction_identification, validate_trajectory
    robot = load_robot("iwr")
    tr = short_leg_path(robot)
    plant = iwr_plant(robot, load_platform_dynamics(robot.origin))
    ref, _, _ = hybrid_reference(robot, plant.model, tr)
    ident = leg_friction_identification(plant, ref.l[0], ref.g[0])  # what validate_trajectory uses for +nn
    a = validate_trajectory(robot, tr, ValidationSettings(controller="phase-lag"))
    b = validate_trajectory(robot, tr, ValidationSettings(controller="phase-lag+nn"))
    return FeedforwardComparison(a, b, ident)


def feedforward_plot(c: FeedforwardComparison) -> bytes:
    """The identified friction against the plant's law (left) and the leg tracking error of the
    short path's leg 1 without and with it in the feedforward (right)."""
    import casadi as ca

    from dynamics.hydraulics import friction_force
    fig, (ax1, ax2) = figure(1, 2, figsize=(11, 4))
    i = c.identification
    dom = i.domain_m_s
    v = np.linspace(-2 * dom, 2 * dom, 401)
    from dynamics.description import load_robot
    from dynamics.hybrid_plant import iwr_plant, load_platform_dynamics
    robot = load_robot("iwr")
    cyl = iwr_plant(robot, load_platform_dynamics(robot.origin)).cylinder
    ax1.plot(i.data.v.ravel() * 1e3, (i.data.hydraulic - i.data.rigid).ravel(), ".", ms=2, color="0.6",
             label="experiment: A1 p1 - A2 p2 - F_rigid")
    ax1.plot(v * 1e3, np.asarray(friction_force(cyl.friction, ca.DM(v))).ravel(), "-", color="0.2", lw=1,
             label="plant's friction law")
    ax1.plot(v * 1e3, i.network(v[:, None])[:, 0], "--", label="identified network")
    ax1.axvspan(-dom * 1e3, dom * 1e3, color="0.93")
    _label(ax1, "leg speed [mm/s]", "seal friction [N]", "Identified leg friction (training domain shaded)")
    for rep, name in ((c.without, "phase-lag"), (c.with_nn, "phase-lag+nn")):
        ax2.plot(rep.sim.t, rep.sim.leg_error[:, 0] * 1e6, lw=0.8, label=name)
    _label(ax2, "time [s]", "leg 1 tracking error [um]", "Short leg path: leg 1 error without / with the term")
    return png(fig)


def _feedforward(plot: bool) -> Outcome:
    c = feedforward_comparison()
    a, b, i = c.without, c.with_nn, c.identification
    static = 300.0  # N, the IWR's static seal friction (dynamics/robots/iwr_dynamics.toml)
    details = (
        Detail("max tool error without / with the identified term [um]", "-",
               f"{a.max_tool_error_m * 1e6:.3g} / {b.max_tool_error_m * 1e6:.3g}", None),
        Detail("max leg error without / with the identified term [um]", "-",
               f"{a.max_leg_error_m * 1e6:.3g} / {b.max_leg_error_m * 1e6:.3g}", None),
        Detail("both validations pass", "passed", f"{a.passed} / {b.passed}", bool(a.passed and b.passed)),
        Detail("experiment: A1 p1 - A2 p2 - F_rigid against the plant's friction law F_fr(l'), largest "
               "difference [N] (the data the network sees hold seed 001 Eq. 9c, 4)", "< 1e-6",
               f"{np.max(np.abs(i.data.hydraulic - i.data.rigid - i.data.true_friction)):.3g}",
               bool(np.max(np.abs(i.data.hydraulic - i.data.rigid - i.data.true_friction)) < 1e-6)),
        Detail("RMS of the identified friction against the plant's law inside the training domain "
               f"(|v| <= {i.domain_m_s * 1e3:.3g} mm/s) [N]", f"< 1 % of the static friction ({static:g} N)",
               f"{i.rms_true_inside:.3g}", bool(i.rms_true_inside < 0.01 * static)),
        Detail("the same outside the domain (|v| up to 3x the domain) over inside [x]",
               f">= {OUTSIDE_FACTOR:g} (thesis sec. 4.4)", f"{i.rms_true_outside / i.rms_true_inside:.3g}",
               bool(i.rms_true_outside >= OUTSIDE_FACTOR * i.rms_true_inside)),
        Detail("training: whole-system RMS force error with / without the network [N]", "-",
               f"{i.rms_model:.3g} / {i.rms_rigid:.3g} after {i.training.nit} iterations", None),
    )
    return Outcome(b.max_tool_error_m / a.max_tool_error_m, FEEDFORWARD_GAIN_BOUND, details,
                   feedforward_plot(c) if plot else None,
                   note="the excitation, its speed band and the short path are ASSUMPTION values "
                        "(dynamics/identification/leg_friction.py, service/reproductions/identification.py)")


CASES = CASES + (
    Case("identification-iwr-feedforward", "identification (thesis ch. 4, Eq. 81-92, as the IWR load feedforward's "
         "unknown-dynamics term)", "max tool error of a short slow leg path, phase-lag+nn (the identified seal "
         "friction fed forward) over phase-lag (the friction left to the loop)", "x", "independent model",
         "the same closed-loop simulation without the identified term (ratio 1: no change); the bound 0.75, "
         "at least 25 % smaller, is ASSUMPTION", Tolerance("at_most", 0.0), _feedforward, figure="cf. Fig. 49"),
)
