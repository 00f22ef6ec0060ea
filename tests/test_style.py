"""House-keeping checks on the source tree (issue 6 item 10), done with :mod:`ast` only.

1. Every public function and method of the packages ``dynamics``, ``stiffness``, ``planner`` and
   ``service`` carries a type annotation on each parameter (``self``/``cls`` excepted) and a return
   annotation (``__init__`` excepted; its parameters count).
   "Public" means: the name does not start with ``_`` (``__init__`` is the one dunder that is
   checked), it is defined at module level or in a public class (classes nested in public classes
   count), and it is not nested inside another function.
2. No test module imports a private name (``from x import _y``) or imports from ``tests.conftest``
   (fixtures reach the tests through pytest, helpers belong in a module of their own).

Each check is a pure function from source text to a list of offender strings, so the tests below
also show on deliberately bad snippets that the checks can fail.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("dynamics", "stiffness", "planner", "service")


# ----------------------------------------------------------------------------------------------
# check 1: annotations on public functions
# ----------------------------------------------------------------------------------------------


def _is_public(name: str) -> bool:
    return not name.startswith("_")


def _function_offenders(fn: ast.FunctionDef | ast.AsyncFunctionDef, where: str, qualname: str) -> list[str]:
    """Missing annotations of one function: ``where`` is ``file``; entries read ``file:line name: ...``."""
    args = fn.args
    positional = [*args.posonlyargs, *args.args]
    params: list[ast.arg] = [*positional, *args.kwonlyargs]
    if args.vararg is not None:
        params.append(args.vararg)
    if args.kwarg is not None:
        params.append(args.kwarg)
    is_method = "." in qualname
    decorators = {d.id for d in fn.decorator_list if isinstance(d, ast.Name)}
    skip_first = is_method and "staticmethod" not in decorators and positional
    missing = [
        a.arg
        for i, a in enumerate(params)
        if a.annotation is None and not (skip_first and i == 0 and a.arg in ("self", "cls"))
    ]
    out = []
    if missing:
        out.append(f"{where}:{fn.lineno} {qualname}: parameter(s) without annotation: {', '.join(missing)}")
    if fn.returns is None and fn.name != "__init__":
        out.append(f"{where}:{fn.lineno} {qualname}: no return annotation")
    return out


def annotation_offenders(source: str, where: str = "<string>") -> list[str]:
    """All public functions/methods in ``source`` lacking a parameter or return annotation."""
    tree = ast.parse(source, filename=where)
    out: list[str] = []

    def visit_body(body: list[ast.stmt], prefix: str) -> None:
        for node in body:
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                if _is_public(node.name) or (prefix and node.name == "__init__"):
                    out.extend(_function_offenders(node, where, prefix + node.name))
                # bodies of functions are not visited: nested functions are private by nature
            elif isinstance(node, ast.ClassDef):
                if _is_public(node.name):
                    visit_body(node.body, prefix + node.name + ".")
            elif isinstance(node, ast.If | ast.Try | ast.With):
                # definitions under `if TYPE_CHECKING:` / `try:` at module or class level
                for sub in ("body", "orelse", "finalbody"):
                    visit_body(getattr(node, sub, []) or [], prefix)
                for handler in getattr(node, "handlers", []):
                    visit_body(handler.body, prefix)

    visit_body(tree.body, "")
    return out


def _package_modules() -> list[Path]:
    files: list[Path] = []
    for pkg in PACKAGES:
        files.extend(sorted((ROOT / pkg).rglob("*.py")))
    return files


def test_annotation_check_finds_offenders_in_a_bad_module():
    bad = '''
def good(x: float, *args: int, k: str = "a", **kw: object) -> float:
    def nested(y):
        return y
    return x

def no_return(x: float):
    return x

def bare(x, y: int) -> None:
    pass

def _private(x):
    pass

class Public:
    def __init__(self, a, b: int):
        pass

    def method(self, v) -> int:
        return 1

    @classmethod
    def make(cls, v: int):
        return cls

    @staticmethod
    def stat(self) -> None:
        pass

    def _hidden(self, z):
        pass

    class Inner:
        def deep(self, w) -> None:
            pass

class _Private:
    def method(self, v):
        pass

def star(*args, **kwargs) -> None:
    pass
'''
    found = annotation_offenders(bad, "bad.py")
    expected = [
        "bad.py:7 no_return: no return annotation",
        "bad.py:10 bare: parameter(s) without annotation: x",
        "bad.py:17 Public.__init__: parameter(s) without annotation: a",
        "bad.py:20 Public.method: parameter(s) without annotation: v",
        "bad.py:24 Public.make: no return annotation",
        # a static method's first parameter is an ordinary parameter, even when called `self`
        "bad.py:28 Public.stat: parameter(s) without annotation: self",
        "bad.py:35 Public.Inner.deep: parameter(s) without annotation: w",
        "bad.py:42 star: parameter(s) without annotation: args, kwargs",
    ]
    assert found == expected
    assert annotation_offenders("def f(a: int) -> int:\n    return a\n") == []


def test_every_public_function_is_annotated():
    files = _package_modules()
    assert len(files) > 20, f"package modules not found under {ROOT}"
    offenders: list[str] = []
    for path in files:
        rel = path.relative_to(ROOT).as_posix()
        offenders.extend(annotation_offenders(path.read_text(encoding="utf-8"), rel))
    assert not offenders, f"{len(offenders)} public function(s) lack annotations:\n" + "\n".join(offenders)


# ----------------------------------------------------------------------------------------------
# check 2: test modules import no private names and nothing from tests.conftest
# ----------------------------------------------------------------------------------------------


def import_offenders(source: str, where: str = "<string>") -> list[str]:
    """Imports of private names (``from m import _x``) or of ``tests.conftest`` in ``source``."""
    tree = ast.parse(source, filename=where)
    out: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            module = node.module or ""
            parts = module.split(".")
            if parts[-1] == "conftest" and (node.level > 0 or parts[0] in ("tests", "conftest")):
                out.append(f"{where}:{node.lineno} imports from {'.' * node.level}{module}")
                continue
            if module == "" and node.level > 0 and any(a.name == "conftest" for a in node.names):
                out.append(f"{where}:{node.lineno} imports conftest")
                continue
            private = [a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]
            if private:
                out.append(f"{where}:{node.lineno} imports private name(s) {', '.join(private)} from {module}")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name in ("tests.conftest", "conftest"):
                    out.append(f"{where}:{node.lineno} imports {a.name}")
    return out


def test_import_check_finds_offenders_in_a_bad_module():
    bad = """
import numpy as np
from numpy import __version__
from planner.timing import _private_helper, public_one
from tests.conftest import robot
from .conftest import other
from . import conftest
import tests.conftest
def f():
    from dynamics.spatial import _skew
"""
    found = import_offenders(bad, "tests/test_bad.py")
    assert found == [
        "tests/test_bad.py:4 imports private name(s) _private_helper from planner.timing",
        "tests/test_bad.py:5 imports from tests.conftest",
        "tests/test_bad.py:6 imports from .conftest",
        "tests/test_bad.py:7 imports conftest",
        "tests/test_bad.py:8 imports tests.conftest",
        "tests/test_bad.py:10 imports private name(s) _skew from dynamics.spatial",
    ]
    assert import_offenders("from planner.timing import plan_timing\nimport numpy as np\n") == []


def test_tests_import_no_private_names_and_not_conftest():
    files = sorted((ROOT / "tests").glob("*.py"))
    assert files, "no test modules found"
    offenders: list[str] = []
    for path in files:
        offenders.extend(import_offenders(path.read_text(encoding="utf-8"), path.relative_to(ROOT).as_posix()))
    assert not offenders, "test modules import private names or conftest:\n" + "\n".join(offenders)
