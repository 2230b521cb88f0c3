"""What several test files share: the repository's paths, the shipped designs, a design with
some of its TOML tables changed, the C compiler (or None), and random valid controller inputs.
Imported as `support` (pyproject.toml puts tests/ on pytest's pythonpath); fixtures are in
tests/conftest.py."""

from __future__ import annotations

import copy
import shutil
from pathlib import Path

import numpy as np
import pytest
import tomllib
from no_skips import in_ci

from toolkit import codegen
from toolkit.control.command_filter import state_arguments
from toolkit.exceptions import CompilerNotFound
from toolkit.model.design import Design
from toolkit.model.loader import load_design, parse_design

ROOT = Path(__file__).resolve().parents[1]
DESIGN_DIR = ROOT / "designs"
#: Every shipped design file, sorted by name.
DESIGNS = sorted(DESIGN_DIR.glob("*.toml"))
#: CI sets CI=true: then nothing may be skipped for want of a tool.
IN_CI = in_ci()

try:
    CC = codegen.find_compiler()
except CompilerNotFound:
    CC = None


def design_path(name: str) -> Path:
    """designs/<name>.toml."""
    return DESIGN_DIR / f"{name}.toml"


def load(name: str) -> Design:
    """The shipped design designs/<name>.toml."""
    return load_design(design_path(name))


def toml_doc(name: str) -> dict:
    """The parsed TOML document of a shipped design (a fresh copy to edit)."""
    return copy.deepcopy(tomllib.loads(design_path(name).read_text(encoding="utf-8")))


def variant(name: str, **tables) -> Design:
    """A shipped design with some tables replaced or merged: variant("lam14-delay1",
    grid={"M": 21, "N": 16}) merges into [grid]; a value None removes the table."""
    doc = toml_doc(name)
    for key, value in tables.items():
        if value is None:
            doc.pop(key, None)
        elif isinstance(value, dict) and isinstance(doc.get(key), dict):
            doc[key].update(value)
        else:
            doc[key] = value
    return parse_design(doc)


def on_grid(design: Design, M: int, N: int, actuator_nodes: int | None = None) -> Design:
    """The design on an M x N network (tolerance 1e-12; actuator_nodes default M)."""
    from toolkit.model.design import GridSpec

    return design.replace(grid=GridSpec(M, N, 1e-12, actuator_nodes or M))


def require_cc():
    """Fail (not skip) when no C compiler is found: the C tests need one (set $CC or install
    gcc; .ci/run installs it)."""
    if CC is None:
        pytest.fail("no C compiler found: the C code-generation tests need one (set $CC or install gcc)")
    return CC


def require_tool(name: str) -> str:
    """The path of a build tool (make, ar, nm), or fail (not skip): .ci/run installs binutils
    and make with the compiler."""
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} not found: the C tests need it (install binutils / make; .ci/run does)")
    return path


def random_inputs(design, ctrl, rng, spread, log_amp, dfrac, tsfrac, law=False) -> list[np.ndarray]:
    """Valid inputs: positions at the formation plus a perturbation, random actuator histories
    (conjugate-symmetric modes for the real field z), dhat in [D_lo, D_hi], Ts in (0, D_lo], and
    for a "safe" step random command-filter states."""
    M, N, K = design.grid.M, design.grid.N, ctrl.K
    fu, fz = ctrl.laws["u"].formation, ctrl.laws["z"].formation
    scale = spread * max(1.0, float(np.max(np.abs(fu))), float(np.max(np.abs(fz))))
    x = fu.real + scale * rng.standard_normal((M, N))
    y = fu.imag + scale * rng.standard_normal((M, N))
    z = fz.real + scale * rng.standard_normal((M, N))
    amp = 10.0**log_amp
    vu = ctrl.actuator_modes(amp * (rng.standard_normal((K, N)) + 1j * rng.standard_normal((K, N))))
    vz = ctrl.actuator_modes(amp * rng.standard_normal((K, N)))
    dl = design.delay
    d = [dl.lower + f * (dl.upper - dl.lower) for f in dfrac]
    if design.adaptation.estimate == "shared":
        d = [d[0], d[0]]
    args = [x, y, z, vu.real, vu.imag, vz.real, vz.imag, np.array(d)]
    if not law:
        args.append(np.array(tsfrac * dl.lower))
        if design.control.implementation == "safe":  # the command filter's states, as large as vartheta
            state = {name: amp * (rng.standard_normal((2, f.Nm)) + 1j * rng.standard_normal((2, f.Nm)))
                     for name, f in ctrl.laws.items()}
            args += state_arguments(ctrl.laws, "safe", state)
    return args


def relative_errors(ref: list[np.ndarray], got: list[np.ndarray], names) -> dict:
    """Per output: max |got - ref| / max |ref| over finite entries; non-finite must match."""
    out = {}
    for name, a, b in zip(names, ref, got):
        fa, fb = np.isfinite(a), np.isfinite(b)
        assert np.array_equal(fa, fb), f"{name}: finite in one and not in the other"
        if not fa.any():
            out[name] = 0.0
            continue
        scale = np.max(np.abs(a[fa]))
        diff = np.max(np.abs(a[fa] - b[fa]))
        out[name] = 0.0 if diff == 0 else float(diff / scale) if scale > 0 else float("inf")
    return out
