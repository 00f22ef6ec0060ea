"""What every command of the command line shares: the --json usage-error command class, the
stderr console and the runner of a command body that maps the library's errors to one message
and an exit status (service.errors). The command modules (service.cli, service.cli_*) import it;
it imports none of them."""
from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
import typer
from rich.console import Console
from rich.text import Text
from typer.core import TyperCommand

from dynamics.errors import InputError

T = TypeVar("T")
err = Console(stderr=True, soft_wrap=True)


class JsonCommand(TyperCommand):
    """A command with ``--json``: the command line's own usage errors (a flag's value of the wrong
    type, an unknown flag, a missing argument: exit 2 from the parser, before the command runs)
    print the one JSON error object too (service.errors.error_json's form, kind "usage_error")."""

    # parent and the result are the Context of typer's own (vendored) click, not typer.Context
    def make_context(self, info_name: str | None, args: list[str], parent: Any = None, **extra: Any) -> Any:
        wants_json = "--json" in args
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except Exception as e:  # noqa: BLE001 - the parser's UsageError (typer's own click); re-raised
            format_message = getattr(e, "format_message", None)
            if wants_json and getattr(e, "exit_code", None) == 2 and callable(format_message):
                param = getattr(e, "param", None)
                field = None if param is None else (param.opts[0] if getattr(param, "opts", None) else param.name)
                print(json.dumps({"success": False, "error": {"kind": "usage_error", "message": format_message(),
                                                              "field": field, "line": None, "exit_code": 2}}),
                      flush=True)
            raise


def run(fn: Callable[[], T], verbose: bool = False, as_json: bool = False, quiet: bool = False) -> T:
    """Run a command body; the library's errors become one message and an exit status
    (service.errors decides both); a traceback only for a bug. With ``as_json`` (the command's
    --json) a failure also prints one JSON object on stdout, ``{"success": false, "error": {"kind",
    "message", "field", "line", "exit_code"}}`` (service.errors.error_json), before the same exit."""
    from service import errors
    try:
        configure_logging(verbose, quiet)
        return fn()
    except typer.Exit:
        raise
    except BaseException as e:  # noqa: BLE001 - mapped below, re-raised when not a user's error
        from dynamics.interrupt import as_interrupt
        e = as_interrupt(e)  # a signal came: whatever it turned into on its way is the interrupt
        if as_json:
            print(json.dumps(errors.error_json(e)), flush=True)
        if not errors.is_user_error(e):
            raise
        if errors.is_interrupt(e):  # one line, no "error:" (service.errors.message)
            err.print(Text(errors.message(e)))
        else:
            err.print(Text("error: ", style="bold red") + Text(errors.message(e)))
        raise typer.Exit(errors.exit_code(e)) from None


QUIET_HELP = "Do not print the library's warnings (logged WARNING records and Python warnings); errors still show."
VERBOSE_HELP = "Log what the library does (cache hits, fallbacks)."


def configure_logging(verbose: bool, quiet: bool) -> None:
    """The command's logging, as its flags ask: by default nothing is configured, so the library's
    WARNING records reach stderr through Python's last-resort handler; --verbose shows INFO records
    too; --quiet shows only errors and ignores Python warnings (both: a user's mistake)."""
    import logging
    if verbose and quiet:
        raise InputError("--verbose and --quiet exclude each other: give one of them", field="--quiet")
    if verbose:
        logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    elif quiet:
        import warnings
        logging.basicConfig(level=logging.ERROR, format="%(name)s: %(message)s")
        warnings.simplefilter("ignore")


def floats(text: str, flag: str, n: int | None, names: list[str], units: list[str]) -> list[float]:
    """Comma-separated numbers of a flag; InputError names the flag, the entry and its unit."""
    parts = [p.strip() for p in text.split(",")]
    if n is not None and len(parts) != n:
        raise InputError(f"{flag}: expected {n} comma-separated values "
                         f"({', '.join(f'{a} [{u}]' for a, u in zip(names, units))}), got {len(parts)}: {text!r}",
                         field=flag)
    vals = []
    for k, p in enumerate(parts):
        name, unit = (names[k], units[k]) if k < len(names) else (f"value {k + 1}", "")
        try:
            v = float(p)
        except ValueError:
            raise InputError(f"{flag}: {name} = {p!r} is not a number (expected {unit})", field=flag) from None
        if not np.isfinite(v):
            raise InputError(f"{flag}: {name} = {p!r} must be finite (expected {unit})", field=flag)
        vals.append(v)
    return vals
