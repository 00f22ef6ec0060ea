"""Constant-pressure hydraulic supply and tank, and the cavitation flag.

Seed 001 (section 2.2): the pump is "modeled as a constant pressure source"; the return line
ends in a tank at constant pressure. Seed 000: water hydraulics at 140 bar supply.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Supply:
    """Supply pressure ``pressure_pa`` and tank (return) pressure ``tank_pressure_pa`` [Pa, absolute
    or gauge, as long as ``vapour_pressure_pa`` is given on the same scale].

    ``vapour_pressure_pa`` defaults to 2.3e3 Pa, the vapour pressure of water at 20 C (absolute);
    a chamber pressure below it means the real fluid would cavitate, which the model (a liquid
    with constant bulk modulus) does not represent, so the simulation flags it.
    """

    pressure_pa: float
    tank_pressure_pa: float = 0.0
    vapour_pressure_pa: float = 2.3e3

    def __post_init__(self) -> None:
        for name in ("pressure_pa", "tank_pressure_pa", "vapour_pressure_pa"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"Supply.{name} must be finite, got {getattr(self, name)!r}")
        if not self.pressure_pa > self.tank_pressure_pa:
            raise ValueError(f"supply pressure {self.pressure_pa} Pa must exceed the tank pressure "
                             f"{self.tank_pressure_pa} Pa")

    @property
    def drop_pa(self) -> float:
        """Supply-to-tank pressure difference p_s - p_t [Pa]."""
        return self.pressure_pa - self.tank_pressure_pa


@dataclass(frozen=True)
class CavitationReport:
    """Where chamber pressures fell below the vapour pressure.

    ``occurred``: any sample below; ``first_time_s``: time of the first such sample (None if
    none); ``fraction``: share of samples below; ``p_min_pa``: the lowest pressure seen.
    """

    occurred: bool
    first_time_s: float | None
    fraction: float
    p_min_pa: float


def cavitation(supply: Supply, t: np.ndarray, pressures: np.ndarray) -> CavitationReport:
    """Flag samples where any chamber pressure is below ``supply.vapour_pressure_pa``.

    ``t`` [s] has shape (n,), ``pressures`` [Pa] shape (n,) or (n, k) (one column per chamber).
    """
    t = np.asarray(t, dtype=float)
    p = np.asarray(pressures, dtype=float).reshape(len(t), -1)
    below = np.any(p < supply.vapour_pressure_pa, axis=1)
    first = float(t[np.argmax(below)]) if below.any() else None
    return CavitationReport(occurred=bool(below.any()), first_time_s=first,
                            fraction=float(below.mean()) if len(t) else 0.0,
                            p_min_pa=float(p.min()) if p.size else math.nan)
