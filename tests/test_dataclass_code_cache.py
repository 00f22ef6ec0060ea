"""The command line's dataclass code cache (service.startup): a class defined through cached code
objects is the class an uncached definition gives (same signature, annotations, defaults, repr,
equality, hash, frozenness), a second process compiles nothing, and a damaged or disabled cache
changes nothing. Facts about the classes and files, not timings."""
from __future__ import annotations

import dataclasses
import inspect
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from service.startup import DATACLASS_CODE_FILE, DataclassCodeCache, cache_dataclass_code

ROOT = Path(__file__).parents[1]

# defined without ``from __future__ import annotations``: the annotations are the types themselves,
# so a code object compiled with this module's future flags would show as strings
CLASS_SOURCE = '''
import dataclasses
@dataclasses.dataclass(frozen=True)
class Pose:
    """A frozen dataclass with defaults, a default factory and a field left out of repr and eq."""
    x: float
    label: str = "tool"
    tags: tuple = dataclasses.field(default_factory=tuple)
    note: str = dataclasses.field(default="", repr=False, compare=False)

@dataclasses.dataclass(order=True)
class Rank:
    key: int
    name: str = ""
'''


def _define(cache: DataclassCodeCache | None, monkeypatch) -> dict:
    """Execute CLASS_SOURCE with the dataclasses module's exec routed through ``cache`` (or not)."""
    with monkeypatch.context() as m:
        if cache is not None:
            m.setattr(dataclasses, "exec", cache.exec, raising=False)
        ns: dict = {}
        exec(compile(CLASS_SOURCE, "<classes>", "exec", dont_inherit=True), ns)
    return ns


def _behaviour(ns: dict) -> dict:
    Pose, Rank = ns["Pose"], ns["Rank"]
    p, q = Pose(1.0), Pose(1.0, note="other")
    try:
        p.x = 2.0
        frozen = False
    except dataclasses.FrozenInstanceError:
        frozen = True
    return {
        "signature": str(inspect.signature(Pose)),
        "init_annotations": {k: v for k, v in Pose.__init__.__annotations__.items()},
        "repr": repr(p), "eq_ignores_note": p == q, "hash_equal": hash(p) == hash(q), "frozen": frozen,
        "factory_default": Pose(0.0).tags == (),
        "order": sorted([Rank(2, "b"), Rank(1, "z"), Rank(2, "a")]) == [Rank(1, "z"), Rank(2, "a"), Rank(2, "b")],
        "rank_repr": repr(Rank(3)),
    }


def test_cached_classes_are_the_uncached_classes_and_a_second_process_compiles_nothing(tmp_path, monkeypatch):
    path = tmp_path / DATACLASS_CODE_FILE
    reference = _behaviour(_define(None, monkeypatch))
    assert reference["init_annotations"]["x"] is float  # the real type: no inherited __future__ flags

    first = DataclassCodeCache(path)
    assert _behaviour(_define(first, monkeypatch)) == reference
    assert first.misses > 0 and first.hits == 0
    assert first.save() and path.is_file()

    second = DataclassCodeCache(path)  # as the next command loads it
    assert _behaviour(_define(second, monkeypatch)) == reference
    assert second.misses == 0 and second.hits == first.misses
    mtime = path.stat().st_mtime_ns
    assert not second.save() and path.stat().st_mtime_ns == mtime  # nothing new: the file is not rewritten


@pytest.mark.parametrize("damage", [b"", b"not marshal data", b"\xff" * 64])
def test_a_damaged_file_is_ignored_and_replaced(tmp_path, monkeypatch, damage):
    path = tmp_path / DATACLASS_CODE_FILE
    path.write_bytes(damage)
    cache = DataclassCodeCache(path)
    assert cache.codes == {}
    reference = _behaviour(_define(None, monkeypatch))
    assert _behaviour(_define(cache, monkeypatch)) == reference
    assert cache.save()
    assert DataclassCodeCache(path).codes.keys() == cache.codes.keys()


def test_caching_off_leaves_the_dataclasses_module_alone(monkeypatch):
    monkeypatch.setenv("STIFFPLAN_CACHE_DIR", "off")
    monkeypatch.delattr(dataclasses, "exec", raising=False)
    assert cache_dataclass_code() is None
    assert not hasattr(dataclasses, "exec")


@pytest.mark.skipif(sys.version_info[:2] != (3, 11),
                    reason="the cache is installed only on the dataclasses implementation it was checked on")
def test_the_command_line_writes_the_cache_once_and_then_reads_it(tmp_path):
    """Two fresh interpreters import what ``stiffplan plan`` imports: the first compiles and writes
    the file into $STIFFPLAN_CACHE_DIR, the second finds every method compiled and leaves it alone."""
    env = {**os.environ, "STIFFPLAN_CACHE_DIR": str(tmp_path), "STIFFPLAN_CACHE_COMPILE": "off",
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    probe = ("import json, dataclasses\nimport service.cli, service.usecases, planner.plan, planner.output\n"
             "c = dataclasses.exec.__self__\nprint(json.dumps({'hits': c.hits, 'misses': c.misses}))")

    def run():
        out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=ROOT,
                             timeout=120, check=True)
        return json.loads(out.stdout.strip().splitlines()[-1])

    first = run()
    path = tmp_path / DATACLASS_CODE_FILE
    assert first["misses"] > 50 and path.is_file()  # the project's own dataclasses alone are about 80
    mtime = path.stat().st_mtime_ns
    second = run()
    assert second == {"hits": first["hits"] + first["misses"], "misses": 0}
    assert path.stat().st_mtime_ns == mtime


def test_cache_info_lists_and_cache_clear_deletes_the_file(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from service.cli import app
    monkeypatch.setenv("STIFFPLAN_CACHE_DIR", str(tmp_path))
    (tmp_path / "stiffness-0123.so").write_bytes(b"\x7fELF")
    cache = DataclassCodeCache(tmp_path / DATACLASS_CODE_FILE)
    _define(cache, monkeypatch)
    assert cache.save()
    info = CliRunner().invoke(app, ["cache", "info"])
    assert info.exit_code == 0, info.output
    assert "1 compiled function(s)" in info.output and DATACLASS_CODE_FILE in info.output
    cleared = CliRunner().invoke(app, ["cache", "clear"])
    assert cleared.exit_code == 0, cleared.output
    assert "removed 1 compiled function(s)" in cleared.output
    assert sorted(tmp_path.iterdir()) == []
