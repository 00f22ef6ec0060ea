"""Closed-loop simulation (dynamics.simulate): the integration scheme against a tight CVODES run,
rest at the static equilibrium, the reference construction, the trajectory CSV reader and the
``stiffplan simulate`` command."""
import json
import subprocess
import sys
import os

import casadi as ca
import numpy as np
import pytest

from dynamics.description import load_robot
from dynamics.disturbances import MillingForce, ToolLoad
from dynamics.hybrid_plant import iwr_plant, load_platform_dynamics
from dynamics.hydraulics import spool_rhs
from dynamics.integrate import Cvodes, period_step
from dynamics.simulate import (StatePacking, initial_state, plant_rhs, reference_from_legs, spool_transition,
                               trapezoid_period)
from dynamics.stewart import inverse_kinematics
from dynamics.trajectory_io import TrajectoryFileError, read_trajectory_csv

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def iwr():
    robot = load_robot("iwr")
    plant = iwr_plant(robot, load_platform_dynamics("iwr"))
    return robot, plant


def _rest_reference(plant, legs, K=2, g=(0.0, 0.0, -9.80665)):
    L = np.repeat(np.asarray(legs, float)[None], K, 0)
    return reference_from_legs(plant.model, np.arange(K) * 0.002, L, 0 * L, 0 * L, np.asarray(g))


def test_trapezoid_matches_tight_cvodes_open_loop(iwr):
    """IWR legs with spool dynamics under milling, valves stepped open: 40 ms of the scheme
    (4 substeps of 0.5 ms, Newton matrix per period) against CVODES at 1e-10."""
    robot, plant = iwr
    ref = _rest_reference(plant, [0.70, 0.71, 0.69, 0.72, 0.70, 0.705], g=(0.0, -5.0, -8.0))
    x0 = initial_state(plant, ref)
    sp = StatePacking(plant)
    load = ToolLoad(milling=MillingForce())
    core = plant_rhs(plant, load)
    # full rhs for CVODES: core + the spools' own ODE
    x = ca.SX.sym("x", sp.n)
    u = ca.SX.sym("u", 9)
    ds, dsd = spool_rhs(plant.valve, x[sp.s], x[sp.sd], u[0:6])
    full = ca.Function("full", [x, u, ca.SX.sym("p", 0)],
                       [ca.vertcat(core(x[0:sp.n_core], ca.vertcat(x[sp.s], u[6:9]), ca.DM.zeros(0)), ds, dsd)])
    cmd = np.array([0.05, -0.05, 0.02, 0.0, -0.03, 0.04])
    g = ref.g[0]
    n = 20
    cv = period_step(full, 0.002, 1, Cvodes(abstol=1e-10, reltol=1e-10))
    xc = x0.copy()
    traj_c = []
    for _ in range(n):
        xc = np.asarray(cv(xc, np.concatenate([cmd, g]), np.zeros(0))[0]).ravel()
        traj_c.append(xc)
    moved = np.linalg.norm(traj_c[-1][sp.p] - x0[sp.p])
    errs = {}
    for substeps, iters in ((4, 2), (16, 4)):
        step = trapezoid_period(core, 0.002, substeps, iters, False, spool_transition(plant.valve, 0.002 / substeps))
        xa = x0.copy()
        e_pos = e_p = 0.0
        for k in range(n):
            a, b, _ = step(xa[:sp.n_core], xa[sp.n_core:], cmd, g)
            xa = np.concatenate([np.asarray(a).ravel(), np.asarray(b).ravel()])
            xc = traj_c[k]
            e_pos = max(e_pos, np.max(np.abs(xa[sp.p] - xc[sp.p])))
            e_p = max(e_p, np.max(np.abs(xa[sp.p1.start:sp.p2.stop] - xc[sp.p1.start:sp.p2.stop])))
            np.testing.assert_allclose(xa[sp.s], xc[sp.s], atol=1e-8)  # the spools are exact
        errs[substeps] = (e_pos, e_p)
    # The default (4 substeps, 2 simplified-Newton iterations) after this valve step, the harshest
    # case for a Newton matrix taken at the period start: position within 2 % of the motion,
    # pressures within 3 bar of their ~50 bar swings (closed loop agrees much better, see
    # test_held_newton_matrix_in_closed_loop). Refined (16 substeps, 4 iterations) the scheme
    # converges to CVODES: 0.1 % and 0.1 bar.
    assert errs[4][0] < 2e-2 * moved and errs[4][1] < 3e5
    assert errs[16][0] < 1e-3 * moved and errs[16][1] < 1e4
    assert moved > 1e-4  # the valves really moved the platform (not a trivial comparison)


def test_held_newton_matrix_in_closed_loop(iwr):
    """The default scheme (4 substeps, Newton matrix held over chunks of 250 periods) against 16
    substeps, 3 Newton iterations and the matrix renewed every period: IWR under milling with the
    phase-lag controller, tool point within 2 % of its motion."""
    from dynamics.control.registry import make_controller
    from dynamics.simulate import SimSettings, simulate
    from dynamics.hybrid_plant import tool_poses
    robot, plant = iwr
    ref = _rest_reference(plant, [0.70, 0.71, 0.69, 0.70, 0.70, 0.71], K=300, g=(0.0, -6.0, -7.7))
    load = ToolLoad(milling=MillingForce())
    c = make_controller("phase-lag", plant.context(0.002), ref.packed()[:, 0], load_model=load)
    pos = []
    for S in (SimSettings(substeps=16, newton_iterations=3, chunk=100, jacobian="period"),
              SimSettings(substeps=4, chunk=250, jacobian="chunk")):
        res = simulate(plant, c, ref, load=load, settings=S)
        I = np.repeat(np.eye(3)[None], len(res.p), 0)
        pos.append(tool_poses(plant.model, plant.tool_rotation, I, np.zeros((len(res.p), 3)), res.R, res.p)[0])
    motion = np.abs(pos[0] - pos[0][0]).max()
    assert motion > 1e-5
    assert np.abs(pos[1] - pos[0]).max() < 0.02 * motion


def test_initial_state_is_at_rest(iwr):
    """Static leg forces from the inverse dynamics hold the platform: with the valves closed (and
    no null leakage) it stays within 0.1 um over 20 ms (the pressures balance gravity)."""
    from dataclasses import replace
    robot, plant = iwr
    plant = replace(plant, valve=replace(plant.valve, leakage=0.0))
    ref = _rest_reference(plant, [0.70, 0.71, 0.69, 0.72, 0.70, 0.705], g=(0.0, -5.0, -8.0))
    x0 = initial_state(plant, ref)
    sp = StatePacking(plant)
    core = plant_rhs(plant, ToolLoad())
    step = trapezoid_period(core, 0.002, 4, 2, False, spool_transition(plant.valve, 0.0005))
    x = x0.copy()
    for _ in range(10):
        a, b, _ = step(x[:sp.n_core], x[sp.n_core:], np.zeros(6), ref.g[0])
        x = np.concatenate([np.asarray(a).ravel(), np.asarray(b).ravel()])
    assert np.linalg.norm(x[sp.p] - x0[sp.p]) < 1e-7
    f = np.asarray(core(x0[:sp.n_core], np.concatenate([np.zeros(6), ref.g[0]]), np.zeros(0))).ravel()
    assert np.max(np.abs(f[sp.xd])) < 1e-6  # zero acceleration at t = 0


def test_reference_from_legs_inverts_kinematics(iwr):
    robot, plant = iwr
    m = plant.model
    t = np.arange(200) * 0.002
    L = 0.70 + 0.01 * np.sin(2 * np.pi * 2.0 * t[:, None] + np.arange(6)[None])
    ld = np.gradient(L, 0.002, axis=0)
    ldd = np.gradient(ld, 0.002, axis=0)
    ref = reference_from_legs(m, t, L, ld, ldd, np.array([0, 0, -9.81]))
    Lr, _ = inverse_kinematics(m.a, m.b, ref.R, ref.p)
    np.testing.assert_allclose(Lr, L, atol=1e-11)
    # the twist integrates to the poses: central difference of p equals v
    v_fd = np.gradient(ref.p, 0.002, axis=0)
    np.testing.assert_allclose(v_fd[5:-5], ref.xd[5:-5, :3], atol=2e-5)


def _write_csv(path, robot, K=50, extra=True, bad_line=None, step=1e-4):
    names = robot.full_joint_names
    units = ["m" if j.type == "prismatic" else "rad" for j in robot.serial.joints] + ["m"] * 6
    pos = [f"{n}_{u}" for n, u in zip(names, units)]
    vel = [f"{n}_{u}_s" for n, u in zip(names, units)]
    q0 = np.array(robot.home)
    rows = []
    for k in range(K):
        q = q0.copy()
        q[-6:] += step * k
        rows.append([k * 0.002, 1 if 10 <= k < 40 else (0 if k < 10 else 2), 0.001 * k if 10 <= k < 40 else np.nan]
                    + q.tolist() + [0.0] * (len(q) - 6) + [step / 0.002] * 6 + ([7.0] if extra else []))
    with open(path, "w") as fh:
        fh.write("# stiffplan trajectory: robot iwr; segment 0 approach, 1 path, 2 retreat; SI units\n")
        fh.write(",".join(["t_s", "segment", "s_m"] + pos + vel + (["index"] if extra else [])) + "\n")
        for j, r in enumerate(rows):
            cells = [f"{v:.10g}" for v in r]
            if bad_line is not None and j == bad_line:
                cells[5] = "abc"
            fh.write(",".join(cells) + "\n")


def test_trajectory_csv_reader(tmp_path, iwr):
    robot, _ = iwr
    types = [j.type for j in robot.serial.joints] + ["prismatic"] * 6
    p = tmp_path / "t.csv"
    _write_csv(p, robot)
    tr = read_trajectory_csv(p, robot.full_joint_names, types)
    assert tr.n_samples == 50 and abs(tr.dt - 0.002) < 1e-12
    assert [k.value for k in tr.segment_kinds] == ["approach", "path", "retreat"]
    np.testing.assert_allclose(tr.qd[:, -6:], 0.05)
    np.testing.assert_allclose(tr.q[3, -6:], np.array(robot.home[-6:]) + 3e-4)
    # the whole-table parse (plain rows) and the line-by-line reader (a comment and a blank line
    # among the rows send the file there) read the same numbers; the lines of the samples follow
    from dynamics.trajectory_io import read_trajectory_file
    lines = p.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("t_s"))
    q = tmp_path / "q.csv"
    q.write_text("\n".join(lines[:k + 3] + ["# a note", ""] + lines[k + 3:]) + "\n")
    fast, slow = (read_trajectory_file(f, robot.full_joint_names, types) for f in (p, q))
    for name in ("t", "q", "qd", "qdd"):
        np.testing.assert_array_equal(getattr(fast.trajectory, name), getattr(slow.trajectory, name))
    assert fast.lines[:3] == (k + 2, k + 3, k + 4) and slow.lines[:3] == (k + 2, k + 3, k + 6)
    _write_csv(p, robot, bad_line=7)
    with pytest.raises(TrajectoryFileError, match=r"line 10: value 'abc'"):
        read_trajectory_csv(p, robot.full_joint_names, types)
    p.write_text("t_s,l1_m\n0,1\n0.002,1\n")
    with pytest.raises(TrajectoryFileError, match="missing column 'l2_m'"):
        read_trajectory_csv(p, robot.full_joint_names, types)


def test_cli_simulate_json_and_user_errors(tmp_path, iwr):
    robot, _ = iwr
    p = tmp_path / "t.csv"
    _write_csv(p, robot, K=60)  # the legs start at 50 mm/s from rest: refused by the input check
    env = dict(os.environ, PYTHONPATH=ROOT, MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "service.cli", "simulate", str(p), "--json"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 2 and "jerk of leg1 at sample 0" in " ".join(r.stderr.split()), r.stderr
    _write_csv(p, robot, K=60, step=0.0)  # at rest at home
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert r.returncode in (0, 3), r.stderr
    d = json.loads(r.stdout)
    assert r.returncode == (0 if d["passed"] else 3)  # 3: the validation failed
    for k in ("max_leg_error_m", "max_tool_error_m", "valve_saturation_fraction", "p_min_pa", "p_max_pa", "passed",
              "real_time_factor"):
        assert k in d
    assert 0 < d["p_min_pa"] < d["p_max_pa"] < 1.4e7 * 1.01
    out = tmp_path / "sim.csv"
    r = subprocess.run(cmd[:-1] + ["--controller", "nope", "--out", str(out)], capture_output=True, text=True,
                       env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 2
    assert "nope" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_milling_force_of_publication_I():
    """Publication I's cutter (R = 100 mm, 51 teeth, 85 mm/min, 10 mm, 60 rpm): the force repeats
    at the tooth frequency, "about 51 Hz"; the exact chip thickness of two circles is f_z sin(phi)
    to first order; the window keeps the cutter out of the work outside the path."""
    from dynamics.disturbances import chip_thickness, milling_force_numeric, tool_force_numeric
    m = MillingForce()
    assert m.tooth_frequency_hz == pytest.approx(51.0)
    t = np.arange(0.0, 1.0, 1e-4)
    F = milling_force_numeric(m, t)
    spec = np.abs(np.fft.rfft(F[:, 0] - F[:, 0].mean()))
    assert np.fft.rfftfreq(len(t), 1e-4)[np.argmax(spec)] == pytest.approx(51.0)
    phi = np.linspace(0.0, m.engagement_angle_rad, 7)
    h = np.array([float(chip_thickness(m, p)) for p in phi])
    np.testing.assert_allclose(h, m.feed_per_tooth_m * np.sin(phi), atol=1e-3 * m.feed_per_tooth_m)
    # mean tangential force: k_c a_p times the sum over the teeth in contact of f_z sin(phi),
    # averaged over a turn = z / (2 pi) f_z (1 - cos(phi_e)); the feed component (tangential
    # force times cos(phi) <= 1 plus 0.3 x the radial one times sin(phi) <= 0.44) lies within
    # -10 % / +15 % of it
    mean_ft = m.k_c_pa * m.depth_m * m.teeth / (2 * np.pi) * m.feed_per_tooth_m * (1 - np.cos(m.engagement_angle_rad))
    assert 0.9 * mean_ft < -F[:, 0].mean() < 1.15 * mean_ft
    load = ToolLoad(milling=m, milling_window_s=(0.2, 0.6))
    Fw = tool_force_numeric(load, t)
    assert np.all(Fw[t < 0.2] == 0) and np.all(Fw[t > 0.6] == 0)
    np.testing.assert_allclose(Fw[(t >= 0.2) & (t <= 0.6)], F[(t >= 0.2) & (t <= 0.6)])


def test_compiled_plant_step_through_the_function_seam(tmp_path, monkeypatch, iwr):
    """Issue 19 item 4: the simulation's compiled Functions come from the function seam
    (dynamics.function_source): plain (the virtual machine) and recorded as wanted until a build
    compiles them (gcc; here a 1-substep, 1-iteration period, whose C compiles in seconds), then
    loaded from the cache directory. A controller with a gains vector (phase-lag) runs as one
    block of periods (``sim_block``: the controller and the plant step), one without
    (phase-lag+ff) on the plant step (``sim_step``) with the controller on the virtual machine; each
    closed loop gives the same states from both sources (the libraries are generated from the
    same Functions). The keys do not depend on the trajectory (a validation of another trajectory
    finds the libraries simulation_functions prepared)."""
    from dynamics.control.registry import make_controller
    from dynamics.function_source import function_source
    from dynamics.hybrid_plant import hybrid_reference
    from dynamics.simulate import SimSettings, simulate
    from planner.validate import ValidationSettings, simulation_functions, validate_trajectory
    from tests.test_convergence import leg_move
    cache = tmp_path / "cache"
    monkeypatch.setenv("STIFFPLAN_CACHE_DIR", str(cache))
    sim = SimSettings(substeps=1, newton_iterations=1, period=0.002, chunk=25)
    robot, plant = iwr
    ref, _, _ = hybrid_reference(robot, plant.model, leg_move(robot, K=60, dl=0.004, dur=0.1))

    def run(name):
        return simulate(plant, make_controller(name, plant.context(0.002), ref.packed()[:, 0]), ref, settings=sim)

    src = function_source()
    assert src.directory == cache and not src.wanted
    plain, plain_ff = run("phase-lag"), run("phase-lag+ff")
    assert sorted(p.name.split("-")[0] for p in src.wanted) == ["sim_block", "sim_step"] and src.hits == 0
    result = src.build(jobs=2)
    assert len(result.compiled) == 2 and all((cache / c).is_file() for c in result.compiled)
    compiled, compiled_ff = run("phase-lag"), run("phase-lag+ff")  # new controllers: new loops are built
    assert src.hits == 2 and plain.success and compiled.success and compiled_ff.success
    for a, b in ((compiled, plain), (compiled_ff, plain_ff)):
        np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-12 * np.abs(b.x).max())
    assert np.abs(plain.leg_error).max() > 1e-6  # the loop did move the legs
    # the validation's plant (description -> plant, no tool load) has the keys of simulation_functions
    vs = ValidationSettings(sim=sim, check_input=False, servo=False, compliance=False)
    fs = simulation_functions(robot, vs)
    assert src.hits == 4 and [f.name() for f in fs] == ["sim_step", "sim_block"]
    assert all("External" in repr(f) for f in fs)
    other = leg_move(robot, K=40, dl=-0.003, dur=0.05)
    rep = validate_trajectory(robot, other, vs)
    assert src.hits == 5 and rep.sim.success


def test_controller_gains_as_an_input_give_the_same_law(iwr):
    """The linear leg controllers' trajectory-dependent numbers (dynamics.control.linear
    ``gain_vector``) as a Function input: the law evaluates to exactly the law with them as constants
    on random states, the closed loop to exactly the loop with the controller's constants, and the
    closed-loop block's serialisation (its cache key) is the same for controllers designed at two
    different start poses, whose gains differ."""
    from dynamics.control.base import REF_N
    from dynamics.control.registry import make_controller
    from dynamics.function_keys import function_key
    from dynamics.simulate import SimSettings, controller_function, closed_loop_block
    robot, plant = iwr
    ctx = plant.context(0.002)
    leg = robot.stewart.leg
    refs = [_rest_reference(plant, np.full(6, leg.length_min + f * (leg.length_max - leg.length_min)), K=1)
            for f in (0.3, 0.7)]
    rng = np.random.default_rng(5)
    sp = StatePacking(plant)
    sim = SimSettings(substeps=1, newton_iterations=1, chunk=3)
    scale = np.r_[np.ones(13), np.full(12, 1e6), 1.0, np.ones(sp.n - 26)]
    for name in ("p", "phase-lag", "acc-fb"):
        c0, c1 = (make_controller(name, ctx, r.packed()[:, 0]) for r in refs)
        assert not np.allclose(c0.gain_vector(ctx), c1.gain_vector(ctx))
        fixed = controller_function(plant, ctx, c1, ToolLoad())
        param = controller_function(plant, ctx, c1, ToolLoad(), gains=True)
        x = initial_state(plant, refs[1])
        for _ in range(3):
            args = [x + rng.normal(0, 1e-3, sp.n) * scale, rng.normal(0, 1e-3, c1.n_state()),
                    refs[1].packed()[:, 0] + rng.normal(0, 1e-3, REF_N), rng.normal(0, 1e-5, 6),
                    rng.normal(0, 1e3, 12)]
            for a, b in zip(fixed(*args), param(*args, c1.gain_vector(ctx))):
                assert np.array_equal(np.asarray(a), np.asarray(b))
        keys = {function_key(closed_loop_block(plant, ctx, c, ToolLoad(), sim, 3)) for c in (c0, c1)}
        assert len(keys) == 1
