"""A persistent cache of compiled CasADi Functions (generated C, compiled once with gcc).

The model's Functions (the stiffness, the leg Jacobian, the NLP's derivatives, the Newton step's
KKT functions) are built from SX graphs in every process; evaluated through CasADi's virtual
machine they are ~5x slower than compiled C, and building an IPOPT solver costs ~0.2 s. This
cache keeps, per Function, a shared library in a directory on disk:

- the key is the SHA-256 of the CasADi version and the Function's serialisation, so it changes
  whenever the robot description, the settings that shape the model (index, tool load, margins)
  or the model code change -- nothing stale can be loaded;
- a hit loads the library with ``casadi.external`` (or ``nlpsol`` from the library for an NLP),
  which takes milliseconds;
- a miss gives back the SX Function (the virtual machine) and is recorded;
  :meth:`FunctionCache.build_in_background` compiles the missing libraries in a forked, detached
  child process so that the next process finds them. Compiling the IWR's NLP takes ~1-2 minutes
  of gcc time once; it never delays a command. ``stiffplan cache build`` compiles and waits.

Location: ``$STIFFPLAN_CACHE_DIR`` or ``~/.cache/stiffplan/casadi``; ``STIFFPLAN_CACHE_DIR=off``
disables the cache (the test suite does, except the cache's own test);
``STIFFPLAN_CACHE_COMPILE=off`` keeps the lookups but never starts a background compilation. Libraries are written to
a temporary name and renamed, so concurrent builders and readers never see a partial file.
Thread-safety: lookups only read files; recording a miss is guarded by a lock.
"""
from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path

import casadi as ca

log = logging.getLogger(__name__)

ENV = "STIFFPLAN_CACHE_DIR"
COMPILE_ENV = "STIFFPLAN_CACHE_COMPILE"  # "off": look libraries up, never compile in the background
CFLAGS = ("-O1", "-fPIC", "-shared")


def default_directory() -> Path | None:
    """The cache directory, or None when disabled (STIFFPLAN_CACHE_DIR=off)."""
    v = os.environ.get(ENV)
    if v is not None and v.strip().lower() in ("off", "0", "none", ""):
        return None
    return Path(v) if v else Path.home() / ".cache" / "stiffplan" / "casadi"


def function_key(f: ca.Function, kind: str = "function") -> str:
    """Content key of a Function: SHA-256 of the CasADi version, the kind and the serialisation."""
    h = hashlib.sha256()
    h.update(f"{ca.__version__}|{kind}|{' '.join(CFLAGS)}|".encode())
    h.update(f.serialize().encode())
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
        """The compiled version of ``f`` if cached, else ``f`` itself (and the miss is recorded)."""
        if not self.enabled:
            return f
        so = self.directory / f"{f.name()}-{function_key(f)}.so"
        if so.is_file():
            try:
                g = ca.external(f.name(), str(so))
                self.hits += 1
                log.info("compiled-function cache hit: %s", so.name)
                return g
            except RuntimeError as e:  # a damaged library: rebuild it
                log.warning("compiled-function cache: cannot load %s (%s); using the SX function", so, e)
        self._record("function", f, so)
        return f

    def derived(self, name: str, base_key: str, build: Callable[[], ca.Function]) -> ca.Function:
        """A Function derived deterministically from another one (e.g. the KKT Jacobian of an NLP,
        keyed by the NLP's own key ``base_key``): loaded compiled when cached, without building
        its SX graph at all (symbolic differentiation of the IWR's NLP costs ~0.3 s); else
        ``build()`` is called and the miss recorded."""
        if self.enabled:
            so = self.directory / f"{name}-{hashlib.sha256(f'{base_key}|{name}'.encode()).hexdigest()[:32]}.so"
            if so.is_file():
                try:
                    g = ca.external(name, str(so))
                    self.hits += 1
                    log.info("compiled-function cache hit: %s", so.name)
                    return g
                except RuntimeError as e:
                    log.warning("compiled-function cache: cannot load %s (%s); building it", so, e)
            f = build()
            if f.name() != name:
                raise ValueError(f"derived function {f.name()!r} must be named {name!r}")
            self._record("function", f, so)
            return f
        return build()

    def nlpsol(self, name: str, problem: ca.Function, options: dict) -> ca.Function:
        """An IPOPT solver over ``problem`` (a Function named "nlp": (x, p) -> (f, g)): from the compiled library if
        cached (~2 ms), else built from the SX problem (~0.2 s) and the miss recorded."""
        label = problem.name()
        if label != "nlp":  # nlpsol loads a compiled NLP by the symbol prefix "nlp": rename it so
            ins = problem.sx_in() if problem.is_a("SXFunction") else problem.mx_in()
            problem = ca.Function("nlp", ins, problem(*ins), problem.name_in(), problem.name_out())
        if self.enabled:
            so = self.directory / f"nlp_{label}-{function_key(problem, 'nlpsol')}.so"
            if so.is_file():
                try:
                    s = ca.nlpsol(name, "ipopt", str(so), options)
                    self.hits += 1
                    log.info("compiled-function cache hit: %s", so.name)
                    return s
                except RuntimeError as e:
                    log.warning("compiled-function cache: cannot load %s (%s); building the solver", so, e)
            self._record("nlpsol", problem, so)
        return ca.nlpsol(name, "ipopt", problem, options)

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
        self.directory.mkdir(parents=True, exist_ok=True)
        return pending

    def build_in_background(self) -> int:
        """Compile the missing libraries in a forked, detached child; returns how many.

        The child holds the Functions already (no saving or rebuilding); the caller goes on at
        once. Where fork is unavailable, nothing is built (``stiffplan cache build`` still is).
        """
        if os.environ.get(COMPILE_ENV, "").strip().lower() in ("off", "0", "no"):
            return 0
        pending = self._take()
        if not pending or not hasattr(os, "fork"):
            return 0
        pid = os.fork()
        if pid == 0:  # the child: detach, compile, leave without running the parent's exit code
            try:
                os.setsid()
                devnull = os.open(os.devnull, os.O_RDWR)
                for fd in (0, 1, 2):
                    os.dup2(devnull, fd)
                _compile_all(pending)
            finally:
                os._exit(0)
        log.info("compiling %d CasADi function(s) into %s in the background (pid %d)", len(pending),
                 self.directory, pid)
        return len(pending)

    def build_now(self) -> int:
        """Compile the missing libraries and wait (``stiffplan cache build``); returns how many."""
        pending = self._take()
        _compile_all(pending)
        return len(pending)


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
