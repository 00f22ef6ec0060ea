"""The command line imports only what it uses: the service's database and web stack, the plotting
library and the CSV writer are imported by the commands that need them, not by `import service.cli`
(nor by the modules `stiffplan plan` imports before it writes). A fact about sys.modules in a
fresh interpreter, not a timing."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
HEAVY = ("sqlalchemy", "fastapi", "uvicorn", "starlette", "matplotlib", "polars", "toppra")


def _probe(code: str):
    """What ``code``, run in a fresh interpreter with this checkout first on the path, prints
    (as JSON) on its last line."""
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=120, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _loaded_after(code: str) -> set[str]:
    return set(_probe(f"{code}\nimport json, sys\nprint(json.dumps(sorted(m for m in sys.modules if '.' not in m)))"))


@pytest.mark.parametrize("code", [
    "import service.cli",
    # what `stiffplan plan` has imported when its CSV is about to be written
    "import service.cli, service.usecases, service.writers, planner.plan, planner.output",
])
def test_heavy_packages_are_not_imported(code):
    loaded = _loaded_after(code)
    assert "numpy" in loaded and "typer" in loaded  # the probe saw a real import
    assert not loaded & set(HEAVY), f"{code!r} imported {sorted(loaded & set(HEAVY))}"



def test_numpy_submodules_are_deferred_and_still_work():
    """After the command line's start-up, scipy's ``from numpy import *`` has not executed
    numpy.f2py or numpy.testing (their own submodules are not loaded), and the first use of each
    deferred module runs the real one: the same functions, the same results as an eager import."""
    probe = (
        "import sys, json\n"
        "import service.cli, scipy.optimize, scipy.interpolate\n"
        "before = sorted(m for m in ('numpy.f2py.f2py2e', 'numpy.testing._private', 'numpy.ma.core') "
        "if m in sys.modules)\n"
        "import numpy as np\n"
        "np.testing.assert_allclose(np.ma.masked_array([1.0, 2.0, 4.0], [0, 1, 0]).sum(), 5.0)\n"
        "print(json.dumps({'before': before, 'poly': float(np.polynomial.Polynomial([1, 2, 3])(2.0)),\n"
        "                  'after': 'numpy.testing._private' in sys.modules and 'numpy.ma.core' in sys.modules,\n"
        "                  'f2py': callable(np.f2py.run_main)}))"
    )
    got = _probe(probe)
    assert got["before"] == []
    assert got["poly"] == 1 + 2 * 2 + 3 * 4  # 1 + 2x + 3x^2 at x = 2
    assert got["after"] and got["f2py"]


def test_the_command_line_collects_garbage_less_often_but_still_collects():
    """After ``import service.cli`` the collector runs at mypy's thresholds (service.startup), and
    a reference cycle is still freed: by an explicit collection and by the automatic one once
    generation 0 passes its threshold."""
    probe = (
        "import gc, json, weakref\n"
        "import service.cli\n"
        "class Node: pass\n"
        "def cycle():\n"
        "    a, b = Node(), Node(); a.b, b.a = b, a\n"
        "    return weakref.ref(a)\n"
        "r = cycle(); gc.collect(); explicit = r() is None\n"
        "r = cycle(); junk = [[] for _ in range(gc.get_threshold()[0] + 10)]; automatic = r() is None\n"
        "print(json.dumps({'thresholds': gc.get_threshold(), 'explicit': explicit, 'automatic': automatic}))"
    )
    got = _probe(probe)
    from service.startup import GC_THRESHOLDS
    assert tuple(got["thresholds"]) == GC_THRESHOLDS
    assert got["explicit"] and got["automatic"]


def _threads_after(code: str, env_set: dict[str, str]) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                            "MKL_NUM_THREADS")}
    env.update(env_set, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    probe = (f"{code}\nimport json, os\nprint(json.dumps({{'threads': len(os.listdir('/proc/self/task')), "
             "'openblas': os.environ.get('OPENBLAS_NUM_THREADS')}))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=120, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not os.path.isdir("/proc/self/task") or len(os.sched_getaffinity(0)) < 2,
                    reason="counts threads in /proc; OpenBLAS starts workers only with several usable cores")
def test_the_command_line_runs_blas_single_threaded_unless_the_user_chose():
    """With no thread variable set, a plain ``import numpy`` starts OpenBLAS's worker thread(s) on
    a multi-core machine, and ``import service.cli`` (which sets one thread first) starts none;
    a number the user set is kept."""
    plain = _threads_after("import numpy", {})
    assert plain["threads"] > 1 and plain["openblas"] is None  # numpy's bundled OpenBLAS starts its workers
    cli = _threads_after("import service.cli", {})
    assert cli == {"threads": 1, "openblas": "1"}
    assert _threads_after("import service.cli", {"OPENBLAS_NUM_THREADS": "2"})["openblas"] == "2"
