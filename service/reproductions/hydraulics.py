"""Reproductions of the hydraulic components' closed forms and published ratings (dynamics.hydraulics).

- seed 000: the Moog 30-417 servovalve, 6.9 l/min at 35 bar per control notch; its pressure
  gain 0.4 p_s at 1.2 % of the rated current with a null leakage below 4-5 %.
- seed 001 Table 3 (expansion): seal friction b = 760 N s/m, F_c0 = 71 N, F_s0 = 245 N.
- closed forms: the spool's rated second-order poles; a hose's lumped R-L-C mode (seed 001 Eq. 14).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from service.reproductions.case import Case, Detail, Outcome, Tolerance

QN, DPN = 6.9e-3 / 60, 35e5  # seed 000: Moog 30-417, 6.9 l/min [m^3/s] at 35 bar [Pa] per control notch
PS, PT = 140e5, 0.0  # seed 000: 140 bar supply, tank at 0 gauge [Pa]


def _scalar(x: Any) -> float:
    """A numeric result of a function over numpy-or-CasADi values (dynamics.expr.ArrayOrExpr) as a float."""
    return float(x)


def _valve_rating(plot: bool) -> Outcome:
    from dynamics.hydraulics import ServoValve, valve_flows
    v = ServoValve(QN, DPN)
    qa, qb = map(_scalar, valve_flows(v, 1.0, PS, PT, PS - DPN, PT + DPN))
    qa_r, qb_r = map(_scalar, valve_flows(v, -1.0, PS, PT, PT + DPN, PS - DPN))
    tol = 1e-5  # the regularisation of sqrt near dp = 0 (dynamics.hydraulics.signed_sqrt)
    lpm = 60e3
    def edge(item: str, q: float, sign: float) -> Detail:
        return Detail(item, f"{sign * QN * lpm:.4g}", f"{q * lpm:.4g}", bool(abs(q - sign * QN) <= tol * QN))

    details = (edge("B -> T at +1 [l/min]", qb, -1.0), edge("A -> T at -1 [l/min]", qa_r, -1.0),
               edge("P -> B at -1 [l/min]", qb_r, 1.0))
    return Outcome(float(qa) * lpm, QN * lpm, details)


def _pressure_gain(plot: bool) -> Outcome:
    """Blocked ports, p_t = 0, leak opening l per edge: Q_A = 0 gives p_A = p_s (l+s)^2 /
    ((l+s)^2 + l^2), p_B = p_s l^2 / ((l+s)^2 + l^2), so p_A - p_B = 0.4 p_s at s = 0.012 needs
    (l+s)/l = sqrt(1.4/0.6): a null leakage 2 l = 4.55 %; the model's blocked-port pressures
    (roots of Q = 0) with that leakage must give the seed's 0.4 p_s."""
    from scipy.optimize import brentq

    from dynamics.hydraulics import ServoValve, valve_flows
    lk = 0.012 / (math.sqrt(1.4 / 0.6) - 1)
    v = ServoValve(QN, DPN, leakage=2 * lk)
    pa = brentq(lambda p: _scalar(valve_flows(v, 0.012, PS, 0.0, p, 0.0)[0]), 0, PS, xtol=1e-6)
    pb = brentq(lambda p: _scalar(valve_flows(v, 0.012, PS, 0.0, 0.0, p)[1]), 0, PS, xtol=1e-6)
    return Outcome((pa - pb) / PS, 0.4, (Detail("null leakage that gives it [% of Q_N]", "< 4-5 (seed 000)",
                                                f"{200 * lk:.2f}", bool(abs(2 * lk - 0.0455) <= 5e-4)),))


def _friction(plot: bool) -> Outcome:
    from dynamics.hydraulics import Friction, friction_force
    f = Friction()
    vs = np.linspace(1e-5, 0.01, 20001)
    peak = max(_scalar(friction_force(f, v)) for v in vs)
    slide = _scalar(friction_force(f, 1.0))
    back = _scalar(friction_force(f, -0.5))
    jump = _scalar(friction_force(f, 1e-9)) - _scalar(friction_force(f, -1e-9))
    details = (Detail("sliding at 1 m/s: b v + F_c0 [N]", "831", f"{slide:.6g}",
                      bool(abs(slide - 831.0) <= 1e-9 * 831)),
               Detail("at -0.5 m/s [N]", "-451", f"{back:.6g}", bool(abs(back + 451.0) <= 1e-9 * 451)),
               Detail("continuous through v = 0 [N]", "0", f"{jump:.2e}", bool(abs(jump) < 1e-3)))
    return Outcome(peak, 245.0, details, note="the break-away peak near v = 0 (Stribeck curve)")


def _spool(plot: bool) -> Outcome:
    import casadi as ca

    from dynamics.hydraulics import ServoValve, spool_rhs
    v = ServoValve(QN, DPN, spool_frequency_hz=120.0, spool_damping=0.6)
    s, sd, c = ca.SX.sym("s"), ca.SX.sym("sd"), ca.SX.sym("c")
    f = ca.vertcat(*spool_rhs(v, s, sd, c))  # type: ignore[arg-type]  # SX in, SX out
    J = np.array(ca.evalf(ca.substitute(ca.jacobian(f, ca.vertcat(s, sd)), ca.vertcat(s, sd, c), ca.DM.zeros(3))))
    lam = np.linalg.eigvals(J)
    zeta = -lam.real / np.abs(lam)
    return Outcome(float(np.abs(lam).max() / (2 * math.pi)), 120.0,
                   (Detail("damping ratio of the poles", "0.6", f"{zeta.min():.12g}",
                           bool(np.allclose(zeta, 0.6, rtol=1e-12))),))


def _hose(plot: bool) -> Outcome:
    """2 m of 10 mm water line: R = 128 mu L / (pi d^4), I = rho L / A, C = A L / beta by hand;
    a closed-end line rings at 1 / (2 pi sqrt(I C)) damped by R / (2 I)."""
    import casadi as ca

    from dynamics.hydraulics import Hose, supply_line_rhs
    h = Hose.from_geometry(2.0, 0.01, 1e9)
    A = math.pi * 0.01**2 / 4
    R, Ind, C = 128 * 1e-3 * 2.0 / (math.pi * 1e-8), 998 * 2.0 / A, A * 2.0 / 1e9
    p, q = ca.SX.sym("p"), ca.SX.sym("q")
    f = ca.vertcat(*supply_line_rhs(h, 1e7, p, q, 0.0))  # type: ignore[arg-type]  # SX in, SX out
    J = np.array(ca.evalf(ca.substitute(ca.jacobian(f, ca.vertcat(p, q)), ca.vertcat(p, q), ca.DM([1e7, 0]))))
    lam = np.linalg.eigvals(J)
    w_hand = 1.0 / math.sqrt(Ind * C)
    details = (Detail("R, I, C by hand", f"{R:.6g}, {Ind:.6g}, {C:.6g}",
                      f"{h.resistance_pa_s_m3:.6g}, {h.inertance_pa_s2_m3:.6g}, {h.capacitance_m3_pa:.6g}",
                      bool(np.allclose([h.resistance_pa_s_m3, h.inertance_pa_s2_m3, h.capacitance_m3_pa], [R, Ind, C],
                                       rtol=1e-13))),
               Detail("decay rate R / (2 I) [1/s]", f"{R / (2 * Ind):.6g}", f"{-lam[0].real:.6g}",
                      bool(abs(-lam[0].real - R / (2 * Ind)) <= 1e-12 * R / (2 * Ind))))
    return Outcome(float(np.abs(lam[0]) / (2 * math.pi)), w_hand / (2 * math.pi), details)


CASES = (
    Case("seed000-valve-rating", "seed 000 (Moog 30-417 rating)", "P -> A flow at full opening and 35 bar drop",
         "l/min", "printed in the seed", "6.9 l/min at 35 bar per control notch",
         Tolerance("rel", 1e-5, "l/min"), _valve_rating),
    Case("seed000-pressure-gain", "seed 000 (Moog 30-417 pressure gain)",
         "blocked-port pressure difference at 1.2 % of rated current over p_s", "-",
         "printed in the seed", "0.4 p_s at 1.2 % of the rated current (10 mA)",
         Tolerance("rel", 1e-4), _pressure_gain),
    Case("seed001-table3-friction", "seed 001 Table 3 (Eq. 6-8)", "break-away friction peak near v = 0", "N",
         "printed in the seed", "F_s0 = 245 N (with b = 760 N s/m, F_c0 = 71 N)",
         Tolerance("rel", 0.05, "N"), _friction),
    Case("hydraulic-spool-poles", "servovalve spool model (dynamics.hydraulics.spool_rhs)",
         "natural frequency of the linearised spool", "Hz", "closed form",
         "the rated second order: 120 Hz, damping 0.6 (the modulus of its poles)",
         Tolerance("rel", 1e-12, "Hz"), _spool),
    Case("hydraulic-hose-mode", "seed 001 Eq. 14 (lumped hose)", "closed-end LC frequency of 2 m of 10 mm line", "Hz",
         "closed form", "1 / (2 pi sqrt(I C)) with R, I, C from the line's geometry by hand",
         Tolerance("rel", 1e-12, "Hz"), _hose),
)
