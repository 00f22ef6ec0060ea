"""Process start-up of the command line: fewer garbage collections, and numpy submodules that no
command uses loaded lazily.

:func:`tune_gc`: a cold ``stiffplan plan`` creates millions of objects while it imports ~1,100
modules and builds its models, and with CPython's default thresholds (700, 10, 10) it ran 231
collections that found almost nothing to free: 0.07-0.12 s of the command (measured with
``gc.callbacks``). With mypy's thresholds (200,000, 30, 30; mypy/main.py, "otherwise we can spend
a large fraction of cpu in gc") it ran none. Collection still happens, only less often; the
memory a plan holds is numpy arrays, which reference counting frees.

scipy 1.15 vendors ``array_api_compat``, whose numpy namespace runs ``from numpy import *``
(scipy/_lib/array_api_compat/numpy/__init__.py). numpy 2.x lists its submodules in ``__all__`` and
imports each one on first attribute access, so that star import, run by the first ``import scipy.*``,
executes numpy.f2py (its Fortran grammar tables), numpy.testing (unittest), numpy.ma and a few
others. Measured here: ``import scipy.optimize, scipy.interpolate`` after numpy took 0.27-0.35 s,
and 0.15-0.18 s with those submodules deferred (best of 3 each, bytecode cached) -- 0.1-0.15 s of
every cold command, for modules no plan or simulation calls.

:func:`defer_numpy_submodules` puts stand-ins built by :class:`importlib.util.LazyLoader` into
``sys.modules`` for them: the star import binds the stand-ins without executing them, and the first
attribute access anywhere (``np.testing.assert_allclose``, ``np.ma.masked_array``) executes the real
module in place, so behaviour is unchanged and only the time of loading moves. Only the command
line calls it: a library imported by somebody's program does not rearrange that program's modules.

Python 3.11's LazyLoader is not safe when two threads touch a stand-in for the first time at once;
the command line does that from one thread (3.12 added a lock).
"""
from __future__ import annotations

import gc
import importlib.util
import platform
import sys

GC_THRESHOLDS = (200_000, 30, 30)  # generation 0, 1, 2 (mypy's)

# numpy submodules reached only through ``from numpy import *`` in a stiffplan command (numpy.random,
# numpy.linalg and numpy.fft are used and stay eager)
DEFERRED = ("numpy.f2py", "numpy.testing", "numpy.ma", "numpy.polynomial", "numpy.char", "numpy.rec",
            "numpy.ctypeslib")


def tune_gc(thresholds: tuple[int, int, int] = GC_THRESHOLDS) -> None:
    """Collect garbage less often (see the module docstring); CPython only."""
    if platform.python_implementation() == "CPython":
        gc.set_threshold(*thresholds)


def defer_numpy_submodules(names: tuple[str, ...] = DEFERRED) -> list[str]:
    """Register a lazily executed module for each of ``names`` that is not imported yet and
    return the names registered (none once scipy or anything else has imported them)."""
    import numpy

    placed = []
    for name in names:
        if name in sys.modules:
            continue
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            continue
        spec.loader = importlib.util.LazyLoader(spec.loader)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)  # LazyLoader: records the spec, runs nothing yet
        # numpy's module __getattr__ would import the submodule; the attribute makes it return the stand-in
        setattr(numpy, name.rpartition(".")[2], module)
        placed.append(name)
    return placed
