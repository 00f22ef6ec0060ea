"""The validation fails what a machine would fail (issue 16 items 3 and 7).

A 10 mm line at 2 mm/s is planned once (5 s of path); each test changes its CSV the way a user's
file or a machine goes wrong and checks the outcome by a route of its own: the time a failure is
reported at against the time the constructed fault reaches the tolerance, the refused sample
against the sample that was changed, the saturated fraction against the simulated valve
commands, the held supply pressure against the orifice law's flow at that pressure.
"""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynamics.description import load_robot
from dynamics.servo_axis import ServoAxis, simulate_servo_axes
from service.cli import app

ROOT = Path(__file__).resolve().parents[1]
LINE = "x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n1495,1000,0,150,0,-150,2\n1505,1000,0,150,0,-150,2\n"


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("valfail")
    (d / "line.csv").write_text(LINE)
    out = d / "plan.csv"
    r = run("plan", d / "line.csv", "--out", out, "--no-approach", "--spacing", "5")
    assert r.exit_code == 0, r.output
    return out


def _read(p: Path) -> tuple[list[str], list[str], np.ndarray]:
    lines = p.read_text().splitlines()
    comments = [ln for ln in lines if ln.startswith("#")]
    rows = [ln for ln in lines if ln and not ln.startswith("#")]
    header = rows[0].split(",")
    return comments, header, np.array([[float(c) for c in r.split(",")] for r in rows[1:]])


def _write(p: Path, comments, header, A) -> Path:
    with open(p, "w") as fh:
        fh.write("\n".join(comments + [",".join(header)]) + "\n")
        for row in A:
            fh.write(",".join(repr(float(v)) for v in row) + "\n")
    return p


def _septic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """C3 smooth step 35 t^4 - 84 t^5 + 70 t^6 - 20 t^7 on [0, 1] and its first two derivatives."""
    t = np.clip(tau, 0.0, 1.0)
    s = 35 * t**4 - 84 * t**5 + 70 * t**6 - 20 * t**7
    ds = 140 * t**3 - 420 * t**4 + 420 * t**5 - 140 * t**6
    dds = 420 * t**2 - 1680 * t**3 + 2100 * t**4 - 840 * t**5
    return s, ds, dds


def _simulate(csv: Path, *extra) -> tuple[int, dict, str]:
    out = csv.with_name(csv.stem + "_sim.csv")
    r = run("simulate", csv, "--out", out, *extra)
    rep = json.loads(out.with_suffix(".json").read_text()) if out.with_suffix(".json").exists() else {}
    return r.exit_code, rep, r.output


def test_good_plan_passes(planned):
    code, rep, out = _simulate(planned)
    assert code == 0 and rep["passed"] and rep["failures"] == [], out
    assert rep["tool_reference"].startswith("the trajectory's planned tool poses")
    assert rep["integration"]["period_s"] == 0.002 and "substeps" in rep["integration"]
    assert rep["compensation"] is None and rep["input_check"].startswith("all ")
    assert set(rep["max_servo_error"]) == {"l1", "l2", "a3", "a4"}


def test_l2_step_fails_with_the_tool_error_at_its_time(planned, tmp_path):
    """l2 steps 5 mm (a C3 smooth step within l2's velocity, acceleration and jerk limits, so
    the input check lets it through) while the planned tool path (x..yaw) stays: the tool leaves
    the path by the step, and the validation fails on the path tolerance (0.1 mm) when the
    commanded offset reaches it (plus the servo's lag of a few ms)."""
    comments, header, A = _read(planned)
    t = A[:, header.index("t_s")]
    h, t0, T = 5e-3, 1.0, 1.6  # jerk peak 84 h / T^3 ~ 0.1 m/s^3 < 1, acceleration 7.5 h / T^2 < 0.1
    s, ds, dds = _septic((t - t0) / T)
    A[:, header.index("l2_m")] += h * s
    A[:, header.index("l2_m_s")] += h * ds / T
    A[:, header.index("l2_m_s2")] += h * dds / T**2
    code, rep, out = _simulate(_write(tmp_path / "l2step.csv", comments, header, A))
    assert code == 3, out
    tool = [f for f in rep["failures"] if f["kind"] == "tool-path"]
    assert tool and tool[0]["value"] == pytest.approx(h, rel=0.05)  # the tool is off by the step
    t_reach = float(t[np.argmax(h * s > 1e-4)])  # the commanded offset reaches the 0.1 mm tolerance
    assert t_reach <= tool[0]["time_s"] <= t_reach + 0.03
    assert "at t = " in out and "tool-path" in out
    # the drive's following error stays far inside its window (the step is within the limits)
    assert rep["max_servo_error"]["l2"] < 1e-4


def test_raw_l2_step_is_refused_naming_sample_time_joint(planned, tmp_path):
    comments, header, A = _read(planned)
    k = 700
    A[k:, header.index("l2_m")] += 5e-3
    r = run("simulate", _write(tmp_path / "raw.csv", comments, header, A))
    assert r.exit_code == 2 and "Traceback" not in r.output
    text = " ".join(r.output.split())
    assert "velocity of l2 at sample 699" in text and f"t = {0.002 * 699.5:.4f} s" in text
    assert f"file line {k + 1}" in text  # header on line 1, sample k on line k + 2; the stencil starts at 699


def test_leg_past_its_stroke_is_refused(planned, tmp_path):
    """leg5 0.05 mm below its fully retracted length (the plan keeps it at the 5 mm margin)."""
    robot = load_robot("iwr")
    comments, header, A = _read(planned)
    A[:, header.index("leg5_m")] = robot.stewart.leg.length_min - 5e-5
    A[:, header.index("leg5_m_s")] = 0.0
    r = run("simulate", _write(tmp_path / "leg5.csv", comments, header, A))
    text = " ".join(r.output.split())
    assert r.exit_code == 2 and "position of leg5 at sample 0 (t = 0.0000 s)" in text, text
    r = run("simulate", tmp_path / "leg5.csv", "--json")  # the JSON error names the joint and the file line
    err = json.loads(r.stdout.strip().splitlines()[0])["error"]
    assert r.exit_code == 2 and err["field"] == "leg5" and err["line"] == 2 + len(comments)
    # legs in mm (a file written in the wrong unit): refused, no traceback
    A[:, header.index("leg5_m")] = 545.0
    r = run("simulate", _write(tmp_path / "legmm.csv", comments, header, A))
    assert r.exit_code == 2 and "position of leg5" in " ".join(r.output.split()) and "Traceback" not in r.output


def test_inconsistent_velocity_columns_are_refused(planned, tmp_path):
    comments, header, A = _read(planned)
    A[1000:, header.index("leg3_m_s")] += 2e-4  # 0.2 mm/s that the positions do not make
    r = run("simulate", _write(tmp_path / "vel.csv", comments, header, A))
    text = " ".join(r.output.split())
    assert r.exit_code == 2 and "velocity of leg3 at sample" in text and "central difference" in text, text


def _robot_copy(tmp_path: Path, **changes) -> Path:
    """The iwr description beside a copy of its dynamics file with ``changes`` ("section.key": value)."""
    src = ROOT / "dynamics" / "robots"
    shutil.copy(src / "iwr.toml", tmp_path / "r.toml")
    lines = (src / "iwr_dynamics.toml").read_text().splitlines()
    for key, val in changes.items():
        sec, name = key.split(".")
        in_sec = False
        for i, ln in enumerate(lines):
            if ln.strip().startswith("["):
                in_sec = ln.strip() == f"[{sec}]"
            elif in_sec and ln.split("=")[0].strip() == name:
                lines[i] = f"{name} = {val!r}"
                break
        else:
            raise KeyError(key)
    (tmp_path / "r_dynamics.toml").write_text("\n".join(lines) + "\n")
    return tmp_path / "r.toml"


def test_tiny_pump_fails_on_flow_and_supply_pressure(planned, tmp_path):
    robot = _robot_copy(tmp_path, **{"supply.pump_flow_m3_s": 1.0e-6})
    code, rep, out = _simulate(planned, "--robot", robot)
    kinds = {f["kind"]: f for f in rep["failures"]}
    assert code == 3 and "pump-flow" in kinds and "supply-pressure" in kinds, out
    sim = np.genfromtxt(planned.with_name("plan_sim.csv"), delimiter=",", names=True)
    first = float(sim["t_s"][np.argmax(sim["supply_flow_m3_s"] > 1e-6)])
    assert kinds["pump-flow"]["time_s"] == pytest.approx(first, abs=1e-9)
    assert kinds["pump-flow"]["value"] == pytest.approx(sim["supply_flow_m3_s"].max(), rel=1e-6)
    assert rep["min_supply_pressure_held_pa"] < 1.26e7


def test_held_supply_pressure_meets_the_pump_flow(planned):
    """At the held pressure the valves draw exactly the pump's flow (orifice law recomputed)."""
    from dynamics.hybrid_plant import iwr_plant, load_platform_dynamics
    from planner.validate import supply_flow, supply_pressure_held, validate_trajectory_file
    robot = load_robot("iwr")
    rep = validate_trajectory_file(robot, planned)
    plant = iwr_plant(robot, load_platform_dynamics("iwr"))
    pump = 0.5 * float(rep.supply_flow.min())  # below the demand everywhere
    held = supply_pressure_held(plant, rep.sim, pump)
    assert np.all(held < plant.supply.pressure_pa)
    np.testing.assert_allclose(supply_flow(plant, rep.sim, held), pump, rtol=1e-6)


def test_supply_pressure_below_its_threshold_fails(planned, tmp_path):
    robot = _robot_copy(tmp_path, **{"supply.min_supply_pressure_pa": 1.5e7})  # above the 140 bar supply
    code, rep, out = _simulate(planned, "--robot", robot)
    sup = [f for f in rep["failures"] if f["kind"] == "supply-pressure"]
    assert code == 3 and sup and sup[0]["time_s"] == pytest.approx(0.002) and "pump-flow" not in out, out


def test_valve_saturation_beyond_its_fraction_fails(planned, tmp_path):
    robot = _robot_copy(tmp_path, **{"validation.saturation_level": 1.0e-4})
    code, rep, out = _simulate(planned, "--robot", robot)
    sim = np.genfromtxt(planned.with_name("plan_sim.csv"), delimiter=",", names=True)
    u = np.column_stack([sim[f"u_leg{i + 1}"] for i in range(6)])
    frac = float(np.mean(np.any(np.abs(u) >= 1e-4, axis=1)))
    sat = [f for f in rep["failures"] if f["kind"] == "valve-saturation"]
    assert frac > 0.01 and code == 3 and sat and sat[0]["value"] == pytest.approx(frac, abs=1e-9), out
    assert sat[0]["time_s"] == pytest.approx(float(sim["t_s"][np.argmax(np.any(np.abs(u) >= 1e-4, axis=1))]))


def test_leg_end_stop_contact_fails(planned):
    """leg5 commanded 0.5 mm into its retracted end stop (input check off): the simulated leg
    reaches the stop, the validation fails with 'end-stop' at the time the leg passes it."""
    from dynamics.trajectory_io import read_trajectory_file
    from planner.validate import ValidationSettings, validate_trajectory
    robot = load_robot("iwr")
    tf = read_trajectory_file(planned, robot.full_joint_names, [j.type for j in robot.serial.joints] + ["prismatic"] * 6)
    tr = tf.trajectory
    s, ds, dds = _septic((tr.t - 1.0) / 1.0)
    q, qd, qdd = tr.q.copy(), tr.qd.copy(), tr.qdd.copy()
    q[:, 8] -= 5.5e-3 * s  # leg5 (l1, l2, a3, a4, leg1..leg6): its 5 mm margin + 0.5 mm beyond
    qd[:, 8] -= 5.5e-3 * ds
    qdd[:, 8] -= 5.5e-3 * dds
    from dataclasses import replace
    bad = replace(tr, q=q, qd=qd, qdd=qdd)
    rep = validate_trajectory(robot, bad, ValidationSettings(check_input=False), planned_tool=tf.tool)
    stop = [f for f in rep.failures if f.kind == "end-stop"]
    assert stop and "leg5" in stop[0].message and rep.end_stop_contact
    k = int(np.argmax(rep.sim.legs[:, 4] < robot.stewart.leg.length_min))
    assert stop[0].time_s == pytest.approx(float(rep.t[k]))
    t_cmd = float(tr.t[np.argmax(q[:, 8] < robot.stewart.leg.length_min)])  # the command passes the stop
    # within one control period of the command or after it (the load feedforward tracks the
    # command to within a sample: the leg may pass the stop in the period before the command's sample)
    assert t_cmd - tr.dt - 1e-9 <= stop[0].time_s < t_cmd + 0.5, (t_cmd, stop[0].time_s)


def test_servo_axis_closed_forms():
    """dynamics.servo_axis Eq. (2): under a constant commanded acceleration a with full velocity
    feedforward the following error settles at (1 - k_a) a / w^2; a command step decays as the
    second-order step response e(t) = h exp(-zeta w t) (cos(w_d t) + zeta w / w_d sin(w_d t))."""
    ax = ServoAxis(bandwidth_hz=10.0, damping=0.7, velocity_feedforward=1.0, acceleration_feedforward=0.8)
    dt, a = 1e-3, 0.1
    t = np.arange(0.0, 2.0, dt)
    r = simulate_servo_axes((ax,), dt, (0.5 * a * t**2)[:, None], (a * t)[:, None], np.full((len(t), 1), a))
    # the first-order hold of q_c = a t^2 / 2 sits a dt^2 / 12 above the parabola on average
    assert r.error[-1, 0] == pytest.approx(0.2 * a / ax.omega**2, rel=2e-2)
    h = 1e-3
    qc = np.where(t >= 0.1, h, 0.0)
    r = simulate_servo_axes((ServoAxis(10.0, 0.7, 1.0, 0.0),), dt, qc[:, None], np.zeros((len(t), 1)),
                            np.zeros((len(t), 1)))
    w, z = ax.omega, 0.7
    wd = w * math.sqrt(1 - z * z)
    tt = t[t >= 0.1 + dt] - 0.1
    # the hold ramps the step over the period before it; compare after it
    tau = tt + 0.5 * dt  # the ramp from t = 0.1 - dt to 0.1: centred half a period before the step
    e_ref = h * np.exp(-z * w * tau) * (np.cos(wd * tau) + z * w / wd * np.sin(wd * tau))
    np.testing.assert_allclose(r.error[t >= 0.1 + dt, 0], e_ref, atol=2e-2 * h)


def test_noise_on_l2_is_refused(planned, tmp_path):
    """1 mm of measurement-like noise on the l2 command (seeded): its sample-to-sample jumps are
    far beyond l2's 20 mm/s, so the file is refused before any simulation, naming l2."""
    comments, header, A = _read(planned)
    A[:, header.index("l2_m")] += 1e-3 * np.random.default_rng(0).standard_normal(len(A))
    r = run("simulate", _write(tmp_path / "noise.csv", comments, header, A))
    text = " ".join(r.output.split())
    assert r.exit_code == 2 and "of l2 at sample" in text and "input trajectory refused" in text, text


def test_report_carries_the_plans_compensation(tmp_path):
    """plan --compensate ... --validate: the report's compensation summary (max offset over the
    samples) equals the compensation's own figure in the metadata (max over the waypoints)."""
    (tmp_path / "line.csv").write_text(LINE.replace(",2\n", ",10\n"))
    out = tmp_path / "c.csv"
    r = run("plan", tmp_path / "line.csv", "--out", out, "--no-approach", "--spacing", "5", "--compensate",
            "wrench:0,0,-500,0,0,0", "--validate")
    assert r.exit_code in (0, 3), r.output
    meta = json.loads(out.with_suffix(".json").read_text())
    comp = meta["validation"]["compensation"]
    assert comp["model"].startswith("wrench") and comp["iterations"] >= 1
    assert comp["max_offset_m"] == pytest.approx(meta["compensation"]["offset_max_um"] * 1e-6, rel=1e-6)


def test_servo_affine_scan_equals_the_step_by_step_recursion():
    """dynamics.servo_axis.affine_scan (the prefix scan the servo axes run on) against the plain
    recursion x_{k+1} = A x_k + d_k, step by step, for a stable 2 x 2 A (a servo axis's FOH
    matrix) and K = 5000, and for K = 1 and 2."""
    from dynamics.servo_axis import foh_matrices, affine_scan
    A, _, _ = foh_matrices(ServoAxis(8.0, 0.9), 0.002)
    rng = np.random.default_rng(3)
    for K in (1, 2, 5000):
        d = rng.normal(size=(K, 2))
        x, ref = np.zeros(2), []
        for k in range(K):
            x = A @ x + d[k]
            ref.append(x)
        np.testing.assert_allclose(affine_scan(A, d), np.array(ref), rtol=1e-11, atol=1e-12 * np.abs(ref).max())
