"""One valve-controlled hydraulic servo axis: specification (TOML), simulation and response metrics.

This is how a hydraulic leg is sized first: one 4-way servovalve, one double-acting cylinder, a
mass and a constant force, open-loop or under proportional position control.

File format (TOML, SI units; unknown keys are rejected)::

    [supply]                       # pressures absolute (the vapour pressure is)
    pressure_pa = 14.1e6           # supply pressure p_s (required)
    tank_pressure_pa = 1.0e5       # tank pressure p_t (default 101325: ASSUMPTION, a tank open
                                   # to the atmosphere; 0 would be a vacuum)
    vapour_pressure_pa = 2.3e3     # cavitation threshold (default: water at 20 C); a run with a
                                   # chamber below it fails (``AxisResult.failures``)

    [supply_line]                  # optional lumped line pump -> valve P port (seed 001 Eq. 14)
    length_m = 2.0                 # (required in the section)
    diameter_m = 0.01              # inner diameter (required in the section)
    bulk_modulus_pa = 1.0e9        # effective, fluid in the hose wall (default 1e9)
    density_kg_m3 = 998.0          # default: water at 20 C
    viscosity_pa_s = 1.0e-3        # default: water at 20 C

    [return_line]                  # optional, valve T port -> tank; same keys as [supply_line]

    [valve]
    rated_flow_m3_s = 1.15e-4      # flow of ONE metering edge at the rated drop (required)
    rated_pressure_drop_pa = 3.5e6 # rated drop per edge (required)
    spool_frequency_hz = 100.0     # spool natural frequency (default 100)
    spool_damping = 0.7            # spool damping ratio (default 0.7)
    lap = "zero"                   # "zero" (critically centred, default) | "underlap" | "overlap"
    lap_fraction = 0.0             # size of the lap as a fraction of the full opening (needed
                                   # and > 0 unless lap = "zero")
    null_leakage = 0.0             # total null leakage / rated flow (seed 000: < 0.04), default 0
    rated_current_a = 0.010        # full-opening current (reported only), default 10 mA
    regularisation_pa = 1.0e4      # dp_r of the regularised orifice square root, default 1e4

    [cylinder]
    piston_area_m2 = 1.9635e-3     # A1 (required)
    rod_side_area_m2 = 9.4562e-4   # A2 < A1 (required)
    stroke_m = 0.3                 # (required)
    dead_volume_piston_m3 = 2e-5   # oil in chamber 1 at x = 0, > 0 (required)
    dead_volume_rod_m3 = 2e-5      # oil in chamber 2 at x = stroke, > 0 (required)
    hose_volume_piston_m3 = 0.0    # valve-to-port volumes lumped into the chambers (default 0)
    hose_volume_rod_m3 = 0.0
    bulk_modulus_pa = 2.2e9        # fluid bulk modulus (required)
    bulk_modulus_wall_pa = inf     # cylinder wall as an effective modulus (default rigid)
    bulk_modulus_hose_pa = inf     # hose wall (default rigid)
    viscous_friction_n_s_m = 760.0 # b (default: seed 001 Table 3, expansion)
    coulomb_friction_n = 71.0      # F_c0 (default: Table 3)
    static_friction_n = 245.0      # F_s0 break-away (Table 3; default: = coulomb_friction_n)
    stribeck_velocity_m_s = 0.01   # default 0.01 (ASSUMPTION, see dynamics.hydraulics.cylinder)
    friction_smoothing_m_s = 1e-3  # tanh width of the Coulomb sign (default 1e-3)
    leakage_m3_s_pa = 0.0          # internal leakage conductance (default 0)
    end_stop_stiffness_n_m = 1e9   # default 1e9
    end_stop_damping_n_s_m = 1e5   # default 1e5

    [load]
    mass_kg = 300.0                # moving mass (required)
    force_n = 0.0                  # constant external force, positive = pushing the rod in

    [initial]
    position_m = 0.15              # from the fully retracted end (default: mid stroke)
    p_piston_pa = ...              # both or neither; default: the force-balanced null pressures
    p_rod_pa = ...                 # (see ``null_pressures``)

    [control]
    mode = "open-loop"             # "open-loop" | "position-p" (required)
    opening = 0.1                  # open-loop: valve command, fraction -1..1, from step_time_s
    kp_per_m = 10.0                # position-p: opening = kp (ref - x), clipped to -1..1
    step_to_m = 0.16               # position-p: ref steps from the initial position to this
    step_time_s = 0.0              # time of the step (default 0)
    period_s = 0.0                 # 0 = continuous control; else sampled, zero-order hold
                                   # (a whole multiple of the sample period)

    [solver]                       # optional
    method = "cvodes"              # "cvodes" (default) | "trapezoid"
    abstol = 1e-8                  # CVODES tolerances (defaults 1e-8)
    reltol = 1e-8
    substeps = 1                   # trapezoid steps per output sample (default 1) ...
    max_step_s = 1e-4              # ... and at least sample period / max_step_s (default 1e-4)
    newton_iterations = 2          # trapezoid Newton iterations per step (default 2)
    jit = false                    # compile the trapezoid step with gcc (default false)

State of the simulation: x (stroke position), v, p1 (piston side), p2 (rod side), spool, spool
rate, then the line states if any (``state_names``). Equations: dynamics.hydraulics (valve seed 001
Eq. 10, chambers Eq. 9 / 15a-b, friction Eq. 6-8), m x'' = F_piston - F_load.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from dynamics.description_base import NonNeg, Positive
from dynamics.errors import InputError
from dynamics.solver_status import integrator_failed
from dynamics.expr import Expr
from dynamics.hydraulics.cylinder import (Friction, HydraulicCylinder, chamber_compliances, effective_bulk_moduli,
                                          fluid_volumes, piston_force, pressure_rates)
from dynamics.hydraulics.supply import CavitationReport, Supply, cavitation
from dynamics.hydraulics.hose import Hose, return_line_rhs, supply_line_rhs
from dynamics.hydraulics.valve import ServoValve, edge_flows, spool_rhs, valve_flows
from dynamics.integrate import Cvodes, Trapezoid, closed_loop, period_step, run_segments
from dynamics.toml_file import read_toml_file

Fraction = Annotated[float, Field(ge=0, lt=1)]

# Vapour pressure of water at 20 C, absolute [Pa] (2.34 kPa in steam tables): the default
# cavitation threshold of an axis file, whose pressures are absolute.
WATER_VAPOUR_PRESSURE_PA = 2.3e3
# Default tank pressure, absolute [Pa]: ASSUMPTION, a tank open to the standard atmosphere.
ATMOSPHERE_PA = 101325.0


class AxisSpecError(InputError):
    """An axis file that cannot be used; the message names the file, the field and the value."""


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class _MInf(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=True)


class SupplySpec(_M):
    pressure_pa: Positive
    tank_pressure_pa: NonNeg = ATMOSPHERE_PA
    vapour_pressure_pa: float = WATER_VAPOUR_PRESSURE_PA

    @model_validator(mode="after")
    def _order(self) -> SupplySpec:
        if not self.pressure_pa > self.tank_pressure_pa:
            raise ValueError(f"pressure_pa {self.pressure_pa} must exceed tank_pressure_pa {self.tank_pressure_pa}")
        return self


class ValveSpec(_M):
    rated_flow_m3_s: Positive
    rated_pressure_drop_pa: Positive
    spool_frequency_hz: Positive = 100.0
    spool_damping: Positive = 0.7
    lap: Literal["zero", "underlap", "overlap"] = "zero"
    lap_fraction: Fraction = 0.0
    null_leakage: Fraction = 0.0
    rated_current_a: Positive = 0.010
    regularisation_pa: Positive = 1.0e4

    @model_validator(mode="after")
    def _lap(self) -> ValveSpec:
        if self.lap == "zero" and self.lap_fraction != 0:
            raise ValueError(f"lap_fraction = {self.lap_fraction} given with lap = 'zero' "
                             "(use 'underlap' or 'overlap')")
        if self.lap != "zero" and not self.lap_fraction > 0:
            raise ValueError(f"lap = '{self.lap}' needs lap_fraction > 0 (a fraction of the full opening)")
        return self


class CylinderSpec(_MInf):
    piston_area_m2: Positive
    rod_side_area_m2: Positive
    stroke_m: Positive
    dead_volume_piston_m3: Positive
    dead_volume_rod_m3: Positive
    hose_volume_piston_m3: NonNeg = 0.0
    hose_volume_rod_m3: NonNeg = 0.0
    bulk_modulus_pa: Positive
    bulk_modulus_wall_pa: Positive = math.inf
    bulk_modulus_hose_pa: Positive = math.inf
    viscous_friction_n_s_m: NonNeg = 760.0
    coulomb_friction_n: NonNeg = 71.0
    static_friction_n: NonNeg | None = None
    stribeck_velocity_m_s: Positive = 0.01
    friction_smoothing_m_s: Positive = 1.0e-3
    leakage_m3_s_pa: NonNeg = 0.0
    end_stop_stiffness_n_m: NonNeg = 1.0e9
    end_stop_damping_n_s_m: NonNeg = 1.0e5

    @model_validator(mode="after")
    def _finite(self) -> CylinderSpec:
        for k, v in self.__dict__.items():
            if v is not None and k not in ("bulk_modulus_wall_pa", "bulk_modulus_hose_pa") and not math.isfinite(v):
                raise ValueError(f"{k} must be finite, got {v}")
        if self.static_friction_n is not None and self.static_friction_n < self.coulomb_friction_n:
            raise ValueError(f"static_friction_n {self.static_friction_n} must be >= coulomb_friction_n "
                             f"{self.coulomb_friction_n} (break-away force)")
        if not self.rod_side_area_m2 < self.piston_area_m2:
            raise ValueError(f"rod_side_area_m2 {self.rod_side_area_m2} must be smaller than piston_area_m2 "
                             f"{self.piston_area_m2}")
        return self


class LoadSpec(_M):
    mass_kg: Positive
    force_n: float = 0.0


class InitialSpec(_M):
    position_m: float | None = None
    p_piston_pa: float | None = None
    p_rod_pa: float | None = None

    @model_validator(mode="after")
    def _pair(self) -> InitialSpec:
        if (self.p_piston_pa is None) != (self.p_rod_pa is None):
            raise ValueError("give both p_piston_pa and p_rod_pa, or neither (then the null pressures are used)")
        return self


class ControlSpec(_M):
    mode: Literal["open-loop", "position-p"]
    opening: Annotated[float, Field(ge=-1, le=1)] | None = None
    kp_per_m: Positive | None = None
    step_to_m: float | None = None
    step_time_s: NonNeg = 0.0
    period_s: NonNeg = 0.0

    @model_validator(mode="after")
    def _mode_keys(self) -> ControlSpec:
        if self.mode == "open-loop":
            if self.opening is None:
                raise ValueError("mode = 'open-loop' needs 'opening' (a fraction -1..1)")
            if self.kp_per_m is not None or self.step_to_m is not None:
                raise ValueError("mode = 'open-loop' takes 'opening', not 'kp_per_m'/'step_to_m'")
        else:
            if self.kp_per_m is None or self.step_to_m is None:
                raise ValueError("mode = 'position-p' needs 'kp_per_m' and 'step_to_m'")
            if self.opening is not None:
                raise ValueError("mode = 'position-p' takes 'kp_per_m' and 'step_to_m', not 'opening'")
        return self


class SolverSpec(_M):
    method: Literal["cvodes", "trapezoid"] = "cvodes"
    abstol: Positive = 1e-8
    reltol: Positive = 1e-8
    substeps: Annotated[int, Field(ge=1)] = 1
    max_step_s: Positive = 1e-4
    newton_iterations: Annotated[int, Field(ge=1)] = 2
    jit: bool = False

    def method_object(self, sample_period_s: float = 1e-4) -> Cvodes | Trapezoid:
        """The integrator settings; the trapezoid takes at least ceil(sample period / max_step_s)
        steps per output sample (a 40-60 Hz hydraulic mode needs steps of about 1e-4 s)."""
        if self.method == "cvodes":
            return Cvodes(abstol=self.abstol, reltol=self.reltol)
        sub = max(self.substeps, math.ceil(sample_period_s / self.max_step_s - 1e-9))
        return Trapezoid(substeps=sub, newton_iterations=self.newton_iterations, jit=self.jit)


class LineSpec(_M):
    """A lumped supply or return line (dynamics.hydraulics.hose)."""

    length_m: Positive
    diameter_m: Positive
    bulk_modulus_pa: Positive = 1.0e9
    density_kg_m3: Positive = 998.0
    viscosity_pa_s: Positive = 1.0e-3

    def hose(self) -> Hose:
        return Hose.from_geometry(self.length_m, self.diameter_m, self.bulk_modulus_pa, self.density_kg_m3,
                                  self.viscosity_pa_s)


class AxisSpec(_M):
    """A servo axis as read from its TOML file (see the module docstring for every key)."""

    supply: SupplySpec
    supply_line: LineSpec | None = None
    return_line: LineSpec | None = None
    valve: ValveSpec
    cylinder: CylinderSpec
    load: LoadSpec
    initial: InitialSpec = InitialSpec()
    control: ControlSpec
    solver: SolverSpec = SolverSpec()

    @model_validator(mode="after")
    def _initial_in_stroke(self) -> AxisSpec:
        x0 = self.initial.position_m
        s = self.cylinder.stroke_m
        if x0 is not None and not 0 <= x0 <= s:
            raise ValueError(f"initial.position_m = {x0} outside the stroke [0, {s}] m")
        if self.control.step_to_m is not None and not 0 <= self.control.step_to_m <= s:
            raise ValueError(f"control.step_to_m = {self.control.step_to_m} outside the stroke [0, {s}] m")
        return self

    # ---- components ------------------------------------------------------------------------
    def supply_object(self) -> Supply:
        s = self.supply
        return Supply(s.pressure_pa, s.tank_pressure_pa, s.vapour_pressure_pa)

    def valve_object(self) -> ServoValve:
        v = self.valve
        return ServoValve(rated_flow_m3_s=v.rated_flow_m3_s, rated_pressure_drop_pa=v.rated_pressure_drop_pa,
                          spool_frequency_hz=v.spool_frequency_hz, spool_damping=v.spool_damping,
                          underlap=v.lap_fraction if v.lap == "underlap" else 0.0,
                          overlap=v.lap_fraction if v.lap == "overlap" else 0.0,
                          leakage=v.null_leakage, rated_current_a=v.rated_current_a,
                          regularisation_pa=v.regularisation_pa)

    def cylinder_object(self) -> HydraulicCylinder:
        c = self.cylinder
        fr = Friction(viscous_n_s_m=c.viscous_friction_n_s_m, coulomb_n=c.coulomb_friction_n,
                      static_n=c.coulomb_friction_n if c.static_friction_n is None else c.static_friction_n,
                      stribeck_velocity_m_s=c.stribeck_velocity_m_s, smoothing_velocity_m_s=c.friction_smoothing_m_s)
        return HydraulicCylinder(
            piston_area_m2=c.piston_area_m2, rod_side_area_m2=c.rod_side_area_m2, stroke_m=c.stroke_m,
            dead_volume_piston_m3=c.dead_volume_piston_m3, dead_volume_rod_m3=c.dead_volume_rod_m3,
            hose_volume_piston_m3=c.hose_volume_piston_m3, hose_volume_rod_m3=c.hose_volume_rod_m3,
            bulk_modulus_fluid_pa=c.bulk_modulus_pa, bulk_modulus_wall_pa=c.bulk_modulus_wall_pa,
            bulk_modulus_hose_pa=c.bulk_modulus_hose_pa, leakage_m3_s_pa=c.leakage_m3_s_pa, friction=fr,
            end_stop_stiffness_n_m=c.end_stop_stiffness_n_m, end_stop_damping_n_s_m=c.end_stop_damping_n_s_m)

    @property
    def x0(self) -> float:
        """Initial stroke position [m] (default mid stroke)."""
        return self.cylinder.stroke_m / 2 if self.initial.position_m is None else self.initial.position_m

    def first_direction(self) -> float:
        """+1 if the first motion extends the rod, -1 if it retracts (used for the null pressures)."""
        c = self.control
        d = c.opening if c.mode == "open-loop" else c.step_to_m - self.x0
        return -1.0 if d < 0 else 1.0

    def initial_pressures(self, source: str = "<axis>") -> tuple[float, float]:
        """(p1, p2) [Pa]: the given [initial] pressures, or the null pressures."""
        if self.initial.p_piston_pa is not None:
            return self.initial.p_piston_pa, self.initial.p_rod_pa
        try:
            return null_pressures(self.supply_object(), self.cylinder_object(), self.load.force_n,
                                  self.first_direction())
        except ValueError as e:
            raise AxisSpecError(f"{source}: field 'load.force_n': value {self.load.force_n!r}: {e}",
                                source=source, field="load.force_n") from None


def null_pressures(supply: Supply, cyl: HydraulicCylinder, force_n: float,
                   direction: float = 1.0) -> tuple[float, float]:
    """Force-balanced null pressures (p1, p2) [Pa] of a critically centred valve.

    At null the four edges are closed and the pressures are not fixed by the valve; the values
    used are the limit of a steady motion as the opening goes to zero in ``direction``
    (+1 extension, -1 retraction), i.e. the pressures from which a small step starts without a
    pressure transient:
      force balance      p1 A1 - p2 A2 = F                   (F = load force, pushing the rod in)
      flow continuity    extension:  p_s - p1 = r (p2 - p_t);  retraction: p1 - p_t = r (p_s - p2),
                         r = (A1/A2)^2 (same opening on both metering edges, Q1/Q2 = A1/A2).
    """
    A1, A2 = cyl.piston_area_m2, cyl.rod_side_area_m2
    ps, pt = supply.pressure_pa, supply.tank_pressure_pa
    r = (A1 / A2) ** 2
    if direction >= 0:
        p2 = (A1 * (ps + r * pt) - force_n) / (r * A1 + A2)
        p1 = ps - r * (p2 - pt)
    else:
        p2 = (A1 * (pt + r * ps) - force_n) / (r * A1 + A2)
        p1 = pt + r * (ps - p2)
    lo, hi = min(pt, ps), max(pt, ps)
    if not (lo <= p1 <= hi and lo <= p2 <= hi):
        fmax = ps * A1 - pt * A2
        fmin = pt * A1 - ps * A2
        raise ValueError(f"the cylinder cannot hold this load: the force must lie in [{fmin:.6g}, {fmax:.6g}] N "
                         f"(p_t A1 - p_s A2 .. p_s A1 - p_t A2)")
    return p1, p2


def steady_velocity(supply: Supply, valve: ServoValve, cyl: HydraulicCylinder, force_n: float, opening: float,
                    friction_n: float = 0.0, viscous_n_s_m: float = 0.0) -> float:
    """Steady velocity [m/s] of a critically centred, leak-free axis at a constant ``opening``
    (sign = direction), from the orifice law on both metering edges and the force balance
    (seed 001 Eq. 26's square root), friction F_c + b |v| against the motion:

    extension:  (v / (K_v u))^2 (A1^3 + A2^3) = p_s A1 - p_t A2 - F - F_c - b v
    retraction: (w / (K_v u))^2 (A1^3 + A2^3) = F - F_c - p_t A1 + p_s A2 - b w,  v = -w.
    Each is a quadratic in the speed; 0 if the load does not let the axis move that way.
    """
    A1, A2 = cyl.piston_area_m2, cyl.rod_side_area_m2
    u = abs(opening)
    if u == 0:
        return 0.0
    a = (A1**3 + A2**3) / (valve.kv * u) ** 2
    ps, pt = supply.pressure_pa, supply.tank_pressure_pa
    if opening > 0:
        c = ps * A1 - pt * A2 - force_n - friction_n
    else:
        c = force_n - friction_n - pt * A1 + ps * A2
    if c <= 0:
        return 0.0
    b = viscous_n_s_m
    speed = (-b + math.sqrt(b * b + 4 * a * c)) / (2 * a)
    return speed if opening > 0 else -speed


@dataclass(frozen=True)
class HoldLinearisation:
    """Small-signal model of the axis holding its position (v = 0), for one sign of the spool
    motion (``direction``: +1 opening towards extension, -1 towards retraction; a critically
    centred valve at null has different gains on the two sides, so each side is linearised).

    Operating point: position ``position_m``, spool ``spool0``, chamber pressures ``p1_pa``,
    ``p2_pa`` with A1 p1 - A2 p2 = F_load (``hold_operating_point``). Valve coefficients from the
    orifice law of each metering edge (seed 001 Eq. 10, dynamics.hydraulics.valve), flows INTO
    the ports A (piston side) and B (rod side):
        kq1 = dQ_A/ds, kq2 = dQ_B/ds           flow gains [m^3/s per unit opening] (kq2 < 0)
        kc1 = -dQ_A/dp1, kc2 = -dQ_B/dp2        flow-pressure coefficients [m^3/(s Pa)]
    (kc = 0 for a critically centred, leak-free valve at null: every edge is closed; null
    leakage or an underlap keep edges open and give kc > 0.) c1, c2: chamber compliances
    (thesis Eq. 36), leakage G [m^3/(s Pa)], friction slope B = dF_fr/dv at v = 0 [N s/m].

    Third-order reduction (Merritt, Hydraulic Control Systems, 1967, sec. 6.2, for a symmetric
    actuator; here written for a single-rod cylinder). With F = A1 p1 - A2 p2 (deviations):
        C1 p1' = kq1 s - kc1 p1 - A1 v - G (p1 - p2),   C2 p2' = kq2 s - kc2 p2 + A2 v + G (p1 - p2)
        F'  = K_F s - k v - c_F F,     m v' = F - B v,     x' = v
    with k = A1^2/C1 + A2^2/C2 (hydraulic stiffness), K_F = A1 kq1/C1 - A2 kq2/C2 and
        c_F = [A1^2 kc1/C1^2 + A2^2 kc2/C2^2 + G (A1/C1 + A2/C2)^2] / k   [1/s],
    exact when kc1 = kc2 = G = 0 (then A2 C1 p1 + A1 C2 p2 is a mode F does not see) and
    otherwise the approximation that this common-mode pressure does not move (its p1, p2 ratio
    fixed at -A2 C1 / (A1 C2)). Symmetric check: A1 = A2, C1 = C2 = V_t/(2 beta) gives
    c_F = 4 beta (K_c + C_tp) / V_t with Merritt's K_c = kc1/2 and C_tp = G. Valve to velocity:
        v/s = K_F / (m s^2 + (B + m c_F) s + k + B c_F) = K_qe w_h^2 / (s^2 + 2 delta_h w_h s + w_h^2),
        w_h^2 = (k + B c_F)/m,  2 delta_h w_h = B/m + c_F,  K_qe = K_F / (k + B c_F).
    A P position loop s = K_p (r - x) (ideal valve, continuous) has the characteristic polynomial
        m s^3 + (B + m c_F) s^2 + (k + B c_F) s + K_p K_F = 0,
    and Routh-Hurwitz gives stability iff K_p K_F m < (B + m c_F)(k + B c_F), i.e. with the loop
    gain K_v = K_p K_qe [1/s]:  K_v < 2 delta_h w_h = B/m + c_F  (Merritt's K_v < 2 delta_h w_h,
    here with the friction slope B kept exactly instead of Merritt's B K_ce / A^2 << 1).
    """

    direction: float
    position_m: float
    spool0: float
    p1_pa: float
    p2_pa: float
    kq1: float
    kq2: float
    kc1: float
    kc2: float
    c1: float
    c2: float
    leakage: float
    a1: float
    a2: float
    friction_slope_n_s_m: float
    mass_kg: float

    @property
    def stiffness_n_m(self) -> float:
        """k = A1^2/C1 + A2^2/C2 [N/m] (thesis Eq. 36)."""
        return self.a1**2 / self.c1 + self.a2**2 / self.c2

    @property
    def force_gain_n_s(self) -> float:
        """K_F = dF'/ds = A1 kq1/C1 - A2 kq2/C2 [N/s per unit opening]."""
        return self.a1 * self.kq1 / self.c1 - self.a2 * self.kq2 / self.c2

    @property
    def force_decay_1_s(self) -> float:
        """c_F [1/s]: the load-force decay through kc and the leakage (see the class doc)."""
        a1, a2, c1, c2 = self.a1, self.a2, self.c1, self.c2
        return (a1**2 * self.kc1 / c1**2 + a2**2 * self.kc2 / c2**2
                + self.leakage * (a1 / c1 + a2 / c2) ** 2) / self.stiffness_n_m

    @property
    def natural_frequency_rad_s(self) -> float:
        """w_h = sqrt((k + B c_F) / m) [rad/s]."""
        return math.sqrt((self.stiffness_n_m + self.friction_slope_n_s_m * self.force_decay_1_s) / self.mass_kg)

    @property
    def damping_ratio(self) -> float:
        """delta_h = (B/m + c_F) / (2 w_h)."""
        return (self.friction_slope_n_s_m / self.mass_kg + self.force_decay_1_s) / (2 * self.natural_frequency_rad_s)

    @property
    def velocity_gain_m_s(self) -> float:
        """K_qe = K_F / (k + B c_F) [m/s per unit opening], the steady velocity per opening."""
        return self.force_gain_n_s / (self.stiffness_n_m + self.friction_slope_n_s_m * self.force_decay_1_s)

    @property
    def kp_limit_merritt_per_m(self) -> float | None:
        """K_p at the Routh limit K_p K_qe = 2 delta_h w_h [1/m] (ideal valve, continuous P
        control); None if the valve has no gain on this side."""
        kq = self.velocity_gain_m_s
        return 2 * self.damping_ratio * self.natural_frequency_rad_s / kq if kq > 0 else None

    def state_space(self, spool_omega: float, spool_zeta: float) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) of the reduced plant with the second-order spool (valve.spool_rhs), states
        (x, v, F, s, s') and input the valve command: x' = v, v' = (F - B v)/m,
        F' = K_F s - k v - c_F F, s'' = w_v^2 (u - s) - 2 zeta_v w_v s'."""
        m, B, k = self.mass_kg, self.friction_slope_n_s_m, self.stiffness_n_m
        w = spool_omega
        A = np.array([[0.0, 1.0, 0.0, 0.0, 0.0],
                      [0.0, -B / m, 1.0 / m, 0.0, 0.0],
                      [0.0, -k, -self.force_decay_1_s, self.force_gain_n_s, 0.0],
                      [0.0, 0.0, 0.0, 0.0, 1.0],
                      [0.0, 0.0, 0.0, -w * w, -2.0 * spool_zeta * w]])
        b = np.array([0.0, 0.0, 0.0, 0.0, w * w])
        return A, b

def friction_slope_at_rest(fr: Friction) -> float:
    """dF_fr/dv at v = 0 [N s/m] of the smooth law F_fr = b v + [F_c + (F_s - F_c)
    exp(-(v/v_s)^2)] tanh(v/v_t) (dynamics.hydraulics.cylinder): b + F_s / v_t (the Stribeck
    term's slope is 0 at v = 0). With seed 001 Table 3 and v_t = 1 mm/s: 760 + 245/1e-3 =
    245760 N s/m, i.e. the tanh regularisation, not the viscous b, damps a small motion about a hold;
    it holds while |v| << v_t."""
    return fr.viscous_n_s_m + fr.static_n / fr.smoothing_velocity_m_s


def _ssqrt(dp: float, r: float) -> float:
    """The valve's regularised signed square root (dynamics.hydraulics.valve.signed_sqrt)."""
    return dp / (dp * dp + r * r) ** 0.25


def _ssqrt_slope(dp: float, r: float) -> float:
    """d ssqrt / d dp = (dp^2/2 + r^2) / (dp^2 + r^2)^(5/4)."""
    return (0.5 * dp * dp + r * r) / (dp * dp + r * r) ** 1.25


def _openings(valve: ServoValve, s: float) -> tuple[float, float]:
    """(a_pos, a_neg) of dynamics.hydraulics.valve.edge_openings for a float spool position
    (a_PA = a_BT = a_pos, a_AT = a_PB = a_neg)."""
    lap = valve.underlap - valve.overlap
    leak = 0.5 * valve.leakage
    s = min(max(s, -1.0), 1.0)
    return max(s + lap, 0.0) + leak, max(-s + lap, 0.0) + leak


def hold_operating_point(spec: AxisSpec) -> tuple[float, float, float, float]:
    """(position [m], spool0, p1 [Pa], p2 [Pa]) of the axis at rest where the P loop holds it.

    Position: step_to_m (position-p) or the initial position (open-loop). A valve with every
    edge closed at null (critically centred or overlapped, no null leakage) does not fix the
    pressures: spool0 = 0 and the run's initial pressures (``AxisSpec.initial_pressures``, by
    default the force-balanced null pressures of the first motion). Otherwise (null leakage or
    an underlap) the equilibrium Q_A = Q_B = 0, A1 p1 - A2 p2 = F: each port's pressure is the
    orifice divider p1 = (a_pos^2 p_s + a_neg^2 p_t) / (a_pos^2 + a_neg^2), p2 likewise with
    the openings swapped, and spool0 solves the force balance (bisection on [-1, 1])."""
    valve, cyl = spec.valve_object(), spec.cylinder_object()
    x = spec.control.step_to_m if spec.control.mode == "position-p" else spec.x0
    closed = valve.leakage == 0 and valve.underlap == 0
    if closed:
        p1, p2 = spec.initial_pressures()
        return x, 0.0, p1, p2
    ps, pt, f = spec.supply.pressure_pa, spec.supply.tank_pressure_pa, spec.load.force_n
    a1, a2 = cyl.piston_area_m2, cyl.rod_side_area_m2

    def pressures(s: float) -> tuple[float, float]:
        ap, an = _openings(valve, s)
        return ((ap * ap * ps + an * an * pt) / (ap * ap + an * an),
                (an * an * ps + ap * ap * pt) / (an * an + ap * ap))

    def imbalance(s: float) -> float:
        p1, p2 = pressures(s)
        return a1 * p1 - a2 * p2 - f

    lo, hi = -1.0, 1.0
    if imbalance(lo) > 0 or imbalance(hi) < 0:  # the valve cannot hold the load at rest
        s0 = lo if imbalance(lo) > 0 else hi
    else:
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if imbalance(mid) < 0 else (lo, mid)
        s0 = 0.5 * (lo + hi)
    p1, p2 = pressures(s0)
    return x, s0, p1, p2


def linearise_hold(spec: AxisSpec, direction: float, friction_slope_n_s_m: float | None = None) -> HoldLinearisation:
    """The small-signal model at the hold (``hold_operating_point``) for spool motion in
    ``direction`` (+1 / -1; only matters where an edge opens exactly at spool0), with the
    friction slope at rest (``friction_slope_at_rest``) unless ``friction_slope_n_s_m`` is given.
    Supply and return lines are left out (the ports see p_s and p_t)."""
    valve, cyl = spec.valve_object(), spec.cylinder_object()
    x, s0, p1, p2 = hold_operating_point(spec)
    ps, pt = spec.supply.pressure_pa, spec.supply.tank_pressure_pa
    lap = valve.underlap - valve.overlap
    if valve.overlap > 0 and valve.leakage == 0:  # inside the overlap there is no gain: take it
        s0 = direction * valve.overlap           # just beyond the lap, where the edges open
    ap, an = _openings(valve, s0)

    def opens(y: float, sign: float) -> float:  # one-sided derivative of max(y, 0)
        return 1.0 if y > 0 or (y == 0 and sign > 0) else 0.0

    dap = opens(s0 + lap, direction)
    dan = -opens(-s0 + lap, -direction)
    kv, r = valve.kv, valve.regularisation_pa
    kq1 = kv * (dap * _ssqrt(ps - p1, r) - dan * _ssqrt(p1 - pt, r))
    kq2 = kv * (dan * _ssqrt(ps - p2, r) - dap * _ssqrt(p2 - pt, r))
    kc1 = kv * (ap * _ssqrt_slope(ps - p1, r) + an * _ssqrt_slope(p1 - pt, r))
    kc2 = kv * (an * _ssqrt_slope(ps - p2, r) + ap * _ssqrt_slope(p2 - pt, r))
    c1, c2 = chamber_compliances(cyl, x)
    b = friction_slope_at_rest(cyl.friction) if friction_slope_n_s_m is None else friction_slope_n_s_m
    return HoldLinearisation(direction=direction, position_m=x, spool0=s0, p1_pa=p1, p2_pa=p2, kq1=kq1, kq2=kq2,
                             kc1=kc1, kc2=kc2, c1=float(c1), c2=float(c2), leakage=cyl.leakage_m3_s_pa,
                             a1=cyl.piston_area_m2, a2=cyl.rod_side_area_m2, friction_slope_n_s_m=b,
                             mass_kg=spec.load.mass_kg)


def kp_stability_limit(lin: HoldLinearisation, spool_omega: float, spool_zeta: float,
                       period_s: float = 0.0) -> float | None:
    """K_p [1/m] at which the small-signal P loop s_cmd = K_p (r - x) loses stability: the
    reduced plant with the second-order spool (``HoldLinearisation.state_space``), continuous
    (period_s = 0: the largest real part of the eigenvalues of A - K_p b e_x^T crosses 0) or
    sampled with a zero-order hold as ``simulate_axis`` runs it (the controller reads x(kT) and
    holds its output over [kT, (k+1)T): A_d, b_d = exp([[A, b], [0, 0]] T), spectral radius of
    A_d - K_p b_d e_x^T crosses 1). Geometric bisection to a relative 1e-9. 0 if no positive
    gain is stable (no damping), None if the valve has no gain. Without the spool and the hold
    (w_v -> inf, T -> 0) this is the Routh limit ``kp_limit_merritt_per_m``."""
    from scipy.linalg import expm
    kq = lin.velocity_gain_m_s
    if not kq > 0:
        return None
    A, b = lin.state_space(spool_omega, spool_zeta)
    n = len(b)
    ex = np.zeros(n)
    ex[0] = 1.0
    if period_s > 0:
        M = np.zeros((n + 1, n + 1))
        M[:n, :n], M[:n, n] = A, b
        E = expm(M * period_s)
        Ad, bd = E[:n, :n], E[:n, n]

        def growth(kp: float) -> float:
            return float(np.abs(np.linalg.eigvals(Ad - kp * np.outer(bd, ex))).max() - 1.0)
    else:
        def growth(kp: float) -> float:
            return float(np.linalg.eigvals(A - kp * np.outer(b, ex)).real.max())
    lo = 1e-6 * lin.natural_frequency_rad_s / kq
    if growth(lo) >= 0:
        return 0.0
    hi = 2 * lo
    while growth(hi) < 0:
        lo, hi = hi, 2 * hi
        if hi > 1e12 * lo:
            return math.inf
    while hi / lo > 1 + 1e-9:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if growth(mid) < 0 else (lo, mid)
    return math.sqrt(lo * hi)


@dataclass(frozen=True)
class AxisDesign:
    """Sizing figures of the axis (closed forms and the linearised loop, no simulation).

    natural_frequency_hz: w_h / 2 pi at the initial position, w_h^2 = k / m with k = A1^2 beta1
        / V1 + A2^2 beta2 / V2 (effective bulk moduli and volumes with hoses: thesis Eq. 36);
    hydraulic_stiffness_n_m: that k;
    velocity_gain_m_s: K_q = dv/du at null in the direction of the first motion (critically
        centred valve, no friction; ``steady_velocity``);
    max_velocity_m_s: steady velocity at full opening in that direction with the load and the
        friction (Coulomb + viscous);
    null_pressures_pa: (p1, p2), see ``null_pressures``.
    Small-signal P loop about the hold (``linearise_hold``; the side of the spool motion,
    extension or retraction, with the lower limit governs and is named in ``stability_side``):
    friction_slope_n_s_m: B = dF_fr/dv at v = 0 (``friction_slope_at_rest``);
    flow_pressure_coefficients_m3_s_pa: (kc1, kc2) = (-dQ_A/dp1, -dQ_B/dp2) at the hold (0 for a
        critically centred leak-free valve at null; null leakage and underlap give kc > 0);
    hold_natural_frequency_hz, hold_damping_ratio: w_h / 2 pi and delta_h of the third-order
        reduction (``HoldLinearisation``), with B and kc;
    kp_stability_limit_merritt_per_m: the Routh limit K_p K_qe = 2 delta_h w_h (Merritt 1967;
        ideal valve, continuous control);
    kp_stability_limit_per_m: the same loop with the spool dynamics and the control period's
        zero-order hold (``kp_stability_limit``): the figure to design with. It is a small-signal
        limit: it holds while the velocity stays well below the friction's tanh width v_t;
    kp_stability_limit_sliding_per_m: the same with the friction slope of a fast motion, the
        viscous b alone (|v| >> v_t, Coulomb part flat): above it a motion fast compared with v_t
        may end in a sustained oscillation instead of settling (the Coulomb friction's describing
        function b + 4 F_c / (pi V) damps an oscillation of velocity amplitude V less and less as
        V grows); for a viscous-only friction both limits coincide;
    kp_rule_of_thumb_per_m: seed 000's rule of thumb for M_r <= 1 dB (Virvalo and Mattila 2007),
        K_P = 2 delta_n w_n / (3 K_qa), with delta_h, w_h and K_qe of the governing side: a third
        of the Merritt limit (it ignores the spool and the sampling, so check it against
        ``kp_stability_limit_per_m``);
    kp_phase_lag_eq14_per_m: seed 000 Eq. 14's gain of the phase-lag P controller,
        K_P = 1 / (K_qa 5 tau) with tau = 2 / w_n, i.e. w_h / (10 K_qe);
    kp_stability_limit_sides_per_m: (extension, retraction) limits. At a critically centred null
        the valve's gain differs between the two sides (the null pressures leave p_s - p1 and
        p2 - p_t for extension, p1 - p_t and p_s - p2 for retraction), and an oscillation about
        the null sees both: the loop's true small-signal limit lies between them (near their
        first-harmonic mean when the spool crosses the null every half cycle; measured for the
        example, tests/test_axis.py). ``kp_stability_limit_per_m`` is the lower one (safe).
    """

    natural_frequency_hz: float
    hydraulic_stiffness_n_m: float
    velocity_gain_m_s: float
    max_velocity_m_s: float
    null_pressures_pa: tuple[float, float]
    friction_slope_n_s_m: float
    flow_pressure_coefficients_m3_s_pa: tuple[float, float]
    hold_natural_frequency_hz: float
    hold_damping_ratio: float
    kp_stability_limit_merritt_per_m: float | None
    kp_stability_limit_per_m: float | None
    kp_stability_limit_sliding_per_m: float | None
    stability_side: str
    kp_stability_limit_sides_per_m: tuple[float | None, float | None]
    kp_rule_of_thumb_per_m: float | None
    kp_phase_lag_eq14_per_m: float | None


def _min_limit(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return min(vals) if vals else None


def axis_design(spec: AxisSpec) -> AxisDesign:
    """Sizing figures of ``spec`` (see :class:`AxisDesign`)."""
    supply, valve, cyl = spec.supply_object(), spec.valve_object(), spec.cylinder_object()
    x0, m, f = spec.x0, spec.load.mass_kg, spec.load.force_n
    b1, b2 = effective_bulk_moduli(cyl, x0)
    v1, v2 = fluid_volumes(cyl, x0)
    k = cyl.piston_area_m2**2 * b1 / v1 + cyl.rod_side_area_m2**2 * b2 / v2
    d = spec.first_direction()
    kq = abs(steady_velocity(supply, valve, cyl, f, d * 1e-6)) / 1e-6
    fr = cyl.friction
    vmax = steady_velocity(supply, valve, cyl, f, d, fr.coulomb_n, fr.viscous_n_s_m)
    w, z, T = valve.omega, valve.spool_damping, spec.control.period_s
    sides = [linearise_hold(spec, s) for s in (1.0, -1.0)]
    limits = [kp_stability_limit(lin, w, z, T) for lin in sides]
    sliding = [kp_stability_limit(linearise_hold(spec, s, fr.viscous_n_s_m), w, z, T) for s in (1.0, -1.0)]
    i = min(range(2), key=lambda j: math.inf if limits[j] is None else limits[j])
    lin = sides[i]
    return AxisDesign(natural_frequency_hz=math.sqrt(k / m) / (2 * math.pi), hydraulic_stiffness_n_m=k,
                      velocity_gain_m_s=kq, max_velocity_m_s=vmax, null_pressures_pa=null_pressures(supply, cyl, f, d),
                      friction_slope_n_s_m=lin.friction_slope_n_s_m,
                      flow_pressure_coefficients_m3_s_pa=(lin.kc1, lin.kc2),
                      hold_natural_frequency_hz=lin.natural_frequency_rad_s / (2 * math.pi),
                      hold_damping_ratio=lin.damping_ratio,
                      kp_stability_limit_merritt_per_m=_min_limit([s.kp_limit_merritt_per_m for s in sides]),
                      kp_stability_limit_per_m=limits[i], kp_stability_limit_sliding_per_m=_min_limit(sliding),
                      stability_side="extension" if lin.direction > 0 else "retraction",
                      kp_stability_limit_sides_per_m=(limits[0], limits[1]),
                      kp_rule_of_thumb_per_m=(2 * lin.damping_ratio * lin.natural_frequency_rad_s
                                              / (3 * lin.velocity_gain_m_s) if lin.velocity_gain_m_s > 0 else None),
                      kp_phase_lag_eq14_per_m=(lin.natural_frequency_rad_s / (10 * lin.velocity_gain_m_s)
                                               if lin.velocity_gain_m_s > 0 else None))


# ---- model -------------------------------------------------------------------------------------
N_STATES = 6  # without lines; see state_names
STATE_NAMES = ("position_m", "velocity_m_s", "p_piston_pa", "p_rod_pa", "spool", "spool_rate_1_s")


def state_names(spec: AxisSpec) -> tuple[str, ...]:
    """Names of the state vector: STATE_NAMES, then (p_supply_port_pa, q_supply_line_m3_s) with a
    supply line, then (p_tank_port_pa, q_return_line_m3_s) with a return line."""
    names = STATE_NAMES
    if spec.supply_line is not None:
        names += ("p_supply_port_pa", "q_supply_line_m3_s")
    if spec.return_line is not None:
        names += ("p_tank_port_pa", "q_return_line_m3_s")
    return names


def _port_pressures(spec: AxisSpec, x: Expr) -> tuple[float | Expr, float | Expr]:
    """(supply, tank) pressure at the valve's P and T ports: constant, or the line states."""
    i = N_STATES
    ps, pt = spec.supply.pressure_pa, spec.supply.tank_pressure_pa
    if spec.supply_line is not None:
        ps, i = x[i], i + 2
    if spec.return_line is not None:
        pt = x[i]
    return ps, pt


def axis_rhs(spec: AxisSpec) -> ca.Function:
    """The axis ODE ``f(x, u[1], p[0]) -> xdot`` (states: ``state_names(spec)``; u = valve command).

    m x'' = F_piston(x, x', p1, p2) - F_load; chambers seed 001 Eq. 9 / 15a-b; valve Eq. 10 with
    second-order spool; optional supply/return lines Eq. 14 / 15c-f (dynamics.hydraulics.hose).
    """
    valve, cyl = spec.valve_object(), spec.cylinder_object()
    m, f_load = spec.load.mass_kg, spec.load.force_n
    n = len(state_names(spec))
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", 1)
    p = ca.SX.sym("p", 0)
    pos, vel, p1, p2, s, sd = (x[i] for i in range(N_STATES))
    ps, pt = _port_pressures(spec, x)
    q_pa, q_at, q_pb, q_bt = edge_flows(valve, s, ps, pt, p1, p2)
    qa, qb = q_pa - q_at, q_pb - q_bt
    dp1, dp2 = pressure_rates(cyl, pos, vel, p1, p2, qa, qb)
    acc = (piston_force(cyl, pos, vel, p1, p2) - f_load) / m
    ds, dsd = spool_rhs(valve, s, sd, u[0])
    out = [vel, acc, dp1, dp2, ds, dsd]
    i = N_STATES
    if spec.supply_line is not None:
        out += list(supply_line_rhs(spec.supply_line.hose(), spec.supply.pressure_pa, x[i], x[i + 1], q_pa + q_pb))
        i += 2
    if spec.return_line is not None:
        out += list(return_line_rhs(spec.return_line.hose(), spec.supply.tank_pressure_pa, x[i], x[i + 1],
                                    q_at + q_bt))
    return ca.Function("axis_rhs", [x, u, p], [ca.vertcat(*out)], ["x", "u", "p"], ["xdot"])


def axis_flows(spec: AxisSpec) -> ca.Function:
    """``flows(x) -> [Q_A, Q_B]`` [m^3/s] into the ports (for the outputs and the volume balance)."""
    valve = spec.valve_object()
    x = ca.SX.sym("x", len(state_names(spec)))
    ps, pt = _port_pressures(spec, x)
    qa, qb = valve_flows(valve, x[4], ps, pt, x[2], x[3])
    return ca.Function("axis_flows", [x], [ca.vertcat(qa, qb)])


def initial_state(spec: AxisSpec, source: str = "<axis>") -> np.ndarray:
    """x0: initial position, at rest, the initial chamber pressures, spool at null; lines at their
    source pressures with no flow."""
    p1, p2 = spec.initial_pressures(source)
    x0 = [spec.x0, 0.0, p1, p2, 0.0, 0.0]
    if spec.supply_line is not None:
        x0 += [spec.supply.pressure_pa, 0.0]
    if spec.return_line is not None:
        x0 += [spec.supply.tank_pressure_pa, 0.0]
    return np.array(x0)


def _p_command(kp: float, pos: Expr, ref: Expr) -> Expr:
    return ca.fmin(ca.fmax(kp * (ref - pos), -1.0), 1.0)


# ---- results -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class AxisMetrics:
    """Response figures (SI; None where not defined, e.g. no oscillation).

    steady_velocity_m_s: mean velocity over the last 20 % of the run.
    oscillation_hz, damping_ratio: damped frequency and damping of the oscillation after the
        step, read from the acceleration (zero crossings and the log decrement of the half-cycle
        peaks, see ``oscillation``; None if fewer than two full cycles are visible).
    rise_time_s: 10-90 % rise time of the response (open-loop: velocity towards its steady
        value; position-p: position towards step_to_m); overshoot: fraction of the step.
    p_min_pa, p_max_pa: extreme chamber pressures; real_time_factor: simulated time / wall time
        of the integration (model building and compilation excluded, see ``build_time_s``;
        with continuous control the per-segment integrators are built inside the timed call);
    tracking_error_rms_m: RMS of reference - position over the run (position-p only).
    """

    steady_velocity_m_s: float
    oscillation_hz: float | None
    damping_ratio: float | None
    rise_time_s: float | None
    overshoot: float | None
    p_min_pa: float
    p_max_pa: float
    real_time_factor: float
    tracking_error_rms_m: float | None


@dataclass(frozen=True)
class AxisFailure:
    """Why a run failed: ``reason`` "cavitation", "unstable" or "non-finite", the time [s] it was
    first seen and a message that names the figures."""

    reason: str
    time_s: float
    message: str


@dataclass(frozen=True)
class AxisResult:
    """A simulated axis run (scipy-style: success, message, counts) with its sampled signals.

    Arrays have one entry per sample at ``t`` (including t = 0): position [m], velocity [m/s],
    pressures [Pa], spool and command (fractions of the full opening), reference [m] (NaN in
    open loop), flows into the ports [m^3/s]; with supply/return lines, their states (``lines``).
    """

    success: bool
    message: str
    n_samples: int
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    p_piston: np.ndarray
    p_rod: np.ndarray
    spool: np.ndarray
    command: np.ndarray
    reference: np.ndarray
    q_piston: np.ndarray
    q_rod: np.ndarray
    metrics: AxisMetrics
    cavitation: CavitationReport
    wall_time_s: float
    build_time_s: float
    method: str
    lines: dict[str, np.ndarray] | None = None  # line states by name (state_names), if any
    failures: tuple[AxisFailure, ...] = ()  # empty if the run passed (success)

    def columns(self) -> dict[str, np.ndarray]:
        """CSV columns in order (the first seven are the fixed interface)."""
        return {"time_s": self.t, "position_m": self.position, "velocity_m_s": self.velocity,
                "p_piston_pa": self.p_piston, "p_rod_pa": self.p_rod, "spool": self.spool, "command": self.command,
                "reference_m": self.reference, "flow_piston_m3_s": self.q_piston, "flow_rod_m3_s": self.q_rod,
                **(self.lines or {})}


def _steps(duration: float, h: float, what: str, source: str) -> int:
    n = round(duration / h)
    if n < 1 or abs(n * h - duration) > 1e-9 * max(duration, h):
        raise AxisSpecError(f"{source}: field '{what}': value {duration!r}: must be a positive whole multiple of the "
                            f"sample period {h!r} s", source=source, field=what)
    return n


def simulate_axis(spec: AxisSpec, duration_s: float, sample_period_s: float = 1e-4,
                  source: str = "<axis>") -> AxisResult:
    """Simulate the axis for ``duration_s`` [s] (rounded to whole samples), sampled every
    ``sample_period_s`` [s].

    Continuous control (period_s = 0): the step acts at the sample nearest to step_time_s.
    Sampled control: the controller runs at t = k period_s on the state there and its output is
    held (zero-order hold); the step acts from the first control instant at or after step_time_s.
    Raises AxisSpecError (an InputError) for a period that is not a whole multiple of the sample
    period, SolverError if the integrator fails.
    """
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise InputError(f"--duration: {duration_s!r} must be a positive time in s", source="--duration")
    if not (sample_period_s > 0 and math.isfinite(sample_period_s)):
        raise InputError(f"--sample-period: {sample_period_s!r} must be a positive time in s", source="--sample-period")
    h = sample_period_s
    n_total = max(1, round(duration_s / h))
    c = spec.control
    t0 = time.perf_counter()
    rhs = axis_rhs(spec)
    method = spec.solver.method_object(h)
    x0 = initial_state(spec, source)
    nx = len(x0)
    k_step = min(n_total, round(c.step_time_s / h))
    if c.period_s == 0:  # continuous: the controller lives in the rhs, r held per segment
        if c.mode == "open-loop":
            crhs = rhs
            segs = [(k_step, [0.0]), (n_total - k_step, [c.opening])]
        else:
            xs, rs, ps_ = ca.SX.sym("x", nx), ca.SX.sym("r"), ca.SX.sym("p", 0)
            crhs = ca.Function("closed_rhs", [xs, rs, ps_], [rhs(xs, _p_command(c.kp_per_m, xs[0], rs), ps_)])
            segs = [(k_step, [spec.x0]), (n_total - k_step, [c.step_to_m])]
        build = time.perf_counter() - t0
        t1 = time.perf_counter()
        X, R = run_segments(crhs, x0, segs, h, method)
        wall = time.perf_counter() - t1
        r_int = R[0]  # value held over sample interval j = [j h, (j + 1) h)
        X = np.hstack([x0[:, None], X])
        r_full = np.concatenate([r_int, r_int[-1:]])
        if c.mode == "open-loop":
            cmd, ref = r_full, np.full(len(r_full), math.nan)
        else:
            cmd, ref = np.clip(c.kp_per_m * (r_full - X[0]), -1.0, 1.0), r_full
    else:
        ns = _steps(c.period_s, h, "control.period_s", source)
        n_per = math.ceil(n_total / ns)
        step = period_step(rhs, c.period_s, ns, method)
        xs, rs, ps_ = ca.SX.sym("x", nx), ca.SX.sym("r"), ca.SX.sym("p", 0)
        if c.mode == "open-loop":
            ctrl = ca.Function("ctrl", [xs, rs, ps_], [rs])
        else:
            ctrl = ca.Function("ctrl", [xs, rs, ps_], [_p_command(c.kp_per_m, xs[0], rs)])
        sim = closed_loop(step, ctrl, n_per)
        tp = np.arange(n_per) * c.period_s
        after = tp >= c.step_time_s - 1e-12
        if c.mode == "open-loop":
            Rk = np.where(after, c.opening, 0.0)
        else:
            Rk = np.where(after, c.step_to_m, spec.x0)
        build = time.perf_counter() - t0
        t1 = time.perf_counter()
        try:
            Xo, Uo = sim(x0, Rk[None, :], np.zeros(0))
        except RuntimeError as e:  # an interrupt inside CVODES arrives as one (dynamics.solver_status)
            raise integrator_failed(e, "integration failed") from None
        wall = time.perf_counter() - t1
        X = np.hstack([x0[:, None], np.array(Xo)[:, :n_total]])
        u_int = np.repeat(np.array(Uo).ravel(), ns)[:n_total]
        r_int = np.repeat(Rk, ns)[:n_total]
        cmd = np.concatenate([u_int, u_int[-1:]])
        ref = np.full(len(cmd), math.nan) if c.mode == "open-loop" else np.concatenate([r_int, r_int[-1:]])
    t = np.arange(X.shape[1]) * h
    flows = np.array(axis_flows(spec).map(X.shape[1])(X))
    failures = run_failures(t, X, spec)
    ok = not failures
    msg = "ok" if ok else "FAILED: " + "; ".join(f.message for f in failures)
    cav = cavitation(spec.supply_object(), t, X[2:4].T)
    metrics = response_metrics(t, X, ref, spec, wall, duration=t[-1])
    return AxisResult(success=ok, message=msg, n_samples=len(t), t=t, position=X[0], velocity=X[1], p_piston=X[2],
                      p_rod=X[3], spool=X[4], command=cmd, reference=ref, q_piston=flows[0], q_rod=flows[1],
                      metrics=metrics, cavitation=cav, wall_time_s=wall, build_time_s=build,
                      method=spec.solver.method,
                      lines={n: X[i] for i, n in enumerate(state_names(spec)) if i >= N_STATES} or None,
                      failures=failures)


# ---- failures ----------------------------------------------------------------------------------
def run_failures(t: np.ndarray, X: np.ndarray, spec: AxisSpec) -> tuple[AxisFailure, ...]:
    """Everything that fails a run (``AxisFailure``): a non-finite state, cavitation
    (``cavitation_failure``) and, under position control, an unstable loop
    (``instability_failure``)."""
    bad = ~np.all(np.isfinite(X), axis=0)
    if bad.any():
        k = int(np.argmax(bad))
        return (AxisFailure("non-finite", float(t[k]), f"non-finite state at t = {t[k]:.6g} s"),)
    out = [f for f in (cavitation_failure(t, X, spec),
                       instability_failure(t, X, spec) if spec.control.mode == "position-p" else None) if f]
    return tuple(out)


def cavitation_failure(t: np.ndarray, X: np.ndarray, spec: AxisSpec) -> AxisFailure | None:
    """A chamber's absolute pressure below the fluid's vapour pressure (``[supply]
    vapour_pressure_pa``; the axis file's pressures are absolute) at any output sample.

    The check runs on the output samples (period t[1] - t[0], stated in the message): with the
    trapezoid and a sample period <= solver.max_step_s these are its integration steps; CVODES
    steps between them are not seen (a dip shorter than a sample may be missed)."""
    pv = spec.supply.vapour_pressure_pa
    p = X[2:4]
    below = np.any(p < pv, axis=0)
    if not below.any():
        return None
    k = int(np.argmax(below))
    j = int(np.argmin(p[:, k]))
    name = ("piston", "rod")[j]
    h = float(t[1] - t[0]) if len(t) > 1 else 0.0
    return AxisFailure("cavitation", float(t[k]),
                       f"cavitation: the {name}-side chamber at {p[j, k]:.6g} Pa absolute, below the vapour "
                       f"pressure {pv:g} Pa, at t = {t[k]:.6g} s (lowest {p.min():.6g} Pa; checked at every "
                       f"output sample, every {h:.3g} s)")


def instability_failure(t: np.ndarray, X: np.ndarray, spec: AxisSpec) -> AxisFailure | None:
    """A position loop that does not settle: after the step (and the spool's transient,
    3 / (zeta_v w_v)) the acceleration's oscillation (``oscillation``) grows, i.e.
    (a) its fitted damping ratio is negative, or (b) its amplitude (peak |a|) over the last
    quarter of the window is at least that over the first quarter, and above 1e-3 of the largest
    acceleration of the run (a sustained limit cycle; a stable loop decays, a settled one leaves
    only numerical noise). The time reported: the first sample after the first quarter where
    |a| exceeds the first quarter's amplitude, else the window's start."""
    c = spec.control
    wv = 2 * math.pi * spec.valve.spool_frequency_hz
    t_skip = c.step_time_s + 3.0 / (spec.valve.spool_damping * wv)
    acc = np.gradient(X[1], t) if len(t) > 2 else np.zeros_like(t)
    win = t >= t_skip
    if win.sum() < 16:
        return None
    tw, aw = t[win], acc[win]
    f_osc, zeta = oscillation(tw, aw)
    q = len(tw) // 4
    early, late = np.abs(aw[:q]).max(), np.abs(aw[-q:]).max()
    floor = 1e-3 * np.abs(acc).max()
    sustained = late >= early and late > floor
    growing = zeta is not None and zeta < 0
    if not (sustained or growing):
        return None
    over = np.nonzero(np.abs(aw[q:]) > early)[0]
    t_fail = float(tw[q + over[0]]) if len(over) else float(tw[0])
    what = (f"oscillation at {f_osc:.4g} Hz" if f_osc is not None else "oscillation")
    how = (f"growing (fitted damping ratio {zeta:.3g})" if growing else
           f"not decaying (acceleration amplitude {late:.3g} m/s^2 in the last quarter of the run against "
           f"{early:.3g} m/s^2 in the first)")
    return AxisFailure("unstable", t_fail,
                       f"unstable loop: {what} {how}, from t = {t_fail:.6g} s with kp_per_m = {c.kp_per_m:g}"
                       + _limits_note(spec))


def _limits_note(spec: AxisSpec) -> str:
    dz = axis_design(spec)
    lim, sl = dz.kp_stability_limit_per_m, dz.kp_stability_limit_sliding_per_m
    if lim is None:
        return ""
    note = f" (small-signal limit {lim:.4g} /m"
    if sl is not None and abs(sl - lim) > 1e-6 * lim:
        note += f", {sl:.4g} /m for a motion fast compared with the friction's tanh width"
    return note + ")"


# ---- metrics -----------------------------------------------------------------------------------
def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float | None:
    """First time y crosses ``level`` upward (y rising), linear interpolation; None if never."""
    idx = np.nonzero((y[:-1] < level) & (y[1:] >= level))[0]
    if len(idx) == 0:
        return None
    i = idx[0]
    return float(t[i] + (level - y[i]) / (y[i + 1] - y[i]) * (t[i + 1] - t[i]))


def oscillation(t: np.ndarray, e: np.ndarray, rel_floor: float = 1e-3) -> tuple[float | None, float | None]:
    """Damped frequency [Hz] and damping ratio of the oscillation of e(t) about zero.

    Zero crossings (linear interpolation) give the half periods; the extreme |e| of each half
    cycle (parabolic interpolation) the decay rate sigma (least squares of ln|e_k| against t_k);
    zeta = sigma / sqrt(sigma^2 + w_d^2). Half cycles smaller than ``rel_floor`` times the first
    are ignored (numerical noise). None if fewer than two full cycles.
    """
    s = np.sign(e)
    zc = np.nonzero(s[:-1] * s[1:] < 0)[0]
    if len(zc) < 5:
        return None, None
    tz = t[zc] + (0 - e[zc]) / (e[zc + 1] - e[zc]) * (t[zc + 1] - t[zc])
    peaks, tpk = [], []
    for a, b in zip(zc[:-1], zc[1:]):
        seg = np.abs(e[a + 1:b + 1])
        k = int(np.argmax(seg)) + a + 1
        if 0 < k < len(e) - 1:
            y0, y1, y2 = abs(e[k - 1]), abs(e[k]), abs(e[k + 1])
            den = y0 - 2 * y1 + y2
            d = 0.5 * (y0 - y2) / den if den != 0 else 0.0
            peaks.append(y1 - 0.25 * (y0 - y2) * d)
            tpk.append(t[k] + d * (t[1] - t[0]))
    peaks, tpk = np.array(peaks), np.array(tpk)
    keep = peaks > rel_floor * peaks[0]
    n_keep = int(np.argmin(keep)) if not keep.all() else len(keep)
    if n_keep < 4:
        return None, None
    half = np.diff(tz[:n_keep + 1])
    wd = math.pi / float(np.mean(half))
    slope = np.polyfit(tpk[:n_keep], np.log(peaks[:n_keep]), 1)[0]
    sigma = -slope
    return wd / (2 * math.pi), float(sigma / math.hypot(sigma, wd))


def response_metrics(t: np.ndarray, X: np.ndarray, ref: np.ndarray, spec: AxisSpec, wall: float,
                     duration: float) -> AxisMetrics:
    """Response figures of a run (see :class:`AxisMetrics`)."""
    c = spec.control
    pos, vel = X[0], X[1]
    n = len(t)
    tail = slice(int(0.8 * n), n)
    v_ss = float(np.mean(vel[tail]))
    after = t >= c.step_time_s - 1e-12
    # skip the spool's own transient (3 / (zeta w) after the step) when measuring the oscillation
    wv = 2 * math.pi * spec.valve.spool_frequency_hz
    t_skip = c.step_time_s + 3.0 / (spec.valve.spool_damping * wv)
    win = t >= t_skip
    if c.mode == "open-loop":
        y, y0, y1 = vel, 0.0, v_ss
        track = None
    else:
        y, y0, y1 = pos, spec.x0, c.step_to_m
        track = float(np.sqrt(np.mean((ref - pos) ** 2)))
    # The oscillation is read from the acceleration (the velocity's derivative): it oscillates
    # about zero with the same frequency and decay, while the slow trend of the velocity (the
    # first-order approach of a P loop) is w tau times smaller there than in the velocity.
    acc = np.gradient(vel, t)
    f_osc, zeta = oscillation(t[win], acc[win])
    rise = overshoot = None
    d = y1 - y0
    if d != 0 and np.any(after):
        ta, ya = t[after], (y[after] - y0) / d
        t10, t90 = _crossing(ta, ya, 0.1), _crossing(ta, ya, 0.9)
        rise = None if t10 is None or t90 is None else t90 - t10
        overshoot = float(max(0.0, np.max(ya) - 1.0))
    p = X[2:4]
    return AxisMetrics(steady_velocity_m_s=v_ss, oscillation_hz=f_osc, damping_ratio=zeta, rise_time_s=rise,
                       overshoot=overshoot, p_min_pa=float(p.min()), p_max_pa=float(p.max()),
                       real_time_factor=float(duration / wall) if wall > 0 else math.inf,
                       tracking_error_rms_m=track)


# ---- loading -----------------------------------------------------------------------------------
def _format(source: str, err: ValidationError) -> str:
    lines = [f"{source}: invalid axis file ({err.error_count()} problem(s))"]
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if not str(p).startswith("function-after"))
        val = e.get("input")
        sval = "{...}" if isinstance(val, dict) else repr(val)
        if len(sval) > 80:
            sval = sval[:77] + "..."
        if e["type"] == "extra_forbidden":
            lines.append(f"  field '{loc}': unknown key (value {sval}); see dynamics/axis.py for the keys allowed")
        else:
            lines.append(f"  field '{loc or '<top>'}': value {sval}: {e['msg']}")
    return "\n".join(lines)


def parse_axis(data: dict, source: str = "<dict>") -> AxisSpec:
    """Validate an axis specification given as a dict (the TOML content)."""
    try:
        spec = AxisSpec.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]["loc"] if err.errors() else ()
        raise AxisSpecError(_format(source, err), source=source,
                            field=".".join(str(p) for p in first) or None) from None
    spec.initial_pressures(source)  # a load the cylinder cannot hold is a file error
    return spec


def load_axis(path: str | Path) -> AxisSpec:
    """Load an axis TOML file (errors name the file, the line or field, and the value)."""
    data, _ = read_toml_file(path, AxisSpecError, "axis file")
    return parse_axis(data, str(path))
