"""The core (``addon/core``) is numpy-only: no module imports Blender (``bpy``, ``gpu``,
``mathutils``, ``bmesh``), checked statically for every file and by importing them all in a
Python where those modules cannot be imported."""

import ast
import subprocess
import sys
from pathlib import Path

CORE = Path(__file__).resolve().parent.parent / "addon" / "core"
ALLOWED = {"numpy", "dataclasses", "functools", "math", "os", "struct", "tempfile", "time", "zlib",
           "collections", "contextlib", "itertools", "typing", "warnings", "hashlib", "json", "re",
           "threading", "concurrent"}
BLENDER = ("bpy", "gpu", "mathutils", "bmesh", "bl_math")


def _absolute_imports(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import)
             for alias in node.names}
    names |= {node.module.split(".")[0] for node in ast.walk(tree)
              if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module}
    return names


def test_every_core_module_imports_only_numpy_and_the_standard_library():
    modules = sorted(CORE.rglob("*.py"))
    assert len(modules) >= 10
    for path in modules:
        names = _absolute_imports(path)
        assert names <= ALLOWED, f"{path.name} imports {sorted(names - ALLOWED)}"


def test_core_imports_where_blender_is_unavailable():
    """Import every core module with the Blender modules blocked (``sys.modules[name] = None``)."""
    names = [".".join(p.relative_to(CORE).with_suffix("").parts) for p in sorted(CORE.rglob("*.py"))
             if p.stem != "__init__"]
    code = ("import sys\n"
            f"for name in {BLENDER!r}: sys.modules[name] = None\n"
            f"sys.path.insert(0, {str(CORE.parent.parent)!r})\n"
            "import importlib\n"
            f"for name in {names!r}: importlib.import_module('addon.core.' + name)\n"
            "print('ok')\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr
