"""The CMM/SCEE description (dynamics/robots/cmm.toml, seed 000) as frozen pydantic models.

Units: SI inside; the file's keys say where they are degrees (``_deg``) or mA (``_ma``). The
joints are named ``lift``, ``tilt`` (the lift-tilt system, seed 000 Eq. 20-22, 26-29) and
``cro``, ``hro`` (the CRO-HRO system, Eq. 23-25, 30-32).
"""
from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Literal

from pydantic import ValidationError

from dynamics.description import CMM_BUILTIN, RobotDescriptionError, _format_errors, read_description
from dynamics.description_base import DescriptionModel, NonNeg, Positive
from dynamics.hydraulics import Friction, HydraulicCylinder, ServoValve, Supply

JointName = Literal["lift", "tilt", "cro", "hro"]
JOINTS: tuple[JointName, ...] = ("lift", "tilt", "cro", "hro")


class DHRow(DescriptionModel):
    """One row of seed 000 Table 1: theta = theta_offset + q (q = d for the prismatic travel)."""

    joint: str
    a_m: float
    alpha_rad: float
    d_m: float
    theta_offset_rad: float
    prismatic: bool = False


class Geometry(DescriptionModel):
    """The appendix's lengths [m] and angles [deg] (Fig. 2)."""

    L1_m: Positive
    L2_m: Positive
    a22_m: Positive
    a23_m: Positive
    a33_m: Positive
    a44_m: Positive
    a45_m: Positive
    a55_m: Positive
    r1_m: Positive
    r2_m: Positive
    r3_m: Positive
    r4_m: Positive
    R1_m: Positive
    R2_m: Positive
    phi1_deg: float
    phi2_deg: float
    phi3_deg: float
    phi4_deg: float
    phi5_deg: float
    phi6_deg: float
    phi7_deg: float
    phi8_deg: float
    phi9_deg: float
    phi10_deg: float
    phi11_deg: float
    phi12_deg: float
    phi13_deg: float

    def phi(self, i: int) -> float:
        """phi_i [rad]."""
        return math.radians(getattr(self, f"phi{i}_deg"))


class Masses(DescriptionModel):
    m1_kg: Positive
    m2_kg: Positive
    m3_kg: Positive
    m4_kg: Positive
    cassette_kg: Positive
    gravity_m_s2: Positive


class SupplySpec(DescriptionModel):
    pressure_pa: Positive
    tank_pressure_pa: NonNeg


class ValveSpec(DescriptionModel):
    rated_flow_m3_s: Positive
    rated_pressure_drop_pa: Positive
    rated_current_ma: Positive
    spool_frequency_hz: Positive
    spool_damping: Positive
    hysteresis_percent: NonNeg
    kp_des_hysteresis_percent: NonNeg
    kp_des_accuracy_deg: Positive


class CylinderSpec(DescriptionModel):
    """``count`` identical cylinders in parallel drive the joint (one valve signal)."""

    joint: JointName
    bore_m: Positive
    rod_m: Positive
    stroke_m: Positive
    count: int = 1
    dead_volume_m3: Positive
    hose_volume_m3: NonNeg
    bulk_modulus_pa: Positive


class Poses(DescriptionModel):
    lift_tilt_deg: tuple[float, float]
    cro_hro_deg: tuple[float, float]


class PerJoint(DescriptionModel):
    lift: float
    tilt: float
    cro: float
    hro: float

    def __getitem__(self, joint: str) -> float:
        return float(getattr(self, joint))


class Identified(DescriptionModel):
    damping: PerJoint
    dominant_mode: PerJoint


class ControlSpec(DescriptionModel):
    kp_p_ma_deg: PerJoint
    kp_n_ma_deg: PerJoint
    ka_ma_s2_deg: PerJoint
    pd_ma_s_deg: PerJoint
    phase_lag_design_hz: PerJoint
    kp_rule_ma_deg: PerJoint
    effective_damping: Positive
    resolver_resolution_deg: Positive
    period_s: Positive


class CmmDescription(DescriptionModel):
    """The whole file. ``sha256`` of its text is set by :func:`load_cmm`."""

    name: str
    summary: str
    dh: tuple[DHRow, ...]
    geometry: Geometry
    masses: Masses
    supply: SupplySpec
    valve: ValveSpec
    cylinder: tuple[CylinderSpec, ...]
    poses: Poses
    identified: Identified
    control: ControlSpec
    sha256: str = ""

    def cylinder_spec(self, joint: str) -> CylinderSpec:
        for c in self.cylinder:
            if c.joint == joint:
                return c
        raise KeyError(joint)

    def hydraulic_cylinder(self, joint: str) -> HydraulicCylinder:
        """One of the joint's cylinders (dynamics.hydraulics), chambers with their hoses; no seal
        friction (ASSUMPTION: the seed neglects friction, Eq. 7)."""
        c = self.cylinder_spec(joint)
        a1 = math.pi * c.bore_m ** 2 / 4
        a2 = a1 - math.pi * c.rod_m ** 2 / 4
        return HydraulicCylinder(a1, a2, c.stroke_m, c.dead_volume_m3, c.dead_volume_m3, c.hose_volume_m3,
                                 c.hose_volume_m3, c.bulk_modulus_pa, friction=Friction(0.0, 0.0, 0.0))

    def servo_valve(self) -> ServoValve:
        v = self.valve
        return ServoValve(v.rated_flow_m3_s, v.rated_pressure_drop_pa, v.spool_frequency_hz, v.spool_damping,
                          rated_current_a=v.rated_current_ma * 1e-3)

    def hydraulic_supply(self) -> Supply:
        return Supply(self.supply.pressure_pa, self.supply.tank_pressure_pa)


def load_cmm(robot: str | Path = "cmm") -> CmmDescription:
    """The built-in ``cmm`` (dynamics/robots/cmm.toml) or a TOML file in its format;
    RobotDescriptionError naming the field and value otherwise."""
    data, source, text = read_description(robot, CMM_BUILTIN, "CMM robot")
    try:
        out = CmmDescription.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        field = ".".join(str(p) for p in first["loc"]) or None
        raise RobotDescriptionError(_format_errors(source, err), source=source, field=field) from None
    joints = sorted(c.joint for c in out.cylinder)
    if joints != sorted(JOINTS):
        raise RobotDescriptionError(f"{source}: [[cylinder]] must name each of {', '.join(JOINTS)} once, got "
                                    f"{', '.join(joints)}", source=source, field="cylinder")
    return out.model_copy(update={"sha256": hashlib.sha256(text.encode()).hexdigest()})
