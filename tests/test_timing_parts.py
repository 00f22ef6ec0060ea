"""The parts of planner.timing that the path algorithms share, each against an independent route:
the chain rule of the path interpolation on a cubic polynomial timed by a closed-form law,
numpy's plain reductions for the peak ratios, and the copying concatenation for the path sampled
into the moves' padding."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from planner.timing import concatenate, jerk_limited_path, point_to_point
from planner.timing.constraints import column_abs_max
from planner.timing.interpolation import derivative_bounds, joint_spline, path_kinematics


def test_path_kinematics_of_a_cubic_polynomial_timed_by_a_closed_form_law():
    """q(s) = 1 + 2 s - 3 s^2 + 4 s^3 (a not-a-knot spline through a cubic is that cubic) and
    s(t) = t^2 / 2 + t^3: q, dq/dt = q'(s) s', d2q/dt2 = q''(s) s'^2 + q'(s) s'' in closed form."""
    knots = np.linspace(0.0, 1.0, 11)
    poly = np.array([1.0, 2.0, -3.0, 4.0])
    p = lambda s: poly[0] + poly[1] * s + poly[2] * s**2 + poly[3] * s**3  # noqa: E731
    sp = joint_spline(knots, p(knots)[:, None])
    t = np.linspace(0.0, 0.78, 2053)
    s, sd, sdd = t**2 / 2 + t**3, t + 3 * t**2, 1 + 6 * t
    q, qd, qdd = path_kinematics(sp, s, sd, sdd)
    d1, d2 = 2.0 - 6.0 * s + 12.0 * s**2, -6.0 + 24.0 * s
    np.testing.assert_allclose(q[:, 0], p(s), rtol=0, atol=1e-12)
    np.testing.assert_allclose(qd[:, 0], d1 * sd, rtol=0, atol=1e-11)
    np.testing.assert_allclose(qdd[:, 0], d2 * sd**2 + d1 * sdd, rtol=0, atol=1e-10)


def test_column_abs_max_equals_numpys_reduction():
    rng = np.random.default_rng(6)
    for K, n in ((1, 3), (409, 10), (410, 10), (50_001, 10), (5000, 1)):
        x = rng.normal(size=(K, n))
        np.testing.assert_array_equal(column_abs_max(x), np.max(np.abs(x), axis=0))
    z = np.zeros((900, 2))
    z[:, 1] = -0.0
    assert not np.any(np.signbit(column_abs_max(z)))


def test_path_sampled_into_padding_equals_the_copying_concatenation():
    """jerk_limited_path pad_rows + concatenate into_padding: the same trajectory as the
    plain concatenation, the path not copied; without padding it falls back to copying."""
    s = np.linspace(0.0, 0.05, 41)
    q = np.column_stack([0.1 + s, 0.5 - 2.0 * s**2, 0.2 + np.sin(20.0 * s) * 0.01])
    v, a, j = np.full(3, 0.3), np.full(3, 0.8), np.full(3, 4.0)
    home = np.array([0.0, 0.4, 0.1])
    approach = point_to_point(home, q[0], v, a, j)
    retreat = point_to_point(q[-1], home, v, a, j)
    pad = (len(approach.t) - 1, len(retreat.t) - 1)
    padded = jerk_limited_path(s, q, v, a, j, 0.02, pad_rows=pad)
    plain = jerk_limited_path(s, q, v, a, j, 0.02)
    assert padded.success and plain.success
    np.testing.assert_array_equal(padded.qdd, plain.qdd)
    ref = concatenate([approach, plain, retreat])
    got = concatenate([approach, padded, retreat], into_padding=True)
    assert got.q is padded.q.base and got.qdd is padded.qdd.base  # the path sampled in place
    for k in ("t", "q", "qd", "qdd", "segment", "s", "sd", "sdd"):
        np.testing.assert_array_equal(getattr(got, k), getattr(ref, k))
    fallback = concatenate([approach, plain, retreat], into_padding=True)  # nothing to fill: copies
    assert not np.shares_memory(fallback.q, plain.q)
    np.testing.assert_array_equal(fallback.q, ref.q)


def test_path_kinematics_write_into_views_of_larger_arrays():
    """``out``: the three results are the given views, the rows outside them untouched."""
    sp = CubicSpline(np.linspace(0.0, 1.0, 9), np.random.default_rng(5).normal(size=(9, 3)))
    s = np.linspace(0.0, 1.0, 301)
    sd, sdd = np.full(s.size, 0.3), np.full(s.size, -0.1)
    ref = path_kinematics(sp, s, sd, sdd)
    out = tuple(np.full((s.size + 9, 3), np.nan)[4:4 + s.size] for _ in range(3))
    res = path_kinematics(sp, s, sd, sdd, out=out)
    assert all(r is o for r, o in zip(res, out))
    for r, o in zip(ref, out):
        np.testing.assert_array_equal(o, r)
    assert np.all(np.isnan(out[0].base[:4])) and np.all(np.isnan(out[0].base[-5:]))


def test_derivative_bounds_of_a_cubic_polynomial_are_its_closed_form_maxima():
    """q(s) = s^3 on [0, 1] (the not-a-knot spline through a cubic is that cubic): on each grid
    interval [a, b] the largest |q'|, |q''|, |q'''| are 3 b^2, 6 b and 6 (monotone, at the end)."""
    knots = np.linspace(0.0, 1.0, 6)
    sp = joint_spline(knots, knots[:, None] ** 3)
    grid = np.linspace(0.0, 1.0, 11)
    b = grid[1:]
    P = derivative_bounds(sp, grid)
    np.testing.assert_allclose(P[0, :, 0], 3 * b**2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(P[1, :, 0], 6 * b, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(P[2, :, 0], 6.0, rtol=1e-9)


def test_scurve_reaches_its_end_state_within_its_limits_in_the_closed_form_time():
    """planner.timing.scurve against its definition: over L from v0 to v1 the S-curve ends at
    x0 + L with speed v1 and zero acceleration; finite differences of its dense samples stay within
    V, A, J; with room to cruise its duration is the two ramp times plus the cruise
    (L - d_up - d_down) / V (ramps of the closed-form speed_change_time, covering the mean speed
    times their time); without, the limit V is not reached and one limit binds."""
    from planner.timing.scurve import evaluate, scurve, speed_change_time

    V, A, J = 0.02, 0.05, 0.4
    for x0, L, v0, v1 in ((0.3, 0.05, 0.0, 0.0), (0.0, 0.2, 0.005, 0.012), (1.0, 0.004, 0.01, 0.0),
                          (0.0, 2e-4, 0.0, 0.0)):
        c = scurve(x0, L, v0, v1, V, A, J)
        t = np.linspace(0.0, c.duration, 20001)
        x, v, a = evaluate(c, t)
        assert abs(x[-1] - (x0 + L)) < 1e-12 and abs(v[-1] - v1) < 1e-12 and abs(a[-1]) < 1e-12
        assert x[0] == x0 and v[0] == v0 and a[0] == 0.0
        h = t[1] - t[0]
        assert np.all(np.diff(x) / h <= V * (1 + 1e-9)) and np.all(np.diff(x) >= -1e-15)
        assert np.max(np.abs(np.diff(v) / h)) <= A * (1 + 1e-6)
        assert np.max(np.abs(np.diff(a) / h)) <= J * (1 + 1e-6)
        up, down = float(speed_change_time(V - v0, A, J)), float(speed_change_time(V - v1, A, J))
        d = 0.5 * (v0 + V) * up + 0.5 * (V + v1) * down
        if d <= L:
            assert c.duration == pytest.approx(up + down + (L - d) / V, rel=1e-12)
        else:
            assert np.max(v) < V and (np.max(np.abs(a)) > 0.999 * A or np.max(np.abs(np.diff(a) / h)) > 0.999 * J)
    with pytest.raises(ValueError, match="needs"):
        scurve(0.0, 1e-6, 0.0, 0.02, V, A, J)  # too short to reach 0.02 m/s
