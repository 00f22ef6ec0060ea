"""Where the model's CasADi Functions come from (dynamics.function_source): plain by default,
compiled from the cache directory when a build put them there.

Small functions stand in for the model's where the point is the mechanism (gcc compiles them in a
fraction of a second): a miss hands out the SX function and wants it; after a build, a new source
loads the compiled library, which gives the same values (a second route: compiled C against the
SX virtual machine); an NLP solved from the compiled library reaches the same optimum. The IWR's
own evaluators (stiffness, legs, leg Jacobian, singularity; seconds of gcc) are compiled by
``stiffplan cache build --only-model`` and a plan from them equals the plan from the plain
Functions to 1e-9. The IWR's NLP is not compiled here: gcc takes minutes and 1.3-1.5 GB on it.
The directory is created 0700, refused when others may write it, another user owns it or it is a
file, and pruned to a size cap, least recently used first.
"""
from __future__ import annotations

import os
import shutil
import stat

import casadi as ca
import numpy as np
import pytest
from typer.testing import CliRunner

from dynamics.cache_dir import CacheDirectoryError, prepare_directory
from dynamics.function_keys import function_key
from dynamics.function_source import FunctionSource, function_source, prune

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is needed to compile")


def _f(scale: float = 2.0, name: str = "model_f") -> ca.Function:
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 2)
    return ca.Function(name, [x, p], [ca.sin(x) * p[0] + scale * ca.sumsqr(x) * p[1], ca.jacobian(ca.sin(x), x)],
                       ["x", "p"], ["y", "J"])


def test_miss_build_hit_same_values(tmp_path):
    f = _f()
    src = FunctionSource(tmp_path / "c")
    g = src.function(f)
    assert g is f and len(src.wanted) == 1  # plain: the SX function, wanted
    result = src.build()
    assert len(result.compiled) == 1 and src.wanted == ()
    fresh = FunctionSource(tmp_path / "c")
    h = fresh.function(_f())  # rebuilt from scratch: same content, same key
    assert fresh.hits == 1 and h.class_name() == "External"
    x, p = np.array([0.3, -1.2, 2.0]), np.array([1.5, 0.25])
    for a, b in zip(f(x, p), h(x, p)):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-14, atol=1e-15)
    assert function_key(_f(3.0)) != function_key(_f())  # another function, another library


def test_parallel_jobs_compile_each_wanted_function_once_with_progress(tmp_path):
    src = FunctionSource(tmp_path / "c")
    fs = [_f(1.0 + k, f"f{k}") for k in range(3)]
    for f in fs:
        src.function(f)
    seen = []
    result = src.build(jobs=2, progress=lambda done, total, name: seen.append((done, total)))
    assert sorted(result.compiled) == sorted(p.name for p in (tmp_path / "c").glob("*.so")) and len(result.compiled) == 3
    assert seen == [(1, 3), (2, 3), (3, 3)]
    assert not list((tmp_path / "c").glob(".build-*")) and not list((tmp_path / "c").glob("*.building"))
    fresh = FunctionSource(tmp_path / "c")
    x, p = np.array([0.1, 0.2, -0.4]), np.array([0.7, -2.0])
    for f in fs:
        np.testing.assert_allclose(np.asarray(fresh.function(f)(x, p)[0]), np.asarray(f(x, p)[0]), rtol=1e-14)
    assert fresh.hits == 3 and fresh.build().compiled == ()  # nothing left to compile


def test_nlp_from_the_compiled_library(tmp_path):
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 1)
    problem = ca.Function("nlp", [x, p], [(x[0] - p[0]) ** 2 + 10 * (x[1] - x[0] ** 2) ** 2, x[0] + x[1]],
                          ["x", "p"], ["f", "g"])
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
    src = FunctionSource(tmp_path)
    sx = src.nlpsol("s", problem, opts)
    assert len(src.build().compiled) == 1
    compiled = FunctionSource(tmp_path).nlpsol("s", problem, opts)
    a = sx(x0=[0.5, 0.5], p=[1.0], lbg=-np.inf, ubg=1.5)
    b = compiled(x0=[0.5, 0.5], p=[1.0], lbg=-np.inf, ubg=1.5)
    np.testing.assert_allclose(np.asarray(b["x"]), np.asarray(a["x"]), atol=1e-9)
    assert float(a["g"]) == pytest.approx(1.5, abs=1e-8)  # the constraint is active at the optimum


def test_disabled_source_returns_the_function(monkeypatch):
    monkeypatch.setenv("STIFFPLAN_CACHE_DIR", "off")
    src = function_source()
    f = _f()
    assert not src.enabled and src.function(f) is f and src.wanted == ()


def test_the_directory_is_created_private_and_an_unsafe_one_is_refused(tmp_path):
    old = os.umask(0o022)
    try:
        d = prepare_directory(tmp_path / "a" / "cache")
    finally:
        os.umask(old)
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    (d / "x.so").write_bytes(b"\0")
    d.chmod(0o777)  # others may write: anyone could plant a library
    src = FunctionSource(d)
    with pytest.raises(CacheDirectoryError, match=r"may be written by others \(mode 0777"):
        src.function(_f())
    with pytest.raises(CacheDirectoryError, match="0777"):
        src.build()
    d.chmod(0o720)  # group-writable: refused too
    with pytest.raises(CacheDirectoryError, match="0720"):
        FunctionSource(d).function(_f())
    d.chmod(0o755)  # readable by others, written by the owner alone: accepted
    assert FunctionSource(d).function(f := _f()) is f
    a_file = tmp_path / "file"
    a_file.write_text("")
    with pytest.raises(CacheDirectoryError, match="is not a directory"):
        FunctionSource(a_file).function(_f())
    if os.geteuid() == 0:  # only root can give a directory away
        other = tmp_path / "other"
        other.mkdir(mode=0o700)
        os.chown(other, 65534, 65534)
        with pytest.raises(CacheDirectoryError, match="owned by another user"):
            FunctionSource(other).function(_f())


def test_prune_removes_the_least_recently_used_down_to_the_cap(tmp_path):
    sizes = {"a.so": 400, "b.so": 300, "c.so": 200, "d.so": 100}  # a oldest ... d newest
    for k, (name, size) in enumerate(sizes.items()):
        (tmp_path / name).write_bytes(b"\0" * size)
        os.utime(tmp_path / name, (1e9 + k, 1e9 + k))
    assert prune(tmp_path, 600) == ("a.so",)  # d + c + b = 600 fit, + a does not
    assert sorted(p.name for p in tmp_path.glob("*.so")) == ["b.so", "c.so", "d.so"]
    os.utime(tmp_path / "b.so")  # b used just now: c is the oldest
    assert prune(tmp_path, 450) == ("c.so",)  # b 300 + d 100 fit, + c does not
    assert sorted(p.name for p in tmp_path.glob("*.so")) == ["b.so", "d.so"]


def test_the_same_plan_from_compiled_and_plain_model_functions(robot, tmp_path, monkeypatch):
    """``stiffplan cache build --only-model --jobs 2 --quiet`` compiles the IWR's evaluators; a fresh
    planner then takes them from the library (the source counts the hits), and its plan of a
    short line equals the plan of a planner on the plain Functions to 1e-9."""
    from planner.paths import load_path
    from planner.plan import plan_path
    from planner.settings import PlanSettings
    from planner.warm import Planner
    from service.cli import app
    d = tmp_path / "cache"
    r = CliRunner().invoke(app, ["cache", "build", "--only-model", "--jobs", "2", "--quiet"], env={"STIFFPLAN_CACHE_DIR": str(d)})
    assert r.exit_code == 0 and "5 function(s) compiled" in r.output, r.output
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    line = tmp_path / "line.csv"
    line.write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,feed_mm_s\n"
                    "1495,1000,0,150,0,-150,10\n1505,1000,0,150,0,-150,10\n")
    s = PlanSettings(seed=0, spacing=2.5e-3)
    monkeypatch.setenv("STIFFPLAN_CACHE_DIR", "off")
    plain = plan_path(load_path(line), robot, s, planner=Planner(robot, s.resolution()))
    monkeypatch.setenv("STIFFPLAN_CACHE_DIR", str(d))
    src = function_source()
    compiled = plan_path(load_path(line), robot, s, planner=Planner(robot, s.resolution()))
    assert src.hits >= 3  # stiffness, stiffness_K, legs_jacobian from the libraries
    assert plain.success and compiled.success
    np.testing.assert_allclose(compiled.q, plain.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(compiled.index, plain.index, rtol=1e-9)
    assert compiled.trajectory.q.shape == plain.trajectory.q.shape
    np.testing.assert_allclose(compiled.trajectory.q, plain.trajectory.q, rtol=0, atol=1e-9)
