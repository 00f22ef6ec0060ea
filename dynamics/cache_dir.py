"""Where stiffplan keeps what it compiles: one directory, ``$STIFFPLAN_CACHE_DIR`` (default
``~/.cache/stiffplan/casadi``; ``off`` disables caching). Standard library only.

A setting that cannot be a directory (it names an existing file, or a path under a file) also
disables the cache: :func:`default_directory` returns None and :func:`unusable_reason` says why
(the command line prints it as a warning and runs without the cache; only speed is lost)."""
from __future__ import annotations

import os
from pathlib import Path

ENV = "STIFFPLAN_CACHE_DIR"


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
