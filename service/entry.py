"""The command line's entry point: the console script ``stiffplan`` and ``python -m service.cli``.

It installs the signal handlers of dynamics.interrupt before the command line's modules are
imported (numpy, typer, rich: the first ~0.5 s of a command), runs the command and restores the
previous handlers after, so Ctrl-C (SIGINT) or SIGTERM at any moment ends it with one line and
128 + the signal's number (130, 143) instead of a KeyboardInterrupt traceback or a kill.
"""
from __future__ import annotations

import sys


def main() -> None:
    """Run the command line (its exit status is the command's)."""
    from dynamics import interrupt
    with interrupt.handlers():
        try:
            from service.cli import app  # imported under the handlers
            app()
        except SystemExit:
            raise
        except BaseException as e:  # noqa: BLE001 - a command that does not map its errors by _run (axis)
            stop = interrupt.as_interrupt(e)
            if not isinstance(stop, interrupt.Interrupted):
                raise
            from service.errors import message
            print(message(stop), file=sys.stderr, flush=True)
            raise SystemExit(stop.exit_status) from None
