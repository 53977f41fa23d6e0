"""The public face (docs/design.md): each package's ``__init__`` names what users script
against, every name resolves to the object its module defines, the type checkers' list is the
same list, nothing loads before it is used, and the README's Python example imports only
from the faces."""

from __future__ import annotations

import ast
import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("cosim", "fmus", "guidance", "scenarios")


def _type_checking_names(pkg: str) -> set[str]:
    tree = ast.parse((ROOT / pkg / "__init__.py").read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for imp in node.body:
                assert isinstance(imp, ast.ImportFrom)
                names |= {a.asname or a.name for a in imp.names}
    return names


@pytest.mark.parametrize("pkg", PACKAGES)
def test_every_public_name_resolves_and_type_checkers_see_the_same_list(pkg: str) -> None:
    mod = importlib.import_module(pkg)
    lazy = set(mod.__all__) - {"version", "suite"}
    assert lazy == _type_checking_names(pkg)
    assert len(mod.__all__) == len(set(mod.__all__))
    for name in mod.__all__:
        obj = getattr(mod, name)
        assert obj is not None, name
        if hasattr(obj, "__module__") and not isinstance(obj, float):
            # the object its own module defines, not a copy
            home = importlib.import_module(obj.__module__)
            assert getattr(home, name) is obj, name
    assert set(mod.__all__) <= set(dir(mod))
    with pytest.raises(AttributeError, match=rf"module '{pkg}' has no attribute 'nothing'"):
        _ = mod.nothing


def test_the_faces_load_nothing_until_a_name_is_used() -> None:
    code = ("import sys, cosim, fmus, guidance, scenarios; "
            "heavy = {'pandas', 'fmpy', 'numpy', 'cvxpy', 'matplotlib', 'bokeh'}; "
            "print(sorted(heavy & {m.split('.')[0] for m in sys.modules})); "
            "from cosim import Execution; print('pandas' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout.split()
    assert out == ["[]", "True"]


def test_the_readme_python_example_uses_only_the_faces() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("From Python:\n```python\n")[1].split("```")[0]
    imports = re.findall(r"^from (\S+) import (.+)$", block, re.M)
    assert imports and {m for m, _ in imports} <= set(PACKAGES)
    for m, names in imports:
        mod = importlib.import_module(m)
        for n in names.split(","):
            assert n.strip() in mod.__all__, (m, n)
    ast.parse(block)  # and it is Python


def test_no_module_imports_another_ones_private_names() -> None:
    private = []
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
                if (isinstance(node, ast.ImportFrom) and node.module
                        and node.module.split(".")[0] in PACKAGES):
                    private += [f"{p.relative_to(ROOT)} imports {node.module}.{a.name}"
                                for a in node.names if a.name.startswith("_")]
    assert private == []


def test_a_class_that_moved_module_is_still_importable_from_where_it_was() -> None:
    import guidance.vessels as old
    from guidance.modified import ModifiedObstacleVS, SpeedUnicycleVS
    from guidance.potential import PotentialVS

    assert old.ModifiedObstacleVS is ModifiedObstacleVS
    assert old.SpeedUnicycleVS is SpeedUnicycleVS and old.PotentialVS is PotentialVS
    with pytest.raises(AttributeError, match="module 'guidance.vessels' has no attribute 'X'"):
        _ = old.X


def docstring_ids(tree: ast.AST) -> set[int]:
    """The ids of a module's docstring constants (module, classes, functions)."""
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def test_no_module_over_600_lines_and_no_function_over_60() -> None:
    """A reviewer's limits (the house issue): modules up to 600 lines, the text of generated
    C and XML aside (string literals that are not docstrings), functions up to 60."""
    long_modules, long_functions = [], []
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            text = p.read_text(encoding="utf-8")
            tree = ast.parse(text)
            docs = docstring_ids(tree)
            literal = set()
            for node in ast.walk(tree):
                if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                        and id(node) not in docs and node.end_lineno - node.lineno >= 5):
                    literal |= set(range(node.lineno + 1, node.end_lineno))
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    n = node.end_lineno - node.lineno + 1
                    if n > 60:
                        long_functions.append(f"{p.relative_to(ROOT)}:{node.name} {n}")
            n = len(text.splitlines()) - len(literal)
            if n > 600:
                long_modules.append(f"{p.relative_to(ROOT)} {n}")
    assert (long_modules, long_functions) == ([], [])
