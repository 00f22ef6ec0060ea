"""Jerk-limited path timing (planner.timing.jerk_limited_path): finite differences of the
sampled output against the limits, on synthetic paths with a closed-form optimum and on joint
paths the planner builds for the IWR (the arc example and an orientation-changing path),
including the seams with the Ruckig approach / retreat moves.

Tolerances (relative, on finite differences of the sampled positions at dt = 2 ms; at the ends
the machine is at rest, so the positions are padded with the first / last sample):
velocity 1e-6, acceleration 1e-3, jerk 1e-3, feed (ds/dt) 1e-6.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from planner.timing import concatenate, jerk_limited_path, point_to_point, time_optimal_path

DT = 0.002
TOL_V, TOL_A, TOL_J, TOL_F = 1e-6, 1e-3, 1e-3, 1e-6
EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "paths"


def padded_differences(q, dt=DT):
    """(velocity, acceleration, jerk) finite differences of q (K, n), at rest outside."""
    qp = np.concatenate([np.repeat(q[:1], 3, 0), q, np.repeat(q[-1:], 3, 0)])
    return tuple(np.diff(qp, n=m, axis=0) / dt**m for m in (1, 2, 3))


def assert_within(q, v, a, j, tol_scale=1.0):
    fv, fa, fj = padded_differences(q)
    rv, ra, rj = (np.max(np.abs(x), axis=0) / lim for x, lim in ((fv, v), (fa, a), (fj, j)))
    assert np.all(rv <= 1 + TOL_V * tol_scale), rv
    assert np.all(ra <= 1 + TOL_A), ra
    assert np.all(rj <= 1 + TOL_J), rj
    return rv, ra, rj


# ---------------------------------------------------------------------------- closed form

def scurve_time(L, V, A, J):
    """Minimum rest-to-rest time over distance L with |v| <= V, |a| <= A, |j| <= J (1-D): two
    symmetric speed ramps 0 -> v_peak -> 0 (each of time T_r, covering v_peak T_r / 2) and a
    cruise at V if the ramps fit; T_r = v/A + A/J if the acceleration limit is reached
    (v J >= A^2), else 2 sqrt(v/J)."""
    def ramp(v):
        return v / A + A / J if v * J >= A * A else 2 * math.sqrt(v / J)

    if V * ramp(V) <= L:
        return 2 * ramp(V) + (L - V * ramp(V)) / V
    lo, hi = 0.0, V  # V not reached: the peak speed with v_peak T_r(v_peak) = L
    for _ in range(200):
        vp = 0.5 * (lo + hi)
        lo, hi = (vp, hi) if vp * ramp(vp) <= L else (lo, vp)
    return 2 * ramp(lo)


@pytest.mark.parametrize("feed", [0.002, 0.05, 1.0])
def test_linear_joint_path_gives_the_closed_form_scurve_time(feed):
    """q = q0 + c s: the joint limits map to V = min(feed, v/|c|), A = a/|c|, J = j/|c| on s,
    and the time-optimal jerk-limited motion is the 1-D S-curve of closed-form duration."""
    L = 0.2
    s = np.linspace(0.0, L, 201)
    c = np.array([0.5, -2.0, 0.0, 1.0])
    q = np.array([1.0, 0.2, 0.3, 0.7]) + s[:, None] * c
    v, a, j = np.array([0.05, 0.1, 0.1, 0.2]), np.array([0.1, 0.3, 0.1, 0.5]), np.array([1.0, 2.0, 1.0, 3.0])
    r = jerk_limited_path(s, q, v, a, j, feed, dt=DT)
    assert r.success, r.message
    assert r.method == "jerk-scurve" and r.n_pieces == 1
    nz = c != 0
    T = scurve_time(L, min(feed, np.min(v[nz] / np.abs(c[nz]))), np.min(a[nz] / np.abs(c[nz])),
                    np.min(j[nz] / np.abs(c[nz])))
    assert r.duration == pytest.approx(math.ceil(T / DT - 1e-9) * DT, abs=1e-9)
    assert_within(r.q, v, a, j)


# ---------------------------------------------------------------------------- synthetic curved path

S = np.linspace(0.0, 0.2, 101)
V3 = np.array([0.05, 0.2, 0.1])
A3 = np.array([0.2, 1.0, 0.5])
J3 = np.array([2.0, 10.0, 5.0])


def curved_q(s):
    return np.stack([0.5 * s + 0.05 * np.sin(20 * s), 0.3 * np.cos(15 * s), 3.0 * s**2], axis=1)


@pytest.mark.parametrize("feed", [0.05, 0.002])
def test_curved_path_within_all_limits_and_at_rest_with_zero_acceleration(feed):
    r = jerk_limited_path(S, curved_q(S), V3, A3, J3, feed, dt=DT)
    assert r.success, r.message
    rv, ra, rj = assert_within(r.q, V3, A3, J3)
    assert max(rv.max(), ra.max(), rj.max(), np.max(np.diff(r.s)) / DT / feed) > 0.93  # a limit binds
    assert np.all(np.diff(r.s) / DT <= feed * (1 + TOL_F))
    np.testing.assert_allclose(r.q[[0, -1]], curved_q(S[[0, -1]]), atol=1e-12)
    assert r.sd[0] == 0 and r.sd[-1] == 0 and abs(r.sdd[0]) < 1e-12 and abs(r.sdd[-1]) < 1e-12
    np.testing.assert_allclose(r.peak_ratio_j, rj, rtol=1e-9)


def test_seams_with_ruckig_moves_are_jerk_limited():
    path = jerk_limited_path(S, curved_q(S), V3, A3, J3, 0.05, dt=DT)
    home = np.array([0.0, 0.1, -0.05])
    segs = [point_to_point(home, path.q[0], V3, A3, J3, dt=DT), path,
            point_to_point(path.q[-1], home, V3, A3, J3, dt=DT)]
    tr = concatenate(segs)
    assert_within(tr.q, V3, A3, J3)
    # at each seam: the acceleration is zero on both sides, so the jerk stays bounded there
    for k in np.flatnonzero(np.diff(tr.segment)):
        window = tr.q[k - 4:k + 6]
        jerk = np.diff(window, n=3, axis=0) / DT**3
        assert np.all(np.abs(jerk) <= J3 * (1 + TOL_J))


def test_the_toppra_timing_is_not_jerk_limited():
    a = time_optimal_path(S, curved_q(S), V3, A3, 0.05, dt=DT)
    assert a.method == "toppra" and a.j_max is None and a.peak_ratio_j is None
    # the acceleration-only profile is not jerk-limited: its acceleration jumps
    jerk = padded_differences(a.q)[2]
    assert np.max(np.abs(jerk) / J3) > 10


def test_j_max_validation():
    with pytest.raises(ValueError, match=r"j_max\[1\]"):
        jerk_limited_path(S, curved_q(S), V3, A3, [1.0, -1.0, 1.0], 0.05)


# ---------------------------------------------------------------------------- the IWR, planned paths

@pytest.fixture(scope="module")
def planned(robot):
    """q(s) of the planner (smoothing on) for the arc example and an orientation-changing path."""
    from planner.paths import ToolPath, discretise, load_path
    from planner.plan import PlanSettings, path_parameter, plan_path

    a = np.array([1.5, 1.0, 0.0])
    rpy = np.radians([150.0, 0.0, -150.0])
    turn = discretise(ToolPath.from_poses(np.stack([a - [0.02, 0, 0], a + [0.02, 0, 0]]),
                                          np.stack([rpy, rpy + np.radians([8.0, 5.0, 0.0])]), 0.002, source="turn"))
    out = {}
    for name, path in (("arc", load_path(EXAMPLES / "arc_example.json")), ("turn", turn)):
        res = plan_path(path, robot, PlanSettings(seed=3, smoothing=True))
        assert res.success, res.message
        out[name] = (res, path_parameter(res.path, PlanSettings().angle_length), np.hstack([res.q, res.legs]))
    return out


@pytest.mark.parametrize("name", ["arc", "turn"])
@pytest.mark.parametrize("feed", [0.002, 0.02])
def test_planned_paths_jerk_limited_with_seams(robot, kin, planned, name, feed):
    lim = robot.limits()
    res, s, Q = planned[name]
    r = jerk_limited_path(s, Q, lim.velocity, lim.acceleration, lim.jerk, feed, dt=DT)
    assert r.success, r.message
    home = np.asarray(robot.home, float)
    segs = [point_to_point(home, Q[0], lim.velocity, lim.acceleration, lim.jerk, dt=DT), r,
            point_to_point(Q[-1], home, lim.velocity, lim.acceleration, lim.jerk, dt=DT)]
    tr = concatenate(segs)
    rv, ra, rj = assert_within(tr.q, lim.velocity, lim.acceleration, lim.jerk)
    assert rj.max() > 0.9  # the jerk limit binds
    assert np.all(tr.q >= lim.lower - 1e-9) and np.all(tr.q <= lim.upper + 1e-9)
    assert np.all(np.diff(r.s) / DT <= feed * (1 + TOL_F))
    # tool speed from the forward kinematics of the sampled joints at about 200 path samples; the
    # path parameter also counts rotation (angle_length), so the tool's linear speed <= ds/dt
    on = np.flatnonzero(tr.segment == 1)
    on = on[::max(1, on.size // 200)]
    tool = np.array([_tool(robot, kin, tr.q[k])[1] for k in on])
    speed = np.linalg.norm(np.diff(tool, axis=0), axis=1) / (np.diff(on) * DT)
    assert speed.max() <= feed * (1 + 1e-3)
    if name == "arc":
        assert speed.max() >= 0.99 * feed  # the feed is reached


def _tool(robot, kin, q):
    from dynamics import stewart
    from dynamics.kinematics import serial_fk

    R4, p4 = serial_fk(kin.serial, q[:4])
    fk = stewart.forward_kinematics(robot.stewart.a, robot.stewart.b, q[4:])
    assert fk.success, fk.message
    R5 = R4 @ fk.R
    return R5, p4 + R4 @ fk.p + R5 @ np.asarray(robot.tool.origin)


def test_too_coarse_bound_grid_is_repaired_by_retries():
    """With 3 gridpoints the derivative bounds come from 9 points only and underestimate the
    path's curvature: the check on the sampled output fails and shrunk limits repair it."""
    r = jerk_limited_path(S, curved_q(S), V3, A3, J3, 0.05, dt=DT, grid_points=3)
    assert r.success, r.message
    assert r.n_tries > 1
    assert np.any(r.j_max_used < J3) or np.any(r.a_max_used < A3) or np.any(r.v_max_used < V3)
    assert_within(r.q, V3, A3, J3)
