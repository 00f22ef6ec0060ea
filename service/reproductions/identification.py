"""Reproductions of the thesis's chapter 4 identification (sec. 4.3.3 A and B, Eq. 81-92): a BP
network for the unknown part of a system trained on the whole system's data by the modified
Levenberg-Marquardt method (dynamics.identification), and the thesis's finding (sec. 4.4) that
the identified model is accurate only inside the training domain."""
from __future__ import annotations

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
