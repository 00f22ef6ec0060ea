"""The work of the service's jobs as plain functions (run in a worker process or a Dask worker).

Each task takes its stored JSON payload and returns JSON-able data and artefacts; it never
touches the job store. A process keeps its warm planners in module-level caches (one per worker
process: the compiled CasADi model and solvers are built once per robot and index).

Task kinds:
- ``plan``: ``service.usecases.plan_job`` on the stored request; returns (summary, artefacts).
- ``map_anchor``: the 10-DOF optimum at the centre of a stiffness map (thesis Fig. 21).
- ``map_chunk``: the best index at a slice of the map's grid points (thesis Fig. 22).
"""
from __future__ import annotations

import base64
import threading
from typing import Callable, Optional

import numpy as np

ProgressFn = Callable[[str, float], None]
CancelFn = Callable[[], bool]

_lock = threading.Lock()
_plan_cache = None
_planners: dict = {}


def plan_cache():
    """This process's PlannerCache (warm planners for plan jobs)."""
    global _plan_cache
    with _lock:
        if _plan_cache is None:
            from service.usecases import PlannerCache
            _plan_cache = PlannerCache()
        return _plan_cache


def resolve_robot(robot):
    """A built-in name or a description dict (never a file on the server) -> RobotDescription."""
    from dynamics.description import BUILTIN, load_robot, parse_robot
    from dynamics.errors import InputError
    if isinstance(robot, str):
        if robot not in BUILTIN:
            raise InputError(f"robot: {robot!r} is not a built-in robot (built-ins: {', '.join(BUILTIN)}); "
                             "send a description as a JSON object instead", field="robot")
        return load_robot(robot)
    if isinstance(robot, dict):
        return parse_robot(robot, source="request.robot")
    raise InputError("robot: expected a built-in name or a description object", field="robot")


def map_planner(robot, index: str, load: float):
    """A warm planner.plan.Planner for stiffness maps, cached per (robot, index, load)."""
    import json
    from planner.plan import Planner
    key = (json.dumps(robot, sort_keys=True), index, float(load))
    with _lock:
        pl = _planners.get(key)
    if pl is None:
        pl = Planner(resolve_robot(robot), index=index, tool_load=load)
        with _lock:
            _planners[key] = pl
    return pl


WARM_UP_PATH = {"units": {"length": "mm", "angle": "deg", "feed": "mm/s"}, "waypoints": [
    {"x": 1499.0, "y": 1000.0, "z": 0.0, "roll": 150.0, "pitch": 0.0, "yaw": -150.0, "feed": 2.0},
    {"x": 1501.0, "y": 1000.0, "z": 0.0, "roll": 150.0, "pitch": 0.0, "yaw": -150.0, "feed": 2.0}]}


def warm_up() -> None:
    """A worker's first act: plan a 2 mm line at point A with the default options, so that the
    built-in robot's planner (model, solvers) is compiled and cached before the first job."""
    from service.usecases import PathInput, PlanOptions, PlanRequest, plan_job
    req = PlanRequest(robot="iwr", path=PathInput.from_document(WARM_UP_PATH, name="warm-up"), options=PlanOptions())
    plan_job(req, cache=plan_cache())


def path_size(path_payload: dict, options) -> tuple[int, int, float]:
    """(waypoints as sent, waypoints after discretisation at the options' spacing, length [m]) of a
    stored path payload, for the service's input limits. Raises the path's InputError."""
    import json
    import tempfile
    from pathlib import Path
    from planner.paths import discretise, load_path
    if "document" in path_payload:
        doc = path_payload["document"]
        n_in = len(doc.get("waypoints") or doc.get("segments") or [])
        name, data = path_payload.get("name", "request") + ".json", json.dumps(doc).encode()
    else:
        data = base64.b64decode(path_payload["bytes_b64"])
        name = path_payload["filename"]
        n_in = data.count(b"\n")
    ext = Path(name).suffix.lower()
    if ext not in (".csv", ".json"):
        return n_in, 0, 0.0  # other formats (G-code): their size is checked by the job itself
    with tempfile.TemporaryDirectory(prefix="stiffplan-check-") as d:
        f = Path(d) / ("path" + ext)  # never a name chosen by the client
        f.write_bytes(data)
        sp, asp = options.spacing * 1e-3, float(np.radians(options.angle_spacing))
        path = load_path(f, length_unit=options.length_unit, angle_unit=options.angle_unit, spacing=sp,
                         angle_spacing=asp)
    if "document" not in path_payload:
        n_in = path.n
    length = float(path.s[-1])
    # the resampled count from the path's length and turning before resampling (cheap upper bound)
    from planner.paths import relative_angles
    turn = float(np.sum(relative_angles(path.rotations[:-1], path.rotations[1:]))) if path.n > 1 else 0.0
    n_est = int(max(length / sp, turn / asp)) + path.n
    if n_est > 200_000:
        return n_in, n_est, length
    return n_in, discretise(path, sp, asp).n, length


def plan_request(payload: dict):
    """The stored payload of a plan job -> service.usecases.PlanRequest."""
    from service.usecases import PathInput, PlanOptions, PlanRequest
    p = payload["path"]
    if "document" in p:
        path = PathInput.from_document(p["document"], name=p.get("name", "request"))
    else:
        path = PathInput.from_bytes(base64.b64decode(p["bytes_b64"]), p["filename"])
    return PlanRequest(robot=payload["robot"], path=path, options=PlanOptions(**payload.get("options", {})))


def plan_artefacts(art) -> list[tuple[str, str, bytes]]:
    """PlanArtefacts -> [(name, media type, bytes)] as the store keeps them."""
    from service.report import render_report
    plots = art.render_plots()
    out = [("trajectory.csv", "text/csv", art.trajectory_csv),
           ("metadata.json", "application/json", art.metadata_json)]
    out += [(f"plots/{name}.png", "image/png", data) for name, data in plots.items()]
    out.append(("report.html", "text/html", render_report(art, plots=plots).encode("utf-8")))
    return out


def run_plan(payload: dict, progress: Optional[ProgressFn] = None, cancel: Optional[CancelFn] = None):
    """Plan job: (summary dict, artefacts)."""
    from service.usecases import plan_job
    art = plan_job(plan_request(payload), progress=progress, cancel=cancel, cache=plan_cache())
    return art.summary.model_dump(mode="json"), plan_artefacts(art)


def _map_pose(payload: dict):
    from dynamics.spatial import rpy_to_matrix
    c = np.asarray(payload["center_mm"], float) * 1e-3
    R = rpy_to_matrix(np.radians(np.asarray(payload["rpy_deg"], float)))
    return c, R


def run_map_anchor(payload: dict, progress=None, cancel=None) -> dict:
    from planner.stiffness_map import map_anchor
    pl = map_planner(payload["robot"], payload["index"], payload["load"])
    c, R = _map_pose(payload)
    a = map_anchor(pl, c, R, seed=payload["seed"], locked=tuple(payload["lock"]))
    return {"success": a.success, "message": str(a.message), "q": a.q.tolist(), "index": a.index,
            "locked": list(a.locked)}


def run_map_chunk(payload: dict, progress=None, cancel=None) -> dict:
    """payload: the map request plus "anchor" (from run_map_anchor) and "first", "count"."""
    from planner.stiffness_map import MapAnchor, grid_points, stiffness_map
    pl = map_planner(payload["robot"], payload["index"], payload["load"])
    c, R = _map_pose(payload)
    pts = grid_points(c, payload["size_mm"] * 1e-3, payload["points_per_side"])
    first, count = payload["first"], payload["count"]
    a = payload["anchor"]
    anchor = MapAnchor(True, a["message"], np.asarray(a["q"]), a["index"], tuple(a["locked"]))
    r = stiffness_map(pl, pts[first:first + count], R, anchor, seed=payload["seed"], first=first)
    return {"first": first, "index": [None if not np.isfinite(v) else float(v) for v in r.index],
            "q": [[None if not np.isfinite(v) else float(v) for v in row] for row in r.q],
            "method": list(r.method), "nfev": r.nfev}


TASKS = {"plan": run_plan, "map_anchor": run_map_anchor, "map_chunk": run_map_chunk}


def run_task(kind: str, payload: dict, progress=None, cancel=None):
    return TASKS[kind](payload, progress=progress, cancel=cancel)
