"""Validation of a planned trajectory in the closed-loop hydraulic simulation (issue 8, item 7).

``validate_trajectory(robot, trajectory, settings)`` runs the six valve + cylinder legs of the
Stewart platform under the chosen controller (dynamics.control) and disturbance
(dynamics.disturbances) along the trajectory, and reports:
- per-leg tracking error (reference minus simulated leg length);
- tool pose error: the simulated platform pose (rigid, with the legs' oil-column compliance
  simulated dynamically) through the tool mount and the serial carriage, against the planned
  tool pose, PLUS the quasi-static deflection C w of the structure that the simulation keeps
  rigid: the Stewart feet and the serial joints of the stiffness model (stiffness.model, thesis
  Eq. 30-35 and 51-55, the hydraulic part of each leg's compliance removed since the simulation
  has it). The serial joints are servo axes (dynamics.servo_axis, their drive data from the
  ``[servo]`` section of ``<robot>_dynamics.toml``): the actual tool pose is the FK of the
  simulated serial joints and the simulated platform, plus the deflection; the planned tool pose
  is the trajectory file's x..yaw columns (``planned_tool``) or the FK of the commanded joints;
- the time fraction the valve commands are saturated, min / max chamber pressure, cavitation
  (a pressure below the vapour pressure), the supply flow demand against the pump flow, and the
  supply pressure the pump can hold (``supply_pressure_held``);
- pass / fail, each failure with the time it first occurs (:class:`Failure`): the tool error
  against the tolerances, by default (thesis section 1) 0.01 mm path tracking when machining
  (``disturbance="milling"``), 0.1 mm for handling (no cutting force) on the path, and 0.1 mm on
  the approach and retreat moves; a serial joint's following error beyond its drive's window;
  a leg on its end stop (outside [length_min, length_max]); valve commands at |u| >= 0.99 for
  more than 1 % of the samples (``[validation]`` of the dynamics file); the supply flow over the
  pump's (no accumulator is modelled: any sample); the supply pressure below
  ``min_supply_pressure_pa``; cavitation; a simulation that did not complete.

Before anything is simulated the input trajectory is checked as the planner's verify stage
checks its own (planner.verify: monotonic time, joint ranges and leg strokes, velocity,
acceleration and jerk by finite differences, at rest before and after) and its velocities
against the central differences of its positions (:func:`check_input_trajectory`); a trajectory
that fails is refused (``LimitViolation``, exit status 2), naming the sample, time and joint.
With ``disturbance="milling"`` the cutter is in the work from the first to the last path sample
(none on the approach and retreat moves); it enters at full engagement (a step).
This lives in planner/ because the compliance needs stiffness/ (dynamics/ must not import it).
"""
from __future__ import annotations

import dataclasses
import json
import math
import pickle
from pathlib import Path
from dataclasses import dataclass, field
from collections.abc import Callable
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from dynamics.batch import Batched
from dynamics.control.registry import UnknownControllerError, controller_names, make_controller, uses_identified_model
from dynamics.description import RobotDescription
from dynamics.disturbances import MeasurementNoise, MillingForce, ToolLoad, tool_force_numeric
from dynamics.errors import InputError, LimitViolation
from dynamics.hydraulics.supply import CavitationReport, cavitation
from dynamics.oscillation import STICK_SLIP_MIN_AMPLITUDE_M, Oscillation, sustained_oscillation
from dynamics.hybrid_plant import base_poses, hybrid_reference, iwr_plant, load_platform_dynamics, tool_poses
from dynamics.mechanics.rigid_body import RigidBody
from dynamics.mechanics.stewart_dynamics import GRAVITY
from dynamics.simulate import (SimResult, SimSettings, StatePacking, StewartPlant, compiled_closed_loop,
                               compiled_plant_step, reference_from_legs, simulate)
from dynamics.servo_axis import simulate_servo_axes
from dynamics.spatial import rot_cols
from dynamics.trajectory import MotionLimits, SegmentKind, ToolPoseSamples, Trajectory
from planner.verify import VerificationResult, verify_trajectory
from stiffness.foot import foot_constants
from stiffness.expressions import stiffness_expressions

if TYPE_CHECKING:
    from dynamics.identification.leg_friction import FrictionIdentification, IdentifiedFriction

DISTURBANCES = ("none", "milling")


def check_simulation_options(controller: str, disturbance: str, prefix: str = "") -> None:
    """The controller and disturbance of a simulation job are known names; raises InputError
    naming the field (``prefix`` + name: ``--controller`` on the command line) and the allowed
    values (the CLI and the API before queueing, the task before running)."""
    if controller not in controller_names():
        raise UnknownControllerError(f"{prefix}controller: {controller!r} is not a controller; allowed: "
                                     f"{', '.join(controller_names())}", field=f"{prefix}controller")
    if disturbance not in DISTURBANCES:
        raise InputError(f"{prefix}disturbance: {disturbance!r} is not a disturbance; allowed: "
                         f"{', '.join(DISTURBANCES)}", field=f"{prefix}disturbance")


@dataclass(frozen=True)
class Failure:
    """One reason a validation failed: kind ('tool-path', 'tool-move', 'following-error',
    'end-stop', 'valve-saturation', 'pump-flow', 'supply-pressure', 'cavitation', 'simulation'),
    time_s [s] of its first occurrence, the text, and the worst value against its limit (SI)."""

    kind: str
    time_s: float
    message: str
    value: float = math.nan
    limit: float = math.nan

    def to_dict(self) -> dict:
        return {"kind": self.kind, "time_s": self.time_s, "message": self.message, "value": self.value,
                "limit": self.limit}


@dataclass(frozen=True)
class CompensationSummary:
    """The deflection compensation a plan was made with (filled by the planner's compensation):
    the load model, the largest and mean tool offset [m], the largest rotation offset [rad] and
    the iterations it took."""

    model: str
    max_offset_m: float
    mean_offset_m: float
    max_rotation_offset_rad: float = 0.0
    iterations: int = 0

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_offsets(cls, model: str, offsets: np.ndarray, iterations: int = 0) -> CompensationSummary:
        """From per-sample (or per-waypoint) offsets (N, 6): position [m] and rotation vector [rad]."""
        off = np.asarray(offsets, float).reshape(-1, 6)
        off = off[np.all(np.isfinite(off), axis=1)]
        if not len(off):
            return cls(model, 0.0, 0.0, 0.0, iterations)
        dp, dr = np.linalg.norm(off[:, :3], axis=1), np.linalg.norm(off[:, 3:], axis=1)
        return cls(model, float(dp.max()), float(dp.mean()), float(dr.max()), int(iterations))


@dataclass(frozen=True)
class ValidationSettings:
    """How to validate. controller: a name of dynamics.control.registry; disturbance: "none" or
    "milling" (publication I's cutter, ``milling``); constant tool force/moment in the tool frame
    [N, N m]; measurement noise; tolerances [m] (None = the thesis defaults, see module doc);
    compliance: add the feet and serial joint deflection; simulation settings; ff_source/ff_gain
    for "+ff" controllers; payload: a rigid body fixed to the platform (in X5)."""

    controller: str = "phase-lag"
    disturbance: str = "none"
    milling: MillingForce = field(default_factory=MillingForce)
    tool_force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tool_moment_n_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    tolerance_path_m: float | None = None
    tolerance_move_m: float = 1.0e-4
    compliance: bool = True
    sim: SimSettings = field(default_factory=SimSettings)
    ff_source: str = "model"
    ff_gain: float = 1.0
    payload: RigidBody | None = None
    check_input: bool = True  # refuse a trajectory that breaks a limit (check_input_trajectory)
    servo: bool = True  # simulate the serial joints as servo axes (else they follow exactly)
    compensation: CompensationSummary | None = None  # recorded in the report

    @property
    def machining(self) -> bool:
        return self.disturbance == "milling"

    @property
    def path_tolerance(self) -> float:
        if self.tolerance_path_m is not None:
            return self.tolerance_path_m
        return 1.0e-5 if self.machining else 1.0e-4

    def load(self, window: tuple[float, float] | None = None) -> ToolLoad:
        """The tool load; the milling force acts only within ``window`` [s] (the path segment)."""
        if self.disturbance not in DISTURBANCES:
            raise InputError(f"--disturbance: {self.disturbance!r} is not a disturbance; allowed: "
                             f"{', '.join(DISTURBANCES)}", source="--disturbance")
        return ToolLoad(milling=self.milling if self.machining else None, force_n=tuple(self.tool_force_n),
                        moment_n_m=tuple(self.tool_moment_n_m), milling_window_s=window)


@dataclass(frozen=True, eq=False)
class ValidationReport:
    """Result of ``validate_trajectory`` (SI units). Arrays are per control sample."""

    passed: bool
    message: str
    controller: str
    disturbance: str
    max_leg_error_m: float
    max_leg_error_per_leg_m: np.ndarray
    max_tool_error_m: float
    max_tool_error_path_m: float
    max_tool_error_move_m: float
    max_tool_orientation_error_rad: float
    tolerance_path_m: float
    tolerance_move_m: float
    valve_saturation_fraction: float
    p_min_pa: float
    p_max_pa: float
    cavitation: bool
    peak_flow_m3_s: float
    pump_flow_m3_s: float
    flow_over_pump_fraction: float
    real_time_factor: float
    wall_time_s: float
    sim: SimResult
    t: np.ndarray
    tool_error: np.ndarray  # (K, 3) [m]
    tool_error_rigid: np.ndarray  # (K, 3) [m] without the structural deflection
    on_path: np.ndarray  # (K,) bool
    supply_flow: np.ndarray  # (K,) [m^3/s]
    dynamics_source: str
    compensation_offset_max_m: float = 0.0  # largest position offset of the command from the target (plan --compensate)
    cavitation_report: CavitationReport | None = None  # on every integration step, absolute pressure
    stick_slip: Oscillation = Oscillation(False)  # a sustained ripple of the leg errors
    warnings: tuple[str, ...] = ()
    failures: tuple[Failure, ...] = ()
    input_check: str = "not checked"
    tool_reference: str = "FK of the commanded joints"
    serial_names: tuple[str, ...] = ()
    servo_error: np.ndarray | None = None  # (K, n) following error of the serial joints [m | rad]
    max_servo_error: np.ndarray | None = None  # (n,)
    servo_axes: tuple = ()  # dynamics.servo_axis.ServoAxis or None per serial joint
    supply_pressure_held: np.ndarray | None = None  # (K,) [Pa] what the pump holds
    min_supply_pressure_pa: float = math.nan
    end_stop_contact: bool = False
    compensation: CompensationSummary | None = None

    def to_dict(self) -> dict:
        return {"passed": self.passed, "message": self.message,
                "failures": [f.to_dict() for f in self.failures], "controller": self.controller,
                "disturbance": self.disturbance, "max_leg_error_m": self.max_leg_error_m,
                "max_leg_error_per_leg_m": self.max_leg_error_per_leg_m.tolist(),
                "max_tool_error_m": self.max_tool_error_m, "max_tool_error_path_m": self.max_tool_error_path_m,
                "max_tool_error_move_m": self.max_tool_error_move_m,
                "max_tool_orientation_error_rad": self.max_tool_orientation_error_rad,
                "tolerance_path_m": self.tolerance_path_m, "tolerance_move_m": self.tolerance_move_m,
                "valve_saturation_fraction": self.valve_saturation_fraction, "p_min_pa": self.p_min_pa,
                "p_max_pa": self.p_max_pa, "cavitation": self.cavitation, "peak_flow_m3_s": self.peak_flow_m3_s,
                "pump_flow_m3_s": self.pump_flow_m3_s, "flow_over_pump_fraction": self.flow_over_pump_fraction,
                "real_time_factor": self.real_time_factor, "wall_time_s": self.wall_time_s,
                "simulated_s": float(self.t[-1] - self.t[0]) if len(self.t) else 0.0,
                "dynamics_source": self.dynamics_source,
                "compensation_offset_max_m": self.compensation_offset_max_m, "sim_success": self.sim.success,
                "sim_message": self.sim.message,
                "integration": self.sim.settings.to_dict() if self.sim.settings is not None else None,
                "cavitation_time_s": self.cavitation_report.first_time_s if self.cavitation_report else None,
                "p_min_step_abs_pa": self.cavitation_report.p_min_abs_pa if self.cavitation_report else None,
                "vapour_pressure_pa": self.cavitation_report.threshold_abs_pa if self.cavitation_report else None,
                "stick_slip": _stick_slip_dict(self.stick_slip), "warnings": list(self.warnings),
                "input_check": self.input_check, "tool_reference": self.tool_reference,
                "max_servo_error": {nm: float(v) for nm, v in zip(self.serial_names, self.max_servo_error)}
                if self.max_servo_error is not None else {},
                "servo_axes": {nm: (dataclasses.asdict(a) if a is not None else None)
                               for nm, a in zip(self.serial_names, self.servo_axes)},
                "min_supply_pressure_held_pa": float(self.supply_pressure_held.min())
                if self.supply_pressure_held is not None and len(self.supply_pressure_held) else math.nan,
                "min_supply_pressure_pa": self.min_supply_pressure_pa,
                "end_stop_contact": self.end_stop_contact,
                "compensation": self.compensation.to_dict() if self.compensation is not None else None}


def _stick_slip_dict(osc: Oscillation) -> dict:
    """The leg-error oscillation for the JSON: leg 1..6 (None without one), frequency [Hz],
    amplitude [m], start and end [s]."""
    d = osc.to_dict()
    ch = d.pop("channel")
    d["leg"] = None if ch is None else ch + 1
    d["amplitude_m"] = d.pop("amplitude")
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def structural_compliance_function(robot: RobotDescription) -> Batched:
    """Batched C(q, p_tool, R_tool) (N, 6, 6): compliance at the TCP (global axes) of the feet and
    the serial joints only (stiffness.model without the legs' hydraulic compliance 1/k_hy):
    C = R (J_x^T diag(1/c_ft) J_x)^-1 R^T + J_s D^-1 J_s^T  (thesis Eq. 44-46, 51-55)."""
    fc = foot_constants(robot.stewart.foot.bearing_house, robot.stewart.foot.ujoint)
    q = ca.SX.sym("q", robot.n_serial)
    pt = ca.SX.sym("p", 3)
    Rv = ca.SX.sym("R", 9)
    ex = stiffness_expressions(robot, fc, q, pt, ca.reshape(Rv, 3, 3))
    c_feet = ex.c_leg - 1.0 / ex.k_hy
    K4 = ex.Jx.T @ ca.diag(1.0 / c_feet) @ ex.Jx
    Rb = ca.diagcat(ex.ik.R4, ex.ik.R4)
    C_stw = Rb @ ca.solve(K4, ca.DM.eye(6)) @ Rb.T
    Js = ex.J_joint
    C = C_stw + Js @ ca.diag(1.0 / ex.k_joint) @ Js.T
    return Batched(ca.Function("structural_compliance", [q, pt, Rv], [0.5 * (C + C.T)]))


def _rotvec(Rm: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    return Rotation.from_matrix(Rm).as_rotvec()


def supply_flow(plant: StewartPlant, res: SimResult, supply_pa: float | np.ndarray | None = None) -> np.ndarray:
    """(K,) [m^3/s] the flow the valves draw from the supply (orifice law of each supply edge,
    regularised as in dynamics.hydraulics.valve) at the supply pressure ``supply_pa`` (default
    the plant's; an array: per sample)."""
    sp = StatePacking(plant)
    v = plant.valve
    s = res.x[:, sp.s] if sp.spool else res.u
    lap, leak = v.underlap - v.overlap, 0.5 * v.leakage
    pos = np.maximum(s + lap, 0.0) + leak
    neg = np.maximum(-s + lap, 0.0) + leak
    r = v.regularisation_pa

    def ss(dp):
        return dp / (dp * dp + r * r) ** 0.25

    ps = plant.supply.pressure_pa if supply_pa is None else np.asarray(supply_pa, float).reshape(-1, 1)
    q = v.kv * (pos * ss(ps - res.p1) + neg * ss(ps - res.p2))
    return np.sum(q, axis=1)


VELOCITY_REL_TOL = 1e-3  # ASSUMPTION: of each joint's velocity limit, for another differentiation scheme
POSITION_ROUNDING = 1e-10  # [m | rad] the CSV's position rounding (planner.output.csv_decimals)


def velocity_consistency(trajectory: Trajectory, limits: MotionLimits) -> tuple[int, int, float, float, float]:
    """Largest disagreement of the velocities with the central differences of the positions,
    (q_{k+1} - q_{k-1}) / (2 dt) at the interior samples, against its tolerance per joint:
    dt^2 / 6 j_max (the central difference's truncation error for a jerk within its limit)
    + rounding / dt (the positions' rounding) + 1e-3 v_max (VELOCITY_REL_TOL).
    Returns (sample, joint, velocity column, finite difference, tolerance) of the worst ratio
    (sample -1 when there are fewer than 3 samples)."""
    q, qd, dt = trajectory.q, trajectory.qd, trajectory.dt
    if len(q) < 3:
        return -1, 0, 0.0, 0.0, math.inf
    fd = (q[2:] - q[:-2]) / (2.0 * dt)
    jerk = np.where(np.isfinite(limits.jerk), limits.jerk, 0.0)
    vel = np.where(np.isfinite(limits.velocity), limits.velocity, 0.0)
    tol = dt * dt / 6.0 * jerk + POSITION_ROUNDING / dt + VELOCITY_REL_TOL * vel
    ratio = np.abs(qd[1:-1] - fd) / tol
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return int(k) + 1, int(j), float(qd[k + 1, j]), float(fd[k, j]), float(tol[j])


def check_input_trajectory(robot: RobotDescription, trajectory: Trajectory, velocity_columns: bool = True,
                           line_of: Callable[[int], int] | None = None, quantum: float = 0.0) -> VerificationResult:
    """Check a trajectory before it is simulated, as the planner's verify stage checks its own
    (planner.verify.verify_trajectory: joint ranges and leg strokes, velocity, acceleration and
    jerk by finite differences, at rest before the first and after the last sample; the times
    are uniform and increasing by construction of the Trajectory), and, with
    ``velocity_columns``, the velocities against the positions (:func:`velocity_consistency`).
    ``quantum``: the positions' rounding step in a file (planner.verify). Raises LimitViolation
    naming the sample, time, joint (and file line, with ``line_of``)."""
    limits = robot.limits()
    if not np.all(np.diff(trajectory.t) > 0):
        k = int(np.argmax(~(np.diff(trajectory.t) > 0)))
        raise LimitViolation(f"input trajectory refused: time does not increase at sample {k + 1} "
                             f"(t = {float(trajectory.t[k + 1]):.6g} s after {float(trajectory.t[k]):.6g} s)")
    res = verify_trajectory(trajectory, limits, kinds=("position", "velocity", "acceleration", "jerk"),
                            quantum=quantum)

    def refuse(message: str, sample: int, joint: str) -> LimitViolation:
        err = LimitViolation(message)
        err.field, err.line = joint, (line_of(sample) if line_of is not None else None)  # for the JSON error body
        return err

    where = ""
    if not res.success:
        first = res.violations[0] if res.violations else None
        if line_of is not None and first is not None:
            where = f" (first at file line {line_of(first.index)})"
        raise refuse(f"input trajectory refused{where}: {res.message}", first.index if first else 0,
                     first.joint if first else None)
    if velocity_columns:
        k, j, v, fd, tol = velocity_consistency(trajectory, limits)
        if k >= 0 and abs(v - fd) > tol:
            where = f", file line {line_of(k)}" if line_of is not None else ""
            raise refuse(
                f"input trajectory refused: the velocity of {limits.names[j]} at sample {k}{where} "
                f"(t = {float(trajectory.t[k]):.4f} s) is {v:.6g}, the central difference of the positions "
                f"{fd:.6g} (differ by {abs(v - fd):.3g} > {tol:.3g}): the velocity columns do not belong "
                "to the positions", k, limits.names[j])
    return res


def supply_pressure_held(plant: StewartPlant, res: SimResult, pump_flow: float, iterations: int = 40) -> np.ndarray:
    """(K,) [Pa] the supply pressure a pump of ``pump_flow`` [m^3/s] holds: the constant supply
    pressure p_s while the valves' demand at p_s stays within the pump's flow, else the pressure
    p < p_s at which the demand (the orifice law of every supply edge at the simulated spool
    openings and chamber pressures, as :func:`supply_flow`) equals the pump flow (bisection).
    A post-hoc estimate: the simulation itself keeps p_s (seed 001: a constant-pressure source)."""
    ps = plant.supply.pressure_pa
    held = np.full(len(res.t), ps)
    demand = supply_flow(plant, res)
    over = demand > pump_flow
    if not over.any():
        return held
    lo = np.full(int(over.sum()), plant.supply.tank_pressure_pa)
    hi = np.full(lo.shape, ps)
    sub = _SubResult(res, over)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        q = supply_flow(plant, sub, mid)
        hi = np.where(q > pump_flow, mid, hi)
        lo = np.where(q > pump_flow, lo, mid)
    held[over] = 0.5 * (lo + hi)
    return held


@dataclass(frozen=True, eq=False)
class _SubResult:
    """The samples ``mask`` of a SimResult, with the fields supply_flow reads."""

    full: SimResult
    mask: np.ndarray

    def __getattr__(self, name):
        return getattr(self.full, name)[self.mask]


def _first_time(t: np.ndarray, mask: np.ndarray) -> float:
    return float(t[int(np.argmax(mask))]) if mask.any() else math.nan


def simulation_functions(robot: RobotDescription,
                         settings: ValidationSettings = ValidationSettings()) -> tuple[ca.Function, ...]:
    """The Functions a validation of ``robot`` with ``settings`` asks the function seam for (what
    ``stiffplan cache build`` compiles for the simulation), for the plant without a tool load:
    the closed loop's block of periods (dynamics.simulate.compiled_closed_loop) of
    ``settings.controller`` when it offers its gains as an input (its Function then does not
    depend on the trajectory: the controller is built here at mid-stroke only for its law's
    structure), and the plant step (dynamics.simulate.compiled_plant_step) that serves the
    controllers which do not. A milling load's Functions carry the trajectory's path window, so
    they are not prepared here (they run on the virtual machine)."""
    plant = iwr_plant(robot, load_platform_dynamics(robot.origin), payload=settings.payload)
    out = [compiled_plant_step(plant, ToolLoad(), settings.sim)]
    if uses_identified_model(settings.controller):  # its law carries the network identified per trajectory
        return tuple(out)
    ctx = plant.context(settings.sim.period)
    leg = robot.stewart.leg
    mid = np.full((1, 6), 0.5 * (leg.length_min + leg.length_max))
    ref0 = reference_from_legs(plant.model, [0.0], mid, np.zeros((1, 6)), np.zeros((1, 6)),
                               (0.0, 0.0, -GRAVITY)).packed()[:, 0]
    ctrl = make_controller(settings.controller, ctx, ref0, load_model=ToolLoad(), ff_source=settings.ff_source,
                           ff_gain=settings.ff_gain)
    sim = settings.sim
    if ctrl.gain_vector(ctx) is not None and sim.integrator == "trapezoid" and sim.jacobian == "period" and not sim.jit:
        out.append(compiled_closed_loop(plant, ctx, ctrl, ToolLoad(), settings.sim, settings.sim.chunk))
    return tuple(out)


_IDENTIFIED: dict[tuple, FrictionIdentification] = {}  # per process: the same plant and pose identify once


def leg_friction_identification(plant: StewartPlant, legs0: np.ndarray, g: np.ndarray) -> FrictionIdentification:
    """The legs' seal friction identified by the thesis's chapter 4 network on a seeded simulated
    experiment of ``plant`` at the legs ``legs0`` (6,) [m] under the gravity ``g`` (3,)
    (dynamics.identification.leg_friction, seed 0); kept per process for the same plant and pose."""
    from dynamics.identification.leg_friction import identify_leg_friction
    legs0, g = np.asarray(legs0, float), np.asarray(g, float)
    m = plant.model
    key = (pickle.dumps((plant.cylinder, plant.valve, plant.supply, plant.length_min, plant.spool_dynamics,
                         np.asarray(m.a), np.asarray(m.b), m.body, np.asarray(m.tool), legs0, g)),)
    if key not in _IDENTIFIED:
        if len(_IDENTIFIED) >= 4:
            _IDENTIFIED.clear()
        _IDENTIFIED[key] = identify_leg_friction(plant, legs0, g, seed=0)
    return _IDENTIFIED[key]


def identified_friction(plant: StewartPlant, legs0: np.ndarray, g: np.ndarray) -> IdentifiedFriction:
    """The ``+nn`` controllers' unknown-dynamics term (``leg_friction_identification``)."""
    from dynamics.identification.leg_friction import IdentifiedFriction
    return IdentifiedFriction.of(leg_friction_identification(plant, legs0, g))


def validate_trajectory(robot: RobotDescription, trajectory: Trajectory,
                        settings: ValidationSettings = ValidationSettings(),
                        progress: Callable[[int, int], None] | None = None,
                        planned_tool: ToolPoseSamples | None = None, velocity_columns: bool = True,
                        line_of: Callable[[int], int] | None = None, quantum: float = 0.0,
                        target_offset: np.ndarray | None = None) -> ValidationReport:
    """Simulate ``trajectory`` (full joint vector: serial joints then six legs) on ``robot`` in
    closed loop and report tracking, tool error, valve and pressure figures (module doc).
    ``planned_tool``: the planned tool poses per sample (a trajectory file's x..yaw columns or
    the plan's FK; default: the FK of the commanded joints). ``velocity_columns``, ``line_of``
    and ``quantum`` as in :func:`check_input_trajectory`.

    ``target_offset`` (K_traj, 6) [m, rad, global axes]: the intended tool pose of each trajectory
    sample is its planned (commanded) pose plus this offset (a deflection-compensated plan commands the
    path minus the predicted deflection, planner.compensation.sample_offsets); None: zero."""
    n = robot.n_serial
    if trajectory.q.shape[1] != n + 6:
        raise InputError(f"trajectory has {trajectory.q.shape[1]} joints, robot '{robot.name}' needs {n + 6}")
    if abs(trajectory.dt - settings.sim.period) > 1e-9:
        settings = dataclasses.replace(settings, sim=dataclasses.replace(settings.sim, period=trajectory.dt))
    if not 1e-4 <= settings.sim.period <= 0.1:
        raise InputError(f"trajectory sampled at {trajectory.dt * 1e3:g} ms: the control period must be "
                         "0.1..100 ms")
    if planned_tool is not None and planned_tool.n != trajectory.n_samples:
        raise InputError(f"planned tool poses: {planned_tool.n} samples, the trajectory has {trajectory.n_samples}")
    checked = (check_input_trajectory(robot, trajectory, velocity_columns, line_of, quantum).message
               if settings.check_input else "not checked")
    dyn = load_platform_dynamics(robot.origin)
    plant = iwr_plant(robot, dyn, payload=settings.payload)
    on_all = trajectory.is_kind(SegmentKind.PATH)
    # the cutter is in the work on the path segments only (from the first to the last path sample)
    # (widened by 1e-6 of a period: the samples at the window's ends are taken as res.t = ref.t + T,
    # which rounding may put a hair outside, leaving the first path sample without its force)
    eps = 1e-6 * trajectory.dt
    window = ((float(trajectory.t[on_all][0]) - eps, float(trajectory.t[on_all][-1]) + eps) if on_all.any()
              else None)
    load = settings.load(window)
    ref, R4, p4 = hybrid_reference(robot, plant.model, trajectory)
    ctx = plant.context(settings.sim.period)
    unknown = identified_friction(plant, ref.l[0], ref.g[0]) if uses_identified_model(settings.controller) else None
    ctrl = make_controller(settings.controller, ctx, ref.packed()[:, 0], load_model=load,
                           ff_source=settings.ff_source, ff_gain=settings.ff_gain, unknown_force=unknown)
    res = simulate(plant, ctrl, ref, load=load, noise=settings.noise, settings=settings.sim, progress=progress)
    K = len(res.t)
    idx = np.minimum(np.arange(1, K + 1), ref.n - 1)  # reference sample at the end of each period
    # the serial joints as servo axes (dynamics.servo_axis Eq. 1); the base frame X4 they place
    names = tuple(robot.joint_names)
    axes = dyn.servo_axes(names) if settings.servo else (None,) * n
    q_serial = trajectory.q[:, :n].copy()
    if any(a is not None for a in axes):
        js = [j for j, a in enumerate(axes) if a is not None]
        sv = simulate_servo_axes(tuple(axes[j] for j in js), trajectory.dt, trajectory.q[:, js],
                                 trajectory.qd[:, js], trajectory.qdd[:, js])
        q_serial[:, js] = sv.q
    servo_err = trajectory.q[idx, :n] - q_serial[idx]
    R4a, p4a = base_poses(robot, q_serial[idx]) if K else (R4[idx], p4[idx])
    pos_s, rot_s = tool_poses(plant.model, plant.tool_rotation, R4a, p4a, res.R, res.p)
    if planned_tool is not None:
        pos_r, rot_r = planned_tool.positions[idx], planned_tool.rotations[idx]
        tool_ref = "the trajectory's planned tool poses (x..yaw columns)"
    else:
        pos_r, rot_r = tool_poses(plant.model, plant.tool_rotation, R4[idx], p4[idx], ref.R[idx], ref.p[idx])
        tool_ref = "FK of the commanded joints"
    e_rigid = pos_s - pos_r
    e_rot = _rotvec(np.swapaxes(rot_r, 1, 2) @ rot_s) if K else np.zeros((0, 3))
    e_rot = np.einsum("kij,kj->ki", rot_r, e_rot) if K else e_rot  # in global axes
    e = e_rigid.copy()
    if settings.compliance and not load.is_zero and K:
        # tool wrench in global axes at the TCP, per sample
        f_tool = tool_force_numeric(load, res.t)
        m_tool = np.tile(np.asarray(load.moment_n_m, float), (K, 1))
        w = np.hstack([np.einsum("kij,kj->ki", rot_s, f_tool), np.einsum("kij,kj->ki", rot_s, m_tool)])
        # compliance at decimated samples (it varies slowly), interpolated
        step = max(1, int(round(0.05 / settings.sim.period)))
        ks = np.unique(np.concatenate([np.arange(0, K, step), [K - 1]]))
        Cf = structural_compliance_function(robot)
        Cs = Cf(q_serial[idx[ks]], pos_r[ks], rot_cols(rot_r[ks]))[0]
        C = np.empty((K, 6, 6))
        for a in range(6):
            for b in range(6):
                C[:, a, b] = np.interp(np.arange(K), ks, Cs[:, a, b])
        d = np.einsum("kij,kj->ki", C, w)
        e = e + d[:, :3]
        e_rot = e_rot + d[:, 3:]
    off_max = 0.0
    if target_offset is not None and K:
        off = np.asarray(target_offset, float)[idx]
        e = e - off[:, :3]
        e_rot = e_rot - off[:, 3:]
        off_max = float(np.linalg.norm(off[:, :3], axis=1).max())
    on_path = trajectory.is_kind(SegmentKind.PATH)[idx] if K else np.zeros(0, bool)
    en = np.linalg.norm(e, axis=1)
    tol_p, tol_m = settings.path_tolerance, settings.tolerance_move_m
    max_path = float(en[on_path].max()) if on_path.any() else 0.0
    max_move = float(en[~on_path].max()) if (~on_path).any() else 0.0
    leg_err = res.leg_error
    p_all = np.concatenate([res.p1, res.p2], axis=1)
    flow = supply_flow(plant, res) if K else np.zeros(0)
    pump = dyn.supply.pump_flow_m3_s
    # cavitation on the lowest pressure of every integration step, absolute (dynamics.hydraulics.supply)
    cav_rep = cavitation(plant.supply, res.t, res.p_step_min if res.p_step_min is not None else p_all)
    cav = cav_rep.occurred
    osc = sustained_oscillation(res.t, leg_err, STICK_SLIP_MIN_AMPLITUDE_M) if K else Oscillation(False)
    warnings = ()
    if osc.occurred:
        warnings = (f"sustained stick-slip oscillation of leg {osc.channel + 1}: {osc.frequency_hz:.0f} Hz, amplitude "
                    f"{osc.amplitude * 1e6:.1f} um, t = {osc.start_s:.2f} .. {osc.end_s:.2f} s",)
    held = supply_pressure_held(plant, res, pump) if K else np.zeros(0)
    p_min_supply = dyn.supply.min_supply_pressure_pa
    sat_level, sat_frac = dyn.validation.saturation_level, dyn.validation.saturation_fraction
    saturated = np.any(np.abs(res.u) >= sat_level, axis=1) if K else np.zeros(0, bool)
    leg = robot.stewart.leg
    stop = (res.legs < leg.length_min) | (res.legs > leg.length_max) if K else np.zeros((0, 6), bool)
    t = res.t
    fails: list[Failure] = []
    if not res.success:
        fails.append(Failure("simulation", float(t[-1]) if K else 0.0, res.message))
    for mask_on, tol, kind, where in ((on_path, tol_p, "tool-path", "on the path"),
                                      (~on_path, tol_m, "tool-move", "off the path")):
        bad = mask_on & (en > tol)
        if bad.any():
            worst = float(en[mask_on].max())
            kw = int(np.flatnonzero(mask_on)[np.argmax(en[mask_on])])
            fails.append(Failure(kind, _first_time(t, bad), f"tool error {where} {worst * 1e3:.4f} mm > "
                                 f"{tol * 1e3:g} mm (first beyond at t = {_first_time(t, bad):.3f} s, worst at "
                                 f"t = {float(t[kw]):.3f} s)", worst, tol))
    for j, a in enumerate(axes):
        if a is None or not K:
            continue
        bad = np.abs(servo_err[:, j]) > a.following_error_limit
        if bad.any():
            unit = "mm" if robot.serial.joints[j].type == "prismatic" else "mrad"
            worst = float(np.abs(servo_err[:, j]).max())
            fails.append(Failure("following-error", _first_time(t, bad),
                                 f"following error of {names[j]} {worst * 1e3:.4f} {unit} > its drive's window "
                                 f"{a.following_error_limit * 1e3:g} {unit} (from t = {_first_time(t, bad):.3f} s)",
                                 worst, a.following_error_limit))
    if stop.any():
        k0 = int(np.argmax(stop.any(axis=1)))
        legs_hit = [f"leg{i + 1}" for i in np.flatnonzero(stop.any(axis=0))]
        fails.append(Failure("end-stop", float(t[k0]), f"{', '.join(legs_hit)} on an end stop (outside "
                             f"{leg.length_min:.4f}..{leg.length_max:.4f} m) from t = {float(t[k0]):.3f} s"))
    frac = float(np.mean(saturated)) if K else 0.0
    if frac > sat_frac:
        fails.append(Failure("valve-saturation", _first_time(t, saturated),
                             f"valve commands at |u| >= {sat_level:g} for {frac * 100:.2f} % of the time > "
                             f"{sat_frac * 100:g} % (first at t = {_first_time(t, saturated):.3f} s)", frac, sat_frac))
    if K and np.any(flow > pump):
        fails.append(Failure("pump-flow", _first_time(t, flow > pump),
                             f"supply flow {float(flow.max()) * 6e4:.2f} l/min > the pump's {pump * 6e4:.2f} l/min "
                             f"(first at t = {_first_time(t, flow > pump):.3f} s)", float(flow.max()), pump))
    if K and p_min_supply > 0 and np.any(held < p_min_supply):
        low = held < p_min_supply
        fails.append(Failure("supply-pressure", _first_time(t, low),
                             f"supply pressure {float(held.min()) / 1e5:.1f} bar < {p_min_supply / 1e5:g} bar "
                             f"(first at t = {_first_time(t, low):.3f} s)", float(held.min()), p_min_supply))
    if cav:
        c = cav_rep.chamber
        fails.append(Failure("cavitation", float(cav_rep.first_time_s),
                             f"cavitation at t = {cav_rep.first_time_s:.4f} s: the {('piston', 'rod')[c // 6]}-side "
                             f"chamber of leg {c % 6 + 1} fell below the vapour pressure "
                             f"{cav_rep.threshold_abs_pa / 1e3:.3f} kPa absolute (lowest of the run "
                             f"{cav_rep.p_min_abs_pa / 1e3:.2f} kPa absolute)", float(cav_rep.p_min_abs_pa),
                             float(cav_rep.threshold_abs_pa)))
    fails.sort(key=lambda f: (math.isnan(f.time_s), f.time_s))
    passed = not fails
    msg = "passed" if passed else "failed: " + "; ".join(f.message for f in fails)
    return ValidationReport(
        passed=passed, message=msg, controller=ctrl.name, disturbance=settings.disturbance,
        max_leg_error_m=float(np.abs(leg_err).max()) if K else math.nan,
        max_leg_error_per_leg_m=np.abs(leg_err).max(axis=0) if K else np.full(6, np.nan),
        max_tool_error_m=float(en.max()) if K else math.nan, max_tool_error_path_m=max_path,
        max_tool_error_move_m=max_move,
        max_tool_orientation_error_rad=float(np.linalg.norm(e_rot, axis=1).max()) if K else math.nan,
        tolerance_path_m=tol_p, tolerance_move_m=tol_m,
        valve_saturation_fraction=frac,
        p_min_pa=float(p_all.min()) if K else math.nan, p_max_pa=float(p_all.max()) if K else math.nan,
        cavitation=cav, peak_flow_m3_s=float(flow.max()) if K else 0.0, pump_flow_m3_s=pump,
        flow_over_pump_fraction=float(np.mean(flow > pump)) if K else 0.0,
        real_time_factor=res.real_time_factor, wall_time_s=res.wall_time_s, sim=res, t=res.t, tool_error=e,
        tool_error_rigid=e_rigid, on_path=on_path, supply_flow=flow,
        dynamics_source=dyn.source, failures=tuple(fails), input_check=checked, tool_reference=tool_ref,
        serial_names=names, servo_error=servo_err,
        max_servo_error=np.abs(servo_err).max(axis=0) if K else np.zeros(n), servo_axes=tuple(axes),
        supply_pressure_held=held, min_supply_pressure_pa=p_min_supply, end_stop_contact=bool(stop.any()),
        compensation=settings.compensation, compensation_offset_max_m=off_max, cavitation_report=cav_rep,
        stick_slip=osc, warnings=warnings)


def validate_trajectory_file(robot: RobotDescription, path: str | Path,
                             settings: ValidationSettings = ValidationSettings(),
                             progress: Callable[[int, int], None] | None = None) -> ValidationReport:
    """Read a trajectory CSV (dynamics.trajectory_io.read_trajectory_file) and validate it: the tool
    error against the file's planned tool poses (x..yaw columns, else the FK of its joints), its
    velocity columns checked against its positions, a refusal naming the file line; a compensated
    plan's offset columns (comp_offset_*) make the target the path (``target_offset``)."""
    from dynamics.trajectory_io import read_compensation_offsets, read_trajectory_file
    types = [j.type for j in robot.serial.joints] + ["prismatic"] * 6
    tf = read_trajectory_file(path, robot.full_joint_names, types)
    offset = read_compensation_offsets(path)  # a compensated plan: judged against its path
    if offset is not None and settings.compensation is None:
        settings = dataclasses.replace(settings, compensation=CompensationSummary.from_offsets(
            "the trajectory file's comp_offset columns", offset))
    return validate_trajectory(robot, tf.trajectory, settings, progress=progress, planned_tool=tf.tool,
                               velocity_columns=tf.velocity_columns, line_of=tf.line_of, quantum=POSITION_ROUNDING,
                               target_offset=offset)


def sim_csv_text(rep: ValidationReport) -> str:
    """Per-sample CSV (header first): t, legs, leg errors, tool error (with / without the
    deflection), pressures, valve commands, supply flow, on-path flag (SI)."""
    import io
    r = rep.sim
    cols = (["t_s"] + [f"leg{i + 1}_m" for i in range(6)] + [f"leg{i + 1}_error_m" for i in range(6)]
            + ["tool_error_x_m", "tool_error_y_m", "tool_error_z_m", "tool_error_rigid_x_m", "tool_error_rigid_y_m",
               "tool_error_rigid_z_m"]
            + [f"p1_leg{i + 1}_pa" for i in range(6)] + [f"p2_leg{i + 1}_pa" for i in range(6)]
            + [f"u_leg{i + 1}" for i in range(6)] + ["supply_flow_m3_s", "on_path"])
    data = np.column_stack([rep.t, r.legs, r.leg_error, rep.tool_error, rep.tool_error_rigid, r.p1, r.p2, r.u,
                            rep.supply_flow, rep.on_path.astype(float)])
    fh = io.StringIO()
    fh.write(",".join(cols) + "\n")
    fmt = ",".join(["%.10g"] * data.shape[1])
    fh.write("\n".join([fmt % tuple(row) for row in data.tolist()]) + "\n")
    return fh.getvalue()


def validation_json_text(rep: ValidationReport) -> str:
    """The report's figures as a JSON document."""
    return json.dumps(rep.to_dict(), indent=2)


PLOT_POINTS = 4000  # samples drawn per curve at most (every k-th sample; the figures stay legible and fast)


def render_validation_plots(rep: ValidationReport) -> dict[str, bytes]:
    """PNG plots (name -> bytes): leg errors, tool error, chamber pressures, valve commands."""
    from planner.output import figure_png

    r = rep.sim
    k = max(1, len(rep.t) // PLOT_POINTS)
    t = rep.t[::k]
    out: dict[str, bytes] = {}
    outside = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)

    def save(fig: object, name: str) -> None:
        out[name] = figure_png(fig)

    fig, ax = _subplots(figsize=(10, 4))
    for i in range(6):
        ax.plot(t, r.leg_error[::k, i] * 1e3, lw=0.8, label=f"leg {i + 1}")
    ax.set(xlabel="t [s]", ylabel="leg tracking error [mm]", title=f"Leg errors ({rep.controller})")
    ax.legend(**outside)
    save(fig, "sim_leg_errors")
    fig, ax = _subplots(figsize=(10, 4))
    ax.plot(t, np.linalg.norm(rep.tool_error[::k], axis=1) * 1e3, lw=0.8, label="with feet + joint deflection")
    ax.plot(t, np.linalg.norm(rep.tool_error_rigid[::k], axis=1) * 1e3, lw=0.8, label="no deflection")
    ax.axhline(rep.tolerance_path_m * 1e3, color="0.25", ls="--", lw=0.8, label="path tolerance")
    for f in rep.failures:  # each failure at the time it first occurs
        if math.isfinite(f.time_s):
            ax.axvline(f.time_s, color="C3", lw=0.8, ls=":", label=f"{f.kind} (t = {f.time_s:.3f} s)")
            ax.annotate(f.kind, (f.time_s, 1.0), xycoords=("data", "axes fraction"), rotation=90, va="top",
                        ha="right", fontsize=7, color="C3")
    verdict = "passed" if rep.passed else f"FAILED ({len(rep.failures)} reason(s))"
    ig = rep.sim.settings.to_dict() if getattr(rep.sim, "settings", None) is not None else {}
    note = "integration: " + ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in ig.items())
    if rep.compensation is not None:
        note += (f"\ncompensation: {rep.compensation.model}, offsets max {rep.compensation.max_offset_m * 1e3:.4f} mm, "
                 f"mean {rep.compensation.mean_offset_m * 1e3:.4f} mm")
    ax.text(0.01, 0.99, note, transform=ax.transAxes, va="top", ha="left", fontsize=7, color="0.3")
    ax.set(xlabel="t [s]", ylabel="|tool position error| [mm]", title=f"Tool error ({rep.disturbance}): {verdict}")
    ax.legend(**outside)
    save(fig, "sim_tool_error")
    if rep.servo_error is not None and rep.servo_error.size:
        fig, ax = _subplots(figsize=(10, 4))
        for j, nm in enumerate(rep.serial_names):
            ax.plot(t, rep.servo_error[::k, j] * 1e3, lw=0.8, label=nm)
        ax.set(xlabel="t [s]", ylabel="following error [mm | mrad]",
               title="Serial joints as servo axes: command minus simulated position")
        ax.legend(**outside)
        save(fig, "sim_servo_error")
    fig, ax = _subplots(figsize=(10, 4))
    for i in range(6):
        ax.plot(t, r.p1[::k, i] / 1e5, lw=0.7, color=f"C{i}", label=f"leg {i + 1}")
        ax.plot(t, r.p2[::k, i] / 1e5, lw=0.7, ls="--", color=f"C{i}")
    ax.set(xlabel="t [s]", ylabel="chamber pressure [bar]", title="Pressures (solid piston side, dashed rod side)")
    ax.legend(**outside)
    save(fig, "sim_pressures")
    fig, ax = _subplots(figsize=(10, 4))
    for i in range(6):
        ax.plot(t, r.u[::k, i], lw=0.7, label=f"leg {i + 1}")
    ax.set(xlabel="t [s]", ylabel="valve command [-]", title="Valve inputs (fraction of rated current)")
    ax.legend(**outside)
    save(fig, "sim_valve_inputs")
    return out


def _subplots(*args, figsize: tuple[float, float], **kw):
    """A figure and its axes made without pyplot: no backend is chosen and no figure registered
    process-wide (savefig renders PNG with matplotlib's Agg canvas)."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*args, **kw)
