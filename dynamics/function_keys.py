"""Keys of the compiled CasADi Functions (dynamics.function_source), computed without building a
graph.

A model Function is looked up by :func:`model_key` (or :func:`derived_key` of it); the key is the
SHA-256 of everything that shapes the compiled function:

- the CasADi and numpy versions (constants are computed in numpy), the Python implementation and
  the machine, the kind of library ("function" or "nlpsol") and the gcc flags :data:`CFLAGS`;
- the Function's name;
- the inputs of the object that builds the graph, given by the caller as strings: the robot
  description's content digest (the SHA-256 of its validated model, stiffness.symbolic) and, for
  the planner's NLPs, every field of the resolution settings (planner.evaluator);
- :func:`source_fingerprint` of the packages whose code builds graphs (the caller names them:
  dynamics and stiffness for the symbolic model, planner too for the NLPs): the SHA-256 of the
  bytes of every ``*.py``/``*.pyc``/``*.toml`` file under them, computed once per process (~3 ms).
  It is deliberately conservative: any change of that code, relevant or not, changes every key.

Why nothing stale can be loaded: a library is only ever written under the key of the process that
built its graph, and that key covers the versions, the flags, the name, the inputs and the code
that built it; a process whose inputs or code differ in anything computes another key and misses.
What a fingerprint cannot see is code changed under a running process (its modules imported
before the change, the fingerprint read after it, or the other way round). So a source file
modified after this module was imported makes the fingerprint unusable: that process looks
nothing up and compiles nothing under model keys (the plain Functions serve). And the files are
stat-ed again before every compilation (:func:`sources_unchanged`): if any changed since the
fingerprint was taken, nothing is compiled.
:func:`function_key` (the SHA-256 of a built Function's serialisation) keys a Function given built.
"""
from __future__ import annotations

import hashlib
import importlib.util
import logging
import os
import sys
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

log = logging.getLogger(__name__)

CFLAGS = ("-O1", "-fPIC", "-shared")
# the flags of a Function that asks for more optimisation (``FunctionSource.function(f, fast=True)``: the
# closed-loop simulation, where gcc's -O2 takes 20 % off the plant step and keeps its values to the
# bit, no FMA contraction without -march; the planner's NLPs keep -O1: their C takes minutes already)
CFLAGS_FAST = ("-O2", "-fPIC", "-shared")


def cflags(fast: bool = False) -> tuple[str, ...]:
    """The gcc flags of a library (:data:`CFLAGS`, or :data:`CFLAGS_FAST` with ``fast``)."""
    return CFLAGS_FAST if fast else CFLAGS
SOURCE_SUFFIXES = (".py", ".pyc", ".toml")  # the files of a package that source_fingerprint reads
_IMPORTED_NS = time.time_ns()  # a source file modified after this: the code may differ from the running one


def function_key(f: ca.Function, kind: str = "function", fast: bool = False) -> str:
    """Content key of a Function: SHA-256 of the CasADi version, the kind, the gcc flags
    (``cflags(fast)``) and the serialisation."""
    h = hashlib.sha256()
    h.update(f"{ca.__version__}|{kind}|{' '.join(cflags(fast))}|".encode())
    h.update(f.serialize().encode())
    return h.hexdigest()[:32]


@dataclass(frozen=True)
class _PackageSource:
    """The fingerprint of one package's files and what they were when it was taken."""

    digest: str
    stats: tuple[tuple[str, int, int], ...]  # (path, mtime [ns], size [bytes]) of every file read


_SOURCES: dict[str, _PackageSource | None] = {}  # package -> its fingerprint (None: not usable)
_SOURCES_LOCK = threading.Lock()


def _package_dirs(package: str) -> list[str]:
    """The directories of a top-level package (found without importing it)."""
    mod = sys.modules.get(package)
    if mod is not None and getattr(mod, "__path__", None) is not None:
        return list(mod.__path__)
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError(f"{package!r} is not a package")
    return list(spec.submodule_search_locations)


def _package_files(package: str) -> list[tuple[str, str]]:
    """(name relative to the package, path) of every source file of a package (SOURCE_SUFFIXES;
    no __pycache__, no hidden files), sorted."""
    out = []
    for i, root in enumerate(_package_dirs(package)):
        cut = len(os.path.join(root, ""))
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = [d for d in dirnames if d != "__pycache__" and not d.startswith(".")]
            for f in filenames:
                if f.endswith(SOURCE_SUFFIXES) and not f.startswith("."):
                    path = os.path.join(dirpath, f)
                    out.append((f"{i}/{path[cut:]}", path))
    out.sort()
    return out


def _stats(files: Iterable[tuple[str, str]]) -> tuple[tuple[str, int, int], ...]:
    out = []
    for _, path in files:
        st = os.stat(path)
        out.append((path, st.st_mtime_ns, st.st_size))
    return tuple(out)


def _read_package(package: str) -> _PackageSource | None:
    """SHA-256 of the relative names and bytes of a package's source files; None (with a warning)
    when they cannot all be read or one was modified after this module was imported."""
    h = hashlib.sha256()
    stats = []
    try:
        for rel, path in _package_files(package):
            with open(path, "rb") as fh:
                st = os.fstat(fh.fileno())
                data = fh.read()
            h.update(f"{rel}\0{len(data)}\0".encode())
            h.update(data)
            stats.append((path, st.st_mtime_ns, st.st_size))
    except OSError as e:
        log.warning("compiled functions: cannot read the source of %s (%s); not using the cache", package, e)
        return None
    if not stats:
        log.warning("compiled functions: no source files of %s found; not using the cache", package)
        return None
    late = [p for p, mtime, _ in stats if mtime > _IMPORTED_NS]
    if late:
        log.warning("compiled functions: %s changed after this process started; not using the cache", late[0])
        return None
    return _PackageSource(h.hexdigest(), tuple(stats))


def source_fingerprint(packages: Iterable[str]) -> str | None:
    """SHA-256 of the source files of the named top-level packages (read once per process and
    package), or None when one cannot be fingerprinted reliably (see the module docstring)."""
    names = sorted(set(packages))
    with _SOURCES_LOCK:
        for name in names:
            if name not in _SOURCES:
                _SOURCES[name] = _read_package(name)
        parts = [_SOURCES[name] for name in names]
    if any(p is None for p in parts):
        return None
    return hashlib.sha256("|".join(f"{n}={p.digest}" for n, p in zip(names, parts)).encode()).hexdigest()


def sources_unchanged() -> bool:
    """Whether every package fingerprinted in this process still has the same files, with the
    same modification times and sizes, as when its fingerprint was taken."""
    with _SOURCES_LOCK:
        taken = dict(_SOURCES)
    try:
        return all(src is not None and _stats(_package_files(name)) == src.stats for name, src in taken.items())
    except OSError:
        return False


def model_key(kind: str, name: str, inputs: Sequence[str], packages: Iterable[str]) -> str | None:
    """Key of a model Function computed without building it (see the module docstring): the
    versions, platform, ``kind`` ("function" or "nlpsol"), CFLAGS, ``name``, the ``inputs`` (strings
    that identify what the builder is given: a description digest, settings) and the
    :func:`source_fingerprint` of ``packages``. None when the sources cannot be fingerprinted
    (then nothing is looked up or compiled for it)."""
    fp = source_fingerprint(packages)
    if fp is None:
        return None
    h = hashlib.sha256()
    h.update(f"casadi {ca.__version__}|numpy {np.__version__}|{sys.implementation.cache_tag}|{sys.platform}|"
             f"{os.uname().machine}|{kind}|{' '.join(CFLAGS)}|{name}|{fp}|".encode())
    for part in inputs:
        b = str(part).encode()
        h.update(f"{len(b)}:".encode())
        h.update(b)
    return h.hexdigest()[:32]


def derived_key(base_key: str, name: str) -> str:
    """Key of the Function ``name`` derived from the Function keyed ``base_key``."""
    return hashlib.sha256(f"{base_key}|{name}".encode()).hexdigest()[:32]
