"""The timing loop the benchmark scripts share: seconds per call, best of several batches (the
scripts run standalone, `python benchmarks/<script>.py`, so this sits beside them)."""

from __future__ import annotations

import time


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
