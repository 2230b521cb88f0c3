"""Speed of the controller step: compiled C, CasADi from Python, and a naive dense evaluation.

    python benchmarks/bench_codegen.py [--design designs/paper.toml] [--kernels network] [--json out.json]

One run prints, for the design's M x N two-field controller:
* the generated C: size, lines, and compile time of the object file at -O1, -O2, -O3,
  -O3 -funroll-loops and -O3 -march=native (strict flags);
* microseconds per call of the full step (`bench`, at each level), of the control law alone, and of
  the control law with its kernels fixed at the initial estimate (`control_law_fixed`), and the
  law split in two: its gains at Dh (`controller_gains`) and the law from them (`control_law_gains`);
* the floor: the law's inputs read once with one multiply-add each (benchmarks/read_floor.c), and
  the arithmetic floor: the best measured multiply-add rate of a product (benchmarks/mac_floor.c)
  times the multiply-adds of each graph's products;
* the CasADi MX Function called from Python (plain call, and through `Function.buffer()`), and
  the compiled library called from Python the same two ways;
* a naive dense evaluation of the paper's (equ-disU) in numpy: for every new Dh the kernel tables
  gamma_n(1, s_m) and p_n(1, tau_k) are summed from the kernel series (toolkit.kernels), the
  angular sums are carried out to full gamma_{j,m,l} (N x M x N) and gamma'_{j,k,l} (N x K+1 x N)
  arrays, and U_j is the double sum over (m, l) and (k, l);
* the ratios, and the issue's targets (law <= 5 us, step <= 50 us, >= 100x faster than naive);
* the largest relative difference C vs Python over random inputs.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
from pathlib import Path

# Single-threaded BLAS for the numpy baseline (set before numpy loads it): the C is
# single-threaded, and on a shared 2-core machine a threaded BLAS makes the timing swing.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import casadi as ca
import numpy as np
from timing import Bound, best_time

from toolkit import codegen
from toolkit.control.arrays import kernel_arrays
from toolkit.control.law import history_weights
from toolkit.model.loader import load_design
from toolkit.model.network import angular_modes, from_angular_modes, theta_grid

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"law_us": 5.0, "step_us": 50.0, "naive_ratio": 100.0}
# strict flags plus these; the last lets gcc contract a * b + c into FMA instructions, which
# changes the last bits (the benchmark prints by how much)
FMA = "-O3 -march=native -ffp-contract=fast"
LEVELS = ("-O1", "-O2", "-O3", "-O3 -funroll-loops", "-O3 -march=native", FMA)
FAST = ("-O3 -funroll-loops", "-O3 -march=native", FMA, "-O3")  # for the laws; -O3 (the default) last


# ---------------------------------------------------------------------------- timing


def variants(out: Path, fn: ca.Function, args, workdir: Path) -> tuple[dict, codegen.BuildResult]:
    """us per call of the generated `out` at each of FAST (the default -O3 last, so that the build
    left in `out` is the default one), and that default build."""
    us = {}
    for opt in FAST:
        b = codegen.build(out, opt=opt)
        us[opt] = run_bench(b, fn, args, workdir)
    return us, b


def _largest_difference(out_file: Path, expected: list) -> float:
    """The largest difference between the outputs a bench run wrote (generate_in format, every
    output's entries in turn) and the Python ones, each relative to its output's largest magnitude."""
    flat, worst, start = np.loadtxt(out_file), 0.0, 0
    for e in expected:
        got, start = flat[start : start + e.size], start + e.size
        scale = np.max(np.abs(e)) if e.size else 0.0
        if scale > 0:
            worst = max(worst, float(np.max(np.abs(got - e)) / scale))
    return worst


def run_bench(result: codegen.BuildResult, fn: ca.Function, args, workdir: Path, runs: int = 3) -> float:
    """Microseconds per call reported by the generated bench program: the best of `runs` runs
    (each the best of its own five batches), so that a busy neighbour on a shared machine for a
    few seconds does not set the figure."""
    fn.generate_in(str(workdir / "in.txt"), [ca.DM(a) for a in args])
    times = []
    for _ in range(runs):
        proc = subprocess.run(
            [str(result.bench), str(workdir / "in.txt"), str(workdir / "out.txt")],
            check=True,
            capture_output=True,
            text=True,
        )
        times.append(float(re.search(r"us_per_call ([0-9.eE+-]+)", proc.stdout).group(1)))
    return min(times)


# ---------------------------------------------------------------------------- naive (equ-disU)


class NaiveDense:
    """(equ-disU) as written: w_M U_j = sum_m sum_l a_m gamma_{j,m,l} phi_{m,l}
    + Dh sum_k sum_l a'_k gamma'_{j,k,l} vartheta_{k,l}, with the 3-index kernel arrays rebuilt
    from the kernel series for every Dh.  vartheta at tau = 1 is w_M U itself, so the k = K
    term is moved to the left and an N x N system is solved.  The weights a are the trapezoid
    rule (exact for the network kernels); a' is the trapezoid rule on the actuator grid, where
    the controller integrates p exactly against the piecewise-linear vartheta: the two differ
    by that quadrature error only (printed)."""

    def __init__(self, ctrl, name: str):
        law = ctrl.laws[name]
        self.law, self.K, self.N, self.M = law, ctrl.K, law.N, law.M
        ser = law.series
        part = (
            (lambda x: np.asarray(x, dtype=complex)) if ser.complex_valued else np.real
        )  # real where it suffices
        self.sigma = part(ser.sigma)
        self.gain = part(ser.gain)
        self.coef = part(ser.input_gain * ser.gain)
        self.mu = np.asarray(law.kernels.mu(angular_modes(law.N)), dtype=float)  # all N modes
        h = 1.0 / (self.M - 1)
        s = np.arange(1, self.M - 1) * h
        self.sines = np.sin(np.outer(ser.wavenumber, s))  # I x m
        self.tau = np.arange(self.K + 1) / self.K
        th = theta_grid(self.N)
        n = angular_modes(self.N)
        self.phase = np.exp(1j * n[None, None, :] * (th[:, None, None] - th[None, :, None]))  # j, l, n
        self.a = np.full(self.M - 2, h)
        d = 1.0 / self.K
        self.a_prime = np.full(self.K + 1, d)
        self.a_prime[[0, -1]] = d / 2
        self.w = law.weights
        self.ubar = law.formation

    def kernel_arrays(self, dhat: float, weights=None):
        """gamma_{j,m,l} = (1/N) sum_n gamma_n(1, s_m) e^{jn(th_j - th_l)}, gamma'_{j,k,l} likewise
        from p_n(1, tau_k) (or from given per-mode weights n x K+1, for the validation)."""
        rate = self.sigma[None, :] - self.mu[:, None]  # n x i
        g_n = 2.0 * (np.exp(dhat * rate) * self.gain) @ self.sines  # n x m: gamma_n(1, s_m)
        if weights is None:  # p_n(1, tau_k) = sum_i b_i kappa_i exp(Dh (sigma_i - mu_n)(1 - tau_k))
            p_n = np.einsum("i,nik->nk", self.coef, np.exp(dhat * rate[:, :, None] * (1 - self.tau)))
        else:
            p_n = weights
        gamma = np.tensordot(self.phase, g_n, axes=([2], [0])) / self.N  # j, l, m
        gamma_p = np.tensordot(self.phase, p_n, axes=([2], [0])) / self.N  # j, l, k
        return gamma, gamma_p

    def __call__(self, positions: np.ndarray, vt_modes: np.ndarray, dhat: float, weights=None) -> np.ndarray:
        """U at the leaders.  weights: the controller's exact product-integration weights per
        mode (n x K+1, dtau included); None: p_n at the nodes times the trapezoid weights a'."""
        gamma, gamma_p = self.kernel_arrays(dhat, weights)
        a_prime = self.a_prime if weights is None else np.ones(self.K + 1)
        phi = self.w[1:-1, None] * (positions[1:-1] - self.ubar[1:-1])  # m x l
        hist = from_angular_modes(vt_modes, axis=-1)  # K x N physical, tau_0 .. tau_{K-1}
        rhs = np.einsum("jlm,m,ml->j", gamma, self.a, phi)
        rhs = rhs + dhat * np.einsum("jlk,k,kl->j", gamma_p[:, :, :-1], a_prime[:-1], hist)
        lhs = np.eye(self.N) - dhat * a_prime[-1] * gamma_p[:, :, -1]
        return np.linalg.solve(lhs, rhs) / self.w[-1]


def _sx_operations(f: ca.Function) -> int:
    """Arithmetic operations of a straight-line SX Function (inputs, outputs and constants not
    counted), times n for a Map of one; 0 for other Functions."""
    if f.is_a("Map"):
        info = f.info()
        return int(info["n"]) * _sx_operations(info["f"])
    if not f.is_a("SXFunction"):
        return 0
    skip = (ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST)
    return sum(f.instruction_id(k) not in skip for k in range(f.n_instructions()))


def _floor_ops(c: dict) -> float:
    """Multiply-add equivalents of a census: the products' multiply-adds and half the straight-line
    SX operations (a multiply-add is one multiply and one add)."""
    return c["macs"] + 0.5 * c["sx_ops"]


def census(fn: ca.Function) -> dict:
    """Operation count of an MX Function: multiply-adds of every matrix product (nonzeros of the
    right factor times those of the matching columns of the left), grouped by shape; the
    arithmetic operations of the straight-line SX Functions it calls (FFTs, sine transforms,
    psi, the law's transforms); sub-Function calls; exponentials."""
    groups: dict = {}
    calls: dict = {}
    exps = 0
    sx_ops = 0
    for k in range(fn.n_instructions()):
        op = fn.instruction_id(k)
        if op == ca.OP_MTIMES:
            x = fn.instruction_MX(k)
            a, b = x.dep(1), x.dep(2)
            col = np.diff(np.asarray(a.sparsity().colind()))
            cost = int(col[np.asarray(b.sparsity().row(), dtype=int)].sum()) if b.nnz() else 0
            key = " @ ".join(f"{m.size1()}x{m.size2()}{'c' if m.is_constant() else ''}" for m in (a, b))
            n, c = groups.get(key, (0, 0))
            groups[key] = (n + 1, c + cost)
        elif op == ca.OP_CALL:
            f = fn.instruction_MX(k).which_function()
            calls[f.name()] = calls.get(f.name(), 0) + 1
            sx_ops += _sx_operations(f)
        elif op == ca.OP_EXP:
            exps += fn.instruction_MX(k).nnz()
    top = sorted(groups.items(), key=lambda kv: -kv[1][1])
    return {
        "macs": sum(c for _, c in groups.values()),
        "products": sum(n for n, _ in groups.values()),
        "top": [(k, n, c) for k, (n, c) in top[:4]],
        "calls": calls,
        "sx_ops": sx_ops,
        "exp": exps,
    }


def exact_weights(law, dhat: float) -> np.ndarray:
    """The controller's product-integration weights of vartheta(tau_k) per mode (N x K+1), read
    off its A, B arrays (fieldlaw.history_weights): for validating the dense evaluation."""
    arrays = kernel_arrays(law, dhat)

    def dense(x):
        return np.asarray(ca.DM(x.re)) + (1j * np.asarray(ca.DM(x.im)) if x.im is not None else 0.0)

    W = history_weights(dense(arrays["A"]), dense(arrays["B"]))
    if law.Nm < law.N:  # a real field computes modes 0..N/2; the weights depend on mu_n = mu_{-n}
        W = W[[k if k < law.Nm else law.N - k for k in range(law.N)]]
    return W


# ---------------------------------------------------------------------------- main


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, load average {load:.1f}"


def random_args(design, ctrl, rng, law=False):
    args = [np.asarray(a) for a in codegen.example_inputs(design, "network", "law" if law else "step")]
    M, N, K = design.grid.M, design.grid.N, ctrl.K
    scale = rng.uniform(0.0, 0.3)
    for i in range(3):
        args[i] = args[i] + scale * rng.standard_normal((M, N))
    amp = 10.0 ** rng.uniform(-2, 2)
    vu = ctrl.actuator_modes(amp * (rng.standard_normal((K, N)) + 1j * rng.standard_normal((K, N))))
    vz = ctrl.actuator_modes(amp * rng.standard_normal((K, N)))
    args[3:7] = [vu.real, vu.imag, vz.real, vz.imag]
    d = rng.uniform(design.delay.lower, design.delay.upper)
    args[7] = np.array([d, d])
    return args


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--design", default=str(ROOT / "designs" / "paper.toml"))
    ap.add_argument("--kernels", default="network", choices=["network", "continuum"])
    ap.add_argument("--errors", type=int, default=200, help="random inputs for the C-vs-Python check")
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    ap.add_argument(
        "--markdown",
        default=None,
        help="rewrite the section between <!-- bench:start --> and <!-- bench:end --> of this file",
    )
    opts = ap.parse_args(argv)

    design = load_design(opts.design)
    cc = codegen.find_compiler()
    ver = subprocess.run([*cc, "--version"], check=False, capture_output=True, text=True).stdout.splitlines()[
        0
    ]
    ctrl = codegen.functions.controller(design, opts.kernels)
    g = design.grid
    res: dict = {
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "machine": machine(),
        "compiler": ver,
        "casadi": ca.__version__,
        "design": design.name,
        "kernels": opts.kernels,
        "grid": f"{g.M} x {g.N}, K = {ctrl.K}",
    }
    print(f"{res['date']}  {res['machine']}\n{ver}; CasADi {ca.__version__}")
    print(f"design {design.name} ({res['grid']}), {opts.kernels} kernels\n")

    step_py = codegen.controller_function(design, opts.kernels)
    law_py = codegen.controller_function(design, opts.kernels, "law")
    res["census"] = {"step": census(step_py), "law": census(law_py)}
    args = [np.asarray(a) for a in codegen.example_inputs(design, opts.kernels)]

    with tempfile.TemporaryDirectory(prefix="bench-codegen-") as tmp:
        tmp = Path(tmp)
        gen = codegen.generate(design, tmp / "step", opts.kernels)
        res["c_bytes"], res["c_lines"] = gen.c_bytes, gen.c_lines
        res["sz_w"] = gen.work["sz_w"]
        c_text = (tmp / "step" / "controller_step.c").read_text()
        sizes = [int(n) for n in re.findall(r"static const casadi_real casadi_c\d+\[(\d+)\]", c_text)]
        side = max(g.M, g.N, ctrl.K + 1)
        res["largest_constant"] = {"entries": max(sizes), "bound": side * side, "gamma_jml": g.N * g.M * g.N}
        print(
            f"generated C: {gen.c_bytes / 1e6:.2f} MB, {gen.c_lines} lines, work {8 * gen.work['sz_w'] / 1e3:.0f} kB"
        )
        res["levels"] = {}
        expected = [np.asarray(o).ravel(order="F") for o in step_py.call([ca.DM(a) for a in args])]
        for opt in LEVELS:
            b = codegen.build(tmp / "step", opt=opt)
            us = run_bench(b, step_py, args, tmp)
            diff = _largest_difference(tmp / "out.txt", expected)
            res["levels"][opt] = {"compile_s": b.compile_seconds, "step_us": us, "vs_python": diff}
            print(f"  {opt}: compile {b.compile_seconds:6.2f} s, step {us:9.1f} us/call (bench), vs Python {diff:.2g}")
        step_c_us = res["levels"]["-O3"]["step_us"]
        b3 = codegen.build(tmp / "step", opt="-O3")  # the library loaded below: the default build
        step_c = codegen.load(tmp / "step")
        # the time is the same for every input: 7 Dh across [D_lo, D_hi] and 5 random inputs
        spread_rng = np.random.default_rng(7)
        dhs = np.geomspace(design.delay.lower, design.delay.upper, 7)
        at_dh = [run_bench(b3, step_py, [*args[:7], np.array([dh, dh]), args[8]], tmp) for dh in dhs]
        at_random = [run_bench(b3, step_py, random_args(design, ctrl, spread_rng), tmp) for _ in range(5)]
        res["spread"] = {"dhat": [float(v) for v in dhs], "us_dhat": at_dh, "us_random": at_random}
        print(
            f"  -O3 step at 7 Dh in [{dhs[0]:g}, {dhs[-1]:g}]: {min(at_dh):.1f}-{max(at_dh):.1f} us; "
            f"5 random inputs: {min(at_random):.1f}-{max(at_random):.1f} us"
        )

        lgen = codegen.generate(design, tmp / "law", opts.kernels, function="law")
        law_us, lb = variants(tmp / "law", law_py, args[:-1], tmp)
        law_c_us = law_us["-O3"]
        law_c = codegen.load(tmp / "law")
        res["law"] = {"c_bytes": lgen.c_bytes, "compile_s": lb.compile_seconds, "us": law_c_us, "variants": law_us}
        print(
            f"control law alone: {lgen.c_bytes / 1e6:.2f} MB, compile {lb.compile_seconds:.2f} s, {law_c_us:.1f} us/call"
        )
        fixed_py = codegen.controller_function(design, opts.kernels, "law_fixed")
        fgen = codegen.generate(design, tmp / "fixed", opts.kernels, function="law_fixed")
        fixed_variants, fb = variants(tmp / "fixed", fixed_py, args[:-2], tmp)
        fixed_us = fixed_variants["-O3"]
        res["law_fixed"] = {
            "c_bytes": fgen.c_bytes,
            "compile_s": fb.compile_seconds,
            "us": fixed_us,
            "variants": fixed_variants,
            "dhat": design.delay.initial_estimate,
        }
        res["census"]["law_fixed"] = census(fixed_py)
        print(
            f"control law, kernels fixed at Dh = {design.delay.initial_estimate:g}: {fgen.c_bytes / 1e6:.2f} MB, "
            f"compile {fb.compile_seconds:.2f} s, {fixed_us:.1f} us/call"
        )

        # ---- the law split in two: gains at Dh (off the critical path), the law from them
        gains_py = codegen.controller_function(design, opts.kernels, "gains")
        gains_args = [np.asarray(v) for v in gains_py.call([ca.DM(args[7])])]
        lg_py = codegen.controller_function(design, opts.kernels, "law_gains")
        for key, function, fargs in (
            ("gains", "gains", [args[7]]),
            ("law_gains", "law_gains", args[:-2] + gains_args),
        ):
            ggen = codegen.generate(design, tmp / key, opts.kernels, function=function)
            gv, gb = variants(tmp / key, codegen.controller_function(design, opts.kernels, function), fargs, tmp)
            res[key] = {"c_bytes": ggen.c_bytes, "compile_s": gb.compile_seconds, "us": gv["-O3"], "variants": gv}
        res["census"]["gains"], res["census"]["law_gains"] = census(gains_py), census(lg_py)
        gains_us, lg_us = res["gains"]["us"], res["law_gains"]["us"]
        print(
            f"gains at Dh (controller_gains): {res['gains']['c_bytes'] / 1e6:.2f} MB, {gains_us:.1f} us/call; "
            f"control law from them (control_law_gains): {res['law_gains']['c_bytes'] / 1e6:.2f} MB, {lg_us:.1f} us/call"
        )

        # ---- the floor: read every input once, with a gain of its own (benchmarks/read_floor.c)
        n_in = sum(fixed_py.nnz_in(i) for i in range(fixed_py.n_in()))
        exe = tmp / "read_floor"
        subprocess.run(
            [*cc, *codegen.STRICT_FLAGS, "-O3", str(ROOT / "benchmarks" / "read_floor.c"), "-o", str(exe)],
            check=True,
            capture_output=True,
        )
        out = subprocess.run([str(exe), str(n_in)], check=True, capture_output=True, text=True).stdout
        res["floor"] = {"entries": n_in, "us": float(re.search(r"us_per_pass ([0-9.eE+-]+)", out).group(1))}
        print(f"floor: {n_in} input entries read once, one multiply-add each: {res['floor']['us']:.2f} us")

        # ---- the arithmetic floor: the best multiply-add rate of a product (benchmarks/mac_floor.c)
        res["mac_floor"] = {}
        for opt in ("-O3", "-O3 -march=native", FMA):
            exe = tmp / "mac_floor"
            subprocess.run(
                [*cc, *codegen.STRICT_FLAGS, *opt.split(), str(ROOT / "benchmarks" / "mac_floor.c"), "-o", str(exe)],
                check=True,
                capture_output=True,
            )
            runs = [subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout for _ in range(3)]
            ns = min(float(re.search(r"ns_per_mac ([0-9.eE+-]+)", o).group(1)) for o in runs)
            res["mac_floor"][opt] = {
                "ns_per_mac": ns,
                **{f"{w}_us": res["census"][w]["macs"] * ns * 1e-3 for w in ("step", "law", "law_fixed")},
                # every operation of the plain graph at that rate: the products' multiply-adds plus
                # the straight-line SX operations, each at least half a multiply-add (one multiply
                # or one add); divisions, exponentials and copies not counted
                **{f"{w}_all_us": _floor_ops(res["census"][w]) * ns * 1e-3 for w in ("step", "law")},
            }
            f = res["mac_floor"][opt]
            print(
                f"arithmetic floor {opt}: {ns:.3f} ns per multiply-add; the products alone need "
                f"step {f['step_us']:.0f} us, law {f['law_us']:.1f} us; with the straight-line SX "
                f"step {f['step_all_us']:.0f} us, law {f['law_all_us']:.1f} us"
            )

        # ---- called from Python
        dm_args = [ca.DM(a) for a in args]
        t = {
            "C step, bench": step_c_us * 1e-6,
            "C law, bench": law_c_us * 1e-6,
            "C law with fixed kernels, bench": fixed_us * 1e-6,
            "C law from gains, bench": lg_us * 1e-6,
            "C gains at Dh, bench": gains_us * 1e-6,
            "C step, Python buffer()": best_time(Bound(step_c, args)),
            "C step, Python plain call": best_time(lambda: step_c(*args)),
            "C step, Python call with DM": best_time(lambda: step_c(*dm_args)),
            "MX step, Python buffer()": best_time(Bound(step_py, args), min_batch=0.2, batches=3),
            "MX step, Python plain call": best_time(lambda: step_py(*args), min_batch=0.2, batches=3),
            "MX law, Python buffer()": best_time(Bound(law_py, args[:-1]), min_batch=0.2, batches=3),
            "C law, Python buffer()": best_time(Bound(law_c, args[:-1])),
        }

        # ---- naive dense (equ-disU), both fields, new Dh every call
        naive = {f: NaiveDense(ctrl, f) for f in ("u", "z")}
        pos = {"u": args[0] + 1j * args[1], "z": args[2]}
        vt = {"u": args[3] + 1j * args[4], "z": args[5] + 1j * args[6]}
        counter = [0]

        def naive_step():
            counter[0] += 1
            dh = float(np.ravel(args[7])[0]) * (1 + 1e-9 * counter[0])
            return {f: naive[f](pos[f], vt[f], dh) for f in ("u", "z")}

        t["naive dense (equ-disU), numpy"] = best_time(naive_step, min_batch=0.3, batches=5)
        exact = [np.asarray(r).ravel() for r in law_py(*args[:-1])]
        exact = {"u": exact[0] + 1j * exact[1], "z": exact[2]}
        dh0 = float(np.ravel(args[7])[0])

        def rel(a, b):
            return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))

        res["naive_vs_exact"] = {f: rel(naive[f](pos[f], vt[f], dh0), exact[f]) for f in ("u", "z")}
        res["dense_exact_weights_vs_exact"] = {
            f: rel(naive[f](pos[f], vt[f], dh0, exact_weights(ctrl.laws[f], dh0)), exact[f])
            for f in ("u", "z")
        }

        # ---- C vs Python on random inputs
        rng = np.random.default_rng(2024)
        worst = 0.0
        bc, bp = Bound(step_c, args), Bound(step_py, args)
        for _ in range(opts.errors):
            a = random_args(design, ctrl, rng)
            for b_ in (bc, bp):
                for dst, src in zip(b_.ins, a):
                    dst[:] = np.asarray(src, dtype=float).ravel(order="F")
            oc, op = [o.copy() for o in bc()], [o.copy() for o in bp()]
            for x, y in zip(oc, op):
                fin = np.isfinite(y)
                assert np.array_equal(fin, np.isfinite(x))
                if fin.any() and np.max(np.abs(y[fin])) > 0:
                    worst = max(worst, float(np.max(np.abs(x[fin] - y[fin])) / np.max(np.abs(y[fin]))))
        res["max_rel_error"] = worst
        res["error_inputs"] = opts.errors

    res["us"] = {k: v * 1e6 for k, v in t.items()}
    print("\nmicroseconds per call")
    base = t["C step, bench"]
    for k, v in t.items():
        print(f"  {k:34s} {v * 1e6:12.1f} us   {v / base:9.2f} x C step")
    nv_t = t["naive dense (equ-disU), numpy"]
    ratios = {
        "naive / C step": nv_t / t["C step, bench"],
        "naive / C law": nv_t / t["C law, bench"],
        "naive / C law with fixed kernels": nv_t / t["C law with fixed kernels, bench"],
        "naive / C law from gains": nv_t / t["C law from gains, bench"],
        "naive / (C gains + C law from gains)": nv_t / (t["C gains at Dh, bench"] + t["C law from gains, bench"]),
        "MX buffer / C step": t["MX step, Python buffer()"] / t["C step, bench"],
        "MX plain / C step": t["MX step, Python plain call"] / t["C step, bench"],
    }
    res["ratios"] = ratios
    print("\nratios")
    for k, v in ratios.items():
        print(f"  {k:34s} {v:9.1f}")
    ne, de = res["naive_vs_exact"], res["dense_exact_weights_vs_exact"]
    print(
        f"\nnaive (node values of p x trapezoid) vs the exact law: max relative difference u {ne['u']:.2g}, "
        f"z {ne['z']:.2g}\n  the same dense evaluation with the controller's product-integration weights: "
        f"u {de['u']:.2g}, z {de['z']:.2g} (so the difference is the quadrature of the steep p_n(1, tau))"
    )
    print(f"C vs Python, {opts.errors} random inputs: max relative error {worst:.3g}")
    met = {
        f"control law <= {TARGETS['law_us']:g} us": law_c_us <= TARGETS["law_us"],
        f"control law, fixed kernels <= {TARGETS['law_us']:g} us": fixed_us <= TARGETS["law_us"],
        f"control law from gains <= {TARGETS['law_us']:g} us": lg_us <= TARGETS["law_us"],
        f"full step <= {TARGETS['step_us']:g} us": step_c_us <= TARGETS["step_us"],
        f">= {TARGETS['naive_ratio']:g}x faster than naive (C law)": ratios["naive / C law"]
        >= TARGETS["naive_ratio"],
        f">= {TARGETS['naive_ratio']:g}x faster than naive (C step)": ratios["naive / C step"]
        >= TARGETS["naive_ratio"],
    }
    res["targets"] = met
    for which, us_c in (
        ("step", step_c_us),
        ("law", law_c_us),
        ("law_fixed", fixed_us),
        ("gains", gains_us),
        ("law_gains", lg_us),
    ):
        c = res["census"][which]
        c["gmac_per_s"] = c["macs"] / (us_c * 1e-6) / 1e9
        top = ", ".join(f"{k} x{n}: {m / 1e3:.0f} k" for k, n, m in c["top"])
        print(
            f"{which}: {c['macs'] / 1e6:.2f} M multiply-adds in {c['products']} products ({top}); "
            f"{c['gmac_per_s']:.2f} G/s at the measured C time; {c['sx_ops'] / 1e6:.2f} M operations "
            f"of straight-line SX; calls {c['calls']}; {c['exp']} exp"
        )
    print("\ntargets")
    for k, v in met.items():
        print(f"  {k:40s} {'met' if v else 'MISSED'}")
    if opts.json:
        Path(opts.json).write_text(json.dumps(res, indent=2))
    if opts.markdown:
        update_markdown(Path(opts.markdown), markdown(res))
    return res


def markdown(res: dict) -> str:
    """The numbers of one run as Markdown tables (docs/codegen.md includes them verbatim)."""
    us, lv, law, ratios = res["us"], res["levels"], res["law"], res["ratios"]
    levels = LEVELS
    compile_cells = " | ".join(f"{lv[o]['compile_s']:.2f} s" for o in levels)
    step_cells = " | ".join(f"{lv[o]['step_us']:.1f}" for o in levels)
    step_us = lv["-O3"]["step_us"]
    sp = res["spread"]
    ne, de = res["naive_vs_exact"], res["dense_exact_weights_vs_exact"]
    lines = [
        f"Measured {res['date']} on {res['machine']}; {res['compiler']}; CasADi {res['casadi']}.",
        f"Design `{res['design']}` ({res['grid']}), {res['kernels']} kernels; "
        + "`python benchmarks/bench_codegen.py --markdown docs/codegen.md`; every `bench` figure is the "
        + "best of three runs, each the best of five calibrated batches.",
        "",
        "| generated | C size | lines | work (`sz_w`) | compile " + " | ".join(levels) + " |",
        "|---|---|---|---|" + "---|" * len(levels),
        f"| `controller_step` | {res['c_bytes'] / 1e6:.2f} MB | {res['c_lines']} | {8 * res['sz_w'] / 1e3:.0f} kB"
        + f" | {compile_cells} |",
        *[
            f"| `{name}` | {r['c_bytes'] / 1e6:.2f} MB | | | | | {r['compile_s']:.2f} s |" + " |" * (len(levels) - 3)
            for name, r in (
                ("control_law", law),
                ("control_law_fixed", res["law_fixed"]),
                ("controller_gains", res["gains"]),
                ("control_law_gains", res["law_gains"]),
            )
        ],
        "",
        f"Largest constant array in the C: {res['largest_constant']['entries']} entries "
        + f"(max(M, N, K+1)^2 = {res['largest_constant']['bound']}; one gamma_(j,m,l) array of (equ-disU) "
        + f"would have {res['largest_constant']['gamma_jml']}).",
        "",
        "| compiled C (`bench`), us per call | " + " | ".join(levels) + " |",
        "|---|" + "---|" * len(levels),
        f"| full step | {step_cells} |",
        f"| full step, -O3, at 7 Dh log-spaced over [{sp['dhat'][0]:g}, {sp['dhat'][-1]:g}] "
        + f"| | | {min(sp['us_dhat']):.1f}-{max(sp['us_dhat']):.1f} |" + " |" * (len(levels) - 3),
        "| full step, -O3, on 5 random valid inputs (positions perturbed by up to 0.3 rms, histories of "
        + "amplitude 1e-2..1e2, Dh uniform in its interval) "
        + f"| | | {min(sp['us_random']):.1f}-{max(sp['us_random']):.1f} |" + " |" * (len(levels) - 3),
        "| full step: largest difference from Python on the example inputs (of each output's largest "
        + "magnitude) | " + " | ".join(f"{lv[o]['vs_python']:.2g}" for o in levels) + " |",
        f"| control law alone | | | {_cells(law['variants'])} |",
        f"| control law, kernels fixed at Dh = {res['law_fixed']['dhat']:g} | | | "
        + f"{_cells(res['law_fixed']['variants'])} |",
        f"| control law from gains (`control_law_gains`) | | | {_cells(res['law_gains']['variants'])} |",
        f"| gains at Dh (`controller_gains`) | | | {_cells(res['gains']['variants'])} |",
        "",
        "| variant | us per call | / C step |",
        "|---|---|---|",
    ]
    base = us["C step, bench"]
    lines += [f"| {k} | {v:.1f} | {v / base:.2f} |" for k, v in us.items()]
    lines += ["", "| ratio | value |", "|---|---|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in ratios.items()]
    lines += [
        "",
        "| graph | multiply-adds in products | largest products (shape x count: multiply-adds) "
        + "| rate at the C time | operations of straight-line SX | sub-Function calls |",
        "|---|---|---|---|---|---|",
    ]
    for which in ("step", "law", "gains", "law_gains", "law_fixed"):
        c = res["census"][which]
        if which in ("law_fixed", "law_gains"):
            which += " (the plain CasADi graph; its C has C loops and straight-line FFTs instead)"
        elif which == "gains":
            which += " (the plain graph; in its C the kernel arrays and gains are two C loops)"
        elif which in ("step", "law"):
            which += " (the plain graph; in its C the kernel arrays and gains, the law's sums and the maps are C loops)"
        top = "; ".join(f"`{k}` x{n}: {m / 1e3:.0f} k" for k, n, m in c["top"])
        calls = ", ".join(f"`{k}` x{v}" for k, v in c["calls"].items())
        lines.append(
            f"| {which} | {c['macs'] / 1e6:.2f} M in {c['products']} | {top} | "
            f"{c['gmac_per_s']:.2f} G/s | {c['sx_ops'] / 1e6:.2f} M | {calls} |"
        )
    lines += [
        "",
        "| target (issue 5) | measured | |",
        "|---|---|---|",
        f"| control law <= {TARGETS['law_us']:g} us | {law['us']:.1f} us | {_met(law['us'] <= TARGETS['law_us'])} |",
        f"| control law with fixed kernels (known delay) <= {TARGETS['law_us']:g} us | "
        + f"{res['law_fixed']['us']:.1f} us | {_met(res['law_fixed']['us'] <= TARGETS['law_us'])} |",
        f"| control law from gains (adaptive; `controller_gains` at {res['gains']['us']:.1f} us per new Dh "
        + f"off the critical path) <= {TARGETS['law_us']:g} us | {res['law_gains']['us']:.1f} us "
        + f"| {_met(res['law_gains']['us'] <= TARGETS['law_us'])} |",
        f"| (floor: the law's {res['floor']['entries']} input entries read once, one multiply-add each, "
        + "`benchmarks/read_floor.c`, -O3) "
        + f"| {res['floor']['us']:.1f} us | |",
        f"| full step <= {TARGETS['step_us']:g} us | {step_us:.1f} us | {_met(step_us <= TARGETS['step_us'])} |",
        *[
            f"| (arithmetic floor {opt}: {f['ns_per_mac']:.3f} ns per multiply-add, `benchmarks/mac_floor.c`; "
            + f"the products alone: step {res['census']['step']['macs'] / 1e6:.2f} M -> {f['step_us']:.0f} us, "
            + f"law {res['census']['law']['macs'] / 1e6:.3f} M -> {f['law_us']:.1f} us; with the "
            + "straight-line SX operations at half a multiply-add each: step "
            + f"{_floor_ops(res['census']['step']) / 1e6:.2f} M -> {f['step_all_us']:.0f} us, law "
            + f"{_floor_ops(res['census']['law']) / 1e6:.3f} M -> {f['law_all_us']:.1f} us) | | |"
            for opt, f in res["mac_floor"].items()
        ],
        f"| >= {TARGETS['naive_ratio']:g}x faster than naive dense: C law (like for like: both compute U) "
        + f"| {ratios['naive / C law']:.1f}x | {_met(ratios['naive / C law'] >= TARGETS['naive_ratio'])} |",
        f"| >= {TARGETS['naive_ratio']:g}x faster than naive dense: C full step (U and the update law) "
        + f"| {ratios['naive / C step']:.1f}x | {_met(ratios['naive / C step'] >= TARGETS['naive_ratio'])} |",
        "",
        f"C vs Python on {res['error_inputs']} random inputs: max relative error {res['max_rel_error']:.3g}.  "
        + "Naive (equ-disU) (node values of p_n(1, tau) with trapezoid weights) vs the exact law: "
        + f"u {ne['u']:.2g}, z {ne['z']:.2g}; the same dense evaluation with the controller's "
        + f"product-integration weights: u {de['u']:.2g}, z {de['z']:.2g}.",
    ]
    return "\n".join(lines) + "\n"


def _cells(us: dict) -> str:
    """The cells of the levels from -O3 on (the laws are not built at -O1, -O2)."""
    return " | ".join(f"{us[o]:.1f}" for o in LEVELS[LEVELS.index("-O3") :])


def _met(ok: bool) -> str:
    return "met" if ok else "**missed**"


def update_markdown(path: Path, block: str) -> None:
    """Replace the text between the bench markers (written atomically)."""
    text = path.read_text(encoding="utf-8")
    start, end = "<!-- bench:start -->\n", "<!-- bench:end -->"
    i, j = text.index(start) + len(start), text.index(end)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text[:i] + block + text[j:], encoding="utf-8")
    os.replace(tmp, path)


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
