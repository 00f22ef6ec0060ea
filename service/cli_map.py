"""``stiffplan map``: the best stiffness index over a square grid of tool positions (thesis
Fig. 22; issue 19 item 3), by the engine of POST /v1/stiffness-maps (service.maps,
planner.stiffness_map).

Units at this edge: --center in mm and degrees (x, y, z, roll, pitch, yaw; as the path files
default to), --size-mm and --step-mm in mm, --lock values in mm or degrees; the CSV is SI.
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

POINT_A = "1500,1000,0,150,0,-150"  # thesis point A [mm, deg]


def register(app: typer.Typer) -> None:
    """Add the ``map`` command to ``app``."""

    from service.cli_base import QUIET_HELP, VERBOSE_HELP, JsonCommand

    @app.command("map", cls=JsonCommand)
    def map_command(
        center: str = typer.Option(POINT_A, "--center", help="Centre of the grid and the tool orientation held "
                                   "over it: x,y,z in mm, roll,pitch,yaw in deg (about the fixed global axes); "
                                   "default the thesis's point A."),
        size_mm: float = typer.Option(200.0, "--size-mm", help="Side of the square grid in mm (in the global "
                                      "x-y plane, x along the track)."),
        step_mm: float = typer.Option(5.0, "--step-mm", help="Grid spacing in mm; must divide --size-mm."),
        index: str = typer.Option("min-eig", "--index", help="Stiffness index: min-eig (thesis Eq. 57), "
                                  "translational (N/m) or deflection (N/m along --load on the tool axis)."),
        lock: list[str] | None = typer.Option(None, "--lock", help="Joint held over the whole map (repeatable): "
                                              "NAME at the optimum of the centre over all joints (thesis Fig. "
                                              "21-22), or NAME=VALUE (mm for a prismatic joint, deg for a "
                                              "revolute one). Default: l1, the carriage, as the thesis."),
        robot: str = typer.Option("iwr", "--robot", help="Robot description: built-in name or TOML file."),
        load: float = typer.Option(5000.0, "--load", help="Tool load in N along the tool axis (deflection index)."),
        seed: int = typer.Option(0, "--seed", help="Seed of every random step (differential evolution), 0..2^32-1."),
        check_every: int | None = typer.Option(None, "--check-every", help="Spacing in grid points of the global "
                                               "searches that check the continuation for better local optima "
                                               "(0: none; default half the side: a 3 x 3 lattice, the corners "
                                               "and edge midpoints)."),
        out_csv: Path | None = typer.Option(None, "--out", help="Write the map as CSV (one row per point, SI: "
                                            "x_m, y_m, z_m, the joints, index, stroke_margin_m)."),
        plot: Path | None = typer.Option(None, "--plot", help="Write the map's surface plot (PNG, as thesis "
                                         "Fig. 22)."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON summary instead of text."),
        verbose: bool = typer.Option(False, "--verbose", help=VERBOSE_HELP),
        quiet: bool = typer.Option(False, "--quiet", help=QUIET_HELP + " No progress bar."),
    ):
        """Map the best stiffness over a square grid of tool positions around a centre pose, the
        tool's height and orientation held and the carriage locked (thesis Fig. 22): continuation
        from neighbouring points with batched Newton steps, global searches at the seed, where the
        continuation fails and on a sparse lattice. The files appear together or not at all."""
        from service.cli_base import run
        run(lambda: _go(center, size_mm, step_mm, index, lock, robot, load, seed, check_every, out_csv, plot,
                         as_json, quiet), verbose, as_json, quiet)


def _go(center, size_mm, step_mm, index, lock, robot, load, seed, check_every, out_csv, plot, as_json, quiet):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from service.cli_base import floats
    from service.maps import (map_csv_text, map_job, map_plot_png, map_summary, points_per_side,
                              resolution_settings, run_map)
    from service.usecases import resolve_robot
    from service.writers import check_targets, write_all
    pose = floats(center, "--center", 6, ["x", "y", "z", "roll", "pitch", "yaw"], ["mm"] * 3 + ["deg"] * 3)
    n = points_per_side(size_mm, step_mm)
    targets = {flag: p for flag, p in (("--out", out_csv), ("--plot", plot)) if p is not None}
    check_targets(targets, inputs=[Path(robot)] if Path(robot).is_file() else [])  # never over the robot file
    rb = resolve_robot(robot)
    job = map_job(rb, pose[:3], pose[3:], size_mm, n, index=index, load=load, lock=lock, seed=seed,
                  check_every=check_every)
    from service.tasks import plan_cache  # this process's warm planners
    with plan_cache().checkout(rb, resolution_settings(job)) as planner, \
            Progress(TextColumn("stiffness map"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=err,
                     transient=True, disable=as_json or quiet or not err.is_terminal) as bar:
        task = bar.add_task("map", total=n * n)
        res = run_map(planner, job, progress=lambda done, total: bar.update(task, completed=done, total=total))
    files: dict[Path, bytes] = {}
    if out_csv is not None:
        files[out_csv] = map_csv_text(rb, job.grid, res.result).encode()
    if plot is not None:
        files[plot] = map_plot_png(job.grid, res.result, job.index, job.locked)
    written = [str(p) for p in write_all(files)] if files else []
    summary = map_summary(res)
    summary["written"] = written
    if as_json:
        print(json.dumps(summary))
        return
    r = res.result
    c = summary["counts"]
    out.print(f"map of {r.message} ({n} x {n} at {job.step_mm:g} mm, {job.index}) in {res.time_s:.2f} s; "
              f"{', '.join(job.locked) or 'no joint'} locked", highlight=False, markup=False)
    if summary["index_min"] is not None:
        lo, hi = summary["index_min_at"], summary["index_max_at"]
        out.print(f"index min {lo['index']:.6g} at x={lo['x_m'] * 1e3:.1f} y={lo['y_m'] * 1e3:.1f} mm, "
                  f"max {hi['index']:.6g} at x={hi['x_m'] * 1e3:.1f} y={hi['y_m'] * 1e3:.1f} mm; least stroke "
                  f"margin {summary['stroke_margin_min_m'] * 1e3:.2f} mm", highlight=False, markup=False)
    out.print(f"steps: {c['newton']} Newton, {c['ipopt']} IPOPT, {c['de']} DE ({c['checks']} global checks, "
              f"{c['improved_by_checks']} improved)", highlight=False, markup=False)
    if written:
        out.print("wrote " + ", ".join(written), highlight=False, markup=False)
