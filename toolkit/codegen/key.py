"""The key of generated code: what the C depends on (the variant, the design digest, the kernel
family, the toolkit and CasADi versions, the source of every module that builds the graph and the
templates), and its SHA-256.  An unchanged key means the files are reused, not rewritten."""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import json
from pathlib import Path

import casadi as ca

from ..model.design import Design
from ..proof.normalizer import normalizer_weights
from .functions import function_name

__all__ = ["FORMAT", "TEMPLATES", "codegen_key", "source_files", "toolkit_version"]

FORMAT = 1
TEMPLATES = Path(__file__).parent / "templates" / "codegen"
_ROOT = Path(__file__).parent.parent  # the toolkit package


def toolkit_version() -> str:
    """The installed toolkit's version (0+unknown when it is not installed)."""
    try:
        from importlib.metadata import version

        return version("formation-toolkit")
    except ImportError:  # pragma: no cover - PackageNotFoundError: not installed
        return "0+unknown"


def _module_path(name: str) -> Path | None:
    """toolkit.a.b -> <toolkit>/a/b.py (or a/b/__init__.py); None outside the package."""
    parts = name.split(".")
    if parts[0] != "toolkit":
        return None
    base = _ROOT.joinpath(*parts[1:])
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.exists():
            return p
    return None


@functools.cache
def source_files() -> tuple[Path, ...]:
    """Every toolkit module that builds the generated graph: toolkit.codegen.functions and what it
    imports, transitively (the proof's modules too: the normalised law's weights come from them).
    Its digest is part of the key, so editing the graph regenerates the C.  The import graph is
    read once per process (the files' bytes are hashed at every key)."""
    seen: dict[str, Path] = {}
    todo = ["toolkit.codegen.functions"]
    while todo:
        name = todo.pop()
        path = _module_path(name)
        if name in seen or path is None:
            continue
        seen[name] = path
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level >= 1:
                base = importlib.util.resolve_name("." * node.level + (node.module or ""), package)
                todo.append(base)
                todo.extend(f"{base}.{a.name}" for a in node.names)  # `from . import law`
    return tuple(sorted(set(seen.values())))


def _digest_files(paths) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(str(p.relative_to(_ROOT)).encode())
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def codegen_key(design: Design, kernels: str = "network", function: str = "step") -> dict:
    """What the generated C depends on, and its SHA-256 (`key`): with the normalised law's step,
    also its weights b1, b2 (they derive from the design and the proof's source, which
    `source_files` reaches through toolkit.codegen.functions; their values are in the key too)."""
    parts = {
        "format": FORMAT,
        "function": function_name(function),
        "design_name": design.name,
        "design_digest": design.digest(),
        "kernels": kernels,
        "toolkit_version": toolkit_version(),
        "source_digest": _digest_files(source_files()),
        "template_digest": _digest_files(sorted(TEMPLATES.glob("*.j2"))),
        "casadi_version": ca.__version__,
    }
    if function == "step" and design.adaptation.law == "normalized":
        parts["weights"] = normalizer_weights(design).to_dict()
    parts["key"] = hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()
    return parts
