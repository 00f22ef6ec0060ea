"""G-code input: read a CAM program (a documented RS274/NGC subset) as a :class:`ToolPath`.

What is read
------------
One block per line; ``;`` to the end of the line and ``( ... )`` are comments; blank lines and
``%`` lines are skipped; ``N`` line numbers are ignored. A block is a list of words, a letter and
a number (``X12.5``, ``G1``, ``F120``); a letter other than G and M may appear once per block.

- ``G0`` rapid, ``G1`` line, ``G2`` clockwise / ``G3`` counter-clockwise arc (modal: a block with
  axis words but no motion code repeats the last one). Arcs by centre offsets ``I J K``
  (incremental from the arc's start point, the RS274 default G91.1, in either distance mode; an
  arc whose end equals its start is a full circle) or by radius ``R`` (``R < 0``: the arc of more
  than 180 deg). The direction is seen from the positive end of the plane normal: G17 (XY plane,
  normal +Z, offsets I J), G18 (ZX, normal +Y, offsets I K), G19 (YZ, normal +X, offsets J K).
  Helical arcs (motion along the normal) are rejected.
- ``G20`` inch / ``G21`` mm; ``G90`` absolute / ``G91`` incremental (X Y Z and A B C);
  ``G94`` feed per minute (the only feed mode); ``G91.1`` (the offset mode used anyway);
  ``G40``, ``G49``, ``G80`` (cancel cutter radius / length compensation and canned cycles: the
  usual CAM preamble; they set the state this reader assumes) are accepted and change nothing.
- ``F``: feed in length units per minute (mm/min under G21, in/min under G20), modal; it becomes
  the path's feed in m/s (the feed of a sample is the F of the move that reaches it; the start
  point takes the feed of the first cut).
- Tool orientation: ``A B C`` words in degrees are the roll, pitch and yaw of the tool,
  R = Rz(C) Ry(B) Rx(A) (the convention of dynamics.spatial and of the other path files), modal,
  interpolated by slerp along each move like the JSON segments; or one fixed orientation for the
  whole program given by the caller (``orientation_rpy``), in which case A B C words are an error.
  ASSUMPTION: in machine-tool G-code A B C are positions of rotary axes about X, Y, Z; the IWR has
  no such axes, so they are read as the tool's rpy angles (rotations about X, Y, Z) instead.
- ``M3``..``M9`` (spindle, tool change, coolant), ``S`` and ``T`` words do not change the path and
  are ignored; ``M2`` / ``M30`` end the program (later lines are not read).

Rules (a program is one continuous cut)
---------------------------------------
G0 moves are allowed only before the first cutting move (G1/G2/G3) and only set the start point:
rapid moves are not cuts, and the planner's own jerk-limited approach move brings the tool there.
A G0 after the cut has begun is an error (split the program into one file per cut). Before the
first cut X, Y and Z (and A, B, C unless ``orientation_rpy`` is given) must be known, set by G0
words in absolute mode; G91 from an unknown position is an error. G1 moves that change neither
position nor orientation are skipped; an I J K arc whose end is its start is a full circle.
Everything else (other G codes, M0/M1 stops, O-words, parameters ``#``, expressions ``[ ]``,
block delete ``/``, cutter compensation, canned cycles, work offsets G54..) is rejected with a
PathError naming the file, line and word (also set as its ``source`` and ``line`` attributes).

Why our own grammar: the PyPI parsers checked (2026-12-14) do not fit. ``pygcode`` 0.2.1 is
unmaintained since 2017; ``gcodeparser`` 0.3.0 (2025) is a regex tokenizer for 3-D printer code
that drops lines without a G/M/T word (so modal moves such as ``X10 Y20`` after ``G1`` are lost),
does not know ``( )`` comments and reports no errors. The subset above needs about 100 lines of
tokenizer and modal state, and it can name the line of every error.

Discretisation: lines and arcs become points at most ``spacing`` [m] and ``angle_spacing`` [rad]
apart, with the same step rule, arc formula (Rodrigues rotation of the start offset about the
normal) and slerp as the JSON segment files (planner.paths), so a G-code program and the
equivalent segments file give the same samples.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from dynamics.spatial import rpy_to_matrix
from planner.toolpath import (SAME_ANGLE_TOL, SAME_POSITION_TOL, PathError, Piece, ToolPath, assemble, check_spacing,
                              n_steps, orient, relative_angles, rotate)

__all__ = ["GCODE_EXTENSIONS", "GCODE_LENGTH_UNITS", "read_gcode"]
GCODE_EXTENSIONS = (".nc", ".gcode", ".ngc", ".tap")
GCODE_LENGTH_UNITS = {"mm": 1e-3, "in": 25.4e-3}  # m per program length unit
# ASSUMPTION: 0.01 mm allowed difference between start and end radius of an I J K arc (CAM output
# rounded to 3 decimals in mm or 4 in inch stays well inside; LinuxCNC uses a tolerance of this
# order); the radius is blended linearly along the arc so the end point is met exactly.
ARC_RADIUS_TOL = 1e-5  # m
HELIX_TOL = 1e-9       # m: allowed end-point offset along the arc normal

_WORD_RE = re.compile(r"\s*([A-Za-z])\s*([+-]?(?:\d+\.?\d*|\.\d+))")
_PLANES = {  # plane G code -> (axis indices of the plane (a, b), normal index, offset letters)
    17: ((0, 1), 2, ("I", "J")),
    18: ((2, 0), 1, ("K", "I")),
    19: ((1, 2), 0, ("J", "K")),
}
_OFFSET_AXIS = {"I": 0, "J": 1, "K": 2}
_NOOP_G = {40.0, 49.0, 80.0, 91.1, 94.0}
_IGNORED_M = {3, 4, 5, 6, 7, 8, 9}
_ALLOWED = "G0 G1 G2 G3 G17 G18 G19 G20 G21 G90 G91 G91.1 G94 G40 G49 G80"


@dataclass
class _State:
    """Modal state of the interpreter; positions in m, orientation rpy in rad (NaN: unknown)."""

    unit: str | None
    motion: int | None = None
    plane: int = 17
    absolute: bool = True
    feed: float | None = None  # m/s
    pos: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    rpy: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    cutting: bool = False


def _tokens(text: str, where: str) -> list[tuple[str, float, str]]:
    """[(letter, value, word as written)] of one line with comments removed."""
    out, i = [], 0
    text = text.rstrip()
    while i < len(text):
        if text[i].isspace():
            i += 1
            continue
        m = _WORD_RE.match(text, i)
        if not m:
            bad = text[i:].split()[0]
            raise PathError(f"{where}: cannot read {bad!r} at column {i + 1} (expected words of a "
                            f"letter and a number, e.g. 'X12.5'; parameters '#', expressions '[ ]' "
                            f"and block delete '/' are not supported)")
        out.append((m.group(1).upper(), float(m.group(2)), m.group(0).strip()))
        i = m.end()
    return out


def _strip_comments(line: str, where: str) -> str:
    """The line without ';' and '( ... )' comments."""
    line = line.split(";", 1)[0]
    out, depth = [], 0
    for ch in line:
        if ch == "(":
            if depth:
                raise PathError(f"{where}: nested '(' in a comment (comments cannot nest)")
            depth = 1
        elif ch == ")":
            if not depth:
                raise PathError(f"{where}: ')' without '('")
            depth = 0
        elif not depth:
            out.append(ch)
    if depth:
        raise PathError(f"{where}: comment '(' is not closed on this line")
    return "".join(out)


def _pick_length_unit(program_unit: str | None, argument: str | None, where: str, word: str) -> str | None:
    if argument is not None and argument not in GCODE_LENGTH_UNITS:
        raise PathError(f"argument length_unit={argument!r} is not allowed for G-code (allowed: mm, in)")
    if program_unit and argument and program_unit != argument:
        raise PathError(f"{where}, word '{word}': the program's unit {program_unit!r} disagrees with "
                        f"argument length_unit={argument!r}")
    return program_unit or argument


def _arc_points(where: str, state: _State, words: dict[str, float], p0: np.ndarray, p1: np.ndarray, ccw: bool,
                spacing: float, angle_spacing: float, ang: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positions (k, 3) [m] of an arc p0 -> p1 (last row == p1), its parameter t (k,), its centre
    [m] and unit normal (3,)."""
    (ia, ib), inorm, offset_letters = _PLANES[state.plane]
    nrm = np.zeros(3)
    nrm[inorm] = 1.0
    scale = GCODE_LENGTH_UNITS[state.unit]
    plane_name = f"G{state.plane}"
    if abs(p1[inorm] - p0[inorm]) > HELIX_TOL:
        axis = "XYZ"[inorm]
        raise PathError(f"{where}, word '{axis}': helical arcs are not supported ({axis} changes by "
                        f"{(p1[inorm] - p0[inorm]) / scale:.6g} {state.unit} along the {plane_name} "
                        f"arc's normal)")
    offsets = {k: v for k, v in words.items() if k in "IJK"}
    for letter in offsets:
        if letter not in offset_letters:
            raise PathError(f"{where}, word '{letter}': not an offset of the {plane_name} plane "
                            f"(allowed: {', '.join(offset_letters)})")
    if "R" in words and offsets:
        raise PathError(f"{where}, word 'R': give either R or {'/'.join(offset_letters)} offsets, not both")
    if "R" in words:
        r = words["R"] * scale
        chord = p1 - p0
        d = float(np.linalg.norm(chord))
        if d <= SAME_POSITION_TOL:
            raise PathError(f"{where}, word 'R': an R-form arc needs an end point different from its "
                            f"start (use I/J/K offsets for a full circle)")
        if abs(r) < 0.5 * d - ARC_RADIUS_TOL:
            raise PathError(f"{where}, word 'R': radius {abs(r) / scale:.6g} {state.unit} is smaller "
                            f"than half the chord {0.5 * d / scale:.6g} {state.unit}")
        h = math.sqrt(max(r * r - 0.25 * d * d, 0.0))
        left = np.cross(nrm, chord) / d  # moving ccw about nrm, the centre lies to the left
        side = (1.0 if ccw else -1.0) * (1.0 if r > 0 else -1.0)
        c = 0.5 * (p0 + p1) + side * h * left
    else:
        if not offsets:
            raise PathError(f"{where}, word 'G{2 if not ccw else 3}': arc without centre: give "
                            f"{' and '.join(offset_letters)} offsets or R")
        c = p0.copy()
        for letter, v in offsets.items():
            c[_OFFSET_AXIS[letter]] += v * scale
    u0, u1 = p0 - c, p1 - c
    r0, r1 = float(np.linalg.norm(u0)), float(np.linalg.norm(u1))
    if r0 <= ARC_RADIUS_TOL:
        raise PathError(f"{where}: arc radius {r0 / scale:.6g} {state.unit} is zero")
    if abs(r0 - r1) > ARC_RADIUS_TOL:
        raise PathError(f"{where}: arc radius mismatch: start radius {r0 / scale:.6g} {state.unit} vs "
                        f"end radius {r1 / scale:.6g} {state.unit} (must agree within "
                        f"{ARC_RADIUS_TOL / scale:.6g} {state.unit})")
    phi = math.atan2(float(nrm @ np.cross(u0, u1)), float(u0 @ u1))
    sweep = (phi if ccw else -phi) % (2.0 * math.pi)
    if sweep < 1e-12:
        sweep = 2.0 * math.pi  # end == start: a full circle
    sweep = sweep if ccw else -sweep
    k = n_steps(max(r0, r1) * abs(sweep), ang, spacing, angle_spacing)
    t = np.arange(1, k + 1) / k
    pos = c + rotate(u0, nrm, sweep * t) * (1.0 + (r1 / r0 - 1.0) * t)[:, None]
    pos[-1] = p1
    return pos, t, c, nrm


def read_gcode(text: str, name: str = "<gcode>", *, orientation_rpy: ArrayLike | None = None,
               length_unit: str | None = None, spacing: float = 1e-3,
               angle_spacing: float = np.radians(0.5)) -> ToolPath:
    """Read a G-code program (the subset in the module docstring) as a discretised ToolPath (SI).

    Parameters
    ----------
    text : the program. name : file name used in error messages and as ``ToolPath.source``.
    orientation_rpy : (3,) [rad] fixed tool roll, pitch, yaw for the whole program (then A B C
        words are an error); None: orientation from A B C words [deg].
    length_unit : 'mm' | 'in', used when the program has no G20/G21 before its first move; when
        both are given they must agree.
    spacing [m], angle_spacing [rad] : largest step between samples (as for JSON segments).

    Raises PathError naming the file, the line (1-based) and the word.
    """
    check_spacing(spacing, angle_spacing)
    fixed = None
    if orientation_rpy is not None:
        fixed = np.asarray(orientation_rpy, dtype=float)
        if fixed.shape != (3,) or not np.all(np.isfinite(fixed)):
            raise PathError(f"argument orientation_rpy={orientation_rpy!r} must be 3 finite angles "
                            f"(roll, pitch, yaw) in rad")
    if length_unit is not None and length_unit not in GCODE_LENGTH_UNITS:
        raise PathError(f"argument length_unit={length_unit!r} is not allowed for G-code (allowed: mm, in)")
    st = _State(unit=None)
    if fixed is not None:
        st.rpy = fixed.copy()
    pieces: list = []
    for ln, raw in enumerate(text.splitlines(), 1):
        where = f"{name} line {ln}"
        try:
            line = _strip_comments(raw, where).strip()
            if not line or line == "%":
                continue
            if _block(where, line, st, fixed, length_unit, pieces, spacing, angle_spacing) == "end":
                break
        except PathError as e:
            if e.line is None and where in str(e):
                raise PathError(str(e), source=name, line=ln) from None
            raise
    if not pieces:
        raise PathError(f"{name}: no cutting move (G1, G2 or G3) in the program")
    return assemble(pieces, name)


def _block(where: str, line: str, st: _State, fixed: np.ndarray | None, length_unit: str | None, pieces: list[Piece],
           spacing: float, angle_spacing: float) -> str | None:
    """Interpret one block; appends (pos, rpy, R, feed) pieces; returns 'end' at M2/M30."""
    words: dict[str, float] = {}
    written: dict[str, str] = {}
    gcodes, mcodes = [], []
    for letter, value, word in _tokens(line, where):
        if letter == "G":
            gcodes.append((round(value, 3), word))
        elif letter == "M":
            mcodes.append((value, word))
        elif letter in "NST":
            continue
        elif letter in "XYZABCIJKRF":
            if letter in words:
                raise PathError(f"{where}, word '{word}': '{letter}' appears twice in the block")
            words[letter], written[letter] = value, word
        else:
            raise PathError(f"{where}, word '{word}': letter '{letter}' is not supported "
                            f"(supported: G M X Y Z A B C I J K R F, ignored: N S T)")
    for value, word in mcodes:
        if value in (2, 30):
            return "end"
        if value not in _IGNORED_M:
            raise PathError(f"{where}, word '{word}': not supported (M2/M30 end the program, "
                            f"M3..M9 are ignored; program stops M0/M1 cannot be part of a cut)")
    motion = None
    for value, word in gcodes:
        if value in (0, 1, 2, 3):
            if motion is not None:
                raise PathError(f"{where}, word '{word}': two motion codes in one block")
            motion = int(value)
        elif value in (17, 18, 19):
            st.plane = int(value)
        elif value in (20, 21):
            unit = "in" if value == 20 else "mm"
            st.unit = _pick_length_unit(unit, length_unit, where, word)
        elif value in (90, 91):
            st.absolute = value == 90
        elif value not in _NOOP_G:
            raise PathError(f"{where}, word '{word}': not supported (supported: {_ALLOWED})")
    axis_words = [k for k in "XYZABC" if k in words]
    if "F" in words:
        unit = _need_unit(st, length_unit, where, written["F"])
        if not words["F"] > 0:
            raise PathError(f"{where}, word '{written['F']}': feed must be > 0 ({unit}/min)")
        st.feed = words["F"] * GCODE_LENGTH_UNITS[unit] / 60.0
    if motion is not None:
        st.motion = motion
    if not axis_words:
        for letter in "IJKR":
            if letter in words:
                raise PathError(f"{where}, word '{written[letter]}': arc word without an end point "
                                f"(give X/Y/Z)")
        return None
    if st.motion is None:
        raise PathError(f"{where}, word '{written[axis_words[0]]}': axis word without a motion mode "
                        f"(G0, G1, G2 or G3 first)")
    if fixed is not None:
        for k in "ABC":
            if k in words:
                raise PathError(f"{where}, word '{written[k]}': the orientation is fixed by "
                                f"orientation_rpy; A B C words are not allowed then")
    if st.motion in (0, 1) and any(k in words for k in "IJKR"):
        k = next(k for k in "IJKR" if k in words)
        raise PathError(f"{where}, word '{written[k]}': arc word in a G{st.motion} move")
    unit = _need_unit(st, length_unit, where, written[axis_words[0]])
    scale = GCODE_LENGTH_UNITS[unit]
    p1, a1 = st.pos.copy(), st.rpy.copy()
    for i, k in enumerate("XYZ"):
        if k in words:
            p1[i] = words[k] * scale + (0.0 if st.absolute else st.pos[i])
    for i, k in enumerate("ABC"):
        if k in words:
            a1[i] = math.radians(words[k]) + (0.0 if st.absolute else st.rpy[i])
    for i, k in enumerate("XYZABC"):
        if k in words and not st.absolute and not np.isfinite((st.pos if i < 3 else st.rpy)[i % 3]):
            raise PathError(f"{where}, word '{written[k]}': incremental (G91) move from an unknown "
                            f"{k} (set it in absolute mode, G90, first)")
    if st.motion == 0:
        if st.cutting:
            raise PathError(f"{where}, word 'G0': rapid move after the cut has begun (a program is one "
                            f"continuous cut; G0 may only set the start point before the first G1/G2/G3)")
        st.pos, st.rpy = p1, a1
        return None
    if not st.cutting:
        unknown = [k for k, v in zip("XYZABC", np.concatenate([st.pos, st.rpy])) if not np.isfinite(v)]
        if unknown:
            raise PathError(f"{where}, word 'G{st.motion}': first cutting move from an unknown start "
                            f"({', '.join(unknown)} not set; give them in a G0 before the first cut, "
                            f"or pass orientation_rpy for a fixed orientation)")
    if st.feed is None:
        raise PathError(f"{where}, word 'G{st.motion}': cutting move without a feed (give F)")
    p0, a0 = st.pos, st.rpy
    R0, R1 = rpy_to_matrix(a0), rpy_to_matrix(a1)
    ang = float(relative_angles(R0, R1)[0])
    dist = float(np.linalg.norm(p1 - p0))
    if dist <= SAME_POSITION_TOL and ang <= SAME_ANGLE_TOL and st.motion == 1:
        st.pos, st.rpy = p1, a1
        return None  # no motion
    if not st.cutting:
        pieces.append((p0[None], a0[None], R0[None], np.array([st.feed])))
        st.cutting = True
    arc = None
    if st.motion == 1:
        k = n_steps(dist, ang, spacing, angle_spacing)
        t = np.arange(1, k + 1) / k
        pos = p0 + (p1 - p0) * t[:, None]
        pos[-1] = p1
    else:
        pos, t, c, nrm = _arc_points(where, st, words, p0, p1, st.motion == 3, spacing, angle_spacing, ang)
        arc = (c, nrm)
    rpy, rot = orient(a0, a1, R0, R1, t)
    pieces.append((pos, rpy, rot, np.full(len(t), st.feed), arc))
    st.pos, st.rpy = p1, rpy[-1]
    return None


def _need_unit(st: _State, length_unit: str | None, where: str, word: str) -> str:
    if st.unit is None:
        if length_unit is None:
            raise PathError(f"{where}, word '{word}': no length unit (put G21 for mm or G20 for inch "
                            f"before the first move, or pass length_unit='mm'|'in')")
        st.unit = length_unit
    return st.unit
