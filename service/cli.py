"""The ``stiffplan`` command line (typer + rich).

Units at this edge: lengths in m, angles in degrees (each --help says so); inside, SI.
A user's mistake (bad flag value, bad robot or path file, unreachable pose) prints one clear
message and exits with status 2; no traceback.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Stiffness-maximum trajectory planning for redundant hybrid robots (IWR).")
err = Console(stderr=True, soft_wrap=True)
out = Console(width=150)

from service.cli_service import register as _reg_srv  # noqa: E402
_reg_srv(app)


@app.callback()
def _group():
    """stiffplan: plan joint trajectories that keep a redundant hybrid robot as stiff as it can be."""


class UserError(Exception):
    """A mistake in the user's input; reported without a traceback."""


def _floats(text: str, flag: str, n: int, names: list[str], units: list[str]) -> np.ndarray:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != n:
        raise UserError(f"{flag}: expected {n} comma-separated values ({', '.join(f'{a} [{u}]' for a, u in zip(names, units))}), "
                        f"got {len(parts)}: {text!r}")
    vals = []
    for name, unit, p in zip(names, units, parts):
        try:
            v = float(p)
        except ValueError:
            raise UserError(f"{flag}: {name} = {p!r} is not a number (expected {unit})") from None
        if not np.isfinite(v):
            raise UserError(f"{flag}: {name} = {p!r} must be finite (expected {unit})")
        vals.append(v)
    return np.array(vals)


def _joint_state(text: Optional[str], flag: str, rb) -> Optional[tuple]:
    """Full joint state from the command line (serial: m / deg, legs: m) -> SI tuple, checked."""
    if text is None:
        return None
    names = rb.joint_names + [f"leg{i + 1}" for i in range(6)]
    units = ["m" if j.type == "prismatic" else "deg" for j in rb.serial.joints] + ["m"] * 6
    v = _floats(text, flag, len(names), names, units)
    q = [x if u == "m" else float(np.radians(x)) for x, u in zip(v, units)]
    for k, j in enumerate(rb.serial.joints):
        if not j.lower - 1e-12 <= q[k] <= j.upper + 1e-12:
            lo, hi = (j.lower, j.upper) if j.type == "prismatic" else (np.degrees(j.lower), np.degrees(j.upper))
            raise UserError(f"{flag}: {j.name} = {v[k]:g} {units[k]} outside [{lo:g}, {hi:g}] {units[k]}")
    leg = rb.stewart.leg
    for i in range(6):
        x = q[rb.n_serial + i]
        if not leg.length_min <= x <= leg.length_max:
            raise UserError(f"{flag}: leg{i + 1} = {x:g} m outside its stroke [{leg.length_min:g}, {leg.length_max:g}] m")
    return tuple(q)


def _load_robot(robot: str):
    from dynamics.description import load_robot
    return load_robot(robot)


def _user_errors():
    from dynamics.description import RobotDescriptionError
    from dynamics.hybrid import UnreachableError
    from planner.paths import PathError
    return (UserError, RobotDescriptionError, UnreachableError, PathError)


def _run(fn):
    try:
        return fn()
    except _user_errors() as e:
        err.print(f"[bold red]error:[/] {e}", highlight=False)
        raise typer.Exit(2)
    except OSError as e:  # unreadable input or unwritable output: the user's file system
        err.print(f"[bold red]error:[/] {e.filename or ''}: {e.strerror or e}", highlight=False)
        raise typer.Exit(2)


@app.command()
def stiffness(
    joints: str = typer.Option(..., "--joints", help="Serial joints l1,l2,a3,a4: prismatic in m, revolute in deg "
                               "(e.g. 1.749,0.356,28.8,-77.1)."),
    pose: str = typer.Option(..., "--pose", help="Tool pose x,y,z,roll,pitch,yaw: position in m, angles in deg "
                             "(roll-pitch-yaw about the fixed global axes), e.g. 1.5,1.0,0,150,0,-150."),
    robot: str = typer.Option("iwr", "--robot", help="Robot description: built-in name or TOML file."),
    load: float = typer.Option(5000.0, "--load", help="Tool load along the tool axis for the deflection, in N."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object (SI units) instead of tables."),
):
    """Print the 6x6 system-wide stiffness at the TCP, its eigenvalues, the indices and the legs."""

    def go():
        from dynamics.spatial import rpy_to_matrix
        from stiffness.report import stiffness_report
        rb = _load_robot(robot)
        names = rb.joint_names
        units = ["m" if j.type == "prismatic" else "deg" for j in rb.serial.joints]
        qv = _floats(joints, "--joints", rb.n_serial, names, units)
        q = np.array([v if j.type == "prismatic" else np.radians(v) for v, j in zip(qv, rb.serial.joints)])
        pv = _floats(pose, "--pose", 6, ["x", "y", "z", "roll", "pitch", "yaw"], ["m"] * 3 + ["deg"] * 3)
        if not load > 0:
            raise UserError(f"--load: {load} must be a positive force in N")
        rep = stiffness_report(rb, q, pv[:3], rpy_to_matrix(np.radians(pv[3:])), tool_load=load)
        if as_json:
            print(json.dumps(rep.to_dict()))
            return
        _print_report(rep, rb)

    _run(go)


def _print_report(rep, rb):
    t = Table(title=f"K at the TCP, global axes ({rep.robot}) [N/m | N/rad | N m/rad]")
    for c in ["dx", "dy", "dz", "rx", "ry", "rz"]:
        t.add_column(c, justify="right")
    for row, name in zip(rep.K, ["fx", "fy", "fz", "mx", "my", "mz"]):
        t.add_row(*[f"{v:.4e}" for v in row])
    out.print(t)
    out.print("eigenvalues: " + ", ".join(f"{v:.4e}" for v in rep.eigenvalues))
    out.print(f"index min-eig (thesis Eq. 57): {rep.index_min_eig:.6e}")
    out.print(f"index translational (Schur complement): {rep.index_translational:.6e} N/m")
    out.print(f"deflection under {rep.tool_load_n:g} N along the tool axis: {rep.deflection_m * 1e6:.3f} um")
    lt = Table(title="legs")
    lt.add_column("leg")
    lt.add_column("length [m]", justify="right")
    lt.add_column("stroke margin [mm]", justify="right")
    lt.add_column("k_hy [N/m]", justify="right")
    for i in range(6):
        lt.add_row(str(i + 1), f"{rep.legs[i]:.5f}", f"{rep.stroke_margin[i] * 1e3:.2f}", f"{rep.k_hy[i]:.4e}")
    out.print(lt)


@app.command()
def plan(
    path_file: Path = typer.Argument(..., exists=True, dir_okay=False, readable=True, help="Tool path: CSV or JSON waypoints, or JSON line/arc segments "
                                     "(units in the header/file, or by --length-unit/--angle-unit)."),
    robot: str = typer.Option("iwr", "--robot", help="Robot description: built-in name or TOML file."),
    index: str = typer.Option("min-eig", "--index", help="Stiffness index: min-eig (thesis Eq. 57), "
                              "translational (N/m) or deflection (under --load along the tool axis)."),
    spacing: float = typer.Option(1.0, "--spacing", help="Waypoint spacing in mm."),
    angle_spacing: float = typer.Option(0.5, "--angle-spacing", help="Waypoint orientation spacing in deg."),
    out_csv: Path = typer.Option(Path("out/trajectory.csv"), "--out", help="Trajectory CSV (SI units); a JSON "
                                 "file with the metadata is written beside it (.json)."),
    plots: Optional[Path] = typer.Option(None, "--plots", help="Directory for the PNG plots."),
    seed: int = typer.Option(0, "--seed", help="Seed of every random step (differential evolution)."),
    feed: Optional[float] = typer.Option(None, "--feed", help="Tool feed in mm/s (default: the path file's)."),
    load: float = typer.Option(5000.0, "--load", help="Tool load in N for the deflection index."),
    length_unit: Optional[str] = typer.Option(None, "--length-unit", help="Path file length unit: m or mm."),
    angle_unit: Optional[str] = typer.Option(None, "--angle-unit", help="Path file angle unit: deg or rad."),
    smoothing: bool = typer.Option(True, "--smoothing/--no-smoothing", help="Smooth the redundant joints (QP)."),
    max_loss: float = typer.Option(1.0, "--max-loss", help="Largest index loss the smoothing may trade, in %."),
    period: float = typer.Option(2.0, "--period", help="Control period of the sampled trajectory, in ms."),
    anchor: Optional[int] = typer.Option(None, "--anchor", help="Waypoint index of the global search "
                                         "(default: the middle one)."),
    start: Optional[str] = typer.Option(None, "--start", help="Start joint state for the approach move: serial "
                                        "joints (prismatic m, revolute deg) then the six leg lengths in m; "
                                        "default: the robot's home."),
    end: Optional[str] = typer.Option(None, "--end", help="End joint state after the retreat move (as --start)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary instead of text."),
):
    """Plan the stiffest joint trajectory for a tool path and time it within the actuators' limits."""

    def go():
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
        from planner.output import write_metadata_json, write_plots, write_trajectory_csv
        from planner.paths import discretise, load_path
        from planner.plan import PlanSettings, plan_path
        from stiffness.indices import INDEX_NAMES
        if index not in INDEX_NAMES:
            raise UserError(f"--index: {index!r} is not an index; allowed: {', '.join(INDEX_NAMES)}")
        for flag, v in (("--spacing", spacing), ("--angle-spacing", angle_spacing), ("--load", load)):
            if not v > 0:
                raise UserError(f"{flag}: {v} must be positive")
        if not 0 <= max_loss < 100:
            raise UserError(f"--max-loss: {max_loss} must be in [0, 100) %")
        if not 0.1 <= period <= 100:
            raise UserError(f"--period: {period} ms outside [0.1, 100] ms")
        if feed is not None and not feed > 0:
            raise UserError(f"--feed: {feed} must be a positive speed in mm/s")
        rb = _load_robot(robot)
        path = load_path(path_file, length_unit=length_unit, angle_unit=angle_unit,
                         spacing=spacing * 1e-3, angle_spacing=np.radians(angle_spacing))
        settings = PlanSettings(index=index, tool_load=load, spacing=spacing * 1e-3,
                                angle_spacing=float(np.radians(angle_spacing)), seed=seed,
                                feed=None if feed is None else feed * 1e-3, smoothing=smoothing,
                                start=_joint_state(start, "--start", rb), end=_joint_state(end, "--end", rb),
                                smoothing_loss=max_loss / 100.0, dt=period * 1e-3, anchor=anchor)
        wp = discretise(path, settings.spacing, settings.angle_spacing)
        if anchor is not None and not 0 <= anchor < wp.n:
            raise UserError(f"--anchor: {anchor} is not a waypoint index; the path has waypoints 0..{wp.n - 1} "
                            f"at {spacing:g} mm spacing")
        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TimeElapsedColumn(), console=err, transient=True) as bar:
            task = bar.add_task("planning", total=1)

            def progress(stage, done, total):
                bar.update(task, description=stage, completed=done, total=total)

            res = plan_path(wp, rb, settings, progress=progress, discretised=True)
        if not res.success:
            lines = [f"waypoint {k}: {why}" for k, why in res.unreachable] or [res.message]
            raise UserError("planning failed, nothing written:\n  " + "\n  ".join(lines))
        json_path = out_csv.with_suffix(".json")
        write_trajectory_csv(res, rb, out_csv)
        write_metadata_json(res, rb, json_path)
        pngs = write_plots(res, rb, plots) if plots is not None else []
        summary = {"waypoints": res.path.n, "anchor_joints": res.q[res.anchor_index].tolist(),
                   "index_min": res.index_min, "index_mean": res.index_mean,
                   "duration_s": float(res.trajectory.duration), "plan_time_s": res.plan_time_s,
                   "success": res.success, "trajectory_csv": str(out_csv), "metadata_json": str(json_path)}
        if as_json:
            print(json.dumps(summary))
            return
        a = res.q[res.anchor_index]
        jq = ", ".join(f"{j.name} = {a[k]:.4f} m" if j.type == "prismatic" else f"{j.name} = {np.degrees(a[k]):.3f} deg"
                       for k, j in enumerate(rb.serial.joints))
        out.print(f"[bold green]planned[/] {res.path.n} waypoints of {path_file} in {res.plan_time_s:.2f} s")
        out.print(f"anchor (waypoint {res.anchor_index}): {jq}")
        fin = res.index_fixed[np.isfinite(res.index_fixed)]
        frozen = f"min {fin.min():.6g} where reachable ({fin.size}/{res.path.n})" if fin.size else "unreachable"
        out.print(f"index {index}: min {res.index_min:.6g}, mean {res.index_mean:.6g} "
                  f"(joints frozen at the anchor: {frozen})")
        if res.smoothing is not None:
            out.print(f"smoothing: {res.smoothing.message}; largest index loss {res.smoothing.max_loss * 100:.3f} %, "
                      f"roughness {res.smoothing.roughness_before:.3g} -> {res.smoothing.roughness_after:.3g}")
        d = res.trajectory.segment_durations
        out.print(f"trajectory: {res.trajectory.duration:.2f} s (approach {d[0]:.2f} s, path {d[1]:.2f} s, "
                  f"retreat {d[2]:.2f} s) at {settings.dt * 1e3:g} ms; DE fallbacks: {res.n_fallback}")
        out.print(f"wrote {out_csv}, {json_path}" + (f", {len(pngs)} plots in {plots}" if pngs else ""))

    _run(go)


def main():  # console-script entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
