"""URDF of a hybrid robot description, and the platform pose that drives its virtual joints.

A URDF is a tree; the Stewart platform is a closed chain. The export (:func:`urdf_text`) keeps the
serial chain as it is described (joint k placed by ``origin``/``rpy_deg`` in the previous joint's
frame at q = 0, moving along/about ``axis``: the chain of :mod:`dynamics.kinematics`), fixes the
Stewart base frame X4 on the last joint (``[serial.stewart_base]``) and replaces the six legs by
six virtual joints that carry the end-effector frame X5 relative to X4:

    platform_x, platform_y, platform_z   prismatic along X4's x, y, z axes;
    platform_yaw, platform_pitch, platform_roll   revolute about z, then the new y, then the new x,

so that R45 = Rz(yaw) Ry(pitch) Rx(roll): the roll-pitch-yaw convention of the path files
(:func:`dynamics.spatial.rpy_to_matrix`, fixed global axes) and of URDF's own ``rpy``. The joint
names follow the issue's order (x, y, z, roll, pitch, yaw) wherever they are listed; in the tree
the rotations come yaw first. The link ``tool`` is fixed to X5 by ``[tool]``: its origin is the TCP.

The legs are not joints of the URDF: a leg between a base anchor (fixed in X4) and a platform
anchor (moving with X5) changes length and direction, so it belongs to no single link and closes a
loop a tree cannot hold. The anchors are drawn as spheres on the two plates instead.

:func:`platform_pose` computes X5 in X4 from the serial joints and the tool pose (thesis Eq. 37's
frames: X5 = tool pose times the inverse tool mount; X4 by the serial forward kinematics).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
from numpy.typing import ArrayLike

from dynamics.description import RobotDescription
from dynamics.kinematics import serial_fk_cols
from dynamics.spatial import matrix_to_rpy, rpy_to_matrix

ROOT_LINK = "world"
BASE_LINK = "stewart_base"
PLATFORM_LINK = "platform"
TOOL_LINK = "tool"
# The six virtual joints in the order they are listed (joint_names, platform_joint_values' columns).
PLATFORM_JOINTS = ("platform_x", "platform_y", "platform_z", "platform_roll", "platform_pitch", "platform_yaw")
# Their order in the tree: translations, then yaw about z, pitch about the new y, roll about the new x.
_TREE = (("platform_x", "prismatic", (1, 0, 0)), ("platform_y", "prismatic", (0, 1, 0)),
         ("platform_z", "prismatic", (0, 0, 1)), ("platform_yaw", "revolute", (0, 0, 1)),
         ("platform_pitch", "revolute", (0, 1, 0)), ("platform_roll", "revolute", (1, 0, 0)))
# Visual sizes [m]: drawing only, they enter no computation. ASSUMPTION: the description gives no
# body shapes; a 40 mm link radius, 120 mm joint boxes, 30 mm plates, 20 mm anchor spheres.
LINK_RADIUS = 0.04
JOINT_BOX = 0.12
PLATE_THICKNESS = 0.03
ANCHOR_RADIUS = 0.02
TRACK_SECTION = 0.1


def _num(x: float) -> str:
    return repr(float(x))


def _vec(v: ArrayLike) -> str:
    return " ".join(_num(c) for c in np.asarray(v, float))


def _origin(parent: ET.Element, xyz: ArrayLike = (0, 0, 0), rpy: ArrayLike = (0, 0, 0)) -> None:
    ET.SubElement(parent, "origin", xyz=_vec(xyz), rpy=_vec(rpy))


def _rpy_z_to(d: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw of a rotation that turns the z axis onto the unit vector d (a URDF cylinder
    lies along its frame's z)."""
    z = d / np.linalg.norm(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return matrix_to_rpy(np.column_stack([x, np.cross(z, x), z]))


def _visual(link: ET.Element, material: str, geometry: str, xyz: ArrayLike = (0, 0, 0),
            rpy: ArrayLike = (0, 0, 0), **size: str) -> None:
    vis = ET.SubElement(link, "visual")
    _origin(vis, xyz, rpy)
    geo = ET.SubElement(vis, "geometry")
    ET.SubElement(geo, geometry, dict(size))
    ET.SubElement(vis, "material", name=material)


def _rod(link: ET.Element, a: ArrayLike, b: ArrayLike, material: str, radius: float = LINK_RADIUS) -> None:
    """A cylinder from point a to point b of the link's frame (nothing if they coincide)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    n = float(np.linalg.norm(d))
    if n < 1e-9:
        return
    _visual(link, material, "cylinder", 0.5 * (a + b), _rpy_z_to(d), radius=_num(radius), length=_num(n))


def _joint(robot_el: ET.Element, name: str, jtype: str, parent: str, child: str, xyz: ArrayLike = (0, 0, 0),
           rpy: ArrayLike = (0, 0, 0), axis: ArrayLike | None = None,
           limits: tuple[float, float, float] | None = None) -> None:
    """A URDF joint; ``limits`` (lower, upper, velocity) in m or rad and m/s or rad/s. The
    description gives no effort limits: effort is written as 0 (URDF requires the attribute)."""
    j = ET.SubElement(robot_el, "joint", name=name, type=jtype)
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    _origin(j, xyz, rpy)
    if axis is not None:
        ET.SubElement(j, "axis", xyz=_vec(axis))
    if limits is not None:
        lo, hi, v = limits
        ET.SubElement(j, "limit", lower=_num(lo), upper=_num(hi), velocity=_num(v), effort="0")


def platform_position_bound(robot: RobotDescription) -> float:
    """Bound [m] of |p45| over every assembly: p45 = a_i + L_i s_i - R45 b_i (thesis Eq. 37), so
    |p45| <= max|a| + L_max + max|b|; the limits of platform_x/y/z."""
    st = robot.stewart
    return float(np.linalg.norm(st.a, axis=1).max() + st.leg.length_max + np.linalg.norm(st.b, axis=1).max())


def urdf_text(robot: RobotDescription) -> str:
    """The URDF document (XML text) of ``robot``: see the module docstring for the tree."""
    root = ET.Element("robot", name=robot.name)
    root.append(ET.Comment(
        f" stiffplan export urdf (description SHA-256 {robot.provenance.get('sha256', '') or 'not recorded'}). "
        "Serial joints as described; the Stewart platform as six virtual joints platform_x/y/z (prismatic "
        "along the stewart_base axes) and platform_yaw/pitch/roll (R = Rz(yaw) Ry(pitch) Rx(roll), the path "
        "files' roll-pitch-yaw) carrying the platform frame X5; the legs close loops and are not in this tree. "
        "Effort limits are not in the description (written as 0); the virtual joints' velocity 0: not limited "
        "by them (the legs limit the platform). "))
    for name, rgba in (("track", "0.5 0.5 0.5 1"), ("carriage", "0.9 0.6 0.1 1"), ("plate", "0.2 0.4 0.8 1"),
                       ("anchor", "0.1 0.1 0.1 1"), ("tool", "0.8 0.1 0.1 1")):
        ET.SubElement(ET.SubElement(root, "material", name=name), "color", rgba=rgba)
    links = [ROOT_LINK] + [f"{j.name}_link" for j in robot.serial.joints]
    mount = robot.serial.stewart_base
    for k, name in enumerate(links):
        link = ET.SubElement(root, "link", name=name)
        nxt = (robot.serial.joints[k].origin if k < len(robot.serial.joints) else mount.origin)
        if k == 0:  # the track: along the first joint's axis over its range, when it is prismatic
            j0 = robot.serial.joints[0]
            if j0.type == "prismatic":
                ax = np.asarray(j0.axis, float)
                o = np.asarray(j0.origin, float)
                _rod(link, o + j0.lower * ax, o + j0.upper * ax, "track", TRACK_SECTION / 2)
            continue
        s = _num(JOINT_BOX)
        _visual(link, "carriage", "box", size=f"{s} {s} {s}")
        _rod(link, (0, 0, 0), nxt, "carriage")
    for k, j in enumerate(robot.serial.joints):
        _joint(root, j.name, j.type, links[k], links[k + 1], j.origin, j.rpy, j.axis, (j.lower, j.upper, j.vmax))
    st = robot.stewart
    base = ET.SubElement(root, "link", name=BASE_LINK)
    _joint(root, f"{BASE_LINK}_mount", "fixed", links[-1], BASE_LINK, mount.origin, mount.rpy)
    made: dict[str, ET.Element] = {}
    parent = BASE_LINK
    bound = platform_position_bound(robot)
    for k, (name, jtype, axis) in enumerate(_TREE):
        child = PLATFORM_LINK if k == len(_TREE) - 1 else f"{name}_link"
        made[child] = ET.SubElement(root, "link", name=child)
        lim = (-bound, bound, 0.0) if jtype == "prismatic" else (-math.pi, math.pi, 0.0)
        _joint(root, name, jtype, parent, child, axis=axis, limits=lim)
        parent = child
    for plate, anchors in ((base, st.a), (made[PLATFORM_LINK], st.b)):
        centre = anchors.mean(axis=0)
        radius = float(np.linalg.norm(anchors[:, :2] - centre[:2], axis=1).max()) + ANCHOR_RADIUS
        _visual(plate, "plate", "cylinder", centre, radius=_num(radius), length=_num(PLATE_THICKNESS))
        for a in anchors:
            _visual(plate, "anchor", "sphere", a, radius=_num(ANCHOR_RADIUS))
    tool = ET.SubElement(root, "link", name=TOOL_LINK)
    tool_mount = robot.tool
    _joint(root, f"{TOOL_LINK}_mount", "fixed", PLATFORM_LINK, TOOL_LINK, tool_mount.origin, tool_mount.rpy)
    # the tool's shank: from the platform's origin (seen from the tool frame) to the TCP
    Rt, pt = rpy_to_matrix(tool_mount.rpy), np.asarray(tool_mount.origin, float)
    _rod(tool, -Rt.T @ pt, (0, 0, 0), "tool", ANCHOR_RADIUS)
    ET.indent(root)
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def platform_pose(robot: RobotDescription, q_serial: ArrayLike, p_tool: ArrayLike,
                  R_tool: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The end-effector frame X5 in the Stewart base frame X4 for K configurations:
    (p45 (K, 3) [m], R45 (K, 3, 3)), from the serial joints q_serial (K, n) [m, rad] and the tool
    pose in the global frame, p_tool (K, 3) [m], R_tool (K, 3, 3).

    X5 = tool pose . tool mount^-1 (R5 = R_tool R_t^T, p5 = p_tool - R5 p_t); X4 by the serial
    forward kinematics (:func:`dynamics.kinematics.serial_fk_cols`); X5 in X4: R45 = R4^T R5,
    p45 = R4^T (p5 - p4) (the frames of thesis Eq. 37, as dynamics.hybrid.hybrid_ik_casadi).
    """
    q = np.atleast_2d(np.asarray(q_serial, float))
    p_tool = np.atleast_2d(np.asarray(p_tool, float))
    R_tool = np.asarray(R_tool, float).reshape(-1, 3, 3)
    Rt, pt = rpy_to_matrix(robot.tool.rpy), np.asarray(robot.tool.origin, float)
    R5 = R_tool @ Rt.T
    p5 = p_tool - R5 @ pt
    R4c, p4c = serial_fk_cols(robot, q)
    R4 = R4c.T.reshape(-1, 3, 3)
    p4 = p4c.T
    R45 = np.swapaxes(R4, 1, 2) @ R5
    p45 = np.einsum("kji,kj->ki", R4, p5 - p4)
    return p45, R45


def platform_joint_values(robot: RobotDescription, q_serial: ArrayLike, p_tool: ArrayLike,
                          R_tool: ArrayLike) -> np.ndarray:
    """(K, 6) values of :data:`PLATFORM_JOINTS` (x, y, z [m], roll, pitch, yaw [rad]) from
    :func:`platform_pose`; the angles unwrapped along the samples (continuous in time)."""
    p45, R45 = platform_pose(robot, q_serial, p_tool, R_tool)
    rpy = np.unwrap(matrix_to_rpy(R45), axis=0)
    return np.column_stack([p45, rpy])
