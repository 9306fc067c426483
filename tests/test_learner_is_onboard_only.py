"""learner/ runs unchanged on the drone, where there is no harness: no module under it may import harness."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

LEARNER = Path(__file__).resolve().parents[1] / "learner"
MODULES = sorted(LEARNER.rglob("*.py"))


def harness_imports(source: str) -> list[str]:
    """Every import of harness in `source`: import statements, and importlib/__import__ with a literal name."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module or ""] if node.level == 0 else []
        elif isinstance(node, ast.Call) and _is_dynamic_import(node.func) and node.args:
            arg = node.args[0]
            names = [arg.value] if isinstance(arg, ast.Constant) and isinstance(arg.value, str) else []
        else:
            continue
        found += [f"line {node.lineno}: {n}" for n in names if n == "harness" or n.startswith("harness.")]
    return found


def _is_dynamic_import(func: ast.expr) -> bool:
    if isinstance(func, ast.Name):
        return func.id in ("__import__", "import_module")
    return isinstance(func, ast.Attribute) and func.attr == "import_module"


def test_the_scan_finds_every_kind_of_harness_import():
    source = "\n".join([
        "import harness",
        "import os, harness.i2c as bus",
        "from harness.tof import TofRing",
        "import importlib; importlib.import_module('harness.sim')",
        "__import__('harness')",
        "import harnessing, learner.harness_free",  # not harness
        "from . import harness",  # learner's own module of that name, were there one
    ])  # fmt: skip
    assert [f.split(": ")[1] for f in harness_imports(source)] == [
        "harness", "harness.i2c", "harness.tof", "harness.sim", "harness",
    ]  # fmt: skip


def test_there_are_learner_modules_to_scan():
    assert LEARNER / "__init__.py" in MODULES and len(MODULES) > 10


@pytest.mark.parametrize("path", MODULES, ids=[str(p.relative_to(LEARNER)) for p in MODULES])
def test_no_learner_module_imports_harness(path: Path):
    assert harness_imports(path.read_text()) == [], f"{path} imports harness"
