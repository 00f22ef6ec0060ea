"""The supervisor: a thread in the server process that owns all job-store writes of running jobs.

It claims queued jobs, splits them into :class:`~service.executors.messages.Task` s (a plan or a
simulation is one task; a stiffness map is one anchor task, then one task per tile of its grid), hands them
to a :class:`Backend` (the worker pool or Dask) and records the backend's events (progress, outputs,
errors, cancellations) in the store.

Replicas: each supervisor has a server id (a claim's ``claimed_by``); it claims a job with a lease
(service.store.LEASE_S), renews the leases of its jobs every :data:`HEARTBEAT_S`, writes a job's
progress and outcome only while it holds the claim, and every :data:`EXPIRY_SCAN_S` queues again
the running jobs whose lease expired (their server died). Several ``stiffplan serve`` processes on
one database therefore run each job once.

Plan jobs succeed as soon as their trajectory and metadata are stored; their plots and report are
a ``render`` task that runs right after (before new work, on the worker that planned it, which kept
the plan), with the job's own ``render_state`` (pending, done, failed) and a lease like a running
job's (a render left by a dead server is taken over and re-planned).
"""
from __future__ import annotations

import collections
import logging
import os
import socket
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Any, Protocol

from service.errors import error_dict
from service.executors.messages import (Done, Event, Failed, JobOutput, Lost, MapAnchorOutput, MapChunkOutput,
                                        Progress, Stopped, Task)
from service.store import LEASE_S, JobStore

log = logging.getLogger("stiffplan.service")

HEARTBEAT_S = 2.0  # [s] lease renewal period (a fifth of the lease)
EXPIRY_SCAN_S = 2.0  # [s] how often the running jobs of dead servers are looked for


class Backend(Protocol):
    """Where tasks run (service.executors.pool.ProcessBackend, dask_backend.DaskBackend)."""

    def start(self) -> None: ...
    def capacity(self) -> int: ...
    def ready(self) -> bool: ...
    def describe(self) -> dict[str, Any]: ...
    def submit(self, task: Task) -> None: ...
    def cancel(self, task_id: str) -> None: ...
    def poll(self, timeout: float) -> list[Event]: ...
    def close(self) -> None: ...


@dataclass
class _Active:
    """A claimed job in this supervisor: its pending and running tasks (mutable bookkeeping)."""

    job_id: str
    kind: str
    payload: dict[str, Any]
    attempt: int  # task ids carry it: a late event of an earlier attempt never matches this one's
    pending: collections.deque[Task] = field(default_factory=collections.deque)
    running: set[str] = field(default_factory=set)
    cancelling: bool = False
    n_tasks: int = 0
    anchor: MapAnchorOutput | None = None
    chunks: dict[int, MapChunkOutput] = field(default_factory=dict)  # first point -> tile result
    t_cancel: float = 0.0


class Supervisor:
    """Runs the jobs of a JobStore on a backend; all writes of running jobs happen here."""

    def __init__(self, store: JobStore, backend: Backend, poll_interval: float = 0.1, lease_s: float = LEASE_S):
        self.store = store
        self.backend = backend
        self.poll_interval = poll_interval
        self.lease_s = lease_s
        self.server_id = f"{socket.gethostname()[:30]}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self._last_beat = self._last_expiry = 0.0
        self.renders: collections.deque[Task] = collections.deque()  # render tasks waiting for an idle worker
        self.rendering: dict[str, str] = {}  # render task id -> job id
        self.active: dict[str, _Active] = {}
        self.task_job: dict[str, str] = {}
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started = threading.Event()
        self.start_error: BaseException | None = None
        self._last_scan = 0.0

    # -- control (any thread)
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="stiffplan-supervisor", daemon=True)
        self._thread.start()
        self._started.wait(60)
        if self.start_error is not None:
            raise self.start_error

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(10)

    def wake(self) -> None:
        self._wake.set()

    def ready(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and self.backend.ready()

    # -- the loop (supervisor thread)
    def _run(self) -> None:
        try:
            self._expire()
            self.backend.start()
        except BaseException as e:  # noqa: BLE001 - reported to start()
            self.start_error = e
            self._started.set()
            return
        self._started.set()
        try:
            while not self._stop.is_set():
                try:
                    self._leases()
                    self._dispatch()
                    for msg in self.backend.poll(self.poll_interval):
                        self._handle(msg)
                    self._cancellations()
                except Exception:  # noqa: BLE001 - e.g. the database is briefly unreachable: retry, never die
                    log.exception("supervisor round failed; retrying in 1 s")
                    self._stop.wait(1.0)
        finally:
            self.backend.close()

    def _expire(self) -> None:
        requeued, failed = self.store.expire_leases()
        if requeued or failed:
            log.warning("jobs of a stopped server (lease expired): %d queued again, %d failed", len(requeued),
                        len(failed))
            self._wake.set()
        for j in self.store.claim_renders(self.server_id, self.lease_s):
            log.info("job %s: rendering its plots (its server stopped before it did)", j.id)
            self.renders.append(Task(f"{j.id}.{j.attempts}.render", j.id, "render", j.input))

    def _leases(self) -> None:
        """Renew this server's leases; stop the jobs it lost (taken over after a stall beyond the
        lease: another server runs them now); look for expired leases of other servers."""
        t = time.monotonic()
        if t - self._last_beat >= HEARTBEAT_S:
            self._last_beat = t
            render_jobs = {t.job_id for t in self.renders} | set(self.rendering.values())
            held = self.store.heartbeat(self.server_id, list(self.active) + sorted(render_jobs), self.lease_s)
            for job_id in [j for j in self.active if j not in held]:
                a = self.active[job_id]
                log.warning("job %s: lease lost (finished, cancelled or taken over); stopping it here", job_id)
                for tid in list(a.running):
                    self.backend.cancel(tid)
                self._drop(a)
        if t - self._last_expiry >= EXPIRY_SCAN_S:
            self._last_expiry = t
            self._expire()

    def _scan_due(self) -> bool:
        t = time.monotonic()
        if self._wake.is_set() or t - self._last_scan >= 0.5:
            self._wake.clear()
            self._last_scan = t
            return True
        return False

    def _fill(self) -> None:
        while self.backend.capacity() > 0:
            task = self._next_pending()
            if task is None:
                break
            self._submit(task)

    def _dispatch(self) -> None:
        while self.renders and self.backend.capacity() > 0:  # right after the plan, before new work
            task = self.renders.popleft()
            self.rendering[task.id] = task.job_id
            self.backend.submit(task)
        self._fill()
        if self.backend.capacity() > 0 and self._scan_due():
            self._claim()

    def _claim(self) -> None:
        for job in self.store.queued(limit=max(self.backend.capacity(), 1) * 2):
            if self.backend.capacity() <= 0:
                break
            if job.id in self.active:
                continue
            claimed = self.store.claim(job.id, self.server_id, self.lease_s)
            if claimed is None:
                continue
            a = _Active(claimed.id, claimed.kind, claimed.input, claimed.attempts)
            self.active[a.job_id] = a
            self._plan_tasks(a)
            self._fill()

    def _plan_tasks(self, a: _Active) -> None:
        if a.kind in ("plan", "simulation"):
            a.pending.append(Task(f"{a.job_id}.{a.attempt}.0", a.job_id, a.kind, a.payload))
        elif a.kind == "stiffness_map":
            a.pending.append(Task(f"{a.job_id}.{a.attempt}.anchor", a.job_id, "map_anchor", a.payload))
        else:
            self._finish_error(a, error_dict("internal_error", f"unknown job kind {a.kind!r}"))
        a.n_tasks = len(a.pending)

    def _next_pending(self) -> Task | None:
        for a in self.active.values():
            if a.pending and not a.cancelling:
                return a.pending.popleft()
        return None

    def _submit(self, task: Task) -> None:
        a = self.active[task.job_id]
        a.running.add(task.id)
        self.task_job[task.id] = task.job_id
        self.backend.submit(task)

    def _handle(self, msg: Event) -> None:
        if msg.task_id in self.rendering:
            self._render_event(msg)
            return
        job_id = self.task_job.get(msg.task_id)
        a = self.active.get(job_id) if job_id else None
        if isinstance(msg, Progress):
            if a is not None and not a.cancelling and a.kind in ("plan", "simulation"):
                self.store.set_progress(a.job_id, msg.stage, msg.fraction, claimed_by=self.server_id)
            return
        self.task_job.pop(msg.task_id, None)
        if a is None:
            return
        a.running.discard(msg.task_id)
        if isinstance(msg, Stopped) or a.cancelling:
            if a.cancelling and not a.running:
                self._finish_cancelled(a)
            elif isinstance(msg, Stopped):  # a task stopped on its own cancel check
                self._cancel_job(a)
            return
        if isinstance(msg, Failed):
            self._finish_error(a, msg.error)
            return
        if isinstance(msg, Lost):  # retried like a server death (the job's other tasks are stopped)
            for tid in list(a.running):
                self.backend.cancel(tid)
            self._drop(a)
            state = self.store.retry(a.job_id, msg.reason, claimed_by=self.server_id)
            log.warning("job %s: %s; now %s", a.job_id, msg.reason, state)
            return
        try:
            self._output(a, msg)
        except Exception as e:  # noqa: BLE001 - a result that cannot be stored fails its job
            log.exception("storing the result of %s failed", msg.task_id)
            self._finish_error(a, error_dict("internal_error", f"storing the result failed: {e}"))

    def _render_event(self, msg: Event) -> None:
        """A render task's event: its artefacts stored (render_state done), or failed; a render
        whose worker died is queued again (the next worker plans again and renders)."""
        if isinstance(msg, Progress):
            return
        job_id = self.rendering.pop(msg.task_id)
        if isinstance(msg, Done) and isinstance(msg.output, JobOutput):
            self.store.rendered(job_id, [(x.name, x.media_type, x.data) for x in msg.output.artefacts], self.server_id)
        elif isinstance(msg, Lost):
            self.renders.append(Task(msg.task_id + "+", job_id, "render", self._render_input(job_id)))
        else:
            log.warning("job %s: rendering its plots failed: %s", job_id, getattr(msg, "error", msg))
            self.store.rendered(job_id, [], self.server_id, ok=False)

    def _render_input(self, job_id: str) -> dict[str, Any]:
        j = self.store.get(job_id)
        return j.input if j is not None else {}

    def _output(self, a: _Active, msg: Done) -> None:
        out = msg.output
        if isinstance(out, JobOutput):
            arts = [(x.name, x.media_type, x.data) for x in out.artefacts]
            later = a.kind == "plan"  # its plots and report: a render task after the job succeeded
            if self.store.succeed(a.job_id, out.summary, arts, claimed_by=self.server_id, render_pending=later,
                                  lease_s=self.lease_s) and later:
                self.renders.append(Task(f"{a.job_id}.{a.attempt}.render", a.job_id, "render", a.payload))
            self._drop(a)
        elif isinstance(out, MapAnchorOutput):
            self._map_anchor(a, out)
        else:
            self._map_chunk(a, out)

    def _map_anchor(self, a: _Active, anchor: MapAnchorOutput) -> None:
        p = a.payload
        if not anchor.success:
            self._finish_error(a, error_dict("unreachable", f"stiffness map: {anchor.message}", "center_mm"))
            return
        a.anchor = anchor
        from planner.stiffness_map import tiles
        n = p["points_per_side"]
        for box in tiles(n, int(p.get("tile", 0))):  # one task per tile (service.maps)
            a.pending.append(Task(f"{a.job_id}.{a.attempt}.{box[0] * n + box[2]}", a.job_id, "map_chunk",
                                  {**p, "anchor": anchor.to_payload(), "box": list(box)}))
        a.n_tasks = 1 + len(a.pending)
        self.store.set_progress(a.job_id, "grid", 1.0 / a.n_tasks, claimed_by=self.server_id)

    def _map_chunk(self, a: _Active, chunk: MapChunkOutput) -> None:
        a.chunks[chunk.first] = chunk
        done = 1 + len(a.chunks)
        if a.pending or a.running:
            self.store.set_progress(a.job_id, "grid", done / a.n_tasks, claimed_by=self.server_id)
            return
        from service.maps import assemble_map
        assert a.anchor is not None
        summary, artefacts = assemble_map(a.payload, a.anchor.to_payload(),
                                          [a.chunks[k].tile for k in sorted(a.chunks)])
        self.store.succeed(a.job_id, summary, artefacts, claimed_by=self.server_id)
        self._drop(a)

    def _cancellations(self) -> None:
        try:
            ids = self.store.cancel_requested(claimed_by=self.server_id)
        except Exception:  # noqa: BLE001 - the store is momentarily busy; next round
            return
        for job_id in ids:
            a = self.active.get(job_id)
            if a is None:  # this server's in the store but no longer here (e.g. lost): stop it there
                self.store.fail(job_id, error_dict("cancelled", "cancelled"), state="cancelled",
                                claimed_by=self.server_id)
            elif not a.cancelling:
                self._cancel_job(a)

    def _cancel_job(self, a: _Active) -> None:
        a.cancelling = True
        a.pending.clear()
        a.t_cancel = time.monotonic()
        if not a.running:
            self._finish_cancelled(a)
            return
        for tid in list(a.running):
            self.backend.cancel(tid)

    def _finish_cancelled(self, a: _Active) -> None:
        self.store.fail(a.job_id, error_dict("cancelled", "cancelled by the client"), state="cancelled",
                        claimed_by=self.server_id)
        self._drop(a)

    def _finish_error(self, a: _Active, body: dict[str, Any]) -> None:
        self.store.fail(a.job_id, body, claimed_by=self.server_id)
        for tid in list(a.running):
            self.backend.cancel(tid)
        self._drop(a)

    def _drop(self, a: _Active) -> None:
        self.active.pop(a.job_id, None)
        self._wake.set()
