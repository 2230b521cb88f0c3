"""Benchmark of `formation certify` (issue targets, ratios measured in one run):

* one 51 x 50 design's full certificate (target <= 30 s on this 2-core machine), and --quick;
* an 8-design sweep on 2 workers against 1 (target: >= 1.7x faster);
* the same sweep on a Dask LocalCluster against the process pool (target: within 10 %).

    python benchmarks/bench_certify.py [--design designs/lam10-delay2.toml] [--skip-dask]

The compiled controllers are built once before the timings (the cache is part of the setup, not
of the certificate: a batch compiles a design's C once and reuses it).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from toolkit.certify import CertifySettings, Engine, load_sweep, run_batch
from toolkit.certify.certificate import certify_design
from toolkit.model.loader import load_design
from toolkit.sim.stepper import step_function


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--design", default=str(ROOT / "designs" / "lam10-delay2.toml"))
    ap.add_argument("--skip-dask", action="store_true")
    args = ap.parse_args()
    design = load_design(args.design)
    step_function(design, "network")  # compile (or load) once, outside the timings
    tmp = Path(tempfile.mkdtemp(prefix="bench-certify-"))
    try:
        full, t_full = _timed(lambda: certify_design(design, tmp / "full", CertifySettings()))
        _, t_quick = _timed(lambda: certify_design(design, tmp / "quick", CertifySettings(quick=True)))
        print(f"design {design.name} ({design.grid.M} x {design.grid.N}): verdict {full.verdict}")
        print(f"  full certificate  {t_full:7.1f} s   (target <= 30 s)   stages: "
              + ", ".join(f"{s.name} {s.seconds:.1f}" for s in full.sections))
        print(f"  --quick           {t_quick:7.1f} s   ratio full/quick = {t_full / t_quick:.2f}")

        sweep_file = tmp / "sweep.toml"
        sweep_file.write_text(
            f'name = "bench"\nbase = "{Path(args.design).resolve()}"\n[axes]\n'
            '"delay.initial_estimate" = { start = 2.0, stop = 4.0, num = 4 }\n"adaptation.rho" = [0.05, 0.1]\n'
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
