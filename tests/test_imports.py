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


def _loaded_after(code: str) -> set[str]:
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(m for m in sys.modules if '.' not in m)))"
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=120, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("code", [
    "import service.cli",
    # what `stiffplan plan` has imported when its CSV is about to be written
    "import service.cli, service.usecases, service.writers, planner.plan, planner.output",
])
def test_heavy_packages_are_not_imported(code):
    loaded = _loaded_after(code)
    assert "numpy" in loaded and "typer" in loaded  # the probe saw a real import
    assert not loaded & set(HEAVY), f"{code!r} imported {sorted(loaded & set(HEAVY))}"

