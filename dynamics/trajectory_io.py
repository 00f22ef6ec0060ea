"""Read a trajectory CSV (as ``stiffplan plan`` writes it, planner/output.py) into a
dynamics.trajectory.Trajectory.

Format: optional comment lines starting with '#', then a header, then one row per sample.
Required columns: ``t_s`` and the position of every joint of the robot's full joint vector,
named ``<joint>_m`` (prismatic, legs) or ``<joint>_rad`` (revolute). Optional: ``segment``
(int), ``s_m`` (path parameter, NaN off the path), velocities ``<joint>_m_s`` / ``<joint>_rad_s``
(else finite differences of the positions), the planned tool pose ``x_m, y_m, z_m, roll_rad,
pitch_rad, yaw_rad`` (read by :func:`read_trajectory_file`: what the validation measures the tool
error against). Extra columns are ignored. Accelerations are the
finite differences of the velocities. Segment kinds are read from the planner's comment
("segment 0 approach, 1 path, 2 retreat"); without it a segment whose s is NaN throughout is an
approach (before the first path segment) or a retreat (after), the others are path segments.
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynamics.errors import InputError, num
from dynamics.trajectory import SegmentKind, ToolPoseSamples, Trajectory

TOOL_COLUMNS = ("x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad")


# The deflection compensation's offset of each sample (planner.compensation: the path pose minus the
# commanded pose; position [m], rotation vector [rad], global axes), written by ``plan --compensate``:
# the intended tool pose of a sample is its commanded pose (FK) plus this offset.
COMPENSATION_COLUMNS = ("comp_offset_x_m", "comp_offset_y_m", "comp_offset_z_m", "comp_offset_rx_rad",
                        "comp_offset_ry_rad", "comp_offset_rz_rad")


class TrajectoryFileError(InputError):
    """A trajectory file that cannot be read; the message names the file, line and column."""


def _kinds_from_comment(comments: list[str]) -> dict[int, SegmentKind]:
    out = {}
    for c in comments:
        for number, kind in re.findall(r"(\d+)\s+(approach|path|relocation|retreat)", c):
            out[int(number)] = SegmentKind(kind)
    return out


@dataclass(frozen=True, eq=False)
class TrajectoryFile:
    """A trajectory file as read: the trajectory; the planned tool poses of its x..yaw columns
    (None without them, or where a value is missing); whether velocity columns were given (then
    ``trajectory.qd`` is theirs); ``lines``: the file line of each sample; the file name."""

    trajectory: Trajectory
    tool: ToolPoseSamples | None
    velocity_columns: bool
    lines: tuple[int, ...]
    source: str

    def line_of(self, sample: int) -> int:
        return self.lines[min(max(int(sample), 0), len(self.lines) - 1)]


def read_trajectory_csv(path: str | Path, joint_names: list[str], joint_types: list[str]) -> Trajectory:
    """Read ``path``; ``joint_names``/``joint_types`` ("prismatic"/"revolute") of the full joint
    vector (serial joints then leg1..leg6, whose type is prismatic). Raises TrajectoryFileError."""
    return read_trajectory_file(path, joint_names, joint_types).trajectory


def _fast_table(data: list[str], width: int) -> np.ndarray | None:
    """The data lines as a (rows, width) array when every one is a plain row of ``width`` numbers
    (no blank or comment lines, no quoting, no empty cells), parsed by numpy's loadtxt in one call
    (about 3x faster than a csv row at a time on the 65,713 samples of the example); None
    otherwise, so that the line-by-line reader names the line at fault."""
    if not data or any(not ln or ln[0] == "#" or '"' in ln for ln in data):
        return None
    try:
        A = np.loadtxt(data, delimiter=",", dtype=float, comments=None, ndmin=2)
    except ValueError:
        return None
    return A if A.shape == (len(data), width) else None


def read_trajectory_file(path: str | Path, joint_names: list[str], joint_types: list[str]) -> TrajectoryFile:
    """As :func:`read_trajectory_csv`, with the file's planned tool poses and what it held."""
    path = Path(path)
    src = str(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise TrajectoryFileError(f"{src}: no such trajectory file", source=src) from None
    except (OSError, UnicodeDecodeError) as e:
        raise TrajectoryFileError(f"{src}: cannot read the trajectory file: {e}", source=src) from None
    lines = text.splitlines()
    comments, k = [], 0
    while k < len(lines) and (lines[k].lstrip().startswith("#") or not lines[k].strip()):
        comments.append(lines[k])
        k += 1
    if k >= len(lines):
        raise TrajectoryFileError(f"{src}: no header line (expected a CSV header starting with t_s)", source=src)
    header_line = k + 1
    header = [h.strip() for h in next(csv.reader([lines[k]]))]
    col = {h: i for i, h in enumerate(header)}
    if "t_s" not in col:
        raise TrajectoryFileError(f"{src}, line {header_line}: no column 't_s' in the header "
                                  f"(columns: {', '.join(header[:8])}...)", source=src, line=header_line, field="t_s")
    pos_cols, vel_cols = [], []
    for name, jt in zip(joint_names, joint_types):
        unit = "m" if jt == "prismatic" else "rad"
        c = f"{name}_{unit}"
        if c not in col:
            raise TrajectoryFileError(f"{src}, line {header_line}: missing column '{c}' (the position of joint "
                                      f"'{name}'; needed: {', '.join(f'{n}_m/_rad' for n in joint_names)})",
                                      source=src, line=header_line, field=c)
        pos_cols.append(col[c])
        vel_cols.append(col.get(f"{name}_{unit}_s"))
    table = _fast_table(lines[k + 1:], len(header))
    rows: list[list[float]] = []
    row_lines: list[int] = []
    if table is not None:  # every data line a plain row of numbers: parsed at once
        row_lines = list(range(header_line + 1, header_line + 1 + len(table)))
    for j, line in enumerate(lines[k + 1:] if table is None else [], start=header_line + 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        row_lines.append(j)
        cells = next(csv.reader([line]))
        if len(cells) < len(header):
            raise TrajectoryFileError(f"{src}, line {j}: {len(cells)} values, the header has {len(header)}",
                                      source=src, line=j)
        try:
            rows.append([float(c) if c.strip() not in ("", "nan", "NaN") else math.nan for c in cells[:len(header)]])
        except ValueError:
            bad = next(c for c in cells if not _is_float(c))
            raise TrajectoryFileError(f"{src}, line {j}: value {bad!r} is not a number", source=src, line=j) from None
    n_rows = len(rows) if table is None else len(table)
    if n_rows < 2:
        raise TrajectoryFileError(f"{src}: needs at least 2 samples, found {n_rows}", source=src)
    A = np.asarray(rows, float) if table is None else table
    t = A[:, col["t_s"]]
    dts = np.diff(t)
    if not np.all(np.isfinite(t)) or np.any(dts <= 0):
        j = int(np.argmax(~(dts > 0))) if np.any(~(dts > 0)) else 0
        raise TrajectoryFileError(f"{src}, line {header_line + 2 + j}: times must increase "
                                  f"(t = {num(t[j + 1])} s after {num(t[j])} s)",
                                  source=src, line=header_line + 2 + j, field="t_s")
    dt = float(np.median(dts))
    if np.max(np.abs(dts - dt)) > 1e-6 * max(dt, 1e-9) + 1e-9:
        j = int(np.argmax(np.abs(dts - dt)))
        raise TrajectoryFileError(f"{src}, line {header_line + 2 + j}: samples must be uniform in time "
                                  f"(step {dts[j]:.6g} s, expected {dt:.6g} s)", source=src,
                                  line=header_line + 2 + j, field="t_s")
    q = A[:, pos_cols]
    bad = ~np.all(np.isfinite(q), axis=1)
    if bad.any():
        j = int(np.argmax(bad))
        raise TrajectoryFileError(f"{src}, line {header_line + 1 + j}: a joint position is not finite",
                                  source=src, line=header_line + 1 + j)
    has_vel = all(v is not None for v in vel_cols)
    if has_vel:
        qd = A[:, [int(v) for v in vel_cols if v is not None]]
        qd = np.where(np.isfinite(qd), qd, np.gradient(q, dt, axis=0))
    else:
        qd = np.gradient(q, dt, axis=0)
    tool = None
    if all(c in col for c in TOOL_COLUMNS):
        X = A[:, [col[c] for c in TOOL_COLUMNS]]
        if np.all(np.isfinite(X)):
            from dynamics.spatial import rpy_to_matrix
            tool = ToolPoseSamples(positions=X[:, :3].copy(), rotations=rpy_to_matrix(X[:, 3:]))
    qdd = np.gradient(qd, dt, axis=0)
    seg = A[:, col["segment"]].astype(int) if "segment" in col else np.zeros(len(t), int)
    s = A[:, col["s_m"]] if "s_m" in col else np.full(len(t), np.nan)
    n_seg = int(seg.max()) + 1
    kinds = _kinds_from_comment(comments)
    first_path = None
    seg_kinds = []
    for i in range(n_seg):
        if i in kinds:
            seg_kinds.append(kinds[i])
            continue
        on = np.isfinite(s[seg == i])
        if on.any():
            seg_kinds.append(SegmentKind.PATH)
            first_path = i if first_path is None else first_path
        else:
            seg_kinds.append(SegmentKind.APPROACH if first_path is None else SegmentKind.RETREAT)
    sd = np.where(np.isfinite(s), np.gradient(np.nan_to_num(s), dt), np.nan)
    sdd = np.where(np.isfinite(s), np.gradient(np.nan_to_num(sd), dt), np.nan)
    durations = np.array([np.sum(seg == i) * dt for i in range(n_seg)])
    traj = Trajectory(dt=dt, duration=float(t[-1] - t[0]), t=t - t[0], q=q, qd=qd, qdd=qdd, segment=seg, s=s,
                      sd=sd, sdd=sdd, segment_durations=durations, segment_kinds=tuple(seg_kinds),
                      joint_names=tuple(joint_names))
    return TrajectoryFile(trajectory=traj, tool=tool, velocity_columns=has_vel, lines=tuple(row_lines),
                          source=src)


def read_compensation_offsets(path: str | Path) -> np.ndarray | None:
    """(K, 6) the :data:`COMPENSATION_COLUMNS` of a trajectory CSV (one row per sample, as
    :func:`read_trajectory_csv` reads it, which must have accepted the file), or None when the file
    has none of them; a file with only some of them is refused (TrajectoryFileError)."""
    src = str(path)
    lines = [ln for ln in Path(path).read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    header = [h.strip() for h in next(csv.reader([lines[0]]))]
    have = [c for c in COMPENSATION_COLUMNS if c in header]
    if not have:
        return None
    if len(have) != len(COMPENSATION_COLUMNS):
        missing = [c for c in COMPENSATION_COLUMNS if c not in header]
        raise TrajectoryFileError(f"{src}: compensation columns incomplete, missing {', '.join(missing)}",
                                  source=src, field=missing[0])
    idx = [header.index(c) for c in COMPENSATION_COLUMNS]
    rows = [next(csv.reader([ln])) for ln in lines[1:]]
    out = np.array([[float(r[i]) if r[i].strip() not in ("", "nan", "NaN") else 0.0 for i in idx] for r in rows])
    if not np.all(np.isfinite(out)):
        raise TrajectoryFileError(f"{src}: a compensation offset is not finite", source=src)
    return out


def _is_float(c: str) -> bool:
    try:
        float(c)
        return True
    except ValueError:
        return False
