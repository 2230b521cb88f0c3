"""`formation codegen DESIGN --out DIR`: generate, build and describe the C controller step.

The design is budgeted first (toolkit.codegen.budget: the graph, the C and the compiler's
memory); DIR is locked, copied into a staging directory beside it, updated there (an unchanged
key reuses the files) and swapped into place only if something changed (toolkit.io), so an
interrupted or failed run leaves DIR as it was.  Exit codes: 0 success, 2 bad input (design
file, output directory, compiler, budget), one line on stderr and no traceback (docs/cli.md).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import click

from ..codegen.builder import build, find_compiler, optimisation_flags
from ..codegen.functions import FUNCTIONS
from ..codegen.writer import DEFAULT_OPT, STAMP, STRICT_FLAGS, generate
from ..control.field import KERNEL_FAMILIES
from ..exceptions import CodegenError, OutputError, ToolkitError
from ..io import output_directory
from ..model.design import LAWS
from .common import enforce_budget, fail, guarded, max_memory_option, read_design, with_implementation

__all__ = ["codegen"]


def _size(nbytes: int) -> str:
    return f"{nbytes / 1e6:.2f} MB" if nbytes >= 1e5 else f"{nbytes / 1e3:.1f} kB"


@click.command("codegen")
@click.argument("design_path", metavar="DESIGN")
@click.option("--out", "out_dir", required=True, metavar="DIR", help="Directory for the generated files.")
@click.option(
    "--kernels",
    type=click.Choice(KERNEL_FAMILIES),
    default="network",
    show_default=True,
    help="Kernel family.",
)
@click.option(
    "--function",
    type=click.Choice(sorted(FUNCTIONS)),
    default="step",
    show_default=True,
    help="step: control law and update law (controller_step); law: the control law alone "
    "(control_law); gains: the law's gains at Dh (controller_gains); law_gains: the law from those "
    "gains (control_law_gains); law_fixed: the law with gains at delay.initial_estimate (control_law_fixed).",
)
@click.option("--implementation", default=None, metavar="paper|safe",
              help="The law's implementation (default: the design's control.implementation; docs/robustness.md).")
@click.option("--law", type=click.Choice(LAWS), default=None,
              help="The update law of the step (default: the design's adaptation.law; docs/adaptation.md).")
@click.option("--cc", default=None, metavar="CC", help="C compiler (default: $CC, else gcc).")
@click.option(
    "--opt",
    default=DEFAULT_OPT,
    show_default=True,
    metavar="FLAGS",
    help="Optimisation flags added to the strict ones, e.g. '-O3 -funroll-loops' (docs/codegen.md).",
)
@click.option("--no-build", is_flag=True, help="Write the sources only; do not compile.")
@click.option("--force", is_flag=True, help="Regenerate and rebuild even when the hash is unchanged.")
@max_memory_option
@guarded
def codegen(design_path, out_dir, kernels, function, implementation, law, cc, opt, no_build, force, max_memory):
    """Generate C for one controller step of DESIGN into DIR, and build it.

    DIR receives controller_step.c/.h (CasADi), a wrapper unit, a Makefile, main.c (benchmark),
    README.md (embedding) and codegen.json (the design's hash).  Unchanged hash: nothing is
    regenerated or rebuilt.
    """
    design = with_implementation(read_design(design_path, max_memory), implementation)
    if law is not None:
        design = design.replace(adaptation=dataclasses.replace(design.adaptation, law=law))
    enforce_budget(design, "codegen", design_path, max_memory, build=not no_build)
    try:
        if not no_build:
            find_compiler(cc)
            optimisation_flags(opt)
        with output_directory(out_dir, key="--out", marker=STAMP, seed=True) as staged:
            gen = generate(design, staged.path, kernels=kernels, function=function, force=force)
            res = None if no_build else build(staged.path, cc=cc, opt=opt, force=force)
            if not gen.regenerated and not (res and res.rebuilt):
                staged.discard()  # nothing changed: DIR keeps its files (and their times)
    except (CodegenError, OutputError) as exc:
        fail(str(exc))
    except (ToolkitError, ValueError, ArithmeticError) as exc:  # kernels beyond what the design allows
        fail(f"{design_path}: cannot build the controller: {exc}")
    src = Path(out_dir) / f"{gen.function}.c"
    if gen.regenerated:
        click.echo(
            f"generated {src}: {_size(gen.c_bytes)}, {gen.c_lines} lines, "
            f"{gen.n_instructions} MX instructions, in {gen.seconds:.2f} s"
        )
    else:
        click.echo(f"reused {src}: {_size(gen.c_bytes)} (hash {gen.key[:12]} unchanged)")
    w = gen.work
    click.echo(
        f"work arrays: sz_w = {w['sz_w']} doubles ({8 * w['sz_w'] / 1e3:.0f} kB), sz_iw = {w['sz_iw']}"
    )
    if res is None:
        return
    flags = " ".join((*STRICT_FLAGS, res.opt))
    if res.rebuilt:
        click.echo(
            f"built {res.library.name}, {res.static_library.name if res.static_library else '(no ar: no .a)'}, "
            f"bench with {res.cc} {flags}: compile {res.compile_seconds:.2f} s (total {res.total_seconds:.2f} s)"
        )
    else:
        click.echo(f"reused the build in {out_dir} ({res.cc} {flags})")
    click.echo(f"load it back: casadi.external({gen.function!r}, {str(Path(out_dir) / res.library.name)!r})")
