"""Locked joints of a plan (issue 15, item 2): ``--lock`` adds to the robot's default locks (the
IWR's carriage l1), only ``--unlock l1`` frees the carriage, a joint given to both is refused,
unknown names are refused naming the allowed ones; the summary and the JSON say what was locked.

The physical check is the trajectory itself: a locked joint keeps one value over the whole path
segment of the written CSV, a free one moves.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dynamics.errors import InputError
from service.cli import app
from service.errors import http_status
from service.usecases import default_locked, locked_joints, parse_plan_options, plan_settings

EXAMPLE = Path(__file__).parents[1] / "examples" / "paths" / "thesis_line.csv"
FAST = ["--spacing", "20"]  # 11 waypoints of the 200 mm line along x: a plan in about a second
JOINTS = {"l1": "l1_m", "l2": "l2_m", "a3": "a3_rad", "a4": "a4_rad"}


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def path_motion(csv: Path, meta: dict) -> dict[str, float]:
    """Peak-to-peak travel of every serial joint over the path segment of a written trajectory."""
    import polars as pl
    d = pl.read_csv(csv)
    on = d["segment"].to_numpy() == meta["segment_kinds"].index("path")
    return {j: float(np.ptp(d[c].to_numpy()[on])) for j, c in JOINTS.items()}


def test_lock_adds_to_the_default_carriage_lock(tmp_path):
    """--lock a3 locks a3 besides the carriage l1 (before the fix it replaced the default, so the
    carriage moved along the cut); both stay put over the path, the others move."""
    out = tmp_path / "t.csv"
    r = run("plan", EXAMPLE, "--out", out, "--lock", "a3", "--json", *FAST)
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    assert summary["locked_joints"] == ["l1", "a3"] and summary["default_locked_joints"] == ["l1"]
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["locked_joints"] == ["l1", "a3"] and meta["default_locked_joints"] == ["l1"]
    moved = path_motion(out, meta)
    assert moved["l1"] == 0.0 and moved["a3"] == 0.0, moved
    assert moved["l2"] > 1e-3 and moved["a4"] > 1e-2, moved  # m, rad: the free joints follow the line


def test_locking_every_other_joint_keeps_the_carriage_locked(tmp_path):
    """The issue's case: --lock l2 --lock a3 --lock a4 now locks all four serial joints, and the
    Stewart platform alone cannot follow the 200 mm line (it planned, carriage moving, before)."""
    out = tmp_path / "t.csv"
    r = run("plan", EXAMPLE, "--out", out, "--lock", "l2", "--lock", "a3", "--lock", "a4", *FAST)
    assert r.exit_code == 2, r.output
    assert "cannot be reached with the locked joints" in r.output and "Traceback" not in r.output
    assert not any(tmp_path.iterdir())


def test_unlock_l1_frees_the_carriage(tmp_path):
    out = tmp_path / "t.csv"
    r = run("plan", EXAMPLE, "--out", out, "--unlock", "l1", *FAST)
    assert r.exit_code == 0, r.output
    assert "locked along the cut: none (iwr locks l1 by default)" in r.output
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["locked_joints"] == [] and meta["default_locked_joints"] == ["l1"]
    assert path_motion(out, meta)["l1"] > 0.01  # m: the carriage travels along the cut


@pytest.mark.parametrize("args", [["--lock", "l1", "--unlock", "l1"], ["--lock", "a3", "--unlock", "a3"],
                                  ["--unlock", "l2", "--lock", "l2", "--lock", "a4"]])
def test_a_joint_given_to_lock_and_unlock_is_refused(tmp_path, args):
    r = run("plan", EXAMPLE, "--out", tmp_path / "t.csv", *args, *FAST)
    j = args[1]
    assert r.exit_code == 2, r.output
    assert f"--lock {j} and --unlock {j}" in r.output and "Traceback" not in r.output
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("flag,name", [("--lock", "l9"), ("--unlock", "carriage"), ("--lock", "leg1")])
def test_unknown_joint_names_are_refused_with_the_allowed_ones(tmp_path, flag, name):
    r = run("plan", EXAMPLE, "--out", tmp_path / "t.csv", flag, name, *FAST)
    assert r.exit_code == 2, r.output
    assert f"{flag}: {name!r} is not a joint of iwr" in r.output and "l1, l2, a3, a4" in r.output
    assert not any(tmp_path.iterdir())


def test_locked_joints_rules(robot):
    """The use case the CLI and the HTTP API share (service.usecases.locked_joints)."""
    def locks(**opts):
        return locked_joints(parse_plan_options(opts, "api"), robot, "api")

    assert default_locked(robot) == ("l1",)
    assert locks() == ("l1",)
    assert locks(lock=["l2"]) == ("l1", "l2")
    assert locks(lock=["a4", "l2", "a4"]) == ("l1", "l2", "a4")  # the robot's joint order, once each
    assert locks(lock=["l1"]) == ("l1",)
    assert locks(unlock=["l1"]) == ()
    assert locks(unlock=["l1"], lock=["a3"]) == ("a3",)
    assert locks(unlock=["a3"]) == ("l1",)  # freeing a joint that is not locked changes nothing
    assert plan_settings(parse_plan_options({"lock": ["l2", "a3", "a4"]}), robot).locked == ("l1", "l2", "a3", "a4")
    with pytest.raises(InputError) as e:
        locks(lock=["l1"], unlock=["l1"])
    assert "options.lock l1 and options.unlock l1" in str(e.value) and e.value.field == "options.lock"
    with pytest.raises(InputError) as e:
        locks(unlock=["x9"])
    assert "'x9' is not a joint of iwr (joints: l1, l2, a3, a4)" in str(e.value) and e.value.field == "options.unlock"


def test_http_options_follow_the_same_rules():
    """The HTTP service checks a plan's options on submission (service.tasks.check_plan): 422."""
    from service.tasks import check_plan
    from tests.service_support import LINE20
    with pytest.raises(InputError) as e:
        check_plan({"robot": "iwr", "path": {"document": LINE20}, "options": {"lock": ["a4"], "unlock": ["a4"]}})
    assert "options.lock a4 and options.unlock a4" in str(e.value) and http_status(e.value) == 422
    assert check_plan({"robot": "iwr", "path": {"document": LINE20}, "options": {"lock": ["a4"]}}).n > 1
