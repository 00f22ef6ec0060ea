"""End-to-end matrix: every command and documented flag of docs/cli.md on a short
path (issue 16 item 1), so that no refactor breaks a command unseen.

The path is a 10 mm line through point A at the thesis orientation and 10 mm/s (2 waypoints at
5 mm spacing); planned trajectories are shared between the cases by module-scoped fixtures.
Commands run in this process through typer's CliRunner (as tests/test_cli_outputs.py does); a
subprocess only where the process boundary is the point (examples/*.py, serve + submit,
``--version`` through the console entry point).

Each row checks what the flag promises by a route other than the command's own success line:
files that exist and parse (CSV header and sample count against the JSON duration and period),
the JSON's settings echo the flag, the exit status follows the validation's verdict (0 passed,
3 failed with the report written, 2 a user's mistake).

Helpers adding a flag: add a row to PLAN_ROWS (or a test beside the command's).
"""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynamics.control.registry import controller_names
from service.cli import app

ROOT = Path(__file__).resolve().parents[1]
HEADER = "x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n"
LINE = HEADER + "1495,1000,0,150,0,-150,10\n1505,1000,0,150,0,-150,10\n"
FAST = ["--spacing", "5"]
HOME = "1.0,0.25,30,-65,0.705,0.705,0.705,0.705,0.705,0.705"  # iwr home (deg for a3, a4)
START = "1.05,0.25,30,-65,0.705,0.705,0.705,0.705,0.705,0.705"


def run(*args, env: dict | None = None):
    return CliRunner().invoke(app, [str(a) for a in args], env=env)


def _sub_env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT), "STIFFPLAN_CACHE_DIR": "off", "MPLBACKEND": "Agg"}


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("e2e")
    (d / "line.csv").write_text(LINE)
    return d


@pytest.fixture(scope="module")
def path_only(work) -> Path:
    """The line planned without approach and retreat (about 1.1 s of trajectory)."""
    out = work / "path_only.csv"
    r = run("plan", work / "line.csv", "--out", out, "--no-approach", *FAST)
    assert r.exit_code == 0, r.output
    return out


def _csv_rows(p: Path) -> tuple[list[str], int]:
    lines = [ln for ln in p.read_text().splitlines() if ln and not ln.startswith("#")]
    return lines[0].split(","), len(lines) - 1


def _meta(csv_path: Path) -> dict:
    return json.loads(csv_path.with_suffix(".json").read_text())


# --------------------------------------------------------------------------------------- plan
# (id, extra args, check(meta, csv path, output)) - each plans the short line once.
def _settings(meta: dict) -> dict:
    return meta["settings"]


def _dwell_samples(csv_path: Path) -> int:
    """Samples at the end of the approach move whose joint positions equal the first path
    sample's (the dwell before the cut)."""
    import csv
    with open(csv_path) as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], rows[1:]
    seg, cols = head.index("segment"), [i for i, h in enumerate(head) if h in ("l2_m", "a3_rad", "leg1_m")]
    first = next(k for k, r in enumerate(body) if float(r[seg]) == 1)
    n = 0
    while n < first and all(body[first - 1 - n][i] == body[first][i] for i in cols):
        n += 1
    return n


def _ramp_s(csv_path: Path) -> float:
    """Time [s] from the path's start until the tool first reaches 99 % of its top path speed."""
    r = np.genfromtxt(csv_path, delimiter=",", names=True)
    on = r["segment"] == 1
    t, v = r["t_s"][on], r["tool_speed_m_s"][on]
    return float(t[np.argmax(v >= 0.99 * v.max())] - t[0])


PLAN_ROWS = [
    ("default", [], lambda m, c, o: [k for k in m["segment_kinds"]] == ["approach", "path", "retreat"]),
    ("no-approach", ["--no-approach"], lambda m, c, o: m["segment_kinds"] == ["path"]),
    ("index-min-eig", ["--index", "min-eig"], lambda m, c, o: _settings(m)["index"] == "min-eig"),
    ("spacing", ["--spacing", "2.5", "--angle-spacing", "1"], lambda m, c, o: len(m["waypoints"]) == 5 and _settings(m)["spacing"] == 0.0025),
    ("seed-restarts", ["--seed", "5", "--anchor-restarts", "2"], lambda m, c, o: m["seed"] == 5),
    ("feed", ["--feed", "5"], lambda m, c, o: abs(_settings(m)["feed"] - 0.005) < 1e-12),
    ("no-smoothing", ["--no-smoothing"], lambda m, c, o: _settings(m)["smoothing"] is False),
    ("max-loss", ["--max-loss", "0.5"], lambda m, c, o: abs(_settings(m)["smoothing_loss"] - 0.005) < 1e-12),
    ("period", ["--period", "4"], lambda m, c, o: abs(_settings(m)["dt"] - 0.004) < 1e-12),
    ("anchor", ["--anchor", "0"], lambda m, c, o: m["anchor_waypoint"] == 0),
    ("start-end", ["--start", START, "--end", HOME],
     lambda m, c, o: np.allclose(_settings(m)["start"][:2], [1.05, 0.25]) and _settings(m)["end"][0] == 1.0),
    ("lock", ["--lock", "l2"], lambda m, c, o: m["locked_joints"] == _settings(m)["locked"] == ["l1", "l2"]
     and m["default_locked_joints"] == ["l1"] and "locked along the cut: l1, l2" in o),
    ("unlock", ["--unlock", "l1"], lambda m, c, o: m["locked_joints"] == _settings(m)["locked"] == []
     and "locked along the cut: none" in o),
    ("load", ["--load", "3000"], lambda m, c, o: abs(_settings(m)["tool_load"] - 3000.0) < 1e-9),
    ("force-verbose", ["--force", "--verbose"], lambda m, c, o: m["segment_kinds"][1] == "path"),
    ("quiet", ["--quiet"], lambda m, c, o: m["segment_kinds"][1] == "path"),
    ("path-tolerance", ["--path-tolerance", "0.005"],
     lambda m, c, o: abs(_settings(m)["path_tolerance"] - 5e-6) < 1e-15 and m["path_fidelity"]["success"]
     and m["path_fidelity"]["tolerance_m"] == _settings(m)["path_tolerance"]
     and 0 <= m["path_fidelity"]["max_deviation_m"] <= 5e-6 and "path: the tool keeps within" in o),
    ("compensate-milling", ["--compensate", "milling"], lambda m, c, o: m["compensation"]["model"]["kind"] == "milling"
     and 10 < m["compensation"]["offset_mean_um"] < 40 and "deflection compensation (milling)" in o),
    ("dwell", ["--dwell", "0.5"], lambda m, c, o: _settings(m)["dwell"] == 0.5 and _dwell_samples(c) >= 250),
    ("cut-ramp", ["--cut-ramp", "1"], lambda m, c, o: _settings(m)["cut_ramp"] == 1.0 and _ramp_s(c) >= 0.5),
    ("compensate-wrench", ["--compensate", "wrench:0,0,-500,0,0,0"],
     lambda m, c, o: m["compensation"]["model"]["wrench"] == [0, 0, -500, 0, 0, 0]
     and m["compensation"]["success"] and m["compensation"]["offset_max_um"] > 0),
]


def _check_plan_files(csv_path: Path, meta: dict) -> None:
    cols, n = _csv_rows(csv_path)
    assert cols[:3] == ["t_s", "segment", "s_m"]
    dt = meta["settings"]["dt"]
    assert abs((n - 1) * dt - sum(meta["segment_durations_s"])) < 2.5 * dt * len(meta["segment_durations_s"])


@pytest.mark.parametrize("name,args,check", PLAN_ROWS, ids=[r[0] for r in PLAN_ROWS])
def test_plan_options(work, name, args, check):
    out = work / f"plan_{name}.csv"
    r = run("plan", work / "line.csv", "--out", out, *(FAST if "--spacing" not in args else []), *args)
    assert r.exit_code == 0, r.output
    meta = _meta(out)
    _check_plan_files(out, meta)
    assert check(meta, out, r.output), json.dumps(meta.get("settings"))


@pytest.mark.parametrize("index", ["translational", "deflection"])
def test_plan_other_indices(work, index):
    out = work / f"plan_{index}.csv"
    r = run("plan", work / "line.csv", "--out", out, "--index", index, "--no-approach", *FAST)
    assert r.exit_code == 0, r.output
    assert _meta(out)["settings"]["index"] == index


def test_plan_json_plots_report(work):
    out, plots, report = work / "pj.csv", work / "pj_plots", work / "pj.html"
    r = run("plan", work / "line.csv", "--out", out, "--plots", plots, "--report", report, "--json",
            "--no-approach", *FAST)
    assert r.exit_code == 0, r.output
    summary = json.loads(r.output.strip().splitlines()[-1])
    assert summary["success"] and summary["trajectory_csv"] == str(out)
    pngs = sorted(plots.glob("*.png"))
    assert pngs and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    page = report.read_text()
    assert page.lstrip().lower().startswith("<!doctype html")
    # the report's download links are the files written beside it (resolved from the report's folder)
    hrefs = re.findall(r"<a href='([^']+)' data-artefact=", page)
    assert sorted((report.parent / h).resolve() for h in hrefs) == sorted(
        p.resolve() for p in [out, out.with_suffix(".json"), *pngs])
    # the summary at the display's units: the anchor's l1 (prismatic) in mm, a3 (revolute) in deg
    q = summary["anchor_joints"]
    assert f"l1 {q[0] * 1e3:.6g} mm" in page and f"a3 {math.degrees(q[2]):.6g} deg" in page
    assert "<td>yes</td>" in page and not re.search(r"<td>(True|False|None)</td>", page)


def test_plan_units_and_other_formats(work):
    """--length-unit/--angle-unit on a header without units; JSON, segments and G-code examples
    with --orientation (a G-code file without A B C words)."""
    (work / "plain.csv").write_text("x,y,z,roll,pitch,yaw,feed\n1495,1000,0,150,0,-150,10\n1505,1000,0,150,0,-150,10\n")
    r = run("plan", work / "plain.csv", "--out", work / "plain_out.csv", "--length-unit", "mm", "--angle-unit", "deg",
            "--no-approach", *FAST)
    assert r.exit_code == 0, r.output
    ref, _ = _csv_rows(work / "plain_out.csv")
    (work / "line.nc").write_text("G21 G90\nG0 X1495 Y1000 Z0\nG1 X1505 F600\n")  # F in mm/min: 10 mm/s
    r = run("plan", work / "line.nc", "--out", work / "nc_out.csv", "--orientation", "150,0,-150", "--no-approach",
            *FAST)
    assert r.exit_code == 0, r.output
    a = np.genfromtxt(work / "plain_out.csv", delimiter=",", names=True)
    b = np.genfromtxt(work / "nc_out.csv", delimiter=",", names=True)
    assert a.shape == b.shape and np.allclose(a["x_m"], b["x_m"], atol=1e-9)  # the same line, the same plan


def test_plan_dry_run_writes_nothing(work):
    out = work / "dry" / "t.csv"
    r = run("plan", work / "line.csv", "--out", out, "--dry-run", *FAST)
    assert r.exit_code == 0 and "waypoints" in r.output, r.output
    r = run("plan", work / "line.csv", "--out", out, "--dry-run", "--json", *FAST)
    assert r.exit_code == 0, r.output
    json.loads(r.stdout)
    assert "--out: no effect with --dry-run" in r.stderr  # a warning, on stderr
    assert not (work / "dry").exists()


# ------------------------------------------------------------------- plan --validate, simulate
# the +nn controllers each run an identification experiment first (about 10 s): one row of them
# (test_simulate_identified_feedforward), the registry's own tests cover the names
VALIDATE_ROWS = [(c, d) for c in controller_names() if "+nn" not in c for d in ("none", "milling")]


def _expect_verdict(r, report: dict) -> None:
    """Exit 0 iff the validation passed, 3 iff it failed (the reasons printed)."""
    assert r.exit_code in (0, 3), r.output
    assert (r.exit_code == 0) == bool(report["passed"]), (r.exit_code, report["message"])
    if r.exit_code == 3:
        assert report["message"].startswith("failed:")


@pytest.mark.parametrize("controller,disturbance", VALIDATE_ROWS, ids=[f"{c}-{d}" for c, d in VALIDATE_ROWS])
def test_plan_validate(work, controller, disturbance):
    out = work / f"val_{controller}_{disturbance}.csv".replace("+", "_")
    r = run("plan", work / "line.csv", "--out", out, "--no-approach", "--validate", "--controller", controller,
            "--disturbance", disturbance, *FAST)
    assert "Traceback" not in r.output
    meta = _meta(out)  # written also when the validation fails (docs/validation.md)
    rep = meta["validation"]
    assert rep["controller"].startswith(controller.split("+")[0]) and rep["disturbance"] == disturbance
    _expect_verdict(r, rep)
    if r.exit_code == 3:
        assert "validation" in r.output and "failed" in r.output
        assert rep["failures"] and all(f["time_s"] >= 0 and f["message"] in rep["message"] for f in rep["failures"])


def test_plan_validate_integrator(work):
    """plan --validate --integrator cvodes --substeps N: the report names the integrator and its
    settings; a bad integrator is a user's mistake (exit 2)."""
    out = work / "val_cvodes.csv"
    r = run("plan", work / "line.csv", "--out", out, "--no-approach", "--validate", "--integrator", "cvodes",
            "--substeps", "4", *FAST)
    rep = _meta(out)["validation"]
    _expect_verdict(r, rep)
    assert rep["integration"] == {"integrator": "cvodes", "period_s": 0.002, "substeps": 4, "reltol": 1e-8,
                                  "abstol": 1e-10}
    assert "integration: integrator cvodes" in r.output
    r = run("plan", work / "line.csv", "--out", work / "bad.csv", "--validate", "--integrator", "rk4", *FAST)
    assert r.exit_code == 2 and "--integrator" in r.output and not (work / "bad.csv").exists()


def test_simulate_integrator_substeps(path_only):
    r = run("simulate", path_only, "--integrator", "trapezoid", "--substeps", "32", "--json")
    obj = json.loads(r.output.strip().splitlines()[-1])
    _expect_verdict(r, obj)
    assert obj["integration"]["integrator"] == "trapezoid" and obj["integration"]["substeps"] == 32
    assert obj["integration"]["step_s"] == pytest.approx(0.002 / 32)
    assert obj["vapour_pressure_pa"] == 2339.0 and obj["p_min_step_abs_pa"] > obj["vapour_pressure_pa"]
    assert set(obj["stick_slip"]) == {"occurred", "leg", "frequency_hz", "amplitude_m", "start_s", "end_s"}
    r = run("simulate", path_only, "--substeps", "-1")
    assert r.exit_code == 2 and "--substeps" in r.output
    r = run("simulate", path_only, "--integrator", "euler")
    assert r.exit_code == 2 and "--integrator: 'euler' is not an integrator; allowed: trapezoid, cvodes" in r.output


def test_plan_validate_json_summary(work):
    """--json with --validate: the printed summary carries the verdict and its failures, as the
    metadata JSON does; the exit status follows the verdict."""
    out = work / "val_json.csv"
    r = run("plan", work / "line.csv", "--out", out, "--no-approach", "--validate", "--disturbance", "milling",
            "--json", *FAST)
    summary = json.loads(r.stdout.strip().splitlines()[-1])["validation"]
    rep = _meta(out)["validation"]
    _expect_verdict(r, rep)
    assert summary["passed"] == rep["passed"] and summary["failures"] == rep["failures"]


@pytest.mark.parametrize("disturbance", ["none", "milling"])
def test_simulate_disturbances(work, path_only, disturbance):
    out, plots = work / f"sim_{disturbance}.csv", work / f"sim_{disturbance}_plots"
    r = run("simulate", path_only, "--disturbance", disturbance, "--out", out, "--plots", plots, "--json")
    assert "Traceback" not in r.output
    obj = json.loads(r.output.strip().splitlines()[-1])
    _expect_verdict(r, obj)
    cols, n = _csv_rows(out)
    _, n_traj = _csv_rows(path_only)
    assert cols[0] == "t_s" and n == n_traj  # one row per sample of the trajectory
    assert json.loads(out.with_suffix(".json").read_text())["passed"] == obj["passed"]
    assert len(list(plots.glob("*.png"))) >= 4


def test_simulate_text_robot_controller(path_only):
    r = run("simulate", path_only, "--robot", "iwr", "--controller", "p")
    assert r.exit_code in (0, 3) and ("PASSED" in r.output) == (r.exit_code == 0), r.output
    assert "controller p" in r.output


def test_simulate_identified_feedforward(path_only):
    """--controller phase-lag+nn: the seal friction identified on the plant (thesis ch. 4) in the
    load feedforward; the report names the controller."""
    r = run("simulate", path_only, "--controller", "phase-lag+nn", "--json")
    obj = json.loads(r.output.strip().splitlines()[-1])
    _expect_verdict(r, obj)
    assert obj["controller"] == "phase-lag+nn" and obj["max_leg_error_m"] > 0


def test_simulate_user_mistake(work, path_only):
    r = run("simulate", path_only, "--controller", "nope")
    assert r.exit_code == 2 and "--controller" in r.output
    r = run("simulate", work / "missing.csv")
    assert r.exit_code == 2 and "missing.csv" in r.output


# ------------------------------------------------------------------ stiffness, check-robot, axis
def test_stiffness(work):
    r = run("stiffness", "--joints", "1.749,0.356,28.8,-77.1", "--pose", "1.5,1.0,0,150,0,-150", "--json")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    K = np.asarray(d["K"])
    assert K.shape == (6, 6) and np.allclose(K, K.T, rtol=1e-9, atol=1e-6 * np.abs(K).max())
    r = run("stiffness", "--joints", "1.749,0.356,28.8,-77.1", "--pose", "1.5,1.0,0,150,0,-150", "--robot", "iwr",
            "--load", "3000", "--verbose")
    assert r.exit_code == 0 and "3000" in r.output, r.output


MAP_TINY = ["--size-mm", "10", "--step-mm", "5"]  # 3 x 3 points around point A


def _map_csv(path: Path) -> tuple[list[str], np.ndarray]:
    lines = path.read_text().splitlines()
    return lines[0].split(","), np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])


def test_map_csv_plot_json(work):
    """map --out --plot --json --seed --check-every: the CSV's columns and SI units against the
    flags (mm -> m around --center's default, point A), its centre row against the summary's anchor,
    the PNG, the summary's echo of the flags."""
    csv_path, png = work / "map.csv", work / "map.png"
    r = run("map", *MAP_TINY, "--out", csv_path, "--plot", png, "--json", "--seed", "1", "--check-every", "1")
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    cols, M = _map_csv(csv_path)
    assert cols == ["x_m", "y_m", "z_m", "l1_m", "l2_m", "a3_rad", "a4_rad", "index", "stroke_margin_m"]
    assert M.shape == (9, 9)
    np.testing.assert_allclose(M[:3, 0], [1.495, 1.5, 1.505])  # x fastest, in m
    np.testing.assert_allclose(M[::3, 1], [0.995, 1.0, 1.005])
    assert np.all(M[:, 2] == 0.0) and np.all(M[:, 3] == d["anchor_joints"][0])  # l1 locked at the anchor's
    np.testing.assert_allclose(M[4, 3:7], d["anchor_joints"], atol=1e-6)  # the centre: the anchor (rad)
    assert M[4, 7] == pytest.approx(d["anchor_index"], rel=1e-6)
    assert np.all(M[:, 8] >= 0.005 - 1e-6)  # the IWR's planning stroke margin holds
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert d["settings"]["size_mm"] == 10 and d["settings"]["step_mm"] == 5 and d["seed"] == 1
    assert d["settings"]["check_every"] == 1 and d["counts"]["checks"] == 8 and d["counts"]["points"] == 9
    assert d["index_max"] == pytest.approx(M[:, 7].max()) and d["package_versions"]["numpy"]
    assert d["written"] == [str(csv_path), str(png)]


def test_map_lock_value_index_load(work):
    """map --center --index --lock l1=VALUE --load --robot --quiet: l1 held at the value given
    (mm) everywhere, and the CSV's index is the deflection index that `stiffness` reports for the
    CSV's joints (a second route: the report's deflection under the same load)."""
    from dynamics.description import load_robot
    from dynamics.spatial import rpy_to_matrix
    from stiffness.report import stiffness_report
    csv_path = work / "map_lock.csv"
    r = run("map", "--center", "1500,1000,0,150,0,-150", *MAP_TINY, "--index", "deflection", "--lock", "l1=1760",
            "--load", "3000", "--robot", "iwr", "--quiet", "--out", csv_path)
    assert r.exit_code == 0, r.output
    _, M = _map_csv(csv_path)
    assert np.all(M[:, 3] == 1.76)
    rep = stiffness_report(load_robot("iwr"), M[0, 3:7], M[0, :3], rpy_to_matrix(np.radians([150, 0, -150])),
                           tool_load=3000.0)
    assert M[0, 7] == pytest.approx(3000.0 / rep.deflection_m, rel=1e-9)


def test_map_text_verbose(work):
    r = run("map", *MAP_TINY, "--check-every", "0", "--verbose")
    assert r.exit_code == 0, r.output
    assert "map of 9 points (3 x 3 at 5 mm, min-eig)" in r.output and "0 global checks" in r.output


def test_map_unreachable_centre(work):
    """A centre the robot cannot reach (x = 5 m, beyond the legs' strokes): exit 2, one message
    naming --center, nothing written."""
    out = work / "far.csv"
    r = run("map", "--center", "5000,1000,0,150,0,-150", *MAP_TINY, "--out", out)
    assert r.exit_code == 2 and "--center: centre unreachable" in r.output, r.output
    assert "Traceback" not in r.output and not out.exists()


@pytest.mark.parametrize("args,flag", [
    (["--step-mm", "3"], "--step-mm"), (["--size-mm", "-5"], "--size-mm"), (["--center", "1500,1000,0"], "--center"),
    (["--center", "1500,1000,0,150,0,x"], "--center"), (["--lock", "l9"], "--lock"), (["--lock", "l1=99999"], "--lock"),
    (["--index", "stiffest"], "--index"), (["--check-every", "-1"], "--check-every"), (["--seed", "-1"], "--seed"),
    (["--load", "0", "--index", "deflection"], "--load")])
def test_map_user_mistakes(work, args, flag):
    """A user's mistake: exit 2, the message and the JSON error name the flag; nothing written."""
    out = work / "never.csv"
    r = run("map", *MAP_TINY, *args, "--out", out, "--json")
    assert r.exit_code == 2, r.output
    err = json.loads(r.stdout.splitlines()[0])["error"]
    assert err["field"] == flag and flag in err["message"], err
    assert not out.exists()


def test_check_robot():
    r = run("check-robot", "iwr")
    assert r.exit_code == 0, r.output
    r = run("check-robot", ROOT / "dynamics" / "robots" / "iwr.toml")
    assert r.exit_code == 0, r.output


@pytest.mark.parametrize("robot", ["cmm", ROOT / "dynamics" / "robots" / "cmm.toml"], ids=["builtin", "file"])
def test_tune(robot):
    """tune ROBOT (text) and --json: the seed's rule-of-thumb gains beside the model's, the same
    numbers in both forms; check-robot refuses the cmm (exit 2)."""
    r = run("tune", robot)
    assert r.exit_code == 0, r.output
    rows = {line.split()[0]: line.split() for line in r.stdout.splitlines()[3:7]}
    j = run("tune", robot, "--json")
    assert j.exit_code == 0, j.output
    d = json.loads(j.stdout)
    assert d["robot"] == "cmm" and [x["joint"] for x in d["joints"]] == ["lift", "tilt", "cro", "hro"]
    for x in d["joints"]:
        assert float(rows[x["joint"]][4]) == pytest.approx(x["kp_rule_ma_deg"], rel=5e-3)  # printed to 3 digits
        assert float(rows[x["joint"]][5]) == x["seed_kp_rule_ma_deg"]
    assert run("check-robot", robot).exit_code == 2


def test_axis(work):
    out, plots = work / "axis.csv", work / "axis_plots"
    r = run("axis", ROOT / "examples" / "axis" / "moog_30_417.toml", "--duration", "0.5", "--out", out,
            "--plots", plots, "--json")
    assert r.exit_code == 0, r.output  # the example passes (no cavitation, a stable loop)
    cols, n = _csv_rows(out)
    assert cols[0].startswith("t") and n >= 0.5 / 0.002 - 1
    assert list(plots.glob("*.png"))
    assert json.loads(r.stdout)["written"] == [str(out)] + [str(plots / f"{k}.png") for k in
                                                            ("position", "velocity", "pressures", "spool")]
    r = run("axis", ROOT / "examples" / "axis" / "moog_30_417.toml", "--duration", "0.1", "--sample-period", "5e-4",
            "--out", out)
    assert r.exit_code == 0 and _csv_rows(out)[1] in (200, 201), r.output
    # a failed run (kp 400 /m: cavitation at the start of the 20 mm step) exits 3 and still writes
    bad = work / "axis_kp400.toml"
    bad.write_text((ROOT / "examples" / "axis" / "moog_30_417.toml").read_text()
                   .replace("kp_per_m = 10.0", "kp_per_m = 400.0"))
    out.unlink()
    r = run("axis", bad, "--duration", "0.1", "--out", out)
    assert r.exit_code == 3 and "FAILED: cavitation" in r.output and out.exists(), r.output
    r = run("axis", bad, "--duration", "0.1", "--out", bad)  # the input is never an output
    assert r.exit_code == 2 and "input" in r.output and "kp_per_m = 400.0" in bad.read_text()


# ----------------------------------------------------------------------------------- validate
VALIDATE_SUITE_ROWS = [  # (id, flags): the fast cases (tables, closed forms), each flag of `stiffplan validate`
    ("only-out-json", ["--only", "thesis-table*", "--out", "rep", "--json"]),
    ("only-substring-text", ["--only", "hydraulic-", "--out", "rep"]),
    ("only-json-no-files", ["--only", "seed000*", "--json"]),
]


@pytest.mark.parametrize("name,args", VALIDATE_SUITE_ROWS, ids=[r[0] for r in VALIDATE_SUITE_ROWS])
def test_validate_suite(tmp_path, name, args):
    from service.reproductions import select
    from service.reproductions.report import CaseRecord, ValidationReport
    r = run("validate", *[str(tmp_path / a) if a == "rep" else a for a in args])
    assert r.exit_code == 0, r.output
    names = [c.name for c in select(args[1])]
    if "--json" in args:
        printed = [CaseRecord.model_validate(c) for c in json.loads(r.stdout)]  # a JSON array of the cases
        assert [c.name for c in printed] == names and all(c.passed for c in printed)
    else:
        assert f"{len(names)} of {len(names)} cases passed" in r.output
    if "--out" in args:
        rep = ValidationReport.model_validate_json((tmp_path / "rep" / "report.json").read_text())
        assert [c.name for c in rep.cases] == names
        page = (tmp_path / "rep" / "report.html").read_text()
        assert all(f'id="{n}"' in page for n in names)
    else:
        assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("case,flags", [("sine", ["--json"]), ("second-order", ["--plots", "plots"]),
                                        ("capaman", ["--json"]), ("iwr-friction", ["--json"])])
def test_identify(tmp_path, case, flags):
    r = run("identify", case, *[str(tmp_path / f) if f == "plots" else f for f in flags])
    assert r.exit_code == 0, r.output
    if "--json" in flags:
        d = json.loads(r.stdout)
        assert d["case"] == case and d["written"] == []
        if case == "sine":
            assert d["rms_validation"] < 0.01
        elif case == "iwr-friction":  # the identified friction fed forward (phase-lag+nn) on a short leg path
            assert d["rms_true_inside_n"] < 0.01 * d["rms_without_friction_n"]
            sp = d["short_path"]
            assert sp["with"]["controller"] == "phase-lag+nn" and sp["without"]["controller"] == "phase-lag"
            assert sp["with"]["max_tool_error_m"] < sp["without"]["max_tool_error_m"]
        else:
            assert d["rms_model_n_m"] < 0.5 * d["rms_without_friction_n_m"]
    else:
        assert (tmp_path / "plots" / f"{case}.png").exists() and "wrote" in r.output


# -------------------------------------------------------------------------------- cache, version
def test_cache_info_clear(tmp_path):
    """``cache info`` and ``cache clear`` on a cache directory of this test (nothing compiles);
    ``cache build`` compiles the NLP with gcc for minutes: here only its refusals (the cache off,
    --jobs 0, a directory others may write); ``cache build --only-model --jobs 2`` compiles in
    tests/test_function_source.py::test_the_same_plan_from_compiled_and_plain_model_functions."""
    d = tmp_path / "cache"
    d.mkdir()
    (d / "fake_fn.so").write_bytes(b"\0" * 10)
    env = {"STIFFPLAN_CACHE_DIR": str(d)}
    r = run("cache", "info", env=env)
    assert r.exit_code == 0 and "1 compiled function(s)" in r.output and "fake_fn.so" in r.output, r.output
    r = run("cache", "clear", env=env)
    assert r.exit_code == 0 and "removed 1" in r.output and not (d / "fake_fn.so").exists()
    r = run("cache", "info", env={"STIFFPLAN_CACHE_DIR": "off"})
    assert r.exit_code == 0 and "disabled" in r.output
    r = run("cache", "build", env={"STIFFPLAN_CACHE_DIR": "off"})
    assert r.exit_code == 2 and "STIFFPLAN_CACHE_DIR" in r.output
    r = run("cache", "build", "--only-model", "--jobs", "0", env=env)
    assert r.exit_code == 2 and "--jobs" in r.output and not list(d.glob("*.so")), r.output
    d.chmod(0o777)
    r = run("cache", "build", "--only-model", env=env)
    assert r.exit_code == 2 and "written by others" in r.output and not list(d.glob("*.so")), r.output


def test_version_entry_point():
    r = subprocess.run([sys.executable, "-m", "service.cli", "--version"], cwd=ROOT, env=_sub_env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "casadi" in r.stdout.lower(), r.stdout + r.stderr


# ------------------------------------------------------------------------ ROS 2 and URDF export
def _ros2_points(yaml_text: str) -> tuple[list[str], np.ndarray, np.ndarray]:
    """joint_names, time_from_start [s] and positions of a JointTrajectory YAML (PyYAML)."""
    import yaml
    doc = yaml.safe_load(yaml_text)
    t = np.array([p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"] for p in doc["points"]])
    return doc["joint_names"], t, np.array([p["positions"] for p in doc["points"]])


ROS2_MACHINE = ["l1_m", "l2_m", "a3_rad", "a4_rad"] + [f"leg{i}_m" for i in range(1, 7)]


def _assert_ros2_is_csv(yaml_text: str, csv_path: Path) -> None:
    names, t, q = _ros2_points(yaml_text)
    assert names[:10] == [c.rsplit("_", 1)[0] for c in ROS2_MACHINE] and len(names) == 16
    a = np.genfromtxt(csv_path, delimiter=",", names=True)
    assert np.abs(t - a["t_s"]).max() < 1e-12
    assert np.array_equal(q[:, :10], np.column_stack([a[c] for c in ROS2_MACHINE]))


def test_plan_ros2(work):
    out, y = work / "ros2.csv", work / "ros2.yaml"
    r = run("plan", work / "line.csv", "--out", out, "--ros2", y, "--no-approach", *FAST)
    assert r.exit_code == 0, r.output
    _assert_ros2_is_csv(y.read_text(), out)
    r = run("plan", work / "line.csv", "--ros2", work / "nothing.yaml", "--dry-run", *FAST)
    assert r.exit_code == 0 and "--ros2" in r.output and not (work / "nothing.yaml").exists(), r.output


def test_export_urdf(work):
    import pinocchio as pin
    out = work / "iwr.urdf"
    r = run("export", "urdf", "--robot", "iwr", "--out", out)
    assert r.exit_code == 0 and "wrote" in r.output, r.output
    m = pin.buildModelFromUrdf(str(out))
    assert m.nq == 10 and m.existFrame("tool")
    r = run("export", "urdf", "--robot", ROOT / "dynamics" / "robots" / "iwr.toml", "--out", work / "iwr2.urdf")
    assert r.exit_code == 0 and (work / "iwr2.urdf").read_text().count("<joint ") == 12, r.output


# -------------------------------------------------------------------------------- serve + submit
def test_serve_refuses_bad_service_flags(tmp_path):
    """--body-timeout must be positive; an empty --host is not loopback (needs keys); an empty
    --api-key-file is refused: exit 2 naming the flag before anything is opened."""
    db = f"sqlite:///{tmp_path}/jobs.db"
    r = run("serve", "--port", "1", "--db", db, "--body-timeout", "0", env={"STIFFPLAN_CACHE_DIR": "off"})
    assert r.exit_code == 2 and "--body-timeout" in r.output, r.output
    r = run("serve", "--port", "1", "--db", db, "--host", "", env={"STIFFPLAN_CACHE_DIR": "off"})
    assert r.exit_code == 2 and "not a loopback address" in r.output, r.output
    (tmp_path / "keys").write_text("# none yet\n")
    r = run("serve", "--port", "1", "--db", db, "--api-key-file", tmp_path / "keys", env={"STIFFPLAN_CACHE_DIR": "off"})
    assert r.exit_code == 2 and "no API key" in r.output, r.output
    assert not (tmp_path / "jobs.db").exists()


def test_serve_builds_the_compiled_functions_before_it_listens(tmp_path):
    """``stiffplan serve`` with the cache on compiles first (service.cli_service._build_before_serving):
    a cache directory others may write stops it with exit 2 and the reason before any socket is
    opened (with the cache on and the directory safe it would compile the IWR's NLP for minutes)."""
    d = tmp_path / "cache"
    d.mkdir()
    d.chmod(0o777)
    r = run("serve", "--port", "1", "--db", f"sqlite:///{tmp_path}/jobs.db", env={"STIFFPLAN_CACHE_DIR": str(d)})
    assert r.exit_code == 2 and "written by others" in r.output and "0777" in r.output, r.output
    assert not (tmp_path / "jobs.db").exists()


def test_serve_submit_round_trip(work):
    """``stiffplan serve`` (one worker, SQLite) and ``stiffplan submit --wait --out``: the job's
    trajectory is the one ``plan`` writes for the same request in this process; its ROS 2 form
    (Accept: application/yaml) carries the job's CSV columns."""
    import httpx

    from tests.service_support import Server
    srv = Server(f"sqlite:///{work}/jobs.db", workers=1, env={"STIFFPLAN_CACHE_DIR": "off"},
                 log=work / "server.log", extra=["--allowed-host", "planner.shop", "--body-timeout", "20"]).start()
    try:
        # --allowed-host: a request by that name is served, one by another name is refused (400)
        assert httpx.get(f"{srv.url}/healthz", headers={"Host": "planner.shop:8000"}).status_code == 200
        assert httpx.get(f"{srv.url}/healthz", headers={"Host": "rebound.example"}).status_code == 400
        out = work / "submitted"
        r = subprocess.run([sys.executable, "-m", "service.cli", "submit", str(work / "line.csv"), "--server", srv.url,
                            "--options", '{"seed": 0, "spacing": 5, "approach": false}', "--wait", "--out", str(out)],
                           cwd=ROOT, env=_sub_env(), capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        job = json.loads(r.stdout.splitlines()[-1])
        ros2 = httpx.get(f"{srv.url}/v1/plans/{job['id']}/trajectory", headers={"Accept": "application/yaml"},
                         timeout=120)
    finally:
        srv.stop()
    assert job["state"] == "succeeded"
    assert ros2.status_code == 200 and ros2.headers["content-type"].startswith("application/yaml"), ros2.text[:500]
    _assert_ros2_is_csv(ros2.text, out / "trajectory.csv")  # the served document is the job's CSV
    local = work / "local.csv"
    assert run("plan", work / "line.csv", "--out", local, "--no-approach", *FAST).exit_code == 0
    a = np.genfromtxt(out / "trajectory.csv", delimiter=",", names=True)
    b = np.genfromtxt(local, delimiter=",", names=True)
    assert a.shape == b.shape and np.allclose(a["l2_m"], b["l2_m"], atol=1e-9)


# -------------------------------------------------------------------------------------- examples
@pytest.mark.parametrize("script,args", [
    ("premise_milling.py", ["--path", "LINE"]),
    ("workspace_deformation.py", ["--samples", "5"]),
    ("python_api.py", ["LINE"]),
], ids=["premise_milling", "workspace_deformation", "python_api"])
def test_examples_run(work, script, args):
    extra = ["--out", str(work / script.removesuffix(".py"))] if script != "premise_milling.py" else []
    (work / "line2.csv").write_text(HEADER + "1490,1000,0,150,0,-150,10\n1510,1000,0,150,0,-150,10\n")
    args = [str(work / "line2.csv") if a == "LINE" else a for a in args]  # 20 mm: the example's 250-sample lead-in
    r = subprocess.run([sys.executable, str(ROOT / "examples" / script), *args, *extra], cwd=ROOT, env=_sub_env(),
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-3000:]
    if script == "python_api.py":  # plan, validate, export, plot
        d = work / "python_api"
        assert "validation passed" in r.stdout, r.stdout
        assert (d / "iwr.urdf").exists() and (d / "index_along_path.png").exists()
        names, t, q = _ros2_points((d / "trajectory.yaml").read_text())
        assert len(names) == 16 and q.shape == (len(t), 16) and np.all(np.diff(t) > 0)
