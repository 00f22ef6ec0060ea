"""Versions of the packages a result depends on (recorded with every result)."""
from __future__ import annotations

from functools import lru_cache
from importlib import metadata

PACKAGES = ("stiffplan", "numpy", "scipy", "casadi", "osqp", "toppra", "ruckig", "pin", "pydantic")


def package_versions() -> dict:
    """{distribution name: version or None}; a new dict each call (the look-up, ~20 ms, once per
    process: installed versions do not change under a running process)."""
    return dict(_versions())


@lru_cache(maxsize=1)
def _versions() -> dict:
    out = {}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = None
    return out
