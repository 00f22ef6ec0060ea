"""Warm planners: the built model and solvers of one robot, reused across paths.

Building a planner costs a few tenths of a second when its Functions must be built from SX
graphs (the symbolic model, the NLP and its derivative Functions); when every compiled library is
in the on-disk cache (dynamics.function_source) it loads them by keys that need no graph, and builds
no graph at all (~0.01 s). A plan on a warm planner does not pay either again. :class:`PlannerCache` keeps built
planners keyed by the robot description's SHA-256 and the settings that change the model
(:meth:`planner.settings.PlanSettings.resolution`).

Thread-safety: a :class:`Planner` is NOT safe to use from two threads at once (its evaluators
count evaluations and cache batch maps; IPOPT solver objects hold state). The cache hands a
planner to one caller at a time: :meth:`PlannerCache.checkout` is a context manager that takes a
free planner for the key (or builds one) and returns it to the pool on exit, so concurrent
callers with the same key get distinct planners. The cache itself is guarded by a lock.
"""
from __future__ import annotations

import logging
import threading
from contextlib import contextmanager
from collections.abc import Iterator

from dynamics.description import RobotDescription
from dynamics.hybrid import HybridKinematics
from planner.evaluator import IndexEvaluator, ResolutionSettings
from planner.nlp import NLPRefiner
from planner.smoothing import leg_jacobian_function
from stiffness.model import StiffnessModel
from stiffness.symbolic import SymbolicModel

log = logging.getLogger(__name__)


class Planner:
    """Holds the compiled model and solvers for one robot and resolution settings."""

    def __init__(self, robot: RobotDescription, settings: ResolutionSettings | None = None,
                 symbolic: SymbolicModel | None = None):
        self.robot = robot
        self.res_settings = settings if settings is not None else ResolutionSettings()
        self.symbolic = symbolic if symbolic is not None else SymbolicModel(robot)
        self.model = StiffnessModel(robot, self.symbolic)
        self.ev = IndexEvaluator(robot, self.res_settings, self.model)
        self.nlp = NLPRefiner(self.ev)
        self.kin = HybridKinematics(robot)
        self.legs_jac = leg_jacobian_function(self.symbolic)
        self._sweepers: list = []

    def sweepers(self, threads: int) -> list:
        """(evaluator, solver) per sweep direction: shared when serial, one each for threads."""
        if threads <= 1:
            return [(self.ev, self.nlp), (self.ev, self.nlp)]
        if not self._sweepers:
            for _ in range(2):
                e = IndexEvaluator(self.robot, self.res_settings, StiffnessModel(self.robot, self.symbolic))
                self._sweepers.append((e, NLPRefiner(e)))
        return self._sweepers

    @property
    def nfev(self) -> int:
        return self.ev.nfev + sum(e.nfev for e, _ in self._sweepers)

    def matches(self, robot: RobotDescription, settings: ResolutionSettings) -> bool:
        """Whether this planner serves that robot and resolution settings."""
        same_robot = self.robot is robot or (self.robot.provenance["sha256"] == robot.provenance["sha256"]
                                             and self.robot == robot)
        return same_robot and self.res_settings == settings


def cache_key(robot: RobotDescription, settings: ResolutionSettings) -> tuple:
    """(description SHA-256, resolution settings): what a built planner depends on."""
    sha = robot.provenance["sha256"] or repr(robot)
    return (sha, settings)


class PlannerCache:
    """Pool of warm planners keyed by :func:`cache_key` (see the module docstring)."""

    def __init__(self, max_per_key: int = 4):
        self.max_per_key = max_per_key
        self._free: dict[tuple, list[Planner]] = {}
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    @contextmanager
    def checkout(self, robot: RobotDescription, settings: ResolutionSettings) -> Iterator[Planner]:
        key = cache_key(robot, settings)
        with self._lock:
            pool = self._free.setdefault(key, [])
            planner = pool.pop() if pool else None
            if planner is not None:
                self.hits += 1
            else:
                self.misses += 1
        if planner is not None:
            log.info("planner cache hit for %s (%s)", robot.name, settings.index.name)
        else:
            log.info("planner cache miss for %s (%s): building", robot.name, settings.index.name)
            planner = Planner(robot, settings)
        try:
            yield planner
        finally:
            with self._lock:
                pool = self._free.setdefault(key, [])
                if len(pool) < self.max_per_key:
                    pool.append(planner)
