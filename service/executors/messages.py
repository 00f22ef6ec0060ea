"""The typed messages the executor's modules exchange (frozen dataclasses; picklable, so they
cross a worker process's pipe or a Dask future as they are).

Supervisor -> backend: :class:`Task` (what to run), :class:`Stop` (a worker's end).
Backend -> supervisor (:data:`Event`): :class:`Progress`, :class:`Done` (with the task's
:data:`Output`), :class:`Failed` (the job's error body), :class:`Stopped` (the task ended on its
cancel check, or its worker was killed after the grace period), :class:`Lost` (the worker died on
its own while running the task: the job is retried like one whose server died).
Worker -> pool only: :class:`Ready` (warm, may take a task).

Task outputs: :class:`JobOutput` (a plan or simulation: summary + artefacts),
:class:`MapAnchorOutput` and :class:`MapChunkOutput` (the two task kinds of a stiffness map).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from planner.stiffness_map import StiffnessMapResult


@dataclass(frozen=True)
class Artefact:
    """One stored result file of a job: name (``trajectory.csv``, ``plots/joints.png``), media type, bytes."""

    name: str
    media_type: str
    data: bytes


@dataclass(frozen=True)
class JobOutput:
    """What a plan or simulation task returns: the summary (JSON data) and the artefacts."""

    summary: dict[str, Any]
    artefacts: tuple[Artefact, ...]


@dataclass(frozen=True)
class MapAnchorOutput:
    """The 10-DOF optimum at a stiffness map's centre (thesis Fig. 21): joints in SI (m, rad)."""

    success: bool
    message: str
    q: tuple[float, ...]
    index: float
    locked: tuple[str, ...]  # the locked joints by name

    def to_payload(self) -> dict[str, Any]:
        """The JSON form a chunk task's stored payload carries."""
        return {"success": self.success, "message": self.message, "q": list(self.q), "index": self.index,
                "locked": list(self.locked)}


@dataclass(frozen=True, eq=False)
class MapChunkOutput:
    """One tile of a stiffness map: planner.stiffness_map.stiffness_map_tile's result as computed
    (per point of the tile: the index, NaN where unreachable; joints SI; legs [m]; stroke margin [m];
    how found; counts, time [s]). Its numpy arrays pickle across the worker's pipe or a Dask future."""

    tile: StiffnessMapResult

    @property
    def first(self) -> int:
        """The tile's first global grid number (its key)."""
        return int(self.tile.points.min())


Output = JobOutput | MapAnchorOutput | MapChunkOutput


@dataclass(frozen=True)
class Task:
    """One unit of work: ``kind`` (a key of service.tasks.TASKS) over the stored JSON ``payload``."""

    id: str
    job_id: str
    kind: str
    payload: dict[str, Any]


@dataclass(frozen=True)
class Stop:
    """Supervisor/pool -> worker: end the worker loop."""


@dataclass(frozen=True)
class Ready:
    """Worker -> pool: warmed up (pid), ready for a task."""

    pid: int


@dataclass(frozen=True)
class Progress:
    task_id: str
    stage: str
    fraction: float


@dataclass(frozen=True)
class Done:
    task_id: str
    output: Output


@dataclass(frozen=True)
class Failed:
    """The task raised: ``error`` is the job's error body ({code, message, field, line})."""

    task_id: str
    error: dict[str, Any]


@dataclass(frozen=True)
class Stopped:
    """The task was cancelled (stopped on its cancel check, or its worker was killed)."""

    task_id: str


@dataclass(frozen=True)
class Lost:
    """The worker died while running the task (not asked to): retried like a server death."""

    task_id: str
    reason: str


Event = Progress | Done | Failed | Stopped | Lost


def error_of(exc: BaseException) -> dict[str, Any]:
    """A JSON error body for an exception raised by a task."""
    from dynamics.errors import StiffplanError
    from service.errors import error_body, error_dict
    if isinstance(exc, StiffplanError):
        return error_body(exc)
    # a bug (or a lost Dask worker): the traceback goes to the log of the process that caught it,
    # the job's error (which the API answers with) tells no exception text
    logging.getLogger("stiffplan.service").error("task failed with an internal error", exc_info=exc)
    return error_dict("internal_error", f"internal error while running the job ({type(exc).__name__}; the "
                      "server log has the details)")
