"""Where stiffplan keeps what it compiles: one directory, ``$STIFFPLAN_CACHE_DIR`` (default
``~/.cache/stiffplan/casadi``; ``off`` disables caching), and the checks that make loading from it
safe. Standard library only.

A setting that cannot be a directory (it names an existing file, or a path under a file) disables
the cache: :func:`default_directory` returns None and :func:`unusable_reason` says why (the command
line prints it as a warning and runs without the cache; only speed is lost).

A library in the directory is native code that the next command loads and runs, so the directory
must be the user's own: :func:`check_directory` refuses (:class:`CacheDirectoryError`, exit 2) one
owned by another user or one that the group or others may write (a mode with ``g+w`` or ``o+w``);
:func:`prepare_directory` creates it with mode 0700 (what ``stiffplan cache build`` writes into).
"""
from __future__ import annotations

import os
import stat
from pathlib import Path

from dynamics.errors import InputError

ENV = "STIFFPLAN_CACHE_DIR"
DIRECTORY_MODE = 0o700  # a new cache directory: the user alone reads, writes and lists it


class CacheDirectoryError(InputError):
    """The cache directory cannot be used safely (the message says why and what to do)."""

    def __init__(self, message: str):
        super().__init__(message, field=ENV)


def configured_directory() -> Path | None:
    """The directory the environment asks for, or None when disabled (off, 0, none or empty)."""
    v = os.environ.get(ENV)
    if v is not None and v.strip().lower() in ("off", "0", "none", ""):
        return None
    return Path(v) if v else Path.home() / ".cache" / "stiffplan" / "casadi"


def unusable_reason(directory: Path | None = None) -> str | None:
    """Why the configured directory cannot hold the cache (it, or its nearest existing ancestor, is
    not a directory), or None when it can (or caching is off)."""
    d = configured_directory() if directory is None else Path(directory)
    if d is None:
        return None
    p = d
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    if p.is_dir():
        return None
    what = "names a file" if p == d else f"lies under {p}, which is a file"
    return (f"{ENV}={d} {what}, not a directory: running without the compiled-function cache "
            f"(set {ENV} to a directory, or to 'off')")


def default_directory() -> Path | None:
    """The cache directory, or None when disabled (STIFFPLAN_CACHE_DIR=off, 0, none or empty) or
    unusable (:func:`unusable_reason`)."""
    d = configured_directory()
    if d is None or unusable_reason(d) is not None:
        return None
    return d


def _remedy(path: Path) -> str:
    return (f"use a directory of your own (set {ENV}=DIR, or {ENV}=off to run without compiled functions), "
            f"or fix it: chown $USER {path} && chmod go-w {path}")


def check_directory(path: Path) -> bool:
    """Whether ``path`` exists as a safe cache directory: True if it does, False if it does not
    exist; :class:`CacheDirectoryError` if it is not a directory, is owned by another user, or the
    group or others may write it (anyone who can write it could make a later command run code)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    if not stat.S_ISDIR(st.st_mode):
        raise CacheDirectoryError(f"{ENV}: {path} is not a directory; name a directory (it is created if "
                                  f"missing) or {ENV}=off")
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        raise CacheDirectoryError(f"{ENV}: {path} is owned by another user (uid {st.st_uid}, you are "
                                  f"{os.getuid()}): libraries in it would run as you; {_remedy(path)}")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise CacheDirectoryError(f"{ENV}: {path} may be written by others (mode {stat.S_IMODE(st.st_mode):04o}; "
                                  f"allowed: no group or other write bit, e.g. 0700 or 0755): libraries in it "
                                  f"would run as you; {_remedy(path)}")
    return True


def prepare_directory(path: Path) -> Path:
    """``path`` checked (:func:`check_directory`), created with mode 0700 when missing (its missing
    parents with the default mode); returns it."""
    if not check_directory(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            path.mkdir(mode=DIRECTORY_MODE)
        except FileExistsError:  # another builder created it meanwhile: check that one
            pass
        else:
            os.chmod(path, DIRECTORY_MODE)  # mkdir's mode is masked by the umask
        check_directory(path)
    return path
