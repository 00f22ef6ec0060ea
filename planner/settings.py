"""Settings of a plan (frozen, SI units)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.compensation import CompensationSpec
from planner.evaluator import ResolutionSettings
from stiffness.indices import DEFAULT_TOOL_LOAD


# ASSUMPTION: 1 s of dwell before a cut. The legs' phase-lag loops end a jerk-limited approach
# with a tracking lag of 20-35 um on the IWR, which decays with the closed loop's time constant
# (about 0.1 s) plus a slower friction tail (3 um left after 0.8 s on the example line); a
# machine lets the axes settle at the start of a cut before the cutter engages.
DEFAULT_DWELL_S = 1.0
# ASSUMPTION: a cut reaches and leaves its feed in 1.5 s (the tool's jerk along the path limited to
# 4 feed / 1.5^2, 3.6 mm/s^3 at the example's 2 mm/s). The joints' own limits stop the example line
# within 80 ms; such a stop rings the lightly damped 40 Hz oil-column mode of the platform and the
# legs overshoot their stop by 5-8 um (a velocity step of 1 mm/s over omega_n), which with the
# tooth-frequency ripple took the tool 20 um off the path. Over 1.5 s: 9.2 um at the end, of which
# 5.5 um the ripple (on the full line; 0.4 s: 11.6 um, 0.9 s: 9.7 um).
DEFAULT_CUT_RAMP_S = 1.5

@dataclass(frozen=True)
class PlanSettings:
    """Planner settings (SI). ``None`` start/end use the description's home state."""

    index: str = "min-eig"
    tool_load: float = DEFAULT_TOOL_LOAD  # N along the tool axis (indices that use the load)
    spacing: float = 1e-3  # m between waypoints
    angle_spacing: float = float(np.radians(0.5))  # rad between waypoints
    anchor: int | None = None  # waypoint index of the global search; None: the middle one
    seed: int = 0
    # Relative tolerance of the anchor's DE. The thesis's 1e-5 polishes the optimum with DE alone
    # (about 200 generations); here IPOPT polishes it, so DE only has to find the basin. 1e-3
    # (about 80 generations) reached the same IPOPT optimum as 1e-5 at the 25 anchors of the
    # example paths (2 seeds). At 60 random tool poses around point A (+-0.3 m, +-20 deg, 3 seeds
    # each) 4 of 180 runs ended below the best optimum found: 2 in a basin of half the index, as 1e-5
    # did in the same 2 runs, and 2 within 1.3 % (1e-5: none). tests/test_planner.py checks a few poses.
    anchor_tol: float = 1e-3
    # Independent global searches at the anchor (seeds seed, seed + 1, ...), each refined by IPOPT;
    # the stiffest wins. The thesis runs one; DE at its settings can end in a basin of half the
    # index (2 of 60 random poses around point A with seed 0), which a second seed found.
    anchor_restarts: int = 1
    locked: tuple[str, ...] = ("l1",)  # joints locked at their anchor value along a cut
    # A path longer than one carriage position (one locked joint) is cut into the fewest pieces
    # that each plan with it locked; the tool stops and the carriage moves between them
    # (planner.carriage, planner.stages.pieces). False: a path beyond one position is unreachable.
    relocate: bool = True
    carriage_margin: float = 5e-3  # m: least distance of the carriage position from a waypoint's reach ends
    carriage_stride: float = 0.02  # m of path parameter between the waypoints whose reach is solved exactly
    # m of path parameter between the waypoints the sweep resolves one after another once the
    # frozen anchor joints are no longer competitive; the waypoints between them are resolved
    # together by one batched Newton step (planner.stages.sweep). 0: every waypoint one by one.
    sweep_stride: float = 4e-3
    step_prismatic: float = 0.01  # m: largest change of a prismatic joint between waypoints
    step_revolute: float = float(np.radians(2.0))  # rad: the same for revolute joints
    fallback_drop: float = 0.02  # DE fallback when the NLP's index is this fraction below its neighbour's
    fallback_popsize: int = 10  # scipy multiplier: 10 x 3 free joints = NP 30 (thesis, after the first point)
    smoothing: bool = True
    smoothing_loss: float = 0.01  # largest relative index loss traded for smoothness
    smoothing_length: float = 0.3  # m: cutoff wavelength of the smoothing (the QP's low-pass)
    feed: float | None = None  # m/s; None: the path file's feed (its smallest value)
    angle_length: float = 0.1  # m: length that converts rotation to path parameter (pure rotations)
    # m: largest distance of the timed tool from the path (planner.fidelity): the tool stops at the
    # corners whose blend would leave it, and the intervals beyond it are halved and planned again
    path_tolerance: float = 1e-5
    dt: float = 0.002  # s control period (seed 000: 2 ms)
    start: tuple[float, ...] | None = None  # full joint state (serial + legs), SI
    end: tuple[float, ...] | None = None
    approach: bool = True  # add the jerk-limited moves from start and to end
    jerk_limit: bool = True  # jerk-limited path timing (False: toppra's velocity/acceleration profile)
    verify: bool = True  # check every sample against every limit (planner.verify); False only for studies
    stroke_margin: float | None = None  # m; None: the description's value
    singularity_margin: float = 0.2
    # deflection compensation (planner.compensation.CompensationSpec): None = the path's poses
    # are commanded as they are
    compensate: CompensationSpec | None = None
    # s the tool stands still at the first path pose at the end of the approach move, the legs
    # settling before the cut (the cutter engages at the first path sample); None = DEFAULT_DWELL
    # with compensate (a machining plan), 0 without
    dwell: float | None = None
    # s the tool takes at least to reach its feed at the path's start and to stop from it at the
    # end (the path's jerk limited to 4 feed / ramp^2); None = DEFAULT_CUT_RAMP_S with compensate
    # (a machining plan), 0 without (the joints' limits alone)
    cut_ramp: float | None = None
    threads: int = 1  # 2: sweep the two directions from the anchor in parallel threads

    @property
    def dwell_s(self) -> float:
        """The dwell before the cut [s] (``dwell``; None: DEFAULT_DWELL_S for a compensated plan)."""
        if self.dwell is not None:
            return float(self.dwell)
        return DEFAULT_DWELL_S if self.compensate is not None else 0.0

    @property
    def cut_ramp_s(self) -> float:
        """The cut's start and stop ramp [s] (``cut_ramp``; None: DEFAULT_CUT_RAMP_S for a
        compensated plan, else 0)."""
        if self.cut_ramp is not None:
            return float(self.cut_ramp)
        return DEFAULT_CUT_RAMP_S if self.compensate is not None else 0.0

    def path_jerk_max(self, feed: float) -> float:
        """The tool's jerk limit along the path [m/s^3]: an S-curve from rest to ``feed`` [m/s] at
        that jerk without an acceleration plateau takes 2 sqrt(feed / J), so J = 4 feed / ramp^2
        gives the ramp (``cut_ramp_s``); inf without a ramp."""
        r = self.cut_ramp_s
        return 4.0 * float(feed) / (r * r) if r > 0 else float("inf")

    def resolution(self) -> ResolutionSettings:
        """The settings that change the model and the NLP (the warm planner's cache key)."""
        return ResolutionSettings(index=self.index, tool_load=self.tool_load, stroke_margin=self.stroke_margin,
                                  singularity_margin=self.singularity_margin)
