"""Where jobs run: a pool of worker processes with warm planners, or a Dask cluster.

A :class:`Supervisor` thread in the server process owns all job-store writes of running jobs:
it claims queued jobs, splits them into tasks (a plan is one task; a stiffness map is one anchor
task, then chunks of grid points), hands the tasks to a backend and records progress, results,
errors and cancellations.

Backends:
- :class:`ProcessBackend`: N spawned worker processes (``--workers N``); each keeps its warm
  planners between jobs. Cancellation sets the worker's event (checked by the planner between
  waypoints); a worker that has not stopped 0.5 s later is terminated and replaced, so a DELETE
  takes effect within a second. Workers die with the server (PR_SET_PDEATHSIG and a parent check).
- :class:`DaskBackend`: tasks go to a ``distributed`` cluster (``--dask-scheduler ADDRESS``);
  cancellation through a distributed Event checked between waypoints, progress through a
  distributed Queue, warm planners in each Dask worker process (module caches of service.tasks).

ASSUMPTION: one server process per database (start-up recovery requeues every ``running`` job).
"""
from __future__ import annotations

import collections
import ctypes
import logging
import multiprocessing as mp
import os
import signal
import threading
import time
import uuid
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as mp_wait
from multiprocessing.synchronize import Event as EventType
from typing import Any

from service.errors import error_dict
from service.store import JobStore

log = logging.getLogger("stiffplan.service")

CANCEL_GRACE_S = 0.5  # cooperative cancellation window before a worker process is terminated
PROGRESS_INTERVAL_S = 0.2


@dataclass
class Task:
    id: str
    job_id: str
    kind: str
    payload: dict


def error_of(exc: BaseException) -> dict:
    """A JSON error body for an exception raised by a task."""
    from dynamics.errors import StiffplanError
    if isinstance(exc, StiffplanError):
        from service.errors import error_body
        return error_body(exc)
    return error_dict("internal_error", f"{type(exc).__name__}: {exc}")


# ----------------------------------------------------------------------------- worker process

def _die_with_parent() -> None:
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except OSError:  # pragma: no cover - not Linux
        pass


def worker_main(conn: Connection, cancel_event: EventType, warm: bool) -> None:
    """Loop of one worker process: receive (task id, kind, payload), send progress and result."""
    _die_with_parent()
    # one thread per worker: the pool is the parallelism (BLAS threads would oversubscribe the cores)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ppid = os.getppid()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the server, which stops us
    from dynamics.errors import Cancelled, StiffplanError
    from service import tasks
    send_lock = threading.Lock()

    def send(msg):
        with send_lock:
            conn.send(msg)

    if warm:
        try:
            tasks.warm_up()
        except Exception as e:  # noqa: BLE001 - a failed warm-up only costs the first job time
            log.warning("warm-up failed: %s", e)
    send(("ready", os.getpid()))
    while True:
        try:
            if not conn.poll(1.0):
                if os.getppid() != ppid:
                    return
                continue
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        tid, kind, payload = msg
        last = [0.0, None]

        def progress(stage, fraction, tid=tid, last=last):
            t = time.monotonic()
            if t - last[0] >= PROGRESS_INTERVAL_S or fraction >= 1.0 or stage != last[1]:
                last[0], last[1] = t, stage
                send(("progress", tid, str(stage), float(fraction)))

        def cancel():
            return cancel_event.is_set() or os.getppid() != ppid

        try:
            result = tasks.run_task(kind, payload, progress=progress, cancel=cancel)
            send(("done", tid, result))
        except Cancelled:
            send(("cancelled", tid))
        except StiffplanError as e:
            send(("error", tid, error_of(e)))
        except Exception as e:  # noqa: BLE001 - reported as the job's error, the worker lives on
            log.exception("task %s failed", tid)
            send(("error", tid, error_of(e)))


class _Worker:
    def __init__(self, ctx, warm: bool):
        self.conn, child = ctx.Pipe()
        self.cancel_event = ctx.Event()
        self.proc = ctx.Process(target=worker_main, args=(child, self.cancel_event, warm), daemon=True,
                                name="stiffplan-worker")
        self.proc.start()
        child.close()
        self.task: Task | None = None
        self.ready = False
        self.deadline: float | None = None

    def stop(self, hard: bool = False) -> None:
        if not hard:
            try:
                self.conn.send(None)
            except OSError:
                pass
            self.proc.join(1.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(1.0)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(1.0)
        self.conn.close()


class ProcessBackend:
    """A fixed pool of spawned worker processes (processes: planning is CPU-bound Python)."""

    def __init__(self, n_workers: int, warm: bool = True):
        if n_workers < 1:
            raise ValueError(f"--workers: {n_workers} must be >= 1")
        self.n = n_workers
        self.warm = warm
        self.ctx = mp.get_context("spawn")
        self.workers: list[_Worker] = []

    def start(self) -> None:  # called from the supervisor thread (PDEATHSIG follows the creating thread)
        self.workers = [_Worker(self.ctx, self.warm) for _ in range(self.n)]

    def capacity(self) -> int:
        return sum(1 for w in self.workers if w.task is None)

    def ready(self) -> bool:
        return any(w.ready for w in self.workers)

    def describe(self) -> dict:
        return {"backend": "processes", "workers": self.n, "warm": sum(w.ready for w in self.workers),
                "busy": sum(w.task is not None for w in self.workers)}

    def submit(self, task: Task) -> None:
        w = next(w for w in self.workers if w.task is None)
        w.cancel_event.clear()
        w.task, w.deadline = task, None
        w.conn.send((task.id, task.kind, task.payload))

    def cancel(self, task_id: str) -> None:
        for w in self.workers:
            if w.task is not None and w.task.id == task_id and w.deadline is None:
                w.cancel_event.set()
                w.deadline = time.monotonic() + CANCEL_GRACE_S

    def poll(self, timeout: float) -> list[tuple]:
        out: list[tuple] = []
        conns = {w.conn: w for w in self.workers}
        sentinels = {w.proc.sentinel: w for w in self.workers}
        t_end = time.monotonic() + timeout
        deadlines = [w.deadline for w in self.workers if w.deadline is not None]
        if deadlines:
            t_end = min(t_end, min(deadlines))
        ready = mp_wait(list(conns) + list(sentinels), max(0.0, t_end - time.monotonic()))
        dead = set()
        for obj in ready:
            if obj in conns:
                w = conns[obj]
                try:
                    while w.conn.poll():
                        out.extend(self._message(w, w.conn.recv()))
                except (EOFError, OSError):
                    dead.add(w)
            else:
                dead.add(sentinels[obj])
        now = time.monotonic()
        for i, w in enumerate(self.workers):
            if w in dead or not w.proc.is_alive():
                if w.task is not None:
                    tid = w.task.id
                    if w.deadline is not None:
                        out.append(("cancelled", tid))
                    else:
                        out.append(("error", tid, error_dict(
                            "worker_died", f"the worker process stopped (exit code {w.proc.exitcode}) "
                                           "while running this task")))
                w.stop(hard=True)
                self.workers[i] = _Worker(self.ctx, self.warm)
            elif w.task is not None and w.deadline is not None and now >= w.deadline:
                tid = w.task.id
                log.info("terminating worker %s: task %s did not stop within %.1f s", w.proc.pid, tid,
                         CANCEL_GRACE_S)
                w.stop(hard=True)
                self.workers[i] = _Worker(self.ctx, self.warm)
                out.append(("cancelled", tid))
        return out

    def _message(self, w: _Worker, msg) -> list[tuple]:
        kind = msg[0]
        if kind == "ready":
            w.ready = True
            return []
        if kind == "progress":
            return [msg] if w.task is not None and w.task.id == msg[1] else []
        if w.task is not None and w.task.id == msg[1]:
            w.task, w.deadline = None, None
            return [msg]
        return []

    def close(self) -> None:
        for w in self.workers:
            w.stop()
        self.workers = []


# ----------------------------------------------------------------------------- Dask

def _dask_run(kind: str, payload: dict, job_id: str):
    """A task on a Dask worker; returns ("done", result) | ("error", body) | ("cancelled",)."""
    from distributed import Event, Queue
    from dynamics.errors import Cancelled
    from service import tasks
    ev = Event(f"stiffplan-cancel-{job_id}")
    q = Queue("stiffplan-progress")
    last = [0.0, 0.0, False]

    def progress(stage, fraction):
        t = time.monotonic()
        if t - last[0] >= 0.5:
            last[0] = t
            try:
                q.put((job_id, str(stage), float(fraction)), timeout=1)
            except Exception:  # noqa: BLE001 - progress is best effort
                pass

    def cancel():
        t = time.monotonic()
        if not last[2] and t - last[1] >= 0.25:
            last[1] = t
            last[2] = ev.is_set()
        return last[2]

    try:
        return ("done", tasks.run_task(kind, payload, progress=progress, cancel=cancel))
    except Cancelled:
        return ("cancelled",)
    except Exception as e:  # noqa: BLE001 - transported as the job's error
        return ("error", error_of(e))


def _dask_warm():
    from service import tasks
    tasks.warm_up()
    return os.getpid()


class DaskBackend:
    """Tasks on a Dask distributed cluster (scheduler address or an existing Client)."""

    def __init__(self, address: Any, warm: bool = True):
        self.address = address
        self.warm = warm
        self.client = None
        self.futures: dict[str, tuple] = {}  # task id -> (future, task)
        self._ready = False
        self._cancelled: list[str] = []
        self._last_progress = 0.0
        self._nthreads, self._nthreads_at = 0, -1e9

    def start(self) -> None:
        from distributed import Client
        self.client = self.address if hasattr(self.address, "submit") else Client(self.address, timeout=30)
        self.queue = __import__("distributed").Queue("stiffplan-progress", client=self.client)
        if self.warm:  # one warm-up task pinned to each worker present now
            self._warm = [self.client.submit(_dask_warm, workers=[w], allow_other_workers=False, pure=False,
                                             key=f"stiffplan-warm-{uuid.uuid4().hex[:8]}")
                          for w in self.client.scheduler_info(n_workers=-1)["workers"]]
        self._ready = True

    def capacity(self) -> int:
        t = time.monotonic()
        if self.client is not None and t - self._nthreads_at > 2.0:  # a scheduler round trip: cached 2 s
            self._nthreads, self._nthreads_at = sum(self.client.nthreads().values()), t
        return max(0, 2 * max(self._nthreads, 1) - len(self.futures))

    def ready(self) -> bool:
        return self._ready and bool(self.client.nthreads())

    def describe(self) -> dict:
        return {"backend": "dask", "scheduler": str(self.client.scheduler.address) if self.client else None,
                "workers": len(self.client.nthreads()) if self.client else 0, "busy": len(self.futures)}

    def submit(self, task: Task) -> None:
        fut = self.client.submit(_dask_run, task.kind, task.payload, task.job_id, pure=False,
                                 key=f"stiffplan-{task.kind}-{task.id}-{uuid.uuid4().hex[:8]}")
        self.futures[task.id] = (fut, task)

    def cancel(self, task_id: str) -> None:
        from distributed import Event
        if task_id in self.futures:
            fut, task = self.futures[task_id]
            Event(f"stiffplan-cancel-{task.job_id}", client=self.client).set()
            fut.cancel()
            self._cancelled.append(task_id)

    def poll(self, timeout: float) -> list[tuple]:
        from distributed import wait as dask_wait
        out: list[tuple] = []
        for tid in self._cancelled:
            if self.futures.pop(tid, None) is not None:
                out.append(("cancelled", tid))
        self._cancelled = []
        t = time.monotonic()
        if t - self._last_progress >= 0.5 and self.futures:  # progress: one scheduler round trip per 0.5 s
            self._last_progress = t
            try:
                n = self.queue.qsize()
                items = self.queue.get(batch=n) if n else []
            except Exception:  # noqa: BLE001 - progress is best effort
                items = []
            by_job = {task.job_id: tid for tid, (_, task) in self.futures.items()}
            out.extend(("progress", by_job[j], stage, frac) for j, stage, frac in items if j in by_job)
        if not out and self.futures:
            try:
                dask_wait([f for f, _ in self.futures.values()], timeout=timeout, return_when="FIRST_COMPLETED")
            except Exception:  # noqa: BLE001 - a timeout: nothing finished
                pass
        elif not self.futures:
            time.sleep(timeout)
        for tid, (fut, _task) in list(self.futures.items()):
            if fut.done():
                del self.futures[tid]
                try:
                    r = fut.result()
                except Exception as e:  # noqa: BLE001 - lost worker, cancelled future, ...
                    out.append(("error", tid, error_of(e)))
                    continue
                if r[0] == "done":
                    out.append(("done", tid, r[1]))
                elif r[0] == "cancelled":
                    out.append(("cancelled", tid))
                else:
                    out.append(("error", tid, r[1]))
        return out

    def close(self) -> None:
        if self.client is not None and not hasattr(self.address, "submit"):
            self.client.close()


# ----------------------------------------------------------------------------- supervisor

@dataclass
class _Active:
    job_id: str
    kind: str
    payload: dict
    pending: collections.deque = field(default_factory=collections.deque)
    running: set = field(default_factory=set)
    cancelling: bool = False
    n_tasks: int = 0
    anchor: dict | None = None
    chunks: dict = field(default_factory=dict)  # first -> chunk result
    t_cancel: float = 0.0


class Supervisor:
    """Runs the jobs of a JobStore on a backend; all writes of running jobs happen here."""

    def __init__(self, store: JobStore, backend: ProcessBackend | DaskBackend, poll_interval: float = 0.1):
        self.store = store
        self.backend = backend
        self.poll_interval = poll_interval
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
            requeued, failed = self.store.recover()
            if requeued or failed:
                log.warning("recovered after a restart: %d job(s) queued again, %d failed", len(requeued),
                            len(failed))
            self.backend.start()
        except BaseException as e:  # noqa: BLE001 - reported to start()
            self.start_error = e
            self._started.set()
            return
        self._started.set()
        try:
            while not self._stop.is_set():
                try:
                    self._dispatch()
                    for msg in self.backend.poll(self.poll_interval):
                        self._handle(msg)
                    self._cancellations()
                except Exception:  # noqa: BLE001 - e.g. the database is briefly unreachable: retry, never die
                    log.exception("supervisor round failed; retrying in 1 s")
                    self._stop.wait(1.0)
        finally:
            self.backend.close()

    def _scan_due(self) -> bool:
        t = time.monotonic()
        if self._wake.is_set() or t - self._last_scan >= 0.5:
            self._wake.clear()
            self._last_scan = t
            return True
        return False

    def _dispatch(self) -> None:
        while self.backend.capacity() > 0:
            task = self._next_pending()
            if task is None:
                break
            self._submit(task)
        if self.backend.capacity() <= 0 or not self._scan_due():
            return
        for job in self.store.queued(limit=max(self.backend.capacity(), 1) * 2):
            if self.backend.capacity() <= 0:
                break
            if job.id in self.active:
                continue
            claimed = self.store.claim(job.id)
            if claimed is None:
                continue
            a = _Active(claimed.id, claimed.kind, claimed.input)
            self.active[a.job_id] = a
            self._plan_tasks(a)
            while self.backend.capacity() > 0:
                task = self._next_pending()
                if task is None:
                    break
                self._submit(task)

    def _plan_tasks(self, a: _Active) -> None:
        if a.kind in ("plan", "simulation"):
            a.pending.append(Task(f"{a.job_id}.0", a.job_id, a.kind, a.payload))
        elif a.kind == "stiffness_map":
            a.pending.append(Task(f"{a.job_id}.anchor", a.job_id, "map_anchor", a.payload))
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

    def _handle(self, msg: tuple) -> None:
        kind, tid = msg[0], msg[1]
        job_id = self.task_job.get(tid)
        a = self.active.get(job_id) if job_id else None
        if kind == "progress":
            if a is not None and not a.cancelling:
                if a.kind in ("plan", "simulation"):
                    self.store.set_progress(job_id, msg[2], msg[3])
            return
        self.task_job.pop(tid, None)
        if a is None:
            return
        a.running.discard(tid)
        if kind == "cancelled" or a.cancelling:
            if a.cancelling and not a.running:
                self._finish_cancelled(a)
            elif kind == "cancelled":  # a task stopped on its own cancel check
                self._cancel_job(a)
            return
        if kind == "error":
            self._finish_error(a, msg[2])
            return
        result = msg[2]
        try:
            if a.kind in ("plan", "simulation"):
                summary, artefacts = result
                self.store.succeed(a.job_id, summary, artefacts)
                self._drop(a)
            else:
                self._map_result(a, tid, result)
        except Exception as e:  # noqa: BLE001 - a result that cannot be stored fails its job
            log.exception("storing the result of %s failed", tid)
            self._finish_error(a, error_dict("internal_error", f"storing the result failed: {e}"))

    def _map_result(self, a: _Active, tid: str, result: dict) -> None:
        p = a.payload
        if tid.endswith(".anchor"):
            if not result["success"]:
                self._finish_error(a, error_dict("unreachable", f"stiffness map: {result['message']}", "center_mm"))
                return
            a.anchor = result
            total = p["points_per_side"] ** 2
            size = max(1, int(p.get("chunk_size", 8)))
            for first in range(0, total, size):
                a.pending.append(Task(f"{a.job_id}.{first}", a.job_id, "map_chunk",
                                      {**p, "anchor": result, "first": first, "count": min(size, total - first)}))
            a.n_tasks = 1 + len(a.pending)
            self.store.set_progress(a.job_id, "grid", 1.0 / a.n_tasks)
            return
        a.chunks[result["first"]] = result
        done = 1 + len(a.chunks)
        if a.pending or a.running:
            self.store.set_progress(a.job_id, "grid", done / a.n_tasks)
            return
        from service.maps import assemble_map
        summary, artefacts = assemble_map(p, a.anchor, [a.chunks[k] for k in sorted(a.chunks)])
        self.store.succeed(a.job_id, summary, artefacts)
        self._drop(a)

    def _cancellations(self) -> None:
        try:
            ids = self.store.cancel_requested()
        except Exception:  # noqa: BLE001 - the store is momentarily busy; next round
            return
        for job_id in ids:
            a = self.active.get(job_id)
            if a is None:  # running in the store but not here (should not happen): stop it there
                self.store.fail(job_id, error_dict("cancelled", "cancelled"), state="cancelled")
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
        self.store.fail(a.job_id, error_dict("cancelled", "cancelled by the client"), state="cancelled")
        self._drop(a)

    def _finish_error(self, a: _Active, body: dict) -> None:
        self.store.fail(a.job_id, body)
        for tid in list(a.running):
            self.backend.cancel(tid)
        self._drop(a)

    def _drop(self, a: _Active) -> None:
        self.active.pop(a.job_id, None)
        self._wake.set()
