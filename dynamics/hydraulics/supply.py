"""Constant-pressure hydraulic supply and tank, and the cavitation check.

Seed 001 (section 2.2): the pump is "modeled as a constant pressure source"; the return line
ends in a tank at constant pressure. Seed 000: water hydraulics at 140 bar supply.

Cavitation is judged on ABSOLUTE pressure: p_abs = p + p_datum with p the model's pressure
(gauge or absolute) and p_datum the absolute pressure of its zero (``Supply.datum_pa``:
101.325 kPa, the standard atmosphere, for gauge pressures such as the IWR's tank at 0; 0 for
absolute pressures), against the fluid's vapour pressure p_v. ASSUMPTION (the seeds name no
temperature or vapour pressure): water at 20 C, p_v = 2.339 kPa (IAPWS-IF97 saturation
pressure). A chamber at p_abs < p_v would boil; the model (a liquid of constant bulk modulus)
cannot represent it, so the simulation must fail there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


ATMOSPHERE_PA = 101_325.0  # standard atmosphere [Pa]: the zero of gauge pressures
WATER_VAPOUR_PRESSURE_20C_PA = 2_339.0  # ASSUMPTION: water at 20 C (IAPWS-IF97), absolute [Pa]


@dataclass(frozen=True)
class Supply:
    """Supply pressure ``pressure_pa`` and tank (return) pressure ``tank_pressure_pa`` [Pa] on the
    model's scale, whose zero is the absolute pressure ``datum_pa`` (0: the pressures are
    absolute, the default; ``ATMOSPHERE_PA``: they are gauge).

    ``vapour_pressure_pa`` [Pa, absolute] defaults to 2.339e3 Pa, water at 20 C (ASSUMPTION, see
    the module doc); a chamber whose absolute pressure falls below it would cavitate.
    """

    pressure_pa: float
    tank_pressure_pa: float = 0.0
    vapour_pressure_pa: float = WATER_VAPOUR_PRESSURE_20C_PA
    datum_pa: float = 0.0

    def __post_init__(self) -> None:
        for name in ("pressure_pa", "tank_pressure_pa", "vapour_pressure_pa", "datum_pa"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"Supply.{name} must be finite, got {getattr(self, name)!r}")
        if not self.pressure_pa > self.tank_pressure_pa:
            raise ValueError(f"supply pressure {self.pressure_pa} Pa must exceed the tank pressure "
                             f"{self.tank_pressure_pa} Pa")

    @property
    def drop_pa(self) -> float:
        """Supply-to-tank pressure difference p_s - p_t [Pa]."""
        return self.pressure_pa - self.tank_pressure_pa

    @property
    def cavitation_threshold_pa(self) -> float:
        """The model-scale pressure at which the absolute pressure equals the vapour pressure,
        p_v - p_datum [Pa] (-98.986 kPa for water at 20 C and gauge pressures)."""
        return self.vapour_pressure_pa - self.datum_pa


@dataclass(frozen=True)
class CavitationReport:
    """Where chamber pressures fell below the vapour pressure (absolute, see the module doc).

    ``occurred``: any sample below; ``first_time_s``: time of the first such sample (None if
    none); ``fraction``: share of samples below; ``p_min_pa``: the lowest pressure seen (model
    scale); ``p_min_abs_pa``: the same absolute; ``threshold_abs_pa``: the vapour pressure;
    ``chamber``: column of the first sample below (None if none).
    """

    occurred: bool
    first_time_s: float | None
    fraction: float
    p_min_pa: float
    p_min_abs_pa: float = math.nan
    threshold_abs_pa: float = math.nan
    chamber: int | None = None


def cavitation(supply: Supply, t: np.ndarray, pressures: np.ndarray) -> CavitationReport:
    """Flag samples where any chamber's absolute pressure p + ``supply.datum_pa`` is below
    ``supply.vapour_pressure_pa``.

    ``t`` [s] has shape (n,), ``pressures`` [Pa, model scale] shape (n,) or (n, k) (one column
    per chamber); pass the minimum over every integration step of each sample's interval
    (``dynamics.simulate.SimResult.p_step_min``), not only the sampled value.
    """
    t = np.asarray(t, dtype=float)
    p = np.asarray(pressures, dtype=float).reshape(len(t), -1)
    low = p < supply.cavitation_threshold_pa
    below = np.any(low, axis=1)
    k = int(np.argmax(below)) if below.any() else None
    p_min = float(p.min()) if p.size else math.nan
    return CavitationReport(occurred=k is not None, first_time_s=float(t[k]) if k is not None else None,
                            fraction=float(below.mean()) if len(t) else 0.0, p_min_pa=p_min,
                            p_min_abs_pa=p_min + supply.datum_pa, threshold_abs_pa=supply.vapour_pressure_pa,
                            chamber=int(np.argmax(low[k])) if k is not None else None)
