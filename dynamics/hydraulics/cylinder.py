"""Double-acting (single-rod) hydraulic cylinder: volumes, compliances, pressure build-up, force.

Chamber 1 = piston side (area A1), chamber 2 = rod side (A2). Stroke position x in [0, stroke]
(0 = fully retracted), positive velocity = extension.

Volumes and compliances (thesis Eq. 36, the same functions serve the stiffness model in
``stiffness.limb.cylinder_stiffness``: one source for both):
    V1 = A1 x + V01,  V2 = A2 (s - x) + V02                       (chamber oil, ``chamber_volumes``)
    C1 = (V1 + Vh1)/B_w + V1/B_c + Vh1/B_h,  C2 likewise           (``chamber_compliances``, m^3/Pa)
    beta_i = (V_i + Vh_i) / C_i                                    (``effective_bulk_moduli``)
i.e. fluid, cylinder wall and hose wall in series, each weighted by the volume it encloses.

Pressure build-up (seed 001 Eq. 9a-b / 15a-b, hoses lumped into the chambers):
    C1 p1' = Q1 - A1 x' - G_in (p1 - p2)
    C2 p2' = Q2 + A2 x' + G_in (p1 - p2)
with Q1, Q2 the flows INTO the chambers and G_in the internal (piston seal) leakage conductance.

Force (seed 001 Eq. 9c-d): F = p1 A1 - p2 A2 - F_fr(x') + F_stop(x, x').
Friction (seed 001 Eq. 6-8: viscous, Coulomb and static parts) made smooth for the integrator:
    F_fr = b v + [F_c + (F_s - F_c) exp(-(v / v_s)^2)] tanh(v / v_t)
(Stribeck form: the static part appears as a break-away peak F_s near v = 0, the sign function
of Eq. 7-8 as tanh with width v_t). ASSUMPTION: Eq. 8's stick phase (F_fr = F_ext at v = 0) is
replaced by this smooth law, whose steep slope b + F_s / v_t near v = 0 acts as a strong damper.
The seed gives neither velocity; chosen (and set per robot in its dynamics TOML):
v_t = 1 mm/s, so that the sliding friction is within 0.5 % of Eq. 7b's F_c sgn(v) above 3 v_t
(tanh 3 = 0.995), below the legs' speeds on a move; not narrower, because the slope b + F_s/v_t
(301 kN s/m for the IWR's seals) is the stiffest part of the plant and sets the integration step
(dynamics.simulate: 0.125 ms substeps with the Newton matrix per period keep the simulation
within 0.5 % of CVODES). v_s = 10 mm/s, typical for hydraulic seals: between v_t and v_s the
friction falls from F_s to F_c, a negative damper on which slowly moving legs stick-slip
(reported by dynamics.oscillation).
End stops: penalty springs with depth-ramped damping (no force jump at contact):
    F_stop = k_e d_0 - c_e v d_0/(d_0 + d_r) - k_e d_s - c_e v d_s/(d_s + d_r),
d_0 = max(-x, 0), d_s = max(x - s, 0), d_r = 1e-5 m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import casadi as ca

from dynamics.expr import ArrayOrExpr

if TYPE_CHECKING:
    from dynamics.description import Cylinder

_DEPTH_RAMP_M = 1e-5  # d_r of the end-stop damping ramp


@dataclass(frozen=True)
class Friction:
    """Piston friction parameters (seed 001 Eq. 6-8).

    Defaults: seed 001 Table 3, piston expansion column (b = 760 N s/m, |F_c0| = 71 N,
    |F_s0| = 245 N). ASSUMPTION: one symmetric set (the table's compression column, 945.6 N s/m,
    16.5 N, 210 N, is close); the seed gives no Stribeck velocity or smoothing width, so
    v_s = 0.01 m/s and v_t = 1e-3 m/s are chosen (module doc: why).
    """

    viscous_n_s_m: float = 760.0
    coulomb_n: float = 71.0
    static_n: float = 245.0
    stribeck_velocity_m_s: float = 0.01
    smoothing_velocity_m_s: float = 1.0e-3

    def __post_init__(self) -> None:
        for name in ("viscous_n_s_m", "coulomb_n", "static_n"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"Friction.{name} must be >= 0 and finite, got {v!r}")
        for name in ("stribeck_velocity_m_s", "smoothing_velocity_m_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"Friction.{name} must be positive, got {v!r}")


NO_FRICTION = Friction(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class HydraulicCylinder:
    """Double-acting cylinder (SI). Chamber 1 = piston side, chamber 2 = rod side.

    dead_volume_*: oil in the chamber at its shortest (x = 0 for chamber 1, x = stroke for 2);
    hose_volume_*: valve-to-port volume lumped into the chamber; bulk moduli of the fluid, the
    cylinder wall (as an effective modulus, inf = rigid) and the hose wall (inf = rigid);
    leakage_m3_s_pa: internal leakage conductance G_in between the chambers.
    """

    piston_area_m2: float
    rod_side_area_m2: float
    stroke_m: float
    dead_volume_piston_m3: float = 0.0
    dead_volume_rod_m3: float = 0.0
    hose_volume_piston_m3: float = 0.0
    hose_volume_rod_m3: float = 0.0
    bulk_modulus_fluid_pa: float = 2.2e9
    bulk_modulus_wall_pa: float = math.inf
    bulk_modulus_hose_pa: float = math.inf
    leakage_m3_s_pa: float = 0.0
    friction: Friction = field(default_factory=Friction)
    end_stop_stiffness_n_m: float = 1.0e9
    end_stop_damping_n_s_m: float = 1.0e5

    def __post_init__(self) -> None:
        for name in ("piston_area_m2", "rod_side_area_m2", "stroke_m", "bulk_modulus_fluid_pa",
                     "bulk_modulus_wall_pa", "bulk_modulus_hose_pa"):
            v = getattr(self, name)
            if not (v > 0) or math.isnan(v):
                raise ValueError(f"HydraulicCylinder.{name} must be positive, got {v!r}")
        for name in ("dead_volume_piston_m3", "dead_volume_rod_m3", "hose_volume_piston_m3", "hose_volume_rod_m3",
                     "leakage_m3_s_pa", "end_stop_stiffness_n_m", "end_stop_damping_n_s_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"HydraulicCylinder.{name} must be >= 0 and finite, got {v!r}")
        if self.rod_side_area_m2 > self.piston_area_m2:
            raise ValueError(f"rod-side area {self.rod_side_area_m2} m^2 exceeds the piston area "
                             f"{self.piston_area_m2} m^2")

    @classmethod
    def from_description(cls, cyl: Cylinder, *, friction: Friction | None = None, leakage_m3_s_pa: float = 0.0,
                         **kw: float) -> HydraulicCylinder:
        """Cylinder of a robot description (``dynamics.description.Cylinder``: bore, rod, stroke,
        dead/hose volumes, fluid/cylinder/hose bulk moduli). Friction, leakage and end stops are
        not in the description: given here (defaults as the dataclass)."""
        return _from_description_cached(cyl, friction or Friction(), float(leakage_m3_s_pa), tuple(sorted(kw.items())))

    @property
    def area_ratio(self) -> float:
        """A1 / A2 [-]."""
        return self.piston_area_m2 / self.rod_side_area_m2


def _from_description_cached(cyl: Cylinder, friction: Friction, leakage: float,
                             extra: tuple[tuple[str, float], ...]) -> HydraulicCylinder:
    key = (id(cyl), friction, leakage, extra)
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is cyl:
        return hit[1]
    (v01, v02), (vh1, vh2) = cyl.dead_volume, cyl.hose_volume
    out = HydraulicCylinder(
        piston_area_m2=cyl.area_piston, rod_side_area_m2=cyl.area_rod_side, stroke_m=cyl.stroke,
        dead_volume_piston_m3=v01, dead_volume_rod_m3=v02, hose_volume_piston_m3=vh1, hose_volume_rod_m3=vh2,
        bulk_modulus_fluid_pa=cyl.bulk_modulus_fluid, bulk_modulus_wall_pa=cyl.bulk_modulus_cylinder,
        bulk_modulus_hose_pa=cyl.bulk_modulus_hose, leakage_m3_s_pa=leakage, friction=friction, **dict(extra))
    if len(_CACHE) > 256:
        _CACHE.clear()
    _CACHE[key] = (cyl, out)  # keeps cyl alive, so its id cannot be reused while cached
    return out


_CACHE: dict = {}


def chamber_volumes(cyl: HydraulicCylinder, x: ArrayOrExpr) -> tuple[ArrayOrExpr, ArrayOrExpr]:
    """Oil volumes (V1, V2) [m^3] inside the two chambers at stroke position x [m] (thesis Eq. 36)."""
    return (cyl.piston_area_m2 * x + cyl.dead_volume_piston_m3,
            cyl.rod_side_area_m2 * (cyl.stroke_m - x) + cyl.dead_volume_rod_m3)


def fluid_volumes(cyl: HydraulicCylinder, x: ArrayOrExpr) -> tuple[ArrayOrExpr, ArrayOrExpr]:
    """Total compressed volumes (V1 + Vh1, V2 + Vh2) [m^3]: chamber plus its hose."""
    v1, v2 = chamber_volumes(cyl, x)
    return v1 + cyl.hose_volume_piston_m3, v2 + cyl.hose_volume_rod_m3


def chamber_compliances(cyl: HydraulicCylinder, x: ArrayOrExpr) -> tuple[ArrayOrExpr, ArrayOrExpr]:
    """Hydraulic capacitances (C1, C2) [m^3/Pa] of the chambers with their hoses (thesis Eq. 36,
    seed 001 Eq. 9's C1, C2): C = (V + Vh)/B_w + V/B_c + Vh/B_h."""
    v1, v2 = chamber_volumes(cyl, x)
    vh1, vh2 = cyl.hose_volume_piston_m3, cyl.hose_volume_rod_m3
    bw, bc, bh = cyl.bulk_modulus_fluid_pa, cyl.bulk_modulus_wall_pa, cyl.bulk_modulus_hose_pa
    c1 = (v1 + vh1) / bw + v1 / bc + vh1 / bh
    c2 = (v2 + vh2) / bw + v2 / bc + vh2 / bh
    return c1, c2


def effective_bulk_moduli(cyl: HydraulicCylinder, x: ArrayOrExpr) -> tuple[ArrayOrExpr, ArrayOrExpr]:
    """Effective bulk moduli (beta1, beta2) [Pa] of fluid, wall and hose in series:
    beta_i = (V_i + Vh_i) / C_i, so that C_i p_i' = (V_i + Vh_i)/beta_i p_i' (thesis Eq. 36)."""
    f1, f2 = fluid_volumes(cyl, x)
    c1, c2 = chamber_compliances(cyl, x)
    return f1 / c1, f2 / c2


def pressure_rates(cyl: HydraulicCylinder, x: ArrayOrExpr, v: ArrayOrExpr, p1: ArrayOrExpr, p2: ArrayOrExpr,
                   q1: ArrayOrExpr, q2: ArrayOrExpr) -> tuple[ArrayOrExpr, ArrayOrExpr]:
    """Chamber pressure rates (p1', p2') [Pa/s] (seed 001 Eq. 9a-b / 15a-b); q1, q2 [m^3/s] flow INTO
    chamber 1 (piston side) and chamber 2 (rod side), v [m/s] positive = extension."""
    c1, c2 = chamber_compliances(cyl, x)
    q_leak = cyl.leakage_m3_s_pa * (p1 - p2)
    return ((q1 - cyl.piston_area_m2 * v - q_leak) / c1,
            (q2 + cyl.rod_side_area_m2 * v + q_leak) / c2)


def friction_force(friction: Friction, v: ArrayOrExpr) -> ArrayOrExpr:
    """Smooth friction force [N] opposing the velocity v [m/s] (seed 001 Eq. 6-8, see module doc);
    positive for v > 0 (it is subtracted from the hydraulic force)."""
    f = friction
    peak = f.coulomb_n + (f.static_n - f.coulomb_n) * ca.exp(-(v / f.stribeck_velocity_m_s) ** 2)
    return f.viscous_n_s_m * v + peak * ca.tanh(v / f.smoothing_velocity_m_s)


def end_stop_force(cyl: HydraulicCylinder, x: ArrayOrExpr, v: ArrayOrExpr) -> ArrayOrExpr:
    """End-stop force [N] (positive = extending): penalty springs beyond x = 0 and x = stroke with
    depth-ramped damping (see module doc)."""
    k, c = cyl.end_stop_stiffness_n_m, cyl.end_stop_damping_n_s_m
    d0 = ca.fmax(-x, 0.0)
    ds = ca.fmax(x - cyl.stroke_m, 0.0)
    return k * d0 - c * v * d0 / (d0 + _DEPTH_RAMP_M) - k * ds - c * v * ds / (ds + _DEPTH_RAMP_M)


def piston_force(cyl: HydraulicCylinder, x: ArrayOrExpr, v: ArrayOrExpr, p1: ArrayOrExpr,
                 p2: ArrayOrExpr) -> ArrayOrExpr:
    """Net actuator force [N], positive = extending (seed 001 Eq. 9c-d):
    p1 A1 - p2 A2 - F_fr(v) + F_stop(x, v)."""
    return (p1 * cyl.piston_area_m2 - p2 * cyl.rod_side_area_m2 - friction_force(cyl.friction, v)
            + end_stop_force(cyl, x, v))
