"""Speed of the exported method-of-lines model (toolkit.sim.mol, discrete; docs/export.md).

    python benchmarks/bench_export.py [--design designs/paper.toml] [--sample-time 0.01] [--json out.json]

One run prints, for the design's M x N two-field network:
* the ODE Function `ode(x, U)` called from Python through `Function.buffer()`, in the three
  coordinates, and its generated C (ode.c) timed in C;
* the baseline, measured in the same run: the simulator's Python fast path over one sample
  (`ExactBackend.advance`, both fields, numpy), and the ratios against it;
* the discrete step `discrete(x, U0, U1)` in modes and in eigen coordinates: the MX Function from
  Python through `Function.buffer()` and its agreement with the fast path over the same sample, and
  its C timed in C (benchmarks/call_timer.c) as `Function.generate` writes it and with its products
  as the code generator's C loops (what `formation export` ships as discrete.c), each at -O3 and
  -O3 -march=native, with the largest difference from the Function;
* the floors: the modes step's multiply-adds (the m x m product per field) times the best
  multiply-add rate of benchmarks/mac_floor.c; the eigen step's multiply-adds, one per constant,
  as the time to read as many constants once (benchmarks/read_floor.c); against the 50 us target;
* the eigen coordinates' conditioning: max/min |r^q| of every shipped design with its round trip,
  and the ring transform's round trip over a sweep of beta;
* one sample of the CVODES integrator in modes and eigen coordinates, from the same state.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # single-threaded numpy, as the C is

import casadi as ca
import numpy as np
from timing import Bound, best_time

from toolkit import codegen
from toolkit.model.agents import field_networks, initial_positions
from toolkit.model.loader import load_design
from toolkit.model.network import Chain
from toolkit.sim.discrete import composed_discretisation, mol_discrete
from toolkit.sim.layout import EIGEN_CONDITION_LIMIT
from toolkit.sim.mol import SampleHold, mol_integrator, mol_layout, mol_model, with_c_loops
from toolkit.sim.plant import ExactBackend

ROOT = Path(__file__).resolve().parents[1]
TARGET_US = 50.0
LEVELS = ("-O3", "-O3 -march=native")
COORDINATES = ("modes", "eigen")


def machine() -> str:
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")), "unknown CPU") if Path("/proc/cpuinfo").exists() else "unknown CPU"
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, load average {os.getloadavg()[0]:.1f}"


def c_time(fn: ca.Function, opt: str, cc: list[str], tmp: Path, args) -> tuple[float, float, float]:
    """(us per call timed in C, the best of three runs of call_timer; compile seconds; the C's
    outputs on args, through casadi.external) for fn's C."""
    name = fn.name()
    where = Path(tempfile.mkdtemp(prefix=f"{name}-", dir=tmp))
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": True})
    cg.add(fn)
    cg.generate(str(where) + os.sep)
    flags = ["-std=c99", *opt.split()]
    t0 = time.perf_counter()
    subprocess.run([*cc, *flags, f"-DFN={name}", f'-DHEADER="{name}.h"', "-I", str(where),
                    str(ROOT / "benchmarks" / "call_timer.c"), str(where / f"{name}.c"), "-o", str(where / "timer"), "-lm"],
                   check=True, capture_output=True)
    seconds = time.perf_counter() - t0
    outs = [subprocess.run([str(where / "timer")], check=True, capture_output=True, text=True).stdout for _ in range(3)]
    us = min(float(re.search(r"us_per_call ([0-9.eE+-]+)", out).group(1)) for out in outs)  # a shared machine
    subprocess.run([*cc, *flags, "-shared", "-fPIC", str(where / f"{name}.c"), "-o", str(where / f"lib{name}.so"), "-lm"],
                   check=True, capture_output=True)
    got = np.asarray(ca.external(name, str(where / f"lib{name}.so"))(*args)).ravel()
    return us, seconds, got


def best_of(cc: list[str], opt: str, source: str, where: Path, argv: list[str], pattern: str, runs: int = 5) -> float:
    """The smallest value a floor program (benchmarks/<source>) prints in `runs` runs."""
    exe = where / Path(source).stem
    subprocess.run([*cc, *codegen.STRICT_FLAGS, *opt.split(), str(ROOT / "benchmarks" / source), "-o", str(exe)],
                   check=True, capture_output=True)
    outs = [subprocess.run([str(exe), *argv], check=True, capture_output=True, text=True).stdout for _ in range(runs)]
    return min(float(re.search(pattern, o).group(1)) for o in outs)


def step_macs(nets, sh: SampleHold, coordinates: str) -> int:
    """Multiply-adds of one discrete step's products.  modes: E_0 (m x m, twice if complex) times the
    m x n_modal coefficients per field; eigen: per state one factor and one per nonzero gain part
    of each knot, and the commands' angular transform (n_modal x n_in per knot): each multiply-add
    with a constant of its own."""
    total = 0
    for net in nets:
        E, G = composed_discretisation(net, sh, coordinates)
        n_modal = (2 if net.complex_valued else 1) * net.N
        parts = lambda a: 2 if np.any(a.imag) else 1
        if coordinates == "modes":
            total += net.m * net.m * n_modal * parts(E[0])
        else:
            total += net.m * n_modal * (parts(E) + sum(parts(g) for g in G)) + n_modal * n_modal * len(G)
    return total


def discrete_timings(design, Ts: float, coordinates: str, nets, fast_us: float, cc, tmp: Path, rng) -> dict:
    """The discrete step in one coordinates: from Python (buffer), its agreement with the fast path
    over the same sample, and its C (plain generate and the C loops, each level) timed in C."""
    F = mol_discrete(design, Ts, coordinates=coordinates)
    lay = mol_layout(design, coordinates)
    args = [rng.standard_normal(F.nnz_in(i)) for i in range(F.n_in())]
    ref = np.asarray(F(*args)).ravel()
    check = ExactBackend(nets)
    start = lay.unpack(args[0])
    for net in nets:
        check.set_positions(net.name, start[net.name][1:-1])
    knots = [lay.unpack_input(a) for a in args[1:]]
    check.advance(Ts, {net.name: (knots[0][net.name], knots[1][net.name]) for net in nets})
    want = lay.pack({net.name: np.vstack([net.leader0, check.positions(net.name), net.leader1]) for net in nets})
    out = {"python_buffer_us": best_time(Bound(F, args)) * 1e6,
           "vs_fast_path": float(np.max(np.abs(ref - want)) / np.max(np.abs(want))), "c": {}}
    print(f"discrete ({coordinates}) from Python (buffer): {out['python_buffer_us']:.1f} us "
          f"({fast_us / out['python_buffer_us']:.2f}x the fast path); agrees with it to {out['vs_fast_path']:.1e}")
    for label, fn in (("generate", F), ("C loops", with_c_loops(F))):
        for opt in LEVELS:
            us, secs, got = c_time(fn, opt, cc, tmp, args)
            diff = float(np.max(np.abs(got - ref)) / np.max(np.abs(ref)))
            out["c"][f"{label} {opt}"] = {"us": us, "compile_s": secs, "vs_function": diff, "fast_path_ratio": fast_us / us}
            print(f"discrete ({coordinates}) in C, {label:8s} {opt:18s}: {us:7.1f} us per sample, {fast_us / us:5.2f}x "
                  f"the Python fast path (compile {secs:.1f} s, |C - Function| {diff:.1e})")
    return out


def conditioning(design, rng) -> dict:
    """Eigen coordinates' ring transform S = 2h psi diag(r^q): max/min |r^q| of every shipped design
    (on its own grid) with the round trip positions -> eigen -> positions against the modes state,
    and, on this design's rings, the transform's round trip S^-1 S e for a sweep of beta (the
    limit EIGEN_CONDITION_LIMIT refuses the steep ones in the layout)."""
    out = {"designs": {}, "beta_sweep": []}
    for path in sorted((ROOT / "designs").glob("*.toml")):
        d = load_design(path)
        lm, le = mol_layout(d, "modes"), mol_layout(d, "eigen")
        pos = initial_positions(d)
        want = lm.pack(pos)
        rt = float(np.max(np.abs(lm.pack(le.unpack(le.pack(pos))) - want)) / np.max(np.abs(want)))
        cond = {f: fl.net.chain.eigen_condition for f, fl in le.fields.items()}
        out["designs"][d.name] = {"M": d.grid.M, "max_min_r": cond, "round_trip": rt}
        print(f"eigen conditioning, {d.name} ({d.grid.M} rings): max/min |r^q| "
              + ", ".join(f"{f} {c:.4g}" for f, c in cond.items()) + f"; positions round trip {rt:.1e} of the modes state")
    M = design.grid.M
    e = rng.standard_normal((M - 2, 16)) + 1j * rng.standard_normal((M - 2, 16))
    for beta in (0.0, 1.0, 5.0, 10.0, 14.0, 20.0, 30.0):
        ch = Chain(30.0, beta, M)
        err = float(np.max(np.abs(ch.eigen_inverse @ (ch.eigen_transform @ e) - e)) / np.max(np.abs(e)))
        out["beta_sweep"].append({"beta": beta, "max_min_r": ch.eigen_condition, "round_trip": err,
                                  "accepted": ch.eigen_condition <= EIGEN_CONDITION_LIMIT})
        print(f"  beta = {beta:4g} on {M} rings: max/min |r^q| {ch.eigen_condition:9.3g}, S^-1 S e round trip "
              f"{err:.1e}{'' if ch.eigen_condition <= EIGEN_CONDITION_LIMIT else ' (refused: above the limit)'}")
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", type=Path, default=ROOT / "designs" / "paper.toml")
    ap.add_argument("--sample-time", type=float, default=0.01)
    ap.add_argument("--json", type=Path, default=None)
    opts = ap.parse_args(argv)
    design = load_design(opts.design)
    g, Ts = design.grid, opts.sample_time
    cc = codegen.find_compiler()
    rng = np.random.default_rng(0)
    res = {"design": design.name, "M": g.M, "N": g.N, "sample_time": Ts, "machine": machine(), "target_us": TARGET_US}
    print(f"{design.name}: {g.M} x {g.N} agents, two fields, Ts = {Ts} s; {res['machine']}")

    # ---- the ODE from Python (Function.buffer) and its C
    res["ode"] = {}
    for coordinates in ("modes", "agents", "eigen"):
        ode, lay = mol_model(design, coordinates)
        args = [rng.standard_normal(lay.size), rng.standard_normal(lay.input_size)]
        us_py = best_time(Bound(ode, args)) * 1e6
        us_c, _, got = c_time(ode, "-O3", cc, Path(tempfile.mkdtemp()), args)
        ref = np.asarray(ode(*args)).ravel()
        res["ode"][coordinates] = {"states": lay.size, "python_buffer_us": us_py, "c_us": us_c,
                                   "c_vs_function": float(np.max(np.abs(got - ref)) / np.max(np.abs(ref)))}
        print(f"ode ({coordinates}, {lay.size} states): {us_py:.1f} us per call from Python (buffer), "
              f"{us_c:.1f} us in C (-O3)")

    # ---- the discrete step in modes and eigen coordinates, and the Python fast path in the same run
    nets = field_networks(design)
    fast = ExactBackend(nets)
    for net in nets:
        fast.set_positions(net.name, net.formation[1:-1])
    cmd = {net.name: (rng.standard_normal(net.N) + (1j * rng.standard_normal(net.N) if net.complex_valued else 0))
           for net in nets}
    fast.advance(Ts, {f: (c, c) for f, c in cmd.items()})  # the matrices, once
    fast_us = best_time(lambda: fast.advance(Ts, {f: (c, c) for f, c in cmd.items()})) * 1e6
    res["python_fast_path_us"] = fast_us
    print(f"baseline: the Python fast path (ExactBackend.advance, numpy): {fast_us:.1f} us per sample")
    tmp = Path(tempfile.mkdtemp())
    res["discrete"] = {}
    for coordinates in COORDINATES:
        res["discrete"][coordinates] = discrete_timings(design, Ts, coordinates, nets, fast_us, cc, tmp, rng)

    # ---- the floors: the modes step's products at the best multiply-add rate (mac_floor.c); the
    # eigen step's constants read once with one multiply-add each (read_floor.c)
    sh = SampleHold(Ts)
    res["floor"] = {"modes": {"macs": step_macs(nets, sh, "modes")}, "eigen": {"macs": step_macs(nets, sh, "eigen")}}
    with tempfile.TemporaryDirectory() as t:
        for opt in LEVELS:
            ns = best_of(cc, opt, "mac_floor.c", Path(t), [], r"ns_per_mac ([0-9.eE+-]+)")
            us_read = best_of(cc, opt, "read_floor.c", Path(t), [str(res["floor"]["eigen"]["macs"])],
                              r"us_per_pass ([0-9.eE+-]+)")
            res["floor"]["modes"][opt] = {"ns_per_mac": ns, "us": res["floor"]["modes"]["macs"] * ns * 1e-3}
            res["floor"]["eigen"][opt] = {"read_us": us_read, "mac_rate_us": res["floor"]["eigen"]["macs"] * ns * 1e-3}
            print(f"floor {opt}: modes {res['floor']['modes']['macs']} multiply-adds (E_0 times the modes) at "
                  f"{ns:.3f} ns = {res['floor']['modes'][opt]['us']:.1f} us; eigen {res['floor']['eigen']['macs']} "
                  f"(one per constant) read once {us_read:.1f} us, at the product rate "
                  f"{res['floor']['eigen'][opt]['mac_rate_us']:.1f} us")
    for coordinates in COORDINATES:
        o3 = res["discrete"][coordinates]["c"]["C loops -O3"]["us"]
        res["discrete"][coordinates]["target_met"] = o3 <= TARGET_US
        print(f"target <= {TARGET_US:.0f} us per sample in C (-O3), {coordinates}: {o3:.1f} us, "
              f"{'met' if o3 <= TARGET_US else 'NOT met'}")
    res["conditioning"] = conditioning(design, rng)

    # ---- one sample of CVODES from the same random state, in modes and eigen coordinates
    lm, le = mol_layout(design, "modes"), mol_layout(design, "eigen")
    x_modes = rng.standard_normal(lm.size)
    start = {"modes": x_modes, "eigen": le.pack(lm.unpack(x_modes))}
    knots = [rng.standard_normal(lm.input_size) for _ in range(2)]
    res["integrator"] = {}
    for coordinates in COORDINATES:
        integ = mol_integrator(design, Ts, coordinates=coordinates)
        runs = []
        for _ in range(3):
            t0 = time.perf_counter()
            x1 = np.asarray(integ(start[coordinates], *knots)).ravel()
            runs.append((time.perf_counter() - t0) * 1e3)
        res["integrator"][coordinates] = {"ms": min(runs), "x_next_modes": lm.pack(mol_layout(design, coordinates).unpack(x1))}
        print(f"integrator (CVODES, {coordinates}, rtol 1e-10): {min(runs):.0f} ms per sample (best of 3)")
    a_, b_ = (res["integrator"][c].pop("x_next_modes") for c in COORDINATES)
    res["integrator_modes_vs_eigen"] = float(np.max(np.abs(a_ - b_)) / np.max(np.abs(a_)))
    print(f"the two integrators agree to {res['integrator_modes_vs_eigen']:.1e} relative")
    if opts.json:
        opts.json.write_text(json.dumps(res, indent=2))
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
