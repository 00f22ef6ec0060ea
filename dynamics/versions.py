"""Versions of the packages a result depends on (recorded with every result)."""
from __future__ import annotations

import os
import re
import sys
from functools import lru_cache
from importlib import metadata

PACKAGES = ("stiffplan", "numpy", "scipy", "casadi", "osqp", "toppra", "ruckig", "pin", "pydantic")


def package_versions() -> dict:
    """{distribution name: version or None}; a new dict each call (the look-up runs once per
    process: installed versions do not change under a running process)."""
    return dict(_versions())


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


@lru_cache(maxsize=1)
def _versions() -> dict:
    # The installed versions from the ``{name}-{version}.dist-info`` directory names on sys.path
    # (the wheel spec's naming, first match wins as for imports): one directory listing instead
    # of importlib.metadata parsing each distribution's METADATA (~30 ms in a cold process).
    # What is not found that way (e.g. an egg-info install) asks importlib.metadata.
    wanted = {_normalise(p): p for p in PACKAGES}
    out: dict = {}
    for entry in sys.path:
        try:
            names = os.listdir(entry or ".")
        except OSError:
            continue
        for d in names:
            if not d.endswith(".dist-info"):
                continue
            name, sep, version = d[: -len(".dist-info")].partition("-")
            p = wanted.get(_normalise(name))
            if sep and p is not None and p not in out:
                out[p] = version
        if len(out) == len(PACKAGES):
            break
    for p in PACKAGES:
        if p not in out:
            try:
                out[p] = metadata.version(p)
            except metadata.PackageNotFoundError:
                out[p] = None
    return {p: out[p] for p in PACKAGES}
