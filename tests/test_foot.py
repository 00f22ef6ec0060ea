"""Stewart foot constants (thesis Eq. 18-29, Tables 5-6) and the BeamFrameSpec models."""
from __future__ import annotations

import re

import numpy as np
import pytest
from pydantic import ValidationError

from dynamics.structures import BeamFrameSpec
from stiffness.foot import (
    SNIPPET,
    FootConstants,
    bearing_house_stiffness,
    default_foot_constants,
    foot_constants,
    load_foot_specs,
    ujoint_stiffness,
)
from stiffness.msa import assemble_spec
from stiffness.vjm import transport


@pytest.fixture(scope="module")
def specs():
    return load_foot_specs()


@pytest.fixture(scope="module")
def fc(specs):
    return foot_constants(*specs)


def test_foot_constants_shapes_symmetric_spd(fc):
    assert isinstance(fc, FootConstants)
    assert fc.k_m.shape == (4, 4) and fc.k_u.shape == (2, 2) and fc.r_m.shape == (3,)
    for k in (fc.k_m, fc.k_u):
        assert np.array_equal(k, k.T)
        assert np.all(np.linalg.eigvalsh(k) > 0.0)
        assert not k.flags.writeable
    assert fc.h_u == pytest.approx(0.045)
    assert np.allclose(fc.r_m, [0.040, 0.0, 0.0])
    with pytest.raises(AttributeError):
        fc.h_u = 1.0  # frozen


def test_k_m_by_compliance_route(specs):
    """Independent route: the full compliance of the arch, its node-3 block (zero load elsewhere),
    moved to m as a compliance J C J^T, then the kept 4x4 block of that compliance inverted."""
    bh = specs[0]
    K = assemble_spec(bh)
    C3 = np.linalg.inv(K)[12:18, 12:18]  # node 3 = index 2
    r = -np.asarray(bh.nodes[2])
    Jm = transport(r)
    Cm = Jm @ C3 @ Jm.T
    keep = [1, 2, 3, 5]
    km_ref = np.linalg.inv(Cm[np.ix_(keep, keep)])
    K_m, km, r_m = bearing_house_stiffness(bh)
    assert np.allclose(r_m, r)
    s = np.sqrt(np.outer(np.diag(km_ref), np.diag(km_ref)))
    assert np.max(np.abs(km - km_ref) / s) < 1e-9
    # the 6x6 at m: its compliance is J C3 J^T
    assert np.allclose(np.linalg.inv(K_m), Cm, rtol=1e-9, atol=1e-9 * np.abs(Cm).max())


def test_k_u_by_unit_loads(specs):
    """Independent route: solve the assembled U-joint for unit forces fx, fz at node 6, read the
    [dx, dz] displacements (all other DOFs unloaded), invert the 2x2 compliance."""
    uj = specs[1]
    K = assemble_spec(uj)
    f = np.zeros((K.shape[0], 2))
    f[30 + 0, 0] = 1.0  # fx at node 6 (index 5)
    f[30 + 2, 1] = 1.0  # fz
    u = np.linalg.solve(K, f)
    c = u[[30, 32], :]
    _, ku, h_u = ujoint_stiffness(uj)
    assert np.allclose(ku, np.linalg.inv(c), rtol=1e-9, atol=1e-9 * ku.max())
    assert h_u == pytest.approx(0.045)


def test_ujoint_frame_convention_is_checked(specs):
    d = specs[1].model_dump()
    d["nodes"][0] = [0.001, 0.0, 0.0]
    d["elements"][0]["j"] = 0
    with pytest.raises(ValueError, match="must be at the origin"):
        ujoint_stiffness(BeamFrameSpec.model_validate(d))
    d = specs[1].model_dump()
    d["nodes"][5] = [0.045, 0.002, 0.0]  # node 6 off the shaft axis x_u (stiffness.foot.ujoint_frame)
    with pytest.raises(ValueError, match=r"must lie on \+x_u"):
        ujoint_stiffness(BeamFrameSpec.model_validate(d))


def test_load_from_robot_file_table(tmp_path):
    text = SNIPPET.read_text()
    text = text.replace("[bearing_house]", "[stewart.foot.bearing_house]").replace("[ujoint]", "[stewart.foot.ujoint]")
    robot = tmp_path / "robot.toml"
    robot.write_text('[stewart]\nname = "iwr"\n' + text)
    fc2 = foot_constants(*load_foot_specs(robot, table="stewart.foot"))
    fc1 = default_foot_constants()
    assert np.array_equal(fc1.k_m, fc2.k_m) and np.array_equal(fc1.k_u, fc2.k_u)


def test_snippet_every_dimension_is_commented():
    for line in SNIPPET.read_text().splitlines():
        code = line.split("#")[0]
        if re.search(r"[-\d]\.\d", code) and "ref" not in code:
            assert "#" in line, f"uncommented dimension line: {line!r}"


# --- BeamFrameSpec validation messages -------------------------------------------------------

def frame(**elem):
    e = {"i": "g0", "j": 0, "section": "s", "material": "steel", "ref": [0.0, 1.0, 0.0]}
    e.update(elem)
    return {
        "materials": {"steel": {"E": 210e9, "G": 80e9}},
        "sections": {"s": {"shape": "rect", "b": 0.04, "h": 0.02}},
        "nodes": [[0.1, 0.0, 0.0], [0.2, 0.0, 0.0]],
        "ground": [[0.0, 0.0, 0.0]],
        "elements": [{"i": 0, "j": 1, "section": "s", "material": "steel", "ref": [0, 1, 0]}, e],
    }


@pytest.mark.parametrize(
    "elem, words",
    [
        ({"section": "ring"}, ["elements[1].section", "'ring'", "unknown section", "['s']"]),
        ({"material": "alu"}, ["elements[1].material", "'alu'", "unknown material", "['steel']"]),
        ({"j": 5}, ["elements[1].j", "5", "out of range", "0..1", "'g0'"]),
        ({"i": "g3"}, ["elements[1].i", "'g3'", "out of range"]),
        ({"i": "ground"}, ["'ground'", "ground name"]),
        ({"ref": [1.0, 0.0, 0.0]}, ["elements[1].ref", "parallel"]),
        ({"i": 1, "j": 1}, ["elements[1]", "i = j = 1"]),
        ({"j": "g0"}, ["elements[1]", "both ground"]),
    ],
)
def test_validation_messages_name_field_and_value(elem, words):
    with pytest.raises(ValidationError) as ei:
        BeamFrameSpec.model_validate(frame(**elem))
    msg = str(ei.value)
    for w in words:
        assert w in msg, (w, msg)


def test_validation_zero_length_extra_fields_and_sections():
    d = frame()
    d["nodes"][0] = [0.0, 0.0, 0.0]
    with pytest.raises(ValidationError, match=r"elements\[1\]: zero-length element"):
        BeamFrameSpec.model_validate(d)
    d = frame()
    d["elements"][0]["length"] = 1.0
    with pytest.raises(ValidationError, match="Extra inputs are not permitted"):
        BeamFrameSpec.model_validate(d)
    d = frame()
    d["sections"]["s"] = {"shape": "oval", "d": 0.01}
    with pytest.raises(ValidationError, match="'oval'"):
        BeamFrameSpec.model_validate(d)
    d["sections"]["s"] = {"shape": "tube", "d_out": 0.02, "d_in": 0.03}
    with pytest.raises(ValidationError, match="d_in = 0.03 must be < d_out = 0.02"):
        BeamFrameSpec.model_validate(d)
    d["sections"]["s"] = {"shape": "rect", "b": 0.04, "h": -0.02}
    with pytest.raises(ValidationError, match=r"sections\.s\.rect\.h"):
        BeamFrameSpec.model_validate(d)
    d["sections"]["s"] = {"shape": "generic", "A": 1e-3, "Iy": 1e-8, "Iz": 2e-8, "J": 1e-8}
    assert BeamFrameSpec.model_validate(d).sections["s"].J == 1e-8
