"""Gain rules of a valve-controlled cylinder position loop (seed 000 section 5, seed 001 Eq. 22-25).

Commands are fractions of the rated valve current (u in [-1, 1]); gains are per metre of error
(the seed's mA/deg become 1/m of the unit command), velocity gains K_qa in m/s per unit command.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, TypeVar

import casadi as ca
import numpy as np

from dynamics.hydraulics import HydraulicCylinder, ServoValve, Supply, chamber_compliances

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from dynamics.expr import ArrayOrExpr


T = TypeVar("T", float, np.ndarray)  # a gain or a vector of gains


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


def phase_lag_design(omega_n_min: float, k_qa: T) -> tuple[T, float]:
    """Seed 000 Eq. 14: C(s) = KP / (tau s + 1), tau = 2 / omega_n,min, KP = 1 / (K_qa 5 tau).
    Returns (KP [1/m], tau [s]); KP per leg for a vector of gains K_qa."""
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


def _chamber_pressure(supply_edge: ArrayOrExpr, tank_edge: ArrayOrExpr, q: ArrayOrExpr, ps: float,
                      pt: float) -> ArrayOrExpr:
    """Steady pressure p [Pa] of a chamber fed by a supply edge of opening alpha and drained by a
    tank edge of opening beta (fractions of the full opening) with the net flow q [m^3/s per K_v,
    i.e. sqrt(Pa)] into the chamber: alpha sqrt(ps - p) - beta sqrt(p - pt) = q (orifice law of
    seed 001 Eq. 10 on the two edges of one port). With a = sqrt(ps - p), b = sqrt(p - pt),
    a^2 + b^2 = ps - pt, the line alpha a - beta b = q meets the circle at
        b = (-q beta + alpha sqrt((alpha^2 + beta^2)(ps - pt) - q^2)) / (alpha^2 + beta^2),
    p = pt + b^2 (b floored at 0: a flow the edges cannot pass leaves the chamber at tank
    pressure). DERIVED here (the seed's Eq. 22 is its beta = 0 case)."""
    dsum = supply_edge * supply_edge + tank_edge * tank_edge
    rad = ca.fmax(dsum * (ps - pt) - q * q, 0.0)
    b = ca.fmax((-q * tank_edge + supply_edge * ca.sqrt(rad)) / dsum, 0.0)
    return pt + b * b


def steady_command(cyl: HydraulicCylinder, valve: ServoValve, supply: Supply, velocity: ArrayOrExpr,
                   load_force: ArrayOrExpr, iterations: int = 8) -> ArrayOrExpr:
    """Valve command s (fraction of the full opening, = the held command at steady state) that
    moves the piston at ``velocity`` [m/s] against ``load_force`` [N] with the chamber pressures
    at rest (p1' = p2' = 0), through the valve's real edges: null leakage and lap included
    (dynamics.hydraulics.edge_openings). Seed 001 Eq. 20-25 solved without their neglect of the
    valve leakage (Eq. 21): Q_A = A1 v, Q_B = -A2 v, A1 p1 - A2 p2 = F, each chamber pressure
    by ``_chamber_pressure`` for a given s, and s by Newton's method on
        g(s) = A1 p1(s) - A2 p2(s) - F = 0
    (g increases with s), ``iterations`` steps from the leakage-free solution of Eq. 25
    (``velocity_gain``) plus the null-leakage holding command, s kept in [-1, 1]. The cylinder's
    internal leakage G_in is left out (ASSUMPTION: zero in the built-in robots).

    Why: a leaking critically centred valve at null holds p1 = p2 = (ps + pt)/2, i.e. a force
    (A1 - A2)(ps + pt)/2 that is not the leg's load; holding the real load takes a steady spool
    offset that Eq. 25 (no leakage) does not give. Without it a low-gain loop drifts until
    K_p e supplies the offset (e = s_hold / K_p: the IWR's 0.5 mm with the model-based gains).

    Works on floats, numpy vectors (elementwise, returns a numpy array) and CasADi expressions."""
    numeric = not isinstance(velocity, (ca.SX, ca.MX)) and not isinstance(load_force, (ca.SX, ca.MX))
    if numeric:
        vv, ff = np.broadcast_arrays(np.asarray(velocity, float), np.asarray(load_force, float))
        out = _steady_function(cyl, valve, supply, iterations)(vv.ravel(), ff.ravel())
        return np.asarray(out).reshape(vv.shape)
    v = velocity
    F = load_force
    s = _steady_start(cyl, valve, supply, v, F)
    g_fun = _steady_residual(cyl, valve, supply)
    for _ in range(iterations):
        g, dg = g_fun(s, v, F)
        s = ca.fmin(ca.fmax(s - g / ca.fmax(dg, 1e-9), -1.0), 1.0)
    return s


def _steady_start(cyl, valve, supply, v, F):
    """Leakage-free command (Eq. 25, ``velocity_gain``) plus the blocked-port holding offset of
    the leaking bridge: with leak opening l on every edge and no port flow, the force F' = F -
    (A1 - A2) pt is held at rho^2 = (dp A2 + F') / (dp A1 - F') (rho = (s + l) / l for s >= 0,
    l / (l - s) for s < 0, dp = ps - pt)."""
    A1, A2 = cyl.piston_area_m2, cyl.rod_side_area_m2
    ps, pt = supply.pressure_pa, supply.tank_pressure_pa
    dp = ps - pt
    s_v = ca.if_else(v >= 0, v / velocity_gain(cyl, valve, supply, F, True),
                     v / velocity_gain(cyl, valve, supply, F, False))
    leak = 0.5 * valve.leakage
    if leak <= 0:
        return s_v
    Fp = F - (A1 - A2) * pt
    rho = ca.sqrt(ca.fmax(dp * A2 + Fp, 1.0) / ca.fmax(dp * A1 - Fp, 1.0))
    s_h = ca.if_else(rho >= 1, leak * (rho - 1), leak * (1 - 1 / rho))
    return s_v + s_h


def _steady_residual(cyl: HydraulicCylinder, valve: ServoValve, supply: Supply) -> ca.Function:
    """g(s, v, F) and dg/ds (elementwise on column vectors) of ``steady_command``."""
    from dynamics.hydraulics.valve import edge_openings
    key = (cyl, valve, supply)
    hit = _RESIDUALS.get(key)
    if hit is not None:
        return hit
    A1, A2 = cyl.piston_area_m2, cyl.rod_side_area_m2
    ps, pt = supply.pressure_pa, supply.tank_pressure_pa
    s, v, F = ca.SX.sym("s"), ca.SX.sym("v"), ca.SX.sym("F")
    a_pa, a_at, a_pb, a_bt = edge_openings(valve, s)
    p1 = _chamber_pressure(a_pa, a_at, A1 * v / valve.kv, ps, pt)
    p2 = _chamber_pressure(a_pb, a_bt, -A2 * v / valve.kv, ps, pt)
    g = A1 * p1 - A2 * p2 - F
    fun = ca.Function("steady_residual", [s, v, F], [g, ca.jacobian(g, s)])
    _RESIDUALS[key] = fun
    return fun


_RESIDUALS: dict = {}


def _steady_function(cyl, valve, supply, iterations):
    """``steady_command`` on numpy vectors (v, F) -> s: one SX Function mapped over them."""
    v, F = ca.SX.sym("v"), ca.SX.sym("F")
    f = ca.Function("steady_command", [v, F], [steady_command(cyl, valve, supply, v, F, iterations)])

    def run(vv: np.ndarray, ff: np.ndarray) -> np.ndarray:
        return np.asarray(f.map(len(vv))(vv[None, :], ff[None, :])).ravel() if len(vv) else np.zeros(0)
    return run


def sampled_mode_poles(omega_n: float, damping: float, k_qa: float, kp: float, tau: float, ka: float,
                       period: float, spool_hz: float, spool_damping: float, kv: float = 0.0) -> np.ndarray:
    """Closed-loop poles [1/s] (continuous equivalents s = ln(lambda) / T) of one oil-column mode
    under the sampled leg controller of dynamics.control.linear, from the linear model:
    the third-order valve-cylinder model of seed 000 section 5.1 (velocity per command
    K_qa / (s^2 / omega_n^2 + 2 delta_n s / omega_n + 1), Fig. 21), the valve spool as a
    second-order lag (omega_s, zeta_s), the command held over the period T (exact ZOH
    discretisation by the matrix exponential); the discrete controller: phase-lag P of Eq. 14
    (y+ = a y + (1 - a) KP e, a = exp(-T / tau)) and the acceleration feedback of Eq. 19 with the
    acceleration a backward difference of the sampled velocity, u = y - K_a (v_k - v_{k-1}) / T
    - K_v v_k (``kv`` [s/m]: a velocity feedback, the D term of seed 001's PD, Eq. 28).

    Returns the eigenvalues of the 7-state closed-loop map (plant 5, lag filter, v_{k-1}), poles
    at the origin of the map (the delay state when K_a = 0) dropped."""
    Ad, Bd = _mode_zoh(omega_n, damping, k_qa, period, spool_hz, spool_damping)
    return _closed_loop_poles(Ad, Bd, kp, tau, ka, kv, period)


def _mode_zoh(omega_n: float, damping: float, k_qa: float, period: float, spool_hz: float,
              spool_damping: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretisation (Ad (5, 5), Bd (5,)) of ``sampled_mode_poles``' plant."""
    from scipy.linalg import expm
    w, ws = float(omega_n), 2.0 * math.pi * float(spool_hz)
    A = np.zeros((5, 5))
    B = np.zeros(5)
    A[0, 1] = A[1, 2] = A[3, 4] = 1.0            # x = [position, velocity, acceleration, spool, spool rate]
    A[2, 1], A[2, 2], A[2, 3] = -w * w, -2.0 * damping * w, w * w * k_qa
    A[4, 3], A[4, 4], B[4] = -ws * ws, -2.0 * spool_damping * ws, ws * ws
    E = np.zeros((6, 6))
    E[:5, :5], E[:5, 5] = A * period, B * period
    E = expm(E)
    return E[:5, :5], E[:5, 5]


def _closed_loop_poles(Ad: np.ndarray, Bd: np.ndarray, kp: float, tau: float, ka: float, kv: float,
                       period: float) -> np.ndarray:
    """Poles [1/s] of the plant (Ad, Bd) under the sampled controller of ``sampled_mode_poles``."""
    a = math.exp(-period / tau) if tau > 0 else 0.0
    K = np.zeros(7)  # u = a y - (1 - a) KP x0 - K_a (v - v_prev) / T - K_v v   (regulation: e = -x0)
    K[5], K[0], K[1], K[6] = a, -(1.0 - a) * kp, -ka / period - kv, ka / period
    F = np.zeros((7, 7))
    F[:5, :5] = Ad
    F[:5, :] += np.outer(Bd, K)
    F[5, 5], F[5, 0] = a, -(1.0 - a) * kp
    F[6, 1] = 1.0
    lam = np.linalg.eigvals(F)
    lam = lam[np.abs(lam) > 1e-12]
    return np.log(lam.astype(complex)) / period


def pole_damping(poles: np.ndarray) -> np.ndarray:
    """Damping ratios -Re(s) / |s| of poles s [1/s]."""
    s = np.asarray(poles, complex)
    return -s.real / np.abs(s)


def acceleration_gain_sampled(damping_target: float, damping: float, k_qa: float, omega_n: float, kp: float,
                              tau: float, period: float, spool_hz: float, spool_damping: float,
                              n_grid: int = 91) -> tuple[float, float]:
    """K_a [s^2/m] of seed 000 Eq. 19, K_a = 2 (delta - delta_n) / (K_qa omega_n), for the highest
    effective damping delta <= ``damping_target`` that the SAMPLED loop reaches, and that
    damping (the least damping ratio of the closed-loop poles, ``sampled_mode_poles``).

    Why not Eq. 19 with delta = 0.5 as seed 000 does: Eq. 19 is the continuous loop of Fig. 21;
    seed 000's CRO joint (1 Hz) is sampled a thousand times per period of its mode, the IWR's
    oil-column modes (40-180 Hz) only 3 to 12 times at 2 ms. The held command, the backward
    difference and the spool (120 Hz) lag the fed-back acceleration by 55 deg at 40 Hz and by
    more than 90 deg above about 70 Hz, where acceleration feedback removes damping instead
    (Eq. 19's gain for 0.5 drives the IWR's 150 Hz modes unstable). So delta is lowered along
    Eq. 19 until the sampled loop's least damping is largest; 0 (no acceleration feedback)
    where none helps."""
    Ad, Bd = _mode_zoh(omega_n, damping, k_qa, period, spool_hz, spool_damping)
    best = (0.0, float(np.min(pole_damping(_closed_loop_poles(Ad, Bd, kp, tau, 0.0, 0.0, period)))))
    for delta in np.linspace(damping, damping_target, n_grid)[1:]:
        ka = acceleration_gain(delta, damping, k_qa, omega_n)
        z = float(np.min(pole_damping(_closed_loop_poles(Ad, Bd, kp, tau, ka, 0.0, period))))
        if z > best[1] + 1e-9:
            best = (ka, z)
    return best
