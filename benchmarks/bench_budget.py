"""The resource budgets against what the commands really use (docs/reliability.md).

    python benchmarks/bench_budget.py [--quick] [--json out.json]

Every case runs a real `formation` command in a process of its own and measures its peak resident
memory (ru_maxrss of the process and, for the C compiler or roa's workers, of its children: the
largest child, not their sum) and its wall time; the budget (toolkit.budget.command_budget) is
computed beforehand in this process.  It prints, per
case, the estimated and measured peak and time and their ratios (estimate / measured: above 1 the
estimate is conservative; the measured peak is the sum of the process's and the compiler's, which
do not coincide, so the true ratio is higher).  The cases: the shipped designs at 51 x 50 for
check, simulate (the full default run with its companion) and codegen, and larger grids
(101 x 100, 401 x 20, 201 x 50) where the design-dependent arrays dominate the interpreter's
130 MB; robustness (the point, a 7 x 7 map with its figures, and a delay line of 500 taps), export
(51 x 50 and 101 x 50) and roa (13 x 10 on two workers, and lam12-delay05 at 51 x 50).  Run it with an empty $FORMATION_CACHE to measure the compiles a first simulation needs
(the budget counts them only when the controller is not cached); `--case TEXT` runs the cases
whose label contains TEXT.  Times are estimated for an unloaded machine; the load average is printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# one BLAS thread, as in bench_simulate.py: on a shared 2-core machine two OpenBLAS threads made a
# 101 x 101 expm 90 times slower (0.20 s against 2.3 ms, measured at load average 5)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _child(args: list[str]) -> None:
    """Run `formation ARGS` here and print the peaks and the wall time as JSON."""
    from toolkit.cli import main

    t0 = time.perf_counter()
    code = 0
    try:
        main(args, standalone_mode=False)
    except SystemExit as exc:
        code = exc.code or 0
    wall = time.perf_counter() - t0
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024.0
    print(json.dumps({"code": code, "self": own, "children": kids, "wall": wall}))


def _variant(name: str, grid: dict, tmp: Path, t_end: float | None = None) -> Path:
    text = (ROOT / "designs" / f"{name}.toml").read_text()
    for key, value in grid.items():
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.MULTILINE)
        if not n:  # an optional key the file leaves out: add it to its table
            text = text.replace("[grid]\n", f"[grid]\n{key} = {value}\n")
    if t_end is not None:
        text = re.sub(r"^t_end = .*$", f"t_end = {t_end}", text, flags=re.MULTILINE)
    p = tmp / f"{name}-{'-'.join(f'{k}{v}' for k, v in grid.items())}.toml"
    p.write_text(text)
    return p


def _cases(tmp: Path, quick: bool) -> list[tuple[str, list[str], dict]]:
    cases = []
    for name in ("lam10-delay2", "complex-spiral"):
        path = str(ROOT / "designs" / f"{name}.toml")
        cases.append((f"{name} check", ["check", path], {}))
        cases.append((f"{name} simulate", ["simulate", path, "--out", str(tmp / f"{name}-run"), "--quiet"], {}))
        if quick:
            break
    big = str(_variant("lam10-delay2", {"M": 101, "N": 100, "actuator_nodes": 51}, tmp, t_end=4.0))
    cases.append(("101x100 simulate (4 s)", ["simulate", big, "--out", str(tmp / "big-run"), "--quiet", "--no-figures"],
                  {"compare": True, "figures": False}))
    tall = str(_variant("lam10-delay2", {"M": 401, "N": 20, "actuator_nodes": 51}, tmp))
    cases.append(("401x20 check", ["check", tall], {}))
    for name in ("lam10-delay2",) + (() if quick else ("complex-spiral",)):  # complex kernels: gcc differs
        cases.append((f"{name} codegen", ["codegen", str(ROOT / "designs" / f"{name}.toml"), "--out",
                                         str(tmp / f"c-{name}"), "--force"], {}))
    if not quick:
        cases.append(("201x50 codegen", ["codegen", str(_variant("lam10-delay2", {"M": 201, "actuator_nodes": 51}, tmp)), "--out",
                                         str(tmp / "c2"), "--force"], {}))
    lam12 = str(ROOT / "designs" / "lam12-delay05.toml")
    cases.append(("lam12-delay05 robustness", ["robustness", lam12, "--json"], {}))
    cases.append(("lam12-delay05 robustness map 7", ["robustness", lam12, "--map", "--points", "7", "--out",
                                                     str(tmp / "rob")], {"with_map": True, "points": 7, "figures": True}))
    fine = str(_variant("lam10-delay2", {"sample_time": 0.004}, tmp))
    cases.append(("lam10-delay2 robustness L500", ["robustness", fine, "--json"], {}))
    cases.append(("lam10-delay2 export agents", ["export", str(ROOT / "designs" / "lam10-delay2.toml"), "--out",
                                                  str(tmp / "exp"), "--coordinates", "agents"], {"coordinates": "agents"}))
    if not quick:
        cases.append(("101x50 export modes", ["export", str(_variant("lam10-delay2", {"M": 101, "actuator_nodes": 51}, tmp)),
                                              "--out", str(tmp / "exp2")], {"coordinates": "modes"}))
    small = str(_variant("lam12-delay05", {"M": 13, "N": 10, "actuator_nodes": 11, "sample_time": 0.05}, tmp))
    roa = ("paper", "normalized")
    cases.append(("13x10 roa (2 workers)", ["roa", small, "--quiet", "--json", "--delays", "1", "--t-end", "6",
                                             "--workers", "2"], {"laws": roa, "delays": 1, "workers": 2, "t_end": 6.0}))
    if not quick:
        cases.append(("lam12-delay05 roa (1 delay)", ["roa", lam12, "--quiet", "--json", "--delays", "1", "--workers",
                                                       "2"], {"laws": roa, "delays": 1, "workers": 2}))
    return cases


def _budget(args: list[str], settings: dict):
    from toolkit.budget import command_budget
    from toolkit.model.loader import load_design

    d = load_design(args[1])
    return command_budget(d, args[0], **settings)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer cases")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--case", default="", help="only the cases whose label contains this")
    ns = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        env = {**os.environ, "MPLBACKEND": "Agg"}
        for label, args, settings in _cases(tmp, ns.quick):
            if ns.case not in label:
                continue
            b = _budget(args, settings)
            proc = subprocess.run([sys.executable, __file__, "--child", *args], capture_output=True, text=True,
                                  env=env, check=False)
            m = json.loads(proc.stdout.strip().splitlines()[-1])
            used = m["self"] + m["children"]
            rows.append({"case": label, "estimate_bytes": b.peak, "measured_self": m["self"],
                         "measured_children": m["children"], "memory_ratio": b.peak / used,
                         "estimate_s": b.seconds, "measured_s": m["wall"], "time_ratio": b.seconds / m["wall"],
                         "exit": m["code"]})
            r = rows[-1]
            r["load"] = os.getloadavg()[0]
            print(f"{label:28s} memory est {r['estimate_bytes'] / 2**20:8.1f} MiB, measured {r['measured_self'] / 2**20:7.1f}"
                  f" + {r['measured_children'] / 2**20:6.1f} MiB (x{r['memory_ratio']:.2f}); time est {r['estimate_s']:7.1f} s,"
                  f" measured {r['measured_s']:7.1f} s (x{r['time_ratio']:.2f}, load {r['load']:.1f}); exit {r['exit']}", flush=True)
    ratios = [r["memory_ratio"] for r in rows]
    print(f"memory estimate / measured: {min(ratios):.2f} .. {max(ratios):.2f}")
    if ns.json:
        ns.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        _child(sys.argv[2:])
    else:
        main()
