"""Reproductions of seed 000 (Zhai, Virvalo, Mattila, Saarinen): the CMM/SCEE water-hydraulic
manipulator of the ITER cassette maintenance, built-in robot ``cmm`` (dynamics/cmm/,
dynamics/robots/cmm.toml).

The seed's outcomes of its experiments are read off sentences about its figures ("five times
smaller", "three times better", "less than +/- 0.01 deg"); each case states how it measures the
simulated counterpart. Cases are named ``cmm-*`` (``stiffplan validate --only cmm``).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from service.reproductions.case import Case, Detail, Outcome, Tolerance
from service.reproductions.plots import figure, png

DEG = math.pi / 180.0


@lru_cache(maxsize=1)
def _desc():
    from dynamics.cmm.description import load_cmm
    return load_cmm("cmm")


def _error_plot(curves, title: str) -> bytes:
    """PNG of error curves (t [s], error [deg], label) against time."""
    fig, ax = figure(figsize=(8, 4))
    for t, e, label in curves:
        ax.plot(t, e, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error [deg]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    return png(fig)


def _kp_rule(plot: bool) -> Outcome:
    from dynamics.cmm.gains import gain_table
    t = gain_table(_desc())
    details = tuple(Detail(f"KP {r.joint} [mA/deg] (omega_n {r.omega_n_hz:.3g} Hz, delta_n {r.damping:.3g} "
                           f"ASSUMPTION, K_qa {r.k_qa_deg_s_ma:.3g} deg/s/mA)", f"{r.seed_kp_rule_ma_deg:g}",
                           f"{r.kp_rule_ma_deg:.4g}",
                           bool(abs(r.kp_rule_ma_deg - r.seed_kp_rule_ma_deg) <= 0.02 * r.seed_kp_rule_ma_deg))
                    for r in t.rows if r.joint != "tilt")
    details += (Detail("KP_des of Eq. 13 [mA/deg] (H = 1.5 %, dy = 0.05 deg, F_L = 0)", "3",
                       f"{t.kp_des_ma_deg:.4g}", bool(abs(t.kp_des_ma_deg - 3.0) <= 0.02 * 3.0)),)
    tilt = t.row("tilt")
    return Outcome(tilt.kp_rule_ma_deg, tilt.seed_kp_rule_ma_deg, details,
                   note="delta_n is chosen (ASSUMPTION) to reproduce the seed's gains; omega_n and K_qa come "
                        "from the model, so the case checks the chain Eq. 12 -> K_qa -> rule, not delta_n")


def _modes(plot: bool) -> Outcome:
    from dynamics.cmm.mechanics import joint_pair, vibration_modes
    d = _desc()
    lt = joint_pair(d, "lift-tilt")
    ch = joint_pair(d, "cro-hro")
    m_lt, m_ch = vibration_modes(lt, lt.pose), vibration_modes(ch, ch.pose)
    details = (Detail("lowest natural frequency of CRO-HRO at its test pose [Hz] (Fig. 7)", "around 1",
                      f"{m_ch.hz[0]:.3g}", bool(abs(m_ch.hz[0] - 1.0) <= 0.2)),
               Detail("second natural frequencies lift-tilt / CRO-HRO [Hz] (Figs 6, 8)", "(plots only)",
                      f"{m_lt.hz[1]:.3g} / {m_ch.hz[1]:.3g}"))
    pic = _modes_plot(lt, ch) if plot else None
    return Outcome(float(m_lt.hz[0]), 5.0, details, pic,
                   note="the hose volumes and the bulk modulus of water in hoses are ASSUMPTIONs chosen for "
                        "these two frequencies (cmm.toml)")


def _within(pair, q: np.ndarray) -> bool:
    """Both cylinders of the pair within their strokes at q [rad]."""
    x = pair.stroke_position(q)
    return bool(np.all(x >= 0) and np.all(x <= [pair.cylinder(k).stroke_m for k in range(2)]))


def _first_hz(pair, q_deg: list[float]) -> float:
    """The first natural frequency [Hz] at q [deg], NaN where a cylinder is beyond its stroke."""
    from dynamics.cmm.mechanics import vibration_modes
    q = np.radians(q_deg)
    return float(vibration_modes(pair, q).hz[0]) if _within(pair, q) else math.nan


def _modes_plot(lt, ch) -> bytes:
    """First natural frequencies over the joints' ranges within the strokes (the seed's Figs 5, 7)."""
    fig, (a, b) = figure(1, 2, figsize=(10, 4))
    for tilt in (-25.0, -15.0, -5.0):
        lifts = np.arange(0.0, 20.5, 1.0)
        a.plot(lifts, [_first_hz(lt, [x, tilt]) for x in lifts], label=f"tilt {tilt:g} deg")
    for hro in (-20.0, 0.0, 20.0):
        cros = np.arange(0.0, 80.5, 2.0)
        b.plot(cros, [_first_hz(ch, [x, hro]) for x in cros], label=f"HRO {hro:g} deg")
    a.set_xlabel("lift [deg]")
    b.set_xlabel("CRO [deg]")
    for ax, title in ((a, "lift-tilt (seed 000 Fig. 5)"), (b, "CRO-HRO (seed 000 Fig. 7)")):
        ax.set_ylabel("first natural frequency [Hz]")
        ax.set_title(title, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    return png(fig)


def _static_forces(plot: bool) -> Outcome:
    """Lift/tilt forces over the working range (grid of 1 deg, both cylinders within their strokes).
    ASSUMPTION: the working range lift 0..20 deg, tilt -30..0 deg (the seed gives none)."""
    from dynamics.cmm.mechanics import joint_pair, static_forces
    d = _desc()
    p = joint_pair(d, "lift-tilt")
    F = []
    for lift in np.arange(0.0, 20.5, 1.0):
        for tilt in np.arange(-30.0, 0.5, 1.0):
            q = np.radians([lift, tilt])
            if _within(p, q):
                F.append(static_forces(p, q) * p.counts())
    Fa = np.array(F) / 1e3
    lo, hi = Fa.min(axis=0), Fa.max(axis=0)
    pic = None
    if plot:
        fig, axes = figure(1, 2, figsize=(10, 4))
        for k, (ax, name, fig_no) in enumerate(zip(axes, ("lift", "tilt"), ("3", "4"))):
            for tilt in (-25.0, -15.0, -5.0):
                lifts = np.arange(0.0, 20.5, 1.0)
                ax.plot(lifts, [static_forces(p, np.radians([x, tilt]))[k] * p.counts()[k] / 1e3
                                if _within(p, np.radians([x, tilt])) else math.nan for x in lifts],
                        label=f"tilt {tilt:g} deg")
            ax.set_xlabel("lift [deg]")
            ax.set_ylabel(f"static {name} cylinder force [kN]")
            ax.set_title(f"{name} (seed 000 Fig. {fig_no})", fontsize=9)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
        pic = png(fig)
    details = (Detail("least lift cylinder force [kN] (Fig. 3)", "115", f"{lo[0]:.4g}",
                      bool(abs(lo[0] - 115) <= 0.1 * 115)),
               Detail("tilt cylinder force range [kN] (Fig. 4; a departure, docs/validation.md)", "138 - 199",
                      f"{lo[1]:.4g} - {hi[1]:.4g}"))
    return Outcome(float(hi[0]), 143.0, details, pic,
                   note=f"{len(F)} poses within both strokes; both cylinders of a joint together")


def _kqa_ratio(plot: bool) -> Outcome:
    from dynamics.cmm.mechanics import joint_pair, velocity_gains
    p = joint_pair(_desc(), "lift-tilt")
    r = velocity_gains(p, p.pose).retract_over_extend
    details = (Detail("lift K_qa_cyl retracting / extending", "around 1.4", f"{r[0]:.3g}", None),
               Detail("tilt K_qa_cyl retracting / extending", "around 1.4", f"{r[1]:.3g}", None))
    return Outcome(float(np.mean(r)), 1.4, details, note="at the open-loop test pose (lift 10 deg, tilt -15 deg)")


def _decoupling(plot: bool) -> Outcome:
    from dynamics.cmm.simulate import coupled_tracking
    d = _desc()
    coupled = coupled_tracking(d, decouple=False)
    dec = coupled_tracking(d, decouple=True)
    e_c, e_d = coupled.peak_error_deg(1, 1.0), dec.peak_error_deg(1, 1.0)
    lift = max(coupled.peak_error_deg(0, 1.0), dec.peak_error_deg(0, 1.0))
    details = (Detail("tilt tracking error, coupled [deg] (Fig. 18)", "+/- 0.1", f"+/- {e_c:.3g}", None),
               Detail("tilt tracking error, decoupled [deg] (Fig. 20)", "< +/- 0.02", f"+/- {e_d:.3g}",
                      bool(e_d <= 0.02)),
               Detail("lift tracking error [deg] (Figs 17, 19)", "< +/- 0.03", f"+/- {lift:.3g}", bool(lift <= 0.03)))
    pic = None
    if plot:
        pic = _error_plot([(coupled.t, coupled.error_deg()[:, 1], "tilt, phase-lag P (coupled, Fig. 18)"),
                           (dec.t, dec.error_deg()[:, 1], "tilt, with Eq. 18 decoupling (Fig. 20)"),
                           (dec.t, dec.error_deg()[:, 0], "lift (Fig. 19)")],
                          "lift at +/- 0.1 deg/s, tilt held (seed 000 Figs 17-20)")
    return Outcome(e_c / e_d, 5.0, details, pic, note="peak |error| after 1 s; the lift up 4 s, down 4 s")


def _cro_accuracy(plot: bool) -> Outcome:
    from dynamics.cmm.simulate import step_response
    d = _desc()
    p = step_response(d, "cro-hro", "cro", ("p", "table2"), step_deg=0.5, duration=8.0)
    a = step_response(d, "cro-hro", "cro", ("acc-fb", "table2"), step_deg=0.5, duration=8.0)
    e_p, e_a = p.peak_error_deg(0, 5.0), a.peak_error_deg(0, 5.0)
    details = (Detail("CRO steady error, P at the rule's 1.6 mA/deg [deg]", "exceeds +/- 0.05", f"+/- {e_p:.3g}", None),
               Detail("CRO steady error, acceleration feedback [deg]", "<= +/- 0.015", f"+/- {e_a:.3g}",
                      bool(e_a <= 0.015 + 1e-9)))
    pic = None
    if plot:
        pic = _error_plot([(p.t, p.error_deg()[:, 0], "P controller"),
                           (a.t, a.error_deg()[:, 0], "acceleration feedback (Eq. 19)")],
                          "CRO step of 0.5 deg at 0.5 s (seed 000 Fig. 22)")
    return Outcome(e_p / e_a, 3.0, details, pic, note="steady error: peak |error| 4.5-7.5 s after the step")


def _step(joint: str):
    def compute(plot: bool) -> Outcome:
        from dynamics.cmm.simulate import step_response
        r = step_response(_desc(), "lift-tilt", joint, ("table2", "table2"))
        k = ("lift", "tilt").index(joint)
        e = r.peak_error_deg(k, 3.0)
        other = r.peak_error_deg(1 - k, 3.0)
        pic = None
        if plot:
            fig_no = "14" if joint == "tilt" else "15"
            pic = _error_plot([(r.t, r.error_deg()[:, k], f"{joint} (phase-lag P, Table 2)")],
                              f"{joint} step of 0.2 deg at 0.5 s (seed 000 Fig. {fig_no})")
        return Outcome(e, 0.01, (Detail("held joint's error [deg]", "(not given)", f"+/- {other:.3g}"),), pic,
                       note="steady error: peak |error| 2.5-4.5 s after the step, resolver-read (0.0055 deg)")
    return compute


_SIM = "the closed-loop simulation (dynamics.cmm.simulate: valve, cylinders, 2-DOF mechanism, 2 ms sampling)"

CASES = (
    Case("cmm-kp-rule", "seed 000 section 5.1 (rule of thumb KP = 2 delta_n omega_n / (3 K_qa), Eq. 13)",
         "rule-of-thumb gain of the tilt joint", "mA/deg", "printed in the seed",
         "KP_tilt = 13, KP_lift = 18, KP_CRO = 1.6, KP_HRO = 15 mA/deg; KP_des = 3 mA/deg",
         Tolerance("rel", 0.02, "mA/deg"), _kp_rule),
    Case("cmm-modes", "seed 000 Eq. 10-12 (Figs 5-8)", "lowest natural frequency of lift-tilt at its test pose", "Hz",
         "printed in the seed", "'the lowest natural frequency is around 5 Hz' (lift-tilt), 'around 1 Hz' (CRO-HRO)",
         Tolerance("rel", 0.2, "Hz"), _modes, figure="Figs 5, 7"),
    Case("cmm-static-forces", "seed 000 section 3.2 (Figs 3-4, Eq. 7, 20-29)",
         "largest static lift cylinder force over the working range", "kN", "printed in the seed",
         "115-143 kN for the lift (Fig. 3), 138-199 kN for the tilt (Fig. 4)", Tolerance("rel", 0.1, "kN"),
         _static_forces, figure="Figs 3-4"),
    Case("cmm-velocity-gain-ratio", "seed 000 section 3.2 (K_qa_cyl, seed 001 Eq. 25)",
         "retracting over extending cylinder velocity gain, mean of lift and tilt", "-", "printed in the seed",
         "'in retraction direction around 1.4 times bigger than that of extension direction for both joints'",
         Tolerance("rel", 0.15), _kqa_ratio),
    Case("cmm-decoupling", "seed 000 section 5.3 (Eq. 15-18, Figs 18 and 20)",
         "tilt tracking error without over with the kinematic decoupling", "-", "printed in the seed",
         "'5 times smaller than the coupled case': +/- 0.1 deg to +/- 0.02 deg at 0.1 deg/s of lift; " + _SIM,
         Tolerance("rel", 0.3), _decoupling, figure="Fig. 20"),
    Case("cmm-cro-acc-feedback", "seed 000 section 5.4 (Eq. 19, Fig. 22)",
         "CRO steady error of the P controller over that with acceleration feedback", "-", "printed in the seed",
         "'three times better accuracies (<= +/- 0.015 deg)' than the P controller (> +/- 0.05 deg); " + _SIM,
         Tolerance("rel", 0.35), _cro_accuracy, figure="Fig. 22"),
    Case("cmm-step-tilt", "seed 000 section 5.2 (Eq. 14, Table 2, Fig. 14)", "tilt steady error after a step", "deg",
         "printed in the seed", "'less than +/- 0.01 deg for both joints'; " + _SIM, Tolerance("at_most", 0.0, "deg"),
         _step("tilt"), figure="Fig. 14"),
    Case("cmm-step-lift", "seed 000 section 5.2 (Eq. 14, Table 2, Fig. 15)", "lift steady error after a step", "deg",
         "printed in the seed", "'less than +/- 0.01 deg for both joints'; " + _SIM, Tolerance("at_most", 0.0, "deg"),
         _step("lift"), figure="Fig. 15"),
)
