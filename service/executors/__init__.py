"""Where jobs run: a pool of worker processes with warm planners, or a Dask cluster.

- :mod:`service.executors.messages`: the typed messages the parts exchange (tasks, events, outputs);
- :mod:`service.executors.pool`: :class:`ProcessBackend`, spawned worker processes (``--workers N``);
- :mod:`service.executors.dask_backend`: :class:`DaskBackend`, a ``distributed`` cluster
  (``--dask-scheduler ADDRESS``);
- :mod:`service.executors.supervisor`: :class:`Supervisor`, the server's thread that claims jobs,
  hands their tasks to a backend and records the outcome in the job store.
"""
from service.executors.dask_backend import DaskBackend
from service.executors.pool import ProcessBackend
from service.executors.supervisor import Backend, Supervisor

__all__ = ["Backend", "DaskBackend", "ProcessBackend", "Supervisor"]
