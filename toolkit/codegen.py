"""C code for the controller step: generate -> build -> load, in stages as in acados.

* `generate(design, out_dir)` writes, from CasADi's `CodeGenerator`, the C of one controller step
  (`controller_step`: control law (equ-controller), transformation, P1 and the projected update
  law (equ-law1)-(equ-law2)), its header, a wrapper translation unit, a `Makefile`, the benchmark
  harness `main.c`, example inputs and a README on embedding.  `codegen.json` beside the files
  records the design digest (`Design.digest()`), the kernel family and the toolkit, source and
  CasADi versions; an unchanged key means the files are reused, not rewritten.
* `build(out_dir)` compiles the shared library, the static library and `bench` with the strict
  flags `STRICT_FLAGS`; `build.json` records the compiler and the compile times, and an unchanged
  build is reused.
* `load(out_dir)` returns the library as a CasADi Function through `casadi.external`, with the
  name and signature of `controller_function(design)`, so one test suite checks both.
* `compiled_controller(design)` does all three into a cache keyed by the hash, and falls back to
  the uncompiled Function (with a `CompilerWarning`) when no C compiler is found.

Every write goes to a temporary directory or file first and is moved into place, so an
interrupted run leaves no half-written output.  Errors are `CodegenError` with one line naming
the option at fault (the CLI turns them into exit code 2).
"""

from __future__ import annotations

import ast
import contextlib
import hashlib
import json
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .ckarrays import STACK_DOUBLES_PER_CLASS
from .controller import Controller
from .cupdate import STACK_DOUBLES_PER_MODE
from .design import Design

__all__ = [
    "FUNCTIONS",
    "STRICT_FLAGS",
    "optimisation_flags",
    "BuildResult",
    "CodegenError",
    "CompilerNotFound",
    "CompilerWarning",
    "GenerateResult",
    "build",
    "cache_entry",
    "codegen_key",
    "compiled_controller",
    "controller_function",
    "default_cache_dir",
    "example_inputs",
    "find_compiler",
    "generate",
    "load",
]

#: What can be generated: the full step (default), the control law alone (kernels recomputed from
#: Dh), the law's gains at Dh, the law from those gains, and the law with gains fixed at one Dh.
FUNCTIONS = {
    "step": "controller_step",
    "law": "control_law",
    "gains": "controller_gains",
    "law_gains": "control_law_gains",
    "law_fixed": "control_law_fixed",
}
#: The flags every build uses (the issue's acceptance flags); the optimisation level is separate.
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
DEFAULT_OPT = "-O3"
STAMP = "codegen.json"
BUILD_STAMP = "build.json"
_FORMAT = 1
_TEMPLATES = Path(__file__).parent / "templates" / "codegen"

_IO_DOC = {
    "x": "measured x of every agent (real part of u), rings 0..M-1 including both leader rings",
    "y": "measured y of every agent (imaginary part of u)",
    "z": "measured z of every agent",
    "vt_u_re": "actuator state of u in angular modes: row k holds the modal value Phi_u applied "
    "D (1 - tau_k) ago, tau_k = k/K, k = 0..K-1 (real part)",
    "vt_u_im": "the same, imaginary part",
    "vt_z_re": "actuator state of z in angular modes, as vt_u (real part)",
    "vt_z_im": "the same, imaginary part",
    "dhat": "delay estimates [Dh_u, Dh_z] (equal for a shared estimate), in [D_lo, D_hi]",
    "Ts": "sample time: the update law is integrated over Ts (0 < Ts <= D_lo)",
    "U_u_re": "control of the u-leaders at s = 1, agent j (real part; added to the profile g, "
    "arrives after the delay)",
    "U_u_im": "the same, imaginary part",
    "U_z": "control of the z-leaders at s = 1, agent j",
    "Phi_u_re": "modal actuator value Phi_n of u (append to the actuator history; real part)",
    "Phi_u_im": "the same, imaginary part",
    "Phi_z_re": "modal actuator value Phi_n of z (real part)",
    "Phi_z_im": "the same, imaginary part",
    "tau": "update-law drive [tau_u, tau_z] (equ-tau)",
    "dhat_next": "estimates after one projected update step, clipped to [D_lo, D_hi] (equ-law1)-(equ-law2)",
}
_GAIN_DOC = {
    "G1w": "ring-sum gain of {f} per ring (zero on the leader rings): Phi_n takes cg_n DFT_n of "
    "G1w^T ({f} - formation)",
    "cg": "gain of the ring sum's angular mode n (numpy FFT order{half})",
    "W": "gain of the actuator history: Phi_n takes sum_k W[k, n] vt_{f}(tau_k)",
}
_BUILD_OUTPUTS = ("{f}.o", "lib{f}.so", "lib{f}.a", "bench")


def _io_doc(name: str) -> str:
    """The README's description of an input or output, gains included (`Controller.gain_layout`)."""
    if name in _IO_DOC:
        return _IO_DOC[name]
    key, field, part = name.split("_")
    half = ", modes 0..N/2 of the real field" if field == "z" else ""
    text = _GAIN_DOC[key].format(f=field, half=half)
    return f"{text} ({'real' if part == 're' else 'imaginary'} part; from controller_gains at the current Dh)"


class CodegenError(RuntimeError):
    """Code generation, build or load failed.  `key` names the option or stage at fault."""

    def __init__(self, key: str, reason: str):
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}")


class CompilerNotFound(CodegenError):
    """No C compiler on this machine (or the one asked for does not exist)."""


class CompilerWarning(UserWarning):
    """The compiled controller is unavailable; the slower uncompiled Function is used."""


@dataclass(frozen=True)
class GenerateResult:
    """What `generate` wrote (or found unchanged): the key, the size of the C, its work sizes."""

    out_dir: Path
    key: str
    function: str
    regenerated: bool
    c_bytes: int
    c_lines: int
    n_instructions: int
    seconds: float  # generation time of this call (0 when reused)
    work: dict  # sz_arg, sz_res, sz_iw, sz_w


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


# ---------------------------------------------------------------------------- the Function

_CONTROLLERS: dict = {}


def _controller(design: Design, kernels: str) -> Controller:
    key = (design.digest(), kernels)
    if key not in _CONTROLLERS:
        if len(_CONTROLLERS) >= 8:
            _CONTROLLERS.pop(next(iter(_CONTROLLERS)))
        _CONTROLLERS[key] = Controller(design, kernels=kernels)
    return _CONTROLLERS[key]


def _what(function: str, design: Design) -> str:
    """What the generated function computes, for its README."""
    if function == "law_fixed":
        dh = design.delay.initial_estimate
        return f"control law for a known delay, its kernels fixed at Dh = {dh:g} (delay.initial_estimate)"
    return {
        "step": "controller step (control law and update law)",
        "law": "control law",
        "gains": "gains of the control law at the current delay estimate",
        "law_gains": "control law from gains computed beforehand (controller_gains)",
    }[function]


def _function_name(function: str) -> str:
    if function not in FUNCTIONS:
        raise CodegenError("function", f"must be one of {sorted(FUNCTIONS)}, got {function!r}")
    return FUNCTIONS[function]


def controller_function(design: Design, kernels: str = "network", function: str = "step") -> ca.Function:
    """The uncompiled CasADi Function `controller_step` (`control_law` for function="law",
    `controller_gains` for "gains", `control_law_gains` for "law_gains", `control_law_fixed` for
    "law_fixed": gains at delay.initial_estimate), with the same name and signature as the
    compiled library."""
    _function_name(function)
    c = _controller(design, kernels)
    if function == "law_fixed":
        return c.law_fixed_function()
    if function == "law_gains":
        return c.law_gains_function()
    return getattr(c, {"step": "step_function", "law": "law_function", "gains": "gain_function"}[function])


def _stack_bytes(c: Controller) -> int:
    """The largest local arrays of the toolkit's loops: the update tail's per mode, the node
    sweep's per angular class, over the fields."""
    per_field = (
        max(STACK_DOUBLES_PER_MODE * law.Nm, STACK_DOUBLES_PER_CLASS * len(law.class_modes)) for law in c.laws.values()
    )
    return 8 * max(per_field)


def _generated_function(design: Design, kernels: str, function: str) -> ca.Function:
    """The Function handed to CasADi's CodeGenerator: `controller_function`'s, except that the
    law's reductions, the update law and the products are C loops (toolkit/ckernel.py, cupdate.py,
    cproducts.py; same name, signature and arithmetic)."""
    c = _controller(design, kernels)
    if function == "law_fixed":
        return c.law_fixed_function(c_loops=True)
    if function == "law_gains":
        return c.law_gains_function(c_loops=True)
    return getattr(c, {"step": "step_function_c", "law": "law_function_c", "gains": "gain_function_c"}[function])


# ---------------------------------------------------------------------------- the hash


def _toolkit_version() -> str:
    try:
        from importlib.metadata import version

        return version("formation-toolkit")
    except ImportError:  # pragma: no cover - PackageNotFoundError: not installed
        return "0+unknown"


def _source_files() -> list[Path]:
    """toolkit/controller.py and every toolkit module it imports, transitively: the code that
    builds the graph.  Its digest is part of the key, so editing the graph regenerates the C."""
    pkg = Path(__file__).parent
    seen: set[str] = set()
    todo = ["controller"]
    while todo:
        name = todo.pop()
        path = pkg / f"{name}.py"
        if name in seen or not path.exists():
            continue
        seen.add(name)
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                if node.module:
                    todo.append(node.module.split(".")[0])
                else:
                    todo.extend(a.name for a in node.names)
    return sorted(pkg / f"{n}.py" for n in seen)


def _digest_files(paths) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode())
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def codegen_key(design: Design, kernels: str = "network", function: str = "step") -> dict:
    """What the generated C depends on, and its SHA-256 (`key`)."""
    parts = {
        "format": _FORMAT,
        "function": _function_name(function),
        "design_name": design.name,
        "design_digest": design.digest(),
        "kernels": kernels,
        "toolkit_version": _toolkit_version(),
        "source_digest": _digest_files(_source_files()),
        "template_digest": _digest_files(sorted(_TEMPLATES.glob("*.j2"))),
        "casadi_version": ca.__version__,
    }
    parts["key"] = hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()
    return parts


# ---------------------------------------------------------------------------- helpers


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.chmod(tmp, 0o666 & ~_umask())
    os.replace(tmp, path)


def _header_work(header: Path, fname: str) -> dict:
    """sz_arg, sz_res, sz_iw, sz_w as the generated code needs them (its header macros; they can
    differ from the MX Function's own sz_w, which sizes CasADi's virtual machine)."""
    text = header.read_text(encoding="utf-8")
    out = {}
    for key in ("arg", "res", "iw", "w"):
        m = re.search(rf"#define {fname}_SZ_{key.upper()} (\d+)", text)
        if not m:
            raise CodegenError("generate", f"{header.name} has no {fname}_SZ_{key.upper()}")
        out[f"sz_{key}"] = int(m.group(1))
    return out


def _prepare_out_dir(out_dir: Path) -> None:
    """The parent must exist (or be creatable) and be writable; out_dir must not be a file."""
    try:
        for p in (out_dir, *out_dir.parents):
            if p.exists():
                if not p.is_dir():
                    raise CodegenError("--out", f"cannot write to {out_dir} ({p} is not a directory)")
                break
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        for where in (out_dir.parent, out_dir) if out_dir.exists() else (out_dir.parent,):
            with tempfile.NamedTemporaryFile(dir=where, prefix=".probe."):
                pass
    except OSError as exc:
        raise CodegenError(
            "--out", f"cannot write to {out_dir} ({exc.strerror or exc.__class__.__name__})"
        ) from None


def _files_intact(out_dir: Path, stamp: dict) -> bool:
    try:
        return all(_sha(out_dir / name) == sha for name, sha in stamp["files"].items())
    except (OSError, KeyError):
        return False


def _environment():
    import jinja2

    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(_TEMPLATES)),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        autoescape=False,
    )


def _shape(fn: ca.Function, i: int, out: bool) -> str:
    r, c = fn.size_out(i) if out else fn.size_in(i)
    return f"{r} x {c}"


def example_inputs(design: Design, kernels: str = "network", function: str = "step", seed: int = 0) -> list:
    """Valid inputs near the formation (positions perturbed by 1%, actuator states small),
    dhat = the design's initial estimate, Ts = its sample time, gains = controller_gains at that
    dhat: the `make run` example."""
    c = _controller(design, kernels)
    rng = np.random.default_rng(seed)
    M, N, K = design.grid.M, design.grid.N, c.K
    fu, fz = c.laws["u"].formation, c.laws["z"].formation
    scale = 0.01 * max(1.0, float(np.max(np.abs(fu))), float(np.max(np.abs(fz))))
    x = fu.real + scale * rng.standard_normal((M, N))
    y = fu.imag + scale * rng.standard_normal((M, N))
    z = fz.real + scale * rng.standard_normal((M, N))
    vu = c.actuator_modes(scale * (rng.standard_normal((K, N)) + 1j * rng.standard_normal((K, N))))
    vz = c.actuator_modes(scale * rng.standard_normal((K, N)))
    dhat = np.full(2, design.delay.initial_estimate)
    args = [x, y, z, vu.real, vu.imag, vz.real, vz.imag, dhat]
    if function == "gains":
        return [ca.DM(dhat)]
    if function in ("law_fixed", "law_gains"):
        args.pop()
    if function == "law_gains":
        args += [np.asarray(g) for g in c.gain_function.call([ca.DM(dhat)])]
    if function == "step":
        args.append(np.array(design.simulation.sample_time))
    return [ca.DM(a) for a in args]


# ---------------------------------------------------------------------------- generate


def generate(
    design: Design, out_dir, kernels: str = "network", function: str = "step", force: bool = False
) -> GenerateResult:
    """Write the C, header, wrapper, Makefile, main.c, README.md, example inputs and codegen.json
    into out_dir; reuse the files when codegen.json has the same key and the files are intact."""
    out_dir = Path(out_dir)
    fname = _function_name(function)
    parts = codegen_key(design, kernels, function)
    _prepare_out_dir(out_dir)
    old = _read_json(out_dir / STAMP)
    if not force and old and old.get("key") == parts["key"] and _files_intact(out_dir, old):
        s = old["stats"]
        return GenerateResult(
            out_dir,
            parts["key"],
            fname,
            False,
            s["c_bytes"],
            s["c_lines"],
            s["n_instructions"],
            0.0,
            s["work"],
        )

    t0 = time.perf_counter()
    fn = _generated_function(design, kernels, function)
    c = _controller(design, kernels)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        cg = ca.CodeGenerator(f"{fname}.c", {"with_header": True})
        cg.add(fn)
        cg.generate(str(tmp) + os.sep)
        fn.generate_in(str(tmp / f"{fname}_in.txt"), example_inputs(design, kernels, function))
        c_path = tmp / f"{fname}.c"
        c_text = c_path.read_text(encoding="utf-8")
        work = _header_work(tmp / f"{fname}.h", fname)
        io = lambda out, n: [
            {"name": nm, "shape": _shape(fn, i, out), "doc": _io_doc(nm)} for i, nm in enumerate(n)
        ]
        context = dict(
            fname=fname,
            what=_what(function, design),
            toolkit_version=parts["toolkit_version"],
            casadi_version=parts["casadi_version"],
            design_name=design.name,
            design_digest=parts["design_digest"],
            kernels=kernels,
            M=design.grid.M,
            N=design.grid.N,
            K=c.K,
            strict_flags=" ".join(STRICT_FLAGS),
            opt=DEFAULT_OPT,
            c_bytes=len(c_text.encode()),
            c_loops=sorted(set(re.findall(r"/\* (fx_\w+):", c_text))),
            stack_bytes=_stack_bytes(c),
            # the straight-line loops' scalars (cmap.rows_map_c: one per SX work slot)
            scalar_bytes=8 * (1 + max((int(v) for v in re.findall(r"casadi_real a(\d+);", c_text)), default=-1)),
            inputs=io(False, fn.name_in()),
            outputs=io(True, fn.name_out()),
            w_bytes=8 * work["sz_w"] + 8 * work["sz_iw"],
            **work,
        )
        env = _environment()
        for template, target in (
            ("unit.c.j2", f"{fname}_unit.c"),
            ("Makefile.j2", "Makefile"),
            ("main.c.j2", "main.c"),
            ("README.md.j2", "README.md"),
        ):
            (tmp / target).write_text(env.get_template(template).render(**context), encoding="utf-8")
        seconds = time.perf_counter() - t0
        stats = {
            "c_bytes": context["c_bytes"],
            "c_lines": c_text.count("\n"),
            "n_instructions": fn.n_instructions(),
            "generate_seconds": seconds,
            "work": work,
        }
        stamp = dict(
            parts,
            files={p.name: _sha(p) for p in sorted(tmp.iterdir())},
            stats=stats,
            name_in=fn.name_in(),
            name_out=fn.name_out(),
        )
        (tmp / STAMP).write_text(json.dumps(stamp, indent=2, sort_keys=True), encoding="utf-8")
        _move_into_place(tmp, out_dir, fname)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return GenerateResult(
        out_dir,
        parts["key"],
        fname,
        True,
        stats["c_bytes"],
        stats["c_lines"],
        stats["n_instructions"],
        seconds,
        work,
    )


def _move_into_place(tmp: Path, out_dir: Path, fname: str) -> None:
    """Rename the finished directory into place, or (out_dir exists) drop the old stamp and
    build outputs, move file by file and the stamp last: a stamp means a complete set."""
    if not out_dir.exists():
        os.rename(tmp, out_dir)
        return
    for name in (STAMP, BUILD_STAMP, *(p.format(f=fname) for p in _BUILD_OUTPUTS)):
        with contextlib.suppress(FileNotFoundError):
            (out_dir / name).unlink()
    for p in sorted(tmp.iterdir()):
        if p.name != STAMP:
            os.replace(p, out_dir / p.name)
    os.replace(tmp / STAMP, out_dir / STAMP)


# ---------------------------------------------------------------------------- build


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
    proc = subprocess.run(cmd, check=False, cwd=cwd, capture_output=True, text=True)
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
    reuse them when build.json matches the generated key, compiler and flags."""
    optimisation_flags(opt)
    out_dir = Path(out_dir)
    stamp = _read_json(out_dir / STAMP)
    if not stamp or not _files_intact(out_dir, stamp):
        raise CodegenError("build", f"{out_dir} holds no complete generated code (run generate first)")
    cmd = find_compiler(cc)
    fname = stamp["function"]
    outs = {p: out_dir / p.format(f=fname) for p in _BUILD_OUTPUTS}
    settings = {"key": stamp["key"], "cc": cmd, "opt": opt, "flags": list(STRICT_FLAGS)}
    old = _read_json(out_dir / BUILD_STAMP)
    if not force and old and {k: old.get(k) for k in settings} == settings:
        built = old.get("outputs", {})
        if built and all((out_dir / n).exists() and _sha(out_dir / n) == s for n, s in built.items()):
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
    obj, so, lib, bench = (str(tmp[p].relative_to(out_dir)) for p in _BUILD_OUTPUTS)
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
                produced[path.name] = _sha(path)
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
    _write_atomic(out_dir / BUILD_STAMP, json.dumps(record, indent=2, sort_keys=True))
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


# ---------------------------------------------------------------------------- load

_LOADED: dict[str, str] = {}  # library path -> key loaded from it in this process
_COPIES: list[Path] = []


def load(out_dir) -> ca.Function:
    """The compiled library as a CasADi Function (`casadi.external`), signature checked."""
    out_dir = Path(out_dir)
    stamp = _read_json(out_dir / STAMP)
    record = _read_json(out_dir / BUILD_STAMP)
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


# ---------------------------------------------------------------------------- cache


def default_cache_dir() -> Path:
    """$FORMATION_CACHE, else ~/.cache/formation-toolkit."""
    env = os.environ.get("FORMATION_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "formation-toolkit"


def cache_entry(design: Design, kernels: str = "network", function: str = "step", cache_dir=None) -> Path:
    """<cache>/codegen/<function>-<kernels>-<key[:20]>: where compiled_controller builds."""
    parts = codegen_key(design, kernels, function)
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return root / "codegen" / f"{parts['function']}-{kernels}-{parts['key'][:20]}"


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive lock between processes building the same cache entry."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


_COMPILED: dict[str, ca.Function] = {}


def compiled_controller(
    design: Design, kernels: str = "network", cache_dir=None, function: str = "step", cc: str | None = None
) -> ca.Function:
    """The compiled controller step as a CasADi Function, built once into
    <cache>/codegen/<function>-<kernels>-<key> and reused; without a C compiler, the uncompiled
    Function (same name and signature) with a CompilerWarning."""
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
    with _locked(out.parent / f"{out.name}.lock"):
        generate(design, out, kernels, function)
        build(out, cc)
        fn = load(out)
    _COMPILED[str(out)] = fn
    return fn
