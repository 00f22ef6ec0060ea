"""The ``stiffplan stiffness`` command: JSON content, unit handling at the edge, user errors.

Edge units: --joints l1, l2 in m and a3, a4 in deg; --pose x, y, z in m and roll, pitch, yaw in
deg. The JSON output is SI. User mistakes exit with status 2 and one message, no traceback.
"""
import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from service.cli import app
from dynamics.reference import POINT_A_P, POINT_A_R, Q_A

POSE_A = "1.5,1.0,0,150,0,-150"  # point A: m, deg
JOINTS_A = "1.74933,0.356,28.8187,-77.1055"  # q_A: m, m, deg, deg
JSON_KEYS = {"K", "eigenvalues", "index_min_eig", "index_translational", "deflection_m", "leg_lengths_m"}


def run(*args):
    """Invoke the CLI in-process; returns click's Result (output = stdout + stderr)."""
    return CliRunner().invoke(app, ["stiffness", *args])


def squash(text: str) -> str:
    """Remove all whitespace, so rich's line wrapping of stderr messages does not matter."""
    return "".join(text.split())


@pytest.fixture(scope="module")
def report_a():
    res = run("--joints", JOINTS_A, "--pose", POSE_A, "--json")
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_json_has_the_keys(report_a):
    assert isinstance(report_a, dict)
    assert JSON_KEYS <= report_a.keys()


def test_json_stdout_is_one_object():
    res = run("--joints", JOINTS_A, "--pose", POSE_A, "--json")
    obj, end = json.JSONDecoder().raw_decode(res.stdout.strip())
    assert end == len(res.stdout.strip()) and isinstance(obj, dict)


def test_K_symmetric_6x6(report_a):
    K = np.array(report_a["K"])
    assert K.shape == (6, 6)
    np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-12 * np.abs(K).max())


def test_eigenvalues_ascending_and_independent(report_a):
    K = np.array(report_a["K"])
    ev = np.array(report_a["eigenvalues"])
    assert ev.shape == (6,)
    assert np.all(np.diff(ev) >= 0)
    np.testing.assert_allclose(ev, np.linalg.eigvalsh(K), rtol=0, atol=1e-10 * np.abs(ev).max())
    assert report_a["index_min_eig"] == ev[0]
    assert ev[0] > 0


def test_leg_lengths_within_stroke(report_a, robot):
    legs = np.array(report_a["leg_lengths_m"])
    assert legs.shape == (6,)
    assert np.all((legs >= 0.54) & (legs <= 0.87))
    assert np.all((legs >= robot.stewart.leg.length_min) & (legs <= robot.stewart.leg.length_max))


def test_degrees_at_the_edge_equal_radians_inside(report_a, stiffness_model):
    """a3, a4 typed in degrees give the K of the Python API with the same angles in radians."""
    q = np.array([1.74933, 0.356, np.radians(28.8187), np.radians(-77.1055)])
    np.testing.assert_allclose(q, Q_A, rtol=0, atol=1e-15)
    np.testing.assert_allclose(report_a["joints_si"], q, rtol=1e-15)
    K_api = stiffness_model.evaluate(q[None], POINT_A_P, POINT_A_R).K[0]
    np.testing.assert_allclose(np.array(report_a["K"]), K_api, rtol=1e-12, atol=0)


def test_non_number_names_field_and_value():
    res = run("--joints", "1.74933,abc,28.8187,-77.1055", "--pose", POSE_A, "--json")
    assert res.exit_code == 2
    assert "Traceback" not in res.output
    msg = squash(res.stderr)
    assert "error:" in msg and "l2" in msg and "abc" in msg
    # --json: stdout carries one JSON object with the error (issue 15 item 6), nothing else
    out = json.loads(res.stdout)
    assert out["success"] is False and out["error"]["field"] == "--joints" and out["error"]["exit_code"] == 2
    assert "abc" in out["error"]["message"]


def test_unreachable_pose_names_a_leg():
    res = run("--joints", "2.5,0.356,28.8187,-77.1055", "--pose", POSE_A)
    assert res.exit_code == 2
    assert "Traceback" not in res.output
    assert re.search(r"leg\s+\d", res.stderr), res.stderr


def test_missing_robot_file_named(tmp_path):
    missing = tmp_path / "no_such_robot.toml"
    res = run("--joints", JOINTS_A, "--pose", POSE_A, "--robot", str(missing))
    assert res.exit_code == 2
    assert "Traceback" not in res.output
    assert squash(str(missing)) in squash(res.stderr)


def test_table_output():
    res = run("--joints", JOINTS_A, "--pose", POSE_A)
    assert res.exit_code == 0, res.output
    assert "eigenvalues" in res.stdout
    assert "index" in res.stdout
