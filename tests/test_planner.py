"""Planner on the thesis case (200 mm line through point A at 2 mm/s): checks by independent routes."""
import json

import numpy as np
import pytest
from scipy.optimize import minimize

from dynamics import stewart
from dynamics.kinematics import serial_fk
from dynamics.spatial import rotation_angle, rpy_to_matrix
from planner.paths import thesis_line
from planner.plan import PlanSettings, plan_path
from planner.redundancy import IndexEvaluator, ResolutionSettings
from dynamics.reference import POINT_A_P, POINT_A_R


@pytest.fixture(scope="module")
def planned(robot):
    res = plan_path(thesis_line(), robot, PlanSettings(seed=3))
    assert res.success, res.message
    return res


def test_forward_kinematics_reproduces_waypoints(robot, kin, planned):
    """pinocchio serial FK + numerical Stewart FK (Newton) of the planned joints give the tool path."""
    st = robot.stewart
    Rt = rpy_to_matrix(robot.tool.rpy)
    pt = np.asarray(robot.tool.origin)
    wp = planned.path
    for k in range(wp.n):
        R4, p4 = serial_fk(kin.serial, planned.q[k])
        fk = stewart.forward_kinematics(st.a, st.b, planned.legs[k])
        assert fk.success, fk.message
        R5, p5 = R4 @ fk.R, p4 + R4 @ fk.p
        Rtool, ptool = R5 @ Rt, p5 + R5 @ pt
        assert np.linalg.norm(ptool - wp.positions[k]) < 1e-6
        assert rotation_angle(Rtool, wp.rotations[k]) < 1e-6


def test_joints_and_legs_within_limits(robot, planned):
    q = planned.q
    assert np.all(q >= robot.lower - 1e-12) and np.all(q <= robot.upper + 1e-12)
    tq = planned.trajectory.q
    assert np.all(tq[:, :4] >= robot.lower - 1e-9) and np.all(tq[:, :4] <= robot.upper + 1e-9)
    leg = robot.stewart.leg
    m = robot.stewart.stroke_margin
    assert planned.legs.min() >= leg.length_min + m - 1e-6
    assert planned.legs.max() <= leg.length_max - m + 1e-6
    assert tq[:, 4:].min() >= leg.length_min and tq[:, 4:].max() <= leg.length_max
    # the carriage is locked along the path (thesis: track not accurate enough while machining)
    on = planned.trajectory.segment == 1
    assert np.ptp(tq[on, 0]) < 1e-9


def test_timed_trajectory_respects_limits_by_finite_differences(robot, kin, planned):
    tr = planned.trajectory
    dt = tr.dt
    assert np.allclose(np.diff(tr.t), dt)
    vmax = np.array([j.vmax for j in robot.serial.joints] + [robot.leg_speed_max] * 6)
    amax = np.array([j.amax for j in robot.serial.joints] + [robot.leg_motion.acceleration_max] * 6)
    v = np.diff(tr.q, axis=0) / dt
    a = (tr.q[2:] - 2 * tr.q[1:-1] + tr.q[:-2]) / dt**2
    assert np.all(np.abs(v) <= vmax * (1 + 1e-6))
    assert np.all(np.abs(a) <= amax * (1 + 2e-3))
    # feed: tool speed from the forward kinematics of the sampled joints (every 25th sample)
    on = np.flatnonzero(tr.segment == 1)[::25]
    pts = []
    for k in on:
        R4, p4 = serial_fk(kin.serial, tr.q[k, :4])
        fk = stewart.forward_kinematics(robot.stewart.a, robot.stewart.b, tr.q[k, 4:])
        R5 = R4 @ fk.R
        pts.append(p4 + R4 @ fk.p + R5 @ np.asarray(robot.tool.origin))
    speed = np.linalg.norm(np.diff(pts, axis=0), axis=1) / (np.diff(on) * dt)
    assert speed.max() <= 0.002 * (1 + 1e-3)
    assert speed.max() >= 0.002 * 0.99  # the feed is actually reached
    # starts and ends at rest, at the home state
    np.testing.assert_allclose(tr.q[0], robot.home, atol=1e-9)
    np.testing.assert_allclose(tr.qd[[0, -1]], 0, atol=1e-9)


def test_index_at_least_frozen_anchor(planned):
    fixed = planned.index_fixed
    ok = np.isfinite(fixed)
    assert ok.sum() > 10
    assert np.all(planned.index[ok] >= fixed[ok] * (1 - 1e-9))
    # and the smoothing lost at most the allowed 1 % anywhere
    assert np.all(planned.index >= planned.index_resolved * (1 - 0.01 - 1e-9))


def test_anchor_matches_dense_independent_search(robot, planned):
    """Point A: DE + NLP vs a dense random search of the 4-D joint box polished by Nelder-Mead."""
    ev = IndexEvaluator(robot, ResolutionSettings())
    rng = np.random.default_rng(11)
    lo, hi = robot.lower, robot.upper
    best = []
    for _ in range(10):
        Q = lo + rng.random((40000, 4)) * (hi - lo)
        idx, _, viol, _ = ev(Q, POINT_A_P, POINT_A_R)
        idx = np.where(viol == 0, idx, -np.inf)
        top = np.argsort(idx)[-4:]
        best += [(idx[t], Q[t]) for t in top]
    best.sort(key=lambda b: -b[0])

    def f(x):
        idx, _, viol, _ = ev(x[None], POINT_A_P, POINT_A_R)
        return -idx[0] / 1e6 + 1e3 * viol[0] + 1e3 * np.sum(np.maximum(lo - x, 0) + np.maximum(x - hi, 0))

    dense = max(-minimize(f, x0, method="Nelder-Mead", options={"xatol": 1e-7, "fatol": 1e-10, "maxiter": 4000}).fun
                for _, x0 in best[:6]) * 1e6
    anchor = planned.anchor_nlp
    assert planned.anchor_index == planned.path.n // 2
    np.testing.assert_allclose(planned.path.positions[planned.anchor_index], POINT_A_P, atol=1e-12)
    assert anchor.index >= 0.999 * dense
    # the stiffest redundant choice at A lies strictly inside the joint ranges (robot design check)
    assert np.all(anchor.q > lo + 1e-3) and np.all(anchor.q < hi - 1e-3)


def test_unreachable_waypoints_reported_and_nothing_written(tmp_path):
    from typer.testing import CliRunner
    from service.cli import app
    p = tmp_path / "far.csv"
    rows = ["x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s"]
    # a 1 m line across the track: beyond y = 1.6 m no carriage position reaches it (a line along the
    # track is no longer unreachable: the carriage is relocated between pieces, tests/test_relocation.py)
    for y in np.linspace(1000, 2000, 101):
        rows.append(f"1500,{y},0,150,0,-150,2")
    p.write_text("\n".join(rows) + "\n")
    out = tmp_path / "traj.csv"
    r = CliRunner().invoke(app, ["plan", str(p), "--out", str(out), "--plots", str(tmp_path / "plots"),
                                 "--spacing", "10"])
    assert r.exit_code == 2
    text = r.output
    assert "waypoint" in text and "nothing written" in text
    assert "Traceback" not in text
    assert not out.exists() and not out.with_suffix(".json").exists() and not (tmp_path / "plots").exists()


def test_cli_plan_json_and_files(tmp_path):
    from typer.testing import CliRunner
    from service.cli import app
    out = tmp_path / "t.csv"
    r = CliRunner().invoke(app, ["plan", "examples/paths/thesis_line.csv", "--out", str(out), "--spacing", "5",
                                 "--seed", "2", "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    for key in ("waypoints", "anchor_joints", "index_min", "index_mean", "duration_s", "plan_time_s", "success"):
        assert key in summary
    assert summary["success"] and summary["waypoints"] == 41
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["seed"] == 2 and meta["robot"] == "iwr" and meta["package_versions"]["casadi"]
    assert len(meta["robot_description"]["sha256"]) == 64 and meta["settings"]["index"] == "min-eig"
    assert len(meta["waypoints"]) == 41 and all(w["status"] for w in meta["waypoints"])
    header = out.read_text().splitlines()[0].split(",")  # the header is the first line
    assert header[:3] == ["t_s", "segment", "s_m"] and "index" in header and "leg6_margin_m" in header
    assert {"x_m", "yaw_rad", "tool_speed_m_s", "feed_m_s", "a4_rad_s2", "leg6_m_s2"} <= set(header)


def _short_line(n=11):
    from planner.paths import ToolPath
    x = np.linspace(1.49, 1.51, n)
    pos = np.column_stack([x, np.full(n, 1.0), np.zeros(n)])
    rpy = np.tile(np.radians([150.0, 0.0, -150.0]), (n, 1))
    return ToolPath.from_poses(pos, rpy, feed=0.002, source="short")


@pytest.mark.parametrize("index", ["translational", "deflection"])
def test_other_indices_plan_and_improve_on_frozen(robot, index):
    res = plan_path(_short_line(), robot, PlanSettings(index=index, spacing=2e-3, seed=1))
    assert res.success, res.message
    ok = np.isfinite(res.index_fixed)
    assert np.all(res.index[ok] >= res.index_fixed[ok] * (1 - 1e-9))
    assert res.anchor_nlp.index >= res.anchor_de.index * (1 - 1e-9)  # the NLP refines the DE result


def test_de_fallback_path(robot):
    """Force the fallback at every waypoint: DE (+NLP) must give at least the NLP's index."""
    path = _short_line(6)
    plain = plan_path(path, robot, PlanSettings(spacing=4e-3, seed=1, smoothing=False))
    forced = plan_path(path, robot, PlanSettings(spacing=4e-3, seed=1, smoothing=False, fallback_drop=-1.0))
    assert forced.success and forced.n_fallback == path.n - 1
    assert all(w.status for w in forced.waypoint_status)  # every waypoint says how its solver ended
    assert np.all(forced.index >= plain.index * (1 - 1e-6))


def test_singularity_margin_held(robot, planned):
    st = robot.stewart
    from dynamics.kinematics import build_model
    sm = build_model(robot)
    nominal = stewart.singularity_measure(st.a, st.b, np.eye(3),
                                          stewart.nominal_pose(st.a, st.b, st.leg.length_min + st.leg.stroke / 2))
    Rt = rpy_to_matrix(robot.tool.rpy)
    for k in range(0, planned.path.n, 20):
        R4, p4 = serial_fk(sm, planned.q[k])
        R5 = planned.path.rotations[k] @ Rt.T
        p5 = planned.path.positions[k] - R5 @ np.asarray(robot.tool.origin)
        d = stewart.singularity_measure(st.a, st.b, R4.T @ R5, R4.T @ (p5 - p4))
        assert d / nominal >= 0.2 - 1e-6


def test_cli_start_state_used_and_checked(tmp_path):
    from typer.testing import CliRunner
    from service.cli import app
    out = tmp_path / "t.csv"
    start = "1.7,0.3,30,-70,0.6,0.6,0.6,0.6,0.6,0.6"
    r = CliRunner().invoke(app, ["plan", "examples/paths/thesis_line.csv", "--out", str(out), "--spacing", "10",
                                 "--start", start])
    assert r.exit_code == 0, r.output
    lines = out.read_text().splitlines()
    cols = lines[0].split(",")
    first = np.array(lines[1].split(","), float)[[cols.index(n) for n in
                                                   ("l1_m", "l2_m", "a3_rad", "a4_rad", *(f"leg{i}_m" for i in range(1, 7)))]]
    np.testing.assert_allclose(first, [1.7, 0.3, np.radians(30), np.radians(-70)] + [0.6] * 6, atol=1e-9)
    r = CliRunner().invoke(app, ["plan", "examples/paths/thesis_line.csv", "--out", str(tmp_path / "u.csv"),
                                 "--start", "1.7,0.3,30,-70,0.6,0.6,0.6,0.6,0.6,0.95"])
    assert r.exit_code == 2 and "leg6" in r.output and not (tmp_path / "u.csv").exists()


def test_newton_continuation_matches_ipopt(robot):
    """The sweep's Newton corrector and a cold IPOPT solve reach the same optimum (second method)."""
    from planner.redundancy import NLPRefiner
    ev = IndexEvaluator(robot, ResolutionSettings())
    nlp = NLPRefiner(ev)
    path = _short_line(5)
    lo, hi = robot.lower.copy(), robot.upper.copy()
    a = nlp.solve(np.array([1.749, 0.356, np.radians(28.8), np.radians(-77.1)]), path.positions[2],
                  path.rotations[2], lo, hi)
    assert a.success
    lo[0] = hi[0] = a.q[0]
    prev, prev2 = a, None
    for k in (3, 4):
        r = nlp.solve_continuation(prev.warm, prev2.warm if prev2 else None, path.positions[k], path.rotations[k],
                                   lo, hi)
        assert r is not None and r.status == "Newton_Converged"
        cold = nlp.solve(r.q + np.array([0, 0.003, 0.01, -0.01]), path.positions[k], path.rotations[k], lo, hi)
        idx_newton = ev(r.q[None], path.positions[k], path.rotations[k])[0][0]
        assert idx_newton == pytest.approx(cold.index, rel=1e-6)
        np.testing.assert_allclose(r.q, cold.q, atol=2e-4)
        prev2, prev = prev, PoseResult_from(r, idx_newton)


def PoseResult_from(r, idx):
    from planner.redundancy import PoseResult
    return PoseResult(True, r.message, r.q, float(idx), r.legs, r.method, warm=r.warm)


def test_parallel_sweep_gives_the_same_plan(robot):
    path = _short_line(9)
    one = plan_path(path, robot, PlanSettings(spacing=2.5e-3, seed=4, threads=1))
    two = plan_path(path, robot, PlanSettings(spacing=2.5e-3, seed=4, threads=2))
    assert one.success and two.success
    np.testing.assert_allclose(one.q, two.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(one.index, two.index, rtol=1e-12)


def test_path_with_changing_orientation(robot, kin):
    """A 40 mm line with the tool turning 4 deg in yaw: planned joints reproduce every waypoint."""
    from planner.paths import ToolPath
    n = 5
    pos = np.column_stack([np.linspace(1.48, 1.52, n), np.full(n, 1.0), np.zeros(n)])
    rpy = np.column_stack([np.full(n, np.radians(150)), np.zeros(n), np.radians(np.linspace(-152, -148, n))])
    res = plan_path(ToolPath.from_poses(pos, rpy, feed=0.002), robot, PlanSettings(seed=2))
    assert res.success, res.message
    assert res.path.n >= 9  # 0.5 deg angle spacing governs (4 deg -> 8 steps)
    st = robot.stewart
    for k in range(res.path.n):
        R4, p4 = serial_fk(kin.serial, res.q[k])
        fk = stewart.forward_kinematics(st.a, st.b, res.legs[k])
        R5 = R4 @ fk.R
        ptool = p4 + R4 @ fk.p + R5 @ np.asarray(robot.tool.origin)
        assert np.linalg.norm(ptool - res.path.positions[k]) < 1e-6
        assert rotation_angle(R5 @ rpy_to_matrix(robot.tool.rpy), res.path.rotations[k]) < 1e-6


def test_loose_anchor_tolerance_reaches_the_thesis_tolerance_optimum(robot):
    """The anchor's DE stops at PlanSettings.anchor_tol and IPOPT polishes: at random tool poses
    around point A it reaches the same optimum as DE at the thesis's 1e-5 polished the same way."""
    from planner.global_search import global_search
    from planner.redundancy import NLPRefiner
    ev = IndexEvaluator(robot, ResolutionSettings())
    nlp = NLPRefiner(ev)
    rng = np.random.default_rng(5)
    tol = PlanSettings().anchor_tol
    assert tol > ev.settings.de_tol
    done = 0
    while done < 3:
        P = POINT_A_P + rng.uniform(-0.3, 0.3, 3)
        R = rpy_to_matrix(rng.uniform(-0.35, 0.35, 3)) @ POINT_A_R
        out = []
        for t in (None, tol):
            de = global_search(ev, P, R, robot.lower, robot.upper, seed=1, tol=t)
            if not de.success:
                break
            an = nlp.solve(de.q, P, R, robot.lower, robot.upper)
            out.append((de.nit, max(an.index if an.success else -np.inf, de.index)))
        if len(out) < 2:
            continue
        done += 1
        (nit_tight, tight), (nit_loose, loose) = out
        assert loose == pytest.approx(tight, rel=1e-6)
        assert nit_loose < nit_tight


def test_strided_sweep_with_batched_gaps_equals_the_one_by_one_sweep(robot):
    """The sweep resolving every 4th waypoint in sequence and the ones between by one batched
    Newton step reaches the same optimum at every waypoint as resolving them one by one."""
    from planner.stages import sweep as sw
    from planner.stages.anchor import resolve_anchor
    from planner.stages.problem import make_problem
    from planner.warm import Planner
    from planner.paths import discretise
    path = discretise(thesis_line(), 1e-3, np.radians(0.5))
    out = {}
    planner = Planner(robot, PlanSettings().resolution())
    for length in (0.0, 4e-3):
        s = PlanSettings(sweep_stride=length)
        prob = make_problem(path, robot, s)
        anchor = resolve_anchor(planner, prob)
        assert sw.sweep_stride(prob) == (1 if length == 0 else 4)
        out[length] = sw.sweep(sw.SweepContext.create(planner, prob, anchor), anchor)
    one, batched = out[0.0], out[4e-3]
    assert one.success and batched.success
    np.testing.assert_allclose(batched.q, one.q, atol=1e-7)
    np.testing.assert_allclose(batched.index, one.index, rtol=1e-8)


def test_batched_newton_step_matches_the_single_steps(robot):
    """NLPRefiner.continuation_batch from points interpolated between two solved waypoints 4 apart
    (their IPOPT solutions from the sweep's joints: the warm starts) verifies at every waypoint
    between them and equals the one-by-one sweep's Newton/IPOPT solutions."""
    from planner.paths import discretise
    from planner.stages import sweep as sw
    from planner.stages.anchor import resolve_anchor
    from planner.stages.problem import make_problem
    from planner.warm import Planner
    path = discretise(thesis_line(), 1e-3, np.radians(0.5))
    s = PlanSettings(sweep_stride=0.0)
    planner = Planner(robot, s.resolution())
    prob = make_problem(path, robot, s)
    anchor = resolve_anchor(planner, prob)
    ctx = sw.SweepContext.create(planner, prob, anchor)
    swept = sw.sweep(ctx, anchor)  # sweep_stride 0: every waypoint one by one
    assert swept.success and swept.q is not None and swept.index is not None
    k0, k1 = 130, 134

    def solved(k):
        q = swept.q[k]
        r = planner.nlp.solve(q, prob.positions[k], prob.rotations[k], np.maximum(ctx.lower, q - prob.step),
                              np.minimum(ctx.upper, q + prob.step))
        assert r.success and r.warm is not None
        np.testing.assert_allclose(r.q, q, atol=1e-7)  # the sweep's optimum
        return r.warm

    w0, w1 = solved(k0), solved(k1)
    f = (np.arange(k0 + 1, k1) - k0)[:, None] / (k1 - k0)
    x0, l0 = (1 - f) * w0.x + f * w1.x, (1 - f) * w0.lam_g + f * w1.lam_g
    js = np.arange(k0 + 1, k1)
    lo = np.maximum(ctx.lower, x0[:, :4] - prob.step)
    hi = np.minimum(ctx.upper, x0[:, :4] + prob.step)
    ok, res = planner.nlp.continuation_batch(x0, l0, w0, prob.positions[js], prob.rotations[js], lo, hi)
    assert ok.all()
    for j, r in zip(js, res):
        np.testing.assert_allclose(r.q, swept.q[j], atol=1e-7)
        assert r.index == pytest.approx(swept.index[j], rel=1e-7)
        # the batch's own legs are the hybrid IK of its joints
        np.testing.assert_allclose(r.legs, planner.kin.legs(r.q[None], prob.positions[j], prob.rotations[j])[0],
                                   atol=1e-9)


def test_anchor_restarts_recover_a_missed_basin(robot):
    """At a tool pose near point A where DE (thesis settings, seed 0) ends in a basin of half the
    index, a second independent search (anchor_restarts = 2) reaches the optimum that DE with
    other seeds find (the independent route: the best of three seeds at the thesis's 1e-5)."""
    from dynamics.spatial import matrix_to_rpy
    from planner.global_search import global_search
    from planner.paths import ToolPath
    from planner.redundancy import NLPRefiner
    from planner.stages.anchor import resolve_anchor
    from planner.stages.problem import make_problem
    from planner.warm import Planner
    P = POINT_A_P + np.array([0.17064746, -0.29190641, 0.29960283])
    R = rpy_to_matrix(np.array([0.31868648, 0.1249505, -0.21222963])) @ POINT_A_R
    pos = P + np.outer(np.array([-1e-3, 0.0, 1e-3]), [1.0, 0.0, 0.0])
    path = ToolPath.from_poses(pos, np.tile(matrix_to_rpy(R), (3, 1)), feed=0.002, source="pose")
    planner = Planner(robot, PlanSettings().resolution())
    ev = IndexEvaluator(robot, ResolutionSettings())
    nlp = NLPRefiner(ev)
    best = -np.inf
    for seed in range(3):
        de = global_search(ev, P, R, robot.lower, robot.upper, seed=seed)
        an = nlp.solve(de.q, P, R, robot.lower, robot.upper)
        best = max(best, de.index, an.index if an.success else -np.inf)
    one = resolve_anchor(planner, make_problem(path, robot, PlanSettings(seed=0, anchor_restarts=1)))
    two = resolve_anchor(planner, make_problem(path, robot, PlanSettings(seed=0, anchor_restarts=2)))
    assert one.success and two.success
    assert one.best.index < 0.6 * best  # the basin the single search ends in (the case this guards)
    # the optimum's basin (within 0.1 %: the second search, at anchor_tol 1e-3, ends 0.09 % below)
    assert two.best.index >= 0.998 * best
