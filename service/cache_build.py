"""Compiling a robot's model Functions on request: what ``stiffplan cache build`` and ``stiffplan
serve`` (before it starts answering) call.

:func:`build_functions` asks the process's :class:`dynamics.function_source.FunctionSource` for
every Function a plan of the robot uses -- the symbolic model's evaluators (stiffness, legs, leg
Jacobian, singularity: seconds of gcc) and, unless ``only_model``, the planner's NLPs and their
Newton-step functions (minutes of gcc and 1.3-1.5 GB per job for the IWR) and the simulation's
closed-loop block of the default controller and its plant step (planner.validate.simulation_functions,
gcc -O2: both in 39 s at two jobs and load 15 here, 193 s at load 20-24) -- and then compiles
those not on disk yet (dynamics.function_source: bounded parallel gcc jobs, the size cap).
"""
from __future__ import annotations

from collections.abc import Callable

from dynamics.description import RobotDescription
from dynamics.errors import InputError
from dynamics.function_source import BuildResult, function_source


def build_functions(robot: RobotDescription, index: str = "min-eig", only_model: bool = False, jobs: int = 1,
                    progress: Callable[[int, int, str], None] | None = None) -> BuildResult:
    """Compile the robot's model Functions missing from the cache directory (see the module
    docstring); ``progress(done, total, name)`` after each library. InputError when the cache
    is off or ``jobs`` < 1; dynamics.function_source.BuildError when compiling fails."""
    from stiffness.symbolic import FUNCTION_OUTPUTS, SymbolicModel
    source = function_source()
    if not source.enabled:
        raise InputError("the cache is disabled (STIFFPLAN_CACHE_DIR=off): set it to a directory to compile into",
                         field="STIFFPLAN_CACHE_DIR")
    if jobs < 1:
        raise InputError(f"--jobs: {jobs} must be >= 1 (each gcc job on the IWR's NLP takes 1.3-1.5 GB)",
                         field="--jobs")
    if only_model:
        sym = SymbolicModel(robot)
        for name in FUNCTION_OUTPUTS:
            sym.compiled(name)
    else:
        from planner.warm import Planner
        from service.usecases import parse_plan_options, plan_settings
        settings = plan_settings(parse_plan_options({"index": index}), robot)
        planner = Planner(robot, settings.resolution())
        for name in FUNCTION_OUTPUTS:
            planner.symbolic.compiled(name)
        _ = planner.nlp.solver, planner.nlp.warm_solver
        locked = [robot.joint_names.index(n) for n in settings.locked]
        free = tuple(k for k in range(robot.n_serial) if k not in locked)
        planner.nlp.hessian_free(free)  # the Newton step's Hessian with the default locked joints
        from planner.validate import simulation_functions
        simulation_functions(robot)  # the closed-loop simulation's block and plant step (dynamics.simulate)
    return source.build(jobs=jobs, progress=progress)
