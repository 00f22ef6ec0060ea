"""Reproductions of the thesis's chapter 4 identification (sec. 4.3.3 A and B, Eq. 81-92): a BP
network for the unknown part of a system trained on the whole system's data by the modified
Levenberg-Marquardt method (dynamics.identification), and the thesis's finding (sec. 4.4) that
the identified model is accurate only inside the training domain."""
from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from dynamics.identification.cases import (SecondOrderIdentification, SineIdentification, identify_second_order,
                                           identify_sine, sine_system, t5)
from service.reproductions.case import Case, Detail, Outcome, Tolerance
from service.reproductions.plots import figure, png

OUTSIDE_FACTOR = 10.0  # ASSUMPTION: "degenerates" outside the training domain read as a 10x larger RMS


@lru_cache(maxsize=1)
def sine() -> SineIdentification:
    return identify_sine()


@lru_cache(maxsize=1)
def second_order() -> SecondOrderIdentification:
    return identify_second_order()


def _training_axis(ax: Any, rms: np.ndarray, ylabel: str, title: str) -> None:
    """The batch RMS per iteration on a log axis."""
    ax.semilogy(rms, "o-", ms=3)
    ax.set_xlabel("iteration")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)


def sine_plot(a: SineIdentification) -> bytes:
    """Training RMS per iteration (cf. thesis Fig. 39) and the model against the system on the
    random inputs and outside the domain (cf. Figs 40-41)."""
    fig, (ax1, ax2) = figure(1, 2, figsize=(11, 4))
    _training_axis(ax1, a.training.rms, "RMS of the batch error [-]", "Training (cf. thesis Fig. 39)")
    net = a.training.network
    tt = np.linspace(0.0, a.t_outside[-1], 400)
    ax2.plot(tt, sine_system(tt)[:, 0], "-", color="0.3", lw=1, label="system sin(0.5 pi t)")
    ax2.plot(a.t_valid, t5(net(a.t_valid[:, None]))[:, 0], ".", ms=4, label="model, 200 random inputs")
    ax2.plot(a.t_outside, t5(net(a.t_outside[:, None]))[:, 0], "x", ms=4, label="model outside the training domain")
    ax2.axvspan(a.t_outside[0], a.t_outside[-1], color="0.92")
    ax2.set_ylim(-1.6, 1.6)
    ax2.set_xlabel("input t")
    ax2.set_ylabel("output")
    ax2.legend(fontsize=7, loc="lower left")
    ax2.set_title("Model against the system (cf. thesis Figs 40-41)", fontsize=9)
    return png(fig)


def second_order_plot(b: SecondOrderIdentification) -> bytes:
    """Training RMS (cf. thesis Fig. 44 (a)), the force error on the training data (Fig. 44 (c))
    and on the two other excitations (Fig. 45 (b), (d))."""
    from dynamics.identification.cases import M_KG
    fig, (ax1, ax2) = figure(1, 2, figsize=(11, 4))
    _training_axis(ax1, b.training.rms, "RMS force error [N]", "Training (cf. thesis Fig. 44 (a))")
    net = b.training.network
    for name, r in (("training: sin, 20 s period", b.response),) + tuple((n, r) for n, r, _ in b.validation):
        F = M_KG * r.a + net(np.column_stack([r.v, r.x]))[:, 0]
        ax2.plot(r.t, F - r.force, label=name)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("model force - applied force [N]")
    ax2.legend(fontsize=7)
    ax2.set_title("Inverse-dynamics error (cf. thesis Figs 44 (c), 45 (b), (d))", fontsize=9)
    return png(fig)


def _sine_valid(plot: bool) -> Outcome:
    a = sine()
    r = a.training
    details = (Detail("training RMS after the last iteration (thesis: about 1e-3 after 100)", "about 1e-3",
                      f"{r.rms[-1]:.3g} after {r.nit}", None),
               Detail("training RMS after 10 iterations (thesis: stable after about 10)", "-",
                      f"{r.rms[min(10, r.nit)]:.3g}", None),
               Detail("final training RMS of the 5 seeded starts (the lowest is used)", "-",
                      ", ".join(f"{v:.2g}" for v in a.restart_rms) + f" (seed {a.seed})", None))
    return Outcome(a.rms_valid, 0.01, details, sine_plot(a) if plot else None,
                   note="known part: Chebyshev T5(y) = 16 y^5 - 20 y^3 + 5 y "
                        "(the seed prints no polynomial: ASSUMPTION)")


def _sine_outside(plot: bool) -> Outcome:
    a = sine()
    return Outcome(a.rms_outside / a.rms_valid, OUTSIDE_FACTOR,
                   (Detail("RMS inside (200 random t in 0..4) / outside (t in 4..6)", "-",
                           f"{a.rms_valid:.3g} / {a.rms_outside:.3g}", None),))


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
         "(read as at least 10x: ASSUMPTION)", Tolerance("at_least", 0.0), _sine_outside),
    Case("identification-second-order", "identification (thesis sec. 4.3.3 B, Figs 43-44)",
         "damping C estimated from the identified unknown part C x' + K x", "N s/m",
         "independent model", "the forward dynamics simulated with M = 1 kg, C = 5 N s/m, K = 10 N/m under "
         "10 N of 20 s period", Tolerance("rel", 1e-3, "N s/m"), _second_order_c, figure="Figs 44-45"),
    Case("identification-second-order-outside", "identification (thesis sec. 4.3.3 B, Fig. 45)",
         "smaller RMS force error of the two other excitations over the training RMS", "x",
         "printed in the seed", "the thesis's Fig. 45: 'less accuracy' for a 40 s sine and a 20 s cosine "
         "(read as at least 10x: ASSUMPTION)", Tolerance("at_least", 0.0), _second_order_outside),
)
