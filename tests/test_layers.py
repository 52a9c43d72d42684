"""The library's import boundary (``../shared/DESIGN.md``, Layers).

1. Nothing in ``mpjax/`` but ``mpjax.cli`` needs the application (``tasks``, ``benchmarks``):
   every other module imports in a fresh interpreter in which those packages cannot be
   imported at all.
2. Each module imports only from its own layer or below (a static check of every import
   statement, local imports included).
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "mpjax"

# Lowest first. A module of mpjax/ is placed by its first name below the package.
LAYERS: tuple[frozenset[str], ...] = (
    frozenset({"_struct", "_checks", "_linalg", "_registry", "types", "sharding"}),
    frozenset({"dynamics", "regression"}),
    frozenset({"task", "sim", "rollout", "params", "policies", "rl_env", "brax_env", "gym_env"}),
    frozenset({"primitives", "planning", "search", "value", "grasping", "graphs"}),
    frozenset({"host"}),
    frozenset({"cli"}),
)
APPLICATION = ("tasks", "benchmarks")


def _modules() -> list[str]:
    names = []
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def _layer(module: str) -> int:
    """The layer of ``mpjax.X...``; the package itself (its curated exports of the engine
    and the algorithms) sits with the algorithms, below host."""
    parts = module.split(".")
    if len(parts) == 1:
        return 3
    for index, layer in enumerate(LAYERS):
        if parts[1] in layer:
            return index
    raise AssertionError(f"{module} is in no layer of tests/test_layers.py: place it in LAYERS")


def _imports(path: Path, module: str) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import statement in ``path``."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            out.append((node.lineno, base))
            # ``from mpjax import rollout``: the imported names may be modules themselves
            out += [(node.lineno, f"{base}.{alias.name}") for alias in node.names if base == "mpjax"]
    return out


def test_every_module_is_in_a_layer():
    for module in _modules():
        _layer(module)


def test_modules_import_only_their_own_layer_or_below():
    bad = []
    for module in _modules():
        if module == "mpjax.cli":
            continue
        path = ROOT / (
            module.replace(".", "/") + ("/__init__.py" if (ROOT / module.replace(".", "/")).is_dir() else ".py")
        )
        mine = _layer(module)
        for line, name in _imports(path, module):
            top = name.split(".")[0]
            if top in APPLICATION:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports the application ({name})")
            elif top == "mpjax" and name != "mpjax" and _layer(name) > mine:
                bad.append(
                    f"{path.relative_to(ROOT)}:{line} ({module}, layer {mine}) imports {name} (layer {_layer(name)})"
                )
    assert not bad, "\n".join(bad)


_BLOCKER = """
import importlib, importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {application!r}:
            raise ImportError(f"the library imported the application: {{name}}")
sys.meta_path.insert(0, Block())
for name in {modules!r}:
    importlib.import_module(name)
print("ok", len({modules!r}))
"""


def test_the_library_imports_without_the_application():
    modules = [m for m in _modules() if m != "mpjax.cli"]
    code = _BLOCKER.format(application=APPLICATION, modules=modules)
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().splitlines()[-1] == f"ok {len(modules)}"  # mujoco may print notices first
