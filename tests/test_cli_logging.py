"""The command line's logging (issue 17): the library's warnings reach stderr by default (nothing
hides them), ``--quiet`` silences them, ``--verbose`` adds INFO records, and the two flags exclude
each other. The warning used: a damaged compiled library in the cache directory, which the
command reports and replaces by the plain CasADi Function (the same numbers as with the cache off:
the second route). Run in subprocesses: in-process, pytest's own log handlers would stand in for
the interpreter's last-resort handler."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["stiffness", "--joints", "1.749,0.356,28.8,-77.1", "--pose", "1.5,1.0,0,150,0,-150", "--json"]


def _stiffness(cache: str, *flags: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "STIFFPLAN_CACHE_DIR": cache, "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "service.cli", *ARGS, *flags], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def damaged(tmp_path_factory) -> Path:
    """A cache directory whose libraries for the IWR's model Functions are not libraries."""
    from dynamics.function_source import FunctionSource
    from service.usecases import resolve_robot
    from stiffness.symbolic import FUNCTION_OUTPUTS, SymbolicModel
    d = tmp_path_factory.mktemp("cache")
    d.chmod(0o700)
    sym = SymbolicModel(resolve_robot("iwr"))
    cache = FunctionSource(d)
    for name in FUNCTION_OUTPUTS:
        cache.derived(name, sym.key, lambda n=name: sym.function(n))
    assert len(cache.wanted) == len(FUNCTION_OUTPUTS)
    for p in cache.wanted:
        p.write_bytes(b"not a shared library")
    return d


@pytest.fixture(scope="module")
def plain() -> dict:
    """The command's JSON computed here with the cache off (the plain Functions)."""
    import numpy as np

    from dynamics.spatial import rpy_to_matrix
    from service.usecases import resolve_robot
    from stiffness.report import stiffness_report
    q = np.array([1.749, 0.356, np.radians(28.8), np.radians(-77.1)])
    rep = stiffness_report(resolve_robot("iwr"), q, np.array([1.5, 1.0, 0.0]),
                           rpy_to_matrix(np.radians([150.0, 0.0, -150.0])), tool_load=5000.0)
    return json.loads(json.dumps(rep.to_dict()))


def test_warnings_show_by_default_and_quiet_silences_them(damaged, plain):
    shown = _stiffness(str(damaged))
    assert shown.returncode == 0, shown.stderr
    assert "cannot load" in shown.stderr and ".so" in shown.stderr, shown.stderr
    assert json.loads(shown.stdout) == plain  # the plain Functions served: the same numbers
    quiet = _stiffness(str(damaged), "--quiet")
    assert quiet.returncode == 0 and quiet.stderr.strip() == "", quiet.stderr
    assert json.loads(quiet.stdout) == plain


def test_verbose_and_quiet_exclude_each_other(damaged):
    r = _stiffness(str(damaged), "--verbose", "--quiet")
    assert r.returncode == 2 and "--verbose and --quiet" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert json.loads(r.stdout)["error"]["field"] == "--quiet"  # --json: the failure as one JSON object
