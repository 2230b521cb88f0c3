"""Wall time of `formation roa` (the empirical region of attraction, toolkit.sim.roa) on a
51 x 50 design, against the runs it is made of, measured in the same process.

    python benchmarks/bench_roa_empirical.py [designs/lam12-delay05.toml] [--workers N] [--delays N]

Baseline, in the same process: one serial run of the design (normalised law, its own start and
t_end, the compiled step already built): seconds per sample.  Then `empirical_roa` with both laws
and the default delays: its wall time (the compile of the step, if the cache is cold, is printed
apart: it is done once per design, before the pool), its runs and samples, its seconds per
sample (wall x workers / samples), the ratio of that to the serial baseline (the pool's
overhead, and the machine's load), and the ratio of the search's wall to the sum of its runs'
walls (the parallel speed-up).  The machine's load average is printed beside: the machine is
shared, and the per-sample cost moves with it.  Target (issue 16): <= 60 s.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from toolkit.model.loader import load_design
from toolkit.sim.loop import simulate
from toolkit.sim.options import SimulationOptions
from toolkit.sim.roa import empirical_roa
from toolkit.sim.stepper import step_function

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("design", nargs="?", default=str(ROOT / "designs" / "lam12-delay05.toml"))
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--delays", type=int, default=3)
    args = ap.parse_args()
    design = load_design(args.design)

    t0 = time.perf_counter()
    step_function(design, "network")
    t_compile = time.perf_counter() - t0
    c0 = time.process_time()
    base = simulate(design, SimulationOptions(law="normalized", output_interval=design.simulation.t_end))
    base_cpu = time.process_time() - c0
    per_sample = base.loop_time_s / base.t.size
    print(f"design {design.name}: {design.grid.M} x {design.grid.N}, K = {design.grid.actuator_nodes - 1}; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"compiled step: {t_compile:.1f} s (0 when cached)")
    print(f"baseline, one serial run: {base.t.size} samples in {base.loop_time_s:.2f} s = {per_sample * 1e3:.2f} ms per sample "
          f"(CPU {base_cpu / base.t.size * 1e3:.2f} ms per sample)")

    t0 = time.perf_counter()
    report = empirical_roa(design, delays=args.delays, workers=args.workers).to_dict()
    wall = time.perf_counter() - t0
    runs = [r for e in report["empirical"].values() for r in e["runs"]]
    samples = sum(r["samples"] for r in runs)
    busy = sum(r["wall_s"] for r in runs)
    cpu = sum(r["cpu_s"] for r in runs)
    workers = report["settings"]["workers"]
    print(f"formation roa: {len(runs)} runs (+ {len(report['delays'])} known-delay checks), {samples} samples, "
          f"wall {wall:.1f} s on {workers} processes   target <= 60 s")
    print(f"  per sample {wall * workers / samples * 1e3:.2f} ms (x{wall * workers / samples / per_sample:.2f} the serial "
          f"baseline); sum of the runs' walls {busy:.1f} s, parallel speed-up x{busy / wall:.2f}")
    print(f"  CPU time of the runs {cpu:.1f} s: on {workers} idle cores that is {cpu / workers:.1f} s of wall "
          f"(the pool's parent and the known-delay checks aside)")
    for law, e in report["empirical"].items():
        print(f"  {law}: radius {e['radius']:.4g}{' (capped)' if e['capped'] else ''} at D = {e['delay']}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
