"""Use cases shared by the command line and the HTTP service.

A front end turns what the user gave into a :class:`PlanRequest` (the robot, the path, the
options by the CLI's names and units), calls :func:`plan_job` and gets :class:`PlanArtefacts`
(the result, its summary and the rendered files), which :func:`write_plan_outputs` writes all
or nothing. Errors are dynamics.errors classes; service.errors maps them to exit codes and HTTP
statuses. Units here are the CLI's (mm, deg, mm/s, ms, %) and are converted to SI once, in
:func:`plan_settings`.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal
from collections.abc import Callable, Mapping

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from dynamics.description import RobotDescription, load_robot, parse_robot
from dynamics.errors import Cancelled, InputError, UnreachableError
from dynamics.kinematics import reach_radius
from planner.compensation import CompensationSpec
from planner.paths import ToolPath, decode_text, parse_path_document, parse_path_text, read_text_file
from planner.result import PlanResult
from planner.settings import PlanSettings
from planner.warm import PlannerCache
from service.artefacts import PlanArtefacts, PlanSummary, ros2_yaml
from stiffness.indices import INDEX_NAMES, get_index

if TYPE_CHECKING:
    from planner.validate import ValidationReport

log = logging.getLogger(__name__)

Style = Literal["cli", "api"]
SEED_MAX = 2**32 - 1  # numpy's SeedSequence range for an int seed
MAX_WAYPOINTS = 20_000  # the size guard (--force overrides): ~1 min of planning, ~0.5 GB
MAX_SAMPLES = 5_000_000  # rows of the trajectory CSV (~1.2 GB) above which --force is needed


class PlanOptions(BaseModel):
    """Options of ``stiffplan plan`` by their CLI names (``max_loss`` is ``--max-loss``), CLI units."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    index: str = Field("min-eig", description=f"stiffness index: {', '.join(INDEX_NAMES)}")
    spacing: float = Field(1.0, gt=0, le=1000, description="waypoint spacing [mm]")
    angle_spacing: float = Field(0.5, gt=0, le=90, description="waypoint orientation spacing [deg]")
    seed: int = Field(0, ge=0, le=SEED_MAX, description="seed of every random step")
    feed: float | None = Field(None, gt=0, le=1e4, description="tool feed [mm/s]; default: the path's")
    load: float = Field(5000.0, gt=0, le=1e7, description="tool load along the tool axis [N]")
    smoothing: bool = Field(True, description="smooth the redundant joints (QP)")
    max_loss: float = Field(1.0, ge=0, lt=100, description="largest index loss the smoothing may trade [%]")
    period: float = Field(2.0, ge=0.1, le=100, description="control period of the sampled trajectory [ms]")
    path_tolerance: float = Field(0.01, ge=1e-4, le=10, description="largest distance of the timed tool from the "
                                  "path [mm]: the tool stops at sharp corners and waypoints are added where the "
                                  "joint interpolation would leave it; a plan beyond it fails")
    anchor: int | None = Field(None, ge=0, description="waypoint index of the global search")
    anchor_restarts: int = Field(1, ge=1, le=20, description="independent global searches at the anchor "
                                 "(seeds seed, seed+1, ...); the stiffest wins")
    start: list[float] | None = Field(None, description="start state: serial joints (m, deg) then 6 legs (m)")
    end: list[float] | None = Field(None, description="end state (as start)")
    length_unit: Literal["m", "mm"] | None = Field(None, description="path file length unit")
    angle_unit: Literal["deg", "rad"] | None = Field(None, description="path file angle unit")
    lock: list[str] | None = Field(None, description="joints locked along the cut besides the robot's default "
                                   "locks (the IWR's carriage l1)")
    unlock: list[str] | None = Field(None, description="joints not locked, e.g. the default lock l1 (a joint "
                                     "may not be in both lock and unlock)")
    approach: bool = Field(True, description="add the moves from the start state and to the end state")
    orientation: list[float] | None = Field(None, min_length=3, max_length=3,
                                               description="fixed tool roll, pitch, yaw [deg] for G-code without A B C")
    force: bool = Field(False, description="override the size guard")
    validate_plan: bool = Field(False, alias="validate", description="simulate the planned trajectory in closed "
                                "loop (planner.validate) and add the report to the outputs")
    controller: str = Field("phase-lag", description="controller of the validation (dynamics.control names)")
    disturbance: Literal["none", "milling"] = Field("none", description="tool load of the validation")
    compensate: str | None = Field(None, description="deflection compensation (planner.compensation): 'milling' "
                                   "(the mean cutting force of publication I's cutter) or 'wrench:FX,FY,FZ,MX,MY,MZ' "
                                   "(a constant tool load, N and N m, global axes, force at the TCP)")
    dwell: float | None = Field(None, ge=0, le=60, description="s the tool stands still at the first path pose "
                                "before the cut (end of the approach move); default 1 s with compensate, else 0")
    cut_ramp: float | None = Field(None, ge=0, le=60, description="s the tool takes at least to reach its feed at "
                                   "the path's start and to stop at its end; default 1.5 s with compensate, else 0 "
                                   "(the joints' limits alone)")
    integrator: Literal["trapezoid", "cvodes"] = Field("trapezoid", description="integrator of the validation "
                                                       "(dynamics.simulate.SimSettings)")
    substeps: int | None = Field(None, ge=1, le=1024, description="integration steps (trapezoid) or pressure "
                                 "samples (cvodes) per control period of the validation; default 16")


def option_label(name: str, style: Style) -> str:
    """How an option is named to the user: ``--max-loss`` (CLI) or ``options.max_loss`` (HTTP)."""
    return f"--{name.replace('_', '-')}" if style == "cli" else f"options.{name}"


def allowed_range(name: str) -> str:
    """What an option allows, from its PlanOptions field: "a finite number with 0 < value <= 10000
    (tool feed [mm/s])"."""
    info = PlanOptions.model_fields[name]
    ops = {"gt": "<", "ge": "<=", "lt": "<", "le": "<="}
    lower = [f"{getattr(m, k):g} {ops[k]} " for m in info.metadata for k in ("gt", "ge") if hasattr(m, k)]
    upper = [f" {ops[k]} {getattr(m, k):g}" for m in info.metadata for k in ("lt", "le") if hasattr(m, k)]
    rng = f" with {''.join(lower)}value{''.join(upper)}" if lower or upper else ""
    return f"a finite number{rng} ({info.description})"


def parse_plan_options(data: Mapping, style: Style = "cli") -> PlanOptions:
    """Validate options; InputError names the option (as the front end calls it), the value and
    what is allowed (a non-finite number is named as such, not as out of range)."""
    for name, value in dict(data).items():
        if isinstance(value, float) and not math.isfinite(value) and name in PlanOptions.model_fields:
            label = option_label(name, style)
            raise InputError(f"{label}: {value} is not a finite number; allowed: {allowed_range(name)}",
                             field=label)
    try:
        return PlanOptions.model_validate(dict(data))
    except ValidationError as err:
        e = err.errors()[0]
        name = ".".join(str(p) for p in e["loc"])
        label = option_label(str(e["loc"][0]), style) + "".join(f"[{p}]" for p in e["loc"][1:])
        raise InputError(f"{label}: value {e.get('input')!r}: {e['msg']}", field=option_label(name, style)) from None


@dataclass(frozen=True)
class PathInput:
    """Where the path comes from: a file (CLI), a JSON document or an uploaded file's bytes (HTTP)."""

    name: str
    file: Path | None = None
    document: dict | None = None
    data: bytes | None = None

    @classmethod
    def from_file(cls, path: str | Path) -> PathInput:
        return cls(name=str(path), file=Path(path))

    @classmethod
    def from_document(cls, doc: dict, name: str = "request path") -> PathInput:
        return cls(name=name, document=doc)

    @classmethod
    def from_bytes(cls, data: bytes, filename: str) -> PathInput:
        return cls(name=Path(filename).name or "upload", data=data)

    def load(self, options: PlanOptions) -> ToolPath:
        """The path (segments discretised at the options' spacing)."""
        spacing, angle_spacing = options.spacing * 1e-3, math.radians(options.angle_spacing)
        rpy = None if options.orientation is None else np.radians(options.orientation)
        lu, au = options.length_unit, options.angle_unit
        if self.document is not None:
            if rpy is not None:
                raise InputError("options.orientation applies to G-code paths only", field="options.orientation")
            return parse_path_document(self.document, self.name, lu, au, spacing=spacing, angle_spacing=angle_spacing)
        if self.data is not None:
            text, name, ext = decode_text(self.data, self.name), self.name, Path(self.name).suffix
        elif self.file is not None:
            text, name, ext = read_text_file(self.file), self.file.name, self.file.suffix
        else:
            raise InputError(f"{self.name}: no path given (a file, a document or the file's bytes)", field="path")
        return parse_path_text(text, name, ext, lu, au, spacing=spacing, angle_spacing=angle_spacing,
                               orientation_rpy=rpy)


@dataclass(frozen=True)
class PlanRequest:
    """One plan to make: the robot (built-in name, TOML file for the CLI, or a description dict),
    the path and the options. ``style`` says how to name options in messages."""

    robot: str | dict | RobotDescription
    path: PathInput
    options: PlanOptions = PlanOptions()
    style: Style = "cli"
    allow_robot_files: bool = True  # False for the HTTP service: input never names a server file


def resolve_robot(robot: str | Path | dict | RobotDescription, allow_files: bool = True) -> RobotDescription:
    """A robot description from a built-in name, a TOML file (if allowed) or a dict."""
    if isinstance(robot, RobotDescription):
        return robot
    if isinstance(robot, dict):
        return parse_robot(robot, "request robot")
    if not allow_files:
        from dynamics.description import BUILTIN
        if robot not in BUILTIN:
            raise InputError(f"robot: {robot!r} is not a built-in robot ({', '.join(BUILTIN)}); send a description "
                             "object instead", field="robot")
    return load_robot(robot)


def joint_state(values: list[float] | None, label: str, robot: RobotDescription) -> tuple | None:
    """A full joint state in CLI units (serial prismatic m, revolute deg; legs m) -> SI tuple,
    checked against the joint ranges and leg strokes; InputError names the joint."""
    if values is None:
        return None
    names = robot.full_joint_names
    units = ["m" if j.type == "prismatic" else "deg" for j in robot.serial.joints] + ["m"] * 6
    if len(values) != len(names):
        expected = ", ".join(f"{a} [{u}]" for a, u in zip(names, units))
        raise InputError(f"{label}: expected {len(names)} values ({expected}), got {len(values)}", field=label)
    q = [float(x) if u == "m" else math.radians(x) for x, u in zip(values, units)]
    lim = robot.limits()
    for k, nm in enumerate(names):
        if not np.isfinite(q[k]) or not lim.lower[k] - 1e-12 <= q[k] <= lim.upper[k] + 1e-12:
            lo, hi = lim.lower[k], lim.upper[k]
            if units[k] == "deg":
                lo, hi = math.degrees(lo), math.degrees(hi)
            raise InputError(f"{label}: {nm} = {values[k]:g} {units[k]} outside [{lo:g}, {hi:g}] {units[k]}",
                             field=label)
    check_assembly(np.asarray(q), label, robot)
    return tuple(q)


STATE_FK_TOL = 1e-9  # m: the Stewart FK's leg residual below which a state's legs assemble the platform


def check_assembly(q: np.ndarray, label: str, robot: RobotDescription) -> None:
    """A full joint state (SI) is one the robot can take: the forward kinematics of its serial
    joints and legs (dynamics.hybrid.HybridKinematics.tool_poses, thesis Eq. 37, 40) gives a tool
    pose whose inverse kinematics returns the given legs (within STATE_FK_TOL). InputError naming
    the flag and the legs that do not assemble the platform, otherwise."""
    from dynamics.hybrid import HybridKinematics
    kin = HybridKinematics(robot)
    n = robot.n_serial
    P, R, residual = kin.tool_poses(q[None])
    ok = bool(np.isfinite(residual[0]) and residual[0] <= STATE_FK_TOL and np.all(np.isfinite(P)))
    mismatch = np.full(6, np.inf)
    if ok:
        mismatch = np.abs(kin.legs(q[None, :n], P, R)[0] - q[n:])
        ok = bool(np.all(mismatch <= STATE_FK_TOL))
    if not ok:
        legs = ", ".join(f"{v:.6g}" for v in q[n:])
        why = (f"the forward kinematics finds no platform pose for them (leg residual {float(residual[0]):.3g} m)"
               if not np.isfinite(mismatch).all() else
               f"the pose they give returns legs differing by up to {float(np.max(mismatch)):.3g} m")
        raise InputError(f"{label}: the legs ({legs}) m do not fit together on the Stewart platform with these serial "
                         f"joints: {why}; give the six leg lengths of a pose the platform can take (within "
                         f"{STATE_FK_TOL:g} m; e.g. the home state's, stiffplan check-robot prints them)", field=label)


# options that do something only together with another: (option, needs, the other's value, why)
_NEEDS = (("controller", "validate_plan", True, "it chooses the controller of the closed-loop validation"),
          ("disturbance", "validate_plan", True, "it chooses the tool load of the closed-loop validation"),
          ("integrator", "validate_plan", True, "it chooses the integrator of the closed-loop validation"),
          ("substeps", "validate_plan", True, "it sets the closed-loop validation's integration steps"),
          ("start", "approach", True, "it is where the approach move starts"),
          ("end", "approach", True, "it is where the retreat move ends"),
          ("dwell", "approach", True, "it ends the approach move"),
          ("max_loss", "smoothing", True, "it bounds the smoothing's index loss"))


def check_combination(options: PlanOptions, style: Style = "cli") -> None:
    """Refuse an option the user gave (``options.model_fields_set``) that does nothing in the
    given combination (``--controller`` without ``--validate``, ``--start`` with ``--no-approach``,
    ``--max-loss`` with ``--no-smoothing``), and an unknown controller or disturbance even then;
    InputError names both options."""
    given = options.model_fields_set
    for name, needs, value, why in _NEEDS:
        if name in given and getattr(options, needs) != value:
            other = "validate" if needs == "validate_plan" else needs
            label, other_label = option_label(name, style), option_label(other, style)
            if style == "cli" and PlanOptions.model_fields[needs].default == value:  # the user switched it off
                state, hint = f"with --no-{other}", f"drop --no-{other}"
            elif style == "cli":
                state, hint = f"without {other_label}", f"add {other_label}"
            else:
                hint = f"set {other_label} to {str(value).lower()}"
                state = f"with {other_label} {str(getattr(options, needs)).lower()}"
            raise InputError(f"{label}: does nothing {state} ({why}); {hint} or leave {label} out", field=label)
    if {"controller", "disturbance"} & given:
        from planner.validate import check_simulation_options
        check_simulation_options(options.controller, options.disturbance,
                                 prefix="--" if style == "cli" else "options.")


def default_locked(robot: RobotDescription) -> tuple[str, ...]:
    """The joints a plan locks along a cut unless told otherwise: the carriage l1, as the thesis
    runs the machine (section 3.3.2; PlanSettings.locked), where the robot has it."""
    return tuple(nm for nm in PlanSettings().locked if nm in robot.joint_names)


def locked_joints(options: PlanOptions, robot: RobotDescription, style: Style = "cli") -> tuple[str, ...]:
    """The joints locked along the cut, in the robot's joint order: the robot's default locks
    (:func:`default_locked`) plus ``lock``, minus ``unlock``. A joint named by both, or a name that
    is not a joint of the robot, is an InputError naming the joint, the option(s) and the allowed
    names."""
    names = robot.joint_names
    lock, unlock = list(options.lock or []), list(options.unlock or [])
    for flag, given in (("lock", lock), ("unlock", unlock)):
        for nm in given:
            if nm not in names:
                raise InputError(f"{option_label(flag, style)}: {nm!r} is not a joint of {robot.name} "
                                 f"(joints: {', '.join(names)})", field=option_label(flag, style))
    both = [nm for nm in names if nm in lock and nm in unlock]
    if both:
        j, la, ua = both[0], option_label("lock", style), option_label("unlock", style)
        raise InputError(f"{la} {j} and {ua} {j}: {j} is given to both; a joint is either locked along the cut or "
                         f"free ({robot.name} locks {', '.join(default_locked(robot)) or 'no joint'} by default; "
                         f"{la} adds to that, {ua} frees a joint)", field=la)
    default = default_locked(robot)
    return tuple(nm for nm in names if (nm in default or nm in lock) and nm not in unlock)


def plan_settings(options: PlanOptions, robot: RobotDescription, style: Style = "cli") -> PlanSettings:
    """The planner's SI settings from the options, checked against the robot (and against each
    other: :func:`check_combination`)."""
    check_combination(options, style)
    get_index(options.index, option_label("index", style))
    locked = locked_joints(options, robot, style)
    return PlanSettings(index=options.index, tool_load=options.load, spacing=options.spacing * 1e-3,
                        angle_spacing=math.radians(options.angle_spacing), seed=options.seed,
                        feed=None if options.feed is None else options.feed * 1e-3, smoothing=options.smoothing,
                        smoothing_loss=options.max_loss / 100.0, dt=options.period * 1e-3, anchor=options.anchor,
                        path_tolerance=options.path_tolerance * 1e-3,
                        anchor_restarts=options.anchor_restarts,
                        start=joint_state(options.start, option_label("start", style), robot),
                        end=joint_state(options.end, option_label("end", style), robot),
                        locked=locked, approach=options.approach, dwell=options.dwell, cut_ramp=options.cut_ramp,
                        compensate=None if options.compensate is None else CompensationSpec.parse(
                            options.compensate, option_label("compensate", style)))


def prepare(request: PlanRequest) -> tuple[RobotDescription, ToolPath, PlanSettings]:
    """Everything checked before any planning: robot, path (discretised), settings, size guard."""
    from planner.paths import discretise
    robot = resolve_robot(request.robot, request.allow_robot_files)
    opts = request.options
    settings = plan_settings(opts, robot, request.style)
    path = request.path.load(opts)
    check_path(path, robot, settings, request.style)
    n_est = estimated_waypoints(path, settings)
    if n_est > MAX_WAYPOINTS and not opts.force:
        raise size_guard_error(path, settings, opts, n_est, request.style)
    wp = discretise(path, settings.spacing, settings.angle_spacing)
    feed = settings.feed if settings.feed is not None else float(np.min(wp.feed))
    samples = float(wp.s[-1]) / feed / settings.dt
    if samples > MAX_SAMPLES and not opts.force:
        raise InputError(f"{option_label('feed', request.style)}: the path lasts about "
                         f"{samples * settings.dt:.0f} s at {feed * 1e3:g} mm/s, {samples:,.0f} samples at "
                         f"{opts.period:g} ms (limit {MAX_SAMPLES:,}); "
                         f"raise the feed or the period, or use {option_label('force', request.style)}", field="feed")
    if settings.anchor is not None and not settings.anchor < wp.n:
        raise InputError(f"{option_label('anchor', request.style)}: {settings.anchor} is not a waypoint index; "
                         f"the path has waypoints 0..{wp.n - 1} at {opts.spacing:g} mm spacing", field="anchor")
    return robot, wp, settings


def size_guard_error(path: ToolPath, settings: PlanSettings, opts: PlanOptions, n_est: int,
                     style: Style) -> InputError:
    """The size guard's message, naming what makes the waypoints many and what can reduce them:
    the spacing, the angle spacing, or (every input point is kept as a waypoint) the path file."""
    force = option_label("force", style)
    counts = waypoint_counts(path, settings)
    head = f"about {n_est:,} waypoints (limit {MAX_WAYPOINTS:,}; planning would take about {n_est * 2.5e-3:.0f} s)"
    if counts["points"] >= max(counts["length"], counts["turn"]):
        return InputError(f"{path.source}: the path file has {path.n:,} points, and every input point is kept as a "
                          f"waypoint: {head}; a larger spacing cannot reduce them: give a coarser path file (fewer "
                          f"points) or use {force}", source=path.source, field="waypoints")
    if counts["turn"] > counts["length"]:
        label = option_label("angle_spacing", style)
        return InputError(f"{label}: {opts.angle_spacing:g} deg over the path's orientation change gives {head}; use "
                          f"a larger angle spacing or {force}", field=label)
    label = option_label("spacing", style)
    return InputError(f"{label}: {opts.spacing:g} mm gives {head}; use a larger spacing or {force}", field=label)


def check_path(path: ToolPath, robot: RobotDescription, settings: PlanSettings, style: Style = "cli") -> None:
    """Checks before any planning: every point within the machine's reach (a coarse bound: the
    ball of :func:`dynamics.kinematics.reach_radius`), a feed from the file or the options."""
    centre, radius = reach_radius(robot)
    d = np.linalg.norm(path.positions - centre, axis=1)
    far = np.flatnonzero(~(d <= radius))
    if far.size:
        k = int(far[0])
        where = f"{path.source} {path.labels[k]}" if k < len(path.labels) else f"{path.source} point {k}"
        p = path.positions[k]
        raise InputError(f"{where}: position ({p[0]:.6g}, {p[1]:.6g}, {p[2]:.6g}) m is beyond the reach of "
                         f"{robot.name} (every tool position lies within {radius:.2f} m of "
                         f"({centre[0]:.2f}, {centre[1]:.2f}, {centre[2]:.2f}) m); {far.size} point(s) in all",
                         source=path.source, field="x,y,z")
    if settings.feed is None and path.feed is None:
        raise InputError(f"{path.source}: the path has no feed column and no {option_label('feed', style)} was "
                         "given; add a feed column (e.g. feed_mm_s) or pass the feed", field="feed")


def estimated_waypoints(path: ToolPath, settings: PlanSettings) -> int:
    """Waypoints the discretisation will make (the larger of length / spacing and turn / angle spacing)."""
    return int(max(waypoint_counts(path, settings).values())) + 1


def waypoint_counts(path: ToolPath, settings: PlanSettings) -> dict[str, float]:
    """The three lower bounds of the discretisation's waypoint count: length / spacing, turn /
    angle spacing and the input points (kept as waypoints)."""
    from planner.toolpath import relative_angles
    length = float(np.sum(np.linalg.norm(np.diff(path.positions, axis=0), axis=1)))
    turn = float(np.sum(relative_angles(path.rotations[:-1], path.rotations[1:]))) if path.n > 1 else 0.0
    return {"length": length / settings.spacing, "turn": turn / settings.angle_spacing, "points": float(path.n)}


PLAN_S_PER_WAYPOINT = 2.5e-3  # measured: ~0.5 s for the 201 waypoints of the example, warm
CSV_BYTES_PER_VALUE = 12.0  # a rounded value (planner.output.csv_decimals) and a comma: 11.97 on the thesis line


class DryRun(BaseModel):
    """What a plan would be: ``stiffplan plan --dry-run`` (nothing planned, nothing written). Every
    ``estimated_*`` figure is an estimate: the moves' durations from configurations estimated by
    kinematics (planner.estimate), the path's from its length at the feed (the joint limits can
    only slow it), the CSV's size from the samples at CSV_BYTES_PER_VALUE."""

    model_config = ConfigDict(frozen=True)

    waypoints: int
    path_length_m: float
    feed_m_s: float
    estimated_plan_time_s: float
    estimated_path_duration_s: float
    estimated_approach_s: float
    estimated_retreat_s: float
    estimated_duration_s: float
    moves_estimate_reached_path: bool  # False: the kinematic estimate did not reach the path's ends (rough moves)
    estimated_samples: int
    estimated_csv_bytes: int

    def text(self) -> str:
        moves = (f" + approach {self.estimated_approach_s:.1f} s + retreat {self.estimated_retreat_s:.1f} s"
                 if self.estimated_approach_s or self.estimated_retreat_s else "; no approach or retreat")
        return (f"{self.waypoints} waypoints over {self.path_length_m * 1e3:.1f} mm at {self.feed_m_s * 1e3:g} mm/s; "
                f"estimates: planning about {self.estimated_plan_time_s:.1f} s (warm process); trajectory about "
                f"{self.estimated_duration_s:.1f} s (path at least {self.estimated_path_duration_s:.1f} s{moves}), "
                f"{self.estimated_samples:,} samples, a CSV of about {self.estimated_csv_bytes / 1e6:.1f} MB"
                + ("" if self.moves_estimate_reached_path else "; the moves' estimate is rough: the kinematic "
                   "estimate did not reach the path's end poses from the start state"))


def dry_run(request: PlanRequest) -> DryRun:
    """Check everything a plan checks before planning, and estimate its size: the path at its
    feed (plus the cut ramp), the approach (plus the dwell that ends it) and retreat by
    :func:`planner.estimate.move_estimates` (the time-optimal jerk-limited move to a configuration
    estimated by kinematics)."""
    from planner.estimate import move_estimates
    robot, wp, settings = prepare(request)
    length = float(wp.s[-1])
    feed = settings.feed if settings.feed is not None else float(np.min(wp.feed))
    # the cut ramp's S-curves (planner.settings.path_jerk_max) reach the feed in cut_ramp_s at half
    # the feed on average, so each end costs cut_ramp_s / 2 over the constant-feed time
    duration = length / feed + settings.cut_ramp_s
    t_in = t_out = 0.0
    reached = True
    if settings.approach:
        start = settings.start if settings.start is not None else robot.home
        end = settings.end if settings.end is not None else robot.home
        locked = tuple(robot.joint_names.index(n) for n in settings.locked)
        t_in, t_out, reached = move_estimates(robot, wp.positions, wp.rotations,
                                              None if start is None else np.asarray(start),
                                              None if end is None else np.asarray(end), locked, settings.anchor)
    reached = reached and math.isfinite(t_in) and math.isfinite(t_out)
    t_in, t_out = (t if math.isfinite(t) else 0.0 for t in (t_in, t_out))  # no estimate: the path alone
    if settings.approach:
        t_in += settings.dwell_s  # the dwell ends the approach segment (planner.stages.timelaw)
    total = duration + t_in + t_out
    samples = int(round(total / settings.dt)) + 1
    columns = 11 + 3 * len(robot.full_joint_names) + 7
    return DryRun(waypoints=wp.n, path_length_m=length, feed_m_s=feed,
                  estimated_plan_time_s=0.5 + wp.n * PLAN_S_PER_WAYPOINT, estimated_path_duration_s=duration,
                  estimated_approach_s=t_in, estimated_retreat_s=t_out, estimated_duration_s=total,
                  moves_estimate_reached_path=reached,
                  estimated_samples=samples, estimated_csv_bytes=int(samples * columns * CSV_BYTES_PER_VALUE))


_DEFAULT_CACHE = PlannerCache()

_STAGE_SPAN = {"anchor": (0.0, 0.15), "waypoints": (0.15, 0.85), "smoothing": (0.85, 0.9), "timing": (0.9, 0.97)}


def plan_job(request: PlanRequest, progress: Callable[[str, float], None] | None = None,
             cancel: Callable[[], bool] | None = None, cache: PlannerCache | None = None) -> PlanArtefacts:
    """Plan the request's path and render the files; raises StiffplanError subclasses.

    ``progress(stage, fraction)`` with fraction in 0..1; ``cancel()`` returning True stops the
    job between waypoints (Cancelled); ``cache`` holds warm planners (default: this process's).
    """
    from planner.output import metadata_json_text
    from planner.plan import plan_path
    robot, wp, settings = prepare(request)

    def prog(stage: str, done: int, total: int) -> None:
        if cancel is not None and cancel():
            raise Cancelled("planning cancelled")
        if progress is not None:
            a, b = _STAGE_SPAN.get(stage, (0.97, 1.0))
            progress(stage, a + (b - a) * (done / max(total, 1)))

    log.info("plan job: robot %s, %d waypoints, index %s, seed %d", robot.name, wp.n, settings.index,
             settings.seed)
    cache = cache if cache is not None else _DEFAULT_CACHE
    with cache.checkout(robot, settings.resolution()) as planner:
        res = plan_path(wp, robot, settings, progress=prog, planner=planner, discretised=True, cancel=cancel)
    if not res.success:
        def where(k: int) -> str:
            lab = res.path.labels[k] if k < len(res.path.labels) else ""
            return f"waypoint {k} ({res.path.source} {lab})" if lab else f"waypoint {k}"
        unreachable = sorted(res.unreachable, key=lambda u: u.waypoint)
        lines = [f"{where(u.waypoint)}: {u.reason}" for u in unreachable] or [res.message]
        raise UnreachableError("planning failed, nothing written:\n  " + "\n  ".join(lines),
                               waypoint=res.unreachable[0].waypoint if res.unreachable else None)
    report = None
    if request.options.validate_plan:
        report = validate_plan(res, robot, request.options, progress, cancel)
    if progress is not None:
        progress("writing", 0.99)
    summary = summarise(res, robot, report)
    meta = metadata_json_text(res, robot, extra={"default_locked_joints": list(default_locked(robot))})
    if report is not None:
        import json
        doc = json.loads(meta)
        doc["validation"] = report.to_dict()
        meta = json.dumps(doc, indent=1)
    return PlanArtefacts(result=res, robot=robot, summary=summary, metadata_json=meta.encode(), validation=report)


def validate_plan(res: PlanResult, robot: RobotDescription, options: PlanOptions,
                  progress: Callable[[str, float], None] | None = None,
                  cancel: Callable[[], bool] | None = None) -> ValidationReport:
    """Simulate the planned trajectory in closed loop (planner.validate); the report."""
    from planner.validate import ValidationSettings, validate_trajectory

    def prog(done: int, total: int) -> None:
        if cancel is not None and cancel():
            raise Cancelled("validation cancelled")
        if progress is not None:
            progress("validation", 0.97 + 0.02 * done / max(total, 1))

    from dynamics.simulate import sim_settings
    settings = ValidationSettings(controller=options.controller, disturbance=options.disturbance,
                                  sim=sim_settings(options.integrator, options.substeps))
    offset = None
    if res.compensation is not None:  # the target is the path: the command plus the compensation's offset
        from planner.compensation import sample_offsets
        from planner.stages.timelaw import path_parameter
        offset = sample_offsets(res.compensation, path_parameter(res.path, res.settings.angle_length),
                                res.timed().s)
        from dataclasses import replace
        from planner.validate import CompensationSummary
        sp = res.compensation.spec
        model = (f"{sp.kind} (force x{sp.force_scale:g}, compliance x{sp.compliance_scale:g})")
        settings = replace(settings, compensation=CompensationSummary.from_offsets(
            model, res.compensation.offsets, getattr(res.compensation, "nit", 0)))
    return validate_trajectory(robot, res.timed(), settings, progress=prog, planned_tool=res.tool,
                               target_offset=offset)


def summarise(res: PlanResult, robot: RobotDescription, validation: ValidationReport | None = None) -> PlanSummary:
    index = get_index(res.settings.index)
    tr = res.timed()
    return PlanSummary(success=res.success, status=res.status.value, message=res.message, robot=robot.name,
                       robot_sha256=robot.provenance["sha256"], waypoints=res.path.n, index=index.name,
                       index_unit=index.unit, index_min=res.index_min, index_mean=res.index_mean,
                       anchor_waypoint=res.anchor_index, anchor_joints=res.q[res.anchor_index].tolist(),
                       duration_s=float(tr.duration), segment_durations_s=[float(d) for d in tr.segment_durations],
                       segment_kinds=[k.value for k in tr.segment_kinds], feed_m_s=res.feed,
                       plan_time_s=res.plan_time_s, n_fallback=res.n_fallback, seed=res.seed,
                       locked_joints=list(res.settings.locked), default_locked_joints=list(default_locked(robot)),
                       limit_check=res.verification.message if res.verification is not None else "not checked",
                       path_deviation_m=None if res.fidelity is None else res.fidelity.max_position,
                       path_tolerance_m=res.settings.path_tolerance,
                       validation=None if validation is None else {
                           k: v for k, v in validation.to_dict().items()
                           if k in ("passed", "max_leg_error_m", "max_tool_error_m", "valve_saturation_fraction",
                                    "p_min_pa", "p_max_pa", "real_time_factor", "controller", "disturbance",
                                    "message", "failures", "integration", "cavitation_time_s", "warnings",
                                    "compensation")})


def output_paths(out_csv: Path, label: str = "--out") -> tuple[Path, Path]:
    """(trajectory CSV, metadata JSON beside it): ``t.csv`` -> ``t.json``; the JSON never equals
    the CSV (``--out t.json`` gives ``t.json.meta.json``). InputError (naming ``label``) for a path
    without a file name (``--out ""``, ``--out .``, ``--out dir/``)."""
    out_csv = Path(out_csv)
    if not out_csv.name or out_csv.name == "..":
        raise InputError(f"{label}: {str(out_csv)!r} has no file name (empty, '.' or a directory); give the "
                         "trajectory CSV's file name, e.g. out/trajectory.csv", field=label)
    meta = out_csv.with_suffix(".json")
    if meta == out_csv:
        meta = out_csv.with_name(out_csv.name + ".meta.json")
    return out_csv, meta


def ros2_yaml_from_csv(csv_bytes: bytes, robot: RobotDescription) -> bytes:
    """The ROS 2 JointTrajectory YAML of a trajectory CSV this library wrote (the service's stored
    CSV), for ``robot``: the same document as ``stiffplan plan --ros2``."""
    import io

    import polars as pl
    return ros2_yaml(pl.read_csv(io.BytesIO(csv_bytes), comment_prefix="#"), robot)


def write_plan_outputs(art: PlanArtefacts, out_csv: Path, plots_dir: Path | None = None,
                       report: Path | None = None, ros2: Path | None = None) -> list[Path]:
    """Write the CSV, the metadata JSON beside it, the plots, the HTML report and the ROS 2
    JointTrajectory YAML, all or nothing."""
    from service.writers import write_all
    csv_path, meta_path = output_paths(out_csv)
    files: dict[Path, bytes | Callable[[Path], None]] = {csv_path: art.write_trajectory_csv,
                                                         meta_path: art.metadata_json}
    plots = art.render_plots() if plots_dir is not None or report is not None else {}
    plot_files = {f"{name} (PNG)": Path(plots_dir) / f"{name}.png" for name in plots} if plots_dir is not None else {}
    for f, png in zip(plot_files.values(), plots.values()):
        files[f] = png
    if report is not None:
        import os
        from service.report import render_report
        here = Path(report).absolute().parent
        links = {label: Path(os.path.relpath(Path(f).absolute(), here)).as_posix() for label, f in
                 {"trajectory CSV": csv_path, "metadata JSON": meta_path, **plot_files}.items()}
        files[Path(report)] = render_report(art, plots=plots, links=links).encode()
    if ros2 is not None:
        files[Path(ros2)] = art.ros2_yaml()
    return write_all(files)
