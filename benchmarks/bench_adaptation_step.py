"""Cost of measuring the Lyapunov functional in the controller step: the compiled step of the
normalised law (V per field, functional "L2" and "H2") against the printed law's step (the
baseline, measured in the same process), called from Python through pre-bound buffers.

    python benchmarks/bench_adaptation_step.py [designs/lam12-delay05.toml]

Prints microseconds per call, wall (best of seven batches of about 0.3 s) and CPU time of this
process (best batch: the machine is shared, and the CPU time moves less with the other jobs),
and the ratio to the printed law's step.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from toolkit.codegen.library import compiled_controller
from toolkit.model.loader import load_design
from toolkit.sim.stepper import BoundStep

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("design", nargs="?", default=str(ROOT / "designs" / "lam12-delay05.toml"))
    args = ap.parse_args()
    base = load_design(args.design)
    g = base.grid
    K = g.actuator_nodes - 1
    rng = np.random.default_rng(0)
    pos_u = rng.standard_normal((g.M, g.N)) + 1j * rng.standard_normal((g.M, g.N))
    pos_z = rng.standard_normal((g.M, g.N))
    vt = np.fft.fft(rng.standard_normal((K, g.N)), axis=1) / g.N
    dhat = np.full(2, base.delay.initial_estimate)
    ts = base.simulation.sample_time
    variants = {"paper": {"law": "paper"}, "normalized L2": {"law": "normalized"},
                "normalized H2": {"law": "normalized", "functional": "H2"}}
    times = {}
    for name, changes in variants.items():
        d = base.replace(adaptation=dataclasses.replace(base.adaptation, **changes))
        step = BoundStep(compiled_controller(d), g.M, g.N, K)
        times[name] = _best(lambda step=step: step(pos_u, pos_z, vt, vt, dhat, ts))
    print(f"{base.name}: {g.M} x {g.N}, K = {K}; load average {os.getloadavg()[0]:.2f}")
    for name, (wall, cpu) in times.items():
        print(f"{name:15s} wall {wall * 1e6:8.1f} us, cpu {cpu * 1e6:8.1f} us per call   "
              f"x{wall / times['paper'][0]:.2f} (wall), x{cpu / times['paper'][1]:.2f} (cpu) the printed law's step")


def _best(fn, batch: float = 0.3, batches: int = 7) -> tuple[float, float]:
    """(wall, cpu) seconds per call: the best of `batches` batches of about `batch` seconds."""
    fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < batch:
        fn()
        n += 1
    best = (float("inf"), float("inf"))
    for _ in range(batches):
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n):
            fn()
        w, c = (time.perf_counter() - w0) / n, (time.process_time() - c0) / n
        best = (min(best[0], w), min(best[1], c))
    return best


if __name__ == "__main__":
    main()
