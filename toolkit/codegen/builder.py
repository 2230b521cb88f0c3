"""Build generated C: the shared library, the static library and `bench`, with the strict flags
(`STRICT_FLAGS`) and an optimisation level; build.json records the compiler and the compile
times, and an unchanged build is reused.  Outputs are built in a private directory and moved into
place, so a failed build leaves no half-built outputs."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shlex
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from ..exceptions import CodegenError, CompilerNotFound
from ..io import run_group, write_atomic
from .files import files_intact, read_json, sha
from .writer import BUILD_OUTPUTS, BUILD_STAMP, DEFAULT_OPT, STAMP, STRICT_FLAGS

__all__ = ["BuildResult", "build", "find_compiler", "optimisation_flags"]


@dataclass(frozen=True)
class BuildResult:
    """What `build` produced (or reused): the libraries, bench, the compiler and compile times."""

    out_dir: Path
    key: str
    library: Path
    static_library: Path | None
    bench: Path
    rebuilt: bool
    compile_seconds: float  # the object file (the generated C) with the strict flags
    total_seconds: float
    cc: str
    opt: str

    def to_dict(self) -> dict:
        """Plain data.

        Returns
        -------
        dict
            Every field, paths as strings.
        """
        return {k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(self).items()}



def find_compiler(cc: str | None = None) -> list[str]:
    """The compiler command: `cc`, else $CC, else gcc; CompilerNotFound if it is not there."""
    spec = cc or os.environ.get("CC") or "gcc"
    cmd = shlex.split(spec)
    if not cmd or shutil.which(cmd[0]) is None:
        source = "--cc" if cc else ("$CC" if os.environ.get("CC") else "default compiler")
        raise CompilerNotFound(source, f"no C compiler found ({spec!r} is not on PATH; set --cc or $CC)")
    return cmd


def _run(cmd: list[str], cwd: Path, log: list[str]) -> float:
    t0 = time.perf_counter()
    proc = run_group(cmd, cwd=cwd)  # an interrupted build stops the compiler's passes too
    seconds = time.perf_counter() - t0
    log.append("$ " + " ".join(shlex.quote(c) for c in cmd) + "\n" + proc.stdout + proc.stderr)
    if proc.returncode != 0:
        (cwd / "build.log").write_text("\n".join(log), encoding="utf-8")
        lines = (
            [ln for ln in proc.stderr.splitlines() if "error" in ln]
            or proc.stderr.splitlines()
            or ["no output"]
        )
        raise CodegenError("build", f"{cmd[0]} failed: {lines[0].strip()} (full log in {cwd / 'build.log'})")
    return seconds


def _compiler_version(cmd: list[str]) -> str:
    try:
        out = subprocess.run(
            [*cmd, "--version"], check=False, capture_output=True, text=True, timeout=30
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.splitlines()[0] if out else "unknown"


def optimisation_flags(opt: str) -> list[str]:
    """The optimisation flags as a list; each must be an option (start with '-') and must not name
    an output (-o) or a language standard (the strict flags fix -std=c99)."""
    try:
        flags = shlex.split(opt)
    except ValueError as exc:
        raise CodegenError("opt", f"cannot be split into flags: {exc}") from None
    bad = [f for f in flags if not f.startswith("-") or f == "-o" or f.startswith("-std=")]
    if not flags or bad:
        raise CodegenError("opt", f"must be compiler options such as '-O3 -funroll-loops', got {opt!r}")
    return flags


def build(out_dir, cc: str | None = None, opt: str = DEFAULT_OPT, force: bool = False) -> BuildResult:
    """Compile lib<f>.so, lib<f>.a and bench with STRICT_FLAGS + opt (the Makefile's commands);
    reuse them when build.json matches the generated key, compiler and flags.

    Parameters
    ----------
    out_dir : str or os.PathLike
        A directory `generate` wrote.
    cc : str, optional
        The C compiler command (default: $CC, else gcc).
    opt : str
        Optimisation flags added to the strict ones, e.g. "-O3 -funroll-loops".
    force : bool
        Rebuild even when build.json says the build is current.

    Returns
    -------
    BuildResult
        The libraries, bench, the compiler and the compile times (0 when reused).
    """
    optimisation_flags(opt)
    out_dir = Path(out_dir)
    stamp = read_json(out_dir / STAMP)
    if not stamp or not files_intact(out_dir, stamp):
        raise CodegenError("build", f"{out_dir} holds no complete generated code (run generate first)")
    cmd = find_compiler(cc)
    fname = stamp["function"]
    outs = {p: out_dir / p.format(f=fname) for p in BUILD_OUTPUTS}
    settings = {"key": stamp["key"], "cc": cmd, "opt": opt, "flags": list(STRICT_FLAGS)}
    old = read_json(out_dir / BUILD_STAMP)
    if not force and old and {k: old.get(k) for k in settings} == settings:
        built = old.get("outputs", {})
        if built and all((out_dir / n).exists() and sha(out_dir / n) == s for n, s in built.items()):
            return _build_result(out_dir, old, fname, rebuilt=False)

    with contextlib.suppress(FileNotFoundError):
        (out_dir / BUILD_STAMP).unlink()
    flags = [*STRICT_FLAGS, *optimisation_flags(opt)]  # opt may be several flags: "-O3 -funroll-loops"
    log: list[str] = []
    # the outputs are built under their final names in a private directory and moved into place
    # (the static library's member is <fname>.o, as the Makefile's `ar rcs` names it: a member of
    # another name would stay in the archive beside a rebuilt one, and link first)
    work = Path(tempfile.mkdtemp(prefix=".build.", dir=out_dir))
    tmp = {p: work / path.name for p, path in outs.items()}
    obj, so, lib, bench = (str(tmp[p].relative_to(out_dir)) for p in BUILD_OUTPUTS)
    t0 = time.perf_counter()
    try:
        compile_s = _run([*cmd, *flags, "-fPIC", "-c", f"{fname}_unit.c", "-o", obj], out_dir, log)
        _run([*cmd, "-shared", "-o", so, obj, "-lm"], out_dir, log)
        ar = shlex.split(os.environ.get("AR") or "ar")
        static = shutil.which(ar[0]) is not None
        if static:
            _run([*ar, "rcs", lib, obj], out_dir, log)
        _run([*cmd, *flags, "main.c", obj, "-o", bench, "-lm"], out_dir, log)
        total = time.perf_counter() - t0
        produced = {}
        for p, path in outs.items():
            if tmp[p].exists():
                os.replace(tmp[p], path)
                produced[path.name] = sha(path)
            else:  # no archiver: no static library, not an old one
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
    finally:  # a failed build leaves no half-built outputs
        shutil.rmtree(work, ignore_errors=True)
    record = dict(
        settings,
        cc_version=_compiler_version(cmd),
        compile_seconds=compile_s,
        total_seconds=total,
        outputs=produced,
        library=outs["lib{f}.so"].name,
        static_library=outs["lib{f}.a"].name if static else None,
        bench=outs["bench"].name,
    )
    write_atomic(out_dir / BUILD_STAMP, json.dumps(record, indent=2, sort_keys=True))
    (out_dir / "build.log").write_text("\n".join(log), encoding="utf-8")
    return _build_result(out_dir, record, fname, rebuilt=True)


def _build_result(out_dir: Path, record: dict, fname: str, rebuilt: bool) -> BuildResult:
    static = record.get("static_library")
    return BuildResult(
        out_dir=out_dir,
        key=record["key"],
        library=out_dir / record["library"],
        static_library=out_dir / static if static else None,
        bench=out_dir / record["bench"],
        rebuilt=rebuilt,
        compile_seconds=record["compile_seconds"] if rebuilt else 0.0,
        total_seconds=record["total_seconds"] if rebuilt else 0.0,
        cc=" ".join(record["cc"]),
        opt=record["opt"],
    )
