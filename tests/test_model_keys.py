"""Keys of the compiled-function cache that need no graph (dynamics.function_keys.model_key).

The key of a model Function must change with everything that shapes it -- the CasADi and numpy
versions, the kind and the gcc flags, the Function's name, the robot description, the resolution
settings and the source of the code that builds the graph -- and nothing else may be needed to
compute it: a hit loads the library without building the SX graph, and the library gives the
same values as the SX Function built from scratch (a second route: compiled C against CasADi's
virtual machine).
"""
from __future__ import annotations

import dataclasses
import os
import shutil
import time

import casadi as ca
import numpy as np
import pytest

import dynamics.function_keys as cc
from dynamics.function_keys import model_key, source_fingerprint, sources_unchanged
from dynamics.function_source import FunctionSource, function_source
from dynamics.description import load_robot
from planner.carriage import reach_key
from planner.evaluator import ResolutionSettings
from planner.nlp import nlp_key
from stiffness.symbolic import SymbolicModel, description_digest


def test_model_key_changes_with_each_of_its_inputs(monkeypatch):
    base = model_key("function", "f", ["robot-a", "settings-a"], ["dynamics"])
    assert model_key("function", "f", ["robot-a", "settings-a"], ["dynamics"]) == base  # deterministic
    others = {
        "kind": model_key("nlpsol", "f", ["robot-a", "settings-a"], ["dynamics"]),
        "name": model_key("function", "g", ["robot-a", "settings-a"], ["dynamics"]),
        "input": model_key("function", "f", ["robot-b", "settings-a"], ["dynamics"]),
        "input boundary": model_key("function", "f", ["robot-as", "ettings-a"], ["dynamics"]),
        "packages": model_key("function", "f", ["robot-a", "settings-a"], ["dynamics", "stiffness"]),
    }
    monkeypatch.setattr(ca, "__version__", ca.__version__ + ".x")
    others["casadi version"] = model_key("function", "f", ["robot-a", "settings-a"], ["dynamics"])
    monkeypatch.undo()
    monkeypatch.setattr(np, "__version__", np.__version__ + ".x")
    others["numpy version"] = model_key("function", "f", ["robot-a", "settings-a"], ["dynamics"])
    monkeypatch.undo()
    monkeypatch.setattr(cc, "CFLAGS", ("-O2", "-fPIC", "-shared"))
    others["CFLAGS"] = model_key("function", "f", ["robot-a", "settings-a"], ["dynamics"])
    monkeypatch.undo()
    assert model_key("function", "f", ["robot-a", "settings-a"], ["dynamics"]) == base
    assert base not in others.values(), [k for k, v in others.items() if v == base]
    assert len(set(others.values())) == len(others)


def test_symbolic_key_follows_the_description_content(robot):
    sym = SymbolicModel(robot)
    key = sym.key
    assert key is not None and sym._graph is None  # the key needs no graph
    assert SymbolicModel(load_robot("iwr")).key == key  # another instance of the same description
    moved = robot.tool.model_copy(update={"origin": (robot.tool.origin[0], robot.tool.origin[1],
                                                     robot.tool.origin[2] + 1e-3)})
    changed = robot.model_copy(update={"tool": moved})
    # the copy keeps the file's provenance hash, but its content (and so the key) differs
    assert changed.provenance["sha256"] == robot.provenance["sha256"]
    assert description_digest(changed) != description_digest(robot)
    assert SymbolicModel(changed).key != key


@pytest.mark.parametrize("field,value", [("index", "translational"), ("index", "deflection"), ("tool_load", 4000.0),
                                         ("stroke_margin", 0.01), ("singularity_margin", 0.25), ("nlp_tol", 1e-9)])
def test_nlp_key_follows_each_resolution_setting(robot, field, value):
    sym = SymbolicModel(robot)
    base = ResolutionSettings()
    key = nlp_key(sym, base)
    assert nlp_key(sym, ResolutionSettings()) == key
    other = dataclasses.replace(base, **{field: value})
    assert nlp_key(sym, other) != key
    assert sym._graph is None


def test_reach_key_follows_the_joint_and_differs_from_the_refinement_nlp(robot):
    sym = SymbolicModel(robot)
    s = ResolutionSettings()
    keys = {reach_key(sym, s, 0), reach_key(sym, s, 1), nlp_key(sym, s)}
    assert len(keys) == 3 and sym._graph is None


def _package(root, name: str, files: dict[str, str], age_s: float = 60.0) -> None:
    """A package ``name`` under ``root`` whose files were last modified ``age_s`` seconds before
    dynamics.function_keys was imported (as source checked out before the process started)."""
    for rel, text in files.items():
        path = root / name / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        _age(path, age_s)


def _age(path, age_s: float = 60.0) -> None:
    t = cc._IMPORTED_NS - int(age_s * 1e9)
    os.utime(path, ns=(t, t))


def test_source_fingerprint_follows_every_source_byte(tmp_path, monkeypatch):
    monkeypatch.setattr(cc, "_SOURCES", {})  # this process's fingerprints: fresh, restored afterwards
    monkeypatch.syspath_prepend(str(tmp_path))
    _package(tmp_path, "fp_pkg_a", {"__init__.py": "", "model.py": "X = 1.0\n", "sub/data.toml": "a = 1\n"})
    _package(tmp_path, "fp_pkg_b", {"__init__.py": "", "model.py": "X = 1.0\n", "sub/data.toml": "a = 1\n"})
    fa = cc._read_package("fp_pkg_a").digest
    assert cc._read_package("fp_pkg_b").digest == fa  # the same files, the same digest
    assert source_fingerprint(["fp_pkg_a"]) == source_fingerprint(["fp_pkg_a", "fp_pkg_a"])
    assert source_fingerprint(["fp_pkg_a"]) != source_fingerprint(["fp_pkg_b"])  # the package's name counts
    assert sources_unchanged()
    edits = {
        "one byte": ("model.py", "X = 2.0\n"),
        "a data file": ("sub/data.toml", "a = 2\n"),
        "a new module": ("extra.py", ""),
    }
    key = model_key("function", "f", [], ["fp_pkg_b"])
    for what, (rel, text) in edits.items():
        path = tmp_path / "fp_pkg_b" / rel
        old = path.read_text() if path.exists() else None
        path.write_text(text)
        _age(path)
        assert cc._read_package("fp_pkg_b").digest != fa, what
        monkeypatch.setattr(cc, "_SOURCES", {})  # as a new process would
        assert model_key("function", "f", [], ["fp_pkg_b"]) != key, what
        if old is None:
            path.unlink()
        else:
            path.write_text(old)
            _age(path)
    assert cc._read_package("fp_pkg_b").digest == fa
    monkeypatch.setattr(cc, "_SOURCES", {})
    assert model_key("function", "f", [], ["fp_pkg_b"]) == key
    # pycache and hidden files are not source
    (tmp_path / "fp_pkg_b" / "__pycache__").mkdir()
    (tmp_path / "fp_pkg_b" / "__pycache__" / "model.cpython-311.pyc").write_bytes(b"\0")
    (tmp_path / "fp_pkg_b" / ".#model.py").write_text("lock")
    assert cc._read_package("fp_pkg_b").digest == fa
    # a file changed after the fingerprint was taken: nothing is compiled any more
    assert source_fingerprint(["fp_pkg_a"]) is not None and sources_unchanged()
    (tmp_path / "fp_pkg_a" / "model.py").write_text("X = 3.0\n")
    _age(tmp_path / "fp_pkg_a" / "model.py", 30.0)
    assert not sources_unchanged()


def test_source_changed_under_the_running_process_disables_the_keys(tmp_path, monkeypatch):
    monkeypatch.setattr(cc, "_SOURCES", {})
    monkeypatch.syspath_prepend(str(tmp_path))
    _package(tmp_path, "fp_pkg_new", {"__init__.py": "", "model.py": "X = 1.0\n"})
    os.utime(tmp_path / "fp_pkg_new" / "model.py", ns=(time.time_ns(), time.time_ns()))  # edited just now
    assert source_fingerprint(["fp_pkg_new"]) is None
    assert model_key("function", "f", [], ["fp_pkg_new"]) is None
    cache = FunctionSource(tmp_path / "cache")
    x = ca.SX.sym("x")
    f = cache.keyed("f", None, lambda: ca.Function("f", [x], [2 * x]))
    assert f.class_name() == "SXFunction" and cache.wanted == ()  # nothing looked up, nothing recorded
    with pytest.raises(ModuleNotFoundError):
        cc._package_dirs("fp_pkg_absent")


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is needed to compile")
def test_a_hit_builds_no_graph_and_equals_the_sx_function(robot, tmp_path, monkeypatch):
    monkeypatch.setenv("STIFFPLAN_CACHE_DIR", str(tmp_path))
    cache = function_source()
    assert cache.directory == tmp_path
    miss = SymbolicModel(robot).compiled("legs")
    assert miss.class_name() == "SXFunction" and len(cache.wanted) == 1
    assert len(cache.build().compiled) == 1
    fresh = SymbolicModel(load_robot("iwr"))
    hit = fresh.compiled("legs")
    assert hit.class_name() == "External" and fresh._graph is None  # loaded without building the graph
    assert cache.hits == 1
    sx = SymbolicModel(robot).function("legs")  # the independent route: the SX graph built again
    rng = np.random.default_rng(0)
    lo, hi = robot.lower, robot.upper
    for _ in range(5):
        q = lo + (hi - lo) * rng.random(robot.n_serial)
        p = rng.normal(size=3)
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        a = np.asarray(sx(q, p, R.ravel(order="F"))).ravel()
        b = np.asarray(hit(q, p, R.ravel(order="F"))).ravel()
        np.testing.assert_allclose(b, a, rtol=1e-13, atol=1e-13)
    # another description's key misses (the same name, another library)
    moved = robot.tool.model_copy(update={"origin": (robot.tool.origin[0] + 1e-3, *robot.tool.origin[1:])})
    other = SymbolicModel(robot.model_copy(update={"tool": moved}))
    assert other.compiled("legs").class_name() == "SXFunction"
