"""Generated C of the controller step against the Python (CasADi MX) controller.

One session-scoped build per (design, kernels): the paper's design and the complex-coefficient
design, network-exact and continuum kernels.  The same hypothesis test runs both Functions on
>= 1000 random valid inputs per build and requires a relative error <= 1e-12 per output
(relative to that output's largest magnitude: the paper's kernels reach exp(80)).  Then the
bench program on generate_in files, the hash (reuse and regeneration), the strictness of the C
and the CLI's error paths.  Speed is measured in benchmarks/bench_codegen.py, not here.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import os
import re
import shutil
import subprocess
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import ROOT, random_inputs, relative_errors, require_cc, require_tool

from toolkit import codegen
from toolkit.cli.codegen import codegen as codegen_cli
from toolkit.control.controller import STEP_INPUTS, STEP_OUTPUTS
from toolkit.exceptions import CodegenError, CompilerNotFound, CompilerWarning
from toolkit.model.loader import load_design

DESIGNS = {"paper": ROOT / "designs" / "paper.toml", "complex": ROOT / "designs" / "complex-spiral.toml"}
#: The session builds: both designs with the paper's implementation (its C is byte for byte what it
#: was before the safe implementation existed), and the safe implementation's step (the command
#: filter's states in and out) on the complex design.
IMPLEMENTATION = {"paper": "paper", "complex": "paper", "complex-safe": "safe"}
COMBOS = [(d, k) for d in DESIGNS for k in ("network", "continuum")] + [("complex-safe", "network")]
EXAMPLES = 1000
TOL = 1e-12

#: The C tests fail (not skip) without a compiler: the `cc` fixture (tests/conftest.py).
needs_cc = pytest.mark.usefixtures("cc")


# ---------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="session")
def designs():
    out = {}
    for name, impl in IMPLEMENTATION.items():
        d = load_design(DESIGNS[name.split("-")[0]])
        out[name] = d.replace(control=dataclasses.replace(d.control, implementation=impl))
    return out


@pytest.fixture(scope="session")
def tiny(designs):
    """The complex design (safe implementation) on a 9 x 8 grid: quick to compile, for the
    pipeline tests."""
    d = designs["complex-safe"]
    return d.replace(grid=dataclasses.replace(d.grid, M=9, N=8, actuator_nodes=9))


@pytest.fixture(scope="session")
def cache_root(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="session")
def builds(designs, cache_root):
    """Generate all four steps (CasADi in this thread) into the session cache, as
    compiled_controller lays it out, and compile two at a time (2 cores) at -O3."""
    require_cc()
    dirs = {}
    for name, kernels in COMBOS:
        out = codegen.cache_entry(designs[name], kernels, cache_dir=cache_root)
        codegen.generate(designs[name], out, kernels=kernels)
        dirs[name, kernels] = out
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
        results = dict(zip(dirs, pool.map(codegen.build, dirs.values())))
    return {combo: (dirs[combo], results[combo], codegen.load(dirs[combo])) for combo in dirs}


class Bound:
    """A CasADi Function with pre-bound numpy buffers (CASADI-NOTES: DM conversion dominates)."""

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self.buf, self.trigger = fn.buffer()
        self.ins = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self.ins):
            self.buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.outs):
            self.buf.set_res(i, memoryview(a))

    def __call__(self, args) -> list[np.ndarray]:
        for dst, a in zip(self.ins, args):
            dst[:] = np.asarray(a, dtype=float).ravel(order="F")
        self.trigger()
        return [o.copy() for o in self.outs]


inputs_strategy = {
    "seed": st.integers(0, 2**32 - 1),
    "spread": st.floats(0.0, 0.5),
    "log_amp": st.floats(-3.0, 3.0),
    "dfrac": st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0)),
    "tsfrac": st.floats(0.0, 1.0, exclude_min=True),
}


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, check=False, capture_output=True, text=True, **kw)


# ---------------------------------------------------------------------------- C = Python


@needs_cc
@pytest.mark.parametrize("name,kernels", COMBOS)
def test_generated_c_matches_python(name, kernels, designs, builds):
    """>= 1000 random valid inputs: every output of the C within 1e-12 (relative) of Python."""
    design = designs[name]
    ctrl = codegen.functions.controller(design, kernels)
    ref, cfn = Bound(codegen.controller_function(design, kernels)), Bound(builds[name, kernels][2])
    names = cfn.fn.name_out()
    worst = dict.fromkeys(names, 0.0)
    count = [0]

    @settings(
        max_examples=EXAMPLES,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow],
    )
    @given(**inputs_strategy)
    def check(seed, spread, log_amp, dfrac, tsfrac):
        args = random_inputs(design, ctrl, np.random.default_rng(seed), spread, log_amp, dfrac, tsfrac)
        errs = relative_errors(ref(args), cfn(args), names)
        for k, v in errs.items():
            worst[k] = max(worst[k], v)
        count[0] += 1
        assert max(errs.values()) <= TOL, errs

    check()
    print(f"\n{name}/{kernels}: {count[0]} inputs, max relative error {max(worst.values()):.3g}")
    assert count[0] >= EXAMPLES


@needs_cc
@pytest.mark.parametrize(
    "file,kernels,grid",
    [("paper", "continuum", (10, 7, 8)), ("lam14-delay1", "network", (12, 9, 10)), ("complex-spiral", "network", (11, 9, 6))],
)
def test_generated_c_matches_python_on_odd_grids(file, kernels, grid, tmp_path):
    """Odd N, odd K, the other design files: the C within 1e-12 of Python on 50 random inputs, and
    the kernel arrays of every field with real kernels are the toolkit's sweeps (fx_kl, fx_kk)."""
    M, N, nodes = grid
    d = load_design(ROOT / "designs" / f"{file}.toml")
    design = d.replace(grid=dataclasses.replace(d.grid, M=M, N=N, actuator_nodes=nodes))
    out = tmp_path / "gen"
    codegen.generate(design, out, kernels=kernels)
    codegen.build(out)
    ctrl = codegen.functions.controller(design, kernels)
    text = (out / "controller_step.c").read_text()
    real = sum(not law.complex_kernels for law in ctrl.laws.values())
    assert text.count("/* fx_kl_") == text.count("/* fx_kk_") == real >= 1
    ref, cfn = Bound(codegen.controller_function(design, kernels)), Bound(codegen.load(out))
    rng = np.random.default_rng(M * N)
    for _ in range(50):
        args = random_inputs(design, ctrl, rng, 0.3, rng.uniform(-2, 2), tuple(rng.uniform(0, 1, 2)), 0.5)
        errs = relative_errors(ref(args), cfn(args), cfn.fn.name_out())
        assert max(errs.values()) <= TOL, errs


@needs_cc
@pytest.mark.parametrize("law,implementation", [(a, b) for a in ("paper", "normalized") for b in ("paper", "safe")])
def test_generated_c_matches_python_for_every_law_and_implementation(law, implementation, tmp_path):
    """Every step a design can select (adaptation.law x control.implementation), on an 11 x 9
    grid of the complex design: the signature is the printed law's, with V and normaliser under
    the normalised law and the command filter's states (inputs after Ts, outputs last) under
    "safe"; the C within 1e-12 of Python on 100 random inputs."""
    d = load_design(DESIGNS["complex"])
    design = d.replace(
        grid=dataclasses.replace(d.grid, M=11, N=9, actuator_nodes=6),
        adaptation=dataclasses.replace(d.adaptation, law=law),
        control=dataclasses.replace(d.control, implementation=implementation),
    )
    out = tmp_path / "gen"
    codegen.generate(design, out)
    codegen.build(out, opt="-O1")
    ctrl = codegen.functions.controller(design, "network")
    ref, cfn = Bound(codegen.controller_function(design)), Bound(codegen.load(out))
    q = [f"q_{f}_{p}" for f in ("u", "z") for p in ("re", "im")] if implementation == "safe" else []
    lyapunov = ["V", "normaliser"] if law == "normalized" else []
    assert cfn.fn.name_in() == ref.fn.name_in() == [*STEP_INPUTS, *q]
    assert cfn.fn.name_out() == ref.fn.name_out() == [*STEP_OUTPUTS, *lyapunov, *(f"{n}_next" for n in q)]
    rng = np.random.default_rng(11)
    for _ in range(100):
        args = random_inputs(design, ctrl, rng, 0.3, rng.uniform(-2, 2), tuple(rng.uniform(0, 1, 2)), rng.uniform(0.1, 1))
        errs = relative_errors(ref(args), cfn(args), cfn.fn.name_out())
        assert max(errs.values()) <= TOL, errs


@needs_cc
@pytest.mark.parametrize("name,kernels", COMBOS)
def test_loaded_library_has_the_python_signature(name, kernels, designs, builds):
    ref = codegen.controller_function(designs[name], kernels)
    got = builds[name, kernels][2]
    assert got.name() == ref.name() == "controller_step"
    assert got.name_in() == ref.name_in() and got.name_out() == ref.name_out()
    for i in range(ref.n_in()):
        assert got.sparsity_in(i) == ref.sparsity_in(i)
    for i in range(ref.n_out()):
        assert got.sparsity_out(i) == ref.sparsity_out(i)


@needs_cc
@pytest.mark.parametrize("name", ["complex", "complex-safe"])
def test_plain_call_agrees_with_buffered_call(name, designs, builds):
    """The buffer path used above computes what an ordinary call computes."""
    design = designs[name]
    ctrl = codegen.functions.controller(design, "network")
    args = random_inputs(design, ctrl, np.random.default_rng(7), 0.2, 0.0, (0.3, 0.3), 0.5)
    for fn in (codegen.controller_function(design), builds[name, "network"][2]):
        plain = [np.asarray(r).ravel(order="F") for r in fn(*args)]
        buffered = Bound(fn)(args)
        for a, b in zip(plain, buffered):
            np.testing.assert_array_equal(a, b)


@needs_cc
def test_control_law_alone_compiled(tiny, tmp_path):
    """control_law compiled = Python, and = the U, Phi outputs of the full step of the paper's
    implementation (the safe step filters them: tests/test_safe.py)."""
    design = tiny.replace(control=dataclasses.replace(tiny.control, implementation="paper"))
    ctrl = codegen.functions.controller(design, "network")
    codegen.generate(design, tmp_path / "law", function="law")
    codegen.build(tmp_path / "law", opt="-O1")
    law_c = Bound(codegen.load(tmp_path / "law"))
    law_py = Bound(codegen.controller_function(design, function="law"))
    step_py = Bound(codegen.controller_function(design))
    assert law_c.fn.name() == "control_law"
    rng = np.random.default_rng(3)
    for _ in range(50):
        args = random_inputs(design, ctrl, rng, 0.3, rng.uniform(-2, 2), tuple(rng.uniform(0, 1, 2)), 0.5)
        a = law_py(args[:-1])
        assert max(relative_errors(a, law_c(args[:-1]), law_c.fn.name_out()).values()) <= TOL
        for x, y in zip(a, step_py(args)[:7]):
            np.testing.assert_allclose(x, y, rtol=1e-13, atol=1e-13 * np.max(np.abs(x)))


@needs_cc
@pytest.mark.parametrize("which,kernels", [("tiny", "network"), ("paper", "network"), ("complex", "continuum")])
def test_fixed_gain_law_compiled(which, kernels, tiny, designs, tmp_path):
    """control_law_fixed compiled (C loops for its reductions, straight-line transforms) = the
    plain CasADi Function, and = control_law at dhat = delay.initial_estimate; complex kernels
    take the four real products of each complex reduction."""
    design = tiny if which == "tiny" else designs[which]
    ctrl = codegen.functions.controller(design, kernels)
    codegen.generate(design, tmp_path / "fixed", kernels=kernels, function="law_fixed")
    codegen.build(tmp_path / "fixed", opt="-O1")
    fixed_c = Bound(codegen.load(tmp_path / "fixed"))
    fixed_py = Bound(codegen.controller_function(design, kernels, function="law_fixed"))
    law_py = Bound(codegen.controller_function(design, kernels, function="law"))
    assert fixed_c.fn.name() == "control_law_fixed"
    assert fixed_c.fn.name_in() == fixed_py.fn.name_in() == law_py.fn.name_in()[:7]
    dl = design.delay
    dfrac = (dl.initial_estimate - dl.lower) / (dl.upper - dl.lower)
    rng = np.random.default_rng(5)
    for _ in range(50):
        args = random_inputs(design, ctrl, rng, 0.3, rng.uniform(-2, 2), (dfrac, dfrac), 0.5, law=True)
        a = fixed_py(args[:-1])
        assert max(relative_errors(a, fixed_c(args[:-1]), fixed_c.fn.name_out()).values()) <= TOL
        assert max(relative_errors(law_py(args), a, fixed_c.fn.name_out()).values()) <= 1e-12


@needs_cc
@pytest.mark.parametrize("which,kernels", [("tiny", "network"), ("paper", "network"), ("complex", "continuum")])
def test_gains_and_gain_law_compiled(which, kernels, tiny, designs, tmp_path):
    """controller_gains compiled = Python (1e-12 per output) at random Dh; control_law_gains
    compiled, fed those gains, = Python bit for bit (C loops, the reference's order), and so is
    control_law at that Dh (the same law through the same gains)."""
    design = tiny if which == "tiny" else designs[which]
    ctrl = codegen.functions.controller(design, kernels)
    for function in ("gains", "law_gains"):
        codegen.generate(design, tmp_path / function, kernels=kernels, function=function)
        codegen.build(tmp_path / function, opt="-O1")
    gains_c, law_c = (Bound(codegen.load(tmp_path / f)) for f in ("gains", "law_gains"))
    gains_py, law_py = (Bound(codegen.controller_function(design, kernels, f)) for f in ("gains", "law_gains"))
    recomputing = Bound(codegen.controller_function(design, kernels, "law"))
    assert (gains_c.fn.name(), law_c.fn.name()) == ("controller_gains", "control_law_gains")
    assert law_c.fn.name_in()[7:] == gains_c.fn.name_out() == ctrl.gain_names(ctrl.gain_layout)
    rng = np.random.default_rng(9)
    for _ in range(40):
        args = random_inputs(design, ctrl, rng, 0.3, rng.uniform(-2, 2), tuple(rng.uniform(0, 1, 2)), 0.5, law=True)
        g = gains_py([args[-1]])
        assert max(relative_errors(g, gains_c([args[-1]]), gains_c.fn.name_out()).values()) <= TOL
        a = law_py(args[:-1] + g)
        for x, y in zip(a, law_c(args[:-1] + g)):
            np.testing.assert_array_equal(x, y)
        for x, y in zip(recomputing(args), a):
            np.testing.assert_array_equal(x, y)


# ---------------------------------------------------------------------------- bench program


@needs_cc
@pytest.mark.parametrize("name", ["paper", "complex"])
def test_bench_program_on_generate_in_inputs(name, designs, builds, tmp_path):
    """bench reads a generate_in file and writes outputs equal to the loaded library's (the same
    object code) and within 1e-12 of Python."""
    design = designs[name]
    _, result, cfn = builds[name, "network"]
    ctrl = codegen.functions.controller(design, "network")
    ref = codegen.controller_function(design)
    args = random_inputs(design, ctrl, np.random.default_rng(11), 0.1, 0.5, (0.7, 0.7), 0.25)
    cfn.generate_in(str(tmp_path / "in.txt"), [ca.DM(a) for a in args])
    proc = _run([str(result.bench), str(tmp_path / "in.txt"), str(tmp_path / "out.txt"), "3"])
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"us_per_call \d+\.\d+", proc.stdout)
    flat = np.loadtxt(tmp_path / "out.txt")
    sizes = [cfn.nnz_out(i) for i in range(cfn.n_out())]
    assert flat.size == sum(sizes)
    got = np.split(flat, np.cumsum(sizes)[:-1])
    lib = Bound(cfn)(args)
    for a, b in zip(lib, got):
        np.testing.assert_array_equal(a, b)
    errs = relative_errors(Bound(ref)(args), got, ref.name_out())
    assert max(errs.values()) <= TOL, errs


@needs_cc
def test_bench_rejects_bad_input_files(builds, tmp_path):
    bench = builds["complex", "network"][1].bench
    (tmp_path / "short.txt").write_text("1.0\n2.0\n")
    proc = _run([str(bench), str(tmp_path / "short.txt"), str(tmp_path / "o.txt")])
    assert proc.returncode == 2 and "expected" in proc.stderr and not (tmp_path / "o.txt").exists()
    proc = _run([str(bench)])
    assert proc.returncode == 2 and "usage" in proc.stderr


@needs_cc
def test_generated_makefile_builds_and_runs(tiny, tmp_path):
    """The Makefile alone (no toolkit) builds all three targets with the strict flags and runs."""
    make = require_tool("make")
    src = tmp_path / "gen"
    codegen.generate(tiny, src)
    work = tmp_path / "fw"
    work.mkdir()
    for f in ("controller_step.c", "controller_step.h", "controller_step_unit.c", "main.c", "Makefile"):
        shutil.copy(src / f, work / f)
    shutil.copy(src / "controller_step_in.txt", work / "controller_step_in.txt")
    proc = _run([make, "-j2", "OPT=-O1", "all", "run"], cwd=work)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for f in ("libcontroller_step.so", "libcontroller_step.a", "bench", "controller_step_out.txt"):
        assert (work / f).exists()
    assert " ".join(codegen.STRICT_FLAGS) in proc.stdout
    assert "us per call" in proc.stdout


# ---------------------------------------------------------------------------- the C itself


@needs_cc
def test_only_casadi_signature_warnings_are_silenced(builds):
    """The raw CasADi file under the strict flags: its only diagnostics are -Wunused-parameter
    (CasADi's fixed signature); the wrapper unit has none."""
    out = builds["complex", "network"][0]
    cc = codegen.find_compiler()
    raw = _run([*cc, *codegen.STRICT_FLAGS, "-fsyntax-only", "controller_step.c"], cwd=out)
    kinds = set(re.findall(r"\[(-W[\w=-]+)\]", raw.stderr))
    assert raw.returncode != 0 and kinds  # the warnings the wrapper exists for are really there
    assert kinds <= {"-Werror=unused-parameter", "-Wunused-parameter"}, raw.stderr[:2000]
    unit = _run([*cc, *codegen.STRICT_FLAGS, "-fsyntax-only", "controller_step_unit.c"], cwd=out)
    assert unit.returncode == 0 and unit.stderr == ""


@needs_cc
@pytest.mark.parametrize("name,kernels", COMBOS)
def test_no_heap_no_globals_no_4d_arrays(name, kernels, designs, builds):
    """The call path needs libm only (no malloc), keeps no mutable global state, and no constant
    array is larger than a 2-D (modes x nodes) matrix: the separable structure, not M x N x M x N
    kernel arrays."""
    out = builds[name, kernels][0]
    text = (out / "controller_step.c").read_text()
    assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", text)
    # no mutable global state (the README's thread-safety claim): every static object is const
    statics = [ln for ln in text.splitlines() if re.match(r"\s*static\s", ln) and "(" not in ln]
    assert statics and all("const" in ln for ln in statics), [ln for ln in statics if "const" not in ln]
    nm = require_tool("nm")
    undefined = _run([nm, "-u", str(out / "controller_step.o")])
    syms = {ln.split()[-1] for ln in undefined.stdout.splitlines() if ln.strip()}
    assert not syms & {"malloc", "calloc", "realloc", "free"}, syms
    table = _run([nm, str(out / "controller_step.o")]).stdout.splitlines()
    writable = [ln for ln in table if len(ln.split()) == 3 and ln.split()[1] in "BbDdCGgSs"]
    assert not writable, writable  # no writable data: constants only
    g = designs[name].grid
    side = max(g.M, g.N, g.actuator_nodes)
    sizes = [int(n) for n in re.findall(r"static const casadi_real casadi_c\d+\[(\d+)\]", text)]
    assert sizes and max(sizes) <= side * side, max(sizes)


# ---------------------------------------------------------------------------- hash, reuse


def _mtimes(d: Path) -> dict:
    return {p.name: p.stat().st_mtime_ns for p in d.iterdir() if p.is_file()}


@needs_cc
def test_hash_reuse_and_regeneration(tiny, tmp_path):
    design = tiny
    out = tmp_path / "gen"
    first = codegen.generate(design, out)
    stamp = json.loads((out / codegen.STAMP).read_text())
    assert first.regenerated and stamp["design_digest"] == design.digest() and stamp["kernels"] == "network"
    b1 = codegen.build(out, opt="-O0")
    before = _mtimes(out)
    fn_old = codegen.load(out)

    again = codegen.generate(design, out)
    b2 = codegen.build(out, opt="-O0")
    assert not again.regenerated and not b2.rebuilt and again.key == first.key
    assert _mtimes(out) == before  # nothing rewritten
    assert b1.rebuilt and b2.library == b1.library

    target = dataclasses.replace(design.u.target, g=((-1, 0.3j), (1, 1.5 + 0j)))  # another formation
    changed = design.replace(u=dataclasses.replace(design.u, target=target))
    assert changed.digest() != design.digest()
    third = codegen.generate(changed, out)
    assert third.regenerated and third.key != first.key
    assert json.loads((out / codegen.STAMP).read_text())["design_digest"] == changed.digest()
    assert not (out / codegen.BUILD_STAMP).exists()  # the old build is gone with the old code
    with pytest.raises(CodegenError):
        codegen.load(out)
    assert codegen.build(out, opt="-O0").rebuilt
    fn_new = codegen.load(out)  # same path, new code: must not be the old library
    ctrl = codegen.functions.controller(design, "network")
    args = random_inputs(design, ctrl, np.random.default_rng(5), 0.3, 1.0, (0.5, 0.5), 1.0)
    old_u = Bound(fn_old)(args)[0]
    new_u = Bound(fn_new)(args)[0]
    ref_new = Bound(codegen.controller_function(changed))(args)[0]
    assert not np.allclose(old_u, new_u)
    np.testing.assert_allclose(new_u, ref_new, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref_new)))

    assert codegen.codegen_key(design, "continuum")["key"] != codegen.codegen_key(design, "network")["key"]
    # a damaged file is noticed and regenerated
    with open(out / "controller_step.c", "a") as fh:
        fh.write("/* edited */\n")
    assert codegen.generate(changed, out).regenerated


def test_key_depends_on_design_kernels_and_function_only(designs):
    """The key is a function of (design digest, kernels, function): equal for an equal design
    loaded again, different when any one of the three changes."""
    a = codegen.codegen_key(designs["paper"])
    b = codegen.codegen_key(load_design(DESIGNS["paper"]).replace(control=designs["paper"].control))
    assert a == b and a["design_digest"] == designs["paper"].digest()
    assert a["key"] != codegen.codegen_key(designs["complex"])["key"]
    assert a["key"] != codegen.codegen_key(designs["paper"], function="law")["key"]
    assert a["key"] != codegen.codegen_key(load_design(DESIGNS["paper"]))["key"]  # the implementation
    keys = {
        (k, f): codegen.codegen_key(designs["paper"], k, function=f)["key"]
        for k in ("network", "continuum")
        for f in ("step", "law")
    }
    assert len(set(keys.values())) == 4, keys
    assert codegen.codegen_key(designs["paper"], "continuum") == codegen.codegen_key(
        load_design(DESIGNS["paper"]).replace(control=designs["paper"].control), "continuum"
    )


@needs_cc
def test_compiled_controller_caches_by_hash(tiny, tmp_path, monkeypatch):
    design = tiny
    monkeypatch.setenv("FORMATION_CACHE", str(tmp_path / "cache"))
    fn = codegen.compiled_controller(design)
    assert fn.name() == "controller_step" and fn.class_name() == "External"
    entries = [p for p in (tmp_path / "cache" / "codegen").glob("controller_step-network-*") if p.is_dir()]
    assert len(entries) == 1 and codegen.codegen_key(design)["key"][:20] in entries[0].name
    mt = _mtimes(entries[0])
    assert codegen.compiled_controller(design) is fn
    codegen.library._COMPILED.clear()  # a new process: reuses the files, compiles nothing
    fn2 = codegen.compiled_controller(design)
    assert _mtimes(entries[0]) == mt and fn2.name_out() == fn.name_out()
    assert entries[0] == codegen.cache_entry(design)


@needs_cc
def test_compiled_controller_reuses_the_session_builds(designs, builds, cache_root):
    """compiled_controller finds the fixture's builds by hash: nothing is compiled again."""
    out = builds["paper", "network"][0]
    before = _mtimes(out)
    fn = codegen.compiled_controller(designs["paper"], cache_dir=cache_root)
    assert fn.class_name() == "External" and _mtimes(out) == before


def test_compiled_controller_falls_back_without_compiler(tiny, monkeypatch):
    design = tiny
    monkeypatch.setenv("CC", "no-such-compiler-anywhere")
    with pytest.warns(CompilerWarning, match="no C compiler"):
        fn = codegen.compiled_controller(design)
    ref = codegen.controller_function(design)
    assert fn.name() == ref.name() and fn.name_in() == ref.name_in() and fn.class_name() != "External"
    with warnings.catch_warnings(), pytest.raises(CompilerNotFound):
        codegen.find_compiler("/nonexistent/bin/cc")


# ---------------------------------------------------------------------------- CLI


def _cli(args):
    return CliRunner().invoke(codegen_cli, [str(a) for a in args])


def _one_line_error(result) -> str:
    assert result.exit_code == 2, result.output
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "Traceback" not in result.output
    return err


@needs_cc
def test_cli_generates_builds_and_reuses(tmp_path):
    out = tmp_path / "c"
    first = _cli([DESIGNS["complex"], "--out", out, "--opt", "-O0"])
    assert first.exit_code == 0, first.output
    assert "generated" in first.stdout and " MB" in first.stdout and "compile" in first.stdout
    assert (out / "libcontroller_step.so").exists() and (out / "README.md").exists()
    second = _cli([DESIGNS["complex"], "--out", out, "--opt", "-O0"])
    assert second.exit_code == 0 and "reused" in second.stdout and "reused the build" in second.stdout


def test_cli_no_build_writes_sources_only(tmp_path):
    out = tmp_path / "src"
    res = _cli([DESIGNS["complex"], "--out", out, "--no-build", "--cc", "no-such-cc"])  # no compiler needed
    assert res.exit_code == 0, res.output
    assert (out / "controller_step.c").exists() and (out / "Makefile").exists()
    assert not (out / "libcontroller_step.so").exists() and not (out / codegen.BUILD_STAMP).exists()


@needs_cc
def test_failed_build_is_one_line_and_leaves_no_outputs(tiny, tmp_path):
    out = tmp_path / "gen"
    codegen.generate(tiny, out)
    with pytest.raises(CodegenError, match="build: .*failed") as err:
        codegen.build(out, opt="-O0", cc=f"{codegen.find_compiler()[0]} -Dcasadi_real=struct")
    assert "\n" not in str(err.value) and (out / "build.log").exists()
    assert (
        not list(out.glob("*.so"))
        and not list(out.glob(".*"))  # nor the private build directory
        and not (out / codegen.BUILD_STAMP).exists()
    )


@needs_cc
def test_static_library_holds_the_object_the_makefile_replaces(builds):
    """One member, named as the Makefile's `ar rcs` names it: `make` after a build replaces it
    (a member of another name would stay beside the new one and be linked first)."""
    result = builds["complex", "network"][1]
    members = _run([require_tool("ar"), "t", str(result.static_library)]).stdout.split()
    assert members == ["controller_step.o"]
    assert not list(result.out_dir.glob(".*"))


def test_cli_missing_design(tmp_path):
    err = _one_line_error(_cli([tmp_path / "nope.toml", "--out", tmp_path / "o"]))
    assert "nope.toml" in err and not (tmp_path / "o").exists()


def test_cli_invalid_design_names_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(DESIGNS["complex"].read_text().replace("rho = 0.1", "rho = 1.5"))
    err = _one_line_error(_cli([bad, "--out", tmp_path / "o"]))
    assert "adaptation.rho" in err and not (tmp_path / "o").exists()


def test_cli_unwritable_out_dir(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    err = _one_line_error(_cli([DESIGNS["complex"], "--out", blocker / "sub", "--no-build"]))
    assert "--out" in err and "not a directory" in err
    # a directory that refuses a new entry: read-only for a user; root writes anywhere except
    # where the kernel refuses it (sysfs: mkdir is not permitted, to root either)
    if os.geteuid() != 0:
        refusing = tmp_path / "ro"
        refusing.mkdir(mode=0o500)
    else:
        refusing = Path("/sys")
    with pytest.raises(PermissionError):
        os.mkdir(refusing / "formation-probe")
    err = _one_line_error(_cli([DESIGNS["complex"], "--out", refusing / "sub", "--no-build"]))
    assert "--out" in err and "Permission denied" in err and not (refusing / "sub").exists()


def test_cli_no_compiler(tmp_path, monkeypatch):
    err = _one_line_error(_cli([DESIGNS["complex"], "--out", tmp_path / "o", "--cc", "no-such-cc"]))
    assert "--cc" in err and "no C compiler" in err and not (tmp_path / "o").exists()
    monkeypatch.setenv("CC", "no-such-cc")
    err = _one_line_error(_cli([DESIGNS["complex"], "--out", tmp_path / "o"]))
    assert "$CC" in err and not (tmp_path / "o").exists()


@pytest.mark.parametrize("opt", ["O3", "-O3 -o x", "-std=c11", "", "'-O3"])
def test_cli_bad_optimisation_flags(opt, tmp_path):
    err = _one_line_error(_cli([DESIGNS["complex"], "--out", tmp_path / "o", "--opt", opt]))
    assert err.startswith("error: opt:") and not (tmp_path / "o").exists()


def test_generate_leaves_no_partial_output_on_failure(designs, tmp_path, monkeypatch):
    """A failure mid-generation leaves neither out_dir nor a temporary directory behind."""
    out = tmp_path / "gen"

    def boom(*a, **k):
        raise RuntimeError("interrupted")

    monkeypatch.setattr(codegen.writer, "example_inputs", boom)
    with pytest.raises(RuntimeError):
        codegen.generate(designs["complex"], out)
    assert list(tmp_path.iterdir()) == []
