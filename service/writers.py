"""All-or-nothing output: every file of a result appears together, or none does.

:func:`write_all` writes each file (its bytes, or by a function given the path) into a temporary
directory beside its target, then renames them into place with Ctrl-C and SIGTERM held; any
failure or signal before that removes the temporary files and leaves the targets untouched, one
during the renames puts the previous files back. :func:`check_targets`
refuses, before any work is done, targets that are the input, that collide, or that are not
regular files (a FIFO, a device, a symlink).
"""
from __future__ import annotations

import os
import shutil
import stat
import tempfile
from pathlib import Path
from collections.abc import Callable, Iterable, Mapping

from dynamics import interrupt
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

    Ctrl-C or SIGTERM at any moment leaves every target as it was and no temporary directory
    behind (dynamics.interrupt): the signals are held over this function except while a file's
    bytes are written; a signal before the renames removes the temporary files; one during the
    renames puts the previous files back (kept as hard links beside the new ones) and removes the
    new ones, and is delivered after that.
    """
    interrupt.check()  # a signal a solver swallowed: nothing is written
    with interrupt.deferred() as hold:
        stage = _Staging()
        try:
            for path, data in files.items():
                tmp = stage.temporary(Path(path))
                with hold.released():  # the slow part: a signal raises here, handled below
                    if callable(data):
                        data(tmp)
                    else:
                        with open(tmp, "wb") as fh:
                            fh.write(data)
                os.chmod(tmp, 0o644)
                if hold.pending() is not None:
                    break
            if hold.pending() is None:
                stage.keep_previous()
                stage.commit()
                if hold.pending() is not None:
                    stage.undo()
        except BaseException:
            stage.undo()
            stage.discard()
            raise
        written = stage.committed
        stage.discard()
        if written:
            interrupt.note_written([str(p) for p in written])
        signum = hold.pending()
    if signum is not None:  # the held signal was delivered but its handler did not raise (or the flag)
        raise interrupt.interrupted(signum)
    return written


class _Staging:
    """The temporary files of :func:`write_all` beside their targets, renamed into place by
    :meth:`commit` and put back by :meth:`undo` (called with the signals held)."""

    def __init__(self) -> None:
        self.staged: list[tuple[Path, Path]] = []  # (temporary file, target)
        self.temps: dict[Path, Path] = {}  # target directory -> its temporary directory
        self.created: list[Path] = []  # directories made for the targets, outermost first
        self.previous: dict[Path, Path] = {}  # target -> a hard link (or copy) of its previous file
        self.committed: list[Path] = []

    def temporary(self, path: Path) -> Path:
        parent = path.parent
        if not parent.exists():
            missing = [p for p in [parent, *parent.parents] if not p.exists()]
            parent.mkdir(parents=True, exist_ok=True)
            self.created.extend(reversed(missing))
        if parent not in self.temps:
            self.temps[parent] = Path(tempfile.mkdtemp(prefix=".stiffplan-", dir=parent))
        tmp = self.temps[parent] / path.name
        self.staged.append((tmp, path))
        return tmp

    def keep_previous(self) -> None:
        """Keep each existing target's file in the temporary directory (to put back by undo)."""
        for k, (_, path) in enumerate(self.staged):
            if path.exists():
                keep = self.temps[path.parent] / f".previous-{k}"
                try:
                    os.link(path, keep)
                except OSError:  # a file system without hard links
                    shutil.copy2(path, keep)
                self.previous[path] = keep

    def commit(self) -> None:
        for tmp, path in self.staged:
            os.replace(tmp, path)
            self.committed.append(path)

    def undo(self) -> None:
        """Put the previous files back and remove the new ones."""
        for path in reversed(self.committed):
            keep = self.previous.get(path)
            if keep is not None:
                os.replace(keep, path)
            else:
                path.unlink(missing_ok=True)
        self.committed = []

    def discard(self) -> None:
        """Remove the temporary directories and, when nothing was committed, the directories made."""
        for d in self.temps.values():
            shutil.rmtree(d, ignore_errors=True)
        if not self.committed:
            for d in reversed(self.created):
                try:
                    d.rmdir()
                except OSError:
                    pass
