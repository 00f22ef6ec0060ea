"""The work of the service's jobs as plain functions (run in a worker process or a Dask worker).

Each task takes its stored JSON payload and returns JSON-able data and artefacts; it never
touches the job store. A process keeps its warm planners in module-level caches (one per worker
process: the compiled CasADi model and solvers are built once per robot and index).

Task kinds:
- ``plan``: ``service.usecases.plan_job`` on the stored request; returns the summary, the CSV and
  the metadata (the job succeeds with them) and keeps the plan in this process for ``render``.
- ``render``: a plan job's plots and report, from the plan kept by the worker that ran it (or,
  in another process, from the same seeded plan again).
- ``map_anchor``: the 10-DOF optimum at the centre of a stiffness map (thesis Fig. 21).
- ``map_chunk``: the best index over one tile of the map's grid (thesis Fig. 22).
"""
from __future__ import annotations

import base64
import collections
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from service.executors.messages import Artefact, JobOutput, MapAnchorOutput, MapChunkOutput

if TYPE_CHECKING:
    from dynamics.description import RobotDescription
    from planner.paths import ToolPath
    from planner.warm import PlannerCache
    from service.artefacts import PlanArtefacts
    from service.usecases import PathInput, PlanRequest

ProgressFn = Callable[[str, float], None]
CancelFn = Callable[[], bool]

_lock = threading.Lock()
_cache = None


def plan_cache() -> PlannerCache:
    """This process's PlannerCache (warm planners for plan jobs and stiffness maps)."""
    global _cache
    with _lock:
        if _cache is None:
            from planner.warm import PlannerCache
            _cache = PlannerCache()
        return _cache


_builtin: dict = {}


def resolve_robot(robot: str | dict) -> RobotDescription:
    """A built-in name or a description dict -> RobotDescription; never a file on the server.
    Built-in descriptions are parsed once per process (they are immutable)."""
    from dynamics.errors import InputError
    from service.usecases import resolve_robot as _resolve
    if isinstance(robot, str):
        with _lock:
            rb = _builtin.get(robot)
        if rb is None:
            rb = _resolve(robot, allow_files=False)
            with _lock:
                _builtin[robot] = rb
        return rb
    if not isinstance(robot, dict):
        raise InputError("robot: expected a built-in name or a description object", field="robot")
    return _resolve(robot, allow_files=False)


WARM_UP_PATH = {"units": {"length": "mm", "angle": "deg", "feed": "mm/s"}, "waypoints": [
    {"x": 1499.0, "y": 1000.0, "z": 0.0, "roll": 150.0, "pitch": 0.0, "yaw": -150.0, "feed": 2.0},
    {"x": 1501.0, "y": 1000.0, "z": 0.0, "roll": 150.0, "pitch": 0.0, "yaw": -150.0, "feed": 2.0}]}


def warm_up() -> None:
    """A worker's first act: plan a 2 mm line at point A with the default options and render its
    artefacts, so that the built-in robot's planner (model, solvers) is built and cached and the
    plotting library loaded before the first job."""
    from service.usecases import PathInput, PlanRequest, plan_job
    art = plan_job(PlanRequest("iwr", PathInput.from_document(WARM_UP_PATH, "warm-up"), style="api",
                               allow_robot_files=False), cache=plan_cache())
    result_artefacts(art)  # the CSV writer and the plotting library loaded too
    rendered_artefacts(art)


def path_input(path_payload: dict) -> PathInput:
    """The stored path of a job -> service.usecases.PathInput (a document or an upload's bytes)."""
    from service.usecases import PathInput
    if "document" in path_payload:
        return PathInput.from_document(path_payload["document"], name=path_payload.get("name", "request path"))
    return PathInput.from_bytes(base64.b64decode(path_payload["bytes_b64"]), path_payload["filename"])


def plan_request(payload: dict) -> PlanRequest:
    """The stored payload of a plan job -> service.usecases.PlanRequest (API naming of options)."""
    from service.usecases import PlanRequest, parse_plan_options
    return PlanRequest(robot=resolve_robot(payload["robot"]), path=path_input(payload["path"]),
                       options=parse_plan_options(payload.get("options", {}), style="api"), style="api",
                       allow_robot_files=False)


def check_plan(payload: dict) -> ToolPath:
    """Everything the library checks before planning (robot, options, path, size guard), without
    planning: the discretised waypoints. Raises the library's InputError."""
    from service.usecases import prepare
    return prepare(plan_request(payload))[1]


def check_plan_input(payload: dict) -> tuple[ToolPath, int]:
    """The cheap checks of a plan request, made when it is submitted: the robot by name (or its
    description), the options, the path parsed (its schema, units, values); returns the path (not
    discretised) and its estimated waypoint count (usecases.estimated_waypoints). The reach and the
    discretisation are checked by the worker before it plans (usecases.prepare), failing the job
    with the same error body (:func:`run_plan`)."""
    from service.usecases import estimated_waypoints, plan_settings
    req = plan_request(payload)
    assert not isinstance(req.robot, (str, dict))  # resolved by plan_request
    path = req.path.load(req.options)
    return path, estimated_waypoints(path, plan_settings(req.options, req.robot, "api"))


def stiffness_summary(robot: RobotDescription, joints: list[float], pose: list[float], load: float) -> dict:
    """What ``stiffplan stiffness --json`` prints, from the same inputs in the same units
    (serial joints: prismatic m, revolute deg; pose x, y, z m and roll, pitch, yaw deg; load N)."""
    from dynamics.errors import InputError
    from dynamics.spatial import rpy_to_matrix
    from stiffness.report import stiffness_report
    vals = [float(v) for v in list(joints) + list(pose) + [load]]
    if not all(np.isfinite(vals)):
        raise InputError("joints, pose, load: every value must be finite", field="joints")
    if not 0 < load < 1e9:
        raise InputError(f"load: {load} must be a positive force in N (below 1e9)", field="load")
    q = np.array([v if j.type == "prismatic" else np.radians(v) for v, j in zip(joints, robot.serial.joints)])
    pv = np.asarray(pose, float)
    return stiffness_report(robot, q, pv[:3], rpy_to_matrix(np.radians(pv[3:])), tool_load=load).to_dict()


def result_artefacts(art: PlanArtefacts) -> tuple[Artefact, ...]:
    """The artefacts a plan job succeeds with: the trajectory CSV and the metadata JSON."""
    return (Artefact("trajectory.csv", "text/csv", art.trajectory_csv),
            Artefact("metadata.json", "application/json", art.metadata_json))


def rendered_artefacts(art: PlanArtefacts) -> tuple[Artefact, ...]:
    """The artefacts rendered after a plan job succeeded: the PNG plots and the HTML report."""
    from service.report import render_report
    plots = art.render_plots()
    out = [Artefact(f"plots/{name}.png", "image/png", data) for name, data in plots.items()]
    out.append(Artefact("report.html", "text/html", render_report(art, plots=plots).encode("utf-8")))
    return tuple(out)


KEEP_PLANS = 8  # plans kept per worker process for their render task (most recent first out)
_kept: collections.OrderedDict[str, PlanArtefacts] = collections.OrderedDict()


def run_plan(payload: dict, progress: ProgressFn | None = None, cancel: CancelFn | None = None,
             job_id: str | None = None) -> JobOutput:
    """Plan job: the summary (the keys of ``plan --json``), the CSV and the metadata; the plan is
    kept for the job's ``render`` task (:func:`run_render`)."""
    from dynamics.errors import InputError
    from service.usecases import PlanOptions, plan_job
    try:
        art = plan_job(plan_request(payload), progress=progress, cancel=cancel, cache=plan_cache())
    except InputError as e:  # the same body as the submission's checks give: an option by its place in the request
        if e.field in PlanOptions.model_fields:
            e.field = f"options.{e.field}"
        raise
    if job_id is not None:
        with _lock:
            _kept[job_id] = art
            while len(_kept) > KEEP_PLANS:
                _kept.popitem(last=False)
    return JobOutput(art.summary.model_dump(mode="json"), result_artefacts(art))


def run_render(payload: dict, progress: ProgressFn | None = None, cancel: CancelFn | None = None,
               job_id: str | None = None) -> JobOutput:
    """A succeeded plan job's plots and report: from the plan this process kept, else from the
    same plan again (seeded: the same trajectory, so the plots show the stored CSV)."""
    from service.usecases import plan_job
    with _lock:
        art = _kept.pop(job_id, None) if job_id is not None else None
    if art is None:
        art = plan_job(plan_request(payload), cancel=cancel, cache=plan_cache())
    if progress is not None:
        progress("rendering", 0.0)
    return JobOutput({}, rendered_artefacts(art))


def run_map_anchor(payload: dict, progress: ProgressFn | None = None, cancel: CancelFn | None = None,
                   job_id: str | None = None) -> MapAnchorOutput:
    """The optimum at the map's centre (service.maps.run_anchor)."""
    from service.maps import anchor_output, job_from_request, resolution_settings, run_anchor
    job = job_from_request(_map_request(payload))
    with plan_cache().checkout(job.robot, resolution_settings(job)) as pl:
        return anchor_output(run_anchor(pl, job))


def run_map_chunk(payload: dict, progress: ProgressFn | None = None, cancel: CancelFn | None = None,
                  job_id: str | None = None) -> MapChunkOutput:
    """payload: the map request plus "anchor" (from run_map_anchor) and "box" (iy0, iy1, ix0, ix1):
    one tile of the map (planner.stiffness_map.stiffness_map_tile)."""
    from planner.stiffness_map import stiffness_map_tile
    from service.maps import anchor_from_json, job_from_request, resolution_settings
    job = job_from_request(_map_request(payload))
    box = tuple(int(v) for v in payload["box"])
    with plan_cache().checkout(job.robot, resolution_settings(job)) as pl:
        r = stiffness_map_tile(pl, job.grid, anchor_from_json(payload["anchor"]), (box[0], box[1], box[2], box[3]),
                               job.settings, cancel=cancel)
    return MapChunkOutput(r)


def _map_request(payload: dict) -> dict:
    """The stored map request without the task's own keys."""
    return {k: v for k, v in payload.items() if k not in ("anchor", "box")}


def run_simulation(payload: dict, progress: ProgressFn | None = None, cancel: CancelFn | None = None,
                   job_id: str | None = None) -> JobOutput:
    """Closed-loop simulation of a stored trajectory (``stiffplan simulate``): (the keys of
    ``simulate --json``, [validation.json, plots])."""
    import json
    import tempfile
    from pathlib import Path

    from planner.validate import (ValidationSettings, check_simulation_options, render_validation_plots,
                                  validate_trajectory_file, validation_json_text)
    check_simulation_options(payload["controller"], payload["disturbance"])
    rb = resolve_robot(payload["robot"])
    settings = ValidationSettings(controller=payload["controller"], disturbance=payload["disturbance"])

    def prog(done: int, total: int) -> None:
        if cancel is not None and cancel():
            from dynamics.errors import Cancelled
            raise Cancelled("simulation cancelled")
        if progress is not None:
            progress("simulating", done / max(total, 1))

    with tempfile.TemporaryDirectory(prefix="stiffplan-sim-") as d:  # the reader takes a file
        f = Path(d) / "trajectory.csv"
        f.write_bytes(base64.b64decode(payload["trajectory_b64"]))
        rep = validate_trajectory_file(rb, f, settings, progress=prog)
    # the validation JSON and plots as `stiffplan simulate --out/--plots` writes them
    arts = [Artefact("validation.json", "application/json", validation_json_text(rep).encode())]
    arts += [Artefact(f"plots/{name}.png", "image/png", png) for name, png in render_validation_plots(rep).items()]
    summary = json.loads(json.dumps({k: v for k, v in rep.to_dict().items()
                                     if not isinstance(v, (list, dict)) or k == "max_leg_error_per_leg_m"},
                                    default=float))
    return JobOutput(summary, tuple(arts))


TASKS: dict[str, Callable[..., JobOutput | MapAnchorOutput | MapChunkOutput]] = {
    "plan": run_plan, "render": run_render, "map_anchor": run_map_anchor, "map_chunk": run_map_chunk,
    "simulation": run_simulation}

def run_task(kind: str, payload: dict, progress: ProgressFn | None = None, cancel: CancelFn | None = None,
             job_id: str | None = None) -> JobOutput | MapAnchorOutput | MapChunkOutput:
    """Run the task ``kind`` (a key of :data:`TASKS`) on its stored payload. ``cancel()`` returning
    True stops it with Cancelled at the next check: between waypoints, after every solver call and
    between the steps of the other long stages (dynamics.interrupt.cancellable)."""
    from dynamics import interrupt
    with interrupt.cancellable(cancel):
        return TASKS[kind](payload, progress=progress, cancel=cancel, job_id=job_id)
