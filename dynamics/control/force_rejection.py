"""Feedforward rejection of a measured tool force through the inverse dynamics (thesis Eq. 74-80,
publication I section 5), for valve-controlled legs.

Thesis Eq. 78-79: the tool force F acts on the drives as tau_f = P2(F); the controller adds the
compensation tau_c = D2(F) computed by its inverse model, so the drives see tau_c - tau_f ~ 0
(Eq. 80). Here D2 has two parts:
1. Mechanism (Eq. 78): the leg forces that balance the tool wrench at the reference pose,
   dF = -J^-T w_tool (J the leg Jacobian, w_tool about the X5 origin in X4 axes).
2. Hydraulics (not in the thesis, whose CaPaMan drives are force sources; DERIVED here): a
   valve-controlled leg changes its force only through the chamber pressures. At zero piston
   speed, C1 p1' = Q1, C2 p2' = Q2 and F' = A1 p1' - A2 p2'. With Q = K_v u sqrt(dp) through the
   open edges,
       u = F' / (K_v (A1 sqrt(dp_1) / C1 + A2 sqrt(dp_2) / C2)),
   dp the drops across the open edges (from the measured pressures: ps - p1 and p2 - pt to
   raise the force, p1 - pt and ps - p2 to lower it).
Sampling: the command is held over the period [t_k, t_k + T] and reaches the spool with the
valve's lag, so the controller commands the force change the tool load will make over
[t_k + d, t_k + T + d], d the spool's phase delay at the milling tooth frequency (arg of
w_v^2 / (w_v^2 - w^2 + 2 i zeta w_v w) over w), or its low-frequency group delay 2 zeta_v / w_v
without a milling model. A held command can only ramp the force within a period, so the model
force is first averaged over one period (a moving average centred on each instant, 8 points):
the jumps of the cutting force at each tooth exit then become ramps the legs can follow, and
the residual (force minus its average) has zero mean over every period, which keeps the beat
between the tooth harmonics and the sampling rate (e.g. 10 x 51 Hz against 500 Hz) out of the
compensation.
Sources of the force:
- ``source="model"``: the controller's disturbance model (the cutting-force model of publication
  I Eq. 4 with the spindle angle known, e.g. from an encoder) predicts the force over the next
  period: the "exact model" of thesis Eq. 80 when the model equals the plant's.
- ``source="measured"``: the sampled force sensor signal, its rate from the last two samples
  (no prediction: a delay of about one period plus the valve lag).
``gain`` scales the whole compensation (1.1 = a 10 % model error).
Holding term (a base controller with a load feedforward, control.linear ``load_ff``): the rate
command above only moves the pressures; at steady state a leaking critically centred valve
needs a spool offset that depends on the load it holds (control.gains.steady_command), so a
steady tool load left to the loop costs a steady error s_hold / KP (4 um of the legs' mean
error under the example's milling). The controller adds the change of that holding command,
    s(l'_d, F_d + dF) - s(l'_d, F_d),
F_d the base's load force of the reference motion, dF = -J^-T w the legs' share of the tool
wrench (its period average over the next period, or the sampled force sensor signal).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import casadi as ca

from dynamics.control.base import ControlContext, Controller, measurement_view, reference_view
from dynamics.disturbances import ToolLoad, tool_wrench_x4
from dynamics.hydraulics import chamber_compliances
from dynamics.mechanics.stewart_dynamics import leg_kinematics

if TYPE_CHECKING:
    from dynamics.expr import Expr


def _leg_force_rate_command(ctx: ControlContext, m, dF_rate, legs):
    """Valve command that changes the leg forces at the rate dF_rate (6,) [N/s] at rest."""
    cyl, valve, sup = ctx.cylinder, ctx.valve, ctx.supply
    x = legs - ctx.length_min
    c1, c2 = chamber_compliances(cyl, x)
    A1, A2 = cyl.piston_area_m2, cyl.rod_side_area_m2
    ps, pt = sup.pressure_pa, sup.tank_pressure_pa
    up = A1 * ca.sqrt(ca.fmax(ps - m.p1, 1e3)) / c1 + A2 * ca.sqrt(ca.fmax(m.p2 - pt, 1e3)) / c2
    down = A1 * ca.sqrt(ca.fmax(m.p1 - pt, 1e3)) / c1 + A2 * ca.sqrt(ca.fmax(ps - m.p2, 1e3)) / c2
    return ca.if_else(dF_rate >= 0, dF_rate / (valve.kv * up), dF_rate / (valve.kv * down))


class ForceRejection(Controller):
    """A base controller plus the feedforward compensation of the tool load (see module doc)."""

    def __init__(self, base: Controller, load_model: ToolLoad | None = None, source: str = "model",
                 gain: float = 1.0):
        if source not in ("model", "measured"):
            raise ValueError(f"source must be 'model' or 'measured', got {source!r}")
        if source == "model" and load_model is None:
            raise ValueError("source='model' needs the controller's load model")
        self.base = base
        self.load_model = load_model
        self.source = source
        self.gain = float(gain)
        self.name = f"{base.name}+ff"

    def n_state(self) -> int:
        return self.base.n_state() + 6  # + the previous measured tool wrench

    def initial_state(self, ctx: ControlContext, ref0: np.ndarray, meas0: np.ndarray) -> np.ndarray:
        m = measurement_view(np.asarray(meas0, float))
        return np.concatenate([self.base.initial_state(ctx, ref0, meas0), np.asarray(m.w_tool, float)])

    def _wrench_about_origin(self, ctx: ControlContext, R, t):
        return tool_wrench_x4(self.load_model, R, ctx.model.tool, ctx.R_tool, t)

    def _averaged(self, ctx: ControlContext, R, t, n: int = 8):
        T = ctx.period
        return sum(self._wrench_about_origin(ctx, R, t + T * ((j + 0.5) / n - 0.5)) for j in range(n)) / n

    def delay(self, ctx: ControlContext) -> float:
        """Spool delay d [s] the compensation leads by (see module doc)."""
        v = ctx.valve
        wv, zeta = v.omega, v.spool_damping
        mill = None if self.load_model is None else self.load_model.milling
        if mill is None:
            return 2.0 * zeta / wv
        w = 2.0 * np.pi * mill.tooth_frequency_hz
        return float(np.arctan2(2.0 * zeta * wv * w, wv * wv - w * w) / w)

    def law(self, ctx: ControlContext, z: Expr, meas: Expr, ref: Expr) -> tuple[Expr, Expr]:
        nb = self.base.n_state()
        u, zb = self.base.law(ctx, z[0:nb], meas, ref)
        m, r = measurement_view(meas), reference_view(ref)
        T = ctx.period
        _, _, _, J = leg_kinematics(ctx.model, r.R, r.p)
        if self.source == "model":
            d = self.delay(ctx)
            t0 = r.t[0]
            w1 = self._averaged(ctx, r.R, t0 + d)
            w2 = self._averaged(ctx, r.R, t0 + T + d)
            w_rate = (w2 - w1) / T
            w_hold = 0.5 * (w1 + w2)
        else:
            w_rate = (m.w_tool - z[nb:nb + 6]) / T
            w_hold = m.w_tool
        dF_rate = -ca.solve(J.T, w_rate) * self.gain
        u = u + _leg_force_rate_command(ctx, m, dF_rate, m.l)
        if getattr(self.base, "load_ff", False):
            from dynamics.control.gains import steady_command
            F_d = self.base.load_force(ctx, r)
            dF = -ca.solve(J.T, w_hold) * self.gain
            u = u + (steady_command(ctx.cylinder, ctx.valve, ctx.supply, r.ld, F_d + dF)
                     - steady_command(ctx.cylinder, ctx.valve, ctx.supply, r.ld, F_d))
        return u, ca.vertcat(zb, m.w_tool)
