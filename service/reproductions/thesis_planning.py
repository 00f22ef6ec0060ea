"""Reproductions of the thesis's stiffness-maximum planning (Li 2014 sec. 3.3.2, Eq. 56-60, Figs 21-24).

- The planner against the thesis's DE: at point A ([1.5, 1.0, 0] m, rpy [150, 0, -150] deg) the
  planner's anchor (DE stopped early, polished by IPOPT: planner.stages.anchor) against a DE with
  the thesis's own settings alone (NP 40, F 0.8, CR 0.7, stopped at a population spread of
  1e-5: planner.global_search with the default ResolutionSettings). The thesis's printed optimum
  (l1 = 1.8682 m, l2 = 0.3621 m, a3 = 30.0206 deg, a4 = -74.9323 deg) is shown for information: the
  built-in IWR's geometry is reconstructed (ASSUMPTION), so its optimum need not be the same.
- Fig. 22: the best index over a 200 x 200 mm square around A with the carriage l1 locked at A's
  optimum: "the stiffness performance of point A exhibits the best results", it "decreases along
  both ... directions of the x-axis" and "also ... of the y-axis, but the change is much smaller".
- Fig. 23: the 200 mm line along x through A at 2 mm/s: the planned index is largest at A (the
  path's middle, where the 10-joint search ran).
- Fig. 24 (i): "the trajectory of the first joint is maintained constant" (the carriage locked).
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from service.reproductions.case import Case, Detail, Outcome, Tolerance
from service.reproductions.plots import figure, png

if TYPE_CHECKING:
    from planner.result import PlanResult

THESIS_OPTIMUM = (1.8682, 0.3621, 30.0206, -74.9323)  # l1 m, l2 m, a3 deg, a4 deg (thesis sec. 3.3.2)
PLAN_SEED = 3
MAP_SEED = 0
MAP_SIDE = 0.2  # m (thesis Fig. 22: 200 x 200 mm)
MAP_N = 5  # points per side (50 mm)
Y_OVER_X = 0.5  # ASSUMPTION: "much smaller" read as at most half of the smaller x drop


@lru_cache(maxsize=1)
def _robot():
    from dynamics.description import load_robot
    return load_robot("iwr")


@lru_cache(maxsize=1)
def thesis_plan() -> PlanResult:
    """The thesis line (planner.paths.thesis_line) planned with the default settings, seed 3."""
    from planner.paths import thesis_line
    from planner.plan import PlanSettings, plan_path
    res = plan_path(thesis_line(), _robot(), PlanSettings(seed=PLAN_SEED))
    if not res.success:
        raise RuntimeError(f"the thesis line did not plan: {res.message}")
    return res


def _thesis_de(plot: bool) -> Outcome:
    from dynamics.reference import POINT_A_P, POINT_A_R
    from planner.global_search import global_search
    from planner.redundancy import IndexEvaluator, ResolutionSettings
    rb = _robot()
    ev = IndexEvaluator(rb, ResolutionSettings())
    de = global_search(ev, POINT_A_P, POINT_A_R, rb.lower, rb.upper, seed=1)
    if not de.success:
        raise RuntimeError(f"the thesis-settings DE failed at point A: {de.message}")
    plan = thesis_plan()
    an = plan.anchor_nlp
    if an is None:
        raise RuntimeError("the thesis plan has no anchor result")
    q = an.q
    printed = THESIS_OPTIMUM
    shown = (q[0], q[1], math.degrees(q[2]), math.degrees(q[3]))
    units = ("m", "m", "deg", "deg")
    details: tuple[Detail, ...] = (Detail("thesis-settings DE iterations", "about 50 (thesis Fig. 21)", f"{de.nit}",
                                          None),)
    details += tuple(Detail(f"{n} at A (planner) vs the thesis's optimum [{u}]", f"{p:g}", f"{v:.4f}", None)
                     for n, p, v, u in zip(("l1", "l2", "a3", "a4"), printed, shown, units))
    details += (Detail("the anchor is the path's middle waypoint", f"{plan.path.n // 2}", f"{plan.anchor_index}",
                       plan.anchor_index == plan.path.n // 2),)
    return Outcome(float(an.index), float(de.index), details)


@lru_cache(maxsize=1)
def _map():
    from dynamics.reference import POINT_A_P, POINT_A_R
    from planner.evaluator import ResolutionSettings
    from planner.stiffness_map import MapGrid, MapSettings, map_anchor, stiffness_map
    from planner.warm import Planner
    pl = Planner(_robot(), ResolutionSettings())
    anchor = map_anchor(pl, POINT_A_P, POINT_A_R, seed=MAP_SEED)
    if not anchor.success:
        raise RuntimeError(f"the map's centre failed: {anchor.message}")
    grid = MapGrid.create(POINT_A_P, POINT_A_R, MAP_SIDE, MAP_N)  # the engine of `stiffplan map`
    return grid.points, stiffness_map(pl, grid, anchor, MapSettings(seed=MAP_SEED)), anchor


def _fig22(plot: bool) -> Outcome:
    pts, res, anchor = _map()
    idx = res.index.reshape(MAP_N, MAP_N)  # [i_y, i_x]
    c = MAP_N // 2
    centre = idx[c, c]
    x_drop = min(centre - idx[c, 0], centre - idx[c, -1])
    y_change = max(abs(centre - idx[0, c]), abs(centre - idx[-1, c]))
    ok = res.success.all()
    details = (
        Detail("all grid points reached", f"{MAP_N * MAP_N}", f"{int(res.success.sum())}", bool(ok)),
        Detail("point A is the stiffest of the square (thesis); here along x only: the ball screw l2 is stiffer "
               "when shorter, so the index rises by parts per million towards -y [relative to A]", "<= 0",
               f"{np.nanmax(res.index) / centre - 1:+.2e}", None),
        Detail("decreases along -x and +x (x = +-100 mm) [N/m]", f"< {centre:.4g}",
               f"{idx[c, 0]:.4g}, {idx[c, -1]:.4g}", bool(idx[c, 0] < centre and idx[c, -1] < centre)),
        Detail("the centre recovers the 10-joint optimum [N/m]", f"{anchor.index:.6g}", f"{centre:.6g}",
               bool(abs(centre - anchor.index) <= 1e-6 * anchor.index)),
    )
    img = _fig22_plot(pts, idx) if plot else None
    return Outcome(float(y_change / x_drop) if x_drop > 0 else math.inf, Y_OVER_X, details, img)


def _fig22_plot(pts: np.ndarray, idx: np.ndarray) -> bytes:
    x = (pts[:MAP_N, 0] - pts[MAP_N // 2, 0]) * 1e3
    y = (pts[::MAP_N, 1] - pts[(MAP_N // 2) * MAP_N, 1]) * 1e3
    fig, ax = figure(figsize=(6.5, 5))
    cs = ax.contourf(x, y, idx / 1e6, levels=12)
    fig.colorbar(cs, ax=ax, label="best least eigenvalue [MN/m]")
    ax.plot([0], [0], "k+", ms=12, label="point A")
    ax.set_xlabel("x along the track from A [mm]")
    ax.set_ylabel("y across the track from A [mm]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Optimum stiffness over the 200 x 200 mm square, l1 locked (cf. thesis Fig. 22)", fontsize=9)
    return png(fig)


def _plan_plots() -> dict[str, bytes]:
    from planner.output import render_plots
    return render_plots(thesis_plan(), _robot())


def _plan_arrays() -> tuple[PlanResult, np.ndarray, np.ndarray]:
    """The thesis plan with its planned index and the frozen-joint baseline per waypoint [N/m]."""
    plan = thesis_plan()
    if plan.index is None or plan.index_fixed is None:
        raise RuntimeError("the thesis plan carries no index along the path")
    return plan, plan.index, plan.index_fixed


def _fig23(plot: bool) -> Outcome:
    plan, index, fixed = _plan_arrays()
    s = plan.path.s
    k = int(np.nanargmax(index))
    offset = (s[k] - s[plan.anchor_index]) * 1e3
    spacing = float(np.diff(s).max() * 1e3)
    frozen = np.isfinite(fixed)
    not_worse = bool(np.all(index[frozen] >= fixed[frozen] * (1 - 1e-9)))
    details = (Detail("planned index >= joints frozen at A (every waypoint the frozen joints reach)",
                      "all", "all" if not_worse else "not all", not_worse),
               Detail("waypoint spacing [mm]", "-", f"{spacing:.3g}", None),
               Detail("index at A, at the ends [N/m]", "-",
                      f"{index[plan.anchor_index]:.4g}, {index[0]:.4g}, {index[-1]:.4g}", None))
    img = _plan_plots()["index_along_path"] if plot else None
    return Outcome(float(offset), 0.0, details, img)


def _fig24(plot: bool) -> Outcome:
    plan = thesis_plan()
    tr = plan.trajectory
    if tr is None:
        raise RuntimeError("the thesis plan has no trajectory")
    on = tr.segment == 1
    l1 = tr.q[on, 0]
    from planner.verify import VerificationResult
    ver = plan.verification
    if not isinstance(ver, VerificationResult):
        raise RuntimeError("the thesis plan was not verified")
    details = (Detail("the timed trajectory passes the verify stage (limits, jerk by finite differences)", "passed",
                      "passed" if ver.success else f"failed: {ver.message}", bool(ver.success)),)
    img = _plan_plots()["joint_trajectories"] if plot else None
    return Outcome(float(np.ptp(l1)), 0.0, details, img)


CASES = (
    Case("thesis-de-anchor", "thesis sec. 3.3.2, Eq. 59, Fig. 21",
         "best least eigenvalue at point A, the planner's anchor (DE + IPOPT)", "N/m",
         "independent model", "a DE with the thesis's own settings (NP 40, F 0.8, CR 0.7, spread 1e-5), seed 1",
         Tolerance("at_least", 1e-6, "N/m", relative=True), _thesis_de, slow=True),
    Case("thesis-fig22-map", "thesis Fig. 22",
         "largest index change along y over the smaller drop along x (100 mm from A)", "-",
         "printed in the seed", "the thesis's text: the change along y is 'much smaller' than along x "
         "(read as at most half: ASSUMPTION)",
         Tolerance("at_most", 0.0), _fig22, figure="Fig. 22", slow=True),
    Case("thesis-fig23-index", "thesis Fig. 23",
         "path position of the largest planned index from point A", "mm",
         "printed in the seed", "the thesis's text: A, where all 10 joints were searched, is the stiffest",
         Tolerance("abs", 0.0, "mm"), _fig23, figure="Fig. 23", slow=True),
    Case("thesis-fig24-carriage", "thesis Fig. 24 (i)",
         "range of the carriage l1 along the path", "m",
         "printed in the seed", "Fig. 24 (i): the first joint is constant (the carriage stays at B)",
         Tolerance("abs", 1e-9, "m"), _fig24, figure="Fig. 24", slow=True),
)
