"""``stiffplan check-robot FILE``: validate a robot description and show what it describes."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import typer
from rich.console import Console
from rich.text import Text

if TYPE_CHECKING:
    from dynamics.description import RobotDescription

out = Console(width=150)

MAP_HALF_WIDTH = 0.3  # m: the map spans the home tool position +- this in global x and y
MAP_CELLS = 31
# ASSUMPTION (a stated threshold, not from a seed): a description is usable for planning when its
# home state keeps every leg within the stroke and its planning margin (the home cell of the map)
# and at least this fraction of the home map is reachable (49 of 961 cells, about a +-65 mm square
# around home); the IWR reaches 505 of 961.
MIN_REACHABLE_FRACTION = 0.05


def register(app: typer.Typer) -> None:
    """Add the check-robot command to the CLI."""

    from service.cli_base import JsonCommand

    @app.command("check-robot", cls=JsonCommand)
    def check_robot(
        robot: str = typer.Argument(..., help="Robot description: a TOML file or a built-in name (iwr)."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of tables."),
    ) -> None:
        """Validate a robot description; print its joints, legs, limits, derived speeds and the
        tool positions reachable from its home state (a map in the home tool plane)."""
        from service.cli_base import run

        def go() -> None:
            import json

            from service.usecases import resolve_robot
            from dynamics.errors import InputError
            rb = resolve_robot(robot)
            report = robot_summary(rb)
            problem = workspace_problem(report["home_workspace"])
            if as_json:
                if problem is None:
                    print(json.dumps(report))
            else:
                _print(rb, report, problem)
            if problem is not None:
                raise InputError(f"{rb.provenance['source']}: not a usable robot description: {problem}",
                                 source=rb.provenance["source"], field="stewart.stroke_margin")

        run(go, as_json=as_json)


def home_workspace(rb: RobotDescription) -> dict:
    """Reachability of tool positions around the home tool pose, serial joints at home, tool
    orientation held: a MAP_CELLS x MAP_CELLS grid in global x, y at the home tool height."""
    from dynamics.hybrid import HybridKinematics
    kin = HybridKinematics(rb)
    home = np.asarray(rb.home, float)
    P, R, _ = kin.tool_poses(home[None])
    xs = P[0, 0] + np.linspace(-MAP_HALF_WIDTH, MAP_HALF_WIDTH, MAP_CELLS)
    ys = P[0, 1] + np.linspace(-MAP_HALF_WIDTH, MAP_HALF_WIDTH, MAP_CELLS)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, P[0, 2])])
    res = kin.inverse(np.broadcast_to(home[:rb.n_serial], (len(pts), rb.n_serial)), pts,
                      np.broadcast_to(R[0], (len(pts), 3, 3)), margin=rb.stewart.stroke_margin)
    return {"tool_position_m": P[0].tolist(), "x_m": xs.tolist(), "y_m": ys.tolist(),
            "reachable": res.reachable.reshape(X.shape).tolist()}


def workspace_problem(ws: dict | None) -> str | None:
    """Why the home map makes the description unusable for planning (the home cell unreachable, or
    fewer than MIN_REACHABLE_FRACTION of the cells reachable), or None."""
    if ws is None:
        return None
    cells = np.asarray(ws["reachable"], bool)
    n, total, c = int(cells.sum()), cells.size, MAP_CELLS // 2
    need = math.ceil(MIN_REACHABLE_FRACTION * total)
    limits = ("the joint ranges, the leg strokes and the planning margin (stewart.stroke_margin) leave "
              "the platform too little room around home")
    if not cells[c, c]:
        return (f"the home state itself is not reachable with the legs' planning margin ({n} of {total} home-map "
                f"points reachable); {limits}")
    if n < need:
        return (f"only {n} of {total} home-map points are reachable (at least {need}, "
                f"{MIN_REACHABLE_FRACTION * 100:g} %, are required); {limits}")
    return None


def robot_summary(rb: RobotDescription) -> dict:
    """Joints, legs, limits and derived speeds (SI) and the home workspace map."""
    lim = rb.limits()
    joints = []
    for k, name in enumerate(lim.names):
        prismatic = k >= rb.n_serial or rb.serial.joints[k].type == "prismatic"
        joints.append({"name": name, "type": "prismatic" if prismatic else "revolute",
                       "lower": float(lim.lower[k]), "upper": float(lim.upper[k]),
                       "velocity_max": float(lim.velocity[k]), "acceleration_max": float(lim.acceleration[k]),
                       "jerk_max": float(lim.jerk[k]), "home": None if rb.home is None else float(rb.home[k])})
    leg = rb.stewart.leg
    return {"robot": rb.name, "description": rb.provenance, "joints": joints,
            "leg": {"bore_m": leg.bore, "rod_m": leg.rod, "stroke_m": leg.stroke, "length_min_m": leg.length_min,
                    "stroke_margin_m": rb.stewart.stroke_margin,
                    "speed_max_m_s": rb.leg_speed_max, "area_piston_m2": leg.area_piston},
            "supply_pressure_pa": rb.hydraulics.supply_pressure,
            "home_workspace": None if rb.home is None else home_workspace(rb)}


def _print(rb: RobotDescription, rep: dict, problem: str | None = None) -> None:
    from rich.table import Table  # here: other commands never draw a table
    verdict = "a valid robot description" if problem is None else "read, but NOT a usable robot description (below)"
    out.print(Text(f"{rb.name}: {verdict} ({rb.provenance['source']}, sha256 {rb.provenance['sha256'][:12]})"))
    t = Table(title="joints (serial, then legs): ranges and limits")
    for c in ("joint", "type", "range", "v max", "a max", "j max", "home"):
        t.add_column(c, justify="right")
    for j in rep["joints"]:
        rev = j["type"] == "revolute"
        f, u = (math.degrees, "deg") if rev else ((lambda v: v * 1e3), "mm")
        home = "-" if j["home"] is None else f"{f(j['home']):.2f} {u}"
        t.add_row(j["name"], j["type"], f"{f(j['lower']):.1f} .. {f(j['upper']):.1f} {u}",
                  f"{f(j['velocity_max']):.3g} {u}/s", f"{f(j['acceleration_max']):.3g} {u}/s^2",
                  f"{f(j['jerk_max']):.3g} {u}/s^3", home)
    out.print(t)
    lg = rep["leg"]
    out.print(Text(f"legs: {lg['bore_m'] * 1e3:g}/{lg['rod_m'] * 1e3:g} mm cylinders, stroke "
                   f"{lg['stroke_m'] * 1e3:g} mm from {lg['length_min_m'] * 1e3:g} mm, planning margin "
                   f"{lg['stroke_margin_m'] * 1e3:g} mm; speed {lg['speed_max_m_s'] * 1e3:.1f} mm/s from the valve "
                   f"rating at {rep['supply_pressure_pa'] / 1e5:g} bar"))
    ws = rep["home_workspace"]
    if ws is None:
        out.print(Text("no home state: plans need --start and --end, or --no-approach"))
        return
    p = ws["tool_position_m"]
    n = sum(map(sum, ws["reachable"]))
    out.print(Text(f"tool positions reachable at home (serial joints at home, tool orientation held), global x-y "
                   f"plane at z = {p[2]:.3f} m, +-{MAP_HALF_WIDTH * 1e3:g} mm around ({p[0]:.3f}, {p[1]:.3f}) m, "
                   f"{2 * MAP_HALF_WIDTH / (MAP_CELLS - 1) * 1e3:g} mm cells; # reachable ({n}/{MAP_CELLS ** 2}), "
                   ". not, o home:"))
    c = MAP_CELLS // 2
    for i in reversed(range(MAP_CELLS)):  # y up
        row = "".join("o" if (i == c and k == c) else ("#" if ws["reachable"][i][k] else ".")
                      for k in range(MAP_CELLS))
        out.print(Text("  " + " ".join(row)))
