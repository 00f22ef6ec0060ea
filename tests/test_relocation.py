"""The carriage as the thesis runs it (issue 7 item 3): locked during a cut, relocated between pieces.

Lines along the track (x) through point A's orientation, 5 mm spacing, at 20 mm/s (a short
trajectory: the verification's FK runs over every sample). Independent routes: forward kinematics
(pinocchio serial FK + Newton Stewart FK) for the tool poses, a dense random search for the
carriage's reach, finite differences for the limits.
"""
import math

import numpy as np
import pytest

from dynamics import stewart
from dynamics.kinematics import serial_fk
from dynamics.reference import POINT_A_P, POINT_A_R
from dynamics.spatial import rotation_angle, rpy_to_matrix
from dynamics.trajectory import SegmentKind
from planner.paths import THESIS_POINT_A, ToolPath
from planner.plan import PlanSettings, plan_path
from planner.pose import Method
from planner.redundancy import IndexEvaluator, ResolutionSettings

SPACING = 5e-3
FEED = 0.02


def along_track(length: float, x0: float | None = None) -> ToolPath:
    """A line along x at point A's y, z and orientation: centred on A, or starting at x0."""
    a, rpy = THESIS_POINT_A
    n = int(round(length / SPACING)) + 1
    pos = np.tile(a, (n, 1))
    pos[:, 0] = (a[0] - length / 2 if x0 is None else x0) + np.linspace(0.0, length, n)
    return ToolPath.from_poses(pos, np.tile(rpy, (n, 1)), FEED, source=f"line {length} m")


@pytest.fixture(scope="module")
def plans(robot):
    out = {}
    for L in (1.0, 2.0):
        res = plan_path(along_track(L), robot, PlanSettings(spacing=SPACING, seed=1), discretised=True)
        assert res.success, res.message
        out[L] = res
    return out


@pytest.fixture(scope="module")
def reach_width(robot):
    """The reach of the carriage at point A by a dense random search over all four serial joints
    (legs within the strokes less the margin: a superset of the planner's feasible set, which also
    keeps the singularity margin): (smallest, largest) l1 - x_A of the feasible samples."""
    from dynamics.hybrid import HybridKinematics
    kin = HybridKinematics(robot)
    leg = robot.stewart.leg
    m = robot.stewart.stroke_margin
    rng = np.random.default_rng(5)
    lo, hi = robot.lower, robot.upper
    found = []
    for _ in range(4):
        Q = lo + rng.random((100_000, 4)) * (hi - lo)
        Q[:, 0] = POINT_A_P[0] - 0.4 + rng.random(len(Q)) * 1.3  # l1 - x in [-0.4, 0.9] m
        L = kin.legs(Q, np.broadcast_to(POINT_A_P, (len(Q), 3)), np.broadcast_to(POINT_A_R, (len(Q), 3, 3)))
        ok = np.all((L >= leg.length_min + m) & (L <= leg.length_max - m), axis=1)
        found.append(Q[ok, 0] - POINT_A_P[0])
    f = np.concatenate(found)
    return float(f.min()), float(f.max())


def tool_pose(robot, kin, q_full):
    """Tool pose from the serial FK and the Newton Stewart FK of the legs."""
    st = robot.stewart
    R4, p4 = serial_fk(kin.serial, q_full[:4])
    fk = stewart.forward_kinematics(st.a, st.b, q_full[4:])
    assert fk.success, fk.message
    R5, p5 = R4 @ fk.R, p4 + R4 @ fk.p
    return p5 + R5 @ np.asarray(robot.tool.origin), R5 @ rpy_to_matrix(robot.tool.rpy)


def test_fewest_pieces_against_the_reach(plans, reach_width):
    """Each piece holds one carriage position, so it spans at most the reach's width W of tool travel
    along the track (the robot translates with l1): a line of length L needs >= L / W pieces. The
    planner's reach (NLP extremes) agrees with the random search: no feasible sample beyond it, the
    samples come within 2 cm of it; and the plan uses exactly ceil(L / W) pieces."""
    lo_s, hi_s = reach_width
    for L, res in plans.items():
        c = res.carriage
        x = res.path.positions[:, 0]
        rel_lo, rel_hi = c.reach_lo - x, c.reach_hi - x
        assert np.ptp(rel_lo) < 1e-6 and np.ptp(rel_hi) < 1e-6  # translation invariance along the track
        assert lo_s >= rel_lo[0] - 1e-6 and hi_s <= rel_hi[0] + 1e-6
        assert lo_s - rel_lo[0] < 0.02 and rel_hi[0] - hi_s < 0.02
        W = rel_hi[0] - rel_lo[0]
        print(f"line {L} m: reach l1 - x in [{rel_lo[0]:.4f}, {rel_hi[0]:.4f}] m (random search "
              f"[{lo_s:.4f}, {hi_s:.4f}]), {c.n_pieces} pieces, margin {c.margin * 1e3:.1f} mm")
        assert c.n_pieces == math.ceil(L / W)
        # every piece's carriage position is inside every one of its waypoints' reach, by the margin
        for p in c.pieces:
            k = slice(p.first, p.last + 1)
            assert np.all(c.reach_lo[k] + c.margin - 1e-9 <= p.position)
            assert np.all(p.position <= c.reach_hi[k] - c.margin + 1e-9)
        # consecutive pieces share their relocation waypoint and cover the path
        assert c.pieces[0].first == 0 and c.pieces[-1].last == res.path.n - 1
        for a, b, r in zip(c.pieces[:-1], c.pieces[1:], c.relocations):
            assert a.last == b.first == r.waypoint
            assert r.position_from == pytest.approx(a.position) and r.position_to == pytest.approx(b.position)


def test_waypoints_reproduced_by_forward_kinematics(robot, kin, plans):
    """Every waypoint's planned joints (serial + legs) give its tool pose; at a relocation waypoint
    the next piece's configuration (the first sample of its path segment) too."""
    for res in plans.values():
        wp = res.path
        for k in range(wp.n):
            p, R = tool_pose(robot, kin, np.concatenate([res.q[k], res.legs[k]]))
            assert np.linalg.norm(p - wp.positions[k]) < 1e-6
            assert rotation_angle(R, wp.rotations[k]) < 1e-6
        tr = res.trajectory
        paths = [i for i, kd in enumerate(tr.segment_kinds) if kd is SegmentKind.PATH]
        for i, r in zip(paths[1:], res.carriage.relocations):
            first = np.flatnonzero(tr.segment == i)[0]
            p, R = tool_pose(robot, kin, tr.q[first])
            assert np.linalg.norm(p - wp.positions[r.waypoint]) < 1e-6


def test_carriage_locked_on_each_piece_and_tool_held_while_it_moves(robot, kin, plans):
    for res in plans.values():
        tr, c = res.trajectory, res.carriage
        kinds = tr.segment_kinds
        paths = [i for i, kd in enumerate(kinds) if kd is SegmentKind.PATH]
        relocs = [i for i, kd in enumerate(kinds) if kd is SegmentKind.RELOCATION]
        assert len(paths) == c.n_pieces and len(relocs) == c.n_pieces - 1
        assert kinds[0] is SegmentKind.APPROACH and kinds[-1] is SegmentKind.RETREAT
        assert all(kinds[i + 1] is SegmentKind.RELOCATION for i in paths[:-1])
        for i, p in zip(paths, c.pieces):
            l1 = tr.q[tr.segment == i, 0]
            assert np.ptp(l1) < 1e-9 and l1[0] == pytest.approx(p.position, abs=1e-9)
        worst = 0.0
        for i, r in zip(relocs, c.relocations):
            on = np.flatnonzero(tr.segment == i)
            l1 = tr.q[on, 0]
            # (the seam samples belong to the path pieces: the first and last relocation samples are
            # one period from rest)
            assert l1[0] == pytest.approx(r.position_from, abs=1e-6)
            assert l1[-1] == pytest.approx(r.position_to, abs=1e-6)
            assert abs(l1[-1] - l1[0]) > 0.3  # the carriage really moves
            target = res.path.positions[r.waypoint]
            Rt = res.path.rotations[r.waypoint]
            for k in on[::10]:
                p, R = tool_pose(robot, kin, tr.q[k])
                worst = max(worst, float(np.linalg.norm(p - target)))
                assert rotation_angle(R, Rt) < 1e-5
        print(f"tool position held within {worst * 1e6:.2f} um during the relocations")
        assert worst < 1e-5


def test_timed_trajectory_passes_the_limit_check(robot, plans):
    """The plan's verify stage (planner.verify) passed; and, by finite differences here, the
    velocities of every joint (the relocations included) are within their limits and the feed holds."""
    vmax = np.array([j.vmax for j in robot.serial.joints] + [robot.leg_speed_max] * 6)
    for res in plans.values():
        assert res.verification is not None and res.verification.success, res.verification.message
        tr = res.trajectory
        v = np.diff(tr.q, axis=0) / tr.dt
        assert np.all(np.abs(v) <= vmax * (1 + 1e-6))
        np.testing.assert_allclose(tr.qd[[0, -1]], 0, atol=1e-9)
        # index cost: the planned index against the carriage-free optimum, never above it
        cost = res.carriage.index_cost
        assert 0 < cost.ratio_min <= cost.ratio_mean <= 1 + 1e-6
        print(f"{res.path.n} waypoints: {res.carriage.n_pieces} pieces, relocations "
              f"{[(r.waypoint, round(r.duration_s, 2)) for r in res.carriage.relocations]} s, index / free "
              f"{cost.ratio_min:.3f} worst, {cost.ratio_mean:.3f} mean; plan {res.plan_time_s:.1f} s")


def test_unlocked_carriage_plans_one_continuous_piece(robot, plans):
    """With l1 unlocked the same line plans as one piece; its index (a second, continuous plan) is the
    carriage-free reference the relocated plan's index cost reports at its sample waypoints."""
    res = plan_path(along_track(1.0), robot, PlanSettings(spacing=SPACING, seed=1, locked=()), discretised=True)
    assert res.success, res.message
    assert res.carriage is None
    tr = res.trajectory
    assert [k for k in tr.segment_kinds] == [SegmentKind.APPROACH, SegmentKind.PATH, SegmentKind.RETREAT]
    l1 = tr.q[tr.is_kind(SegmentKind.PATH), 0]
    assert np.ptp(l1) == pytest.approx(1.0, abs=0.01)  # the carriage follows the tool along the track
    cost = plans[1.0].carriage.index_cost
    np.testing.assert_allclose(cost.unlocked, res.index_resolved[list(cost.waypoints)], rtol=1e-5)
    assert np.all(np.array(cost.planned) <= res.index_resolved[list(cost.waypoints)] * (1 + 1e-6))


def test_global_search_before_unreachable(robot):
    """With the carriage locked at the anchor's value (anchor at x = 1.5 m, the line's last waypoint),
    the stiffest joints move faster than the step window allows near x = 1.075 m; the sweep then
    searches the free joints' full ranges instead of declaring the waypoint unreachable (it did
    before). A dense random search with the same carriage position confirms the first waypoint's
    index."""
    path = along_track(0.44, x0=1.06)
    # a path tolerance of 1 m keeps these waypoints: at the default 10 um the plan halves the
    # intervals where the joints jump (the tool passed 38 um off the line there) and, with the
    # added waypoints, the sweep no longer needs the global search (tests/test_fidelity.py)
    s = PlanSettings(spacing=SPACING, seed=0, anchor=path.n - 1, relocate=False, path_tolerance=1.0)
    res = plan_path(path, robot, s, discretised=True)
    assert res.success, res.message
    assert res.sweep.jumps, "expected waypoints resolved only by the global search"
    assert all(res.waypoint_status[k].jump for k in res.sweep.jumps)
    assert all(res.waypoint_status[k].method in (Method.NLP, Method.DE, Method.DE_NLP) for k in res.sweep.jumps)
    assert np.ptp(res.q[:, 0]) == 0.0
    ev = IndexEvaluator(robot, ResolutionSettings())
    rng = np.random.default_rng(2)
    lo, hi = robot.lower, robot.upper
    best = -np.inf
    for _ in range(3):
        Q = lo + rng.random((20_000, 4)) * (hi - lo)
        Q[:, 0] = res.q[0, 0]
        idx, _, viol, _ = ev(Q, path.positions[0], path.rotations[0])
        best = max(best, float(np.max(np.where(viol == 0, idx, -np.inf))))
    print(f"x = 1.06 m: planned index {res.index_resolved[0]:.6g}, random search {best:.6g}; "
          f"jumps at {res.sweep.jumps}")
    assert np.isfinite(best) and res.index_resolved[0] >= 0.98 * best


def test_resolved_index_against_a_global_search_with_the_same_carriage(robot, plans):
    """Issue 19 item 1: the relocated 1 m plan's per-waypoint index (the resolution, before the
    smoothing trades up to 1 % of it) against a global search (DE at the thesis's settings, refined
    by IPOPT) with the carriage at the plan's position, at 8 waypoints spread over the path (both
    pieces, both ends). Where the global optimum lies on the plan's branch (every serial joint
    within 0.1 rad or 0.05 m of the plan) the plan is >= 0.998 of it. Where it does not, the
    optimum is in another basin that a continuous path reaches only by a swing of a joint: at the
    line's first waypoint the global optimum has a4 at its bound, 0.5 rad from the plan's, for
    0.36 % more index (the sweep follows one branch; not done: switching to it)."""
    from planner.redundancy import NLPRefiner, index_against_global_search
    res = plans[1.0]
    ev = IndexEvaluator(robot, ResolutionSettings())
    nlp = NLPRefiner(ev)
    chk = index_against_global_search(ev, nlp, res.path.positions, res.path.rotations, res.sweep.q,
                                      res.sweep.index, (0,), samples=8, seed=3)
    print("resolved / global search:", dict(zip(chk.waypoints.tolist(), np.round(chk.ratio, 5).tolist())))
    assert np.all(np.isfinite(chk.ratio))
    assert np.all(chk.ratio <= 1 + 1e-6)  # a plan's index is never above the global search's IPOPT optimum
    on_branch = 0
    for k, ratio, q_best in zip(chk.waypoints, chk.ratio, chk.q_reference):
        dq = np.abs(q_best - res.sweep.q[k])
        if np.all(dq[1:2] < 0.05) and np.all(dq[2:] < 0.1):
            assert ratio >= 0.998, f"waypoint {k}: {ratio:.5f} of the global search on the plan's own branch"
            on_branch += 1
        else:
            assert ratio >= 0.99, f"waypoint {k}: {ratio:.5f} of the global search in another basin ({dq})"
    assert on_branch >= 6


def test_newton_continuation_reads_the_active_set_from_complementarity(robot):
    """An interior-point solution leaves mu / slack on every inactive constraint; taken as active
    (|multiplier| > ACTIVE) they overdetermined the Newton step of the sweep wherever a leg came
    near its stroke end (on long cuts: most waypoints went to IPOPT). With the active set read from
    complementarity (slack <= 1e-2 |multiplier|), the Newton step from an IPOPT solution at a
    waypoint with a leg within a few millimetres of its stroke end verifies at the next waypoint and
    gives the index a cold IPOPT solve finds there (a second method)."""
    from planner.nlp import ACTIVE, active_multipliers
    from planner.redundancy import NLPRefiner, WarmStart
    # the closed form: kept where the multiplier dominates the slack, equalities always
    lam = np.array([1e-4, 0.5, -0.3, -2e-3, 0.7])
    g = np.array([0.99, 1.0 - 1e-8, 2e-7, 0.1, 0.0])
    np.testing.assert_array_equal(active_multipliers(lam, g, np.array([0, 0, 0, 0, 0.0]),
                                                     np.array([1, 1, 1, 1, 0.0])), [0, 0.5, -0.3, 0, 0.7])
    ev = IndexEvaluator(robot, ResolutionSettings())
    nlp = NLPRefiner(ev)
    path = along_track(0.14, x0=1.50)  # the carriage at 1.5266 m: the legs come within 2-40 mm of their strokes
    lo, hi = robot.lower.copy(), robot.upper.copy()
    lo[0] = hi[0] = 1.5266
    P, R = path.positions, path.rotations
    prev = nlp.solve(np.array([1.5266, 0.2, 0.0, 0.0]), P[0], R[0], lo, hi)
    assert prev.success
    checked = raw_failed = 0
    for k in range(1, path.n - 1):
        r = nlp.solve(prev.q, P[k], R[k], lo, hi, warm=prev.warm)
        assert r.success, r.message
        spurious = (np.abs(r.warm.lam_g) > ACTIVE) & (r.warm.active_g == 0)
        cold = nlp.solve(r.q, P[k + 1], R[k + 1], lo, hi)
        assert cold.success, cold.message
        if spurious.any() and nlp.active_set(cold.warm)[:4] == nlp.active_set(r.warm)[:4]:
            # the same active set at the next waypoint: the Newton step must verify and agree
            step = nlp.solve_continuation(r.warm, None, P[k + 1], R[k + 1], lo, hi)
            assert step is not None, f"waypoint {k + 1}: the Newton step did not verify"
            assert step.index == pytest.approx(cold.index, rel=1e-6)
            np.testing.assert_allclose(step.q, cold.q, atol=1e-5)
            raw = WarmStart(r.warm.x, r.warm.lam_g, r.warm.lam_x, r.warm.kref)  # the multipliers as IPOPT left them
            raw_failed += nlp.solve_continuation(raw, None, P[k + 1], R[k + 1], lo, hi) is None
            checked += 1
        prev = r
    print(f"{checked} Newton steps from IPOPT solutions with spurious active multipliers verified; "
          f"{raw_failed} of them did not from the raw multipliers")
    assert checked >= 10 and raw_failed >= 0.8 * checked


def test_the_prediction_of_pieces_agrees_with_the_reach(robot):
    """planner.carriage.exceeds_one_position (the path's travel along the track against the reach's
    width at the anchor: two NLPs) predicts what the reach along the path decides (a second
    route, solved 20 mm apart, exact between on a line: one carriage position lies in every waypoint's interval or none does) on lines along
    the track at point A's orientation, 0.6 m (one position) and 1.2 m (pieces)."""
    from planner.carriage import carriage_reach, exceeds_one_position
    from planner.warm import Planner
    planner = Planner(robot, ResolutionSettings())
    for length, expected in ((0.6, False), (1.2, True)):
        path = along_track(length)
        k = path.n // 2
        lo, hi = robot.lower, robot.upper
        start = planner.nlp.solve(np.array([1.749, 0.356, 0.503, -1.346]), path.positions[k], path.rotations[k], lo, hi)
        assert start.success, start.message
        predicted = exceeds_one_position(planner, path.positions, path.rotations, 0, lo, hi, k, start.q)
        reach = carriage_reach(planner, path.positions, path.rotations, 0, lo, hi, k, start.q, sigma=path.s, stride=0.02)
        assert reach.success, reach.message
        needs_pieces = bool(np.max(reach.lo) > np.min(reach.hi))
        print(f"{length} m: reach width {np.min(reach.hi - reach.lo):.4f} m, common interval "
              f"[{np.max(reach.lo):.4f}, {np.min(reach.hi):.4f}] m; predicted pieces {predicted}")
        assert needs_pieces is expected and predicted is expected
