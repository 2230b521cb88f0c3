"""The certificate's code-generation section (`formation certify --codegen`): the controller step's
C generated, built with the strict flags and loaded back, and its agreement with the uncompiled
CasADi Function on the example inputs and on random valid ones (C = Python to 1e-12)."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np

from ..codegen.builder import build
from ..codegen.functions import controller_function, example_inputs
from ..codegen.library import load
from ..codegen.writer import generate
from ..model.design import Design
from .section import CertifySettings, Section

__all__ = ["AGREEMENT", "codegen_section"]

#: The largest relative difference between the compiled C and Python that passes.
AGREEMENT = 1e-12


def _relative_difference(ref: list, got: list) -> float:
    worst = 0.0
    for a, b in zip(ref, got):
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        scale = max(float(np.max(np.abs(a))) if a.size else 0.0, 1e-300)
        worst = max(worst, float(np.max(np.abs(a - b))) / scale if a.size else 0.0)
    return worst


def codegen_section(design: Design, settings: CertifySettings, context: dict) -> Section:
    """codegen: generate -> build -> load of the step into <out>/codegen, and the largest relative
    difference C vs Python over the example inputs and seeds 1..3."""
    out = Path(context["out_dir"]) / "codegen"
    gen = generate(design, out)
    res = build(out)
    c_fn = load(out)
    py_fn = controller_function(design)
    worst = 0.0
    for seed in (0, 1, 2, 3):
        args = example_inputs(design, seed=seed)
        worst = max(worst, _relative_difference(py_fn.call(args), c_fn.call([ca.DM(a) for a in args])))
    passed = worst <= AGREEMENT
    data = {
        "function": gen.function,
        "c_bytes": gen.c_bytes,
        "c_lines": gen.c_lines,
        "work_doubles": gen.work["sz_w"],
        "compile_seconds": res.compile_seconds,
        "compiler": res.cc,
        "flags": res.opt,
        "max_relative_difference": worst,
        "files": sorted(p.name for p in out.iterdir() if p.is_file()),
    }
    reasons = () if passed else (f"the generated C differs from Python by {worst:.3g} (relative; limit {AGREEMENT:g})",)
    return Section("codegen", data, passed, reasons)
