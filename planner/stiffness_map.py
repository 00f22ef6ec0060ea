"""Stiffness map: the best index over a grid of tool positions (thesis sec. 3.3.2, Fig. 22).

Thesis, Fig. 22: the workspace around point A (a 200 x 200 mm square centred on A, tool height
and orientation held as at A) is searched with DE for the best stiffness (objective Eq. 60)
with the carriage l1 locked at its value of the 10-DOF optimum at A ("the other points are
searched for in joint spaces of 9 degrees of freedom due to the fixed carriage position").

The thesis runs one DE per grid point. Here the optimum is followed over the grid instead
(issue 19 item 3): neighbouring grid points have neighbouring optima, so

1. each tile of the grid (the whole grid by default) is seeded at its point nearest the centre:
   the anchor's joints refined by the NLP there (at the centre itself that is the anchor), and
   outside the centre's tile also a DE refined by the NLP; the stiffer wins;
2. the solution spreads from solved points to their 4-neighbours, one front at a time: each
   front's points take one batched Newton KKT step (:meth:`planner.nlp.NLPRefiner.continuation_batch`)
   from the linear extrapolation of two solved points in line (primal and dual), grouped by the
   active set of their predecessor; a point whose step does not verify, or loses more than
   ``fallback_drop`` of its predecessor's index, takes warm IPOPT from the predecessor, and a DE
   (+ NLP) where that fails;
3. a sparse lattice of global searches (DE + NLP, ``check_every`` points apart, aligned on the
   tile's seed; by default half the tile's side: its corners and edge midpoints) catches local
   optima: where a check is stiffer than the continuation, its solution spreads again over the
   points it improves (the same batched steps, kept only where they are stiffer).

Every random step is seeded by the map's seed plus the point's global number, and a tile's
result depends only on the grid, the tile and the seed: splitting the tiles over processes
(the service, Dask) changes no value. The indices are re-evaluated exactly at the end.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dynamics import interrupt
from dynamics.errors import Cancelled
from planner.global_search import global_search
from planner.pose import PoseResult, WarmStart

if TYPE_CHECKING:
    from planner.warm import Planner

_NEIGHBOURS = ((0, 1), (0, -1), (1, 0), (-1, 0))
_IMPROVES = 1e-6  # relative: a check or a re-spread replaces a point only when this much stiffer


@dataclass(frozen=True)
class MapGrid:
    """An n x n grid of side ``size`` [m] centred on ``center`` [m] in the global x-y plane, the
    tool height and orientation ``R`` held (thesis Fig. 22). Point k = i_y * n + i_x (x fastest)."""

    center: tuple[float, float, float]
    R: tuple[tuple[float, ...], ...]
    size: float
    n: int

    @classmethod
    def create(cls, center: np.ndarray | list[float], R: np.ndarray, size: float, n: int) -> MapGrid:
        if n < 1:
            raise ValueError(f"grid: {n} points per side must be >= 1")
        c = tuple(float(v) for v in np.asarray(center, float).ravel()[:3])
        Rt = tuple(tuple(float(v) for v in row) for row in np.asarray(R, float))
        return cls((c[0], c[1], c[2]), Rt, float(size), int(n))

    @property
    def rotation(self) -> np.ndarray:
        return np.array(self.R)

    @property
    def points(self) -> np.ndarray:
        """(n*n, 3) tool positions [m], row-major."""
        return grid_points(np.array(self.center), self.size, self.n)

    @property
    def centre_index(self) -> tuple[int, int]:
        """(i_y, i_x) of the point nearest the centre (the centre itself for odd n)."""
        return (self.n - 1) // 2, (self.n - 1) // 2


@dataclass(frozen=True)
class MapSettings:
    """How the map is computed. ``tile``: points per side of a square tile (0: the whole grid
    in one tile); ``check_every``: grid spacing of the global checks in points, aligned on the
    tile's seed (0: none; None: half the tile's longer side, i.e. a 3 x 3 lattice: the corners and
    the edge midpoints of a centred tile);
    ``check_tol``: scipy's relative tolerance of a check's DE (the NLP polishes its result, so the
    basin suffices); ``fallback_drop``: the index fraction a Newton step may lose against its
    predecessor before it counts as failed (as planner.settings.PlanSettings.fallback_drop);
    ``popsize``: the DE's population multiplier (thesis: NP = 30 for the 3 free joints)."""

    seed: int = 0
    tile: int = 0
    check_every: int | None = None
    check_tol: float = 1e-3
    fallback_drop: float = 0.02
    popsize: int = 10


@dataclass(frozen=True)
class MapAnchor:
    """The 10-DOF optimum at the map's centre (point A): its joints [SI] and index."""

    success: bool
    message: str
    q: np.ndarray
    index: float
    locked: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class StiffnessMapResult:
    """Per point (M, row-major over the points computed): the best index (NaN where unreachable),
    the joints (M, n) SI, the legs (M, 6) m, the least leg stroke margin (M,) m (to the nearer
    stroke end), success, and how each point was found ("seed", "newton", "ipopt", "de",
    "check"; "unreachable"). Counts of each step and the evaluations; wall time [s]."""

    points: np.ndarray  # (M,) global grid numbers
    index: np.ndarray
    q: np.ndarray
    legs: np.ndarray
    stroke_margin: np.ndarray
    success: np.ndarray
    method: tuple[str, ...]
    message: str
    nfev: int
    n_newton: int
    n_ipopt: int
    n_de: int
    n_checks: int
    n_improved: int
    time_s: float

    def counts(self) -> dict[str, int]:
        return {"points": int(len(self.points)), "reachable": int(self.success.sum()), "newton": self.n_newton,
                "ipopt": self.n_ipopt, "de": self.n_de, "checks": self.n_checks, "improved_by_checks":
                self.n_improved, "index_evaluations": self.nfev}


def grid_points(center: np.ndarray | list[float], size: float, n: int) -> np.ndarray:
    """(n*n, 3) tool positions [m] of an n x n grid of side ``size`` [m] centred on ``center``
    in the global x-y plane (z held); row-major: x varies fastest (point k = i_y * n + i_x)."""
    if n < 1:
        raise ValueError(f"grid: {n} points per side must be >= 1")
    c = np.asarray(center, float)
    off = np.linspace(-size / 2, size / 2, n) if n > 1 else np.zeros(1)
    X, Y = np.meshgrid(c[0] + off, c[1] + off)
    return np.column_stack([X.ravel(), Y.ravel(), np.full(n * n, c[2])])


def tiles(n: int, tile: int) -> list[tuple[int, int, int, int]]:
    """The square tiles (iy0, iy1, ix0, ix1) (half-open) of an n x n grid, ``tile`` points per
    side (0 or >= n: one tile), row-major; the last tile of a row or column may be smaller."""
    t = n if tile <= 0 or tile >= n else tile
    edges = [(a, min(a + t, n)) for a in range(0, n, t)]
    return [(y0, y1, x0, x1) for y0, y1 in edges for x0, x1 in edges]


def map_anchor(planner: Planner, p_center: np.ndarray, R: np.ndarray, seed: int,
               locked: tuple[str, ...] = ("l1",), values: Mapping[str, float] | None = None) -> MapAnchor:
    """DE over the serial joints at the centre, refined by the NLP (thesis Fig. 21): over all
    of them (the 10-DOF optimum the thesis locks l1 at), except the locked joints that
    ``values`` gives a value [m, rad] for, which are held there."""
    rb = planner.robot
    names = rb.joint_names
    values = dict(values or {})
    fixed = {names.index(nm): float(v) for nm, v in values.items()}
    lo, hi = rb.lower.copy(), rb.upper.copy()
    for k, v in fixed.items():
        lo[k] = hi[k] = v
    p = np.asarray(p_center, float)
    de = global_search(planner.ev, p, R, lo, hi, seed=seed, fixed=fixed)
    if not de.success:
        return MapAnchor(False, f"centre unreachable: {de.message}", de.q, float("nan"), locked)
    an = planner.nlp.solve(de.q, p, R, lo, hi)
    best = an if (an.success and an.index >= de.index) else de
    return MapAnchor(True, best.message, best.q, float(best.index), locked)


class TileContinuation:
    """The continuation over one tile (module docstring, steps 1-3), its mutable working state:
    ``sol`` {(i_y, i_x) in the tile: PoseResult}, ``method`` (how each was found), ``counts``,
    ``seed_point``. :func:`stiffness_map_tile` runs it and returns the frozen result; the steps
    are public for tests that start step 3 from a doctored state."""

    def __init__(self, planner: Planner, grid: MapGrid, anchor: MapAnchor, box: tuple[int, int, int, int],
                 settings: MapSettings, cancel: Callable[[], bool] | None,
                 progress: Callable[[int, int], None] | None):
        self.pl, self.grid, self.anchor, self.s = planner, grid, anchor, settings
        self.cancel, self.progress = cancel, progress
        rb = planner.robot
        names = rb.joint_names
        self.fixed = {names.index(nm): float(anchor.q[names.index(nm)]) for nm in anchor.locked}
        self.lo, self.hi = rb.lower.copy(), rb.upper.copy()
        for k, v in self.fixed.items():
            self.lo[k] = self.hi[k] = v
        self.y0, self.y1, self.x0, self.x1 = box
        self.ny, self.nx = self.y1 - self.y0, self.x1 - self.x0
        pts = grid.points.reshape(grid.n, grid.n, 3)
        self.P = pts[self.y0:self.y1, self.x0:self.x1]
        self.R = grid.rotation
        self.sol: dict[tuple[int, int], PoseResult] = {}
        self.method: dict[tuple[int, int], str] = {}
        self.tried: set[tuple[int, int]] = set()
        self.counts = {"newton": 0, "ipopt": 0, "de": 0, "checks": 0, "improved": 0}
        self.seed_point: tuple[int, int] = (0, 0)  # set by seed()

    # -- helpers ---------------------------------------------------------------------------
    def _inside(self, c: tuple[int, int]) -> bool:
        return 0 <= c[0] < self.ny and 0 <= c[1] < self.nx

    def _seed_of(self, c: tuple[int, int]) -> int:
        return self.s.seed + (self.y0 + c[0]) * self.grid.n + (self.x0 + c[1])

    def _tick(self) -> None:
        """Between fronts and checks: stop on a signal or a cancelled job; report progress."""
        interrupt.check()  # a Newton front calls no solver that would check it
        if self.cancel is not None and self.cancel():
            raise Cancelled("stiffness map cancelled")
        if self.progress is not None:
            self.progress(len(self.tried), self.ny * self.nx)

    def _global(self, c: tuple[int, int], tol: float | None = None) -> list[PoseResult]:
        """DE over the free joints (thesis Eq. 60, seeded by the point), refined by the NLP."""
        p = self.P[c]
        de = global_search(self.pl.ev, p, self.R, self.lo, self.hi, seed=self._seed_of(c), popsize=self.s.popsize,
                           fixed=dict(self.fixed), tol=tol)
        self.counts["de"] += 1
        out = [de] if de.success else []
        if de.success:
            r = self.pl.nlp.solve(de.q, p, self.R, self.lo, self.hi)
            self.counts["ipopt"] += 1
            if r.success:
                out.append(r)
        return out

    def _set(self, c: tuple[int, int], r: PoseResult, how: str) -> None:
        self.sol[c] = r
        self.method[c] = how

    # -- step 1: the seed ------------------------------------------------------------------
    def seed(self) -> tuple[int, int]:
        """Solve the tile's point nearest the grid's centre (returns it)."""
        cy, cx = self.grid.centre_index
        c = (min(max(cy - self.y0, 0), self.ny - 1), min(max(cx - self.x0, 0), self.nx - 1))
        p = self.P[c]
        cands = []
        r = self.pl.nlp.solve(self.anchor.q, p, self.R, self.lo, self.hi)
        self.counts["ipopt"] += 1
        if r.success:
            cands.append(r)
        at_centre = (self.y0 + c[0], self.x0 + c[1]) == (cy, cx) and self.grid.n % 2 == 1
        if not at_centre:  # the anchor's joints are the 9-DOF optimum at the centre only
            cands += self._global(c)
        self.tried.add(c)
        if cands:
            self._set(c, max(cands, key=lambda x: x.index), "seed")
        return c

    # -- step 2: spreading -----------------------------------------------------------------
    def _predecessor(self, c: tuple[int, int], among: dict) -> list[tuple[PoseResult, WarmStart]] | None:
        """A solved neighbour a of c and the solved points beyond it in line (b, then d) that
        share a's active set, each with its primal-dual point: [a], [a, b] or [a, b, d] for a
        constant, linear or quadratic predictor."""
        nlp = self.pl.nlp
        best: list[tuple[PoseResult, WarmStart]] | None = None
        for dy, dx in _NEIGHBOURS:
            chain: list[tuple[PoseResult, WarmStart]] = []
            first: tuple | None = None
            for k in (1, 2, 3):
                r = among.get((c[0] + k * dy, c[1] + k * dx))
                if r is None or r.warm is None:
                    break
                act = nlp.active_set(r.warm)
                if first is not None and act != first:
                    break
                first = act if first is None else first
                chain.append((r, r.warm))
            if chain and (best is None or len(chain) > len(best)):
                best = chain
        return best

    def _steps(self, front: list[tuple[int, int]], among: dict) -> dict[tuple[int, int], PoseResult | None]:
        """One batched Newton step at each point of ``front`` from its predecessors in ``among``
        (extrapolated, primal and dual); {point: result or None (did not verify or lost more than
        fallback_drop)}."""
        nlp = self.pl.nlp
        groups: dict = {}
        for c in front:
            chain = self._predecessor(c, among)
            if chain is not None:
                groups.setdefault(nlp.active_set(chain[0][1]), []).append((c, chain))
        out: dict[tuple[int, int], PoseResult | None] = {c: None for c in front}
        # the predictor's weights on a, b, d (equally spaced, in line): constant, linear, quadratic
        weights = {1: (1.0,), 2: (2.0, -1.0), 3: (3.0, -3.0, 1.0)}
        for members in groups.values():
            like = members[0][1][0][1]
            x0 = [sum(w * ws.x for w, (_, ws) in zip(weights[len(ch)], ch)) for _, ch in members]
            l0 = [sum(w * ws.lam_g for w, (_, ws) in zip(weights[len(ch)], ch)) for _, ch in members]
            m = len(members)
            P = np.array([self.P[c] for c, _ in members])
            ok, res = nlp.continuation_batch(np.array(x0), np.array(l0), like, P, np.broadcast_to(self.R, (m, 3, 3)),
                                             np.broadcast_to(self.lo, (m, self.lo.size)),
                                             np.broadcast_to(self.hi, (m, self.hi.size)))
            for (c, ch), r in zip(members, res):
                if r is not None and r.index >= (1.0 - self.s.fallback_drop) * ch[0][0].index:
                    out[c] = r
        return out

    def spread(self) -> None:
        """Step 2 over the whole tile: fronts of the unsolved 4-neighbours of solved points."""
        while len(self.tried) < self.ny * self.nx:
            front = sorted({(c[0] + dy, c[1] + dx) for c in self.sol for dy, dx in _NEIGHBOURS}
                           - self.tried - {c for c in self.sol})
            front = [c for c in front if self._inside(c)]
            if not front:  # the rest is cut off by unreachable points: a global search at the nearest
                c = min(((iy, ix) for iy in range(self.ny) for ix in range(self.nx) if (iy, ix) not in self.tried),
                        key=lambda c: abs(c[0] - self.seed_point[0]) + abs(c[1] - self.seed_point[1]))
                self.tried.add(c)
                cands = self._global(c)
                if cands:
                    self._set(c, max(cands, key=lambda x: x.index), "de")
                continue
            steps = self._steps(front, self.sol)
            for c in front:
                self.tried.add(c)
                r = steps[c]
                if r is not None:
                    self.counts["newton"] += 1
                    self._set(c, r, "newton")
                else:
                    self._fallback(c)
            self._tick()

    def _fallback(self, c: tuple[int, int]) -> None:
        """Warm IPOPT from the predecessor; where it fails (or there is none), DE + NLP (the
        stiffest success wins). A large index change between neighbours is real on a map (the
        index falls away from the centre), so IPOPT's success is not second-guessed here: the
        global checks catch a lost basin."""
        chain = self._predecessor(c, self.sol)
        cands: list[PoseResult] = []
        how = "ipopt"
        if chain is not None:
            ra, wa = chain[0]
            r = self.pl.nlp.solve(ra.q, self.P[c], self.R, self.lo, self.hi, warm=wa, exact=False)
            self.counts["ipopt"] += 1
            if r.success:
                cands.append(r)
            else:
                cands += self._global(c)
                how = "de"
        else:
            cands += self._global(c)
            how = "de"
        if cands:
            self._set(c, max(cands, key=lambda x: x.index), how)

    # -- step 3: the global checks ---------------------------------------------------------
    def check(self) -> None:
        """DE + NLP on the lattice of points ``check_every`` apart, aligned on the tile's seed (so a
        tile's checks depend on the tile only); a stiffer result spreads over the points it improves."""
        k = self.s.check_every
        if k is None:
            k = max(1, (max(self.ny, self.nx) - 1) // 2)
        if k <= 0:
            return
        cy, cx = self.seed_point
        lattice = [(iy, ix) for iy in range(self.ny) for ix in range(self.nx)
                   if (iy - cy) % k == 0 and (ix - cx) % k == 0 and (iy, ix) != self.seed_point]
        for c in lattice:
            self._tick()
            self.counts["checks"] += 1
            cands = self._global(c, tol=self.s.check_tol)
            if not cands:
                continue
            best = max(cands, key=lambda x: x.index)
            cur = self.sol.get(c)
            if cur is not None and best.index <= cur.index * (1.0 + _IMPROVES):
                continue
            self._set(c, best, "check")
            self.counts["improved"] += 1
            self._respread(c)

    def _respread(self, start: tuple[int, int]) -> None:
        """Spread from ``start`` over the points where the new branch is stiffer (step 3)."""
        branch = {start: self.sol[start]}
        done = {start}
        while True:
            front = sorted({(c[0] + dy, c[1] + dx) for c in branch for dy, dx in _NEIGHBOURS} - done)
            front = [c for c in front if self._inside(c)]
            if not front:
                return
            steps = self._steps(front, branch)
            done.update(front)
            grew = False
            for c in front:
                r, cur = steps[c], self.sol.get(c)
                if r is not None and (cur is None or r.index > cur.index * (1.0 + _IMPROVES)):
                    branch[c] = r
                    self._set(c, r, "check")
                    self.counts["newton"] += 1
                    grew = True
            if not grew:
                return

    def run(self) -> None:
        self.seed_point = self.seed()
        self._tick()
        self.spread()
        self.check()


def stiffness_map_tile(planner: Planner, grid: MapGrid, anchor: MapAnchor, box: tuple[int, int, int, int],
                       settings: MapSettings, cancel: Callable[[], bool] | None = None,
                       progress: Callable[[int, int], None] | None = None) -> StiffnessMapResult:
    """The best index at every point of one tile ``box`` = (iy0, iy1, ix0, ix1) of ``grid``
    with the ``anchor.locked`` joints at the anchor's values (module docstring, steps 1-3).
    ``cancel()`` returning True stops between fronts (dynamics.errors.Cancelled);
    ``progress(done, total)`` reports the tile's points tried."""
    t0 = time.perf_counter()
    nfev0 = planner.ev.nfev
    tl = TileContinuation(planner, grid, anchor, box, settings, cancel, progress)
    tl.run()
    n, nq = grid.n, planner.robot.n_serial
    cells = [(iy, ix) for iy in range(tl.ny) for ix in range(tl.nx)]
    ids = np.array([(tl.y0 + iy) * n + tl.x0 + ix for iy, ix in cells], int)
    ok = np.array([c in tl.sol for c in cells], bool)
    Q = np.full((len(cells), nq), np.nan)
    for k, c in enumerate(cells):
        if ok[k]:
            Q[k] = tl.sol[c].q
    idx = np.full(len(cells), np.nan)
    legs = np.full((len(cells), 6), np.nan)
    if ok.any():
        # the exact index of the joints found (the Newton steps carry the epigraph's value)
        P = tl.P.reshape(-1, 3)[ok]
        ix, L, viol, _ = planner.ev(Q[ok], P, np.broadcast_to(tl.R, (int(ok.sum()), 3, 3)))
        good = (viol <= 1e-6) & np.isfinite(ix)  # 1 um: the NLP's own feasibility tolerance
        sel = np.flatnonzero(ok)
        idx[sel[good]], legs[sel] = ix[good], L
        ok[sel[~good]] = False
        Q[sel[~good]] = np.nan
    leg = planner.robot.stewart.leg
    margin = np.min(np.minimum(legs - leg.length_min, leg.length_max - legs), axis=1)
    methods = tuple(tl.method[c] if ok[k] else "unreachable" for k, c in enumerate(cells))
    n_bad = int(len(cells) - ok.sum())
    msg = f"{len(cells)} points, {n_bad} unreachable" if n_bad else f"{len(cells)} points"
    cnt = tl.counts
    return StiffnessMapResult(ids, idx, Q, legs, margin, ok, methods, msg, planner.ev.nfev - nfev0, cnt["newton"],
                              cnt["ipopt"], cnt["de"], cnt["checks"], cnt["improved"], time.perf_counter() - t0)


def join_tiles(parts: list[StiffnessMapResult], n: int) -> StiffnessMapResult:
    """Tiles (any order) -> one result over the n x n grid, row-major (all points present)."""
    ids = np.concatenate([p.points for p in parts])
    order = np.argsort(ids, kind="stable")
    if not np.array_equal(ids[order], np.arange(n * n)):
        raise ValueError("join_tiles: the tiles do not cover the grid exactly once")
    meth = [m for p in parts for m in p.method]
    ok = np.concatenate([p.success for p in parts])[order]
    n_bad = int(len(ok) - ok.sum())
    return StiffnessMapResult(
        ids[order], np.concatenate([p.index for p in parts])[order], np.vstack([p.q for p in parts])[order],
        np.vstack([p.legs for p in parts])[order], np.concatenate([p.stroke_margin for p in parts])[order], ok,
        tuple(meth[k] for k in order), f"{n * n} points, {n_bad} unreachable" if n_bad else f"{n * n} points",
        sum(p.nfev for p in parts), sum(p.n_newton for p in parts), sum(p.n_ipopt for p in parts),
        sum(p.n_de for p in parts), sum(p.n_checks for p in parts), sum(p.n_improved for p in parts),
        sum(p.time_s for p in parts))


def stiffness_map(planner: Planner, grid: MapGrid, anchor: MapAnchor, settings: MapSettings,
                  cancel: Callable[[], bool] | None = None,
                  progress: Callable[[int, int], None] | None = None) -> StiffnessMapResult:
    """Every tile of ``grid`` in turn on one planner, joined (module docstring)."""
    total = grid.n * grid.n
    parts: list[StiffnessMapResult] = []
    for box in tiles(grid.n, settings.tile):
        base = sum(len(p.points) for p in parts)
        prog = None if progress is None else (lambda d, t, base=base: progress(base + d, total))
        parts.append(stiffness_map_tile(planner, grid, anchor, box, settings, cancel, prog))
    return join_tiles(parts, grid.n)
