"""Robot description loading: the built-in robot, and errors that name file, field and value."""
import tomllib
from importlib import resources

import pytest

from dynamics.description import RobotDescriptionError, load_robot, parse_robot


def iwr_dict():
    return tomllib.loads(resources.files("dynamics.robots").joinpath("iwr.toml").read_text())


def test_builtin_robot_matches_thesis_ranges(robot):
    assert robot.name == "iwr" and robot.joint_names == ["l1", "l2", "a3", "a4"]
    import numpy as np
    np.testing.assert_allclose(robot.lower, [0, 0, 0, np.radians(-88)])
    np.testing.assert_allclose(robot.upper, [4, 0.5, 2 * np.pi, np.radians(-42)])
    assert robot.hydraulics.supply_pressure == 1.4e7  # 140 bar (seed 000)


def test_leg_speed_from_valve_rating(robot):
    """Orifice law: Q = Q_N sqrt(dp / dp_N) per notch; v = Q / A1 (hand calculation)."""
    import math
    dp_notch = (1 - 1 / 3) * 14e6 / 2
    q = 6.9e-3 / 60 * math.sqrt(dp_notch / 35e5)
    assert robot.leg_speed_max == pytest.approx(q / (math.pi * 0.05**2 / 4), rel=1e-3)


def test_error_names_file_field_and_value(tmp_path):
    text = resources.files("dynamics.robots").joinpath("iwr.toml").read_text()
    bad = text.replace("bore = 0.05\n", "bore = -0.05\n")
    f = tmp_path / "bad.toml"
    f.write_text(bad)
    with pytest.raises(RobotDescriptionError) as e:
        load_robot(f)
    msg = str(e.value)
    assert "bad.toml" in msg and "stewart.leg.bore" in msg and "-0.05" in msg and "greater than 0" in msg


@pytest.mark.parametrize("mutate, field, words", [
    (lambda d: d["serial"]["joints"][2].update(limits=[0.0, 1.0]), "serial.joints.2", "limits_deg"),
    (lambda d: d["serial"]["joints"][0].update(limits=[4.0, 0.0]), "serial.joints.0", "increasing"),
    (lambda d: d["stewart"].update(base_anchors=d["stewart"]["base_anchors"][:5]), "stewart.base_anchors", "6"),
    (lambda d: d["serial"]["joints"][1]["stiffness"].update(model="springy"), "serial.joints.1.stiffness", "model"),
    (lambda d: d.update(colour="red"), "colour", "Extra inputs"),
    (lambda d: d["stewart"]["leg"].update(rod=0.06), "stewart.leg", "rod diameter"),
])
def test_validation_messages(mutate, field, words):
    d = iwr_dict()
    mutate(d)
    with pytest.raises(RobotDescriptionError) as e:
        parse_robot(d, "my_robot.toml")
    msg = str(e.value)
    assert "my_robot.toml" in msg and field in msg and words in msg


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(RobotDescriptionError, match="no such file"):
        load_robot(tmp_path / "none.toml")
    f = tmp_path / "x.toml"
    f.write_text("name = \n")
    with pytest.raises(RobotDescriptionError, match="not valid TOML"):
        load_robot(f)
