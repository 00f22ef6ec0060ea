"""Lumped hydraulic line (hose) between a pressure node and a valve port (seed 001 Eq. 14, 15c-f).

Seed 001 models the supply and return lines as compressible lines with resistance R, inertance
I and capacitance C (Eq. 14a-b; Eq. 15c-f put them between the power supply and the valve's P
and T ports). Here each line is one lumped R-I-C cell: the flow q through the series
resistance and inertance, and the pressure p of the line's capacitance at the valve end,

    I q' = p_up - p - R q          (momentum, Eq. 14a)
    C p' = q - q_out               (continuity, Eq. 14b)

for a line fed from ``p_up`` and drawn from by ``q_out`` at its end (the supply line: p_up = the
pump's constant pressure, q_out = the valve's supply flow Q_PA + Q_PB). The return line is the
same cell read the other way: C p' = q_in - q, I q' = p - p_tank - R q.

Parameters from the geometry (``Hose.from_geometry``): laminar (Hagen-Poiseuille) resistance
R = 128 mu L / (pi d^4), inertance I = rho L / A, capacitance C = A L / beta with beta the
effective bulk modulus of the fluid in the hose wall. ASSUMPTION: laminar resistance (seed 001
gives no line data); at the axis's flows the Reynolds number of a 10 mm water line is a few
thousand, so the drop is underestimated, but it is small against the valve's in any case.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dynamics.expr import ArrayOrExpr


@dataclass(frozen=True)
class Hose:
    """Lumped line: resistance [Pa s/m^3], inertance [Pa s^2/m^3], capacitance [m^3/Pa]."""

    resistance_pa_s_m3: float
    inertance_pa_s2_m3: float
    capacitance_m3_pa: float

    def __post_init__(self) -> None:
        for name in ("resistance_pa_s_m3", "inertance_pa_s2_m3", "capacitance_m3_pa"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"Hose.{name} must be positive and finite, got {v!r}")

    @classmethod
    def from_geometry(cls, length_m: float, diameter_m: float, bulk_modulus_pa: float = 1.0e9,
                      density_kg_m3: float = 998.0, viscosity_pa_s: float = 1.0e-3) -> Hose:
        """Line of ``length_m`` and inner ``diameter_m`` (defaults: water at 20 C in a reinforced
        hose of effective bulk modulus 1 GPa, as the IWR leg's hoses in dynamics/robots/iwr.toml)."""
        area = math.pi * diameter_m**2 / 4
        return cls(resistance_pa_s_m3=128 * viscosity_pa_s * length_m / (math.pi * diameter_m**4),
                   inertance_pa_s2_m3=density_kg_m3 * length_m / area,
                   capacitance_m3_pa=area * length_m / bulk_modulus_pa)

    @property
    def natural_frequency_hz(self) -> float:
        """Frequency of the line's own L-C mode 1 / (2 pi sqrt(I C)) [Hz] (closed far end)."""
        return 1.0 / (2 * math.pi * math.sqrt(self.inertance_pa_s2_m3 * self.capacitance_m3_pa))


def supply_line_rhs(hose: Hose, p_source: ArrayOrExpr, p: ArrayOrExpr, q: ArrayOrExpr,
                    q_out: ArrayOrExpr) -> tuple[ArrayOrExpr, ArrayOrExpr]:
    """(p', q') of a supply line fed at constant ``p_source`` and drawn from by ``q_out`` at its
    end (pressure p, line flow q): C p' = q - q_out, I q' = p_source - p - R q."""
    return ((q - q_out) / hose.capacitance_m3_pa,
            (p_source - p - hose.resistance_pa_s_m3 * q) / hose.inertance_pa_s2_m3)


def return_line_rhs(hose: Hose, p_tank: ArrayOrExpr, p: ArrayOrExpr, q: ArrayOrExpr,
                    q_in: ArrayOrExpr) -> tuple[ArrayOrExpr, ArrayOrExpr]:
    """(p', q') of a return line fed by ``q_in`` at its valve end (pressure p) and draining into
    the tank at ``p_tank`` (line flow q): C p' = q_in - q, I q' = p - p_tank - R q."""
    return ((q_in - q) / hose.capacitance_m3_pa,
            (p - p_tank - hose.resistance_pa_s_m3 * q) / hose.inertance_pa_s2_m3)
