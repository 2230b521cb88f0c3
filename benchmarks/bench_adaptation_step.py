"""Cost of measuring the Lyapunov functional in the controller step: the compiled step of the
normalised law (V per field, functional "L2" and "H2") against the printed law's step (the
baseline, measured in the same process), called from Python through pre-bound buffers.

    python benchmarks/bench_adaptation_step.py [designs/lam12-delay05.toml]

Prints microseconds per call (best of five batches) and the ratio to the printed law's step.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
from timing import best_time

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
        times[name] = best_time(lambda step=step: step(pos_u, pos_z, vt, vt, dhat, ts))
    for name, t in times.items():
        print(f"{name:15s} {t * 1e6:8.1f} us per call   x{t / times['paper']:.2f} the printed law's step")


if __name__ == "__main__":
    main()
