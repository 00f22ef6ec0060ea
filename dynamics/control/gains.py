"""Gain rules of a valve-controlled cylinder position loop (seed 000 section 5, seed 001 Eq. 22-25).

Commands are fractions of the rated valve current (u in [-1, 1]); gains are per metre of error
(the seed's mA/deg become 1/m of the unit command), velocity gains K_qa in m/s per unit command.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from dynamics.hydraulics import HydraulicCylinder, ServoValve, Supply, chamber_compliances

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from dynamics.expr import ArrayOrExpr


def velocity_gain(cyl: HydraulicCylinder, valve: ServoValve, supply: Supply, load_force: ArrayOrExpr,
                  extending: bool = True) -> ArrayOrExpr:
    """Steady piston speed per unit command [m/s] against a load force F [N] (positive = the
    force the cylinder must push with), critically centred valve, no leakage.

    Seed 001 Eq. 20-25: with Q1 = A1 v through the supply edge and Q2 = A2 v through the tank
    edge, p1 = ps - A1^2 v^2 / C^2, p2 = pt + A2^2 v^2 / C^2 and A1 p1 - A2 p2 = F give
        extending:  v / u = K_v sqrt((A1 ps - A2 pt - F) / (A1^3 + A2^3)).
    DERIVED AGAIN for retraction (Eq. 22 writes only the extending case): supply to the rod side,
    piston side to tank, p2 = ps - A2^2 v^2 / C^2, p1 = pt + A1^2 v^2 / C^2, so
        retracting: v / u = K_v sqrt((F - A1 pt + A2 ps) / (A1^3 + A2^3)).
    The radicand is floored at 1 Pa m^2 (the valve stalls beyond the available force).
    Works on floats and CasADi expressions.
    """
    A1, A2 = cyl.piston_area_m2, cyl.rod_side_area_m2
    ps, pt = supply.pressure_pa, supply.tank_pressure_pa
    num = (A1 * ps - A2 * pt - load_force) if extending else (load_force - A1 * pt + A2 * ps)
    return valve.kv * ca.sqrt(ca.fmax(num, 1.0) / (A1 ** 3 + A2 ** 3))


def hydraulic_stiffness(cyl: HydraulicCylinder, x: ArrayOrExpr) -> ArrayOrExpr:
    """Oil-column stiffness k_h = A1^2 / C1 + A2^2 / C2 [N/m] at stroke x (thesis Eq. 36)."""
    c1, c2 = chamber_compliances(cyl, x)
    return cyl.piston_area_m2 ** 2 / c1 + cyl.rod_side_area_m2 ** 2 / c2


def kp_desired(hysteresis: float, accuracy: float, load_force: float, cyl: HydraulicCylinder, supply: Supply,
               u_max: float = 1.0) -> float:
    """Seed 000 Eq. 13: KP_des = u_max (H/(100 dy) + F_L / (20 (A1 + A2) p_s dy)) [1/m].

    hysteresis H in percent, accuracy dy [m], load force F_L [N]."""
    A1, A2 = cyl.piston_area_m2, cyl.rod_side_area_m2
    return u_max * (hysteresis / (100.0 * accuracy) + load_force / (20.0 * (A1 + A2) * supply.pressure_pa * accuracy))


def kp_rule_of_thumb(damping: ArrayLike, omega_n: ArrayLike, k_qa: ArrayLike) -> np.ndarray | float:
    """Seed 000 (Virvalo and Mattila): KP = 2 delta_n omega_n / (3 K_qa) for M_r <= 1 dB [1/m]
    (elementwise on arrays)."""
    return 2.0 * damping * omega_n / (3.0 * k_qa)


def phase_lag_design(omega_n_min: float, k_qa: float) -> tuple[float, float]:
    """Seed 000 Eq. 14: C(s) = KP / (tau s + 1), tau = 2 / omega_n,min, KP = 1 / (K_qa 5 tau).
    Returns (KP [1/m], tau [s])."""
    tau = 2.0 / omega_n_min
    return 1.0 / (k_qa * 5.0 * tau), tau


def acceleration_gain(damping_target: float, damping: float, k_qa: float, omega_n: float) -> float:
    """Seed 000 Eq. 19 solved for K_a: delta = delta_n + K_qa K_a omega_n / 2 [s^2/m]."""
    return max(0.0, 2.0 * (damping_target - damping) / (k_qa * omega_n))


def effective_leg_masses(M_star: np.ndarray) -> np.ndarray:
    """Mass seen by each leg with the others held [kg]: 1 / (M*^-1)_ii (seed 001 Eq. 5a)."""
    return 1.0 / np.diag(np.linalg.inv(np.asarray(M_star, float)))


def natural_frequency(k_h: float, mass: float) -> float:
    """omega_n = sqrt(k_h / m) [rad/s] of the oil column carrying the mass."""
    return math.sqrt(k_h / mass)
