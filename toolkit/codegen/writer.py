"""Generate the C of one controller variant: CasADi's CodeGenerator output, its header, a wrapper
translation unit, a Makefile, the benchmark harness main.c, example inputs and a README on
embedding, with codegen.json (the key: toolkit.codegen.key) beside them.  An unchanged key means
the files are reused, not rewritten; a changed one means a new directory, staged beside out_dir
and swapped in whole (toolkit.io: the old sources and their build go together).  Build and load are in toolkit.codegen.builder and .library.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from ..exceptions import CodegenError
from ..io import check_destination, output_directory
from ..model.design import Design
from .files import files_intact, read_json, sha
from .functions import (
    controller,
    describe,
    example_inputs,
    function_name,
    generated_function,
    stack_bytes,
    summary,
)
from .key import TEMPLATES, codegen_key

__all__ = ["BUILD_OUTPUTS", "BUILD_STAMP", "DEFAULT_OPT", "STAMP", "STRICT_FLAGS", "GenerateResult", "generate"]

#: The flags every build uses (the issue's acceptance flags); the optimisation level is separate.
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
DEFAULT_OPT = "-O3"
STAMP = "codegen.json"
BUILD_STAMP = "build.json"
#: What `build` writes beside the sources ({f}: the Function name).
BUILD_OUTPUTS = ("{f}.o", "lib{f}.so", "lib{f}.a", "bench")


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

    def to_dict(self) -> dict:
        """Plain data.

        Returns
        -------
        dict
            Every field, the directory as a string.
        """
        d = dataclasses.asdict(self)
        d["out_dir"] = str(self.out_dir)
        return d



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


def _environment():
    import jinja2

    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(TEMPLATES)),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        autoescape=False,
    )


def _shape(fn: ca.Function, i: int, out: bool) -> str:
    r, c = fn.size_out(i) if out else fn.size_in(i)
    return f"{r} x {c}"


def generate(
    design: Design, out_dir, kernels: str = "network", function: str = "step", force: bool = False
) -> GenerateResult:
    """Write the C, header, wrapper, Makefile, main.c, README.md, example inputs and codegen.json
    into out_dir; reuse the files when codegen.json has the same key and the files are intact.

    Parameters
    ----------
    design : Design
        The design.
    out_dir : str or os.PathLike
        The output directory (created; its parent must be writable).
    kernels : {"network", "continuum"}
        The kernel family.
    function : str
        The variant, a key of `FUNCTIONS` ("step": control law and update law).
    force : bool
        Regenerate even when the key is unchanged.

    Returns
    -------
    GenerateResult
        The key, the size of the C, its work sizes, and whether it was regenerated.
    """
    out_dir = Path(out_dir)
    fname = function_name(function)
    parts = codegen_key(design, kernels, function)
    check_destination(out_dir, "--out", STAMP)  # before the graph is built: a bad --out fails fast
    old = read_json(out_dir / STAMP)
    if not force and old and old.get("key") == parts["key"] and files_intact(out_dir, old):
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
    fn = generated_function(design, kernels, function)
    c = controller(design, kernels)
    # no lock here: the command (cli.codegen) and the cache (library.compiled_controller) hold theirs
    with output_directory(out_dir, key="--out", marker=STAMP, lock=False) as staged:
        tmp = staged.path
        cg = ca.CodeGenerator(f"{fname}.c", {"with_header": True})
        cg.add(fn)
        cg.generate(str(tmp) + os.sep)
        fn.generate_in(str(tmp / f"{fname}_in.txt"), example_inputs(design, kernels, function))
        c_path = tmp / f"{fname}.c"
        c_text = c_path.read_text(encoding="utf-8")
        work = _header_work(tmp / f"{fname}.h", fname)
        io = lambda out, n: [
            {"name": nm, "shape": _shape(fn, i, out), "doc": describe(nm)} for i, nm in enumerate(n)
        ]
        context = dict(
            fname=fname,
            what=summary(function, design),
            toolkit_version=parts["toolkit_version"],
            casadi_version=parts["casadi_version"],
            design_name=design.name,
            design_digest=parts["design_digest"],
            weights=c.weights if function == "step" and c.normalised else None,
            scaling=design.adaptation.scaling,
            functional=design.adaptation.functional,
            kernels=kernels,
            M=design.grid.M,
            N=design.grid.N,
            K=c.K,
            implementation=design.control.implementation,
            kappa=design.control.kappa,
            strict_flags=" ".join(STRICT_FLAGS),
            opt=DEFAULT_OPT,
            c_bytes=len(c_text.encode()),
            c_loops=sorted(set(re.findall(r"/\* (fx_\w+):", c_text))),
            stack_bytes=stack_bytes(c),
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
            files={p.name: sha(p) for p in sorted(tmp.iterdir())},
            stats=stats,
            name_in=fn.name_in(),
            name_out=fn.name_out(),
        )
        (tmp / STAMP).write_text(json.dumps(stamp, indent=2, sort_keys=True), encoding="utf-8")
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

