"""Joint controllers of the CMM (seed 000 section 5) on the controller interface of
dynamics.control.base (``n_state``, ``initial_state``, ``law`` in CasADi, run once per 2 ms
period with the command held).

One :class:`JointPairController` drives the two valves of a 2-DOF system (commands as fractions
of the rated current, positive = extend). Per joint j, with e_j = theta_d,j - theta_j:
- the P controller: u_j = KP_j e_j; the phase-lag P-controller of Eq. 14, C(s) = KP / (tau s + 1),
  discretised exactly for the held error: y+ = a y + (1 - a) KP e, a = exp(-T / tau); KP is
  KP_p for e >= 0 (extending) and KP_n otherwise (Table 2);
- velocity feedforward P_d theta'_d (sections 5.2, 5.4);
- acceleration feedback -K_a theta''_j (Eq. 19, Fig. 21), theta'' the backward difference of the
  sampled joint velocity (ASSUMPTION: the seed does not say how the acceleration was measured;
  the resolver's 0.0055 deg steps twice differenced at 2 ms would be 1400 deg/s^2 of noise);
- the kinematic decoupling of Eq. 18 for the tilt joint (``decouple``): u_3 += A_hLT21(theta) /
  K_qa_cyl3 theta'_2,d, the lift's reference rate through the kinematic model, K_qa_cyl3 one
  constant (the mean of the tilt cylinder's extending and retracting gains at the test pose,
  as the seed assumes it constant).

Measurements (``meas``): theta (2,) [rad] as the resolver reads it, theta' (2,) [rad/s];
references (``ref``): theta_d (2,), theta'_d (2,).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import casadi as ca
import numpy as np

from dynamics.control.base import Controller

if TYPE_CHECKING:
    from dynamics.cmm.mechanics import JointPair
    from dynamics.expr import Expr


class HasPeriod(Protocol):
    """What these controllers need of the context: the control period [s]."""

    @property
    def period(self) -> float: ...


@dataclass(frozen=True)
class JointGainSet:
    """Gains of one joint in model units (unit command per rad, per rad/s, per rad/s^2): kp_p,
    kp_n, tau [s] (0 = plain P), kd (velocity feedforward), ka (acceleration feedback)."""

    kp_p: float
    kp_n: float
    tau: float
    kd: float
    ka: float = 0.0


class JointPairController(Controller):
    """See module doc. ``gains`` for the pair's two joints; ``decouple`` (lift-tilt only): the
    pair whose A_hLT21 feeds the tilt's Eq. 18 term and ``k_qa_cyl`` [m/s per unit command]."""

    def __init__(self, name: str, gains: tuple[JointGainSet, JointGainSet], decouple: JointPair | None = None,
                 k_qa_cyl: float = 0.0):
        self.name = name
        self.gains = gains
        self.decouple = decouple
        self.k_qa_cyl = float(k_qa_cyl)

    def n_state(self) -> int:
        return 4  # phase-lag outputs (2), previous sampled joint velocity (2)

    def initial_state(self, ctx: HasPeriod, ref0: np.ndarray, meas0: np.ndarray) -> np.ndarray:
        return np.concatenate([np.zeros(2), np.asarray(meas0, float)[2:4]])

    def law(self, ctx: HasPeriod, z: Expr, meas: Expr, ref: Expr) -> tuple[Expr, Expr]:
        T = ctx.period
        m: Any = meas  # SX or MX: CasADi's stubs do not type their operators across the union
        r: Any = ref
        zz: Any = z
        q, qd, qr, qdr = m[0:2], m[2:4], r[0:2], r[2:4]
        u: list[Any] = []
        y_next: list[Any] = []
        for j, g in enumerate(self.gains):
            e = qr[j] - q[j]
            kp = ca.if_else(e >= 0, g.kp_p, g.kp_n)
            a = math.exp(-T / g.tau) if g.tau > 0 else 0.0
            y = a * zz[j] + (1.0 - a) * kp * e
            uj = y + g.kd * qdr[j] - g.ka * (qd[j] - zz[2 + j]) / T
            u.append(uj)
            y_next.append(y)
        if self.decouple is not None:  # Eq. 18 on the tilt (second) joint
            A: Any = self.decouple.ah_fun(q)
            u[1] = u[1] + A[1, 0] / self.k_qa_cyl * qdr[0]
        return ca.vertcat(*u), ca.vertcat(*y_next, qd)
