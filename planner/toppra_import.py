"""Import toppra without importing matplotlib.

toppra imports ``matplotlib.pyplot`` at import time (for its plotting helpers, which stiffplan
never calls); that costs ~0.6 s of a cold command's start. :func:`import_toppra` imports toppra
with stand-ins for ``matplotlib`` and ``matplotlib.pyplot`` in ``sys.modules`` that load the
real modules on first attribute access, so toppra's own plotting still works if someone calls
it, and ``import matplotlib`` elsewhere gets the real module.
"""
from __future__ import annotations

import importlib
import sys
import types
from typing import Any

_NAMES = ("matplotlib", "matplotlib.pyplot")


class _Deferred(types.ModuleType):
    """A placeholder module: the first attribute access imports the real one and delegates."""

    def __getattr__(self, attr: str) -> Any:
        real = _load_real()[self.__name__]
        return getattr(real, attr)


def _load_real() -> dict:
    for name in _NAMES:
        if isinstance(sys.modules.get(name), _Deferred):
            del sys.modules[name]
    return {name: importlib.import_module(name) for name in _NAMES}


def import_toppra() -> types.ModuleType:
    """The toppra module, imported without matplotlib when matplotlib is not loaded yet."""
    if "toppra" in sys.modules:
        return sys.modules["toppra"]
    placed = []
    if "matplotlib" not in sys.modules:
        for name in _NAMES:
            sys.modules[name] = _Deferred(name)
            placed.append(name)
        sys.modules["matplotlib"].pyplot = sys.modules["matplotlib.pyplot"]  # for "import a.b as c"
    try:
        return importlib.import_module("toppra")
    finally:
        for name in placed:
            # keep the placeholders only as long as nothing else needed the real modules
            if isinstance(sys.modules.get(name), _Deferred):
                del sys.modules[name]
