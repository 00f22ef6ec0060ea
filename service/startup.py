"""Process start-up of the command line: single-threaded BLAS, fewer garbage collections, numpy
submodules that no command uses loaded lazily, and the dataclasses' generated methods compiled
once, not per command.

:func:`single_threaded_blas`: the planner's linear algebra is on 6x6 to ~30x30 matrices (stiffness
matrices, KKT systems, batched small products), where OpenBLAS's worker threads only cost: they
start when numpy is imported and spin between calls. A cold ``stiffplan plan`` used 1.42 s of CPU
(user 1.17 + system 0.25) with them and 1.10 s (0.95 + 0.15) with one thread, at the same wall
time on an idle 2-core machine (six alternating runs each); on a busy one the spinning threads take
the other core. A variable the user has set is left as it is.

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

:func:`cache_dataclass_code`: Python 3.11's ``dataclasses`` writes each generated method
(``__init__``, ``__repr__``, ``__eq__``, ``__hash__``, frozen ``__setattr__``/``__delattr__``) as source
text and compiles it with ``exec`` when the class is defined. The modules ``stiffplan plan`` imports
define about 150 dataclasses (its own and those of pydantic, polars, typer and rich), and
``dataclasses._process_class`` took 90-105 ms of the imports, most of it compiling.
:class:`DataclassCodeCache` keeps the compiled code objects in one marshal file of the cache
directory (dynamics.cache_dir), keyed by the exact source text, as ``__pycache__`` keeps a module's
bytecode; a later command executes the cached code object instead of compiling the same text again
(same text, same code object, so the classes are the same). Measured here: 21-29 ms in
``_process_class`` with the file, and the imports' median 0.1 s lower over 10 alternating runs; the
file (about 0.7 MB) loads in 4 ms. It is trusted as ``__pycache__`` is, and as the compiled libraries
beside it are: whoever can write the cache directory can run code in the next command.

Python 3.11's LazyLoader is not safe when two threads touch a stand-in for the first time at once;
the command line does that from one thread (3.12 added a lock).
"""
from __future__ import annotations

import atexit
import dataclasses
import gc
import importlib.util
import logging
import marshal
import os
import platform
import sys
import types
from collections.abc import Mapping
from pathlib import Path

from dynamics.cache_dir import default_directory

log = logging.getLogger(__name__)

GC_THRESHOLDS = (200_000, 30, 30)  # generation 0, 1, 2 (mypy's)
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

# numpy submodules reached only through ``from numpy import *`` in a stiffplan command (numpy.random,
# numpy.linalg and numpy.fft are used and stay eager)
DEFERRED = ("numpy.f2py", "numpy.testing", "numpy.ma", "numpy.polynomial", "numpy.char", "numpy.rec",
            "numpy.ctypeslib")


def single_threaded_blas(variables: tuple[str, ...] = BLAS_THREAD_VARIABLES) -> list[str]:
    """Ask for one BLAS/OpenMP thread unless the user chose a number; call before numpy is
    imported (the libraries read the variables when they load). Returns the variables set."""
    placed = [v for v in variables if v not in os.environ]
    for v in placed:
        os.environ[v] = "1"
    return placed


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


# the dataclasses implementation whose exec calls the cache intercepts (3.12 still compiles each
# method with its own exec; 3.13 batches them, which would need its own check)
DATACLASS_CODE_VERSIONS = ((3, 11),)
DATACLASS_CODE_FILE = f"dataclass-code-{sys.implementation.cache_tag}-{importlib.util.MAGIC_NUMBER.hex()}.marshal"
DATACLASS_CODE_FILES = "dataclass-code-*.marshal"  # the files of every Python version (cache info, clear)
DATACLASS_CODE_MAX = 4096  # entries; above this the file keeps only what the last command used


class DataclassCodeCache:
    """Compiled code objects of dataclass methods keyed by their source text, loaded from and
    saved to one marshal file (see the module docstring). Thread-safety: lookups and inserts are
    single dict operations under the GIL; :meth:`save` runs once, at exit."""

    def __init__(self, path: Path):
        self.path = path
        self.codes: dict[str, types.CodeType] = {}
        self.used: set[str] = set()
        self.hits = 0
        self.misses = 0
        try:
            loaded = marshal.loads(path.read_bytes())
        except FileNotFoundError:
            loaded = {}
        except (OSError, EOFError, ValueError, TypeError) as e:  # unreadable or damaged: compile afresh
            log.debug("dataclass code cache %s not used: %s", path, e)
            loaded = {}
        if isinstance(loaded, dict):
            self.codes = {k: v for k, v in loaded.items() if type(k) is str and type(v) is types.CodeType}

    def exec(self, source: str | types.CodeType, globals: dict | None = None,  # noqa: A002 - exec's signature
             locals: Mapping | None = None, /) -> None:
        """``exec`` for the dataclasses module: a source string runs as its cached code object
        (compiled as ``exec`` compiles it there: no inherited ``__future__`` flags)."""
        if type(source) is str:
            code = self.codes.get(source)
            if code is None:
                code = self.codes[source] = compile(source, "<string>", "exec", dont_inherit=True)
                self.misses += 1
            else:
                self.hits += 1
            self.used.add(source)
            source = code
        exec(source, globals, locals)

    def discard(self) -> None:
        """Forget what this process compiled, so that :meth:`save` writes nothing (``stiffplan
        cache clear`` has just deleted the file)."""
        self.misses = 0

    def save(self) -> bool:
        """Write the file when this process compiled something new (to a temporary name, then
        renamed: concurrent commands never read a partial file). False if nothing was written."""
        if not self.misses:
            return False
        keep = self.codes if len(self.codes) <= DATACLASS_CODE_MAX else {k: self.codes[k] for k in self.used}
        tmp = self.path.with_name(f"{self.path.name}.{os.getpid()}.tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_bytes(marshal.dumps(keep))
            os.replace(tmp, self.path)
        except OSError as e:  # an unwritable cache directory only costs speed
            log.debug("dataclass code cache %s not written: %s", self.path, e)
            try:
                tmp.unlink(missing_ok=True)
            except OSError:  # e.g. the "directory" is a file: there is no temporary file to remove
                pass
            return False
        return True


def cache_dataclass_code(directory: Path | None = None) -> DataclassCodeCache | None:
    """Route the dataclasses module's ``exec`` through a :class:`DataclassCodeCache` in
    ``directory`` (default: the cache directory, dynamics.cache_dir) and save it at exit. None,
    and nothing changed, when caching is off or this Python's dataclasses is not the one checked."""
    directory = default_directory() if directory is None else directory
    if directory is None or sys.version_info[:2] not in DATACLASS_CODE_VERSIONS \
            or not callable(getattr(dataclasses, "_create_fn", None)):
        return None
    current = getattr(dataclasses, "exec", None)
    if isinstance(getattr(current, "__self__", None), DataclassCodeCache):
        return current.__self__  # installed already
    cache = DataclassCodeCache(Path(directory) / DATACLASS_CODE_FILE)
    dataclasses.exec = cache.exec  # a module global shadows the builtin in dataclasses._create_fn
    atexit.register(cache.save)
    return cache
