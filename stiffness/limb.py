"""Hydraulic cylinder stiffness against stroke (thesis Eq. 36) and the serial joint springs.

The functions use arithmetic only (and ``sqrt``/``sin``/``cos`` passed in where needed), so the
same code runs on floats, numpy arrays and CasADi expressions.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from dynamics.description import BallScrewStiffness, CrankCylinderStiffness, Cylinder
from dynamics.expr import ArrayOrExpr
from dynamics.hydraulics.cylinder import HydraulicCylinder, chamber_compliances

# sin, cos, sqrt of numbers or CasADi expressions (math.* or ca.*), passed in by the caller
MathFn = Callable[[ArrayOrExpr], ArrayOrExpr]


def cylinder_stiffness(cyl: Cylinder, x: ArrayOrExpr) -> ArrayOrExpr:
    """Axial stiffness [N/m] of a double-acting cylinder at stroke position x [m] (thesis Eq. 36).

    k = A1^2 / C1 + A2^2 / C2, with the chamber compliances [m^3/Pa]
        C1 = (A1 x + V01 + Vh1)/B_w + (A1 x + V01)/B_c + Vh1/B_h
        C2 = (A2 (s - x) + V02 + Vh2)/B_w + (A2 (s - x) + V02)/B_c + Vh2/B_h.
    Eq. 36 writes V_h for both the fluid in the hose and the hose wall; the dead volume V0 of
    each chamber (zero in the thesis) is the stated generalisation: with V0 = 0 it is Eq. 36.
    The volumes and compliances come from ``dynamics.hydraulics.cylinder`` (the same functions
    the hydraulic simulation integrates: one source for both).
    """
    hc = HydraulicCylinder.from_description(cyl)
    c1, c2 = chamber_compliances(hc, x)
    return hc.piston_area_m2**2 / c1 + hc.rod_side_area_m2**2 / c2


def ball_screw_stiffness(spec: BallScrewStiffness, q: ArrayOrExpr) -> ArrayOrExpr:
    """Ball screw axial stiffness [N/m] at nut position q [m]: nut and shaft in series.

    Publication V calls k_y2 "the sum of the nut stiffness and the shaft stiffness"; springs in
    series add compliances, which is what is implemented: 1/k = 1/k_nut + (l0 + q)/(E A).
    """
    area = math.pi * spec.shaft_diameter**2 / 4.0
    return 1.0 / (1.0 / spec.k_nut + (spec.length_offset + q) / (spec.shaft_modulus * area))


def crank_geometry(spec: CrankCylinderStiffness, axis: Sequence[float], angle: ArrayOrExpr, sin: MathFn, cos: MathFn,
                   sqrt: MathFn) -> tuple[ArrayOrExpr, ArrayOrExpr]:
    """Cylinder length c [m] and lever d [m] of the tipping crank (thesis Fig. 16).

    M = cylinder base (fixed), C = crank pin rotated by ``angle`` about ``axis`` (unit, through
    the joint centre N = origin); d = distance from N to the line MC = |M x C| / |C - M|.
    """
    kx, ky, kz = axis
    px, py, pz = spec.crank_pin
    # Rodrigues: C = p cos + (k x p) sin + k (k.p)(1 - cos)
    kp = kx * px + ky * py + kz * pz
    cx = px * cos(angle) + (ky * pz - kz * py) * sin(angle) + kx * kp * (1 - cos(angle))
    cy = py * cos(angle) + (kz * px - kx * pz) * sin(angle) + ky * kp * (1 - cos(angle))
    cz = pz * cos(angle) + (kx * py - ky * px) * sin(angle) + kz * kp * (1 - cos(angle))
    mx, my, mz = spec.cylinder_base
    dx, dy, dz = cx - mx, cy - my, cz - mz
    c = sqrt(dx * dx + dy * dy + dz * dz)
    wx, wy, wz = my * cz - mz * cy, mz * cx - mx * cz, mx * cy - my * cx
    d = sqrt(wx * wx + wy * wy + wz * wz) / c
    return c, d


def crank_joint_stiffness(spec: CrankCylinderStiffness, axis: Sequence[float], angle: ArrayOrExpr, sin: MathFn,
                          cos: MathFn, sqrt: MathFn) -> ArrayOrExpr:
    """Rotational stiffness [N m/rad] of the tipping joint: k3 = d^2 k_t (thesis Eq. 47-50),
    with k_t the cylinder stiffness (Eq. 36) at its stroke position c - c_min."""
    c, d = crank_geometry(spec, axis, angle, sin, cos, sqrt)
    return d * d * cylinder_stiffness(spec.cylinder, c - spec.cylinder.length_min)
