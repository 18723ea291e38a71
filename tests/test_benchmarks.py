"""The benchmark scripts still name what the package has.

Running them takes minutes, so CI does not; a rename in the package (a private
constant moved to ``skpbd._numeric``, a helper renamed) would then only show
when someone next runs the script. This test reads every script and checks that
each name it imports from skpbd, and each attribute it reads from an imported
skpbd module (``_wrapped.BLOCK_ELEMENTS``), exists.
"""

from __future__ import annotations

import ast
import importlib
import types
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"
SCRIPTS = sorted(BENCHMARKS.glob("*.py"))


def _skpbd_bindings(tree: ast.Module) -> tuple[dict[str, object], list[str]]:
    """Local names bound to skpbd modules, and the problems with the imports."""
    modules: dict[str, object] = {}
    problems = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "skpbd":
                    module = importlib.import_module(alias.name)
                    modules[alias.asname or alias.name.split(".")[0]] = (
                        module if alias.asname else importlib.import_module("skpbd")
                    )
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module.split(".")[0] != "skpbd":
                continue
            parent = importlib.import_module(node.module)
            for alias in node.names:
                name = alias.asname or alias.name
                try:
                    modules[name] = importlib.import_module(
                        f"{node.module}.{alias.name}"
                    )
                    continue
                except ModuleNotFoundError:
                    pass
                if not hasattr(parent, alias.name):
                    problems.append(f"line {node.lineno}: {node.module}.{alias.name}")
    return modules, problems


def _missing_names(source: str) -> list[str]:
    """Names a script imports from skpbd, or reads from an imported skpbd
    module, that do not exist, as ``"line N: module.name"``."""
    tree = ast.parse(source)
    modules, problems = _skpbd_bindings(tree)
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and isinstance(modules.get(node.value.id), types.ModuleType)
            and not hasattr(modules[node.value.id], node.attr)
        ):
            problems.append(f"line {node.lineno}: {node.value.id}.{node.attr}")
    return problems


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_benchmark_names_exist(script):
    problems = _missing_names(script.read_text())
    assert not problems, f"{script.name} names what skpbd does not have: {problems}"


def test_the_check_finds_a_missing_name():
    # The oracle of the check itself: a script reading a renamed constant, or
    # importing a removed name, fails; one reading what exists passes.
    bad = (
        "from skpbd.mixture import _wrapped_density as w\n"
        "from skpbd._numeric import _BLOCK_ELEMENTS\n"
        "print(w._BLOCK_ELEMENTS, w.BLOCK_ELEMENTS)\n"
    )
    assert _missing_names(bad) == [
        "line 2: skpbd._numeric._BLOCK_ELEMENTS",
        "line 3: w._BLOCK_ELEMENTS",
    ]
    assert _missing_names("import skpbd\nprint(skpbd.GMM)\n") == []
    assert len(SCRIPTS) >= 10
