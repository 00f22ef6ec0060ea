"""Pure Stewart-platform robots (no serial carriage), e.g. seed 001's electrohydraulic platform:
a small pydantic description of their own (TOML, dynamics/robots/davliakos_stewart.toml) and the
simulation plant built from it. The hybrid robots (IWR) keep dynamics.description.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydantic import ValidationError

from dynamics.description import STEWART_BUILTIN, RobotDescriptionError, _format_errors, read_description
from dynamics.hydraulics import Friction, HydraulicCylinder, ServoValve, Supply
from dynamics.mechanics.rigid_body import RigidBody
from dynamics.mechanics.stewart_dynamics import GRAVITY, StewartModel
from dynamics.description_base import DescriptionModel, NonNeg, Positive
from dynamics.simulate import StewartPlant, Wall

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


_M = DescriptionModel  # strict, as every description file (dynamics.description_base)


class Geometry(_M):
    base_radius_m: Positive
    platform_radius_m: Positive
    base_pair_distance_m: NonNeg
    platform_pair_distance_m: NonNeg
    base_pair_centres_deg: tuple[float, float, float] = (0.0, 120.0, 240.0)
    platform_pair_centres_deg: tuple[float, float, float] = (60.0, 180.0, 300.0)
    base_joint_height_m: float = 0.0
    home_height_m: Positive


class Platform(_M):
    mass_kg: Positive
    inertia_kg_m2: tuple[Positive, Positive, Positive]
    com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Leg(_M):
    piston_area_m2: Positive
    rod_side_area_m2: Positive
    stroke_m: Positive
    length_min_m: Positive
    dead_volume_m3: tuple[Positive, Positive]
    hose_volume_m3: tuple[NonNeg, NonNeg] = (0.0, 0.0)
    bulk_modulus_fluid_pa: Positive
    bulk_modulus_hose_pa: Positive = math.inf
    leakage_m3_s_pa: NonNeg = 0.0


class FrictionSpec(_M):
    viscous_n_s_m: NonNeg
    coulomb_n: NonNeg
    static_n: NonNeg


class ValveSpec(_M):
    rated_flow_m3_s: Positive
    rated_pressure_drop_pa: Positive
    spool_dynamics: bool = True
    spool_frequency_hz: Positive = 100.0
    spool_damping: Positive = 0.7
    rated_current_a: Positive = 0.010


class SupplySpec(_M):
    pressure_pa: Positive
    tank_pressure_pa: NonNeg = 0.0


class StewartRobot(_M):
    name: str
    summary: str = ""
    geometry: Geometry
    platform: Platform
    leg: Leg
    friction: FrictionSpec
    valve: ValveSpec
    supply: SupplySpec

    def joints(self) -> tuple[np.ndarray, np.ndarray]:
        """Base joints a (6, 3) in the base frame and platform joints b (6, 3) in the platform
        frame (pairs of chord d around each pair centre, see the TOML)."""
        g = self.geometry

        def ring(r, d, centres):
            half = math.asin(min(1.0, d / (2.0 * r)))
            ang = []
            for c in np.radians(centres):
                ang += [c - half, c + half]
            ang = np.asarray(ang)
            return np.column_stack([r * np.cos(ang), r * np.sin(ang), np.zeros(6)])

        a = ring(g.base_radius_m, g.base_pair_distance_m, g.base_pair_centres_deg)
        a[:, 2] = g.base_joint_height_m
        b = ring(g.platform_radius_m, g.platform_pair_distance_m, g.platform_pair_centres_deg)
        # pair each base joint with the nearest platform joint of the neighbouring pair
        b = np.roll(b, 1, axis=0)
        return a, b

    def body(self) -> RigidBody:
        p = self.platform
        return RigidBody(p.mass_kg, np.asarray(p.com_m), np.diag(p.inertia_kg_m2))

    def model(self, body: RigidBody | None = None) -> StewartModel:
        a, b = self.joints()
        return StewartModel(a=a, b=b, body=self.body() if body is None else body, tool=np.zeros(3))

    def cylinder(self) -> HydraulicCylinder:
        lg, fr = self.leg, self.friction
        return HydraulicCylinder(
            piston_area_m2=lg.piston_area_m2, rod_side_area_m2=lg.rod_side_area_m2, stroke_m=lg.stroke_m,
            dead_volume_piston_m3=lg.dead_volume_m3[0], dead_volume_rod_m3=lg.dead_volume_m3[1],
            hose_volume_piston_m3=lg.hose_volume_m3[0], hose_volume_rod_m3=lg.hose_volume_m3[1],
            bulk_modulus_fluid_pa=lg.bulk_modulus_fluid_pa, bulk_modulus_hose_pa=lg.bulk_modulus_hose_pa,
            leakage_m3_s_pa=lg.leakage_m3_s_pa,
            friction=Friction(viscous_n_s_m=fr.viscous_n_s_m, coulomb_n=fr.coulomb_n, static_n=fr.static_n))

    def servo_valve(self) -> ServoValve:
        v = self.valve
        return ServoValve(rated_flow_m3_s=v.rated_flow_m3_s, rated_pressure_drop_pa=v.rated_pressure_drop_pa,
                          spool_frequency_hz=v.spool_frequency_hz, spool_damping=v.spool_damping,
                          rated_current_a=v.rated_current_a)

    def plant(self, body: RigidBody | None = None, wall: Wall | None = None) -> StewartPlant:
        return StewartPlant(model=self.model(body), cylinder=self.cylinder(), valve=self.servo_valve(),
                            supply=Supply(self.supply.pressure_pa, self.supply.tank_pressure_pa),
                            length_min=self.leg.length_min_m, spool_dynamics=self.valve.spool_dynamics, wall=wall)

    def legs_at(self, p: ArrayLike, R: ArrayLike | None = None) -> np.ndarray:
        """Leg lengths (6,) at the platform pose (R, p) (centre of mass position p)."""
        from dynamics.stewart import inverse_kinematics
        a, b = self.joints()
        return inverse_kinematics(a, b, np.eye(3) if R is None else R, np.asarray(p, float))[0]

    @property
    def gravity(self) -> np.ndarray:
        return np.array([0.0, 0.0, -GRAVITY])


BUILTIN = STEWART_BUILTIN


def load_stewart_robot(robot: str | Path = "davliakos") -> StewartRobot:
    """Load a pure Stewart robot: built-in name or TOML path (errors name file, field, value)."""
    data, source, _ = read_description(robot, BUILTIN, "Stewart robot")
    try:
        return StewartRobot.model_validate(data)
    except ValidationError as err:
        raise RobotDescriptionError(_format_errors(source, err)) from None
