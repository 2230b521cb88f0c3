"""Meta-tests (after python-control): every module and public object is documented, and the
import graph flows one way (nothing downstream is imported upstream)."""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
from pathlib import Path

import toolkit

PKG = Path(toolkit.__file__).parent

# upstream -> downstream order of the mathematics core (STYLE.md)
ORDER = [
    "entire", "network", "design", "formation", "cx", "series", "kernels", "transform", "operators",
    "ckernel", "fourier", "fieldlaw", "controller",
]


def _modules():
    for info in pkgutil.iter_modules([str(PKG)]):
        yield info.name, importlib.import_module(f"toolkit.{info.name}")


def test_every_module_has_a_docstring():
    missing = [name for name, mod in _modules() if not (mod.__doc__ or "").strip()]
    assert not missing, missing


def test_public_objects_are_documented():
    missing = []
    for name, mod in _modules():
        for obj_name in getattr(mod, "__all__", []):
            obj = getattr(mod, obj_name)
            if (inspect.isfunction(obj) or inspect.isclass(obj)) and not (obj.__doc__ or "").strip():
                missing.append(f"{name}.{obj_name}")
    assert not missing, missing


def test_core_imports_flow_one_way():
    for i, name in enumerate(ORDER):
        tree = ast.parse((PKG / f"{name}.py").read_text())
        imported = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
                imported.add(node.module.split(".")[0])
        downstream = imported & set(ORDER[i + 1 :])
        assert not downstream, f"{name} imports downstream modules {downstream}"
