"""``stiffplan simulate``: closed-loop hydraulic simulation of a planned trajectory (issue 8, item 8).

Registered on the main typer app by ``register(app)``. A user's mistake prints one message and
exits with status 2 without a traceback and without writing anything.
"""
from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console

err = Console(stderr=True, soft_wrap=True)
out = Console(width=150)


def register(app: typer.Typer) -> None:
    """Add the ``simulate`` command to ``app``."""

    from service.cli_base import JsonCommand

    @app.command(cls=JsonCommand)
    def simulate(
        trajectory: Path = typer.Argument(..., metavar="TRAJ.csv",
                                          help="Trajectory CSV as written by 'stiffplan plan' (SI units)."),
        robot: str = typer.Option("iwr", "--robot", help="Robot description: built-in name or TOML file."),
        controller: str = typer.Option("phase-lag", "--controller",
                                       help="Leg controller: p, phase-lag, acc-fb, decoupled, model-based, pd; "
                                            "append '+ff' for the tool-force feedforward (e.g. phase-lag+ff); "
                                            "p, phase-lag and acc-fb take '+nn' (before '+ff') for the seal "
                                            "friction identified by the thesis's ch. 4 network in the load "
                                            "feedforward (e.g. phase-lag+nn, phase-lag+nn+ff)."),
        disturbance: str = typer.Option("none", "--disturbance",
                                        help="Tool load: milling (publication I's cutter, 51 Hz) or none."),
        integrator: str = typer.Option("trapezoid", "--integrator",
                                       help="trapezoid: the fixed-step implicit trapezoid (default, within 5 % of "
                                            "cvodes); cvodes: SUNDIALS CVODES at reltol 1e-8, abstol 1e-10, the "
                                            "reference (about 10x slower)."),
        substeps: int | None = typer.Option(None, "--substeps", help="trapezoid: steps per 2 ms control period "
                                            "(default 16); cvodes: pressure samples per period for the cavitation "
                                            "check (default 16)."),
        out_csv: Path | None = typer.Option(None, "--out", help="Write the simulated samples to this CSV."),
        plots: Path | None = typer.Option(None, "--plots", help="Directory for the PNG plots."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object (SI units) instead of text."),
    ):
        """Simulate a planned trajectory in closed loop (six valve-controlled legs on the platform) and
        report tracking, tool error, valve saturation, pressures and flow, pass or fail."""
        from service.cli_base import run  # the one error -> message, exit status (and --json object) map
        passed = run(lambda: _go(trajectory, robot, controller, disturbance, out_csv, plots, as_json, integrator,
                                  substeps), as_json=as_json)
        if not passed:  # the report (and files) are out; the status says the validation failed
            from service.errors import EXIT_VALIDATION
            raise typer.Exit(EXIT_VALIDATION)


def _go(trajectory, robot, controller, disturbance, out_csv, plots, as_json, integrator="trapezoid", substeps=None):
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from dynamics.description import load_robot
    from planner.validate import (ValidationSettings, render_validation_plots, sim_csv_text,
                                  validate_trajectory_file, validation_json_text)
    from service.usecases import output_paths
    from service.writers import check_directory_target, check_targets, write_all
    from planner.validate import check_simulation_options
    from dynamics.simulate import sim_settings
    check_simulation_options(controller, disturbance, prefix="--")
    sim = sim_settings(integrator, substeps)
    if out_csv is not None:
        csv_path, json_path = output_paths(out_csv)
        check_targets({"--out": csv_path, "--out (report)": json_path}, inputs=[trajectory])
    if plots is not None:
        check_directory_target("--plots", plots)
    rb = load_robot(robot)
    settings = ValidationSettings(controller=controller, disturbance=disturbance, sim=sim)
    with Progress(TextColumn("simulating"), BarColumn(), TextColumn("{task.percentage:>3.0f} %"),
                  TimeElapsedColumn(), console=err, transient=True,
                  disable=as_json or not err.is_terminal) as bar:  # off a terminal rich prints only a blank line
        task = bar.add_task("sim", total=None)  # the simulation reports its total

        def progress(done, total):
            bar.update(task, completed=done, total=total)

        rep = validate_trajectory_file(rb, trajectory, settings, progress=progress)
    files: dict[Path, bytes] = {}  # every output together or none (service.writers)
    if out_csv is not None:
        files[csv_path] = sim_csv_text(rep).encode()
        files[json_path] = validation_json_text(rep).encode()
    if plots is not None:
        files.update({plots / f"{name}.png": png for name, png in render_validation_plots(rep).items()})
    written = [str(p) for p in write_all(files)] if files else []
    if as_json:
        d = rep.to_dict()
        keys = ["max_leg_error_m", "max_tool_error_m", "valve_saturation_fraction", "p_min_pa", "p_max_pa",
                "passed", "real_time_factor"]
        obj = {k: d[k] for k in keys}
        obj.update({k: d[k] for k in d if k not in keys and k != "max_leg_error_per_leg_m"})
        obj["written"] = written
        print(json.dumps(obj, default=float))
        return rep.passed
    out.print(f"[bold]{'[green]PASSED' if rep.passed else '[red]FAILED'}[/]", highlight=False)
    for f in rep.failures:
        out.print(f"  at t = {f.time_s:.3f} s: {f.kind}: {f.message}", highlight=False, markup=False)
    out.print(f"input check: {rep.input_check}", highlight=False, markup=False)
    out.print(f"tool error against {rep.tool_reference}", highlight=False, markup=False)
    if rep.max_servo_error is not None and len(rep.max_servo_error):
        out.print("serial servo axes, max following error: " + ", ".join(
            f"{nm} {v * 1e3:.4f} {'mm' if j.type == 'prismatic' else 'mrad'}"
            for nm, v, j in zip(rep.serial_names, rep.max_servo_error, rb.serial.joints)), highlight=False)
    if rep.compensation is not None:
        c = rep.compensation
        out.print(f"compensation: {c.model}, tool offsets max {c.max_offset_m * 1e3:.4f} mm, mean "
                  f"{c.mean_offset_m * 1e3:.4f} mm", highlight=False, markup=False)
    out.print(f"controller {rep.controller}, disturbance {rep.disturbance}; simulated "
              f"{rep.t[-1] - rep.t[0]:.2f} s in {rep.wall_time_s:.2f} s (real-time factor {rep.real_time_factor:.1f})")
    out.print("max leg error per leg \\[mm]: " + ", ".join(f"{v * 1e3:.4f}" for v in rep.max_leg_error_per_leg_m))
    out.print(f"max tool error: {rep.max_tool_error_m * 1e3:.4f} mm "
              f"(on the path {rep.max_tool_error_path_m * 1e3:.4f} mm, "
              f"tolerance {rep.tolerance_path_m * 1e3:g} mm; off the path {rep.max_tool_error_move_m * 1e3:.4f} mm, "
              f"tolerance {rep.tolerance_move_m * 1e3:g} mm); "
              f"orientation {rep.max_tool_orientation_error_rad * 1e3:.4f} mrad")
    out.print(f"valve saturation {rep.valve_saturation_fraction * 100:.2f} % of the time; chamber pressures "
              f"{rep.p_min_pa / 1e5:.1f} .. {rep.p_max_pa / 1e5:.1f} bar" + (" (CAVITATION)" if rep.cavitation else ""))
    ig = rep.sim.settings.to_dict() if rep.sim.settings is not None else {}
    out.print("integration: " + ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in ig.items()))
    for w in rep.warnings:
        out.print(f"[yellow]warning:[/] {w}", highlight=False)
    out.print(f"supply flow peak {rep.peak_flow_m3_s * 6e4:.2f} l/min against a pump of {rep.pump_flow_m3_s * 6e4:.1f} "
              f"l/min (over it {rep.flow_over_pump_fraction * 100:.2f} % of the time)")
    if written:
        out.print("wrote " + ", ".join(written))
    return rep.passed
