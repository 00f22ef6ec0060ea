"""Frozen results of the plan's stages and of the whole plan (scipy.optimize style)."""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from dynamics.trajectory import ToolPoseSamples, Trajectory
from planner.fidelity import PathDeviation
from planner.paths import ToolPath
from planner.pose import Method, PoseResult
from planner.settings import PlanSettings
from planner.smoothing import SmoothingResult
from planner.spline_bounds import BoundedJoints
from planner.timing.results import PathTiming
from planner.verify import VerificationResult, tool_speed

if TYPE_CHECKING:
    from planner.compensation import CompensationResult


class PlanStatus(str, Enum):
    """Outcome of a plan (the value reaches the JSON metadata and the HTTP API)."""

    SUCCESS = "success"
    UNREACHABLE = "unreachable"  # a waypoint has no feasible configuration
    TIMING_FAILED = "timing_failed"  # the time law could not meet the limits
    LIMIT_VIOLATION = "limit_violation"  # the sampled trajectory failed the library's own check
    PATH_DEVIATION = "path_deviation"  # the timed tool leaves the path by more than the path tolerance


@dataclass(frozen=True)
class WaypointStatus:
    """How one waypoint was resolved: method, the solver's status text, NLP iterations, index."""

    method: Method
    status: str
    nit: int
    index: float
    jump: bool = False  # resolved only by the global search: the joints changed beyond the step window


@dataclass(frozen=True)
class Unreachable:
    """A waypoint that could not be reached, with the reason (names the joint or leg)."""

    waypoint: int
    reason: str


@dataclass(frozen=True, eq=False)
class AnchorResult:
    """Stage 1: the global search (DE) and its NLP refinement at the anchor waypoint."""

    success: bool
    message: str
    waypoint: int
    de: PoseResult
    nlp: PoseResult | None
    best: PoseResult  # the better of the two
    time_s: float

    @property
    def refined(self) -> bool:
        """Whether the NLP's refinement is the anchor (False: the global search's point, when
        IPOPT failed or ended lower; the message says which)."""
        return self.nlp is not None and self.best is self.nlp


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Stage 2: the redundant joints at every waypoint (continuation from the anchor)."""

    success: bool
    message: str
    q: np.ndarray | None  # (N, n) serial joints, None when a waypoint is unreachable
    index: np.ndarray | None  # (N,) exact index of q
    index_frozen: np.ndarray | None  # (N,) index with the redundant joints frozen at the anchor (NaN: unreachable)
    waypoints: tuple  # (N,) WaypointStatus (None where not reached)
    unreachable: tuple  # Unreachable
    nit: int
    n_fallback: int
    time_s: float
    jumps: tuple = ()  # waypoints resolved only by the global search (joints changed beyond the step window)


@dataclass(frozen=True, eq=False)
class SmoothResult:
    """Stage 3: the smoothed joints and their exact index and legs."""

    q: np.ndarray  # (N, n)
    index: np.ndarray  # (N,)
    legs: np.ndarray  # (N, 6)
    smoothing: SmoothingResult | None  # None when smoothing is off
    time_s: float
    bounds: BoundedJoints | None = None  # the joints moved inward so that their spline keeps the bounds


@dataclass(frozen=True, eq=False)
class TimingResult:
    """Stage 4: the time law of the path and the moves to and from it."""

    success: bool
    message: str
    feed: float  # m/s used
    path: PathTiming | None
    trajectory: Trajectory | None
    time_s: float

    def timed(self) -> Trajectory:
        """The trajectory of a successful time law; ValueError when there is none (a failed stage's
        result handed on)."""
        if self.trajectory is None:
            raise ValueError(f"the time law produced no trajectory: {self.message}")
        return self.trajectory


@dataclass(frozen=True)
class CarriagePiece:
    """One piece of a cut planned with the carriage locked: waypoints first..last (global,
    inclusive; consecutive pieces share their end waypoint), the carriage position [m] and the
    interval it was chosen from (every waypoint's reach shrunk by the margin), the anchor waypoint
    of the piece's global search, the index min/mean over the piece (after smoothing)."""

    first: int
    last: int
    position: float
    interval: tuple[float, float]
    anchor: int
    index_min: float
    index_mean: float


@dataclass(frozen=True)
class Relocation:
    """The carriage moves at waypoint ``waypoint`` (the tool stopped at its pose) from
    ``position_from`` to ``position_to`` [m], taking ``duration_s``; ``n_via``: configurations
    inserted in the null-space path (planner.stages.relocation)."""

    waypoint: int
    position_from: float
    position_to: float
    duration_s: float
    n_via: int


@dataclass(frozen=True)
class IndexCost:
    """What locking the carriage costs in stiffness, at sample waypoints (each piece's anchor and
    both sides of every relocation): the planned index against the index with the carriage free,
    IPOPT over all serial joints started from the planned configuration (a local optimum of the
    continuous plan with l1 unlocked). ratio = planned / unlocked (<= 1 up to the NLP tolerance)."""

    waypoints: tuple[int, ...]
    planned: tuple[float, ...]
    unlocked: tuple[float, ...]
    ratio_min: float
    ratio_mean: float
    reference: str = "IPOPT with the carriage free, from the planned configuration (local optimum)"


@dataclass(frozen=True, eq=False)
class CarriageResult:
    """The carriage as the thesis runs it: locked during each piece, relocated between pieces.

    joint : the locked joint's name; reach_lo, reach_hi : (N,) its feasible interval at every
    waypoint [m] (planner.carriage); margin : [m] kept inside the reach; pieces, relocations as
    above (relocations[i] joins pieces[i] and pieces[i + 1]); index_cost; time_s.
    """

    success: bool
    message: str
    joint: str
    reach_lo: np.ndarray
    reach_hi: np.ndarray
    margin: float
    pieces: tuple = ()  # CarriagePiece
    relocations: tuple = ()  # Relocation
    index_cost: IndexCost | None = None
    time_s: float = 0.0

    @property
    def n_pieces(self) -> int:
        return len(self.pieces)


@dataclass(frozen=True)
class StageTimes:
    """Wall time of each stage [s]."""

    anchor_s: float = 0.0
    sweep_s: float = 0.0
    smoothing_s: float = 0.0
    timing_s: float = 0.0
    verify_s: float = 0.0


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Result of :func:`planner.plan.plan_path` (scipy.optimize style: success, message, counts).

    The stage results are kept whole; the properties give the common quantities.
    """

    success: bool
    status: PlanStatus
    message: str
    robot: str
    settings: PlanSettings
    seed: int
    versions: dict = field(repr=False)
    path: ToolPath = field(repr=False)  # the discretised waypoints
    anchor: AnchorResult | None = field(default=None, repr=False)
    sweep: SweepResult | None = field(default=None, repr=False)
    smooth: SmoothResult | None = field(default=None, repr=False)
    timing_stage: TimingResult | None = field(default=None, repr=False)
    tool: ToolPoseSamples | None = field(default=None, repr=False)  # tool pose of every sample (FK)
    verification: VerificationResult | None = field(default=None, repr=False)
    carriage: CarriageResult | None = field(default=None, repr=False)  # pieces and relocations (None: one cut)
    compensation: CompensationResult | None = field(default=None, repr=False)
    fidelity: PathDeviation | None = field(default=None, repr=False)  # the tool's deviation from the path
    nfev: int = 0  # stiffness evaluations
    plan_time_s: float = 0.0
    stage_times: StageTimes = StageTimes()

    # --- the common quantities -------------------------------------------------------------
    @property
    def q(self) -> np.ndarray | None:
        """(N, n) serial joints at the waypoints (after smoothing)."""
        return None if self.smooth is None else self.smooth.q

    @property
    def legs(self) -> np.ndarray | None:
        return None if self.smooth is None else self.smooth.legs

    @property
    def index(self) -> np.ndarray | None:
        """(N,) planned index (after smoothing)."""
        return None if self.smooth is None else self.smooth.index

    @property
    def index_resolved(self) -> np.ndarray | None:
        """(N,) index before smoothing."""
        return None if self.sweep is None else self.sweep.index

    @property
    def index_fixed(self) -> np.ndarray | None:
        """(N,) index with the redundant joints frozen at the anchor (NaN where unreachable)."""
        return None if self.sweep is None else self.sweep.index_frozen

    @property
    def anchor_index(self) -> int:
        return 0 if self.anchor is None else self.anchor.waypoint

    @property
    def anchor_de(self) -> PoseResult | None:
        return None if self.anchor is None else self.anchor.de

    @property
    def anchor_nlp(self) -> PoseResult | None:
        return None if self.anchor is None else self.anchor.nlp

    @property
    def waypoint_status(self) -> tuple:
        return () if self.sweep is None else self.sweep.waypoints

    @property
    def unreachable(self) -> tuple:
        if self.sweep is not None:
            return self.sweep.unreachable
        if self.anchor is not None and not self.anchor.success:
            return (Unreachable(self.anchor.waypoint, self.anchor.message),)
        return ()

    @property
    def smoothing(self) -> SmoothingResult | None:
        return None if self.smooth is None else self.smooth.smoothing

    @property
    def timing(self) -> PathTiming | None:
        return None if self.timing_stage is None else self.timing_stage.path

    @property
    def trajectory(self) -> Trajectory | None:
        return None if self.timing_stage is None else self.timing_stage.trajectory

    def timed(self) -> Trajectory:
        """The trajectory of a plan that was timed; ValueError for one that was not (renderers and
        checks of a finished plan take it from here)."""
        if self.timing_stage is None:
            raise ValueError(f"the plan was not timed: {self.message}")
        return self.timing_stage.timed()

    @property
    def nit(self) -> int:
        """NLP iterations in all."""
        a = 0 if self.anchor is None or self.anchor.nlp is None else self.anchor.nlp.nit
        return a + (0 if self.sweep is None else self.sweep.nit)

    @property
    def n_fallback(self) -> int:
        """Waypoints that needed the DE fallback."""
        return 0 if self.sweep is None else self.sweep.n_fallback

    @property
    def feed(self) -> float:
        """The requested feed [m/s] (the settings' or the path file's smallest); the time law may
        have timed the path at a slightly lower one (``timing_stage.feed``)."""
        if self.settings.feed is not None:
            return float(self.settings.feed)
        return float(np.min(self.path.feed)) if self.path.feed is not None else float("nan")

    def tool_speed(self) -> np.ndarray:
        """(K,) tool speed [m/s] per sample from the forward-kinematics tool poses."""
        if self.tool is None:
            raise ValueError(f"the plan has no tool poses: {self.message}")
        return tool_speed(self.tool, self.timed())

    @property
    def index_min(self) -> float:
        return float(np.min(self.index)) if self.index is not None else float("nan")

    @property
    def index_mean(self) -> float:
        return float(np.mean(self.index)) if self.index is not None else float("nan")
