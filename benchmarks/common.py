"""Pieces shared by the benchmark scripts (each runs as ``python benchmarks/<name>.py``, which
puts this folder first on ``sys.path``)."""
from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from dynamics.description import RobotDescription
from planner.paths import ToolPath, discretise, load_path
from planner.plan import PlanSettings, plan_path
from planner.result import PlanResult
from planner.warm import Planner

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "paths" / "thesis_line.csv"


def command_env(**set_vars: str) -> dict[str, str]:
    """The environment of a command as a user starts it, plus ``set_vars``: this process's
    without PYTHONDONTWRITEBYTECODE (this sandbox sets it; Python caches the modules' bytecode by
    default) and without the BLAS thread variables (a benchmark may set them for its own process; a
    command runs with the BLAS threads its user's environment asks for)."""
    drop = ("PYTHONDONTWRITEBYTECODE",) + BLAS_THREAD_VARIABLES
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env.update(set_vars)
    return env


def best_of(n: int, f: Callable[[], object]) -> float:
    """Smallest wall time [s] of n calls of f()."""
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def warm_example_plans(robot: RobotDescription) -> Iterator[tuple[str, PlanSettings, ToolPath, Planner, PlanResult]]:
    """(label, settings, waypoints, warm Planner, its first plan) of the example path at the
    default 1 mm spacing (201 waypoints) and at 0.1 mm (2001 waypoints), seed 0."""
    for label, settings in (("201 waypoints (1 mm)", PlanSettings(seed=0)),
                            ("2001 waypoints (0.1 mm)", PlanSettings(seed=0, spacing=1e-4))):
        wp = discretise(load_path(EXAMPLE), settings.spacing, settings.angle_spacing)
        planner = Planner(robot, settings.resolution())
        first = plan_path(wp, robot, settings, planner=planner, discretised=True)
        assert first.success, first.message
        yield label, settings, wp, planner, first
