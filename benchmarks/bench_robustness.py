"""Speed of the sampled-loop certificate (toolkit.analysis) against the dense eigen-solve.

    python benchmarks/bench_robustness.py [--design designs/lam12-delay05.toml] [--quick] [--json out.json]

* point: `sampled_loop_certificate` of the 51 x 50 design (both fields, every angular class) at
  Ts = D/K, D/(2K) and D/(10K), paper and safe; "cold" builds the laws and gains too, "warm"
  reuses them (a map's points).  Baseline in the same run: numpy's dense `eigvals` of the same
  closed loops (every distinct class, LagLoop.dense_closed, (m + L + 2)-sized), whose largest
  modulus is the same radius.  Limit of the issue: 2 s.
* map: the 21 x 21 `robustness_map` over (D, Dh) in [D_lo, D_hi]^2 at Ts = D_lo/K (every D
  admissible) and at Ts = 1 ms, paper and safe.  Baseline: the dense eigen-solve of a few of its
  points (the diagonal's ends and middle), timed here and scaled to the map's admissible points.
  Limit of the issue: 60 s.

OPENBLAS_NUM_THREADS=1 (set before numpy is imported): the many small BLAS calls of both methods
only spin a second thread on this 2-core machine (measured 2-10x slower with two threads).
`--quick` skips the dense baseline at D/(10K) (about a minute) and the 1 ms map.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from toolkit.analysis.certificate import sampled_loop_certificate
from toolkit.analysis.lagloop import LagLoop
from toolkit.analysis.loopmodel import CommandFilterModel, DesignLoops
from toolkit.analysis.robustness import robustness_map
from toolkit.analysis.timing import LoopTiming, admissible
from toolkit.model.loader import load_design

POINT_LIMIT, MAP_LIMIT = 2.0, 60.0


def dense_point(design, loops, D, dhat, Ts, impl) -> tuple[float, float, int]:
    """(seconds, radius, loops solved) of the dense eigen-solve of every distinct class."""
    timing = LoopTiming(D, Ts, loops.K)
    filt = CommandFilterModel.of(design, dhat, Ts, impl)
    t0 = time.perf_counter()
    seen, r = set(), 0.0
    for fs in design.fields:
        fl = loops.field(fs.name, dhat)
        for j in fl.classes:
            key = (complex(fs.target.lam), complex(fs.target.beta), round(fl.mu(j), 12))
            if key in seen:
                continue
            seen.add(key)
            ev = np.linalg.eigvals(LagLoop.build(fl, j, timing, filt).dense_closed())
            r = max(r, float(np.max(np.abs(ev))))
    return time.perf_counter() - t0, r, len(seen)


def bench_points(design, quick: bool) -> list[dict]:
    D, K = design.delay.true, design.grid.actuator_nodes - 1
    rows = []
    for label, Ts in (("D/K", D / K), ("D/(2K)", D / (2 * K)), ("D/(10K)", D / (10 * K))):
        for impl in ("paper", "safe"):
            t0 = time.perf_counter()
            cert = sampled_loop_certificate(design, sample_time=Ts, implementation=impl)
            cold = time.perf_counter() - t0
            loops = DesignLoops(design)
            sampled_loop_certificate(design, sample_time=Ts, implementation=impl, loops=loops)
            warm = min(sampled_loop_certificate(design, sample_time=Ts, implementation=impl, loops=loops).seconds
                       for _ in range(3))
            row = {"Ts": label, "sample_time": Ts, "implementation": impl, "radius": cert.spectral_radius,
                   "decay_rate": cert.decay_rate, "cold_s": cold, "warm_s": warm, "counts": cert.counts}
            if not (quick and label == "D/(10K)"):
                dt, r, n = dense_point(design, loops, D, D, Ts, impl)
                row.update(dense_s=dt, dense_radius=r, dense_loops=n, ratio=dt / warm,
                           rel_diff=abs(r - cert.spectral_radius) / r)
            rows.append(row)
            dense = (f"dense {row['dense_s']:.2f} s ({row['dense_loops']} loops) = {row['ratio']:.0f}x warm, "
                     f"r differs by {row['rel_diff']:.1e}") if "dense_s" in row else "dense skipped (--quick)"
            ok = "ok" if cold <= POINT_LIMIT else "OVER THE LIMIT"
            print(f"point {label:8s} {impl:5s}: r = {cert.spectral_radius:.10f} ({cert.decay_rate:7.3f}/s), "
                  f"cold {cold:.3f} s, warm {warm:.3f} s [{ok}, limit {POINT_LIMIT} s]; {dense}", flush=True)
    return rows


def bench_maps(design, quick: bool) -> list[dict]:
    dl, K = design.delay, design.grid.actuator_nodes - 1
    rows = []
    for Ts in (dl.lower / K,) + (() if quick else (0.001,)):
        for impl in ("paper", "safe"):
            m = robustness_map(design, points=21, sample_time=Ts, implementation=impl)
            loops = DesignLoops(design)
            probes = [(dl.lower, dl.lower), (0.5 * (dl.lower + dl.upper),) * 2, (dl.upper, dl.upper)]
            probes = [(D, dh) for D, dh in probes if admissible(D, Ts, K)]
            dense = sum(dense_point(design, loops, D, dh, Ts, impl)[0] for D, dh in probes) / len(probes)
            points = int(np.isfinite(m.spectral_radius).sum())
            row = {"sample_time": Ts, "implementation": impl, "seconds": m.seconds, "points": points,
                   "stable_points": int(m.stable.sum()), "dense_per_point_s": dense,
                   "dense_extrapolated_s": dense * points, "ratio": dense * points / m.seconds,
                   "certificates": m.counts["certificates"], "stable_delays": m.stable_delays}
            rows.append(row)
            ok = "ok" if m.seconds <= MAP_LIMIT else "OVER THE LIMIT"
            print(f"map 21 x 21 Ts = {Ts:g} {impl:5s}: {m.seconds:.1f} s for {m.counts['certificates']} certificates "
                  f"[{ok}, limit {MAP_LIMIT} s]; {row['stable_points']} of {points} points stable; dense "
                  f"{dense:.2f} s per point ({len(probes)} timed) -> {dense * points:.0f} s for the map = "
                  f"{row['ratio']:.0f}x", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", default=str(ROOT / "designs" / "lam12-delay05.toml"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    design = load_design(args.design)
    print(f"{design.name}: {design.grid.M} x {design.grid.N}, K = {design.grid.actuator_nodes - 1}, "
          f"OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}", flush=True)
    out = {"points": bench_points(design, args.quick), "maps": bench_maps(design, args.quick)}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
