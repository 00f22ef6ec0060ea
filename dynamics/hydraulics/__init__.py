"""Hydraulic components of the closed-loop simulation (issue 8, item 1).

- :mod:`dynamics.hydraulics.supply`: constant supply and tank pressure, the cavitation check
  (absolute pressure against the vapour pressure).
- :mod:`dynamics.hydraulics.valve`: 4-way servovalve (orifice law per metering edge, laps,
  null leakage, second-order spool dynamics).
- :mod:`dynamics.hydraulics.hose`: optional lumped supply and return lines (seed 001 Eq. 14).
- :mod:`dynamics.hydraulics.cylinder`: double-acting cylinder (chamber volumes, effective bulk
  moduli shared with the stiffness model's thesis Eq. 36, pressure build-up seed 001 Eq. 9 /
  15a-b, smooth friction seed 001 Eq. 6-8, end stops).

Every equation is written once with CasADi operations (``ca.fmax``, ``ca.tanh``, ``ca.exp``)
and plain arithmetic, so the same function accepts floats, numpy arrays and CasADi SX/MX. A
numeric caller that needs speed wraps the expressions in a ``ca.Function``.
"""
from dynamics.hydraulics.cylinder import (Friction, HydraulicCylinder, chamber_compliances, chamber_volumes,
                                          effective_bulk_moduli, fluid_volumes, friction_force, piston_force,
                                          pressure_rates)
from dynamics.hydraulics.hose import Hose, return_line_rhs, supply_line_rhs
from dynamics.hydraulics.supply import ATMOSPHERE_PA, CavitationReport, Supply, cavitation
from dynamics.hydraulics.valve import ServoValve, edge_flows, edge_openings, signed_sqrt, spool_rhs, valve_flows

__all__ = ["Friction", "HydraulicCylinder", "chamber_compliances", "chamber_volumes", "effective_bulk_moduli",
           "fluid_volumes", "friction_force", "piston_force", "pressure_rates",
           "ATMOSPHERE_PA", "CavitationReport", "Supply", "cavitation",
           "Hose", "return_line_rhs", "supply_line_rhs", "ServoValve", "edge_flows", "edge_openings", "signed_sqrt",
           "spool_rhs", "valve_flows"]
