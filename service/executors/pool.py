"""The worker pool: N spawned worker processes with warm planners (``--workers N``).

Each worker process runs :func:`worker_main`: it warms up (a 2 mm plan: service.tasks.warm_up),
says :class:`~service.executors.messages.Ready`, then runs one :class:`Task` at a time and sends
:class:`Progress`, then :class:`Done` / :class:`Failed` / :class:`Stopped`, over its pipe.
Cancellation sets the worker's event, which the task checks cooperatively (between waypoints,
after every solver call and between the steps of the other stages: dynamics.interrupt.cancellable),
so the worker stays alive and warm; only a worker that has not stopped :data:`CANCEL_GRACE_S` later
is terminated and replaced. A worker that dies on its own reports its task :class:`Lost` (the job is
retried like one whose server died). A replacement takes no task before it is warm (Ready).
Workers die with the server (PR_SET_PDEATHSIG and a parent check). Processes, not threads:
planning is CPU-bound Python.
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
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as mp_wait
from multiprocessing.context import SpawnContext
from multiprocessing.synchronize import Event as EventType
from typing import Any

from service.executors.messages import Done, Event, Failed, Lost, Progress, Ready, Stop, Stopped, Task, error_of

log = logging.getLogger("stiffplan.service")

CANCEL_GRACE_S = 2.0  # cooperative cancellation window before a worker process is terminated
PROGRESS_INTERVAL_S = 0.2


def _die_with_parent() -> None:
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except OSError:  # pragma: no cover - not Linux
        pass


def worker_main(conn: Connection, cancel_event: EventType, warm: bool) -> None:
    """Loop of one worker process: receive a Task (or Stop), send Progress and the task's outcome."""
    _die_with_parent()
    # one thread per worker: the pool is the parallelism (BLAS threads would oversubscribe the cores)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    ppid = os.getppid()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C goes to the server, which stops us
    from dynamics.errors import Cancelled, StiffplanError
    from service import tasks
    send_lock = threading.Lock()

    def send(msg: Event | Ready) -> None:
        with send_lock:
            conn.send(msg)

    if warm:
        try:
            tasks.warm_up()
        except Exception as e:  # noqa: BLE001 - a failed warm-up only costs the first job time
            log.warning("warm-up failed: %s", e)
    send(Ready(os.getpid()))
    while True:
        try:
            if not conn.poll(1.0):
                if os.getppid() != ppid:
                    return
                continue
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if not isinstance(msg, Task):
            return
        task = msg
        last: list[Any] = [0.0, None]

        def progress(stage: str, fraction: float, tid: str = task.id, last: list[Any] = last) -> None:
            t = time.monotonic()
            if t - last[0] >= PROGRESS_INTERVAL_S or fraction >= 1.0 or stage != last[1]:
                last[0], last[1] = t, stage
                send(Progress(tid, str(stage), float(fraction)))

        def cancel() -> bool:
            return cancel_event.is_set() or os.getppid() != ppid

        try:
            send(Done(task.id, tasks.run_task(task.kind, task.payload, progress=progress, cancel=cancel,
                                              job_id=task.job_id)))
        except Cancelled:
            send(Stopped(task.id))
        except StiffplanError as e:
            send(Failed(task.id, error_of(e)))
        except Exception as e:  # noqa: BLE001 - reported as the job's error, the worker lives on
            log.exception("task %s failed", task.id)
            send(Failed(task.id, error_of(e)))


class _Worker:
    """The pool's handle on one worker process: its pipe, cancel event and current task."""

    def __init__(self, ctx: SpawnContext, warm: bool):
        self.conn, child = ctx.Pipe()
        self.cancel_event = ctx.Event()
        self.proc = ctx.Process(target=worker_main, args=(child, self.cancel_event, warm), daemon=True,
                                name="stiffplan-worker")
        self.proc.start()
        child.close()
        self.task: Task | None = None
        self.recent: collections.deque[str] = collections.deque(maxlen=8)  # job ids it ran (kept plans)
        self.ready = False
        self.deadline: float | None = None

    def stop(self, hard: bool = False) -> None:
        if not hard:
            try:
                self.conn.send(Stop())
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

    def _idle(self) -> list[_Worker]:
        """Workers that are warm and free (a starting or replacement worker takes no task yet)."""
        return [w for w in self.workers if w.ready and w.task is None]

    def capacity(self) -> int:
        return len(self._idle())

    def ready(self) -> bool:
        return any(w.ready for w in self.workers)

    def describe(self) -> dict[str, Any]:
        return {"backend": "processes", "workers": self.n, "warm": sum(w.ready for w in self.workers),
                "busy": sum(w.task is not None for w in self.workers)}

    def submit(self, task: Task) -> None:
        idle = self._idle()
        w = next((w for w in idle if task.job_id in w.recent), idle[0])  # a render: where its plan is kept
        w.recent.append(task.job_id)
        w.cancel_event.clear()
        w.task, w.deadline = task, None
        w.conn.send(task)

    def cancel(self, task_id: str) -> None:
        for w in self.workers:
            if w.task is not None and w.task.id == task_id and w.deadline is None:
                w.cancel_event.set()
                w.deadline = time.monotonic() + CANCEL_GRACE_S

    def poll(self, timeout: float) -> list[Event]:
        out: list[Event] = []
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
                w = conns[obj]  # type: ignore[index]
                try:
                    while w.conn.poll():
                        out.extend(self._message(w, w.conn.recv()))
                except (EOFError, OSError):
                    dead.add(w)
            else:
                dead.add(sentinels[obj])  # type: ignore[index]
        now = time.monotonic()
        for i, w in enumerate(self.workers):
            if w in dead or not w.proc.is_alive():
                if w.task is not None:
                    tid = w.task.id
                    if w.deadline is not None:
                        out.append(Stopped(tid))
                    else:
                        out.append(Lost(tid, f"the worker process stopped (exit code {w.proc.exitcode}) "
                                             "while running this job"))
                w.stop(hard=True)
                self.workers[i] = _Worker(self.ctx, self.warm)
            elif w.task is not None and w.deadline is not None and now >= w.deadline:
                tid = w.task.id
                log.info("terminating worker %s: task %s did not stop within %.1f s", w.proc.pid, tid,
                         CANCEL_GRACE_S)
                w.stop(hard=True)
                self.workers[i] = _Worker(self.ctx, self.warm)
                out.append(Stopped(tid))
        return out

    def _message(self, w: _Worker, msg: Event | Ready) -> list[Event]:
        if isinstance(msg, Ready):
            w.ready = True
            return []
        if w.task is None or w.task.id != msg.task_id:
            return []
        if not isinstance(msg, Progress):
            w.task, w.deadline = None, None
        return [msg]

    def close(self) -> None:
        for w in self.workers:
            w.stop()
        self.workers = []
