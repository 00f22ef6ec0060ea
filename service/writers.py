"""All-or-nothing output: every file of a result appears together, or none does.

:func:`write_all` writes each file (its bytes, or by a function given the path) into a temporary
directory beside its target, then renames them into place with Ctrl-C deferred; any failure
before that removes the temporary files and leaves the targets untouched. :func:`check_targets`
refuses, before any work is done, targets that are the input, that collide, or that are not
regular files (a FIFO, a device, a symlink).
"""
from __future__ import annotations

import os
import shutil
import signal
import stat
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from collections.abc import Callable, Iterable, Iterator, Mapping

from dynamics.errors import InputError


def check_targets(targets: Mapping[str, Path], inputs: Iterable[Path] = ()) -> None:
    """Refuse output targets that would overwrite an input, collide, or are not regular files.

    ``targets`` maps a flag name (for the message, e.g. "--out") to its path.
    """
    seen: dict[Path, str] = {}
    ins = {_resolved(p): p for p in inputs}
    for flag, path in targets.items():
        path = Path(path)
        key = _resolved(path)
        if key in ins:
            raise InputError(f"{flag}: {path} is the input file {ins[key]}; choose another output", field=flag)
        if key in seen:
            raise InputError(f"{flag}: {path} is also the {seen[key]} output; choose another name", field=flag)
        seen[key] = flag
        if path.is_symlink():
            raise InputError(f"{flag}: {path} is a symbolic link; outputs are only written to regular files",
                             field=flag)
        if path.exists():
            mode = path.stat().st_mode
            if stat.S_ISDIR(mode):
                raise InputError(f"{flag}: {path} is a directory; give a file name", field=flag)
            if not stat.S_ISREG(mode):
                raise InputError(f"{flag}: {path} is not a regular file (a device, FIFO or socket); "
                                 "outputs are only written to regular files", field=flag)
        for parent in path.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise InputError(f"{flag}: {parent} is not a directory", field=flag)
                if not os.access(parent, os.W_OK):
                    raise InputError(f"{flag}: cannot write in {parent} (permission denied)", field=flag)
                break


def check_directory_target(flag: str, path: Path) -> None:
    """A directory output (e.g. --plots) must be a directory or not exist yet."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag}: {path} exists and is not a directory", field=flag)
    if path.is_symlink():
        raise InputError(f"{flag}: {path} is a symbolic link; give a real directory", field=flag)


def _resolved(p: Path) -> Path:
    try:
        return Path(os.path.realpath(p))
    except OSError:
        return Path(os.path.abspath(p))


def write_all(files: Mapping[Path, bytes | Callable[[Path], None]]) -> list[Path]:
    """Write every (path -> content) or none; returns the paths written.

    A content is the file's bytes or a function that writes the file at the (temporary) path it
    is given, for outputs too large to hold in memory twice (the trajectory CSV).
    """
    staged: list[tuple[Path, Path]] = []
    temps: dict[Path, Path] = {}
    created: list[Path] = []
    try:
        for path, data in files.items():
            path = Path(path)
            parent = path.parent
            if not parent.exists():
                missing = [p for p in [parent, *parent.parents] if not p.exists()]
                parent.mkdir(parents=True, exist_ok=True)
                created.extend(reversed(missing))
            if parent not in temps:
                temps[parent] = Path(tempfile.mkdtemp(prefix=".stiffplan-", dir=parent))
            tmp = temps[parent] / path.name
            if callable(data):
                data(tmp)
            else:
                with open(tmp, "wb") as fh:
                    fh.write(data)
            os.chmod(tmp, 0o644)
            staged.append((tmp, path))
        with _deferred_interrupt():
            for tmp, path in staged:
                os.replace(tmp, path)
    except BaseException:
        for d in temps.values():
            shutil.rmtree(d, ignore_errors=True)
        for d in reversed(created):
            try:
                d.rmdir()
            except OSError:
                pass
        raise
    for d in temps.values():
        shutil.rmtree(d, ignore_errors=True)
    return [p for _, p in staged]


@contextmanager
def _deferred_interrupt() -> Iterator[None]:
    """Hold a SIGINT until the block is done (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list = []
    old = signal.signal(signal.SIGINT, lambda *a: got.append(a))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        if got:
            raise KeyboardInterrupt
