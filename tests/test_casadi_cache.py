"""The on-disk cache of compiled CasADi functions (dynamics.casadi_cache).

Small functions stand in for the model's (gcc compiles them in a fraction of a second): a miss
returns the SX function and records it; after building, a new cache loads the compiled library,
which gives the same values (a second route: compiled C against the SX virtual machine); the key
changes with the function; an NLP solved from the compiled library reaches the same optimum.
"""
from __future__ import annotations

import shutil

import casadi as ca
import numpy as np
import pytest

from dynamics.casadi_cache import FunctionCache, function_key

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is needed to compile")


def _f(scale: float = 2.0) -> ca.Function:
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 2)
    return ca.Function("model_f", [x, p], [ca.sin(x) * p[0] + scale * ca.sumsqr(x) * p[1], ca.jacobian(ca.sin(x), x)],
                       ["x", "p"], ["y", "J"])


def test_miss_build_hit_same_values(tmp_path):
    f = _f()
    cache = FunctionCache(tmp_path)
    g = cache.function(f)
    assert g is f and len(cache.missing) == 1  # a miss: the SX function, recorded
    assert cache.build_now() == 1 and cache.missing == ()
    fresh = FunctionCache(tmp_path)
    h = fresh.function(_f())  # rebuilt from scratch: same content, same key
    assert fresh.hits == 1 and h.class_name() == "External"
    x, p = np.array([0.3, -1.2, 2.0]), np.array([1.5, 0.25])
    for a, b in zip(f(x, p), h(x, p)):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-14, atol=1e-15)
    assert function_key(_f(3.0)) != function_key(_f())  # another function, another library


def test_nlp_from_the_compiled_library(tmp_path):
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 1)
    problem = ca.Function("nlp", [x, p], [(x[0] - p[0]) ** 2 + 10 * (x[1] - x[0] ** 2) ** 2, x[0] + x[1]],
                          ["x", "p"], ["f", "g"])
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
    cache = FunctionCache(tmp_path)
    sx = cache.nlpsol("s", problem, opts)
    assert cache.build_now() == 1
    compiled = FunctionCache(tmp_path).nlpsol("s", problem, opts)
    a = sx(x0=[0.5, 0.5], p=[1.0], lbg=-np.inf, ubg=1.5)
    b = compiled(x0=[0.5, 0.5], p=[1.0], lbg=-np.inf, ubg=1.5)
    np.testing.assert_allclose(np.asarray(b["x"]), np.asarray(a["x"]), atol=1e-9)
    assert float(a["g"]) == pytest.approx(1.5, abs=1e-8)  # the constraint is active at the optimum


def test_disabled_cache_returns_the_function(monkeypatch):
    monkeypatch.setenv("STIFFPLAN_CACHE_DIR", "off")
    cache = FunctionCache()
    f = _f()
    assert not cache.enabled and cache.function(f) is f and cache.missing == ()
