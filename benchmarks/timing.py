"""The timing loop the benchmark scripts share: seconds per call, best of several batches, and a
CasADi Function with numpy buffers bound once (the scripts run standalone,
`python benchmarks/<script>.py`, so this sits beside them)."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np


def best_time(fn, min_batch: float = 0.05, batches: int = 5, inner: int | None = None) -> float:
    """Seconds per call of fn(): the best of `batches` batches of `inner` calls, or, inner None,
    of as many calls as take about min_batch seconds (doubled from 1 until they do)."""
    fn()
    n = inner
    if n is None:
        n = 1
        while True:
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            if time.perf_counter() - t0 > min_batch or n > 1 << 20:
                break
            n *= 2
    best = float("inf")
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


class Bound:
    """fn with numpy buffers bound once (Function.buffer(), CASADI-NOTES)."""

    def __init__(self, fn: ca.Function, args):
        self.buf, self.trigger = fn.buffer()
        self.ins = [np.asarray(a, dtype=float).ravel(order="F").copy() for a in args]
        self.outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self.ins):
            self.buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.outs):
            self.buf.set_res(i, memoryview(a))

    def __call__(self):
        self.trigger()
        return self.outs
