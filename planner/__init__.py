"""Path input, redundancy resolution, smoothing and time parameterisation.

``planner.plan_path(path, robot, settings)`` is the Python entry point (lazy import, so that
``planner.paths`` stays light).
"""

__all__ = ["plan_path", "PlanSettings", "PlanResult", "Planner"]


def __getattr__(name):
    if name in __all__:
        from planner import plan
        return getattr(plan, name)
    raise AttributeError(name)
