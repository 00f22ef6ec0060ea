"""Rendering a plan: trajectory CSV, metadata JSON and PNG plots (thesis Figs. 23-24 style).

Renderers: each returns the file's content (text or PNG bytes) or, for the large trajectory CSV,
writes it to the path or file it is given (:func:`write_trajectory_csv`); making the outputs
appear atomically, all or nothing, is the use-case layer's job (service.usecases,
service.writers). Units in files are SI; column names carry the unit.
"""
from __future__ import annotations

import io
import json
import math
from dataclasses import asdict
from collections.abc import Mapping
from enum import Enum
from pathlib import Path
from typing import IO, TYPE_CHECKING

import numpy as np

from dynamics import interrupt
from dynamics.description import RobotDescription
from dynamics.spatial import matrix_to_rpy
from dynamics.trajectory import SegmentKind, Trajectory
from planner.carriage_output import carriage_metadata
from planner.result import PlanResult
from planner.stages.timelaw import path_parameter

if TYPE_CHECKING:
    import polars as pl
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from planner.fidelity import PathDeviation


def joint_labels(result: PlanResult, robot: RobotDescription) -> list[str]:
    return [f"{j.name}_{'m' if j.type == 'prismatic' else 'rad'}" for j in robot.serial.joints] + \
        [f"leg{i + 1}_m" for i in range(6)]


def trajectory_column_list(result: PlanResult, robot: RobotDescription) -> tuple[list[str], list[np.ndarray]]:
    """Header and the columns (each of length K, SI units in the column names) of the trajectory CSV:

    t_s; segment (index into the metadata's segment_kinds: approach, path, relocation, retreat);
    s_m (path parameter on path samples, NaN elsewhere); the tool pose by forward kinematics
    x_m, y_m, z_m, roll_rad, pitch_rad, yaw_rad (fixed-axes roll-pitch-yaw) and tool_speed_m_s
    (|dp|/dt); feed_m_s (the feed limit on path samples, NaN elsewhere); every joint's position,
    velocity and acceleration (serial joints, then legs); index (the planned waypoint index
    interpolated in the path parameter, NaN off the path); each leg's stroke margin.
    """
    tr = result.timed()
    names = joint_labels(result, robot)
    sigma_wp = path_parameter(result.path, result.settings.angle_length)
    idx = np.full(len(tr.t), np.nan)
    on = np.isfinite(tr.s)
    idx[on] = np.interp(tr.s[on], sigma_wp, result.index)
    leg = robot.stewart.leg
    L = tr.q[:, -6:]
    margin = np.minimum(L - leg.length_min, leg.length_max - L)
    tool = result.tool
    speed = result.tool_speed()
    feed = np.where(on, result.feed, np.nan)  # the feed limit (the requested feed)
    rates = [n.replace("_m", "_m_s").replace("_rad", "_rad_s") for n in names]
    accels = [n.replace("_m", "_m_s2").replace("_rad", "_rad_s2") for n in names]
    header = (["t_s", "segment", "s_m", "x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad", "tool_speed_m_s",
               "feed_m_s"] + names + rates + accels + ["index"] + [f"leg{i + 1}_margin_m" for i in range(6)])
    blocks = [tr.t, tr.segment, tr.s, tool.positions, matrix_to_rpy(tool.rotations), speed, feed,
              tr.q, tr.qd, tr.qdd, idx, margin]
    if result.compensation is not None:  # plan --compensate: the offset of each sample (path minus command)
        from dynamics.trajectory_io import COMPENSATION_COLUMNS
        from planner.compensation import sample_offsets
        header += list(COMPENSATION_COLUMNS)
        blocks.append(sample_offsets(result.compensation, sigma_wp, tr.s))
    columns = [c for b in blocks for c in (np.asarray(b, dtype=float).T if np.ndim(b) == 2 else [b])]
    return header, columns


def trajectory_columns(result: PlanResult, robot: RobotDescription) -> tuple[list[str], np.ndarray]:
    """Header and (K, C) array of the trajectory CSV (the columns of :func:`trajectory_column_list`)."""
    header, columns = trajectory_column_list(result, robot)
    return header, np.column_stack(columns)


# Decimals each trajectory-CSV column is rounded to, by the unit its name ends with (x_m, l1_m_s,
# a4_rad_s2, t_s): the rounding step is 10**-d, the round-trip error at most half a step.
CSV_DECIMALS = {
    "m": 10,  # positions, lengths, strokes, path parameter: 1e-10 m
    "rad": 10,  # angles: 1e-10 rad
    "s": 9,  # time: 1 ns (the control period is 2 ms)
    "m_s": 12, "rad_s": 12,  # velocities: 1e-12; 10 significant digits at 0.01 m/s (limits 0.02-0.09)
    "m_s2": 12, "rad_s2": 12,  # accelerations: 1e-12; 10 significant digits at 0.01 m/s2 (limits 0.1-0.17)
}
INDEX_DIGITS = 10  # significant digits of the index column's largest value (its unit depends on the index)
# The joint position columns are written finely enough that a controller which differentiates the
# positions three times at the sample period sees the rounding as at most this fraction of the
# joint's jerk limit (joint_position_decimals).
JERK_ROUNDING_FRACTION = 1e-3
EXACT_LIMIT = 2.0**52  # |x| 10**d at or above this: x round(x, d) cannot be formed exactly; x is written unrounded


def joint_position_decimals(names: list[str], jerk_max: np.ndarray, dt: float,
                            fraction: float = JERK_ROUNDING_FRACTION) -> dict[str, int]:
    """Decimals of each joint position column (``names``: l1_m .. leg6_m) so that rounding adds at
    most ``fraction`` of the joint's jerk limit ``jerk_max`` [m/s^3 or rad/s^3] to the third
    differences at the sample period ``dt`` [s].

    Rounding to a step q = 10**-d errs by at most q/2 per sample; a third difference
    e[k+3] - 3 e[k+2] + 3 e[k+1] - e[k] of such errors is at most (1 + 3 + 3 + 1) q/2 = 4 q, a jerk
    error of 4 q / dt^3. So d = ceil(log10(4 / (fraction * j_max * dt^3))): 12 decimals for the IWR's
    legs (1 m/s^3) and a4 (30 deg/s^3) at 2 ms, where 10 decimals gave up to 50 m/s^3 (5000 %).
    """
    jerk = np.asarray(jerk_max, float)
    return {n: int(math.ceil(math.log10(4.0 / (fraction * j * dt**3)))) for n, j in zip(names, jerk)}


def csv_decimals(header: list[str], data: np.ndarray | list[np.ndarray],
                 overrides: Mapping[str, int] | None = None) -> list[int | None]:
    """Decimals each trajectory-CSV column is written with (None: the integer ``segment`` column);
    ``data`` is the (K, C) array or the list of C columns.

    A column named ``<quantity>_<unit>`` takes :data:`CSV_DECIMALS` [unit] (m, rad: 10; s: 9;
    m/s, rad/s, m/s^2, rad/s^2: 12). The ``index`` column, whose unit depends on the stiffness
    index, is rounded to :data:`INDEX_DIGITS` significant digits of its largest magnitude (e.g.
    4 decimals for a least eigenvalue of 9.6e5 N/m; never fewer than 0 decimals). A value x is
    written as round(x, d) in the shortest decimal that reads back as that double, so the file
    holds at most d decimals and |read - x| <= 0.5 * 10**-d plus one unit in the last place of x
    (tests/test_trajectory_csv.py). The 17-digit noise of the arithmetic is not written.
    ``overrides`` (column name -> decimals) replaces the unit's rule: the joint positions take
    :func:`joint_position_decimals` (12 at 2 ms for the IWR).
    """
    out: list[int | None] = []
    for name, col in zip(header, data.T if isinstance(data, np.ndarray) else data):
        if overrides is not None and name in overrides:
            out.append(int(overrides[name]))
        elif name == "segment":
            out.append(None)
        elif name == "index":
            finite = np.abs(col[np.isfinite(col)])
            top = float(finite.max()) if finite.size else 0.0
            out.append(max(0, INDEX_DIGITS - 1 - (int(np.floor(np.log10(top))) if top > 0 else 0)))
        else:
            unit = next((u for u in sorted(CSV_DECIMALS, key=len, reverse=True) if name.endswith("_" + u)), None)
            if unit is None:
                raise ValueError(f"trajectory CSV column {name!r} has no unit suffix ({', '.join(CSV_DECIMALS)})")
            out.append(CSV_DECIMALS[unit])
    return out


def trajectory_frame(result: PlanResult, robot: RobotDescription) -> pl.DataFrame:
    """The trajectory CSV's table (see :func:`trajectory_columns`) as a polars DataFrame, each
    column rounded to its :func:`csv_decimals` (``segment`` as integers; -0.0 written as 0.0)."""
    import polars as pl  # imported only where a CSV is written (~0.15 s)

    header, columns = trajectory_column_list(result, robot)
    decimals = csv_decimals(header, columns, position_decimals(result, robot))
    frame: dict[str, np.ndarray] = {}
    for name, col, d in zip(header, columns, decimals):
        if d is None:
            frame[name] = np.asarray(col).astype(np.int64)
            continue
        finite = np.abs(col[np.isfinite(col)])
        if finite.size and float(finite.max()) * 10.0**d >= EXACT_LIMIT:  # finer than a double: as it is
            frame[name] = np.asarray(col, dtype=float) + 0.0
        else:  # np.round(x, d), one contiguous column at a time; + 0.0 turns -0.0 into 0.0
            scale = 10.0 ** d
            r = np.multiply(col, scale)
            np.rint(r, out=r)
            np.divide(r, scale, out=r)
            r += 0.0
            frame[name] = r
    return pl.DataFrame(frame)


def position_decimals(result: PlanResult, robot: RobotDescription) -> dict[str, int]:
    """The joint position columns' decimals for this plan's period and the robot's jerk limits
    (:func:`joint_position_decimals`)."""
    return joint_position_decimals(joint_labels(result, robot), robot.motion_limits()[2], result.settings.dt)


def write_trajectory_csv(result: PlanResult, robot: RobotDescription, target: str | Path | IO[bytes]) -> None:
    """Write the trajectory CSV (header line, then one row per sample; NaN where a column does not
    apply; see :func:`trajectory_columns` and :func:`csv_decimals`) to a path or binary file."""
    # check_extension=False: polars refuses an uncompressed file named *.gz; any --out name is plain CSV here
    trajectory_frame(result, robot).write_csv(target, check_extension=False)


def trajectory_csv_text(result: PlanResult, robot: RobotDescription) -> str:
    """The trajectory CSV as text, byte for byte what :func:`write_trajectory_csv` writes."""
    buf = io.BytesIO()
    write_trajectory_csv(result, robot, buf)
    return buf.getvalue().decode()


def metadata(result: PlanResult, robot: RobotDescription) -> dict:
    """Everything needed to reproduce and audit the plan."""

    def pose(r):
        if r is None:
            return None
        return {"success": bool(r.success), "message": str(r.message), "q_si": r.q.tolist(), "index": r.index,
                "legs_m": r.legs.tolist(), "method": r.method.value, "nit": r.nit, "nfev": r.nfev}

    tr = result.timed()
    st = asdict(result.settings)
    return {
        "stiffplan": result.versions.get("stiffplan"),
        "success": result.success,
        "status": result.status.value,
        "message": result.message,
        "robot": result.robot,
        "robot_description": robot.provenance,
        "joint_names": robot.joint_names,
        "locked_joints": list(result.settings.locked),  # held at their anchor value along the cut
        "settings": st,
        "seed": result.seed,
        "package_versions": result.versions,
        "path": {"source": result.path.source, "waypoints": result.path.n,
                 "length_m": float(result.path.s[-1])},
        "anchor_waypoint": result.anchor_index,
        "anchor_de": pose(result.anchor_de),
        "anchor_nlp": pose(result.anchor_nlp),
        "index": {"name": result.settings.index, "min": result.index_min, "mean": result.index_mean,
                  "resolved_min": float(np.min(result.index_resolved)) if result.index_resolved is not None else None,
                  "fixed_anchor_min": _nanmin(result.index_fixed)},
        "smoothing": None if result.smoothing is None else {
            "success": result.smoothing.success, "message": result.smoothing.message,
            "max_loss": result.smoothing.max_loss, "roughness_before": result.smoothing.roughness_before,
            "roughness_after": result.smoothing.roughness_after, "n_qp": result.smoothing.n_qp},
        "timing": None if result.timing is None else {
            "success": result.timing.success, "message": result.timing.message,
            "path_duration_s": _path_duration(tr) if tr is not None else result.timing.duration,
            "n_tries": result.timing.n_tries},
        "path_fidelity": fidelity_metadata(result.fidelity),
        "duration_s": None if tr is None else float(tr.duration),
        "segment_durations_s": None if tr is None else [float(d) for d in tr.segment_durations],
        "segment_kinds": None if tr is None else [k.value for k in tr.segment_kinds],
        "dt_s": result.settings.dt,
        "nfev": result.nfev, "nit": result.nit, "n_fallback": result.n_fallback,
        "plan_time_s": result.plan_time_s, "stage_times_s": asdict(result.stage_times),
        "unreachable": [{"waypoint": u.waypoint, "reason": u.reason} for u in result.unreachable],
        "carriage": carriage_metadata(result),  # pieces and relocations (planner.carriage_output)
        # deflection compensation (planner.compensation): the model and the offsets; None without it
        "compensation": None if result.compensation is None else result.compensation.to_dict(),
        "global_search_waypoints": [] if result.sweep is None else list(result.sweep.jumps),
        "waypoints": [{"k": k, "method": w.method.value, "status": w.status, "nit": w.nit, "index": w.index}
                      for k, w in enumerate(result.waypoint_status)],
    }


def _path_duration(tr) -> float:
    """[s] the path segments' total duration (the cut, without approach, relocations, retreat)."""
    from dynamics.trajectory import SegmentKind
    return float(sum(d for d, k in zip(tr.segment_durations, tr.segment_kinds) if k is SegmentKind.PATH))


def fidelity_metadata(fid: PathDeviation | None) -> dict | None:
    """The JSON of a planner.fidelity.PathDeviation: the largest distance of a sampled tool position
    from the path [m] and where, the largest orientation deviation [rad], the tolerance, the corner
    stops and the refinements."""
    if fid is None:
        return None
    return {"success": fid.success, "message": fid.message, "tolerance_m": fid.tolerance,
            "max_deviation_m": fid.max_position, "max_orientation_deviation_rad": fid.max_orientation,
            "worst_sample": fid.worst_sample, "worst_interval": [fid.worst_interval, fid.worst_interval + 1],
            "corner_stops": list(fid.corners), "n_refinements": fid.n_refinements, "n_samples": fid.n_samples}


def _nanmin(a):
    if a is None or not np.any(np.isfinite(a)):
        return None
    return float(np.nanmin(a))


def metadata_json_text(result: PlanResult, robot: RobotDescription, extra: Mapping | None = None) -> str:
    """The metadata JSON document (see :func:`metadata`), with the keys of ``extra`` added (what
    the caller knows beyond the plan, e.g. the robot's default locks)."""
    doc = metadata(result, robot)
    doc.update(extra or {})
    return json.dumps(doc, indent=1, default=_json_default)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, Enum):
        return o.value
    return str(o)


PLOT_POINTS = 4000  # samples drawn per curve at most


def render_plots(result: PlanResult, robot: RobotDescription) -> dict[str, bytes]:
    """PNG plots (name -> bytes): index along the path (Fig. 23), joint trajectories (Fig. 24),
    leg lengths against their strokes, joint speeds against their limits."""

    from stiffness.indices import get_index
    index = get_index(result.settings.index)
    files: dict[str, bytes] = {}
    s_mm = result.path.s * 1e3
    s_anchor = s_mm[result.anchor_index]
    limit_style = dict(color="0.25", lw=1.0)  # limits in grey/black, never a joint's colour
    outside = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)

    fig, ax = _subplots(figsize=(9.5, 4.5))
    ax.plot(s_mm, result.index_resolved, "-", lw=1, label="stiffest per waypoint (NLP)")
    ax.plot(s_mm, result.index, "-", lw=2, label="planned (after smoothing QP)")
    ax.plot(s_mm, result.index_fixed, "--", lw=1, label="redundant joints frozen\nat the anchor (baseline)")
    ax.axvline(s_anchor, ls=":", label=f"anchor (waypoint {result.anchor_index})", **limit_style)
    ax.set_xlabel("tool path length [mm]")
    ax.set_ylabel(f"index {index.name} [{index.unit}]")
    ax.set_title(f"Stiffness index along the path (cf. thesis Fig. 23): {index.display_name}", fontsize=10)
    ax.legend(**outside)
    ax.grid(alpha=0.3)
    files["index_along_path"] = figure_png(fig)

    tr = result.timed()
    k = max(1, len(tr.t) // PLOT_POINTS)  # every k-th sample: legible, and fast to draw
    t, q, qd = tr.t[::k], tr.q[::k], tr.qd[::k]
    fig, axs = _subplots(3, 1, figsize=(10, 8), sharex=True)
    for i, j in enumerate(robot.serial.joints):
        if j.type == "prismatic":
            axs[0].plot(t, q[:, i] * 1e3, label=f"{j.name} [mm]")
        else:
            axs[1].plot(t, np.degrees(q[:, i]), label=f"{j.name} [deg]")
    for i in range(6):
        axs[2].plot(t, q[:, robot.n_serial + i] * 1e3, label=f"leg {i + 1}")
    axs[0].set_ylabel("prismatic [mm]")
    axs[1].set_ylabel("revolute [deg]")
    axs[2].set_ylabel("leg length [mm]")
    kinds = ", ".join(k.value for k in tr.segment_kinds)
    axs[2].set_xlabel(f"time [s] ({kinds}; the path shaded)")
    for a in axs:
        _shade_path(a, tr)
        a.legend(**outside)
        a.grid(alpha=0.3)
    axs[0].set_title("Joint trajectories (cf. thesis Fig. 24)")
    files["joint_trajectories"] = figure_png(fig)

    fig, ax = _subplots(figsize=(9.5, 4.5))
    leg = robot.stewart.leg
    for i in range(6):
        ax.plot(s_mm, result.legs[:, i] * 1e3, label=f"leg {i + 1}")
    margin = robot.stewart.stroke_margin
    ax.axhline(leg.length_min * 1e3, ls="-", label="stroke ends", **limit_style)
    ax.axhline(leg.length_max * 1e3, ls="-", **limit_style)
    ax.axhline((leg.length_min + margin) * 1e3, ls=":", label="planning margin", **limit_style)
    ax.axhline((leg.length_max - margin) * 1e3, ls=":", **limit_style)
    ax.axvline(s_anchor, ls="-.", lw=0.8, color="0.5", label="anchor")
    ax.set_xlabel("tool path length [mm]")
    ax.set_ylabel("leg length [mm]")
    ax.set_title("Leg lengths along the path against their strokes")
    ax.legend(**outside)
    ax.grid(alpha=0.3)
    files["leg_lengths"] = figure_png(fig)

    fig, ax = _subplots(figsize=(10, 4.5))
    vmax = robot.motion_limits()[0]
    labels = robot.joint_names + [f"leg {i + 1}" for i in range(6)]
    for i in range(len(vmax)):
        ax.plot(t, np.abs(qd[:, i]) / vmax[i] * 100, lw=1, label=labels[i])
    ax.axhline(100, ls="--", label="limit", **limit_style)
    ax.set_xlabel(f"time [s] ({kinds}; the path shaded)")
    ax.set_ylabel("|joint speed| / limit [%]")
    ax.set_title("Joint speeds against their limits (100 % = limit)")
    _shade_path(ax, tr)
    ax.legend(**outside)
    ax.grid(alpha=0.3)
    files["joint_speeds"] = figure_png(fig)
    return files


def _shade_path(ax: Axes, tr: Trajectory) -> None:
    """Shade each path piece of the time axis (label once: 'path')."""
    on = tr.is_kind(SegmentKind.PATH)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    for n, (a, b) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(tr.t[a], tr.t[b - 1], color="0.85", alpha=0.5, lw=0, label="path" if n == 0 else None)


def figure_png(fig: Figure) -> bytes:
    """The figure as PNG bytes; a cancelled job (dynamics.interrupt.cancellable) stops before and
    after the slow part (layout and rasterising, 0.2-1 s a figure)."""
    interrupt.check()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    interrupt.check()
    return buf.getvalue()


def _subplots(*args, figsize: tuple[float, float], **kw):
    """A figure and its axes made without pyplot: no backend is chosen and no figure registered
    process-wide (savefig renders PNG with matplotlib's Agg canvas)."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*args, **kw)
