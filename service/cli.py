"""The ``stiffplan`` command line (typer + rich).

Units at this edge: lengths in m, angles in degrees (each --help says so); inside, SI.
A user's mistake (bad flag value, bad robot or path file, unreachable pose) prints one clear
message and exits with status 2; no traceback.
"""
from __future__ import annotations

if __name__ == "__main__":  # ``python -m service.cli``: start at the entry point, which imports this
    from service.entry import main as _entry  # module under its signal handlers (before numpy, typer, rich)
    _entry()

import json
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.text import Text

from dynamics.errors import InputError
from service.cli_base import QUIET_HELP, VERBOSE_HELP, JsonCommand, err, floats, run

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Stiffness-maximum trajectory planning for redundant hybrid robots (IWR).")
out = Console(width=150)



def _version(value: bool) -> None:
    if value:
        from dynamics.versions import package_versions
        v = package_versions()
        print(f"stiffplan {v.get('stiffplan')} (numpy {v.get('numpy')}, scipy {v.get('scipy')}, casadi "
              f"{v.get('casadi')}, pinocchio {v.get('pin') or v.get('pinocchio')}, toppra {v.get('toppra')}, "
              f"ruckig {v.get('ruckig')})")
        raise typer.Exit()


@app.callback()
def _group(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                        help="Print the version and those of the core packages, then exit.")) -> None:
    """stiffplan: plan joint trajectories that keep a redundant hybrid robot as stiff as it can be."""
    from dynamics.cache_dir import unusable_reason
    reason = unusable_reason()
    if reason is not None:
        err.print(Text("warning: ", style="bold yellow") + Text(reason))


def _cache_disabled() -> str:
    """Why the compiled-function cache is off (cache build / info)."""
    from dynamics.cache_dir import unusable_reason
    return unusable_reason() or "the cache is disabled (STIFFPLAN_CACHE_DIR=off)"


def _state_values(text: str | None, flag: str, rb) -> list[float] | None:
    if text is None:
        return None
    names = rb.full_joint_names
    units = ["m" if j.type == "prismatic" else "deg" for j in rb.serial.joints] + ["m"] * 6
    return floats(text, flag, len(names), names, units)


@app.command(cls=JsonCommand)
def stiffness(
    joints: str = typer.Option(..., "--joints", help="Serial joints l1,l2,a3,a4: prismatic in m, revolute in deg "
                               "(e.g. 1.749,0.356,28.8,-77.1)."),
    pose: str = typer.Option(..., "--pose", help="Tool pose x,y,z,roll,pitch,yaw: position in m, angles in deg "
                             "(roll-pitch-yaw about the fixed global axes), e.g. 1.5,1.0,0,150,0,-150."),
    robot: str = typer.Option("iwr", "--robot", help="Robot description: built-in name or TOML file."),
    load: float = typer.Option(5000.0, "--load", help="Tool load along the tool axis for the deflection, in N."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object (SI units) instead of tables."),
    verbose: bool = typer.Option(False, "--verbose", help=VERBOSE_HELP),
    quiet: bool = typer.Option(False, "--quiet", help=QUIET_HELP),
) -> None:
    """Print the 6x6 system-wide stiffness at the TCP, its eigenvalues, the indices and the legs."""

    def go():
        from dynamics.spatial import rpy_to_matrix
        from stiffness.report import stiffness_report
        from service.usecases import resolve_robot
        rb = resolve_robot(robot)
        names = rb.joint_names
        units = ["m" if j.type == "prismatic" else "deg" for j in rb.serial.joints]
        qv = floats(joints, "--joints", rb.n_serial, names, units)
        q = np.array([v if j.type == "prismatic" else np.radians(v) for v, j in zip(qv, rb.serial.joints)])
        pv = np.array(floats(pose, "--pose", 6, ["x", "y", "z", "roll", "pitch", "yaw"], ["m"] * 3 + ["deg"] * 3))
        if not 0 < load < 1e9:
            raise InputError(f"--load: {load} must be a positive force in N (below 1e9)", field="--load")
        rep = stiffness_report(rb, q, pv[:3], rpy_to_matrix(np.radians(pv[3:])), tool_load=load)
        if as_json:
            print(json.dumps(rep.to_dict()))
            return
        _print_report(rep, rb)

    run(go, verbose, as_json, quiet)


def _print_report(rep, rb):
    from rich.table import Table  # here: the plan command never draws a table
    t = Table(title=f"K at the TCP, global axes ({rep.robot}) [N/m | N/rad | N m/rad]")
    for c in ["dx", "dy", "dz", "rx", "ry", "rz"]:
        t.add_column(c, justify="right")
    for row in rep.K:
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


def _is_given(ctx: typer.Context, name: str) -> bool:
    """Whether the user gave the parameter ``name`` (on the command line or by its variable)."""
    source = ctx.get_parameter_source(name)  # typer's own click: compare the enum by name
    return source is not None and source.name not in ("DEFAULT", "DEFAULT_MAP")


def _given(ctx: typer.Context, options: dict) -> dict:
    """The plan options the user gave (the rest take PlanOptions' defaults, the same as the
    flags'), so that service.usecases.check_combination sees what was asked for."""
    return {k: v for k, v in options.items() if _is_given(ctx, k)}


@app.command(cls=JsonCommand)
def plan(
    ctx: typer.Context,
    path_file: Path = typer.Argument(..., help="Tool path: CSV or JSON waypoints, or JSON line/arc segments "
                                     "(units in the header/file, or by --length-unit/--angle-unit)."),
    robot: str = typer.Option("iwr", "--robot", help="Robot description: built-in name or TOML file."),
    index: str = typer.Option("min-eig", "--index", help="Stiffness index: min-eig (thesis Eq. 57, mixed units), "
                              "translational (N/m) or deflection (N/m along --load on the tool axis)."),
    spacing: float = typer.Option(1.0, "--spacing", help="Waypoint spacing in mm."),
    angle_spacing: float = typer.Option(0.5, "--angle-spacing", help="Waypoint orientation spacing in deg."),
    out_csv: Path = typer.Option(Path("out/trajectory.csv"), "--out", help="Trajectory CSV (SI units); a JSON "
                                 "file with the metadata is written beside it (.json)."),
    plots: Path | None = typer.Option(None, "--plots", help="Directory for the PNG plots."),
    report: Path | None = typer.Option(None, "--report", help="Write the plan's HTML report (the summary, the "
                                       "index along the path, joint and leg plots, the limit check, the "
                                       "validation) to this file, as the service's /report page."),
    ros2: Path | None = typer.Option(None, "--ros2", help="Also write the trajectory as a ROS 2 "
                                     "trajectory_msgs/msg/JointTrajectory YAML document (every sample; the "
                                     "machine's joints as the CSV's columns, the URDF's platform joints for "
                                     "visualisation)."),
    seed: int = typer.Option(0, "--seed", help="Seed of every random step (differential evolution), 0..2^32-1."),
    feed: float | None = typer.Option(None, "--feed", help="Tool feed in mm/s (default: the path file's)."),
    load: float = typer.Option(5000.0, "--load", help="Tool load in N along the tool axis (deflection index)."),
    length_unit: str | None = typer.Option(None, "--length-unit", help="Path file length unit: m or mm."),
    angle_unit: str | None = typer.Option(None, "--angle-unit", help="Path file angle unit: deg or rad."),
    smoothing: bool = typer.Option(True, "--smoothing/--no-smoothing", help="Smooth the redundant joints (QP)."),
    max_loss: float = typer.Option(1.0, "--max-loss", help="Largest index loss the smoothing may trade, in %."),
    period: float = typer.Option(2.0, "--period", help="Control period of the sampled trajectory, in ms."),
    path_tolerance: float = typer.Option(0.01, "--path-tolerance", help="Largest distance in mm of the timed tool "
                                         "(forward kinematics of every sample) from the path: the tool stops at "
                                         "sharp corners, waypoints are added where the joint interpolation would "
                                         "leave it, and a plan still beyond it fails (exit 2)."),
    anchor: int | None = typer.Option(None, "--anchor", help="Waypoint index of the global search "
                                         "(default: the middle one)."),
    anchor_restarts: int = typer.Option(1, "--anchor-restarts", help="Independent global searches at the anchor "
                                        "(seeds --seed, --seed + 1, ...); the stiffest wins. The thesis runs one; "
                                        "more guard against a poor basin at the cost of ~0.05 s each."),
    start: str | None = typer.Option(None, "--start", help="Start joint state for the approach move: serial "
                                        "joints (prismatic m, revolute deg) then the six leg lengths in m; "
                                        "default: the robot's home."),
    end: str | None = typer.Option(None, "--end", help="End joint state after the retreat move (as --start)."),
    lock: list[str] | None = typer.Option(None, "--lock", help="Also lock this joint along a cut (repeatable), "
                                             "besides the robot's default: the carriage l1, as the thesis runs "
                                             "the machine."),
    unlock: list[str] | None = typer.Option(None, "--unlock", help="Do not lock this joint (repeatable): "
                                               "--unlock l1 moves the carriage continuously along the cut. A "
                                               "joint given to both --lock and --unlock is refused."),
    approach: bool = typer.Option(True, "--approach/--no-approach", help="Add the jerk-limited moves from the "
                                  "start state (--start, default home) to the path and from the path to the end "
                                  "state (--end, default home)."),
    orientation: str | None = typer.Option(None, "--orientation", help="Fixed tool orientation roll,pitch,yaw "
                                              "in deg for a G-code path without A B C words."),
    force: bool = typer.Option(False, "--force", help="Plan even when the size guard (waypoints, output size) "
                               "says the job is very large."),
    validate: bool = typer.Option(False, "--validate", help="Simulate the planned trajectory in the closed-loop "
                                  "hydraulic simulation and add the report (JSON and plots) to the outputs."),
    controller: str = typer.Option("phase-lag", "--controller", help="Controller of the validation "
                                   "(see stiffplan simulate --help)."),
    disturbance: str = typer.Option("none", "--disturbance", help="Tool load of the validation: none or milling "
                                    "(publication I's cutter)."),
    compensate: str | None = typer.Option(None, "--compensate", help="Command each tool pose offset by the "
                                          "predicted quasi-static deflection of the feet and serial joints: "
                                          "'milling' (the mean cutting force of publication I's cutter) or "
                                          "'wrench:FX,FY,FZ,MX,MY,MZ' (a constant tool load in N and N m, global "
                                          "axes, force at the TCP)."),
    dwell: float | None = typer.Option(None, "--dwell", help="Seconds the tool stands still at the first path "
                                       "pose at the end of the approach move, the legs settling before the cut "
                                       "(default 1 with --compensate, else 0)."),
    cut_ramp: float | None = typer.Option(None, "--cut-ramp", help="Seconds the tool takes at least to reach "
                                          "its feed at the path's start and to stop at its end (the path's jerk "
                                          "limited to 4 feed / S^2; default 1.5 with --compensate, else 0: the "
                                          "joints' limits alone)."),
    integrator: str = typer.Option("trapezoid", "--integrator", help="Integrator of the validation: trapezoid "
                                   "(default) or cvodes (the reference; see stiffplan simulate --help)."),
    substeps: int | None = typer.Option(None, "--substeps", help="Integration steps (trapezoid) or pressure "
                                        "samples (cvodes) per control period of the validation (default 16)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Check the inputs and print the waypoints, the estimated "
                                 "planning time and the output size; plan nothing, write nothing."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary instead of text."),
    verbose: bool = typer.Option(False, "--verbose", help=VERBOSE_HELP),
    quiet: bool = typer.Option(False, "--quiet", help=QUIET_HELP),
) -> None:
    """Plan the stiffest joint trajectory for a tool path and time it within the actuators' limits.

    The trajectory (SI units, sampled at --period) has an approach move from the start state, the
    timed path (the carriage l1 locked along it unless --unlock l1; a path too long for one
    carriage position is cut into pieces with the carriage relocated between them while the tool
    stands still) and a retreat move to the end state. Every sample is checked against the joint
    ranges, the leg strokes, the velocity, acceleration and jerk limits and the feed before
    anything is written; the files appear together or not at all."""

    def go():
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
        from service.usecases import (PathInput, PlanRequest, output_paths, parse_plan_options, plan_job,
                                      resolve_robot, write_plan_outputs)
        from service.writers import check_directory_target, check_targets
        rb = resolve_robot(robot)
        options = parse_plan_options(_given(ctx, dict(
            index=index, spacing=spacing, angle_spacing=angle_spacing, seed=seed, feed=feed, load=load,
            smoothing=smoothing, max_loss=max_loss, period=period, path_tolerance=path_tolerance, anchor=anchor,
            anchor_restarts=anchor_restarts,
            length_unit=length_unit,
            angle_unit=angle_unit, start=_state_values(start, "--start", rb), end=_state_values(end, "--end", rb),
            lock=lock or None, unlock=unlock or None, approach=approach, force=force, validate=validate,
            controller=controller, disturbance=disturbance, compensate=compensate, integrator=integrator,
            substeps=substeps, dwell=dwell, cut_ramp=cut_ramp,
            orientation=None if orientation is None else floats(orientation, "--orientation", 3,
                                                                 ["roll", "pitch", "yaw"], ["deg"] * 3))))
        from stiffness.indices import get_index
        if _is_given(ctx, "load") and not get_index(options.index, "--index").uses_load:
            err.print(Text("warning: ", style="bold yellow") + Text(
                f"--load {options.load:g} N does not change the {options.index} index (only deflection uses it)"))
        if dry_run:
            inert = [flag for flag, name in (("--out", "out_csv"), ("--plots", "plots"), ("--report", "report"),
                                             ("--ros2", "ros2"), ("--validate", "validate")) if _is_given(ctx, name)]
            if inert:
                err.print(Text("warning: ", style="bold yellow") + Text(
                    f"{', '.join(inert)}: no effect with --dry-run (it plans, simulates and writes nothing)"))
            from service.usecases import dry_run as estimate
            est = estimate(PlanRequest(robot=rb, path=PathInput.from_file(path_file), options=options))
            if as_json:
                print(json.dumps(est.model_dump()))
            else:
                out.print(Text(est.text()))
            return
        csv_path, meta_path = output_paths(out_csv)
        targets = {"--out": csv_path, "--out (metadata)": meta_path}
        if report is not None:
            targets["--report"] = report
        if ros2 is not None:
            targets["--ros2"] = ros2
        check_targets(targets, inputs=[path_file])
        if plots is not None:
            check_directory_target("--plots", plots)
        request = PlanRequest(robot=rb, path=PathInput.from_file(path_file), options=options)
        # no bar off a terminal: rich then prints only a blank line when it stops
        with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f} %"),
                      TimeElapsedColumn(), console=err, transient=True,
                      disable=as_json or not err.is_terminal) as bar:
            task = bar.add_task("planning", total=1.0)
            art = plan_job(request, progress=lambda stage, f: bar.update(task, description=stage, completed=f))
            written = write_plan_outputs(art, csv_path, plots, report=report, ros2=ros2)
        if as_json:
            summary = art.summary.model_dump()
            summary.update(trajectory_csv=str(csv_path), metadata_json=str(meta_path))
            print(json.dumps(summary))
            return art
        _print_plan(art, rb, path_file, written, plots)
        return art

    art = run(go, verbose, as_json, quiet)
    rep = getattr(art, "validation", None)
    if rep is not None and not rep.passed:  # a plan that fails its validation is not a success
        from service.errors import EXIT_VALIDATION
        raise typer.Exit(EXIT_VALIDATION)


def _print_plan(art, rb, path_file, written, plots) -> None:
    from dynamics.trajectory import SegmentKind
    from stiffness.indices import get_index
    res = art.result
    idx = get_index(res.settings.index)
    a = res.q[res.anchor_index]
    jq = ", ".join(f"{j.name} = {a[k]:.4f} m" if j.type == "prismatic" else f"{j.name} = {np.degrees(a[k]):.3f} deg"
                   for k, j in enumerate(rb.serial.joints))
    say = lambda *parts: out.print(Text.assemble(*parts))  # noqa: E731 - plain text: brackets are kept
    say(("planned ", "bold green"), f"{res.path.n} waypoints of {path_file} in {res.plan_time_s:.2f} s")
    say(f"anchor (waypoint {res.anchor_index}): {jq}")
    say(f"locked along the cut: {', '.join(art.summary.locked_joints) or 'none'} "
        f"({rb.name} locks {', '.join(art.summary.default_locked_joints) or 'no joint'} by default)")
    say(f"index {idx.name}: min {res.index_min:.6g}, mean {res.index_mean:.6g} [{idx.unit}] ({idx.display_name})")
    if idx.name == "deflection":
        load = res.settings.tool_load
        say(f"  = deflection under {load:g} N along the tool axis: max {load / res.index_min * 1e6:.2f} um, "
            f"mean {float(np.mean(load / res.index)) * 1e6:.2f} um")
    if res.smoothing is not None:
        say(f"smoothing: {res.smoothing.message}; largest index loss {res.smoothing.max_loss * 100:.3f} %, "
            f"roughness {res.smoothing.roughness_before:.3g} -> {res.smoothing.roughness_after:.3g}")
    tr = res.trajectory
    parts = ", ".join(f"{k.value} {d:.2f} s" for k, d in zip(tr.segment_kinds, tr.segment_durations))
    say(f"trajectory: {tr.duration:.2f} s ({parts}) at {res.settings.dt * 1e3:g} ms; DE fallbacks: {res.n_fallback}")
    feed = res.feed
    on = tr.is_kind(SegmentKind.PATH)
    if on.any():
        reached = float(np.max(res.tool_speed()[on]))
        if reached < 0.98 * feed:
            say(("note: ", "bold yellow"), f"the tool reaches {reached * 1e3:.3g} mm/s, "
                f"{reached / feed * 100:.0f} % of the feed {feed * 1e3:g} mm/s: the joint speed, acceleration "
                "or jerk limits bind")
    comp = res.compensation
    if comp is not None:
        say(f"deflection compensation ({comp.spec.label()}): offsets max {comp.offset_max_um:.2f} um, mean "
            f"{comp.offset_mean_um:.2f} um, max {comp.offset_max_urad:.2f} urad; {comp.message}")
    if res.verification is not None:
        say(f"limit check: {res.verification.message}")
    if res.fidelity is not None:
        fid = res.fidelity
        refined = f", {fid.n_refinements} refinement(s) of the waypoints" if fid.n_refinements else ""
        say(f"path: {fid.message}{refined}")
    rep = art.validation
    if rep is not None:
        verdict = ("PASSED", "bold green") if rep.passed else ("FAILED", "bold red")
        say("closed-loop validation ", verdict, f" ({rep.controller}, disturbance {rep.disturbance}): max leg error "
            f"{rep.max_leg_error_m * 1e3:.4f} mm, max tool error {rep.max_tool_error_m * 1e3:.4f} mm (on the path "
            f"{rep.max_tool_error_path_m * 1e3:.4f} mm, path tolerance "
            f"{rep.tolerance_path_m * 1e3:g} mm), valve saturation {rep.valve_saturation_fraction * 100:.2f} %, "
            f"pressures {rep.p_min_pa / 1e5:.1f}..{rep.p_max_pa / 1e5:.1f} bar, {rep.real_time_factor:.1f}x real time")
        ig = rep.sim.settings.to_dict() if rep.sim.settings is not None else {}
        say("  integration: " + ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in ig.items()))
        for w in rep.warnings:
            say(("  warning: ", "yellow"), w)
        if not rep.passed:
            say(("validation ", "bold red"), rep.message,
                " (the files are written with the failed report for inspection; exit status 3)")
    n_png = sum(1 for p in written if p.suffix == ".png")
    say("wrote " + ", ".join(str(p) for p in written if p.suffix != ".png")
        + (f", {n_png} plots in {plots}" if n_png else ""))


cache_app = typer.Typer(no_args_is_help=True, help="The on-disk cache of compiled model functions "
                        "($STIFFPLAN_CACHE_DIR, default ~/.cache/stiffplan/casadi; 'off' disables it). Commands "
                        "use the libraries found there and never compile; 'cache build' compiles.")
app.add_typer(cache_app, name="cache")


@cache_app.command("build")
def cache_build(
    robot: str = typer.Option("iwr", "--robot", help="Robot description: built-in name or TOML file."),
    index: str = typer.Option("min-eig", "--index", help="Stiffness index whose NLP to compile."),
    jobs: int = typer.Option(1, "--jobs", help="gcc processes at once (each takes 1.3-1.5 GB on the IWR's NLP)."),
    only_model: bool = typer.Option(False, "--only-model", help="Compile only the symbolic model's evaluators "
                                    "(stiffness, legs, leg Jacobian, singularity: seconds), not the planner's "
                                    "NLPs (minutes for the IWR)."),
    verbose: bool = typer.Option(False, "--verbose", help="Log cache hits and misses."),
    quiet: bool = typer.Option(False, "--quiet", help=QUIET_HELP),
) -> None:
    """Compile the robot's model functions that the cache lacks and wait (1-3 minutes of gcc for
    the IWR's NLP), with a progress bar; then prune the cache to its size cap (2 GiB, least
    recently used first)."""

    def go():
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
        from dynamics.cache_dir import default_directory
        from service.cache_build import build_functions
        from service.usecases import resolve_robot
        if default_directory() is None:
            raise InputError(_cache_disabled(), field="STIFFPLAN_CACHE_DIR")
        rb = resolve_robot(robot)
        with Progress(TextColumn("compiling {task.description}"), BarColumn(), MofNCompleteColumn(),
                      TimeElapsedColumn(), console=err, transient=True) as bar:
            task = bar.add_task("model functions", total=None)
            result = build_functions(rb, index=index, only_model=only_model, jobs=jobs,
                                     progress=lambda done, total, name: bar.update(task, total=total, completed=done,
                                                                                   description=name))
        out.print(Text(result.message))

    run(go, verbose, quiet=quiet)


@cache_app.command("info")
def cache_info() -> None:
    """Show the cache directory, what it holds and its size cap."""
    from dynamics.cache_dir import default_directory
    from dynamics.function_source import CACHE_CAP_BYTES, libraries
    d = default_directory()
    if d is None:
        out.print(Text(_cache_disabled()))
        return
    libs = libraries(d)
    size = sum(p.stat().st_size for p in libs)
    out.print(Text(f"{d}: {len(libs)} compiled function(s), {size / 1e6:.1f} MB "
                   f"(cap {CACHE_CAP_BYTES / 1024 ** 3:g} GiB, least recently used removed first)"))
    for p in libs:
        out.print(Text(f"  {p.name}"))


@cache_app.command("clear")
def cache_clear() -> None:
    """Delete every compiled function of the cache."""
    from dynamics.cache_dir import default_directory
    from dynamics.function_source import libraries
    d = default_directory()
    n = 0
    for p in libraries(d) if d is not None else []:
        p.unlink(missing_ok=True)
        n += 1
    out.print(Text(f"removed {n} compiled function(s)"))


def _register_commands() -> None:
    """Commands that live in their own modules (each defines ``register(app)``)."""
    from service import (cli_axis, cli_export, cli_identify, cli_map, cli_robot, cli_service, cli_simulate,
                         cli_tune, cli_validate)
    cli_axis.register(app)
    cli_export.register(app)
    cli_map.register(app)
    cli_robot.register(app)
    cli_simulate.register(app)
    cli_tune.register(app)
    cli_service.register(app)
    cli_validate.register(app)
    cli_identify.register(app)


_register_commands()
