"""Robot description: pydantic models of a hybrid (serial carriage + Stewart) robot and its loader.

File format: TOML (see dynamics/robots/iwr.toml for the annotated reference robot).
Units in the file are SI (m, Pa, m^3, N/m, N m/rad, s) except angles, which are given in
degrees in keys that end in ``_deg`` (``rpy_deg``, ``limits_deg``, ``velocity_max_deg_s``...).
Inside the models everything is converted to SI (rad).

A description error is raised as :class:`RobotDescriptionError` naming the file, the field
path, the offending value and what is allowed.
"""
from __future__ import annotations

import math
import os
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import hashlib

from pydantic import Field, PrivateAttr, ValidationError, field_validator, model_validator

from dynamics.description_base import DescriptionModel, NonNeg, Positive
from dynamics.errors import InputError
from dynamics.structures import BeamFrameSpec
from dynamics.toml_file import parse_toml, read_toml_file
from dynamics.trajectory import MotionLimits

Vec3 = tuple[float, float, float]


class RobotDescriptionError(InputError):
    """A robot description file that cannot be used; the message names file, field and value."""


_Model = DescriptionModel  # the base of every model of a description file


# ---------------------------------------------------------------------------------------------
# Hydraulics
# ---------------------------------------------------------------------------------------------
class Cylinder(_Model):
    """Double-acting hydraulic cylinder (thesis Eq. 36).

    Chamber 1 is the piston side (area A1 = pi bore^2/4), chamber 2 the rod side
    (A2 = A1 - pi rod^2/4). ``length_min`` is the pin-to-pin length fully retracted, so the
    stroke position is x = length - length_min in [0, stroke].
    """

    bore: Positive
    rod: Positive
    stroke: Positive
    length_min: Positive
    dead_volume: tuple[NonNeg, NonNeg] = (0.0, 0.0)  # m^3, chambers 1 and 2 at x = 0 / x = stroke
    hose_volume: tuple[NonNeg, NonNeg] = (0.0, 0.0)  # m^3, valve-to-port volume of each chamber
    bulk_modulus_fluid: Positive = 2.2e9  # Pa, B_w
    bulk_modulus_cylinder: Positive = 4.0e10  # Pa, B_c (wall expansion as an effective modulus)
    bulk_modulus_hose: Positive = 1.0e9  # Pa, B_h

    @model_validator(mode="after")
    def _rod_smaller_than_bore(self):
        if self.rod >= self.bore:
            raise ValueError(f"rod diameter {self.rod} m must be smaller than bore {self.bore} m")
        return self

    @property
    def area_piston(self) -> float:
        return math.pi * self.bore**2 / 4.0

    @property
    def area_rod_side(self) -> float:
        return math.pi * (self.bore**2 - self.rod**2) / 4.0

    @property
    def length_max(self) -> float:
        return self.length_min + self.stroke


class Valve(_Model):
    """Servovalve rating (seed 000: Moog 30-417, 6.9 l/min at 35 bar per control notch)."""

    rated_flow: Positive  # m^3/s at rated_drop per notch
    rated_drop_per_notch: Positive  # Pa


class Hydraulics(_Model):
    """Supply and the valve-drop budget used to derive the cylinder speed limits."""

    supply_pressure: Positive  # Pa (seed 000: 140 bar)
    tank_pressure: NonNeg = 0.0
    # Fraction of (ps - pt) reserved for the load; the rest drops over the valve's two notches.
    # 1/3 is the classic maximum-power operating point (load pressure 2/3 of supply).
    load_pressure_fraction: Annotated[float, Field(ge=0, lt=1)] = 1.0 / 3.0
    valve: Valve

    def cylinder_speed_max(self, cyl: Cylinder) -> float:
        """Cylinder speed [m/s] that the valve's flow gives at the available drop.

        Orifice law Q = Q_N sqrt(dp_notch / dp_N) with dp_notch = (1 - f)(ps - pt)/2, divided
        by the piston-side area (the slower direction for a differential cylinder).
        """
        dp_notch = (1.0 - self.load_pressure_fraction) * (self.supply_pressure - self.tank_pressure) / 2.0
        q = self.valve.rated_flow * math.sqrt(dp_notch / self.valve.rated_drop_per_notch)
        return q / cyl.area_piston


# ---------------------------------------------------------------------------------------------
# Serial chain
# ---------------------------------------------------------------------------------------------
class ConstantStiffness(_Model):
    model: Literal["constant"]
    k: Positive  # N/m (prismatic) or N m/rad (revolute)


class BallScrewStiffness(_Model):
    """Ball screw: nut and shaft compliances in series, the shaft loaded over l0 + q."""

    model: Literal["ball_screw"]
    k_nut: Positive  # N/m
    shaft_diameter: Positive  # m (root diameter)
    shaft_modulus: Positive = 2.1e11  # Pa
    length_offset: NonNeg = 0.0  # m, fixed bearing to nut at q = 0


class CrankCylinderStiffness(_Model):
    """Tipping joint driven by a cylinder through a crank (thesis Eq. 47-50, Fig. 16).

    Points in the plane normal to the joint axis, in the parent joint frame (origin = joint
    centre N): ``cylinder_base`` M fixed to the parent, ``crank_pin`` C fixed to the child
    (given at q = 0 and rotating with the joint).
    """

    model: Literal["crank_cylinder"]
    cylinder_base: Vec3
    crank_pin: Vec3
    cylinder: Cylinder


JointStiffness = Annotated[
    ConstantStiffness | BallScrewStiffness | CrankCylinderStiffness, Field(discriminator="model")
]


class Joint(_Model):
    """One serial joint. ``origin``/``rpy_deg`` place the joint frame in the previous joint's
    frame at q = 0; the joint moves along/about ``axis`` of its own frame."""

    name: str
    type: Literal["prismatic", "revolute"]
    axis: Vec3
    origin: Vec3 = (0.0, 0.0, 0.0)
    rpy_deg: Vec3 = (0.0, 0.0, 0.0)
    limits: tuple[float, float] | None = None  # m, prismatic
    limits_deg: tuple[float, float] | None = None  # deg, revolute
    velocity_max: Positive | None = None  # m/s
    velocity_max_deg_s: Positive | None = None
    acceleration_max: Positive | None = None  # m/s^2
    acceleration_max_deg_s2: Positive | None = None
    jerk_max: Positive | None = None
    jerk_max_deg_s3: Positive | None = None
    stiffness: JointStiffness

    @field_validator("axis")
    @classmethod
    def _unit_axis(cls, v):
        n = math.sqrt(sum(c * c for c in v))
        if n < 1e-9:
            raise ValueError("axis must be a non-zero vector")
        return tuple(c / n for c in v)

    @model_validator(mode="after")
    def _units_match_type(self):
        lin = self.type == "prismatic"
        pairs = [("limits", "limits_deg"), ("velocity_max", "velocity_max_deg_s"),
                 ("acceleration_max", "acceleration_max_deg_s2"), ("jerk_max", "jerk_max_deg_s3")]
        for si, deg in pairs:
            want, other = (si, deg) if lin else (deg, si)
            if getattr(self, other) is not None:
                raise ValueError(f"a {self.type} joint takes '{want}', not '{other}'")
            if getattr(self, want) is None:
                raise ValueError(f"a {self.type} joint needs '{want}'")
        lo, hi = self.limits if lin else self.limits_deg
        if not lo < hi:
            raise ValueError(f"limits must be increasing, got [{lo}, {hi}]")
        if lin and self.stiffness.model == "crank_cylinder":
            raise ValueError("a crank_cylinder stiffness needs a revolute joint")
        if not lin and self.stiffness.model == "ball_screw":
            raise ValueError("a ball_screw stiffness needs a prismatic joint")
        return self

    # SI accessors ------------------------------------------------------------------------
    @property
    def _scale(self) -> float:
        return 1.0 if self.type == "prismatic" else math.pi / 180.0

    def _given(self, si: str, deg: str) -> Any:
        """The field the joint's type takes (si for prismatic, deg for revolute; the validator
        guarantees it is given)."""
        value = getattr(self, si if self.type == "prismatic" else deg)
        assert value is not None, f"{si}/{deg} checked by _units_match_type"
        return value

    @property
    def lower(self) -> float:
        return float(self._given("limits", "limits_deg")[0]) * self._scale

    @property
    def upper(self) -> float:
        return float(self._given("limits", "limits_deg")[1]) * self._scale

    @property
    def vmax(self) -> float:
        return float(self._given("velocity_max", "velocity_max_deg_s")) * self._scale

    @property
    def amax(self) -> float:
        return float(self._given("acceleration_max", "acceleration_max_deg_s2")) * self._scale

    @property
    def jmax(self) -> float:
        return float(self._given("jerk_max", "jerk_max_deg_s3")) * self._scale

    @property
    def rpy(self) -> np.ndarray:
        return np.radians(self.rpy_deg)


class Mount(_Model):
    """Fixed placement of a frame in its parent (translation in m, rotation as rpy in deg)."""

    origin: Vec3 = (0.0, 0.0, 0.0)
    rpy_deg: Vec3 = (0.0, 0.0, 0.0)

    @property
    def rpy(self) -> np.ndarray:
        return np.radians(self.rpy_deg)


class Serial(_Model):
    joints: list[Joint] = Field(min_length=1)
    stewart_base: Mount  # Stewart base frame (X4) in the last joint's frame

    @field_validator("joints")
    @classmethod
    def _unique_names(cls, v):
        names = [j.name for j in v]
        if len(set(names)) != len(names):
            raise ValueError(f"joint names must be unique, got {names}")
        return v


# ---------------------------------------------------------------------------------------------
# Stewart platform
# ---------------------------------------------------------------------------------------------
class Foot(_Model):
    """The base joint of each leg (thesis Eq. 18-35): bearing house and U-shape joint frames.

    Frame conventions: the bearing-house frame b has its origin at the virtual point m on the
    U-joint shaft, y_b along the shaft (tangential to the base circle), z_b = base normal.
    The U-joint centre (node 6, the leg's lower joint) lies at ``shaft_offset`` along y_b
    from m (computed from the U-joint frame).
    """

    bearing_house: BeamFrameSpec
    ujoint: BeamFrameSpec


class Stewart(_Model):
    """6-6 Stewart platform: anchors of the lower (base, in X4) and upper (platform, in the
    end-effector frame X5) joints, and the six identical hydraulic legs."""

    base_anchors: list[Vec3] = Field(min_length=6, max_length=6)
    platform_anchors: list[Vec3] = Field(min_length=6, max_length=6)
    leg: Cylinder
    foot: Foot
    stroke_margin: NonNeg = 0.005  # m kept clear of both stroke ends when planning

    @property
    def a(self) -> np.ndarray:
        return np.asarray(self.base_anchors, dtype=float)

    @property
    def b(self) -> np.ndarray:
        return np.asarray(self.platform_anchors, dtype=float)


class LegLimits(_Model):
    acceleration_max: Positive  # m/s^2
    jerk_max: Positive  # m/s^3


class RobotDescription(_Model):
    name: str
    summary: str = ""
    serial: Serial
    stewart: Stewart
    hydraulics: Hydraulics
    leg_motion: LegLimits
    tool: Mount  # tool frame (TCP) in the end-effector frame X5
    home: list[float] | None = None  # serial joints (SI: m, rad) then six leg lengths (m)
    _source: str = PrivateAttr(default="<dict>")  # built-in name or file it was loaded from
    _sha256: str = PrivateAttr(default="")  # of the description text, to record with results
    _origin: str = PrivateAttr(default="<dict>")  # what load_robot was given: a built-in name or a file path

    @property
    def origin(self) -> str:
        """What :func:`load_robot` was given: a built-in name (``iwr``) or the TOML file's path
        (``<dict>`` for a description validated from a dict). Files that belong to the robot,
        such as its ``<stem>_dynamics.toml``, are looked up from it."""
        return self._origin

    @property
    def provenance(self) -> dict:
        """Where the description came from: name, source and SHA-256 of its text."""
        return {"name": self.name, "source": self._source, "sha256": self._sha256}

    @model_validator(mode="after")
    def _home_size(self):
        n = len(self.serial.joints) + 6
        if self.home is not None and len(self.home) != n:
            raise ValueError(f"home must list {n} values (serial joints then 6 legs), got {len(self.home)}")
        if self.home is not None:
            lim = self.limits()
            for k, (name, v) in enumerate(zip(lim.names, self.home)):
                if not (math.isfinite(v) and lim.lower[k] - 1e-12 <= v <= lim.upper[k] + 1e-12):
                    unit = "m" if k >= self.n_serial or self.serial.joints[k].type == "prismatic" else "rad"
                    raise ValueError(f"home[{k}] ({name}) = {v:.6g} {unit} outside its range "
                                     f"[{lim.lower[k]:.6g}, {lim.upper[k]:.6g}] {unit}")
        return self

    # convenience ------------------------------------------------------------------------
    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.serial.joints]

    @property
    def n_serial(self) -> int:
        return len(self.serial.joints)

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.serial.joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.serial.joints])

    @property
    def leg_speed_max(self) -> float:
        return self.hydraulics.cylinder_speed_max(self.stewart.leg)

    def motion_limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Velocity, acceleration and jerk limits (SI) of the full joint vector: the serial
        joints, then the six legs (speed from the valve rating, see Hydraulics)."""
        joints = self.serial.joints
        lm = self.leg_motion
        vmax = np.array([j.vmax for j in joints] + [self.leg_speed_max] * 6)
        amax = np.array([j.amax for j in joints] + [lm.acceleration_max] * 6)
        jmax = np.array([j.jmax for j in joints] + [lm.jerk_max] * 6)
        return vmax, amax, jmax

    @property
    def full_joint_names(self) -> list[str]:
        """Names of the full joint vector: the serial joints, then leg1..leg6."""
        return self.joint_names + [f"leg{i + 1}" for i in range(6)]

    def limits(self) -> MotionLimits:
        """Position (joint ranges, leg strokes), velocity, acceleration and jerk limits (SI) of the
        full joint vector (serial joints, then the six legs)."""
        leg = self.stewart.leg
        v, a, j = self.motion_limits()
        return MotionLimits(names=tuple(self.full_joint_names),
                            lower=np.concatenate([self.lower, np.full(6, leg.length_min)]),
                            upper=np.concatenate([self.upper, np.full(6, leg.length_max)]),
                            velocity=v, acceleration=a, jerk=j,
                            units=tuple("m" if jt.type == "prismatic" else "rad" for jt in self.serial.joints)
                            + ("m",) * 6)


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------
BUILTIN = {"iwr": "iwr.toml"}


def _format_errors(source: str, err: ValidationError) -> str:
    lines = [f"{source}: invalid robot description ({err.error_count()} problem(s))"]
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if not str(p).startswith("function-after"))
        val = e.get("input")
        sval = repr(val) if not isinstance(val, dict) else "{...}"
        if len(sval) > 80:
            sval = sval[:77] + "..."
        lines.append(f"  field '{loc}': value {sval}: {e['msg']}")
    return "\n".join(lines)


def parse_robot(data: dict, source: str = "<dict>") -> RobotDescription:
    """Validate a description given as a dict (the TOML content)."""
    try:
        return RobotDescription.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        field = ".".join(str(p) for p in first["loc"] if not str(p).startswith("function-after")) or None
        raise RobotDescriptionError(_format_errors(source, err), source=source, field=field) from None


def read_description(robot: str | Path, builtins: dict[str, str], what: str = "robot") -> tuple[dict, str, str]:
    """(TOML data, source, text) of a built-in description (a name in ``builtins``) or a TOML
    file; RobotDescriptionError for a directory, a missing file, non-UTF-8 text or invalid TOML."""
    key = str(robot)
    if key in builtins:
        text = resources.files("dynamics.robots").joinpath(builtins[key]).read_text()
        source = f"built-in {what} '{key}'"
    else:
        path = Path(key)
        if not key.strip():
            raise RobotDescriptionError(f"robot {key!r}: the {what} name or file is empty; give a built-in {what} "
                                        f"(built-ins: {', '.join(builtins)}) or a TOML file", source=key)
        if path.is_dir():
            raise RobotDescriptionError(f"robot '{key}': is a directory; give a TOML file or a built-in {what} "
                                        f"({', '.join(builtins)})", source=key)
        if not os.path.lexists(path):
            raise RobotDescriptionError(f"robot '{key}': no such file, and not a built-in {what} "
                                        f"(built-ins: {', '.join(builtins)})", source=key)
        data, text = read_toml_file(path, RobotDescriptionError, f"{what} description")
        return data, str(path), text
    return parse_toml(text, source, RobotDescriptionError), source, text


# the pure Stewart-platform descriptions (dynamics.stewart_robot's own format and built-ins)
STEWART_BUILTIN = {"davliakos": "davliakos_stewart.toml", "davliakos_stewart": "davliakos_stewart.toml"}
STEWART_ONLY_SECTIONS = frozenset({"geometry", "platform", "leg"})
# seed 000's CMM/SCEE (dynamics.cmm's own format: two closed-chain 2-DOF systems)
CMM_BUILTIN = {"cmm": "cmm.toml"}
CMM_ONLY_SECTIONS = frozenset({"dh", "cylinder", "poses"})


def _not_a_planning_robot(key: str, data: dict | None, source: str) -> RobotDescriptionError | None:
    """The error for a pure Stewart-platform description (dynamics.stewart_robot's format, e.g. the
    seed 001 platform ``davliakos_stewart``) or seed 000's CMM (dynamics.cmm's format), which the
    commands cannot plan with: no serial joints, no stiffness model. None for anything else."""
    if key in STEWART_BUILTIN or (data is not None and "serial" not in data
                                  and STEWART_ONLY_SECTIONS <= set(data)):
        name = key if key in STEWART_BUILTIN else source
        return RobotDescriptionError(
            f"robot '{name}': a pure Stewart-platform description (dynamics/stewart_robot.py: the electrohydraulic "
            f"platform of seed 001, Tables 2-3, used by the closed-loop simulation's tests), not a planning robot: "
            f"plan, stiffness, simulate and check-robot need a hybrid robot description (serial joints, a Stewart "
            f"platform and its stiffness model; built-ins: {', '.join(BUILTIN)})", source=source)
    if key in CMM_BUILTIN or (data is not None and "serial" not in data and CMM_ONLY_SECTIONS <= set(data)):
        name = key if key in CMM_BUILTIN else source
        return RobotDescriptionError(
            f"robot '{name}': seed 000's water-hydraulic CMM/SCEE (dynamics/cmm/: two closed-chain 2-DOF joint "
            f"systems under joint-space control), not a planning robot: plan, stiffness, simulate and check-robot "
            f"need a hybrid robot description (serial joints, a Stewart platform and its stiffness model; "
            f"built-ins: {', '.join(BUILTIN)}); use 'stiffplan tune cmm' and 'stiffplan validate --only cmm'",
            source=source)
    return None


def load_robot(robot: str | Path = "iwr") -> RobotDescription:
    """Load a robot description: a built-in name (``iwr``) or a path to a TOML file. A pure
    Stewart-platform description (``davliakos_stewart``) is refused with what it is."""
    robot_arg = robot
    problem = _not_a_planning_robot(str(robot), None, str(robot))
    if problem is not None:
        raise problem
    data, source, text = read_description(robot, BUILTIN)
    problem = _not_a_planning_robot(str(robot), data, source)
    if problem is not None:
        raise problem
    robot = parse_robot(data, source)
    robot._source = source
    robot._origin = str(robot_arg)
    robot._sha256 = hashlib.sha256(text.encode()).hexdigest()
    return robot
