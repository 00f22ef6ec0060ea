"""Deflection compensation (issue 16 item 4): planner.compensation, planner.stages.compensate,
``plan --compensate``.

Independent routes: the mean milling force against a time average of the force and the
small-feed closed form; the fixed point re-checked by forward kinematics of the commanded joints
and a freshly built compliance; the offset under a constant wrench against K^-1 w of the
stiffness model's system-wide K (its Woodbury form, thesis Eq. 55) with the legs' hydraulic
stiffness made rigid; the closed loop on a short stretch of the thesis line.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynamics.disturbances import MillingForce, milling_force_mean, milling_force_numeric
from planner.compensation import CompensationSpec, deflection, fixed_point_residual, sample_offsets
from planner.plan import PlanSettings, plan_path
from planner.stages.timelaw import path_parameter
from service.cli import app
from service.usecases import PathInput, PlanOptions

SHORT = b"x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n1497,1000,0,150,0,-150,2\n1503,1000,0,150,0,-150,2\n"
WRENCH = (300.0, -200.0, 400.0, 20.0, -10.0, 15.0)  # N, N m, global axes


def short_path(spacing_mm: float = 3.0):
    return PathInput.from_bytes(SHORT, "short.csv").load(PlanOptions(spacing=spacing_mm))


@pytest.fixture(scope="module")
def wrench_plan(robot):
    return plan_path(short_path(), robot, PlanSettings(compensate=CompensationSpec(kind="wrench", wrench=WRENCH),
                                                      approach=False, spacing=3e-3))


@pytest.fixture(scope="module")
def compliance(robot):
    from planner.validate import structural_compliance_function
    cf = structural_compliance_function(robot)
    return lambda q, p, r: cf(q, p, r)[0]


def test_mean_milling_force_against_time_average_and_closed_form():
    m = MillingForce()
    f = milling_force_mean(m)
    # second method: the force sampled over one tooth period, averaged
    T = 1.0 / m.tooth_frequency_hz
    t = (np.arange(40000) + 0.5) * T / 40000
    np.testing.assert_allclose(milling_force_numeric(m, t).mean(axis=0), f, rtol=0, atol=2e-3 * np.linalg.norm(f))
    # closed form with h = f_z sin(phi) (f_z << R): z / (2 pi) k_c a_p f_z integral of sin(phi) (...)
    pe, kr = m.engagement_angle_rad, m.radial_ratio
    c = m.teeth / (2 * math.pi) * m.k_c_pa * m.depth_m * m.feed_per_tooth_m
    i_sc, i_ss = math.sin(pe) ** 2 / 2, pe / 2 - math.sin(2 * pe) / 4
    closed = np.array([-c * (i_sc + kr * i_ss), 0.0, -c * (i_ss - kr * i_sc)])
    np.testing.assert_allclose(f, closed, rtol=0, atol=1e-3 * np.linalg.norm(closed))
    assert f[0] < -100.0  # the cutter is pushed against the feed (x), some hundreds of N


def test_fixed_point_checked_by_forward_kinematics(robot, wrench_plan, compliance, kin):
    res = wrench_plan
    assert res.success, res.message
    comp = res.compensation
    assert comp.success and comp.nit >= 1 and comp.residual_m <= 1e-10
    # independently: the commanded joints' tool poses by FK (Newton on the legs), the compliance
    # there, the deflected tool against the path
    P, R, fk_res = kin.tool_poses(np.hstack([res.q, res.legs]))
    assert np.max(fk_res) < 1e-11
    W = np.tile(np.asarray(WRENCH), (len(P), 1))
    d = deflection(compliance, res.q, np.asarray(P), np.asarray(R), W)
    rp, rr = fixed_point_residual(np.asarray(P), np.asarray(R), d, res.path.positions, res.path.rotations)
    assert rp.max() < 1e-9 and rr.max() < 1e-9
    # and the offset is not trivially small: micrometres
    assert 1.0 < comp.offset_max_um < 1000.0
    # without the compensation the same joints would miss the path by the whole deflection
    rp0, _ = fixed_point_residual(res.path.positions, res.path.rotations, d, res.path.positions, res.path.rotations)
    assert rp0.min() > 1e-6


def test_wrench_offset_is_the_stiffness_models_inverse(robot, wrench_plan):
    """First order: offset = C w with C the structural compliance. Second route: the stiffness
    model's K (thesis Eq. 55 by Woodbury, stiffness.model) of the robot with hydraulic legs made
    rigid (bulk moduli x 1e9: 1/k_hy -> 0), inverted."""
    from stiffness.model import StiffnessModel
    st = robot.stewart
    leg = st.leg.model_copy(update={k: getattr(st.leg, k) * 1e9 for k in
                                    ("bulk_modulus_fluid", "bulk_modulus_cylinder", "bulk_modulus_hose")})
    rigid = robot.model_copy(update={"stewart": st.model_copy(update={"leg": leg})})
    res = wrench_plan
    K = StiffnessModel(rigid).evaluate(res.q, res.path.positions, res.path.rotations).K
    expect = np.linalg.solve(K, np.tile(np.asarray(WRENCH), (len(K), 1))[..., None])[..., 0]
    off = res.compensation.offsets
    scale = np.abs(expect).max()
    np.testing.assert_allclose(off, expect, rtol=0, atol=1e-4 * scale)
    # the full model (with the legs' hydraulic compliance) deflects more: that part is left out
    Kf = StiffnessModel(robot).evaluate(res.q, res.path.positions, res.path.rotations).K
    full = np.linalg.solve(Kf, np.tile(np.asarray(WRENCH), (len(Kf), 1))[..., None])[..., 0]
    assert np.linalg.norm(full[:, :3], axis=1).min() > 1.05 * np.linalg.norm(off[:, :3], axis=1).max()


@pytest.mark.parametrize("force_scale, compliance_scale", [(1.1, 1.0), (1.0, 0.9), (1.0, 1.1)])
def test_model_error_leaves_its_share_of_the_deflection(robot, wrench_plan, compliance, force_scale,
                                                         compliance_scale):
    """Quasi-static: a true load 10 % above the model's, or a model compliance 10 % off, leaves
    about 10 % of the uncompensated deflection at the tool."""
    from planner.compensation import compensate_poses
    res = wrench_plan
    P0, R0 = res.path.positions, res.path.rotations
    spec = CompensationSpec(kind="wrench", wrench=WRENCH, compliance_scale=compliance_scale)
    comp = compensate_poses(compliance, res.q, P0, R0, spec)
    true_w = force_scale * np.tile(np.asarray(WRENCH), (len(P0), 1))
    d_true = deflection(compliance, res.q, comp.positions, comp.rotations, true_w)
    left, _ = fixed_point_residual(comp.positions, comp.rotations, d_true, P0, R0)
    d_unc = deflection(compliance, res.q, P0, R0, true_w)
    share = left / np.linalg.norm(d_unc[:, :3], axis=1)
    expect = abs(force_scale - compliance_scale) / force_scale
    np.testing.assert_allclose(share, expect, rtol=0.02)


def test_sample_offsets_follow_the_path_parameter(wrench_plan):
    res = wrench_plan
    sig = path_parameter(res.path, res.settings.angle_length)
    tr = res.trajectory
    off = sample_offsets(res.compensation, sig, tr.s)
    on = np.isfinite(tr.s)
    first = np.argmax(on)
    np.testing.assert_allclose(off[first], res.compensation.offsets[0], atol=1e-15)
    assert np.all(off[~on] == 0.0)


def test_parse_and_bad_flags():
    assert CompensationSpec.parse("milling").kind == "milling"
    s = CompensationSpec.parse("wrench:1,2,3,4,5,6")
    assert s.kind == "wrench" and s.wrench == (1, 2, 3, 4, 5, 6)
    r = CliRunner().invoke(app, ["plan", "examples/paths/thesis_line.csv", "--compensate", "wrench:1,2,3",
                                 "--out", "/nonexistent/x.csv"])
    assert r.exit_code == 2 and "--compensate" in r.output and "wrench:1,2,3" in r.output


def test_cli_plan_compensate_writes_the_model_and_offsets(tmp_path):
    path = tmp_path / "short.csv"
    path.write_bytes(SHORT)
    out = tmp_path / "t.csv"
    r = CliRunner().invoke(app, ["plan", str(path), "--spacing", "3", "--no-approach", "--compensate",
                                 "wrench:" + ",".join(str(v) for v in WRENCH), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "deflection compensation (wrench:" in r.output
    doc = json.loads(Path(out.with_suffix(".json")).read_text())
    c = doc["compensation"]
    assert c["success"] and c["model"]["kind"] == "wrench" and c["model"]["wrench"] == list(WRENCH)
    assert "global" in c["model"]["frame"] and "structural" in c["model"]["compliance"]
    for k in ("offset_max_um", "offset_mean_um", "offset_max_urad", "offset_mean_urad", "residual_m", "iterations"):
        assert k in c
    assert 0 < c["offset_mean_um"] <= c["offset_max_um"]
    assert doc["settings"]["compensate"]["kind"] == "wrench"


def test_closed_loop_short_line_within_the_machining_tolerance(robot):
    """Closed loop (phase-lag+ff, milling) on 10 mm of the thesis line without approach move: between
    the transients of the path's ends (the cutter's step entry, settled after 0.5 s; the stop of the
    legs in the last 0.25 s, 13 um of leg tracking error without any load) the compensated plan
    stays within 0.01 mm of the path; the same plan without compensation does not (the feet and serial joints deflect
    about 20 um under the mean cutting force). The structural part of the error (tool error minus
    the legs' own error) averages out with the compensation: only the tooth-frequency ripple stays."""
    from planner.validate import ValidationSettings, validate_trajectory
    wp = PathInput.from_bytes(SHORT.replace(b"1497", b"1495").replace(b"1503", b"1505"), "short.csv").load(
        PlanOptions(spacing=5))
    vs = ValidationSettings(controller="phase-lag+ff", disturbance="milling")
    late, structural = {}, {}
    for comp in (False, True):
        res = plan_path(wp, robot, PlanSettings(compensate=CompensationSpec() if comp else None, approach=False,
                                                spacing=5e-3))
        assert res.success, res.message
        off = None
        if comp:
            off = sample_offsets(res.compensation, path_parameter(res.path, res.settings.angle_length),
                                 res.trajectory.s)
        rep = validate_trajectory(robot, res.trajectory, vs, target_offset=off)
        e = np.linalg.norm(rep.tool_error, axis=1)
        t_on = rep.t[rep.on_path]
        settled = rep.on_path & (rep.t > t_on[0] + 0.5) & (rep.t < t_on[-1] - 0.25)
        late[comp] = float(e[settled].max())
        structural[comp] = float(np.linalg.norm((rep.tool_error - rep.tool_error_rigid)[settled].mean(axis=0)))
    assert late[True] < 1e-5 and late[False] > 2e-5
    assert structural[True] < 0.5e-6 and structural[False] > 15e-6


def test_http_options_carry_the_compensation(robot):
    from dynamics.errors import InputError
    from service.usecases import parse_plan_options, plan_settings
    s = plan_settings(parse_plan_options({"compensate": "wrench:1,2,3,0,0,0"}, "api"), robot, "api")
    assert s.compensate.kind == "wrench" and s.compensate.wrench == (1, 2, 3, 0, 0, 0)
    with pytest.raises(InputError, match=r"options\.compensate.*'drill'"):
        plan_settings(parse_plan_options({"compensate": "drill"}, "api"), robot, "api")


def test_csv_carries_the_offsets_and_simulate_judges_against_the_path(tmp_path):
    """The CSV of a compensated plan has its offsets per sample; ``simulate`` reads them and takes
    the tool error against the path (the command plus the offset), as ``plan --validate`` does."""
    from dynamics.trajectory_io import COMPENSATION_COLUMNS, read_compensation_offsets
    path = tmp_path / "short.csv"
    path.write_bytes(SHORT)
    out = tmp_path / "t.csv"
    r = CliRunner().invoke(app, ["plan", str(path), "--spacing", "3", "--no-approach", "--compensate", "milling",
                                 "--feed", "10", "--out", str(out)])
    assert r.exit_code == 0, r.output
    doc = json.loads(out.with_suffix(".json").read_text())
    assert out.read_text().splitlines()[0].split(",")[-6:] == list(COMPENSATION_COLUMNS)
    off = read_compensation_offsets(out)
    norm = np.linalg.norm(off[:, :3], axis=1)
    assert abs(norm.max() * 1e6 - doc["compensation"]["offset_max_um"]) < 1e-3
    r = CliRunner().invoke(app, ["simulate", str(out), "--disturbance", "milling", "--json"])
    assert r.exit_code in (0, 3), r.output
    rep = json.loads(r.output.strip().splitlines()[-1])
    assert abs(rep["compensation_offset_max_m"] - norm.max()) < 1e-9


def test_pieces_refuse_the_compensation(robot):
    """A cut in carriage pieces (the relocation moves at the uncompensated pose) is refused with
    the reason, never planned half-compensated: a 1 m line along the track, wider than one
    carriage position reaches, planned through the public plan_path."""
    from planner.result import PlanStatus
    from tests.test_relocation import along_track
    res = plan_path(along_track(1.0), robot, PlanSettings(compensate=CompensationSpec(), spacing=5e-3),
                    discretised=True)
    assert res.status is PlanStatus.UNREACHABLE and not res.success and "carriage pieces" in res.message


def test_dwell_holds_the_first_path_pose_before_the_cut():
    """planner.timing.with_dwell: the move, then ceil(D / dt) samples at rest at its last position;
    a compensated plan gets the default dwell (PlanSettings.dwell_s), a plain one none."""
    from planner.settings import DEFAULT_DWELL_S
    from planner.timing import point_to_point, with_dwell
    mv = point_to_point([0.0, 0.0], [0.01, -0.02], [0.1, 0.1], [1.0, 1.0], [10.0, 10.0], dt=0.002)
    dw = with_dwell(mv, 0.101)
    n = len(dw.t) - len(mv.t)
    assert n == 51 and dw.duration == pytest.approx(mv.duration + 0.102)
    np.testing.assert_array_equal(dw.q[len(mv.t):], np.repeat(mv.q[-1:], n, axis=0))
    assert not dw.qd[len(mv.t):].any() and not dw.qdd[len(mv.t):].any()
    np.testing.assert_allclose(np.diff(dw.t), 0.002, atol=1e-12)
    assert with_dwell(mv, 0.0) is mv
    assert PlanSettings(compensate=CompensationSpec()).dwell_s == DEFAULT_DWELL_S > 0
    assert PlanSettings().dwell_s == 0.0 and PlanSettings(dwell=0.3).dwell_s == 0.3


def test_dwell_without_approach_is_refused():
    r = CliRunner().invoke(app, ["plan", "examples/paths/thesis_line.csv", "--no-approach", "--dwell", "1",
                                 "--out", "/nonexistent/x.csv"])
    assert r.exit_code == 2 and "--dwell" in r.output and "Traceback" not in r.output


def test_cut_ramp_limits_the_path_jerk():
    """planner.timing.jerk_limited_path's path_jerk_max caps d3s/dt3 (finite differences of the sampled path
    coordinate) and a rest-to-feed S-curve at jerk J without plateau takes 2 sqrt(v / J): with
    J = 4 v / T^2 (PlanSettings.path_jerk_max) the feed is reached after T, not before."""
    from planner.timing import jerk_limited_path
    s = np.linspace(0.0, 0.01, 11)
    q = np.column_stack([s, 2 * s])
    v, T = 0.002, 1.5
    J = PlanSettings(cut_ramp=T).path_jerk_max(v)
    assert J == pytest.approx(4 * v / T ** 2)
    lim = np.full(2, 1.0)
    free = jerk_limited_path(s, q, lim, lim, np.full(2, 10.0), v, dt=0.002)
    ramp = jerk_limited_path(s, q, lim, lim, np.full(2, 10.0), v, dt=0.002, path_jerk_max=J)
    assert free.success and ramp.success
    t_reach = [float(p.t[np.argmax(p.sd >= 0.999 * v)]) for p in (free, ramp)]
    # the S-curve's last part: v - sd = J (T - t)^2 / 2, so 99.9 % of v at T (1 - sqrt(5e-4))
    assert t_reach[0] < 0.2 and abs(t_reach[1] - T * (1 - math.sqrt(5e-4))) < 0.01
    jerk = np.diff(ramp.sd, 2) / 0.002 ** 2
    assert np.abs(jerk).max() <= 1.01 * J
    assert PlanSettings(compensate=CompensationSpec()).cut_ramp_s == 1.5 and PlanSettings().path_jerk_max(v) == np.inf


def test_goal_short_line_under_milling_within_the_machining_tolerance(robot):
    """Issue 16 item 4's goal on 10 mm of the thesis line (approach from a nearby state, the whole
    path judged, nothing excluded): compensated plan, phase-lag+ff, milling: the tool stays within
    0.01 mm of the path with the machining plan's dwell and cut ramp (PlanSettings defaults with
    compensate); the same plan with neither (the cut starting at once, started and stopped by the
    joints' limits) leaves it (the approach's lag, the 40 Hz oil-column ringing of the stops)."""
    from planner.validate import ValidationSettings, validate_trajectory
    wp = PathInput.from_bytes(SHORT.replace(b"1497", b"1495").replace(b"1503", b"1505"), "short.csv").load(
        PlanOptions(spacing=5))
    first = plan_path(wp, robot, PlanSettings(approach=False, spacing=5e-3))
    q0 = first.trajectory.q[0].copy()
    q0[1] -= 0.005  # l2 5 mm away, the legs 3 mm longer: a short approach
    q0[4:] += 0.003
    vs = ValidationSettings(controller="phase-lag+ff", disturbance="milling")
    worst = {}
    for machining in (True, False):
        extra = {} if machining else dict(dwell=0.0, cut_ramp=0.0)
        res = plan_path(wp, robot, PlanSettings(compensate=CompensationSpec(), spacing=5e-3, start=tuple(q0),
                                                end=tuple(q0), **extra))
        assert res.success, res.message
        off = sample_offsets(res.compensation, path_parameter(res.path, res.settings.angle_length), res.trajectory.s)
        rep = validate_trajectory(robot, res.trajectory, vs, target_offset=off)
        worst[machining] = rep.max_tool_error_path_m
        if machining:
            assert rep.passed, rep.message
    assert worst[True] < 1e-5 < worst[False], worst
