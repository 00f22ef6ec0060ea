"""Stiffness maps for every front end (``stiffplan map`` and POST /v1/stiffness-maps): the
request, its validation, the run, and the outputs (CSV, the Fig. 22 plot, the summary).

Units: the request takes mm and degrees (as the path files do: planner.paths); everything it
produces is SI (the CSV's columns say so), except the plot's axes (mm, as the thesis draws them).
The engine is planner.stiffness_map (continuation over the grid, thesis Fig. 22).
"""
from __future__ import annotations

import csv
import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from dynamics.errors import InputError

if TYPE_CHECKING:
    from dynamics.description import RobotDescription
    from planner.evaluator import ResolutionSettings
    from planner.stiffness_map import MapAnchor, MapGrid, MapSettings, StiffnessMapResult
    from planner.warm import Planner
    from service.executors.messages import MapAnchorOutput

MAX_POINTS_PER_SIDE = 401
Style = Literal["cli", "api"]


class StiffnessMapRequest(BaseModel):
    """POST /v1/stiffness-maps. Defaults: the thesis's Fig. 22 (200 x 200 mm around point A,
    orientation of A held, l1 locked at the 10-DOF optimum at A)."""

    model_config = ConfigDict(extra="forbid")
    robot: str | dict = "iwr"
    center_mm: list[float] = Field(default=[1500.0, 1000.0, 0.0], min_length=3, max_length=3,
                                   description="Centre of the grid (point A), global frame, mm.")
    rpy_deg: list[float] = Field(default=[150.0, 0.0, -150.0], min_length=3, max_length=3,
                                 description="Tool orientation (roll, pitch, yaw about fixed axes), deg.")
    size_mm: float = Field(default=200.0, gt=0, le=2000, description="Side of the square grid, mm.")
    points_per_side: int = Field(default=21, ge=1, le=MAX_POINTS_PER_SIDE)
    index: Literal["min-eig", "translational", "deflection"] = "min-eig"
    load: float = Field(default=5000.0, gt=0, description="Tool load for the deflection index, N.")
    seed: int = Field(default=0, ge=0, le=2**32 - 1)
    lock: list[str] = Field(default=["l1"], description="Joints locked over the map: a name (held at the "
                            "centre's optimum) or name=value (mm for a prismatic joint, deg for a revolute one).")
    tile: int = Field(default=21, ge=0, le=MAX_POINTS_PER_SIDE,
                      description="Points per side of a square tile: one task each, the continuation runs "
                              "within a tile (0: the whole grid in one task).")
    check_every: int | None = Field(default=None, ge=0, le=MAX_POINTS_PER_SIDE,
                                    description="Spacing in grid points of the global checks (DE) against "
                                                "local optima, aligned on each tile's seed (0: none; null: "
                                                "half the tile's side, a 3 x 3 lattice).")


@dataclass(frozen=True)
class MapJob:
    """A validated map request (SI inside): what :func:`run_map` computes."""

    robot: RobotDescription
    grid: MapGrid
    center_mm: tuple[float, ...]
    rpy_deg: tuple[float, ...]
    step_mm: float
    index: str
    load: float
    locked: tuple[str, ...]
    lock_values: tuple[tuple[str, float], ...]  # (name, value [m, rad]) of locks given a value
    settings: MapSettings

    def echo(self) -> dict:
        """The settings as given (mm, deg) and as used, for the summary."""
        return {"center_mm": list(self.center_mm), "rpy_deg": list(self.rpy_deg), "size_mm": self.grid.size * 1e3,
                "step_mm": self.step_mm, "points_per_side": self.grid.n, "index": self.index, "load_n": self.load,
                "lock": list(self.locked), "lock_values_si": dict(self.lock_values), **asdict(self.settings)}


_CLI_FLAGS = {"center_mm": "--center", "rpy_deg": "--center", "size_mm": "--size-mm", "step_mm": "--step-mm",
              "lock": "--lock", "index": "--index", "seed": "--seed", "load": "--load", "tile": "--tile",
              "check_every": "--check-every"}


def _label(name: str, style: Style) -> str:
    """A field's name as the front end calls it (the CLI's flag, the API's field)."""
    return _CLI_FLAGS.get(name, name) if style == "cli" else name


def parse_locks(specs: list[str], robot: RobotDescription, style: Style = "cli"
                ) -> tuple[tuple[str, ...], tuple[tuple[str, float], ...]]:
    """``name`` or ``name=value`` (mm or deg) -> (locked names in the robot's order, (name, SI value))."""
    flag = _label("lock", style)
    names = robot.joint_names
    locked: dict[str, float | None] = {}
    for spec in specs:
        nm, _, val = spec.partition("=")
        nm = nm.strip()
        if nm not in names:
            raise InputError(f"{flag}: {spec!r}: {nm!r} is not a serial joint of {robot.name}; allowed: "
                             f"{', '.join(names)} (optionally =VALUE)", field=flag)
        if nm in locked:
            raise InputError(f"{flag}: {nm} is given twice", field=flag)
        j = robot.serial.joints[names.index(nm)]
        unit = "mm" if j.type == "prismatic" else "deg"
        if not val.strip():
            locked[nm] = None
            continue
        try:
            v = float(val)
        except ValueError:
            raise InputError(f"{flag}: {spec!r}: {val!r} is not a number ({nm} in {unit})", field=flag) from None
        si = v * 1e-3 if j.type == "prismatic" else math.radians(v)
        if not (math.isfinite(si) and j.lower - 1e-12 <= si <= j.upper + 1e-12):
            lo, hi = (j.lower * 1e3, j.upper * 1e3) if unit == "mm" else (math.degrees(j.lower), math.degrees(j.upper))
            raise InputError(f"{flag}: {spec!r}: {nm} = {v:g} {unit} is outside its range [{lo:.6g}, {hi:.6g}] "
                             f"{unit}", field=flag)
        locked[nm] = si
    order = tuple(nm for nm in names if nm in locked)
    return order, tuple((nm, float(val_si)) for nm in order if (val_si := locked[nm]) is not None)


def points_per_side(size_mm: float, step_mm: float, style: Style = "cli") -> int:
    """size / step + 1 grid points per side; the step must divide the side (to 1e-6)."""
    fs, fp = _label("size_mm", style), _label("step_mm", style)
    if not (math.isfinite(size_mm) and size_mm > 0):
        raise InputError(f"{fs}: {size_mm:g} must be a positive length in mm", field=fs)
    if not (math.isfinite(step_mm) and step_mm > 0):
        raise InputError(f"{fp}: {step_mm:g} must be a positive length in mm", field=fp)
    k = size_mm / step_mm
    if abs(k - round(k)) > 1e-6 * max(1.0, k):
        raise InputError(f"{fp}: {step_mm:g} mm does not divide {fs} {size_mm:g} mm into whole steps", field=fp)
    n = int(round(k)) + 1
    if n > MAX_POINTS_PER_SIDE:
        raise InputError(f"{fp}: {step_mm:g} mm gives {n} points per side over {size_mm:g} mm; at most "
                         f"{MAX_POINTS_PER_SIDE}", field=fp)
    return n


def map_job(robot: RobotDescription, center_mm: list[float], rpy_deg: list[float], size_mm: float, n: int,
            index: str = "min-eig", load: float = 5000.0, lock: list[str] | None = None, seed: int = 0,
            tile: int = 0, check_every: int | None = None, style: Style = "cli") -> MapJob:
    """Validate a map's inputs (errors name the flag or field, the value and what is allowed)."""
    from dynamics.spatial import rpy_to_matrix
    from planner.stiffness_map import MapGrid, MapSettings
    from stiffness.indices import get_index
    get_index(index, _label("index", style))
    if not (math.isfinite(load) and 0 < load < 1e9):
        raise InputError(f"{_label('load', style)}: {load:g} must be a positive force in N (below 1e9)",
                         field=_label("load", style))
    if not 0 <= seed <= 2**32 - 1:
        raise InputError(f"{_label('seed', style)}: {seed} must be in 0..2^32-1", field=_label("seed", style))
    for nm, v in (("tile", tile), ("check_every", 0 if check_every is None else check_every)):
        if not 0 <= v <= MAX_POINTS_PER_SIDE:
            raise InputError(f"{_label(nm, style)}: {v} must be in 0..{MAX_POINTS_PER_SIDE} (0: off)",
                             field=_label(nm, style))
    locked, values = parse_locks(list(lock if lock is not None else _default_lock(robot)), robot, style)
    R = rpy_to_matrix(np.radians(np.asarray(rpy_deg, float)))
    size = size_mm * 1e-3
    grid = MapGrid.create(np.asarray(center_mm, float) * 1e-3, R, size, n)
    return MapJob(robot, grid, tuple(map(float, center_mm)), tuple(map(float, rpy_deg)),
                  size_mm / (n - 1) if n > 1 else 0.0, str(index), float(load), locked, values,
                  MapSettings(seed=int(seed), tile=int(tile),
                              check_every=None if check_every is None else int(check_every)))


def _default_lock(robot: RobotDescription) -> list[str]:
    from planner.settings import PlanSettings
    return [nm for nm in PlanSettings().locked if nm in robot.joint_names]


def job_from_request(req: StiffnessMapRequest | dict) -> MapJob:
    """The service's request (or its stored JSON payload) -> MapJob."""
    from service.usecases import resolve_robot
    r = req if isinstance(req, StiffnessMapRequest) else StiffnessMapRequest.model_validate(req)
    return map_job(resolve_robot(r.robot, allow_files=False), r.center_mm, r.rpy_deg, r.size_mm, r.points_per_side,
                   r.index, r.load, r.lock, r.seed, r.tile, r.check_every, style="api")


def resolution_settings(job: MapJob) -> ResolutionSettings:
    """The planner's settings a map needs (its index and tool load)."""
    from planner.evaluator import ResolutionSettings
    return ResolutionSettings(index=job.index, tool_load=job.load)


def run_anchor(planner: Planner, job: MapJob) -> MapAnchor:
    """The optimum at the centre (thesis Fig. 21); InputError (unreachable) when there is none."""
    from planner.stiffness_map import map_anchor
    a = map_anchor(planner, np.array(job.grid.center), job.grid.rotation, seed=job.settings.seed, locked=job.locked,
                   values=dict(job.lock_values))
    return a


@dataclass(frozen=True, eq=False)
class MapOutcome:
    job: MapJob
    anchor: MapAnchor
    result: StiffnessMapResult
    time_s: float  # wall time of the anchor and the map [s]


def run_map(planner: Planner, job: MapJob, progress: Callable[[int, int], None] | None = None,
            cancel: Callable[[], bool] | None = None) -> MapOutcome:
    """The whole map in this process: the anchor, then every tile (planner.stiffness_map)."""
    from dynamics.errors import UnreachableError
    from planner.stiffness_map import stiffness_map
    t0 = time.perf_counter()
    a = run_anchor(planner, job)
    if not a.success:
        raise UnreachableError(f"{_label('center_mm', 'cli')}: {a.message}")
    r = stiffness_map(planner, job.grid, a, job.settings, cancel=cancel, progress=progress)
    return MapOutcome(job, a, r, time.perf_counter() - t0)


def csv_header(robot: RobotDescription) -> list[str]:
    """x_m, y_m, z_m, the serial joints with their SI unit (the IWR: l1_m, l2_m, a3_rad, a4_rad),
    index, stroke_margin_m."""
    joints = [f"{j.name}_{'m' if j.type == 'prismatic' else 'rad'}" for j in robot.serial.joints]
    return ["x_m", "y_m", "z_m", *joints, "index", "stroke_margin_m"]


def map_csv_text(robot: RobotDescription, grid: MapGrid, res: StiffnessMapResult) -> str:
    """One row per grid point, row-major (x fastest), SI; an unreachable point has empty joints,
    index and margin."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(csv_header(robot))
    P = grid.points[res.points]
    for k in range(len(res.points)):
        vals = [*P[k], *res.q[k], res.index[k], res.stroke_margin[k]]
        w.writerow([repr(float(v)) if np.isfinite(v) else "" for v in vals])
    return buf.getvalue()


def map_plot_png(grid: MapGrid, res: StiffnessMapResult, index_name: str, locked: tuple[str, ...]) -> bytes:
    """The optimum stiffness surface over the grid in the manner of thesis Fig. 22: a 3-D surface
    of the best index over x (along the track) and y [mm], with its contour below."""
    from matplotlib.figure import Figure
    from stiffness.indices import get_index
    n = grid.n
    off = np.linspace(-grid.size / 2, grid.size / 2, n) if n > 1 else np.zeros(1)
    x = (grid.center[0] + off) * 1e3
    y = (grid.center[1] + off) * 1e3
    flat = np.full(n * n, np.nan)
    flat[res.points] = res.index
    V = flat.reshape(n, n)
    idx = get_index(index_name)
    fig = Figure(figsize=(7, 5.5), dpi=100)
    title = f"Optimum stiffness over the {grid.size * 1e3:g} x {grid.size * 1e3:g} mm square"
    lock = f" ({', '.join(locked)} locked)" if locked else ""
    if n > 1 and np.isfinite(V).any():
        ax = fig.add_subplot(111, projection="3d")
        X, Y = np.meshgrid(x, y)
        Vm = np.ma.masked_invalid(V)
        surf = ax.plot_surface(X, Y, Vm, cmap="jet", linewidth=0, antialiased=True, rstride=1, cstride=1)
        lo = float(np.nanmin(V))
        ax.contour(X, Y, Vm, zdir="z", offset=lo - 0.05 * (float(np.nanmax(V)) - lo), cmap="jet")
        fig.colorbar(surf, ax=ax, shrink=0.6, pad=0.1, label=f"best index {idx.name} [{idx.unit}]")
    else:
        ax = fig.add_subplot(111)
        ax.plot(x, y, "o")
    ax.set_xlabel("x [mm] (along the track)")
    ax.set_ylabel("y [mm]")
    ax.set_title(title + lock, fontsize=10)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def map_summary(out: MapOutcome, versions: dict | None = None) -> dict:
    """The summary object (``stiffplan map --json``, the service's job summary): robot, settings,
    seed, package versions, counts, min/max index (and where), the anchor, time."""
    from dynamics.versions import package_versions
    res, job = out.result, out.job
    fin = np.isfinite(res.index)
    P = job.grid.points[res.points]

    def at(k: int) -> dict:
        return {"index": float(res.index[k]), "x_m": float(P[k, 0]), "y_m": float(P[k, 1]), "z_m": float(P[k, 2])}

    ks = np.flatnonzero(fin)
    kmin = int(ks[np.argmin(res.index[ks])]) if ks.size else None
    kmax = int(ks[np.argmax(res.index[ks])]) if ks.size else None
    return {
        "success": bool(fin.all()), "message": res.message, "robot": job.robot.name,
        "robot_description": job.robot.provenance, "settings": job.echo(), "seed": job.settings.seed,
        "package_versions": versions if versions is not None else package_versions(),
        "counts": res.counts(), "points": int(len(res.points)), "reachable": int(fin.sum()),
        "index_name": job.index, "index_min": None if kmin is None else float(res.index[kmin]),
        "index_max": None if kmax is None else float(res.index[kmax]),
        "index_min_at": None if kmin is None else at(kmin), "index_max_at": None if kmax is None else at(kmax),
        "stroke_margin_min_m": float(np.nanmin(res.stroke_margin)) if fin.any() else None,
        "anchor_index": out.anchor.index, "anchor_joints": out.anchor.q.tolist(), "locked": list(job.locked),
        "time_s": out.time_s,
    }


# -- the service: tiles as tasks -------------------------------------------------------------
def anchor_output(a: MapAnchor) -> MapAnchorOutput:
    """The anchor as the task's output."""
    from service.executors.messages import MapAnchorOutput
    return MapAnchorOutput(bool(a.success), str(a.message), tuple(float(v) for v in a.q), float(a.index),
                           tuple(a.locked))


def anchor_from_json(d: dict) -> MapAnchor:
    from planner.stiffness_map import MapAnchor
    return MapAnchor(bool(d["success"]), d["message"], np.asarray(d["q"], float), float(d["index"]),
                     tuple(d["locked"]))


def assemble_map(payload: dict, anchor: dict,
                 tiles: list[StiffnessMapResult]) -> tuple[dict, list[tuple[str, str, bytes]]]:
    """Join the tiles' results into the map; (summary, [map.json, map.csv, map.png])."""
    from planner.stiffness_map import join_tiles
    job = job_from_request(payload)
    n = job.grid.n
    res = join_tiles(tiles, n)
    a = anchor_from_json(anchor)
    out = MapOutcome(job, a, res, res.time_s)
    summary = map_summary(out)
    off = np.linspace(-payload["size_mm"] / 2, payload["size_mm"] / 2, n) if n > 1 else np.zeros(1)
    x = (payload["center_mm"][0] + off).tolist()
    y = (payload["center_mm"][1] + off).tolist()
    idx = [None if not np.isfinite(v) else float(v) for v in res.index]
    doc = {"x_mm": x, "y_mm": y, "z_mm": payload["center_mm"][2], "rpy_deg": payload["rpy_deg"],
           "index_name": payload["index"], "index": [idx[i * n:(i + 1) * n] for i in range(n)],
           "joints_si": [[None if not np.isfinite(v) else float(v) for v in row] for row in res.q],
           "method": list(res.method),
           "anchor": {"q_si": anchor["q"], "index": anchor["index"], "locked": anchor["locked"]},
           "seed": payload["seed"], "layout": "index[i_y][i_x]", "summary": summary}
    return summary, [("map.json", "application/json", json.dumps(doc).encode()),
                     ("map.csv", "text/csv", map_csv_text(job.robot, job.grid, res).encode()),
                     ("map.png", "image/png", map_plot_png(job.grid, res, job.index, job.locked))]
