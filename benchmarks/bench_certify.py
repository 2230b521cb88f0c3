"""Benchmark of `formation certify` (issue targets, ratios measured in one run):

* one 51 x 50 design's full certificate (target <= 30 s on this 2-core machine), and --quick;
* an 8-design sweep on 2 workers against 1 (target: >= 1.7x faster);
* the same sweep on a Dask LocalCluster against the process pool (target: within 10 %).

    python benchmarks/bench_certify.py [--design designs/lam12-narrow.toml] [--skip-dask]

The compiled controllers are built once before the timings (the cache is part of the setup, not
of the certificate: a batch compiles a design's C once and reuses it).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from toolkit.certify import CertifySettings, Engine, load_sweep, run_batch
from toolkit.model.loader import load_design
from toolkit.sim.stepper import step_function


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--design", default=str(ROOT / "designs" / "lam12-narrow.toml"))
    ap.add_argument("--skip-dask", action="store_true")
    args = ap.parse_args()
    design = load_design(args.design)
    step_function(design, "network")  # compile (or load) once, outside the timings
    tmp = Path(tempfile.mkdtemp(prefix="bench-certify-"))
    try:
        # as a user runs it: the command in a fresh process (imports, kernels and caches included;
        # the compiled C is in the cache already), one design, full and --quick
        print(f"design {design.name} ({design.grid.M} x {design.grid.N})")
        times = {}
        for label, extra in (("full", ["--workers", "1"]), ("--quick", ["--workers", "1", "--quick"])):
            out = tmp / label.replace(" ", "").replace(",", "-")
            cmd = [sys.executable, "-m", "toolkit.cli", "certify", args.design, "--out", str(out), "--quiet", *extra]
            proc, times[label] = _timed(lambda cmd=cmd: subprocess.run(cmd, capture_output=True, text=True, check=False))
            cert = json.loads(next(out.glob("*/certificate.json")).read_text())
            print(f"  {label:22s} {times[label]:6.1f} s  (target <= 30 s; exit {proc.returncode}, {cert['verdict']})  stages: "
                  + ", ".join(f"{k} {v:.1f}" for k, v in cert["stages"].items()))
        print(f"  ratio full/quick = {times['full'] / times['--quick']:.2f}")

        sweep_file = tmp / "sweep.toml"
        sweep_file.write_text(
            f'name = "bench"\nbase = "{Path(args.design).resolve()}"\n[axes]\n'
            '"delay.initial_estimate" = { start = 0.45, stop = 0.75, num = 4 }\n"adaptation.rho" = [0.05, 0.1]\n'
        )
        sweep = load_sweep(sweep_file)
        members = list(sweep.members)
        for m in members:
            step_function(m.design, "network")
        settings = CertifySettings(quick=True)
        _, t1 = _timed(lambda: run_batch(members, tmp / "w1", settings, Engine("process-pool", workers=1)))
        _, t2 = _timed(lambda: run_batch(members, tmp / "w2", settings, Engine("process-pool", workers=2)))
        print(f"  8-design sweep, --quick: 1 worker {t1:.1f} s, 2 workers {t2:.1f} s: speed-up {t1 / t2:.2f}x "
              "(target >= 1.7x)")
        if not args.skip_dask:
            import distributed

            with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                          dashboard_address=None) as cluster:
                _, td = _timed(lambda: run_batch(members, tmp / "dask", settings,
                                                 Engine("dask", address=cluster.scheduler_address)))
            print(f"  the same on a Dask LocalCluster (2 workers): {td:.1f} s, ratio dask/pool = {td / t2:.2f} "
                  "(target within 10 %)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
