"""The Dask backend: tasks on a ``distributed`` cluster (``--dask-scheduler ADDRESS``).

Cancellation through a distributed Event checked by the task's cancel callback (at most every
0.25 s: one scheduler round trip), progress through a distributed Queue, warm planners in each
Dask worker process (the module caches of service.tasks). A task's outcome travels back as the
future's result: a :class:`~service.executors.messages.Done`, :class:`Failed` or :class:`Stopped`.
"""
from __future__ import annotations

import os
import time
import uuid
from typing import Any

from service.executors.messages import Done, Event, Failed, Progress, Stopped, Task, error_of

PROGRESS_QUEUE = "stiffplan-progress"


def _cancel_event_name(job_id: str) -> str:
    return f"stiffplan-cancel-{job_id}"


def _dask_run(task: Task) -> Done | Failed | Stopped:
    """A task on a Dask worker; its outcome as a message."""
    from distributed import Event as DEvent
    from distributed import Queue

    from dynamics.errors import Cancelled
    from service import tasks
    ev = DEvent(_cancel_event_name(task.job_id))
    q = Queue(PROGRESS_QUEUE)
    last: list[Any] = [0.0, 0.0, False]

    def progress(stage: str, fraction: float) -> None:
        t = time.monotonic()
        if t - last[0] >= 0.5:
            last[0] = t
            try:
                q.put(Progress(task.id, str(stage), float(fraction)), timeout=1)
            except Exception:  # noqa: BLE001 - progress is best effort
                pass

    def cancel() -> bool:
        t = time.monotonic()
        if not last[2] and t - last[1] >= 0.25:
            last[1] = t
            last[2] = ev.is_set()
        return bool(last[2])

    try:
        return Done(task.id, tasks.run_task(task.kind, task.payload, progress=progress, cancel=cancel,
                                            job_id=task.job_id))
    except Cancelled:
        return Stopped(task.id)
    except Exception as e:  # noqa: BLE001 - transported as the job's error
        return Failed(task.id, error_of(e))


def _dask_warm() -> int:
    from service import tasks
    tasks.warm_up()
    return os.getpid()


class DaskBackend:
    """Tasks on a Dask distributed cluster (scheduler address or an existing Client)."""

    def __init__(self, address: Any, warm: bool = True):
        self.address = address
        self.warm = warm
        self.client: Any = None
        self.futures: dict[str, tuple[Any, Task]] = {}  # task id -> (future, task)
        self._ready = False
        self._cancelled: list[str] = []
        self._last_progress = 0.0
        self._nthreads, self._nthreads_at = 0, -1e9

    def start(self) -> None:
        from distributed import Client, Queue
        self.client = self.address if hasattr(self.address, "submit") else Client(self.address, timeout=30)
        self.queue = Queue(PROGRESS_QUEUE, client=self.client)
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

    def describe(self) -> dict[str, Any]:
        return {"backend": "dask", "scheduler": str(self.client.scheduler.address) if self.client else None,
                "workers": len(self.client.nthreads()) if self.client else 0, "busy": len(self.futures)}

    def submit(self, task: Task) -> None:
        fut = self.client.submit(_dask_run, task, pure=False,
                                 key=f"stiffplan-{task.kind}-{task.id}-{uuid.uuid4().hex[:8]}")
        self.futures[task.id] = (fut, task)

    def cancel(self, task_id: str) -> None:
        from distributed import Event as DEvent
        if task_id in self.futures:
            fut, task = self.futures[task_id]
            DEvent(_cancel_event_name(task.job_id), client=self.client).set()
            fut.cancel()
            self._cancelled.append(task_id)

    def poll(self, timeout: float) -> list[Event]:
        from distributed import wait as dask_wait
        out: list[Event] = []
        for tid in self._cancelled:
            if self.futures.pop(tid, None) is not None:
                out.append(Stopped(tid))
        self._cancelled = []
        t = time.monotonic()
        if t - self._last_progress >= 0.5 and self.futures:  # progress: one scheduler round trip per 0.5 s
            self._last_progress = t
            try:
                n = self.queue.qsize()
                items = self.queue.get(batch=n) if n else []
            except Exception:  # noqa: BLE001 - progress is best effort
                items = []
            out.extend(p for p in items if isinstance(p, Progress) and p.task_id in self.futures)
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
                    out.append(fut.result())
                except Exception as e:  # noqa: BLE001 - lost worker, cancelled future, ...
                    out.append(Failed(tid, error_of(e)))
        return out

    def close(self) -> None:
        if self.client is not None and not hasattr(self.address, "submit"):
            self.client.close()
