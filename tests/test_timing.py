"""Tests of planner.timing: checks by routes independent of the implementation
(finite differences of the sampled output, scipy splines, closed-form minimum times)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from planner.timing import concatenate, point_to_point, time_optimal_path

DT = 0.002
L = 0.2  # [m] path length
S = np.linspace(0.0, L, 101)
V = np.array([0.05, 0.2, 0.1])  # [m/s, rad/s, m/s]
A = np.array([0.2, 1.0, 0.5])  # [m/s^2, rad/s^2, m/s^2]
J = np.array([2.0, 10.0, 5.0])  # [m/s^3, rad/s^3, m/s^3]
FEED = 0.05  # [m/s]


def curved_q(s):
    """Smooth nonlinear 3-joint path q(s): prismatic [m], revolute [rad], prismatic [m]."""
    return np.stack([0.5 * s + 0.05 * np.sin(20 * s), 0.3 * np.cos(15 * s), 3.0 * s**2], axis=1)


@pytest.fixture(scope="module")
def curved():
    return time_optimal_path(S, curved_q(S), V, A, FEED, dt=DT)


def fd_vel(x, dt=DT):
    return np.diff(x, axis=0) / dt


def fd_acc(x, dt=DT):
    return (x[2:] - 2 * x[1:-1] + x[:-2]) / dt**2


# ---------------------------------------------------------------------------- path timing


def test_curved_path_respects_all_limits_by_finite_differences(curved):
    r = curved
    assert r.success, r.message
    assert r.n_tries >= 1
    assert np.allclose(np.diff(r.t), DT, atol=1e-12, rtol=0) and r.t[0] == 0.0
    assert r.duration == pytest.approx(r.t[-1])
    # velocity: forward and central differences of the sampled q, and the analytic qd
    assert np.all(np.abs(fd_vel(r.q)) <= V * (1 + 1e-6))
    assert np.all(np.abs((r.q[2:] - r.q[:-2]) / (2 * DT)) <= V * (1 + 1e-6))
    assert np.all(np.abs(r.qd) <= V * (1 + 1e-6))
    # acceleration: central second differences
    assert np.all(np.abs(fd_acc(r.q)) <= A * (1 + 1e-3))
    # feed
    assert np.all(fd_vel(r.s) <= FEED * (1 + 1e-6))
    assert np.all(r.sd <= FEED * (1 + 1e-6))
    # some limit is actually active (the timing is not trivially slow)
    peaks = np.concatenate([np.max(np.abs(r.qd), 0) / V, np.max(np.abs(fd_acc(r.q)), 0) / A, [r.sd.max() / FEED]])
    assert peaks.max() > 0.99


def test_curved_path_starts_and_ends_at_rest(curved):
    r = curved
    assert r.s[0] == 0.0 and r.s[-1] == L
    assert r.sd[0] == 0.0 and r.sd[-1] == 0.0
    assert np.all(r.qd[0] == 0.0) and np.all(r.qd[-1] == 0.0)
    # from rest with |qdd| <= a the first / last step cannot exceed a dt^2 / 2
    assert np.all(np.abs(r.q[1] - r.q[0]) <= 0.5 * A * DT**2 * (1 + 1e-3))
    assert np.all(np.abs(r.q[-1] - r.q[-2]) <= 0.5 * A * DT**2 * (1 + 1e-3))
    assert np.all(np.diff(r.s) >= 0.0)


def test_sampled_q_lies_on_spline_and_reproduces_waypoints(curved):
    r = curved
    qw = curved_q(S)
    spline = CubicSpline(S, qw, bc_type="not-a-knot")
    np.testing.assert_allclose(r.q, spline(r.s), rtol=0, atol=1e-12)
    # analytic qd agrees with the central difference within sup|qdd| * dt / 2 <= a dt
    central = (r.q[2:] - r.q[:-2]) / (2 * DT)
    assert np.all(np.abs(central - r.qd[1:-1]) <= A * DT)
    # q at the sample nearest each waypoint is within one period of travel of it
    k = np.argmin(np.abs(r.s[:, None] - S[None, :]), axis=0)
    assert np.all(np.abs(r.q[k] - qw) <= V * DT * (1 + 1e-6))
    np.testing.assert_allclose(r.q[0], qw[0], atol=1e-15)
    np.testing.assert_allclose(r.q[-1], qw[-1], atol=1e-12)


def straight_line(u):
    return np.outer(S, np.asarray(u, dtype=float))


def trapezoid_time(length, v, a):
    """Closed-form rest-to-rest minimum time with |v| <= v, |a| <= a (length > v^2/a)."""
    assert length > v**2 / a
    return length / v + v / a


def test_feed_binding_duration_is_length_over_feed():
    u = np.array([1.0, 0.5, -0.25])
    v, a, feed = np.array([1.0, 1.0, 1.0]), np.array([0.5, 0.5, 0.5]), 0.02
    r = time_optimal_path(S, straight_line(u), v, a, feed, dt=DT)
    assert r.success, r.message
    a_path = np.min(a / np.abs(u))  # 0.5 m/s^2, path acceleration allowed by the joints
    assert r.duration == pytest.approx(trapezoid_time(L, feed, a_path), rel=0.01)
    assert r.duration == pytest.approx(L / feed, rel=0.03)
    assert r.sd.max() == pytest.approx(feed, rel=1e-3)


def test_joint_velocity_binding_gives_trapezoid_minimum_time():
    u = np.array([1.0, 4.0, 0.5])  # joint 1 travels 0.8 rad, the binding one
    v, a, feed = np.array([1.0, 0.2, 1.0]), np.array([10.0, 0.4, 10.0]), 1.0
    r = time_optimal_path(S, straight_line(u), v, a, feed, dt=DT)
    assert r.success, r.message
    expected = trapezoid_time(u[1] * L, v[1], a[1])  # 0.8/0.2 + 0.2/0.4 = 4.5 s
    assert r.duration == pytest.approx(expected, rel=0.02)
    assert r.duration >= expected * (1 - 1e-3)  # cannot beat the minimum time
    assert np.max(np.abs(r.qd[:, 1])) == pytest.approx(v[1], rel=1e-3)


def test_locked_joint_with_infinite_velocity_limit():
    q = curved_q(S)
    q[:, 1] = 0.7  # locked joint
    v = np.array([0.05, np.inf, 0.1])
    r = time_optimal_path(S, q, v, A, FEED, dt=DT)
    assert r.success, r.message
    np.testing.assert_allclose(r.q[:, 1], 0.7, atol=1e-12)
    assert np.all(np.abs(fd_vel(r.q)) <= v * (1 + 1e-6))
    assert np.all(np.abs(fd_acc(r.q)) <= A * (1 + 1e-3))


def test_coarse_grid_is_repaired_by_retries():
    r = time_optimal_path(S, curved_q(S), V, A, FEED, dt=DT, grid_points=50)
    assert r.success, r.message
    assert np.all(np.abs(fd_vel(r.q)) <= V * (1 + 1e-6))
    assert np.all(np.abs(fd_acc(r.q)) <= A * (1 + 1e-3))
    assert np.all(r.v_max_used <= V) and np.all(r.a_max_used <= A)


def test_path_input_validation():
    q = curved_q(S)
    with pytest.raises(ValueError, match="strictly increasing"):
        time_optimal_path(S[::-1], q, V, A, FEED)
    with pytest.raises(ValueError, match=r"a_max\[2\]"):
        time_optimal_path(S, q, V, [0.2, 1.0, 0.0], FEED)
    with pytest.raises(ValueError, match="path_speed_max"):
        time_optimal_path(S, q, V, A, -1.0)


# ---------------------------------------------------------------------------- ruckig


def test_p2p_reaches_final_state_within_limits_and_synchronised():
    q0, q1 = np.array([0.0, 0.0, 0.0]), np.array([0.3, -0.2, 0.1])
    v0, v1 = np.array([0.02, 0.0, 0.0]), np.array([0.0, 0.05, 0.0])
    r = point_to_point(q0, q1, V, A, J, dt=DT, v0=v0, v1=v1)
    assert r.success, r.message
    np.testing.assert_allclose(r.q[0], q0, atol=1e-12)
    np.testing.assert_allclose(r.qd[0], v0, atol=1e-12)
    np.testing.assert_allclose(r.q[-1], q1, rtol=0, atol=1e-8)
    np.testing.assert_allclose(r.qd[-1], v1, rtol=0, atol=1e-8)
    np.testing.assert_allclose(r.qdd[-1], 0.0, rtol=0, atol=1e-8)
    assert np.allclose(np.diff(r.t), DT, atol=1e-12, rtol=0)
    assert np.all(np.abs(fd_vel(r.qdd)) <= J * (1 + 1e-3))  # jerk
    assert np.all(np.abs(fd_acc(r.q)) <= A * (1 + 1e-3))
    assert np.all(np.abs(fd_vel(r.q)) <= V * (1 + 1e-6))


def test_p2p_rest_to_rest_dofs_are_time_synchronised():
    q0, q1 = np.zeros(3), np.array([0.3, -0.05, 0.01])
    r = point_to_point(q0, q1, V, A, J, dt=DT)
    assert r.success, r.message
    for j in range(3):  # every joint is still travelling near the common end time
        moving = np.abs(r.q[:, j] - q1[j]) > 1e-3 * abs(q1[j])
        assert r.t[np.flatnonzero(moving)[-1]] > 0.9 * r.duration


def test_p2p_duration_matches_seven_phase_closed_form():
    D, v, a, j = 1.0, 0.5, 1.0, 10.0  # reaches a (v >= a^2/j) and v (D >= v (v/a + a/j))
    r = point_to_point([0.0], [D], [v], [a], [j], dt=DT)
    assert r.success, r.message
    T = D / v + v / a + a / j  # 2.6 s
    assert T - 1e-9 <= r.duration <= T + DT + 1e-9
    assert np.max(np.abs(r.qd)) == pytest.approx(v, rel=1e-3)
    assert np.max(np.abs(r.qdd)) == pytest.approx(a, rel=1e-3)


def test_p2p_null_move():
    q = np.array([0.1, 0.5, 0.2])
    r = point_to_point(q, q, V, A, J, dt=DT)
    assert r.success and r.duration == 0.0
    assert r.t.shape == (1,) and r.q.shape == (1, 3)
    np.testing.assert_array_equal(r.q[0], q)


def test_p2p_input_validation_names_joint():
    q = np.zeros(3)
    with pytest.raises(ValueError, match=r"j_max\[1\] = 0\.0"):
        point_to_point(q, q + 0.1, V, A, [1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match=r"v_max\[2\] = -1\.0"):
        point_to_point(q, q + 0.1, [1.0, 1.0, -1.0], A, J)
    with pytest.raises(ValueError, match=r"q1\[1\] = nan"):
        point_to_point(q, [0.0, np.nan, 0.0], V, A, J)
    with pytest.raises(ValueError, match=r"a_max\[0\] = inf"):
        point_to_point(q, q + 0.1, V, [np.inf, 1.0, 1.0], J)


# ---------------------------------------------------------------------------- concatenation


def test_concatenation_is_continuous(curved):
    home = np.array([0.1, 0.5, 0.2])
    approach = point_to_point(home, curved.q[0], V, A, J, dt=DT)
    retreat = point_to_point(curved.q[-1], home, V, A, J, dt=DT)
    tr = concatenate([approach, curved, retreat])

    n_in = approach.t.size + curved.t.size + retreat.t.size
    assert tr.t.size == n_in - 2  # one sample per seam
    assert np.allclose(np.diff(tr.t), DT, atol=1e-9, rtol=0)  # continuous, no duplicates
    assert tr.duration == pytest.approx(approach.duration + curved.duration + retreat.duration, abs=1e-9)
    assert np.all(np.diff(tr.segment) >= 0) and set(tr.segment) == {0, 1, 2}
    # the path segment keeps all its samples with s, sd; NaN elsewhere
    on_path = tr.segment == 1
    assert np.array_equal(np.isnan(tr.s), ~on_path) and np.array_equal(np.isnan(tr.sd), ~on_path)
    np.testing.assert_array_equal(tr.s[on_path], curved.s)
    np.testing.assert_array_equal(tr.q[on_path], curved.q)
    # positions continuous everywhere, limits hold across the seams too
    assert np.all(np.abs(fd_vel(tr.q)) <= V * (1 + 1e-6))
    assert np.all(np.abs(fd_acc(tr.q)) <= A * (1 + 1e-3))
    np.testing.assert_allclose(tr.q[0], home, atol=1e-12)
    np.testing.assert_allclose(tr.q[-1], home, atol=1e-8)


def test_concatenation_rejects_position_gap(curved):
    home = np.array([0.1, 0.5, 0.2])
    approach = point_to_point(home, curved.q[0] + 1e-6, V, A, J, dt=DT)
    with pytest.raises(ValueError, match="position discontinuity"):
        concatenate([approach, curved])
