"""Interrupts (Ctrl-C = SIGINT, SIGTERM) that no solver swallows.

Native solvers catch a Python exception raised inside them and carry on as if the problem had
failed: IPOPT through CasADi turns an exception raised while it checks for signals into the status
"NonIpopt_Exception_Thrown" and returns normally, CVODES ends with "CV_RHSFUNC_FAIL" (a
RuntimeError), OSQP installs its own SIGINT handler during a solve and returns the status
"interrupted" (../shared/TOOLCHAIN.md). So a signal is also recorded in a flag, and every solver
call is followed by :func:`check` (dynamics.solver_status does that and reads the solver's status).

Nothing here changes a process-wide setting by itself: :func:`handlers` installs the handlers for
a block (the command line's entry only) and restores the previous ones after; :func:`deferred`
holds the two signals over a short critical section (renaming outputs into place) and delivers a
held one to the previous handler when the section ends. Without :func:`handlers` (a library user,
the HTTP service) the flag is never set and :func:`check` does nothing; Python's own SIGINT
handler raises KeyboardInterrupt as usual.

Cancellation (an HTTP DELETE of a running job) uses the same checks: :func:`cancellable` gives the
calling thread a cancel test for a block; :func:`requested` is then also true, and :func:`check`
raises :class:`~dynamics.errors.Cancelled`, once the test says so. So a job stops at the next
solver call (IPOPT, OSQP, a DE generation, an integrator call) or at the explicit checks between
the steps of the long stages (anchor search, reach, relocation pieces, smoothing, timing,
rendering), without a second mechanism.
"""
from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from dynamics.errors import Cancelled

SIGNALS = (signal.SIGINT, signal.SIGTERM)

_received: int | None = None  # the first signal the handlers got since they were installed
_installed = False
_written: list[str] = []  # outputs renamed into place while the handlers were installed (writers)
_previous: list[dict] = []  # the handlers that handlers() replaced (for suspended())
_local = threading.local()  # .cancel: this thread's cancel test (cancellable()), or absent


class Interrupted(BaseException):
    """The process got SIGINT or SIGTERM while :func:`handlers` were installed.

    A BaseException (as KeyboardInterrupt): ``except Exception`` in a library does not catch it.
    ``signum`` is the signal; ``exit_status`` 128 + signum (130 for SIGINT, 143 for SIGTERM), the
    shells' convention; ``written`` the outputs that had already been renamed into place (empty
    when the command wrote nothing)."""

    def __init__(self, signum: int, written: tuple[str, ...] = ()):
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = int(signum)
        self.exit_status = 128 + int(signum)
        self.written = tuple(written)


def _handler(signum: int, frame) -> None:
    global _received
    if _received is None:
        _received = signum
    raise Interrupted(signum, tuple(_written))


@contextmanager
def handlers() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` in the block and set the flag that
    :func:`check` reads; the previous handlers are restored after. A signal that is ignored on
    entry (SIG_IGN: e.g. SIGINT of a shell's background job, nohup) stays ignored. Main thread
    only (Python runs signal handlers there); elsewhere nothing is installed."""
    global _received, _installed
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in SIGNALS}
    _previous.append(old)
    _received, _installed = None, True
    _written.clear()
    try:
        for s in SIGNALS:
            if old[s] is not signal.SIG_IGN:
                signal.signal(s, _handler)
        yield
    finally:
        _restore(old)
        _previous.pop()
        _received, _installed = None, False
        _written.clear()


@contextmanager
def suspended() -> Iterator[None]:
    """The handlers from before :func:`handlers` for the block: for a command that handles the
    signals itself (the HTTP server: uvicorn shuts down gracefully and re-raises the signal)."""
    global _installed
    if not _previous or threading.current_thread() is not threading.main_thread():
        yield
        return
    mine = {s: signal.getsignal(s) for s in SIGNALS}
    _restore(_previous[-1])
    _installed = False
    try:
        yield
    finally:
        _restore(mine)
        _installed = True


def _restore(handlers_: dict) -> None:
    for s in SIGNALS:
        h = handlers_.get(s)
        signal.signal(s, h if h is not None else signal.SIG_DFL)


def received() -> int | None:
    """The signal the handlers got (None: none, or no handlers installed)."""
    return _received


@contextmanager
def cancellable(is_cancelled: Callable[[], bool] | None) -> Iterator[None]:
    """For the block, in the calling thread: :func:`requested` is also true and :func:`check`
    raises :class:`~dynamics.errors.Cancelled` once ``is_cancelled()`` returns True (a worker's
    per-job cancel event). ``None``: nothing changes. Nested blocks: the innermost test counts."""
    if is_cancelled is None:
        yield
        return
    outer = getattr(_local, "cancel", None)
    _local.cancel = is_cancelled
    try:
        yield
    finally:
        _local.cancel = outer


def cancel_test() -> Callable[[], bool] | None:
    """This thread's cancel test (for a worker thread the block starts: pass it to
    :func:`cancellable` there), None outside :func:`cancellable`."""
    return getattr(_local, "cancel", None)


def cancel_requested() -> bool:
    """Whether this thread's cancel test (:func:`cancellable`) says stop."""
    test = getattr(_local, "cancel", None)
    return test is not None and bool(test())


def requested() -> bool:
    """Whether the handlers got a signal or this thread's job was cancelled (for a solver's stop
    callback)."""
    return _received is not None or cancel_requested()


def check() -> None:
    """Raise :class:`Interrupted` if the handlers got a signal (call after every solver call: the
    solver may have swallowed the exception the handler raised inside it), or
    :class:`~dynamics.errors.Cancelled` if this thread's job was cancelled (:func:`cancellable`)."""
    if _received is not None:
        raise Interrupted(_received, tuple(_written))
    if cancel_requested():
        raise Cancelled("cancelled by the client")


def as_interrupt(exc: BaseException) -> BaseException:
    """The exception that ends a command: :class:`Interrupted` if the handlers got a signal, whatever
    the signal's exception became on its way (a C extension's import turns it into ImportError,
    pybind11's "initialization failed"), else ``exc`` itself."""
    if _received is not None and not isinstance(exc, (Interrupted, SystemExit)):
        return Interrupted(_received, tuple(_written))
    return exc


def interrupted(signum: int) -> BaseException:
    """The exception for a signal a solver reported itself (OSQP's own SIGINT handler): an
    :class:`Interrupted` under :func:`handlers`, else KeyboardInterrupt (what Python raises)."""
    return Interrupted(signum, tuple(_written)) if _installed else KeyboardInterrupt()


def note_written(paths: list[str]) -> None:
    """Record outputs renamed into place (service.writers), so that a later interrupt says so
    instead of "nothing written"; recorded only under :func:`handlers` (the command line)."""
    if _installed:
        _written.extend(paths)


class Hold:
    """SIGINT and SIGTERM held (see :func:`deferred`): ``pending()`` is the signal held so far (or
    the flag's), None if none; ``released()`` lets them through for a block of slow work."""

    def __init__(self) -> None:
        self._held: list[int] = []
        self._old: dict = {}

    def _record(self, signum: int, frame) -> None:
        self._held.append(signum)

    def _hold(self) -> None:
        self._old = {s: signal.getsignal(s) for s in SIGNALS}
        for s in SIGNALS:
            if self._old[s] is not signal.SIG_IGN:
                signal.signal(s, self._record)

    def _restore(self) -> None:
        _restore(self._old)

    def _deliver(self) -> None:
        if self._held:
            signum = self._held[0]
            self._held.clear()
            signal.raise_signal(signum)  # to the restored handler (Python runs it at once)

    def pending(self) -> int | None:
        return self._held[0] if self._held else _received

    @contextmanager
    def released(self) -> Iterator[None]:
        """The previous handlers for the block (a held signal is delivered to them first): slow work
        that a signal may interrupt, whose exception the held section around it then handles."""
        self._restore()
        try:
            self._deliver()
            yield
        finally:
            self._hold()


class _NoHold(Hold):
    """Outside the main thread: nothing to hold (Python handles signals in the main thread)."""

    @contextmanager
    def released(self) -> Iterator[None]:
        yield


@contextmanager
def deferred() -> Iterator[Hold]:
    """Hold SIGINT and SIGTERM over a critical section; yields a :class:`Hold`, whose
    ``pending()`` tells the section a signal came (so it can undo its work) and whose
    ``released()`` lets signals through for slow parts.

    At the end the previous handlers are restored and a held signal is delivered to them
    (signal.raise_signal): under :func:`handlers` that raises :class:`Interrupted`, with Python's
    default SIGINT handler KeyboardInterrupt, with SIGTERM's default the process ends. Main
    thread only; elsewhere nothing is held."""
    if threading.current_thread() is not threading.main_thread():
        yield _NoHold()
        return
    h = Hold()
    h._hold()
    try:
        yield h
    finally:
        h._restore()
        h._deliver()
