"""The HTTP API of the planning service (FastAPI, versioned under /v1; OpenAPI at /openapi.json).

A package with one module per job, after FastAPI's full-stack template:

- :mod:`service.api.app`: ``create_app`` (the lifespan opening the store and starting the executor,
  middleware, the routers);
- :mod:`service.api.deps`: the dependencies every route takes (settings, store, executor, the
  caller's key);
- :mod:`service.api.errors`: the error type and the handlers (``{"code", "message", "field", "line"}``);
- :mod:`service.api.schemas`: the request and response models (the job itself is
  :class:`service.jobs.Job`, the store's model);
- :mod:`service.api.jobs`: reading, creating and cancelling jobs, shared by the job routers;
- :mod:`service.api.checks`: the cheap checks of a plan request before it is queued;
- :mod:`service.api.middleware`: the body limit;
- :mod:`service.api.routes`: one router per resource (plans, batches, simulations, stiffness maps,
  stiffness, robots, health, the web page).
"""
from service.api.app import create_app

__all__ = ["create_app"]
