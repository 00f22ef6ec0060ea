"""Tests of planner.verify against closed forms (sines, whose derivatives and whose finite
differences are known exactly), Ruckig's own jerk-limited moves and the timed planner example."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dynamics.errors import LimitViolation
from dynamics.trajectory import MotionLimits, SegmentKind, Trajectory
from planner.timing import concatenate, jerk_limited_path, point_to_point, time_optimal_path
from planner.verify import Tolerances, verify_trajectory

DT = 0.002
NAMES = ("l1", "a3", "leg1")
AMP = np.array([0.05, 0.3, 0.02])  # [m, rad, m]
OMEGA = 2 * math.pi * np.array([0.5, 1.0, 2.0])  # [rad/s]
MID = np.array([1.0, 0.5, 0.7])
T_END = 4.0


def trajectory(q, dt=DT, kinds=(), segment=None) -> Trajectory:
    K = len(q)
    t = np.arange(K) * dt
    nan = np.full(K, np.nan)
    seg = np.zeros(K, int) if segment is None else segment
    return Trajectory(dt=dt, duration=float(t[-1]), t=t, q=q, qd=np.zeros_like(q), qdd=np.zeros_like(q),
                      segment=seg, s=nan, sd=nan, sdd=nan, segment_durations=np.array([t[-1]]),
                      segment_kinds=tuple(kinds))


def sine():
    t = np.arange(round(T_END / DT) + 1) * DT
    return trajectory(MID + AMP * np.sin(OMEGA * t[:, None]))


def limits(scale_pos=1.0, v=1.0, a=1.0, j=1.0) -> MotionLimits:
    """Limits equal to the closed-form peaks A w^m of the sines (times the given factors)."""
    f = lambda x: np.broadcast_to(np.asarray(x, float), (3,))  # noqa: E731
    return MotionLimits(NAMES, MID - AMP * f(scale_pos), MID + AMP * f(scale_pos), AMP * OMEGA * f(v),
                        AMP * OMEGA**2 * f(a), AMP * OMEGA**3 * f(j))


def test_sine_at_its_closed_form_limits_passes_and_ratios_match_the_difference_formula():
    r = verify_trajectory(sine(), limits(), at_rest=False)
    assert r.success, r.message
    # m-th difference of sin(w t) has amplitude (2 sin(w dt/2) / dt)^m: ratio to A w^m, up to the
    # sampling of the peak (at most a (w dt)^2 relative shortfall)
    for m, kind in ((1, "velocity"), (2, "acceleration"), (3, "jerk")):
        exact = (2 * np.sin(OMEGA * DT / 2) / (OMEGA * DT)) ** m
        np.testing.assert_allclose(r.peak(kind), exact, rtol=float(np.max(OMEGA * DT)) ** 2)
        assert np.all(r.peak(kind) <= 1.0)
    np.testing.assert_allclose(r.peak_position, 1.0, atol=1e-4)
    assert r.violations == () and r.n_violations == 0


@pytest.mark.parametrize("kind", ["position", "velocity", "acceleration", "jerk"])
def test_sine_just_above_its_limits_fails_with_the_kind_named(kind):
    factor = 0.99  # limits 1 % below the closed-form peaks
    args = {"scale_pos": 1.0, "v": 1.0, "a": 1.0, "j": 1.0}
    args[{"position": "scale_pos", "velocity": "v", "acceleration": "a", "jerk": "j"}[kind]] = factor
    r = verify_trajectory(sine(), limits(**args), at_rest=False, max_violations=10_000)
    assert not r.success and kind in r.message
    assert {v.kind for v in r.violations} == {kind}
    assert {v.joint for v in r.violations} == set(NAMES)
    assert np.all(r.peak(kind) > 1.0) and np.all(r.peak(kind) < 1.0 / factor + 1e-9)
    # each peak of |d^m sin| is one run: 2 per period over T_END, plus one for the cosines
    # (velocity, jerk) whose peaks fall on both ends t = 0 and t = T_END
    phase = {"position": 0.0, "velocity": math.pi / 2, "acceleration": 0.0, "jerk": math.pi / 2}[kind]
    m = {"position": 0, "velocity": 1, "acceleration": 2, "jerk": 3}[kind]
    per_joint = {nm: sum(v.joint == nm for v in r.violations) for nm in NAMES}
    assert per_joint == {nm: round(2 * T_END * w / (2 * math.pi)) + m % 2 for nm, w in zip(NAMES, OMEGA)}
    # the worst sample of each run sits at a peak of the closed-form derivative
    for v in r.violations:
        j = NAMES.index(v.joint)
        assert abs(math.cos(OMEGA[j] * v.time - phase)) < 2 * OMEGA[j] * DT  # within 2 samples (ends)
        if kind == "position":
            assert v.limit == pytest.approx(MID[j] + math.copysign(AMP[j] * factor, v.value - MID[j]))
            assert v.ratio == pytest.approx(abs(v.value - MID[j]) / (AMP[j] * factor))
        else:
            assert v.limit == pytest.approx(AMP[j] * OMEGA[j] ** m * factor)
            assert v.ratio == pytest.approx(abs(v.value) / v.limit)
            # odd differences are centred on a period (index = its first sample), even on a sample
            assert v.time == pytest.approx((v.index + (m % 2) / 2) * DT) or v.index in (0, len(sine().t) - 1)


def test_one_joint_one_kind_is_found_alone():
    lim = limits(a=np.array([1.0, 0.99, 1.0]))
    r = verify_trajectory(sine(), lim, at_rest=False)
    assert {(v.kind, v.joint) for v in r.violations} == {("acceleration", "a3")}
    with pytest.raises(LimitViolation, match="acceleration of a3"):
        r.raise_if_failed()


def test_tolerance_is_respected():
    # 0.05 % over the limit: inside the default acceleration tolerance 1e-3, outside 1e-4
    lim = limits(a=0.9995 * (2 * np.sin(OMEGA * DT / 2) / (OMEGA * DT)) ** 2)
    assert verify_trajectory(sine(), lim, at_rest=False).success
    r = verify_trajectory(sine(), lim, at_rest=False, tolerances=Tolerances(acceleration=1e-4))
    assert not r.success and {v.kind for v in r.violations} == {"acceleration"}


# ---------------------------------------------------------------------------- rest at the ends

V, A, J = np.array([0.05, 0.1, 0.07]), np.array([0.1, 0.2, 0.1]), np.array([1.0, 0.9, 1.0])
BIG = MotionLimits(NAMES, np.full(3, -10.0), np.full(3, 10.0), V, A, J)


def test_ruckig_rest_to_rest_move_passes_with_rest_padding_and_a_cut_off_one_fails():
    mv = point_to_point([0.0, 0.0, 0.6], [0.1, 0.3, 0.65], V, A, J, dt=DT)
    r = verify_trajectory(trajectory(mv.q), BIG)
    assert r.success, r.message
    assert max(np.max(r.peak_jerk), np.max(r.peak_acceleration)) > 0.95  # limits actually reached
    # stopped half way at full speed: the machine would have to stop within one period
    half = mv.q[: len(mv.q) // 2]
    cut = verify_trajectory(trajectory(half), BIG)
    assert not cut.success
    assert {v.kind for v in cut.violations} >= {"acceleration", "jerk"}
    assert all(v.index >= len(half) - 3 for v in cut.violations)  # all at the end
    assert verify_trajectory(trajectory(half), BIG, at_rest=False).success


# ---------------------------------------------------------------------------- the timed example

S = np.linspace(0.0, 0.2, 101)
FEED = 0.05


def curved_q(s):
    return np.stack([0.5 * s + 0.05 * np.sin(20 * s), 0.3 * np.cos(15 * s), 0.6 + 3.0 * s**2], axis=1)


@pytest.fixture(scope="module")
def timed():
    path = time_optimal_path(S, curved_q(S), V, A, FEED, dt=DT)
    assert path.success, path.message
    q0 = np.array([0.0, 0.0, 0.55])
    approach = point_to_point(q0, path.q[0], V, A, J, dt=DT)
    retreat = point_to_point(path.q[-1], q0, V, A, J, dt=DT)
    return path, concatenate([approach, path, retreat], joint_names=NAMES)


def test_timed_example_passes_position_velocity_acceleration_and_feed(timed):
    path, tr = timed
    lim = MotionLimits(NAMES, np.array([-1.0, -1.0, 0.5]), np.array([1.0, 1.0, 0.8]), V, A, J)
    # the "tool speed" of this synthetic example is ds/dt: forward differences of s on the path
    on = tr.is_kind(SegmentKind.PATH)
    speed = np.zeros(tr.n_samples - 1)
    both = on[:-1] & on[1:]
    speed[both] = np.diff(tr.s)[both] / DT
    r = verify_trajectory(tr, lim, feed=FEED, tool_speed=speed, kinds=("position", "velocity", "acceleration", "feed"))
    assert r.success, r.message
    assert r.peak_feed == pytest.approx(1.0, abs=1e-3)  # the feed binds somewhere
    # faster than the feed on the approach does not count; on the path it does
    fast = speed.copy()
    fast[~both] = 10 * FEED
    assert verify_trajectory(tr, lim, feed=FEED, tool_speed=fast, kinds=("feed",)).success
    fast[np.flatnonzero(both)[len(np.flatnonzero(both)) // 2]] = 1.01 * FEED
    bad = verify_trajectory(tr, lim, feed=FEED, tool_speed=fast, kinds=("feed",))
    assert [(v.kind, v.joint) for v in bad.violations] == [("feed", "tool")]
    assert bad.violations[0].ratio == pytest.approx(1.01)


def test_timed_example_jerk_breaks_only_on_the_acceleration_limited_path(timed):
    """toppra's profile has piecewise constant path acceleration: its jumps are real jerk
    (about da/dt per period) that the jerk-limited Ruckig moves do not have."""
    path, tr = timed
    lim = MotionLimits(NAMES, np.full(3, -10.0), np.full(3, 10.0), V, A, J)
    r = verify_trajectory(tr, lim, kinds=("jerk",), max_violations=10**6)
    assert not r.success
    on = tr.is_kind(SegmentKind.PATH)
    first, last = np.flatnonzero(on)[[0, -1]]
    assert all(first - 2 <= v.index <= last + 1 for v in r.violations)


def test_jerk_limited_timed_example_passes_every_check():
    path = jerk_limited_path(S, curved_q(S), V, A, J, FEED, dt=DT)
    assert path.success, path.message
    q0 = np.array([0.0, 0.0, 0.55])
    tr = concatenate([point_to_point(q0, path.q[0], V, A, J, dt=DT), path,
                      point_to_point(path.q[-1], q0, V, A, J, dt=DT)], joint_names=NAMES)
    lim = MotionLimits(NAMES, np.array([-1.0, -1.0, 0.5]), np.array([1.0, 1.0, 0.8]), V, A, J)
    r = verify_trajectory(tr, lim)
    assert r.success, r.message
    assert r.checked == ("position", "velocity", "acceleration", "jerk")
    assert np.max(r.peak_jerk) > 0.9
