"""Modal decoupling control of the six legs (seed 000 Eq. 10-12 and 15-18, generalised).

Seed 000 removes the kinematic coupling of a closed chain by feeding the coupled joint's
velocity forward through the kinematic model (Eq. 18: u_3 = C_3 dtheta_3 + A_hLT21 / K_qa
dtheta_2) and tunes each loop to the natural frequency of the vibration mode that dominates it
(Eq. 10-12, 14). For the Stewart legs the planner already gives leg-space references, so the
velocity feedforward l'_d / K_qa is the kinematic decoupling term; what still couples the legs is
the platform: its oil-column modes (M* l'' + K_h l = 0, seed 001 Eq. 5a with K_h of the
cylinders) mix all six legs, and a per-leg phase-lag controller must be tuned to the LOWEST of
them (Eq. 14). Here the error is split into those modes (K_h phi = omega^2 M* phi, computed at
the start pose), each mode gets its own phase-lag P of Eq. 14 with tau_i = 2 / omega_i and loop
gain 1 / (5 tau_i) = omega_i / 10, and the mode commands are mapped back to the legs:
    eta = Phi^-1 e,   y_i = C_i(s) eta_i,   u = (l'_d + Phi y) / K_qa.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from scipy.linalg import eigh

from dynamics.control.base import ControlContext, Controller, measurement_view, reference_view
from dynamics.control.linear import _dir, estimate_leg_plant

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from dynamics.expr import Expr


class ModalDecoupledController(Controller):
    """See module doc. ``omega`` (6,) modal frequencies [rad/s], ``Phi`` (6, 6) mode shapes (columns,
    leg space), ``k_qa_out``/``k_qa_in`` (6,) leg velocity gains."""

    name = "decoupled"

    def __init__(self, omega: ArrayLike, Phi: ArrayLike, k_qa_out: ArrayLike, k_qa_in: ArrayLike):
        self.omega = np.asarray(omega, float)
        self.Phi = np.asarray(Phi, float)
        self.Phi_inv = np.linalg.inv(self.Phi)
        self.k_out = np.asarray(k_qa_out, float)
        self.k_in = np.asarray(k_qa_in, float)

    def n_state(self) -> int:
        return 6

    def law(self, ctx: ControlContext, z: Expr, meas: Expr, ref: Expr) -> tuple[Expr, Expr]:
        m, r = measurement_view(meas), reference_view(ref)
        eta = ca.DM(self.Phi_inv) @ (r.l - m.l)
        tau = 2.0 / self.omega
        a = np.exp(-ctx.period / tau)
        gain = 1.0 / (5.0 * tau)  # loop gain [1/s] of Eq. 14, K_qa applied below
        y = ca.DM(a) * z + ca.DM((1.0 - a) * gain) * eta
        v = r.ld + ca.DM(self.Phi) @ y
        u = v / _dir(v, ca.DM(self.k_out), ca.DM(self.k_in))
        return u, y


def decoupled_controller(ctx: ControlContext, ref0: np.ndarray, damping: float = 0.05) -> ModalDecoupledController:
    """Modes and velocity gains at the reference's first sample."""
    est = estimate_leg_plant(ctx, ref0, damping)
    w2, Phi = eigh(np.diag(est.stiffness), est.mass_matrix)
    return ModalDecoupledController(np.sqrt(w2), Phi, est.k_qa_out, est.k_qa_in)
