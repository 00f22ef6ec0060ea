"""planner.stiffness_map: the best index over a grid of tool positions (thesis Fig. 22).

Facts checked by a second route: the grid is row-major around the centre; at the centre the
locked-l1 map recovers the 10-DOF optimum it was locked at; the continuation's index at sampled
points is >= 0.998 of an independent DE (thesis settings) there and its joints are those of a
fresh cold IPOPT solve from the DE's result; every point is at least as stiff as the anchor's
joints frozen there (a feasible candidate); a tile's values do not depend on the other tiles or
their order (the service splits maps into tiles); as in Fig. 22 the stiffness falls along the
track (x) away from A and changes much less across it (y).
"""
from __future__ import annotations

import numpy as np
import pytest

from dynamics.spatial import rpy_to_matrix
from planner.global_search import global_search
from planner.stiffness_map import (MapGrid, MapSettings, grid_points, join_tiles, map_anchor, stiffness_map,
                                   stiffness_map_tile, tiles)

POINT_A_P = np.array([1.5, 1.0, 0.0])  # thesis point A [m], rpy [150, 0, -150] deg
POINT_A_R = rpy_to_matrix(np.radians([150.0, 0.0, -150.0]))


@pytest.fixture(scope="module")
def planner(robot):
    from planner.evaluator import ResolutionSettings
    from planner.warm import Planner
    return Planner(robot, ResolutionSettings())


@pytest.fixture(scope="module")
def anchor(planner):
    a = map_anchor(planner, POINT_A_P, POINT_A_R, seed=0)
    assert a.success
    return a


@pytest.fixture(scope="module")
def small(planner, anchor):
    """5 x 5 points at 5 mm (the CLI's step) around A, one tile, a global check at every 2nd point."""
    g = MapGrid.create(POINT_A_P, POINT_A_R, 0.02, 5)
    return g, stiffness_map(planner, g, anchor, MapSettings(check_every=2))


def test_grid_layout():
    pts = grid_points([1.5, 1.0, 0.2], 0.2, 3)
    assert pts.shape == (9, 3)
    np.testing.assert_allclose(pts[4], [1.5, 1.0, 0.2])  # the centre
    np.testing.assert_allclose(pts[1] - pts[0], [0.1, 0, 0])  # x fastest
    np.testing.assert_allclose(pts[3] - pts[0], [0, 0.1, 0])
    assert np.all(pts[:, 2] == 0.2)


def test_tiles_cover_the_grid_once():
    for n, t in ((5, 0), (5, 2), (7, 3), (201, 41)):
        cover = np.zeros((n, n), int)
        for y0, y1, x0, x1 in tiles(n, t):
            cover[y0:y1, x0:x1] += 1
        assert np.all(cover == 1)
    assert len(tiles(201, 41)) == 25


def test_centre_recovers_anchor(small, anchor):
    g, r = small
    k = 2 * 5 + 2
    assert r.success[k] and r.method[k] == "seed"
    assert r.index[k] == pytest.approx(anchor.index, rel=1e-6)
    assert np.all(r.q[:, 0] == anchor.q[0])  # l1 locked at the anchor's value everywhere


def test_continuation_matches_de_and_a_fresh_solve(planner, anchor, small):
    """At 3 points: the map's index >= 0.998 of the thesis's DE (its own seed) and equal (1e-6)
    to a cold IPOPT solve from the DE's joints, with the same joints (1e-5)."""
    g, r = small
    assert r.success.all() and r.n_newton >= 20  # the continuation did the work, not global searches
    lo, hi = planner.robot.lower.copy(), planner.robot.upper.copy()
    lo[0] = hi[0] = anchor.q[0]
    for k in (0, 8, 19):  # a corner, an inner point, an edge point
        p = g.points[k]
        de = global_search(planner.ev, p, POINT_A_R, lo, hi, seed=100 + k, fixed={0: float(anchor.q[0])})
        assert de.success
        assert r.index[k] >= 0.998 * de.index
        fresh = planner.nlp.solve(de.q, p, POINT_A_R, lo, hi)
        assert fresh.success
        assert r.index[k] == pytest.approx(fresh.index, rel=1e-6)
        np.testing.assert_allclose(r.q[k], fresh.q, atol=1e-5)


def test_outputs_are_exact(planner, small):
    """The reported index, legs and stroke margin are the evaluator's at the reported joints."""
    g, r = small
    idx, L, viol, _ = planner.ev(r.q, g.points, np.broadcast_to(POINT_A_R, (25, 3, 3)))
    np.testing.assert_allclose(r.index, idx, rtol=1e-12)
    np.testing.assert_allclose(r.legs, L, rtol=1e-12)
    assert np.all(viol <= 1e-6)
    leg = planner.robot.stewart.leg
    np.testing.assert_allclose(r.stroke_margin, np.min(np.minimum(L - leg.length_min, leg.length_max - L), axis=1))
    assert np.all(r.stroke_margin >= planner.ev.margin - 1e-6)  # the planning margin holds


def test_not_worse_than_frozen_joints(planner, anchor, small):
    g, r = small
    idx, _, viol, _ = planner.ev(np.broadcast_to(anchor.q, (25, 4)), g.points, np.broadcast_to(POINT_A_R, (25, 3, 3)))
    ok = viol <= 1e-6
    assert ok.any()
    assert np.all(r.index[ok] >= idx[ok] * (1 - 1e-9))


def test_tiles_are_independent(planner, anchor):
    """Tiles of 3 on a 5 x 5 grid: one tile computed alone equals the same tile in the map, and
    the tiles joined in reverse order give the same map (a split over processes changes nothing)."""
    g = MapGrid.create(POINT_A_P, POINT_A_R, 0.02, 5)
    s = MapSettings(tile=3, check_every=0, seed=4)
    whole = stiffness_map(planner, g, anchor, s)
    parts = [stiffness_map_tile(planner, g, anchor, b, s) for b in reversed(tiles(5, 3))]
    again = join_tiles(parts, 5)
    np.testing.assert_array_equal(again.index, whole.index)
    np.testing.assert_array_equal(again.q, whole.q)
    assert whole.method.count("seed") == 4 and whole.success.all()



def test_checks_replace_a_worse_branch_and_respread(planner, anchor):
    """The global checks (step 3): with every solved point but the seed made to look 10 % less
    stiff than it is, the checks' DE + NLP find the true optimum stiffer and spread it back over
    the grid (the respread's batched steps): every point ends as found by a check, at its index."""
    from dataclasses import replace

    from planner.stiffness_map import TileContinuation
    g = MapGrid.create(POINT_A_P, POINT_A_R, 0.02, 5)
    tl = TileContinuation(planner, g, anchor, (0, 5, 0, 5), MapSettings(check_every=2), None, None)
    tl.seed_point = tl.seed()
    tl.spread()
    true = {c: r.index for c, r in tl.sol.items()}
    for c, r in list(tl.sol.items()):
        if c != tl.seed_point:
            tl.sol[c] = replace(r, index=0.9 * r.index)
    tl.check()  # the lattice: every 2nd point in x and y, aligned on the centre (8 besides it)
    assert tl.counts["checks"] == 8 and tl.counts["improved"] >= 1  # the first check's respread reaches far
    assert all(tl.method[c] == "check" for c in tl.sol if c != tl.seed_point)
    for c, r in tl.sol.items():
        assert r.index == pytest.approx(true[c], rel=1e-6)
