"""One mapping of the library's errors to what a user sees: CLI exit codes and messages, HTTP
status codes and JSON bodies. Both front ends call these and nothing else decides."""
from __future__ import annotations

from dynamics.errors import (Cancelled, InputError, LimitViolation, SolverError, StiffplanError,
                             UnreachableError)
from dynamics.interrupt import Interrupted

EXIT_OK = 0
EXIT_FAILURE = 1  # the library failed (solver, internal)
EXIT_USER = 2  # a user's mistake or a request the robot cannot do (input, unreachable, limits)
EXIT_VALIDATION = 3  # the closed-loop validation failed (simulate, plan --validate); its report is written
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT); SIGTERM gives 143 (128 + 15: Interrupted.exit_status)

_EXIT = {InputError: EXIT_USER, UnreachableError: EXIT_USER, LimitViolation: EXIT_USER,
         Cancelled: EXIT_INTERRUPTED, SolverError: EXIT_FAILURE}
_HTTP = {InputError: 422, UnreachableError: 422, LimitViolation: 422, Cancelled: 409, SolverError: 500}


def _lookup(table: dict, err: BaseException, default: int) -> int:
    for cls in type(err).__mro__:
        if cls in table:
            return table[cls]
    return default


def exit_code(err: BaseException) -> int:
    """CLI exit status of an error: 2 for a user's mistake, 130 for Ctrl-C (143 for SIGTERM), 1 otherwise."""
    if isinstance(err, Interrupted):
        return err.exit_status
    if isinstance(err, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    if isinstance(err, OSError):  # the user's file system (unreadable input, unwritable output)
        return EXIT_USER
    return _lookup(_EXIT, err, EXIT_FAILURE)


def http_status(err: BaseException) -> int:
    """HTTP status of an error: 422 for bad input, 409 for a cancelled job, 500 otherwise."""
    return _lookup(_HTTP, err, 500)


def is_user_error(err: BaseException) -> bool:
    """Whether the error is reported as a message without a traceback."""
    return isinstance(err, (StiffplanError, OSError, KeyboardInterrupt, Interrupted))


def is_interrupt(err: BaseException) -> bool:
    """Ctrl-C (KeyboardInterrupt) or a signal under the command line's handlers (Interrupted)."""
    return isinstance(err, (KeyboardInterrupt, Interrupted))


def message(err: BaseException) -> str:
    """The one-line (or few-line) text shown to a user."""
    if isinstance(err, Interrupted) and err.written:  # a signal after the outputs were renamed into place
        return f"interrupted after writing {', '.join(err.written)} (complete)"
    if isinstance(err, (KeyboardInterrupt, Interrupted)):
        return "interrupted; nothing written"
    if isinstance(err, OSError) and not isinstance(err, StiffplanError):
        where = f"{err.filename}: " if err.filename else ""
        return f"{where}{err.strerror or err}"
    return str(err)


def error_kind(err: BaseException) -> str:
    """The kind of an error as the JSON outputs name it: the StiffplanError code (invalid_input,
    unreachable, limit_violation, solver_failure, cancelled), file_error, interrupted or internal_error."""
    if isinstance(err, StiffplanError):
        return err.code
    if is_interrupt(err):
        return "interrupted"
    if isinstance(err, OSError):
        return "file_error"
    return "internal_error"


def error_json(err: BaseException) -> dict:
    """The object a command's --json prints when it fails: ``{"success": false, "error": {"kind",
    "message", "field", "line", "exit_code"}}``; a bug's message names its type (its traceback
    follows on stderr)."""
    user = is_user_error(err)
    text = message(err) if user else f"internal error: {type(err).__name__}: {err}"
    return {"success": False, "error": {"kind": error_kind(err), "message": text,
                                        "field": getattr(err, "field", None), "line": getattr(err, "line", None),
                                        "exit_code": exit_code(err) if user else EXIT_FAILURE}}


def error_dict(code: str, message: str, field: str | None = None, line: int | None = None) -> dict:
    """The JSON error body {"code", "message", "field", "line"} (HTTP answers, stored job errors)."""
    return {"code": code, "message": message, "field": field, "line": line}


def error_body(err: BaseException) -> dict:
    """JSON body of an HTTP error: {"code", "message", "field", "line"}."""
    code = getattr(err, "code", "internal_error") if isinstance(err, StiffplanError) else "internal_error"
    return error_dict(code, message(err) if is_user_error(err) else "internal error", getattr(err, "field", None),
                      getattr(err, "line", None))
