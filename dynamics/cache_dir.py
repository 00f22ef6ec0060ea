"""Where stiffplan keeps what it compiles: one directory, ``$STIFFPLAN_CACHE_DIR`` (default
``~/.cache/stiffplan/casadi``; ``off`` disables caching). Standard library only, so the command
line's start-up (service.startup) can find it before it imports anything heavy."""
from __future__ import annotations

import os
from pathlib import Path

ENV = "STIFFPLAN_CACHE_DIR"


def default_directory() -> Path | None:
    """The cache directory, or None when disabled (STIFFPLAN_CACHE_DIR=off, 0, none or empty)."""
    v = os.environ.get(ENV)
    if v is not None and v.strip().lower() in ("off", "0", "none", ""):
        return None
    return Path(v) if v else Path.home() / ".cache" / "stiffplan" / "casadi"
