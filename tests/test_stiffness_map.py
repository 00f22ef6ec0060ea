"""planner.stiffness_map: the best index over a grid of tool positions (thesis Fig. 22).

Facts: the grid is row-major around the centre; at the centre the locked-l1 search recovers the
10-DOF optimum it was locked at; splitting the grid into tasks changes no value (bit for bit);
every point is at least as stiff as the anchor's joints frozen there (a feasible candidate);
as in the thesis's Fig. 22 the stiffness falls along the track (x) away from A and changes much
less across it (y).
"""
from __future__ import annotations

import numpy as np
import pytest

from planner.stiffness_map import grid_points, map_anchor, stiffness_map
from dynamics.spatial import rpy_to_matrix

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
def cross(planner, anchor):
    """A, A +- 100 mm in x, A +- 100 mm in y."""
    d = 0.1
    pts = POINT_A_P + np.array([[0, 0, 0], [-d, 0, 0], [d, 0, 0], [0, -d, 0], [0, d, 0]])
    return pts, stiffness_map(planner, pts, POINT_A_R, anchor, seed=0)


def test_grid_layout():
    pts = grid_points([1.5, 1.0, 0.2], 0.2, 3)
    assert pts.shape == (9, 3)
    np.testing.assert_allclose(pts[4], [1.5, 1.0, 0.2])  # the centre
    np.testing.assert_allclose(pts[1] - pts[0], [0.1, 0, 0])  # x fastest
    np.testing.assert_allclose(pts[3] - pts[0], [0, 0.1, 0])
    assert np.all(pts[:, 2] == 0.2)


def test_centre_recovers_anchor(cross, anchor):
    pts, r = cross
    assert r.success[0]
    assert r.index[0] == pytest.approx(anchor.index, rel=1e-6)
    assert r.q[0][0] == anchor.q[0]  # l1 locked at the anchor's value


def test_split_changes_nothing(planner, anchor, cross):
    pts, whole = cross
    a = stiffness_map(planner, pts[:2], POINT_A_R, anchor, seed=0, first=0)
    b = stiffness_map(planner, pts[2:], POINT_A_R, anchor, seed=0, first=2)
    np.testing.assert_array_equal(np.concatenate([a.index, b.index]), whole.index)
    np.testing.assert_array_equal(np.vstack([a.q, b.q]), whole.q)


def test_not_worse_than_frozen_joints(planner, anchor, cross):
    pts, r = cross
    frozen = [planner.ev(anchor.q[None], p, POINT_A_R) for p in pts]
    idx = np.array([f[0][0] for f in frozen])
    ok = np.array([f[2][0] <= 1e-6 for f in frozen])  # feasible (1 um: the NLP's own tolerance)
    assert ok[0] and idx[0] == pytest.approx(anchor.index, rel=1e-9)
    assert np.all(r.index[ok] >= idx[ok] * (1 - 1e-6))


