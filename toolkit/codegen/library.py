"""Load built C back as a CasADi Function (`casadi.external`), with the name and signature of the
uncompiled one, so one test suite checks both; and the cache that generates, builds and loads the
controller step once per key (`compiled_controller`), falling back to the uncompiled Function
with a `CompilerWarning` when no C compiler is found."""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from pathlib import Path

import casadi as ca

from ..exceptions import CodegenError, CompilerNotFound, CompilerWarning
from ..io import default_cache_dir, exclusive_lock
from ..model.design import Design
from .builder import build, find_compiler
from .files import read_json
from .functions import controller_function
from .key import codegen_key
from .writer import BUILD_STAMP, STAMP, generate

__all__ = ["cache_entry", "compiled_controller", "default_cache_dir", "load"]

_LOADED: dict[str, str] = {}  # library path -> key loaded from it in this process
_COPIES: list[Path] = []


def load(out_dir) -> ca.Function:
    """The compiled library as a CasADi Function (`casadi.external`), signature checked.

    Parameters
    ----------
    out_dir : str or os.PathLike
        A directory `build` compiled.

    Returns
    -------
    casadi.Function
        With the name and signature of the uncompiled Function.
    """
    out_dir = Path(out_dir)
    stamp = read_json(out_dir / STAMP)
    record = read_json(out_dir / BUILD_STAMP)
    if not stamp or not record or record.get("key") != stamp.get("key"):
        raise CodegenError("load", f"{out_dir} holds no build of its generated code (run build first)")
    path = out_dir / record["library"]
    if not path.exists():
        raise CodegenError("load", f"{path} is missing (run build again)")
    # dlopen returns an already loaded library for the same path: a rebuilt library is loaded
    # from a fresh copy instead of silently reusing the old code.
    if _LOADED.get(str(path), stamp["key"]) != stamp["key"]:
        fd, copy = tempfile.mkstemp(prefix=f"lib{stamp['function']}-", suffix=".so")
        os.close(fd)
        shutil.copyfile(path, copy)
        _COPIES.append(Path(copy))
        target = copy
    else:
        _LOADED[str(path)] = stamp["key"]
        target = str(path)
    fn = ca.external(stamp["function"], target)
    if fn.name_in() != stamp["name_in"] or fn.name_out() != stamp["name_out"]:
        raise CodegenError("load", f"{path}: signature differs from {STAMP}")
    return fn


def cache_entry(design: Design, kernels: str = "network", function: str = "step", cache_dir=None) -> Path:
    """<cache>/codegen/<function>-<kernels>-<key[:20]>: where compiled_controller builds."""
    parts = codegen_key(design, kernels, function)
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return root / "codegen" / f"{parts['function']}-{kernels}-{parts['key'][:20]}"


_COMPILED: dict[str, ca.Function] = {}


def compiled_controller(
    design: Design, kernels: str = "network", cache_dir=None, function: str = "step", cc: str | None = None
) -> ca.Function:
    """The compiled controller as a CasADi Function, built once into
    <cache>/codegen/<function>-<kernels>-<key> and reused; without a C compiler, the uncompiled
    Function (same name and signature) with a CompilerWarning.

    Parameters
    ----------
    design : Design
        The design.
    kernels : {"network", "continuum"}
        The kernel family.
    cache_dir : str or os.PathLike, optional
        The cache (default: $FORMATION_CACHE, else ~/.cache/formation-toolkit).
    function : str
        The variant, a key of `FUNCTIONS`.
    cc : str, optional
        The C compiler command.

    Returns
    -------
    casadi.Function
    """
    try:
        find_compiler(cc)
    except CompilerNotFound as exc:
        warnings.warn(f"{exc}; using the uncompiled CasADi Function (slower)", CompilerWarning, stacklevel=2)
        return controller_function(design, kernels, function)
    out = cache_entry(design, kernels, function, cache_dir)
    if str(out) in _COMPILED:
        return _COMPILED[str(out)]
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CodegenError("cache_dir", f"cannot create {out.parent} ({exc.strerror})") from None
    with exclusive_lock(out, key="cache_dir", wait=True):  # another process building it: wait, then reuse
        generate(design, out, kernels, function)
        build(out, cc)
        fn = load(out)
    _COMPILED[str(out)] = fn
    return fn
