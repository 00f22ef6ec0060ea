"""Versions of the packages a result depends on (recorded with every result)."""
from __future__ import annotations

from importlib import metadata

PACKAGES = ("stiffplan", "numpy", "scipy", "casadi", "osqp", "toppra", "ruckig", "pin", "pydantic")


def package_versions() -> dict:
    out = {}
    for p in PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = None
    return out
