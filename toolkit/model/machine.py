"""This machine: the memory a process may use and its floating-point rates, measured once
(about 0.1 s) and cached in the user cache directory (toolkit.io.default_cache_dir), for the
resource budgets' time estimates (toolkit.model.budget)."""

from __future__ import annotations

import functools
import json
import math
import os
import platform
import time

import numpy as np

from ..io import default_cache_dir, write_atomic

__all__ = ["REFERENCE_MATMUL", "machine_memory", "machine_rates", "slowdown"]

#: The dense-matmul rate (flop/s, `machine_rates`) of the reference machine, on which the budgets'
#: fixed costs (seconds of gains, of the compiler, of the simulator's Python per sample) were
#: measured; on another machine they scale by `slowdown()`.
REFERENCE_MATMUL = 5.5e10


def machine_memory() -> float:
    """This machine's memory for one process: the physical memory, or a smaller cgroup limit.

    Returns
    -------
    float
        Bytes.
    """
    total = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path, encoding="ascii") as fh:
                text = fh.read().strip()
        except OSError:
            continue
        if text.isdigit():
            total = min(total, float(text))
    return total


_RATES_FILE = "rates.json"


def _measure_rates() -> dict:
    N, m = 50, 96
    rng = np.random.default_rng(0)
    E = rng.standard_normal((N, m, m)) + 1j * rng.standard_normal((N, m, m))
    x = rng.standard_normal((N, m, 1)) + 1j * rng.standard_normal((N, m, 1))
    A = rng.standard_normal((256, 256))

    def best(fn, reps):
        fn()
        t = math.inf
        for _ in range(9):
            t0 = time.perf_counter()
            for _ in range(reps):
                fn()
            t = min(t, (time.perf_counter() - t0) / reps)
        return t

    matvec = 8.0 * N * m * m / best(lambda: np.matmul(E, x), 4)
    matmul = 2.0 * 256**3 / best(lambda: A @ A, 4)
    return {"matvec_flops": matvec, "matmul_flops": matmul}


_RATES_KEYS = ("matvec_flops", "matmul_flops")
_RATES_MAX_AGE = 7 * 86400.0


@functools.cache
def machine_rates() -> dict:
    """Floating-point rates of this machine, measured (about 0.1 s) and cached in
    <cache>/budget/rates.json (toolkit.io.default_cache_dir) per host, CPU count and numpy.

    Other processes on a shared machine can only slow a measurement down, so a measurement older
    than a week is repeated and the larger of the two kept: the rates describe the machine
    unloaded, and the time estimates are those of an unloaded machine.

    Returns
    -------
    dict
        matvec_flops (batched complex mat-vec, memory-bound: the plant's step and the kernels'
        recursion) and matmul_flops (dense real matmul: matrix exponentials, inverses), in flop/s.
    """
    ident = {"host": platform.node(), "cpus": os.cpu_count(), "numpy": np.__version__}
    path = default_cache_dir() / "budget" / _RATES_FILE
    old: dict = {}
    try:
        cached = json.loads(path.read_text(encoding="utf-8"))
        if cached.get("machine") == ident and all(float(cached.get(k, 0)) > 0 for k in _RATES_KEYS):
            old = {k: float(cached[k]) for k in _RATES_KEYS}
            if time.time() - float(cached.get("measured", 0)) < _RATES_MAX_AGE:
                return old
    except (OSError, ValueError, TypeError, AttributeError):
        pass
    new = _measure_rates()
    rates = {k: max(new[k], old.get(k, 0.0)) for k in _RATES_KEYS}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, json.dumps({"machine": ident, "measured": time.time(), **rates}, indent=2))
    except OSError:
        pass  # an unwritable cache: measured again by the next process
    return rates


def slowdown() -> float:
    """How much slower than the reference machine this one is, for the fixed costs.

    Returns
    -------
    float
        REFERENCE_MATMUL / this machine's matmul rate.
    """
    return REFERENCE_MATMUL / machine_rates()["matmul_flops"]
