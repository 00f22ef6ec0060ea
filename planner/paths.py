"""Tool paths: load waypoint / segment files and resample them in SE(3).

Everything returned is SI (m, rad, m/s); mm, degrees and mm/s exist only in the files.

File forms (see examples/paths/):
- CSV waypoints: a header row with columns x, y, z, roll, pitch, yaw and optional feed, each
  optionally carrying a unit suffix ``name_unit`` or ``name[unit]`` (length m|mm, angle deg|rad,
  feed m/s|mm/s, also written m_s|mm_s). Lines starting with '#' and blank lines are skipped;
  line numbers in errors are the file's own (1-based, as an editor shows them).
- JSON waypoints: ``{"units": {"length", "angle", "feed"}, "waypoints": [{x, y, z, roll, pitch,
  yaw[, feed]}, ...]}``.
- JSON segments: ``{"units", "start": {pose}, "feed": f, "segments": [{"type": "line", "to":
  {pose}}, {"type": "arc", "center": [x, y, z], "to": {pose}, "normal": [nx, ny, nz] (default +z),
  "direction": "ccw"|"cw" (default ccw, right-handed about normal)}]}``; discretised on load.
- G-code programs (.nc, .gcode, .ngc, .tap): a documented RS274 subset, see planner.gcode.
Units can also be passed as ``length_unit=`` / ``angle_unit=``; when both header and argument give
a unit they must agree. A feed column without a unit is taken in <length unit>/s.
Orientations are roll-pitch-yaw, R = Rz(yaw) Ry(pitch) Rx(roll) (dynamics.spatial).
"""
from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from dynamics.spatial import rpy_to_matrix
from planner.toolpath import (SAME_ANGLE_TOL, SAME_POSITION_TOL, PathError, ToolPath, assemble,
                              check_spacing, n_steps, orient, relative_angles, rotate)
from planner.gcode import GCODE_EXTENSIONS, read_gcode

POSE_FIELDS = ("x", "y", "z", "roll", "pitch", "yaw")
LENGTH_FIELDS, ANGLE_FIELDS = POSE_FIELDS[:3], POSE_FIELDS[3:]
LENGTH_UNITS = {"m": 1.0, "mm": 1e-3}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
FEED_UNITS = {"m/s": 1.0, "mm/s": 1e-3}
_FEED_ALIASES = {"m_s": "m/s", "mm_s": "mm/s"}
MIN_MAX_JUMP = 1e-6        # m: floor of the default jump limit
ARC_TOL = 1e-6             # m: allowed radius mismatch / out-of-plane offset of arc endpoints
_COLUMN_RE = re.compile(r"^(x|y|z|roll|pitch|yaw|feed)(?:\[\s*([^\]]*?)\s*\]|_(.+))?$", re.I)
_POSE_HINT = "x, y, z, roll, pitch, yaw"
# annotation aliases: (length, angle, feed or None) unit names; (position [m], rpy [rad], feed [m/s] or None)
_Units = tuple[str, str, str | None]
_Pose = tuple[np.ndarray, np.ndarray, float | None]


def _number(value: object, where: str, field: str, unit: str, text: bool = False) -> float:
    """A finite float from a JSON number (or, if text, a CSV string), else PathError."""
    expect = f"(expected a finite number in {unit})"
    if text and isinstance(value, str):
        try:
            x = float(value.strip())
        except ValueError:
            raise PathError(f"{where}, field '{field}': {value!r} is not a number {expect}") from None
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        x = float(value)
    else:
        raise PathError(f"{where}, field '{field}': {value!r} is not a number {expect}")
    if not math.isfinite(x):
        raise PathError(f"{where}, field '{field}': {value!r} is not finite {expect}")
    if abs(x) > MAX_MAGNITUDE:
        raise PathError(f"{where}, field '{field}': {value!r} is not a plausible value (|value| > {MAX_MAGNITUDE:g} "
                        f"{unit}) {expect}")
    return x


def _vector(value: object, where: str, field: str, unit: str) -> np.ndarray:
    """A length-3 list of finite numbers (file units, unscaled)."""
    if not isinstance(value, list) or len(value) != 3:
        raise PathError(f"{where}, field '{field}': {value!r} is not a list of 3 numbers ({unit})")
    return np.array([_number(v, where, f"{field}[{k}]", unit) for k, v in enumerate(value)])


def _quoted(names: Iterable[str]) -> str:
    return ", ".join(f"'{n}'" for n in names)


def _check_keys(obj: object, where: str, required: Sequence[str], optional: Sequence[str] = ()) -> None:
    """obj must be a dict holding all required keys and no keys beyond required + optional."""
    allowed = ", ".join(list(required) + list(optional))
    if not isinstance(obj, dict):
        raise PathError(f"{where}: {obj!r} is not an object (expected keys {allowed})")
    for key in obj:
        if key not in required and key not in optional:
            raise PathError(f"{where}, field '{key}': unknown field (allowed: {allowed})")
    for key in required:
        if key not in obj:
            raise PathError(f"{where}, field '{key}': missing (required: {', '.join(required)})")


def _pick_unit(kind: str, allowed: dict, declared: Sequence[tuple[str, str]], argument: str | None, where: str,
               field: str) -> str:
    """Resolve one unit from declared [(field, unit)] pairs and a function argument;
    field names the error when nothing is declared."""
    names = "|".join(allowed)
    for field, unit in declared:
        if unit not in allowed:
            raise PathError(f"{where}, field '{field}': unknown {kind} unit {unit!r} (allowed: {names})")
    units = sorted({u for _, u in declared})
    if len(units) > 1:
        (f0, u0), (f1, u1) = declared[0], next(d for d in declared if d[1] != declared[0][1])
        raise PathError(f"{where}, field '{f1}': {kind} unit {u1!r} differs from {u0!r} of '{f0}' "
                        f"(one {kind} unit per file, one of {names})")
    if argument is not None and argument not in allowed:
        raise PathError(f"argument {kind}_unit={argument!r} is not allowed (allowed: {names})")
    if units and argument is not None and units[0] != argument:
        raise PathError(f"{where}, field '{declared[0][0]}': {kind} unit {units[0]!r} disagrees "
                        f"with argument {kind}_unit={argument!r}")
    unit = units[0] if units else argument
    if unit is None:
        raise PathError(f"{where}, field '{field}': no {kind} unit "
                        f"given; units are required (declare them in the file, e.g. 'x_mm' or "
                        f"'x[m]' / \"units\": {{\"{kind}\": ...}}, or pass {kind}_unit={names})")
    return unit


def _units(where: str, declared: dict, length_arg: str | None, angle_arg: str | None, has_feed: bool,
           csv_file: bool) -> _Units:
    """(length, angle, feed|None) units; declared maps field name -> unit as written."""
    lf, af = (("x", "roll") if csv_file else ("length", "angle"))
    length = _pick_unit("length", LENGTH_UNITS, [(f, u) for f, u in declared.items()
                                                 if f in LENGTH_FIELDS + ("length",)], length_arg, where, lf)
    angle = _pick_unit("angle", ANGLE_UNITS, [(f, u) for f, u in declared.items()
                                              if f in ANGLE_FIELDS + ("angle",)], angle_arg, where, af)
    feed = None
    if has_feed:
        given = declared.get("feed")
        feed = (_FEED_ALIASES.get(given, given) if given is not None else None) or f"{length}/s"
        if feed not in FEED_UNITS:
            raise PathError(f"{where}, field 'feed': unknown feed unit {declared['feed']!r} "
                            f"(allowed: m/s, mm/s, m_s, mm_s)")
    return length, angle, feed


def _pose(values: dict, where: str, units: _Units, text: bool = False) -> _Pose:
    """(position [m], rpy [rad], feed [m/s] or None) from raw field values in file units."""
    length, angle, feed_unit = units
    pos = np.array([_number(values[f], where, f, length, text) for f in LENGTH_FIELDS]) * LENGTH_UNITS[length]
    rpy = np.array([_number(values[f], where, f, angle, text) for f in ANGLE_FIELDS]) * ANGLE_UNITS[angle]
    feed = None
    if feed_unit is not None and "feed" in values:
        feed = _number(values["feed"], where, "feed", feed_unit, text)
        if feed <= 0:
            raise PathError(f"{where}, field 'feed': {values['feed']!r} is not positive "
                            f"(expected a feed > 0 in {feed_unit})")
        feed *= FEED_UNITS[feed_unit]
    return pos, rpy, feed


# ----------------------------------------------------------------------------- waypoint files

def _read_csv(name: str, text: str, length_unit: str | None, angle_unit: str | None) -> tuple[list[str], list[_Pose],
              str]:
    """(labels, positions, rpy, feeds, length unit) from the text of a CSV waypoint file."""
    header, rows = None, []
    for ln, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = [f.strip() for f in next(csv.reader([line]))]
        if header is None:
            header = (ln, fields)
        else:
            rows.append((ln, fields))
    if header is None:
        raise PathError(f"{name}: no header row (expected columns {_POSE_HINT}[, feed])")
    hln, cols = header
    hwhere, columns, declared = f"{name} line {hln}", {}, {}
    for i, col in enumerate(cols):
        m = _COLUMN_RE.match(col)
        if not m:
            raise PathError(f"{hwhere}, field {col!r}: unknown column (allowed: {_POSE_HINT}, feed, "
                            f"optionally with a unit suffix such as 'x_mm' or 'x[m]')")
        field, unit = m.group(1).lower(), m.group(2) or m.group(3)
        if field in columns:
            raise PathError(f"{hwhere}, field {col!r}: column '{field}' appears twice")
        columns[field] = i
        if unit:
            declared[field] = unit.strip().lower()
    missing = [f for f in POSE_FIELDS if f not in columns]
    if missing:
        raise PathError(f"{hwhere}, field '{missing[0]}': missing column(s) {missing} "
                        f"(required: {_POSE_HINT}; optional: feed)")
    units = _units(hwhere, declared, length_unit, angle_unit, "feed" in columns, True)
    labels, poses = [], []
    for ln, fields in rows:
        where = f"{name} line {ln}"
        if len(fields) != len(cols):
            raise PathError(f"{where}, field '{cols[min(len(fields), len(cols) - 1)]}': "
                            f"{len(fields)} values but the header (line {hln}) has {len(cols)} columns")
        labels.append(f"line {ln}")
        poses.append(_pose({f: fields[i] for f, i in columns.items()}, where, units, text=True))
    return labels, poses, units[0]


def _json_units(name: str, doc: dict, length_unit: str | None, angle_unit: str | None, has_feed: bool) -> _Units:
    units = doc.get("units", {})
    _check_keys(units, f"{name} units", (), ("length", "angle", "feed"))
    declared = {k: str(v).strip().lower() for k, v in units.items()}
    return _units(f"{name} units", declared, length_unit, angle_unit, has_feed, False)


def _read_json_waypoints(name: str, doc: dict, length_unit: str | None, angle_unit: str | None) -> tuple[list[str],
                         list[_Pose], str]:
    """(labels, poses, length unit) from a JSON waypoint document."""
    _check_keys(doc, name, ("waypoints",), ("units", "description"))
    wps = doc["waypoints"]
    if not isinstance(wps, list):
        raise PathError(f"{name}, field 'waypoints': expected a list of waypoint objects")
    has_feed = any(isinstance(w, dict) and "feed" in w for w in wps)
    units = _json_units(name, doc, length_unit, angle_unit, has_feed)
    labels, poses = [], []
    for i, w in enumerate(wps):
        where = f"{name} waypoints[{i}]"
        _check_keys(w, where, POSE_FIELDS + (("feed",) if has_feed else ()))
        labels.append(f"waypoints[{i}]")
        poses.append(_pose(w, where, units))
    return labels, poses, units[0]


def _check_repeats(name: str, labels: Sequence[str], positions: np.ndarray, rotations: np.ndarray) -> None:
    d = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    ang = relative_angles(rotations[:-1], rotations[1:])
    for i in np.flatnonzero((d <= SAME_POSITION_TOL) & (ang <= SAME_ANGLE_TOL)).tolist():
        raise PathError(f"{name} {labels[i + 1]}, fields {_quoted(POSE_FIELDS)}: pose repeats {labels[i]} "
                        f"(consecutive points must differ by > {SAME_POSITION_TOL:g} m in position "
                        f"or > {SAME_ANGLE_TOL:g} rad in orientation)")


def _build_waypoints(name: str, labels: Sequence[str], poses: Sequence[_Pose], unit: str,
                     max_jump: float | None) -> ToolPath:
    """Validate (count, repeats, jumps) and build the waypoint ToolPath."""
    if len(poses) < 2:
        where = f" ({labels[0]})" if labels else ""
        raise PathError(f"{name}: only {len(poses)} waypoint(s){where}; at least 2 are required")
    pos = np.array([p for p, _, _ in poses])
    rpy = np.array([a for _, a, _ in poses])
    feeds = [f for _, _, f in poses]
    path = replace(ToolPath.from_poses(pos, rpy, None if feeds[0] is None else feeds, source=name),
                   labels=tuple(labels))
    _check_repeats(name, labels, path.positions, path.rotations)
    d = np.diff(path.s)
    default = max_jump is None
    limit = max(10.0 * float(np.median(d)), MIN_MAX_JUMP) if max_jump is None else float(max_jump)
    scale = LENGTH_UNITS[unit]
    for i in np.flatnonzero(d > limit).tolist():
        how = "default: 10 x median waypoint spacing" if default else "max_jump argument"
        raise PathError(f"{name} {labels[i + 1]}, fields {_quoted(LENGTH_FIELDS)}: jump of {d[i] / scale:.6g} "
                        f"{unit} from {labels[i]} to {labels[i + 1]} exceeds the allowed maximum "
                        f"{limit / scale:.6g} {unit} ({how})")
    return path


# ----------------------------------------------------------------------------- resampling

MAX_MAGNITUDE = 1e9  # in the file's unit: larger numbers are typing errors, not coordinates
def discretise(path: ToolPath, spacing: float = 1e-3,
               angle_spacing: float = np.radians(0.5)) -> ToolPath:
    """Resample in SE(3): positions piecewise linear (on its arc, for an interval of an arc),
    orientation slerp between waypoints, feed linear. Each interval gets max(ceil(dist/spacing),
    ceil(angle/angle_spacing), 1) equal sub-steps, so every step is <= spacing [m] and <=
    angle_spacing [rad]; waypoints kept exactly."""
    check_spacing(spacing, angle_spacing)
    P, A, R, F = path.positions, path.rpy, path.rotations, path.feed
    d = np.linalg.norm(np.diff(P, axis=0), axis=1)
    ang = relative_angles(R[:-1], R[1:])
    pieces = [(P[:1], A[:1], R[:1], None if F is None else F[:1])]
    src = path.labels
    labels = [src[0]] if src else []
    counts = []
    for i in range(path.n - 1):
        k = n_steps(d[i], ang[i], spacing, angle_spacing)
        counts.append(k)
        if src:  # where each new sample lies in the file: "line 7", or "between line 7 and line 8"
            inner = src[i + 1] if src[i] == src[i + 1] else f"between {src[i]} and {src[i + 1]}"
            labels += [inner] * (k - 1) + [src[i + 1]]
        t = np.arange(1, k + 1) / k
        pos = _interval_points(path, i, t)
        rpy, rot = orient(A[i], A[i + 1], R[i], R[i + 1], t)
        feed = None
        if F is not None:
            feed = F[i] + (F[i + 1] - F[i]) * t
            feed[-1] = F[i + 1]
        pieces.append((pos, rpy, rot, feed))
    return replace(_with_arcs(assemble(pieces, path.source), path, counts), labels=tuple(labels))


def _interval_points(path: ToolPath, i: int, t: np.ndarray) -> np.ndarray:
    """Positions (k, 3) [m] at the fractions t (k,) in (0, 1] of interval i (t = 1 gives waypoint
    i + 1 exactly): on the straight segment, or on the interval's arc (its centre and normal; the
    radius blended from start to end as planner.gcode's arcs)."""
    P = path.positions
    a, b = P[i], P[i + 1]
    centres, normals = path.arc_centres, path.arc_normals
    c = None if centres is None else centres[i]
    if c is None or normals is None or not np.all(np.isfinite(c)):
        pos = a + (b - a) * t[:, None]
    else:
        nrm = normals[i]
        u0, u1 = a - c, b - c
        phi = math.atan2(float(nrm @ np.cross(u0, u1)), float(u0 @ u1))
        r0, r1 = float(np.linalg.norm(u0)), float(np.linalg.norm(u1))
        pos = c + rotate(u0, nrm, phi * t) * (1.0 + (r1 / r0 - 1.0) * t)[:, None]
    pos[-1] = b
    return pos


def _with_arcs(out: ToolPath, path: ToolPath, counts: Sequence[int] | np.ndarray) -> ToolPath:
    """``out`` with the arcs of ``path`` whose interval i became counts[i] intervals of ``out``."""
    if path.arc_centres is None or path.arc_normals is None:
        return out
    return replace(out, arc_centres=np.repeat(path.arc_centres, counts, axis=0),
                   arc_normals=np.repeat(path.arc_normals, counts, axis=0))


def refine(path: ToolPath, intervals: Iterable[int]) -> ToolPath:
    """The path with a waypoint inserted in the middle of each given interval k (between waypoints
    k and k + 1): position halfway along its segment or arc, feed halfway, rotation the slerp
    midpoint, as :func:`discretise` places its sub-steps (so the path is unchanged); labels say
    "between ..." like there."""
    ks = sorted({int(k) for k in intervals if 0 <= int(k) < path.n - 1})
    if not ks:
        return path
    P, A, R, F = path.positions, path.rpy, path.rotations, path.feed
    src = path.labels
    pos, rpy, rot, labels = [P[:1]], [A[:1]], [R[:1]], list(src[:1])
    feed: list[np.ndarray] = [] if F is None else [F[:1]]
    prev = 0
    for k in ks + [path.n - 1]:
        if prev < k:  # the waypoints prev+1 .. k unchanged
            pos.append(P[prev + 1:k + 1])
            rpy.append(A[prev + 1:k + 1])
            rot.append(R[prev + 1:k + 1])
            if F is not None:
                feed.append(F[prev + 1:k + 1])
            labels += list(src[prev + 1:k + 1])
        if k == path.n - 1:
            break
        half = np.array([0.5, 1.0])
        a, r = orient(A[k], A[k + 1], R[k], R[k + 1], half)
        pos.append(_interval_points(path, k, half))
        rpy.append(a)
        rot.append(r)
        if F is not None:
            feed.append(np.array([0.5 * (F[k] + F[k + 1]), F[k + 1]]))
        if src:
            a, b = src[k], src[k + 1]
            inner = b if a == b or b.startswith("between") else a if a.startswith("between") else f"between {a} and {b}"
            labels += [inner, b]
        prev = k + 1
    feeds: list[np.ndarray | None] = list(feed) if F is not None else [None] * len(pos)
    out = assemble(list(zip(pos, rpy, rot, feeds)), path.source)
    counts = np.ones(path.n - 1, int)
    counts[ks] = 2
    out = _with_arcs(out, path, counts)
    return replace(out, labels=tuple(labels)) if src else out


# ----------------------------------------------------------------------------- segment files

def _arc(where: str, seg: dict, p0: np.ndarray, p1: np.ndarray,
         unit: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """(center [m], unit normal, start offset, radius [m], signed sweep [rad]) of an arc segment."""
    scale = LENGTH_UNITS[unit]
    c = _vector(seg["center"], where, "center", unit) * scale
    nrm = _vector(seg.get("normal", [0.0, 0.0, 1.0]), where, "normal", "unitless")
    if np.linalg.norm(nrm) < 1e-12:
        raise PathError(f"{where}, field 'normal': {seg['normal']!r} is a zero vector (expected a direction)")
    nrm = nrm / np.linalg.norm(nrm)
    direction = seg.get("direction", "ccw")
    if direction not in ("ccw", "cw"):
        raise PathError(f"{where}, field 'direction': {direction!r} is not allowed (allowed: ccw, cw)")
    u0, u1 = p0 - c, p1 - c
    for label, u in (("start point", u0), ("'to' point", u1)):
        h = abs(u @ nrm)
        if h > ARC_TOL:
            raise PathError(f"{where}, field 'center': {label} is {h / scale:.6g} {unit} off the arc "
                            f"plane through 'center' normal to 'normal' (allowed {ARC_TOL / scale:g} {unit})")
    r0, r1 = np.linalg.norm(u0), np.linalg.norm(u1)
    if r0 <= ARC_TOL:
        raise PathError(f"{where}, field 'center': arc radius {r0 / scale:.6g} {unit} is zero")
    if abs(r0 - r1) > ARC_TOL:
        raise PathError(f"{where}, field 'to': arc radius mismatch: start radius {r0 / scale:.6g} {unit}"
                        f" vs end radius {r1 / scale:.6g} {unit} (must agree within {ARC_TOL / scale:g} {unit})")
    phi = math.atan2(float(nrm @ np.cross(u0, u1)), float(u0 @ u1))
    sweep = (phi if direction == "ccw" else -phi) % (2.0 * math.pi)
    if sweep < 1e-12:
        sweep = 2.0 * math.pi  # coincident endpoints: a full circle
    return c, nrm, u0, r0, sweep if direction == "ccw" else -sweep


def _read_segments(name: str, doc: dict, length_unit: str | None, angle_unit: str | None, spacing: float,
                   angle_spacing: float) -> ToolPath:
    """Discretised ToolPath from a JSON segment document."""
    check_spacing(spacing, angle_spacing)
    _check_keys(doc, name, ("start", "segments"), ("units", "feed", "description"))
    units = _json_units(name, doc, length_unit, angle_unit, "feed" in doc)
    _check_keys(doc["start"], f"{name} start", POSE_FIELDS)
    p0, a0, _ = _pose(doc["start"], f"{name} start", units)
    feed = None
    if "feed" in doc:
        feed = _number(doc["feed"], name, "feed", units[2]) * FEED_UNITS[units[2]]
        if feed <= 0:
            raise PathError(f"{name}, field 'feed': {doc['feed']!r} is not positive (expected > 0 {units[2]})")
    segs = doc["segments"]
    if not isinstance(segs, list) or not segs:
        raise PathError(f"{name}, field 'segments': expected a non-empty list of segment objects")
    R0 = rpy_to_matrix(a0)
    pieces = [(p0[None], a0[None], R0[None], None)]
    labels = ["start"]  # where each sample comes from, for messages
    for i, seg in enumerate(segs):
        where = f"{name} segments[{i}]"
        kind = seg.get("type") if isinstance(seg, dict) else None
        if kind not in ("line", "arc"):
            raise PathError(f"{where}, field 'type': {kind!r} is not allowed (allowed: line, arc)")
        _check_keys(seg, where, ("type", "to") + (("center",) if kind == "arc" else ()),
                    ("normal", "direction") if kind == "arc" else ())
        _check_keys(seg["to"], f"{where}.to", POSE_FIELDS)
        p1, a1, _ = _pose(seg["to"], f"{where}.to", units)
        R1 = rpy_to_matrix(a1)
        ang = float(relative_angles(R0, R1)[0])
        if kind == "line":
            _check_repeats(name, ["start" if i == 0 else f"segments[{i - 1}]", f"segments[{i}]"],
                           np.stack([p0, p1]), np.stack([R0, R1]))
            t = np.arange(1, n_steps(np.linalg.norm(p1 - p0), ang, spacing, angle_spacing) + 1)
            t = t / t[-1]
            pos = p0 + (p1 - p0) * t[:, None]
        else:
            c, nrm, u0, r, sweep = _arc(where, seg, p0, p1, units[0])
            t = np.arange(1, n_steps(r * abs(sweep), ang, spacing, angle_spacing) + 1)
            t = t / t[-1]
            pos = c + rotate(u0, nrm, sweep * t)
        pos[-1] = p1
        rpy, rot = orient(a0, a1, R0, R1, t)
        pieces.append((pos, rpy, rot, None, (c, nrm) if kind == "arc" else None))
        labels += [f"segments[{i}]"] * len(pos)
        p0, a0, R0 = p1, a1, R1
    path = assemble(pieces, name)
    if feed is not None:
        path = ToolPath(path.positions, path.rpy, path.rotations, np.full(path.n, feed), path.s, name,
                        arc_centres=path.arc_centres, arc_normals=path.arc_normals)
    return replace(path, labels=tuple(labels))


# ----------------------------------------------------------------------------- entry points

PATH_EXTENSIONS = (".csv", ".json")


def read_text_file(file: str | Path, what: str = "path file") -> str:
    """The UTF-8 text of a file (a BOM is dropped); InputError for a missing, non-regular or
    non-UTF-8 file, naming the file and the byte offset."""
    from dynamics.user_files import file_problem
    path = Path(file)
    problem = file_problem(path, what)
    if problem is not None:
        raise PathError(problem, source=str(path))
    return decode_text(path.read_bytes(), str(path))


def decode_text(data: bytes, name: str) -> str:
    """UTF-8 text of ``data`` (a BOM is dropped); PathError names the first bad byte's line."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise PathError(f"{name} line {line}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}); "
                        "save the file as UTF-8", source=name, line=line) from None


def load_path(file: str | Path, length_unit: str | None = None, angle_unit: str | None = None, *,
              spacing: float = 1e-3, angle_spacing: float = np.radians(0.5),
              max_jump: float | None = None, orientation_rpy: ArrayLike | None = None) -> ToolPath:
    """Load a .csv / .json waypoint file (returned as its waypoints, SI), a .json segment file
    (a JSON with "segments", returned discretised at spacing [m] / angle_spacing [rad]) or a
    G-code program (.nc, .gcode, .ngc, .tap; planner.gcode.read_gcode, discretised likewise).
    length_unit 'm'|'mm' ('mm'|'in' for G-code) and angle_unit 'deg'|'rad' ('deg' for G-code)
    supply or confirm the file's units; max_jump [m] limits consecutive waypoint distance
    (default 10 x median spacing, >= 1e-6 m); orientation_rpy (3,) [rad] fixes the tool
    orientation of a G-code program without A B C words (G-code only)."""
    path = Path(file)
    ext = path.suffix.lower()
    if ext not in PATH_EXTENSIONS + GCODE_EXTENSIONS:
        raise PathError(f"{path.name}: unknown extension {ext!r} (allowed: "
                        f"{', '.join(PATH_EXTENSIONS + GCODE_EXTENSIONS)})", source=str(path))
    return parse_path_text(read_text_file(path), path.name, ext, length_unit, angle_unit, spacing=spacing,
                           angle_spacing=angle_spacing, max_jump=max_jump, orientation_rpy=orientation_rpy)


def parse_path_text(text: str, name: str, ext: str, length_unit: str | None = None, angle_unit: str | None = None,
                    *, spacing: float = 1e-3, angle_spacing: float = np.radians(0.5),
                    max_jump: float | None = None, orientation_rpy: ArrayLike | None = None) -> ToolPath:
    """A path from the text of a path file of type ``ext`` (.csv, .json or a G-code extension);
    ``name`` is used in messages. See :func:`load_path`."""
    ext = ext.lower()
    if ext in GCODE_EXTENSIONS:
        if angle_unit not in (None, "deg"):
            raise PathError(f"{name}: angle unit {angle_unit!r} is not allowed for G-code "
                            f"(A B C words are in degrees: deg)", source=name)
        return read_gcode(text, name, orientation_rpy=orientation_rpy, length_unit=length_unit, spacing=spacing,
                          angle_spacing=angle_spacing)
    if orientation_rpy is not None:
        raise PathError(f"{name}: a fixed tool orientation applies to G-code files only "
                        f"({', '.join(GCODE_EXTENSIONS)})", source=name)
    if ext == ".csv":
        labels, poses, unit = _read_csv(name, text, length_unit, angle_unit)
        return _build_waypoints(name, labels, poses, unit, max_jump)
    if ext != ".json":
        raise PathError(f"{name}: unknown extension {ext!r} (allowed: "
                        f"{', '.join(PATH_EXTENSIONS + GCODE_EXTENSIONS)})", source=name)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise PathError(f"{name} line {e.lineno}, column {e.colno}: invalid JSON ({e.msg})", source=name,
                        line=e.lineno) from None
    return parse_path_document(doc, name, length_unit, angle_unit, spacing=spacing, angle_spacing=angle_spacing,
                               max_jump=max_jump)


def parse_path_document(doc: dict, name: str = "path", length_unit: str | None = None, angle_unit: str | None = None,
                        *, spacing: float = 1e-3, angle_spacing: float = np.radians(0.5),
                        max_jump: float | None = None) -> ToolPath:
    """A path from a JSON document (what a JSON path file holds: "waypoints" or "segments")."""
    if not isinstance(doc, dict):
        raise PathError(f"{name}: top level is not an object (expected 'waypoints' or 'segments')", source=name)
    if "segments" in doc:
        return _read_segments(name, doc, length_unit, angle_unit, spacing, angle_spacing)
    labels, poses, unit = _read_json_waypoints(name, doc, length_unit, angle_unit)
    return _build_waypoints(name, labels, poses, unit, max_jump)


THESIS_POINT_A = (np.array([1.5, 1.0, 0.0]), np.radians([150.0, 0.0, -150.0]))
THESIS_LINE_LENGTH = 0.2  # m, along global x (the track)
THESIS_FEED = 2e-3        # m/s


def thesis_line(n_points: int = 21) -> ToolPath:
    """Li 2014 thesis sec. 3.3.2 / Fig. 23: 200 mm line along global x centred on point A
    ([1.5, 1.0, 0] m, rpy [150, 0, -150] deg), orientation held, feed 2 mm/s: x 1.4 -> 1.6 m."""
    if n_points < 2:
        raise ValueError(f"thesis_line: n_points={n_points} must be >= 2")
    a, rpy = THESIS_POINT_A
    pos = np.tile(a, (n_points, 1))
    pos[:, 0] = a[0] + np.linspace(-0.5, 0.5, n_points) * THESIS_LINE_LENGTH
    return ToolPath.from_poses(pos, np.tile(rpy, (n_points, 1)), THESIS_FEED, source="thesis_line")
