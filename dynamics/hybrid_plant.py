"""The IWR (a hybrid robot description) as a closed-loop simulation plant, and the reference of a
planned joint trajectory for it.

The robot description (dynamics.description) gives the Stewart geometry, the leg cylinders,
the supply and the valve rating; a second small file, ``<robot>_dynamics.toml`` (built in:
dynamics/robots/iwr_dynamics.toml), gives the platform's mass and inertia, the valve dynamics,
the seal friction and the pump flow, which only the simulation needs.

The serial carriage's joints are servo axes (``[servo]``, dynamics.servo_axis; the validation,
planner.validate, simulates them and adds their joint compliance to the tool error); the
platform's reference places the Stewart base frame X4 by the commanded joints, and gravity is
expressed in X4 for every sample (the IWR's base is tipped by a4).
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
from pydantic import Field, PrivateAttr, ValidationError

from dynamics.description import RobotDescription, RobotDescriptionError, _format_errors, read_description
from dynamics.hydraulics import Friction, HydraulicCylinder, ServoValve, Supply
from dynamics.hydraulics.supply import ATMOSPHERE_PA
from dynamics.kinematics import serial_fk_cols
from dynamics.mechanics.rigid_body import RigidBody, combine
from dynamics.mechanics.stewart_dynamics import GRAVITY, StewartModel
from dynamics.servo_axis import ServoAxis
from dynamics.description_base import DescriptionModel, NonNeg, Positive
from dynamics.simulate import Reference, StewartPlant, reference_from_legs
from dynamics.spatial import rpy_to_matrix
from dynamics.trajectory import Trajectory

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


_M = DescriptionModel  # strict, as every description file (dynamics.description_base)


class PlatformSpec(_M):
    mass_kg: Positive
    com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia_kg_m2: tuple[Positive, Positive, Positive]


class ValveDynamicsSpec(_M):
    spool_frequency_hz: Positive = 100.0
    spool_damping: Positive = 0.7
    null_leakage: Annotated[float, Field(ge=0, lt=1)] = 0.0
    rated_current_a: Positive = 0.010


class FrictionSpec(_M):
    viscous_n_s_m: NonNeg
    coulomb_n: NonNeg
    static_n: NonNeg
    stribeck_velocity_m_s: Positive = 0.01  # v_s, dynamics.hydraulics.Friction
    smoothing_velocity_m_s: Positive = 1.0e-3  # v_t, the tanh width of the regularised sign


class PumpSpec(_M):
    pump_flow_m3_s: Positive
    # the lowest supply pressure [Pa] at which the valves still meet their rating (a validation
    # failure below it); 0 = not checked
    min_supply_pressure_pa: NonNeg = 0.0


class ServoAxisSpec(_M):
    """A serial joint's drive (dynamics.servo_axis, Eq. 1): closed-loop bandwidth [Hz], damping,
    velocity / acceleration feedforward fractions, following-error window [m | rad]."""

    bandwidth_hz: Positive
    damping: Positive = 0.9
    velocity_feedforward: Annotated[float, Field(ge=0, le=2)] = 1.0
    acceleration_feedforward: Annotated[float, Field(ge=0, le=2)] = 0.0
    following_error_limit: Positive = 1.0e-3

    def axis(self) -> ServoAxis:
        return ServoAxis(bandwidth_hz=self.bandwidth_hz, damping=self.damping,
                         velocity_feedforward=self.velocity_feedforward,
                         acceleration_feedforward=self.acceleration_feedforward,
                         following_error_limit=self.following_error_limit)


class ValidationLimitsSpec(_M):
    """What fails a validation beyond the tool tolerances: valve saturation (|u| >= saturation_level
    for more than saturation_fraction of the samples)."""

    saturation_level: Annotated[float, Field(gt=0, le=1)] = 0.99
    saturation_fraction: Annotated[float, Field(ge=0, le=1)] = 0.01


class PlatformDynamics(_M):
    platform: PlatformSpec
    valve: ValveDynamicsSpec = ValveDynamicsSpec()
    friction: FrictionSpec
    supply: PumpSpec
    servo: dict[str, ServoAxisSpec] = {}  # by serial joint name; a joint without one follows exactly
    validation: ValidationLimitsSpec = ValidationLimitsSpec()
    _source: str = PrivateAttr(default="<dict>")  # the file or built-in name the data came from

    def servo_axes(self, joint_names: list[str] | tuple[str, ...]) -> tuple[ServoAxis | None, ...]:
        """The servo axis of each serial joint (None: no drive data, the joint follows exactly;
        entries for other names are not used, e.g. the IWR's data as another robot's fallback)."""
        return tuple(self.servo[n].axis() if n in self.servo else None for n in joint_names)

    @property
    def source(self) -> str:
        """Where these dynamics data came from (a file, a built-in name, or the fallback's reason)."""
        return self._source


BUILTIN_DYNAMICS = {"iwr": "iwr_dynamics.toml"}


def load_platform_dynamics(robot: str | Path = "iwr") -> PlatformDynamics:
    """Dynamics data for a robot: built-in name, a path to a ``*_dynamics.toml``, or a robot
    description path whose ``<stem>_dynamics.toml`` lies beside it (else the IWR's, stated in
    the validation report through ``source``)."""
    key = str(robot)
    if key in BUILTIN_DYNAMICS:
        data, source, _ = read_description(key, BUILTIN_DYNAMICS, "dynamics")
    else:
        p = Path(key)
        cand = p if p.name.endswith("_dynamics.toml") else p.with_name(p.stem + "_dynamics.toml")
        if cand.is_file():
            data, source, _ = read_description(cand, BUILTIN_DYNAMICS, "dynamics")
        else:
            data, _, _ = read_description("iwr", BUILTIN_DYNAMICS, "dynamics")
            source = f"built-in dynamics 'iwr' (no {cand.name} beside {p.name})"
    try:
        out = PlatformDynamics.model_validate(data)
    except ValidationError as err:
        raise RobotDescriptionError(_format_errors(source, err)) from None
    out._source = source
    return out


def iwr_plant(robot: RobotDescription, dyn: PlatformDynamics, payload: RigidBody | None = None,
              spool_dynamics: bool = True) -> StewartPlant:
    """Simulation plant of the robot's Stewart platform (legs, valves, supply from the description;
    body, valve dynamics, friction from ``dyn``; an optional payload fixed to the platform)."""
    st = robot.stewart
    ps = dyn.platform
    body = RigidBody(ps.mass_kg, np.asarray(ps.com_m), np.diag(ps.inertia_kg_m2))
    if payload is not None:
        body = combine(body, payload)
    tool = robot.tool
    model = StewartModel(a=st.a, b=st.b, body=body, tool=np.asarray(tool.origin, float))
    fr = dyn.friction
    cyl = HydraulicCylinder.from_description(st.leg, friction=Friction(
        viscous_n_s_m=fr.viscous_n_s_m, coulomb_n=fr.coulomb_n, static_n=fr.static_n,
        stribeck_velocity_m_s=fr.stribeck_velocity_m_s, smoothing_velocity_m_s=fr.smoothing_velocity_m_s))
    hv, vd = robot.hydraulics.valve, dyn.valve
    valve = ServoValve(rated_flow_m3_s=hv.rated_flow, rated_pressure_drop_pa=hv.rated_drop_per_notch,
                       spool_frequency_hz=vd.spool_frequency_hz, spool_damping=vd.spool_damping,
                       leakage=vd.null_leakage, rated_current_a=vd.rated_current_a)
    # ASSUMPTION: the description's pressures are gauge (tank 0 = an open tank at the standard
    # atmosphere), so cavitation is judged at p + 101.325 kPa against water's vapour pressure
    supply = Supply(robot.hydraulics.supply_pressure, robot.hydraulics.tank_pressure, datum_pa=ATMOSPHERE_PA)
    return StewartPlant(model=model, cylinder=cyl, valve=valve, supply=supply, length_min=st.leg.length_min,
                        tool_rotation=rpy_to_matrix(tool.rpy), spool_dynamics=spool_dynamics)


def base_poses(robot: RobotDescription, q_serial: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stewart base frame X4 in the global frame for each row of serial joints: R4 (K,3,3), p4 (K,3)
    (the serial forward kinematics, dynamics.kinematics.serial_fk_cols, over all rows at once)."""
    q = np.atleast_2d(np.asarray(q_serial, float))
    R9, p3 = serial_fk_cols(robot, q)
    return R9.T.reshape(-1, 3, 3), np.ascontiguousarray(p3.T)


def hybrid_reference(robot: RobotDescription, model: StewartModel, traj: Trajectory,
                     gravity: ArrayLike = (0.0, 0.0, -GRAVITY)) -> tuple[Reference, np.ndarray, np.ndarray]:
    """Reference of a planned trajectory for the Stewart platform: legs (the last six joints),
    their platform poses in X4, gravity in X4 per sample; also the base poses R4, p4."""
    n = robot.n_serial
    R4, p4 = base_poses(robot, traj.q[:, :n])
    g4 = np.einsum("kji,j->ki", R4, np.asarray(gravity, float))  # R4^T g
    ref = reference_from_legs(model, traj.t, traj.q[:, n:], traj.qd[:, n:], traj.qdd[:, n:], g4)
    return ref, R4, p4


def tool_poses(model: StewartModel, tool_rotation: np.ndarray, R4: np.ndarray, p4: np.ndarray, R: np.ndarray,
               p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool centre point in the global frame: positions (K, 3), rotations (K, 3, 3), from the base
    poses (R4, p4) and the platform poses (R, p) in X4."""
    pt4 = p + np.einsum("kij,j->ki", R, model.tool)
    pos = p4 + np.einsum("kij,kj->ki", R4, pt4)
    rot = R4 @ R @ np.asarray(tool_rotation, float)
    return pos, rot
