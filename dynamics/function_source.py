"""Where the model's CasADi Functions come from: :class:`FunctionSource`, the one seam between the
models and the compiled libraries on disk.

The model's Functions (the stiffness, the leg Jacobian, the NLP's derivatives, the Newton step's
KKT functions) are built from SX graphs. By default a source hands out those plain Functions,
evaluated by CasADi's virtual machine; when the cache directory (dynamics.cache_dir) holds a
library compiled from the same Function (gcc over CasADi's generated C), it hands out that library
instead, loaded with ``casadi.external`` (or ``nlpsol`` from the library for an NLP) in
milliseconds -- ~5x faster to evaluate, same values to rounding. A library is looked up by a key
computed without building the graph (dynamics.function_keys), so a planner whose libraries are all
there builds no graph at all.

Nothing compiles unless asked. A source records the Functions it had to hand out plain
(:attr:`FunctionSource.wanted`); :meth:`FunctionSource.build` compiles those, waiting for gcc, with
at most ``jobs`` gcc processes at once (``stiffplan cache build``, and ``stiffplan serve`` before it
starts answering). gcc on the IWR's NLP takes 1-3 minutes and 1.3-1.5 GB of memory per job, which
is why the default is one job. After a build, the directory is pruned to :data:`CACHE_CAP_BYTES`
(2 GiB) of libraries, the least recently used (by modification time; a load refreshes it) deleted
first. Libraries and their C are written in a temporary directory beside the target and renamed,
so concurrent builders and readers never see a partial file; a lock file per target keeps two
builders from compiling the same one.

Safety: a library is native code run by whoever loads it, so the directory is checked before the
first load and before a build (dynamics.cache_dir.check_directory: the user's own, not writable by
group or others, a directory) and created with mode 0700. ``STIFFPLAN_CACHE_DIR=off`` makes every
source plain. Thread-safety: lookups only read files; recording a miss is guarded by a lock; one
thread builds.
"""
from __future__ import annotations

import logging
import os
import shutil
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from dynamics.cache_dir import check_directory, default_directory, prepare_directory
from dynamics.errors import StiffplanError
from dynamics.function_keys import cflags, derived_key, function_key, sources_unchanged

log = logging.getLogger(__name__)

CACHE_CAP_BYTES = 2 * 1024 ** 3  # libraries kept in the cache directory, least recently used pruned first
BUILD_LOCK_AGE_S = 1800.0  # a builder's lock (or temporary directory) older than this is from a dead builder
IPOPT_QUIET = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}


class BuildError(StiffplanError):
    """Compilation could not run or failed (no gcc, the source changed, gcc's error)."""

    code = "build_failed"


@dataclass(frozen=True)
class BuildResult:
    """What :meth:`FunctionSource.build` did: libraries compiled, those another builder holds,
    the libraries pruned to the size cap, and the directory's libraries afterwards [bytes]."""

    compiled: tuple[str, ...]
    skipped: tuple[str, ...]
    pruned: tuple[str, ...]
    size_bytes: int
    directory: Path

    @property
    def message(self) -> str:
        parts = [f"{len(self.compiled)} function(s) compiled into {self.directory}" if self.compiled
                 else f"every function already compiled in {self.directory}"]
        if self.skipped:
            parts.append(f"{len(self.skipped)} being compiled by another process")
        if self.pruned:
            parts.append(f"{len(self.pruned)} old librar{'y' if len(self.pruned) == 1 else 'ies'} removed "
                         f"(cap {CACHE_CAP_BYTES / 1024 ** 3:g} GiB)")
        return "; ".join(parts) + f"; the cache holds {self.size_bytes / 1e6:.1f} MB"


@dataclass(frozen=True)
class _Wanted:
    kind: str  # "function" or "nlpsol"
    function: ca.Function  # the Function to compile (an NLP problem named "nlp" for kind "nlpsol")
    fast: bool = False  # compiled with dynamics.function_keys.CFLAGS_FAST


class FunctionSource:
    """Hands out CasADi Functions: compiled from ``directory`` when there, else plain (see the
    module docstring). ``directory`` None: always plain."""

    def __init__(self, directory: Path | None):
        self.directory = None if directory is None else Path(directory)
        self._wanted: dict[Path, _Wanted] = {}
        self._lock = threading.Lock()
        self._present: bool | None = None  # the directory checked and found (None: not checked yet)
        self.hits = 0

    @property
    def enabled(self) -> bool:
        return self.directory is not None

    @property
    def _dir(self) -> Path:
        """The cache directory of an enabled source."""
        if self.directory is None:
            raise BuildError("the cache is disabled (STIFFPLAN_CACHE_DIR=off)")
        return self.directory

    @property
    def wanted(self) -> tuple[Path, ...]:
        """The libraries this source looked for and handed out plain instead (what a build compiles)."""
        with self._lock:
            return tuple(self._wanted)

    def _directory_present(self) -> bool:
        """Whether the directory exists (checked once: CacheDirectoryError if it is not safe)."""
        if self._present is None:
            self._present = check_directory(self._dir)
        return self._present

    def _load(self, so: Path, load: Callable[[str], ca.Function]) -> ca.Function | None:
        """``load(path)`` of a library, or None when there is none or it cannot be loaded (a
        damaged library: a warning; the plain Function serves and a build replaces it)."""
        if not self._directory_present() or not so.is_file():
            return None
        try:
            g = load(str(so))
        except RuntimeError as e:
            log.warning("compiled functions: cannot load %s (%s); using the virtual machine, `stiffplan cache "
                        "build` compiles it again", so, str(e).splitlines()[0] if str(e) else e)
            return None
        self.hits += 1
        log.info("compiled function loaded: %s", so.name)
        try:
            os.utime(so)  # recently used: pruned last
        except OSError:
            pass
        return g

    def function(self, f: ca.Function, fast: bool = False) -> ca.Function:
        """The compiled version of a built ``f`` when there (keyed by its serialisation,
        dynamics.function_keys.function_key), else ``f`` itself (and wanted); ``fast``: compiled
        with dynamics.function_keys.CFLAGS_FAST."""
        return self.keyed(f.name(), function_key(f, fast=fast) if self.enabled else None, lambda: f, fast)

    def keyed(self, name: str, key: str | None, build: Callable[[], ca.Function], fast: bool = False) -> ca.Function:
        """The Function ``name`` whose key (dynamics.function_keys.model_key) is known without its
        graph: the library when there, without calling ``build``; else ``build()`` (a Function
        named ``name``), wanted (``fast``: to be compiled with CFLAGS_FAST, which the key must
        cover). With ``key`` None nothing is looked up or wanted."""
        if not self.enabled or key is None:
            return build()
        so = self._dir / f"{name}-{key}.so"
        g = self._load(so, lambda path: ca.external(name, path))
        if g is not None:
            return g
        f = build()
        if f.name() != name:
            raise ValueError(f"function {f.name()!r} must be named {name!r}")
        self._want(so, _Wanted("function", f, fast))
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
        """An IPOPT solver ``name`` over the NLP ``label`` whose key is known without its graph:
        from the library when there (~2 ms; nlpsol needs nothing but the library and the options
        then), else over ``build()`` (a Function (x, p) -> (f, g)), wanted. With ``key`` None
        nothing is looked up or wanted."""
        if not self.enabled or key is None:
            return ca.nlpsol(name, "ipopt", _named_nlp(build()), options)
        so = self._dir / f"nlp_{label}-{key}.so"
        s = self._load(so, lambda path: ca.nlpsol(name, "ipopt", path, options))
        if s is not None:
            return s
        problem = _named_nlp(build())
        self._want(so, _Wanted("nlpsol", problem))
        return ca.nlpsol(name, "ipopt", problem, options)

    def nlpsol(self, name: str, problem: ca.Function, options: dict) -> ca.Function:
        """An IPOPT solver over a built ``problem`` (a Function (x, p) -> (f, g)), keyed by its
        serialisation: from the library when there, else built over the SX problem (~0.2 s), wanted."""
        named = _named_nlp(problem)
        key = function_key(named, "nlpsol") if self.enabled else None
        return self.nlpsol_keyed(name, problem.name(), key, lambda: named, options)

    def _want(self, target: Path, w: _Wanted) -> None:
        with self._lock:
            if target not in self._wanted:
                self._wanted[target] = w
                log.info("compiled function not there (the virtual machine serves): %s", target.name)

    def build(self, jobs: int = 1, progress: Callable[[int, int, str], None] | None = None) -> BuildResult:
        """Compile every wanted library (C generated here, then gcc with at most ``jobs`` processes
        at once, waited for), then prune the directory to :data:`CACHE_CAP_BYTES`.
        ``progress(done, total, name)`` after each library. BuildError when gcc is missing, the
        model's source changed while this process ran, or gcc fails."""
        if not self.enabled:
            raise BuildError("the cache is disabled (STIFFPLAN_CACHE_DIR=off): nothing to compile into")
        if jobs < 1:
            raise ValueError(f"jobs = {jobs!r} must be >= 1")
        with self._lock:
            pending = {t: w for t, w in self._wanted.items() if not t.exists()}
        if pending:
            if shutil.which("gcc") is None:
                raise BuildError("gcc is not on PATH: the compiled functions cannot be built (the virtual "
                                 "machine still serves every command)")
            if not sources_unchanged():  # the graphs may be of code older than their keys say
                raise BuildError("the model's source changed while this process ran; run the build again")
        prepare_directory(self._dir)
        self._present = True
        compiled, skipped = _compile_all(pending, jobs, progress)
        with self._lock:
            for t in compiled:
                self._wanted.pop(t, None)
        pruned = prune(self._dir, CACHE_CAP_BYTES)
        return BuildResult(compiled=tuple(t.name for t in compiled), skipped=tuple(t.name for t in skipped),
                           pruned=pruned, size_bytes=sum(p.stat().st_size for p in libraries(self._dir)),
                           directory=self._dir)


def _named_nlp(problem: ca.Function) -> ca.Function:
    """``problem`` named "nlp": nlpsol loads a compiled NLP by that symbol prefix."""
    if problem.name() == "nlp":
        return problem
    ins = problem.sx_in() if problem.is_a("SXFunction") else problem.mx_in()
    return ca.Function("nlp", ins, problem(*ins), problem.name_in(), problem.name_out())


def libraries(directory: Path) -> list[Path]:
    """The compiled libraries in ``directory`` (none when it does not exist)."""
    return sorted(directory.glob("*.so")) if directory.is_dir() else []


def prune(directory: Path, cap_bytes: int) -> tuple[str, ...]:
    """Delete the least recently used libraries (oldest modification time first) until the rest
    take at most ``cap_bytes``; also the temporary directories of dead builders. Returns the
    names deleted."""
    now = time.time()
    for tmp in directory.glob(".build-*"):
        try:
            if now - tmp.stat().st_mtime > BUILD_LOCK_AGE_S:
                shutil.rmtree(tmp, ignore_errors=True)
        except OSError:
            pass
    libs = []
    for p in libraries(directory):
        try:
            st = p.stat()
        except FileNotFoundError:  # pruned by another process meanwhile
            continue
        libs.append((st.st_mtime, st.st_size, p))
    libs.sort(key=lambda t: t[0], reverse=True)  # newest first
    total, removed = 0, []
    for _, size, p in libs:
        total += size
        if total > cap_bytes:
            p.unlink(missing_ok=True)
            removed.append(p.name)
    if removed:
        log.info("compiled functions: pruned %d librar(ies) to the %d-byte cap", len(removed), cap_bytes)
    return tuple(removed)


def _lock(target: Path) -> Path | None:
    """Take the lock file of ``target`` (None when another live builder holds it)."""
    lock = target.with_suffix(".building")
    try:
        os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        return lock
    except FileExistsError:
        try:
            if time.time() - lock.stat().st_mtime < BUILD_LOCK_AGE_S:
                return None
            lock.unlink()
            os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
            return lock
        except OSError:
            return None


def generate_c(kind: str, f: ca.Function, directory: Path) -> str:
    """Write the C of ``f`` (for kind "nlpsol": the NLP and the derivative functions IPOPT calls,
    as ``nlpsol(...).generate_dependencies`` writes them) into ``directory``; returns the file
    name. The file name is the symbol prefix: nlpsol loads an NLP library by the prefix "nlp"."""
    c = "nlp.c" if kind == "nlpsol" else f"{f.name()}.c"
    cg = ca.CodeGenerator(c, {"with_header": False})
    if kind == "nlpsol":
        solver = ca.nlpsol("gen", "ipopt", f, IPOPT_QUIET)
        cg.add(solver.oracle())
        for name in solver.get_function():
            cg.add(solver.get_function(name))
    else:
        cg.add(f)
    cg.generate(str(directory) + os.sep)
    return c


def _gcc(c: str, cwd: Path, fast: bool = False) -> None:
    r = subprocess.run(["gcc", *cflags(fast), c, "-o", "lib.so", "-lm"], cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        raise BuildError(f"gcc failed on {c} (status {r.returncode}): {r.stderr.strip()[-2000:]}")


def _compile_all(pending: dict[Path, _Wanted], jobs: int,
                 progress: Callable[[int, int, str], None] | None) -> tuple[list[Path], list[Path]]:
    """Compile each target unless it exists or another builder holds its lock; returns (compiled,
    skipped). C is generated in this thread; gcc runs in up to ``jobs`` processes at once."""
    total = len(pending)
    done = 0
    compiled, skipped = [], []
    work: list[tuple[Path, Path, Path, str, bool]] = []  # (target, lock, temporary directory, C file, fast)
    try:
        for target, w in pending.items():
            lock = None if target.exists() else _lock(target)
            if lock is None:
                skipped.append(target)
                done += 1
                if progress is not None:
                    progress(done, total, target.name)
                continue
            tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=target.parent))
            work.append((target, lock, tmp, "", w.fast))
            work[-1] = (target, lock, tmp, generate_c(w.kind, w.function, tmp), w.fast)
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(_gcc, c, tmp, fast): (target, tmp) for target, _, tmp, c, fast in work}
            for fut in as_completed(futures):
                target, tmp = futures[fut]
                fut.result()  # BuildError: the other jobs finish, the temporary files go (finally)
                os.replace(tmp / "lib.so", target)
                compiled.append(target)
                done += 1
                if progress is not None:
                    progress(done, total, target.name)
    finally:
        for _, lock, tmp, _, _ in work:
            shutil.rmtree(tmp, ignore_errors=True)
            lock.unlink(missing_ok=True)
    return compiled, skipped


_SHARED: FunctionSource | None = None
_SHARED_LOCK = threading.Lock()


def function_source() -> FunctionSource:
    """This process's source (at the default directory, dynamics.cache_dir, read at each call:
    a changed STIFFPLAN_CACHE_DIR gives a new source)."""
    global _SHARED
    with _SHARED_LOCK:
        if _SHARED is None or _SHARED.directory != default_directory():
            _SHARED = FunctionSource(default_directory())
        return _SHARED
