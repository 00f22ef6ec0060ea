"""The command line's messages for mistakes a new user made (issue 15, item 6; davliakos item 7).

Each case: exit status 2, no traceback, nothing written, and a message naming the flag (or file)
the value and what is allowed. Run in process through typer's CliRunner, except where start-up
itself is under test (the cache directory), which runs ``python -m service.cli`` in a subprocess.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from service.cli import app

ROOT = Path(__file__).parents[1]
LINE = ROOT / "examples" / "paths" / "thesis_line.csv"
HOME_LEGS = "0.705,0.705,0.705,0.705,0.705,0.705"
HOME = f"1,0.25,30,-65,{HOME_LEGS}"


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def assert_refused(r, *fragments: str, out_dir: Path | None = None):
    assert r.exit_code == 2, (r.exit_code, r.output, r.exception)
    assert "Traceback" not in r.output and (r.exception is None or isinstance(r.exception, SystemExit)), r.output
    for f in fragments:
        assert f in r.output, (f, r.output)
    if out_dir is not None:
        assert not any(out_dir.iterdir()), sorted(out_dir.iterdir())


@pytest.fixture
def out(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    return d


# --- refused flag values and combinations (all before any planning) --------------------------------

INERT = [
    (["--controller", "pd"], ["--controller", "without --validate", "add --validate"]),
    (["--disturbance", "milling"], ["--disturbance", "without --validate"]),
    (["--integrator", "cvodes"], ["--integrator", "without --validate"]),
    (["--substeps", "8"], ["--substeps", "without --validate"]),
    (["--start", HOME, "--no-approach"], ["--start", "with --no-approach"]),
    (["--end", HOME, "--no-approach"], ["--end", "with --no-approach"]),
    (["--max-loss", "2", "--no-smoothing"], ["--max-loss", "with --no-smoothing"]),
    (["--controller", "foo", "--validate"], ["--controller", "'foo' is not a controller", "allowed:", "phase-lag"]),
    (["--controller", "foo"], ["--controller", "without --validate"]),
    (["--feed", "nan"], ["--feed", "nan is not a finite number", "0 < value <= 10000", "mm/s"]),
    (["--feed", "inf"], ["--feed", "inf is not a finite number"]),
    (["--spacing", "nan"], ["--spacing", "not a finite number", "0 < value <= 1000"]),
    (["--robot", ""], ["the robot name or file is empty", "built-ins: iwr"]),
    (["--robot", "davliakos_stewart"], ["davliakos_stewart", "pure Stewart-platform", "not a planning robot",
                                        "built-ins: iwr"]),
    (["--start", "1,0.25,30,-65,0.54,0.87,0.54,0.87,0.54,0.87"],
     ["--start", "(0.54, 0.87, 0.54, 0.87, 0.54, 0.87) m do not fit together", "no platform pose"]),
    (["--end", "1,0.25,30,-65,0.54,0.87,0.54,0.87,0.54,0.87"], ["--end", "do not fit together"]),
]


@pytest.mark.parametrize("flags,fragments", INERT, ids=[" ".join(f) for f, _ in INERT])
def test_plan_refuses_with_a_message_naming_the_flag(out, flags, fragments):
    r = run("plan", LINE, "--out", out / "t.csv", *flags)
    assert_refused(r, *fragments, out_dir=out)


def test_plan_accepts_the_combinations_that_do_something(out):
    r = run("plan", LINE, "--dry-run", "--json", "--validate", "--controller", "pd", "--disturbance", "milling",
            "--start", HOME, "--end", HOME, "--max-loss", "2")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["waypoints"] == 201


def test_dry_run_warns_about_outputs_it_does_not_write(out):
    r = run("plan", LINE, "--dry-run", "--out", out / "t.csv", "--plots", out / "p", "--validate")
    assert r.exit_code == 0, r.output
    assert "--out, --plots, --validate: no effect with --dry-run" in r.output
    assert not any(out.iterdir())


def test_load_without_the_deflection_index_warns_before_planning():
    r = run("plan", LINE, "--dry-run", "--json", "--load", "3000")
    assert r.exit_code == 0 and json.loads(r.stdout)["waypoints"] == 201
    assert "warning: --load 3000 N does not change the min-eig index (only deflection uses it)" in r.stderr
    r = run("plan", LINE, "--dry-run", "--load", "3000", "--index", "deflection")
    assert r.exit_code == 0 and "--load" not in r.stderr


def test_out_without_a_file_name(out):
    r = run("plan", LINE, "--out", "")
    assert_refused(r, "--out", "has no file name", "e.g. out/trajectory.csv")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_non_regular_path_and_robot_files(tmp_path, out):
    fifo = tmp_path / "p.csv"
    os.mkfifo(fifo)
    zero = tmp_path / "z.csv"
    zero.symlink_to("/dev/zero")
    assert_refused(run("plan", fifo, "--out", out / "t.csv"), f"{fifo}: is a FIFO (named pipe), not a regular file",
                   "give the path file as a regular file", out_dir=out)
    assert_refused(run("plan", zero, "--out", out / "t.csv"),
                   f"{zero}: is a symbolic link to /dev/zero, a character device, not a regular file", out_dir=out)
    assert_refused(run("check-robot", fifo), "is a FIFO (named pipe), not a regular file", "robot description")
    assert_refused(run("plan", tmp_path / "none.csv", "--out", out / "t.csv"), "no such path file")


def test_size_guard_names_the_input_points(tmp_path, out):
    # 25,000 input points 0.004 mm apart: 100 mm at 1 mm spacing would be 101 waypoints, but input
    # points are all kept, so a larger spacing cannot help
    f = tmp_path / "dense.csv"
    rows = [f"{1450 + 0.004 * k:.4f},1000,0,150,0,-150,2" for k in range(25_000)]
    f.write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n" + "\n".join(rows) + "\n")
    r = run("plan", f, "--out", out / "t.csv")
    assert_refused(r, "dense.csv: the path file has 25,000 points", "a larger spacing cannot reduce them",
                   "coarser path file", "--force", out_dir=out)
    r = run("plan", LINE, "--out", out / "t.csv", "--spacing", "0.001")  # here the spacing is the cause
    assert_refused(r, "--spacing: 0.001 mm gives about 200,000 waypoints", "use a larger spacing", out_dir=out)


def test_non_monotonic_times_print_plain_numbers(tmp_path):
    row = "1,0.25,0.5236,-1.1345," + HOME_LEGS
    f = tmp_path / "t.csv"
    f.write_text("t_s,l1_m,l2_m,a3_rad,a4_rad,leg1_m,leg2_m,leg3_m,leg4_m,leg5_m,leg6_m\n"
                 f"0,{row}\n1.0,{row}\n0.5,{row}\n")
    r = run("simulate", f)
    assert_refused(r, "line 4: times must increase (t = 0.5 s after 1.0 s)")
    assert "np.float64" not in r.output


def test_num_is_plain():
    import numpy as np

    from dynamics.errors import num
    assert [num(np.float64(1.0)), num(np.float32(0.5)), num(np.int64(3)), num(0.1)] == ["1.0", "0.5", "3.0", "0.1"]


# --- check-robot --------------------------------------------------------------------------------------

def _iwr_with_margin(tmp_path: Path, margin: float) -> Path:
    text = (ROOT / "dynamics" / "robots" / "iwr.toml").read_text()
    assert "\nstroke_margin = 0.005 " in text
    f = tmp_path / f"margin_{margin}.toml"
    f.write_text(text.replace("\nstroke_margin = 0.005 ", f"\nstroke_margin = {margin} "))
    return f


def test_check_robot_refuses_a_description_with_no_reach(tmp_path):
    # legs 540..870 mm, home 705 mm: a 170 mm margin excludes home itself (0 of 961 points), a 120 mm
    # margin leaves 41 of 961 (below the stated 5 % = 49), the built-in's 5 mm leaves 505
    r = run("check-robot", _iwr_with_margin(tmp_path, 0.17))
    assert_refused(r, "NOT a usable robot description", "home state itself is not reachable",
                   "0 of 961 home-map points", "stewart.stroke_margin")
    r = run("check-robot", _iwr_with_margin(tmp_path, 0.12), "--json")
    assert r.exit_code == 2
    doc = json.loads(r.stdout)
    assert doc["success"] is False and "only 41 of 961 home-map points are reachable (at least 49, 5 %" in \
        doc["error"]["message"]
    r = run("check-robot", "iwr")
    assert r.exit_code == 0 and "iwr: a valid robot description" in r.output and "(505/961)" in r.output


@pytest.mark.parametrize("robot", ["davliakos_stewart", "davliakos", "dynamics/robots/davliakos_stewart.toml"])
def test_check_robot_says_what_davliakos_is(robot):
    r = run("check-robot", ROOT / robot if robot.endswith(".toml") else robot)
    assert_refused(r, "a pure Stewart-platform description", "seed 001, Tables 2-3", "not a planning robot",
                   "built-ins: iwr")
    # and the file is valid in the format it is written in (dynamics.stewart_robot)
    from dynamics.stewart_robot import load_stewart_robot
    assert load_stewart_robot(robot if not robot.endswith(".toml") else ROOT / robot).platform.mass_kg == 300.0


# --- --json on failure ---------------------------------------------------------------------------------

JSON_FAILURES = [
    (["plan", LINE, "--feed", "nan"], "--feed"),
    (["plan", LINE, "--dry-run", "--controller", "pd"], "--controller"),
    (["stiffness", "--joints", "1,2", "--pose", "1,1,0,0,0,0"], "--joints"),
    (["check-robot", ""], None),
    (["simulate", ROOT / "examples" / "paths" / "thesis_line.csv"], "t_s"),
    (["axis", ROOT / "examples" / "axis" / "moog_30_417.toml", "--duration", "nan"], None),
]


@pytest.mark.parametrize("args,field", JSON_FAILURES, ids=[a[0] + " " + str(a[-1])[-12:] for a, _ in JSON_FAILURES])
def test_json_failure_is_one_json_object(args, field):
    r = CliRunner().invoke(app, [str(a) for a in args] + ["--json"])
    assert r.exit_code == 2, r.output
    doc = json.loads(r.stdout)  # exactly one JSON document on stdout
    assert doc["success"] is False
    assert doc["error"]["kind"] == "invalid_input" and doc["error"]["exit_code"] == 2
    assert doc["error"]["field"] == field and doc["error"]["message"]


USAGE = [(["plan", LINE, "--seed", "abc"], "--seed", "Invalid value for '--seed'"),
         (["plan"], "path_file", "Missing argument"),
         (["simulate", "t.csv", "--bogus"], None, "No such option: --bogus"),
         (["stiffness", "--joints", "1,2,3,4"], "--pose", "Missing option '--pose'"),
         (["check-robot", "iwr", "--nope"], None, "No such option: --nope"),
         (["axis", "a.toml", "--duration", "x"], "--duration", "Invalid value for '--duration'")]


@pytest.mark.parametrize("args,field,text", USAGE, ids=[" ".join(map(str, a[:1] + a[2:])) for a, _, _ in USAGE])
def test_json_usage_errors_are_one_json_object(args, field, text):
    """The parser's own errors (before the command runs) also print the JSON object with --json."""
    r = CliRunner().invoke(app, [str(a) for a in args] + ["--json"])
    assert r.exit_code == 2
    doc = json.loads(r.stdout)
    assert doc["success"] is False and doc["error"]["kind"] == "usage_error" and doc["error"]["exit_code"] == 2
    assert doc["error"]["field"] == field and text in doc["error"]["message"], doc
    assert text in r.stderr  # and the usual message for a person
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exit_code == 2 and r.stdout == ""  # without --json nothing on stdout


def test_json_failure_of_the_planning_itself(monkeypatch, out):
    """A plan that fails while planning (not in its inputs) prints the JSON error too."""
    from dynamics.errors import UnreachableError
    from service import usecases

    def fail(request, progress=None, **kw):
        raise UnreachableError("planning failed, nothing written:\n  waypoint 3: no pose", waypoint=3)

    monkeypatch.setattr(usecases, "plan_job", fail)
    r = CliRunner().invoke(app, ["plan", str(LINE), "--out", str(out / "t.csv"), "--json"])
    assert r.exit_code == 2
    doc = json.loads(r.stdout)
    assert doc == {"success": False, "error": {"kind": "unreachable", "message": "planning failed, nothing written:"
                                                                                  "\n  waypoint 3: no pose",
                                               "field": None, "line": None, "exit_code": 2}}
    assert not any(out.iterdir())


# --- the cache directory (start-up: a subprocess) --------------------------------------------------------

def test_cache_dir_naming_a_file(tmp_path):
    f = tmp_path / "not_a_dir"
    f.write_text("x")
    env = dict(os.environ, PYTHONPATH=str(ROOT), STIFFPLAN_CACHE_DIR=str(f), MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, "-m", "service.cli", "plan", str(LINE), "--dry-run", "--json"], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    assert f"warning: STIFFPLAN_CACHE_DIR={f} names a file, not a directory: running without the compiled-function " \
           "cache" in r.stderr
    assert json.loads(r.stdout)["waypoints"] == 201
    assert f.read_text() == "x" and sorted(tmp_path.iterdir()) == [f]  # nothing written beside or into it


def test_cache_dir_under_a_file(tmp_path, monkeypatch):
    from dynamics.cache_dir import default_directory, unusable_reason
    f = tmp_path / "file"
    f.write_text("x")
    monkeypatch.setenv("STIFFPLAN_CACHE_DIR", str(f / "sub" / "dir"))
    assert default_directory() is None and f"lies under {f}, which is a file" in unusable_reason()
    monkeypatch.setenv("STIFFPLAN_CACHE_DIR", str(tmp_path / "new" / "dir"))  # not there yet: fine
    assert default_directory() == tmp_path / "new" / "dir" and unusable_reason() is None
    monkeypatch.setenv("STIFFPLAN_CACHE_DIR", str(f / "sub"))
    r = run("cache", "build")
    assert_refused(r, f"STIFFPLAN_CACHE_DIR={f / 'sub'} lies under {f}, which is a file, not a directory")


def test_the_http_options_are_checked_the_same_way():
    """The service's options (service.usecases, style "api") refuse the same combinations, named as
    the API names them; what was not sent is not checked (pydantic's fields_set)."""
    from dynamics.errors import InputError
    from service.usecases import check_combination, parse_plan_options
    with pytest.raises(InputError, match=r"options\.controller: does nothing with options\.validate false .*"
                                         r"set options\.validate to true"):
        check_combination(parse_plan_options({"controller": "pd"}, style="api"), style="api")
    with pytest.raises(InputError, match=r"options\.start: does nothing with options\.approach false"):
        check_combination(parse_plan_options({"start": [1, 0.25, 30, -65] + [0.705] * 6, "approach": False},
                                             style="api"), style="api")
    check_combination(parse_plan_options({"approach": False, "smoothing": False}, style="api"), style="api")


def test_an_unassembled_sample_is_named_with_its_time_and_segment(robot):
    """A trajectory whose legs stop assembling the platform (here an approach to legs alternating
    between the stroke ends, which no pose has) fails the plan's check with where and why, not
    with "all samples within limits" alone."""
    from types import SimpleNamespace

    import numpy as np

    from dynamics.hybrid import HybridKinematics
    from dynamics.trajectory import SegmentKind, ToolPoseSamples
    from planner.result import TimingResult
    from planner.stages.verify import verify
    from planner.timing import concatenate, point_to_point
    home = np.asarray(robot.home, float)
    target = home.copy()
    target[4:] = [0.56, 0.85, 0.56, 0.85, 0.56, 0.85]
    v, a, j = robot.motion_limits()
    tr = concatenate([point_to_point(home, target, v, a, j, dt=0.002)], [SegmentKind.APPROACH],
                     joint_names=robot.full_joint_names)
    P, R, res = HybridKinematics(robot).tool_poses(tr.q)
    assert res[0] < 1e-12 and not res[-1] < 1e-9  # home assembles, the target does not (FK by its own route)
    problem = SimpleNamespace(robot=robot, settings=SimpleNamespace(feed=0.002), path=SimpleNamespace(feed=None))
    timing = TimingResult(success=True, message="", feed=0.002, path=None, trajectory=tr, time_s=0.0)
    out = verify(problem, timing, ToolPoseSamples(P, R, res))
    assert not out.success
    assert "the legs do not assemble the platform at sample" in out.message and "in the approach segment" in \
        out.message and "the joint limit check alone:" in out.message, out.message
