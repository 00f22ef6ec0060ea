"""The command line imports only what it uses: the service's database and web stack, the plotting
library and the CSV writer are imported by the commands that need them, not by `import service.cli`
(nor by the modules `stiffplan plan` imports before it writes). A fact about sys.modules in a
fresh interpreter, not a timing."""
from __future__ import annotations

import ast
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



def test_the_command_line_leaves_the_interpreter_as_python_made_it():
    """``import service.cli`` and running a command change nothing process-wide: the collector's
    thresholds, the BLAS thread variables, the dataclasses module, the numpy submodules (real
    modules, not lazily loaded stand-ins) and the root logger's handlers are those of a plain
    interpreter that imported numpy and scipy (the second route: the same probe without stiffplan)."""
    state = (
        "import dataclasses, gc, json, logging, os, sys, types\n"
        "import numpy, scipy.optimize, scipy.interpolate\n"
        "mods = ('numpy.ma', 'numpy.testing', 'numpy.polynomial')\n"
        "print(json.dumps({'gc': gc.get_threshold(), 'blas': [os.environ.get(v) for v in "
        "('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')],\n"
        "  'exec': 'exec' in vars(dataclasses), 'handlers': [type(h).__name__ for h in logging.getLogger().handlers],\n"
        "  'lazy': [m for m in mods if m in sys.modules and type(sys.modules[m]) is not types.ModuleType]}))"
    )
    plain = _probe(state)
    run = ("import sys\nsys.argv = ['stiffplan', 'stiffness', '--joints', '1.749,0.356,28.8,-77.1', '--pose', "
           "'1.5,1.0,0,150,0,-150', '--json']\nimport service.cli, service.entry\ntry:\n    service.entry.main()\n"
           "except SystemExit:\n    pass\n")
    assert _probe(run + state) == plain
    assert plain["exec"] is False and plain["lazy"] == [] and plain["handlers"] == []


def test_numpy_submodules_work_from_many_threads_at_once():
    """The first use of numpy.ma and numpy.testing from 16 threads released together, after the
    command line's imports (as a freshly started server handles concurrent requests): every
    thread gets the real functions and the right values. Lazily loaded stand-ins (Python 3.11's
    LazyLoader) failed this with "module 'numpy.ma' has no attribute 'isMaskedArray'"."""
    probe = (
        "import json, threading\n"
        "import service.cli, scipy.optimize, scipy.interpolate\n"
        "import numpy as np\n"
        "gate = threading.Barrier(16); errors = []; sums = []\n"
        "def use():\n"
        "    gate.wait()\n"
        "    try:\n"
        "        a = np.ma.masked_array([1.0, 2.0, 4.0], [0, 1, 0])\n"
        "        sums.append(float(a.sum()) if np.ma.isMaskedArray(a) else None)\n"
        "        np.testing.assert_allclose(np.polynomial.Polynomial([1, 2, 3])(2.0), 17.0)\n"
        "    except Exception as e:\n"
        "        errors.append(repr(e))\n"
        "threads = [threading.Thread(target=use) for _ in range(16)]\n"
        "[t.start() for t in threads]; [t.join() for t in threads]\n"
        "print(json.dumps({'errors': errors, 'sums': sums}))"
    )
    got = _probe(probe)
    assert got["errors"] == []
    assert got["sums"] == [5.0] * 16  # 1 + 4, the masked 2 left out


def test_plots_keep_the_users_matplotlib_backend_and_do_not_load_pyplot(tmp_path):
    """Writing a command's plots (here ``stiffplan axis --plots``) chooses no matplotlib backend
    and registers no pyplot figure: a backend the user chose (MPLBACKEND=svg) is still the one in
    use afterwards, and matplotlib.pyplot was never imported (matplotlib.use("Agg") switched it)."""
    probe = (
        "import json, sys\n"
        f"sys.argv = ['stiffplan', 'axis', 'examples/axis/moog_30_417.toml', '--duration', '0.05', '--out', "
        f"{str(tmp_path / 'a.csv')!r}, '--plots', {str(tmp_path / 'plots')!r}]\n"
        "import service.cli, service.entry\n"
        "try:\n    service.entry.main()\nexcept SystemExit as e:\n    code = e.code\n"
        "import matplotlib\n"
        "print(json.dumps({'code': code, 'backend': matplotlib.get_backend(), 'pyplot': 'matplotlib.pyplot' in sys.modules}))"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "svg"}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=300, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got == {"code": 0, "backend": "svg", "pyplot": False}, out.stderr
    pngs = sorted((tmp_path / "plots").glob("*.png"))
    assert len(pngs) == 4 and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


# ----------------------------------------------------------------------------- the import graph

PACKAGES = ("dynamics", "stiffness", "planner", "service")  # the layers, lowest first


def _package_modules() -> dict[str, Path]:
    """module name -> file of every module of the four packages."""
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> list[tuple[str, int, bool]]:
    """(imported module of the packages, line, under ``if TYPE_CHECKING``) for every import
    statement of the module, at any depth (function-level imports too). ``from a import b`` is an
    import of module a.b when that is a module, else of a; a name outside the modules is taken as
    its closest enclosing module. A ``if __name__ == "__main__":`` block is skipped (it runs only
    as the script ``__main__``, another module than ``name``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: list[tuple[str, int, bool]] = []

    def add(target: str, line: int, typing_only: bool) -> None:
        while target and target not in modules:
            target = target.rpartition(".")[0]
        if target and target != name:
            found.append((target, line, typing_only))

    def visit(node: ast.AST, typing_only: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and ast.unparse(child.test) == "__name__ == '__main__'":
                continue
            if isinstance(child, ast.If) and ast.unparse(child.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
                for c in child.body:
                    visit_statement(c, True)
                for c in child.orelse:
                    visit_statement(c, typing_only)
                continue
            visit_statement(child, typing_only)

    def visit_statement(child: ast.AST, typing_only: bool) -> None:
        if isinstance(child, ast.Import):
            for alias in child.names:
                add(alias.name, child.lineno, typing_only)
        elif isinstance(child, ast.ImportFrom):
            base = ".".join(package[:len(package) - child.level + 1] + [child.module or ""]).strip(".") \
                if child.level else (child.module or "")
            for alias in child.names:
                sub = f"{base}.{alias.name}"
                add(sub if sub in modules else base, child.lineno, typing_only)
        visit(child, typing_only)

    visit(tree, False)
    return found


def import_graph() -> dict[str, list[tuple[str, int, bool]]]:
    modules = _package_modules()
    return {m: _imports(m, p, modules) for m, p in modules.items()}


def import_cycles(graph: dict[str, list[tuple[str, int, bool]]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w, _, _ in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            strong(v)
    return cycles


def layer_violations(graph: dict[str, list[tuple[str, int, bool]]]) -> list[str]:
    """Imports against service -> planner -> stiffness -> dynamics (a lower package importing a
    higher one), typing-only imports included."""
    rank = {p: i for i, p in enumerate(PACKAGES)}
    return [f"{m} line {line} imports {t}" for m, edges in graph.items() for t, line, _ in edges
            if rank[t.split(".")[0]] > rank[m.split(".")[0]]]


def test_the_four_packages_import_without_cycles_and_downwards_only():
    """No module of dynamics, stiffness, planner and service imports itself through others
    (function-level and typing-only imports count: a cycle of types is a cycle of modules), and no
    package imports one above it."""
    graph = import_graph()
    assert len(graph) > 100 and sum(map(len, graph.values())) > 300  # the graph was read
    cycles = import_cycles(graph)
    detail = [f"{' <-> '.join(c)}: " + "; ".join(f"{m}:{line} -> {t}" for m in c for t, line, _ in graph[m] if t in c)
              for c in cycles]
    assert not cycles, "import cycles:\n" + "\n".join(detail)
    assert not layer_violations(graph)


def test_the_graph_finds_a_function_level_cycle_and_a_layer_violation(tmp_path):
    """The checks themselves on a made-up graph: a -> b at module level, b -> a inside a function
    is a cycle; dynamics importing planner is a violation."""
    g = {"planner.a": [("planner.b", 3, False)], "planner.b": [("planner.a", 9, False)],
         "dynamics.c": [("planner.a", 1, True)]}
    assert import_cycles(g) == [["planner.a", "planner.b"]]
    assert layer_violations(g) == ["dynamics.c line 1 imports planner.a"]
    (tmp_path / "m.py").write_text("import json\n\ndef f():\n    from planner import plan\n    return plan\n")
    mods = {"planner": ROOT / "planner/__init__.py", "planner.plan": ROOT / "planner/plan.py", "planner.m": tmp_path / "m.py"}
    assert _imports("planner.m", tmp_path / "m.py", mods) == [("planner.plan", 4, False)]
