"""A persistent cache of compiled CasADi Functions (generated C, compiled once with gcc).

The model's Functions (the stiffness, the leg Jacobian, the NLP's derivatives, the Newton step's
KKT functions) are built from SX graphs; evaluated through CasADi's virtual machine they are ~5x
slower than compiled C, and building an IPOPT solver costs ~0.2 s. This cache keeps, per
Function, a shared library in a directory on disk. A hit loads the library with
``casadi.external`` (or ``nlpsol`` from the library for an NLP) in milliseconds; a miss gives back
the SX Function (the virtual machine) and is recorded. Nothing compiles unless asked:
``stiffplan cache build`` compiles the missing libraries (:meth:`FunctionCache.build_now`) and
waits; the IWR's NLP takes ~1-2 minutes of gcc time once.

Keys. A model Function is looked up by a key computed WITHOUT building its graph
(:func:`model_key`, used through :meth:`FunctionCache.keyed`, :meth:`FunctionCache.derived` and
:meth:`FunctionCache.nlpsol_keyed`; the graph is built, by a callback, only on a miss). The key is
the SHA-256 of everything that shapes the compiled function:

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
nothing up and compiles nothing under model keys (the SX Functions serve). And the files are
stat-ed again before every compilation: if any changed since the fingerprint was taken, nothing
is compiled.
:func:`function_key` (the SHA-256 of a built Function's serialisation) remains for
:meth:`FunctionCache.function` and :meth:`FunctionCache.nlpsol`, which take a built Function.

Location: ``$STIFFPLAN_CACHE_DIR`` or ``~/.cache/stiffplan/casadi``; ``STIFFPLAN_CACHE_DIR=off``
disables the cache (the test suite does, except the cache's own test).
Libraries are written to a temporary name and renamed, so concurrent builders and readers never
see a partial file. Thread-safety: lookups only read files; recording a miss is guarded by a lock.
"""
from __future__ import annotations

import hashlib
import importlib.util
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from dynamics.cache_dir import default_directory

log = logging.getLogger(__name__)

CFLAGS = ("-O1", "-fPIC", "-shared")
SOURCE_SUFFIXES = (".py", ".pyc", ".toml")  # the files of a package that source_fingerprint reads
_IMPORTED_NS = time.time_ns()  # a source file modified after this: the code may differ from the running one


def function_key(f: ca.Function, kind: str = "function") -> str:
    """Content key of a Function: SHA-256 of the CasADi version, the kind and the serialisation."""
    h = hashlib.sha256()
    h.update(f"{ca.__version__}|{kind}|{' '.join(CFLAGS)}|".encode())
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
        log.warning("compiled-function cache: cannot read the source of %s (%s); not using the cache", package, e)
        return None
    if not stats:
        log.warning("compiled-function cache: no source files of %s found; not using the cache", package)
        return None
    late = [p for p, mtime, _ in stats if mtime > _IMPORTED_NS]
    if late:
        log.warning("compiled-function cache: %s changed after this process started; not using the cache", late[0])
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


class FunctionCache:
    """Compiled Functions in ``directory`` (see the module docstring)."""

    def __init__(self, directory: Path | None = None):
        self.directory = Path(directory) if directory is not None else default_directory()
        self._pending: dict[Path, tuple[str, ca.Function]] = {}  # target -> (kind, Function)
        self._lock = threading.Lock()
        self.hits = 0

    @property
    def enabled(self) -> bool:
        return self.directory is not None

    @property
    def missing(self) -> tuple[Path, ...]:
        """The libraries looked up in this process and not found."""
        return tuple(self._pending)

    def function(self, f: ca.Function) -> ca.Function:
        """The compiled version of a built ``f`` if cached (keyed by its serialisation,
        :func:`function_key`), else ``f`` itself (and the miss is recorded)."""
        return self.keyed(f.name(), function_key(f) if self.enabled else None, lambda: f)

    def _load(self, so: Path, load: Callable[[str], ca.Function]) -> ca.Function | None:
        """``load(path)`` of a cached library, or None when there is none or it cannot be loaded
        (a damaged library: it is built again)."""
        if not so.is_file():
            return None
        try:
            g = load(str(so))
        except RuntimeError as e:
            log.warning("compiled-function cache: cannot load %s (%s); building it", so, e)
            return None
        self.hits += 1
        log.info("compiled-function cache hit: %s", so.name)
        return g

    def keyed(self, name: str, key: str | None, build: Callable[[], ca.Function]) -> ca.Function:
        """The Function ``name`` whose key (:func:`model_key`) is known without its graph: loaded
        compiled when cached, without calling ``build``; else ``build()`` (a Function named
        ``name``) and the miss recorded. With ``key`` None nothing is looked up or recorded."""
        if not self.enabled or key is None:
            return build()
        so = self.directory / f"{name}-{key}.so"
        g = self._load(so, lambda path: ca.external(name, path))
        if g is not None:
            return g
        f = build()
        if f.name() != name:
            raise ValueError(f"function {f.name()!r} must be named {name!r}")
        self._record("function", f, so)
        return f

    def derived(self, name: str, base_key: str | None, build: Callable[[], ca.Function]) -> ca.Function:
        """A Function derived deterministically from another one (e.g. the KKT Jacobian of an NLP,
        keyed by the NLP's own key ``base_key``): :meth:`keyed` under the SHA-256 of the base key
        and the name, so it is loaded compiled without building its SX graph at all (symbolic
        differentiation of the IWR's NLP costs ~0.3 s)."""
        key = None if base_key is None else derived_key(base_key, name)
        return self.keyed(name, key, build)

    def nlpsol_keyed(self, name: str, label: str, key: str | None, build: Callable[[], ca.Function],
                     options: dict) -> ca.Function:
        """An IPOPT solver ``name`` over the NLP ``label`` whose key (:func:`model_key`) is known
        without its graph: from the compiled library if cached (~2 ms; nlpsol needs nothing but
        the library and the options then), else over ``build()`` (a Function (x, p) -> (f, g)),
        and the miss recorded. With ``key`` None nothing is looked up or recorded."""
        if not self.enabled or key is None:
            return ca.nlpsol(name, "ipopt", _named_nlp(build()), options)
        so = self.directory / f"nlp_{label}-{key}.so"
        s = self._load(so, lambda path: ca.nlpsol(name, "ipopt", path, options))
        if s is not None:
            return s
        problem = _named_nlp(build())
        self._record("nlpsol", problem, so)
        return ca.nlpsol(name, "ipopt", problem, options)

    def nlpsol(self, name: str, problem: ca.Function, options: dict) -> ca.Function:
        """An IPOPT solver over a built ``problem`` (a Function named "nlp": (x, p) -> (f, g)),
        keyed by its serialisation: from the compiled library if cached (~2 ms), else built from
        the SX problem (~0.2 s) and the miss recorded."""
        named = _named_nlp(problem)
        key = function_key(named, "nlpsol") if self.enabled else None
        return self.nlpsol_keyed(name, problem.name(), key, lambda: named, options)

    def _record(self, kind: str, f: ca.Function, target: Path) -> None:
        with self._lock:
            if target not in self._pending:
                self._pending[target] = (kind, f)
                log.info("compiled-function cache miss: %s", target.name)

    def _take(self) -> dict[Path, tuple[str, ca.Function]]:
        with self._lock:
            pending, self._pending = self._pending, {}
        if not pending or not self.enabled or shutil.which("gcc") is None:
            return {}
        if not sources_unchanged():  # the graphs may be of code older than their keys say
            log.warning("compiled-function cache: the model's source changed while this process ran; "
                        "not compiling %d function(s)", len(pending))
            return {}
        self.directory.mkdir(parents=True, exist_ok=True)
        return pending

    def build_now(self) -> int:
        """Compile the missing libraries and wait (``stiffplan cache build``); returns how many."""
        pending = self._take()
        _compile_all(pending)
        return len(pending)


def derived_key(base_key: str, name: str) -> str:
    """Key of the Function ``name`` derived from the Function keyed ``base_key``."""
    return hashlib.sha256(f"{base_key}|{name}".encode()).hexdigest()[:32]


def _named_nlp(problem: ca.Function) -> ca.Function:
    """``problem`` named "nlp": nlpsol loads a compiled NLP by that symbol prefix."""
    if problem.name() == "nlp":
        return problem
    ins = problem.sx_in() if problem.is_a("SXFunction") else problem.mx_in()
    return ca.Function("nlp", ins, problem(*ins), problem.name_in(), problem.name_out())


BUILD_LOCK_AGE_S = 1800.0  # a builder's lock older than this is taken to be from a dead builder


def _compile_all(pending: dict) -> None:
    """Compile each target unless it exists or another builder holds its lock file."""
    import time
    for target, (kind, f) in pending.items():
        lock = target.with_suffix(".building")
        if target.exists():
            continue
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            try:
                if time.time() - lock.stat().st_mtime < BUILD_LOCK_AGE_S:
                    continue  # another process is compiling it
                lock.unlink()
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except OSError:
                continue
        os.close(fd)
        try:
            compile_library(kind, f, target)
        except (OSError, RuntimeError, subprocess.CalledProcessError) as e:
            log.warning("compiling %s failed: %s", target.name, e)
        finally:
            lock.unlink(missing_ok=True)


_SHARED: FunctionCache | None = None


def shared_cache() -> FunctionCache:
    """This process's cache (at the default directory, read at first use)."""
    global _SHARED
    if _SHARED is None or _SHARED.directory != default_directory():
        _SHARED = FunctionCache()
    return _SHARED


def compile_library(kind: str, f: ca.Function, target: Path) -> None:
    """Generate C for ``f`` (an IPOPT solver's derivative functions for kind "nlpsol") and compile
    it to ``target`` atomically (a temporary directory beside it, then a rename)."""
    target = Path(target).resolve()
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory(prefix=".build-", dir=target.parent) as tmp:
        try:
            os.chdir(tmp)  # generate_dependencies writes into the working directory
            # the file name is the symbol prefix: nlpsol loads an NLP library by the prefix "nlp"
            c = "nlp.c" if kind == "nlpsol" else f"{f.name()}.c"
            if kind == "nlpsol":
                ca.nlpsol("gen", "ipopt", f, {"ipopt.print_level": 0, "print_time": False,
                                              "ipopt.sb": "yes"}).generate_dependencies(c, {"with_header": False})
            else:
                cg = ca.CodeGenerator(c, {"with_header": False})
                cg.add(f)
                cg.generate()
            subprocess.run(["gcc", *CFLAGS, c, "-o", "lib.so", "-lm"], check=True, capture_output=True)
            os.replace("lib.so", target)
        finally:
            os.chdir(cwd)
