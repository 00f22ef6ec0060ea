"""Four-way servovalve: orifice flows of the four metering edges and second-order spool dynamics.

Model (seed 001 Eq. 10, the valve as a hydraulic Wheatstone bridge of four orifices): the spool
position ``spool`` is a fraction of the full opening in [-1, 1]; positive connects supply -> A
(piston side) and B (rod side) -> tank. Each metering edge e is an orifice

    Q_e = K_v a_e sign(dp_e) sqrt(|dp_e|),        K_v = Q_N / sqrt(dp_N)        (orifice law)

with Q_N the rated flow of one edge at its rated pressure drop dp_N (seed 000: Moog 30-417,
6.9 l/min at 35 bar per control notch) and a_e >= 0 the edge's opening as a fraction of the full
opening:

    a_PA = max(+s + u - o, 0) + l,   a_AT = max(-s + u - o, 0) + l,
    a_PB = max(-s + u - o, 0) + l,   a_BT = max(+s + u - o, 0) + l,    (s clipped to [-1, 1])

u the underlap and o the overlap (fractions of the full opening; both 0 = critically centred,
the default) and l the constant null-leakage opening (seed 001 Eq. 13b beyond the threshold
current: a constant leak conductance K_0,leak on every edge; see ``ServoValve.leakage``).
Seed 001 Eq. 13a's polynomial main-path function near i = 0 is not implemented: its identified
coefficients (Table 1) are unreadable in the seed; the linear opening above is its
``K_1,main i`` branch with K_0,main = 0.

Flows into the cylinder ports: Q_A = Q_PA - Q_AT, Q_B = Q_PB - Q_BT.

Regularisation: sign(dp) sqrt(|dp|) is replaced by dp / (dp^2 + dp_r^2)^(1/4) (``signed_sqrt``),
smooth and odd, with slope 1/sqrt(dp_r) at dp = 0 instead of infinity; its relative error is
below dp_r^2 / (4 dp^2) (2e-6 at 35 bar for the default dp_r = 1e4 Pa = 0.1 bar).

Spool dynamics (seed 000: "90 deg bandwidth > 100 Hz"; a second-order servovalve has 90 deg of
phase lag at its natural frequency):  s'' = w_v^2 (c - s) - 2 zeta_v w_v s',  c the command as a
fraction of the rated current.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from dynamics.expr import ArrayOrExpr


@dataclass(frozen=True)
class ServoValve:
    """Servovalve rating and dynamics (SI).

    rated_flow_m3_s: flow of ONE metering edge at ``rated_pressure_drop_pa`` and full opening.
    spool_frequency_hz, spool_damping: second-order spool dynamics.
    underlap, overlap: fractions of the full opening (0 and 0 = critically centred).
    leakage: null leakage, the supply-to-tank flow at null with blocked ports as a fraction of
        the rated flow when every edge sees the rated drop (p_s - p_t = 2 dp_N); seed 000 gives
        "< 4 %" for the Moog 30-417. Implemented as a constant extra opening leakage / 2 on
        every edge (two edges in series per path, two paths). 0 = no leakage (default).
    rated_current_a: current of full opening (seed 000: 10 mA); used only to convert commands.
    regularisation_pa: dp_r of ``signed_sqrt``.
    """

    rated_flow_m3_s: float
    rated_pressure_drop_pa: float
    spool_frequency_hz: float = 100.0
    spool_damping: float = 0.7
    underlap: float = 0.0
    overlap: float = 0.0
    leakage: float = 0.0
    rated_current_a: float = 0.010
    regularisation_pa: float = 1.0e4

    def __post_init__(self) -> None:
        for name in ("rated_flow_m3_s", "rated_pressure_drop_pa", "spool_frequency_hz", "spool_damping",
                     "rated_current_a", "regularisation_pa"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ServoValve.{name} must be positive and finite, got {v!r}")
        for name in ("underlap", "overlap", "leakage"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v < 1):
                raise ValueError(f"ServoValve.{name} must lie in [0, 1), got {v!r}")
        if self.underlap > 0 and self.overlap > 0:
            raise ValueError("a valve has either an underlap or an overlap, not both")

    @property
    def kv(self) -> float:
        """Flow coefficient K_v = Q_N / sqrt(dp_N) of one fully open edge [m^3/s/sqrt(Pa)]."""
        return self.rated_flow_m3_s / math.sqrt(self.rated_pressure_drop_pa)

    @property
    def omega(self) -> float:
        """Spool natural frequency w_v [rad/s]."""
        return 2.0 * math.pi * self.spool_frequency_hz


def signed_sqrt(dp: ArrayOrExpr, dp_r: float) -> ArrayOrExpr:
    """Regularised sign(dp) sqrt(|dp|) = dp / (dp^2 + dp_r^2)^(1/4) [sqrt(Pa)] (see module doc)."""
    return dp / (dp * dp + dp_r * dp_r) ** 0.25


def edge_openings(valve: ServoValve, spool: ArrayOrExpr) -> tuple[ArrayOrExpr, ArrayOrExpr, ArrayOrExpr, ArrayOrExpr]:
    """Openings (a_PA, a_AT, a_PB, a_BT) of the four metering edges, fractions of the full opening.

    The spool's travel ends at full opening: the metering uses the spool position clipped to
    [-1, 1] (the second-order spool may overshoot a full step command by a few per cent).
    """
    lap = valve.underlap - valve.overlap
    leak = 0.5 * valve.leakage
    s = ca.fmin(ca.fmax(spool, -1.0), 1.0)
    pos = ca.fmax(s + lap, 0.0) + leak
    neg = ca.fmax(-s + lap, 0.0) + leak
    return pos, neg, neg, pos


def edge_flows(valve: ServoValve, spool: ArrayOrExpr, p_supply: ArrayOrExpr, p_tank: ArrayOrExpr, p_a: ArrayOrExpr,
               p_b: ArrayOrExpr) -> tuple[ArrayOrExpr, ArrayOrExpr, ArrayOrExpr, ArrayOrExpr]:
    """Flows (Q_PA, Q_AT, Q_PB, Q_BT) [m^3/s] through the four metering edges, each positive in
    its nominal direction (P -> A, A -> T, P -> B, B -> T) (seed 001 Eq. 10a-d):
    Q_e = K_v a_e ssqrt(dp_e), ssqrt = ``signed_sqrt``."""
    a_pa, a_at, a_pb, a_bt = edge_openings(valve, spool)
    r = valve.regularisation_pa
    kv = valve.kv
    return (kv * a_pa * signed_sqrt(p_supply - p_a, r), kv * a_at * signed_sqrt(p_a - p_tank, r),
            kv * a_pb * signed_sqrt(p_supply - p_b, r), kv * a_bt * signed_sqrt(p_b - p_tank, r))


def valve_flows(valve: ServoValve, spool: ArrayOrExpr, p_supply: ArrayOrExpr, p_tank: ArrayOrExpr, p_a: ArrayOrExpr,
                p_b: ArrayOrExpr) -> tuple[ArrayOrExpr, ArrayOrExpr]:
    """Flows (Q_A, Q_B) [m^3/s] INTO port A (piston side) and port B (rod side) (seed 001 Eq. 10).

    Q_A = K_v (a_PA ssqrt(p_s - p_A) - a_AT ssqrt(p_A - p_t)),
    Q_B = K_v (a_PB ssqrt(p_s - p_B) - a_BT ssqrt(p_B - p_t)), ssqrt = ``signed_sqrt``.
    """
    q_pa, q_at, q_pb, q_bt = edge_flows(valve, spool, p_supply, p_tank, p_a, p_b)
    return q_pa - q_at, q_pb - q_bt


def spool_rhs(valve: ServoValve, spool: ArrayOrExpr, spool_rate: ArrayOrExpr,
              command: ArrayOrExpr) -> tuple[ArrayOrExpr, ArrayOrExpr]:
    """Second-order spool dynamics: (d spool/dt, d spool_rate/dt) [1/s, 1/s^2].

    s'' = w_v^2 (command - s) - 2 zeta_v w_v s'  (command and s as fractions of the full opening).
    """
    w = valve.omega
    return spool_rate, w * w * (command - spool) - 2.0 * valve.spool_damping * w * spool_rate
