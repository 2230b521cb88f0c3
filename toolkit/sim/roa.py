"""The empirical region of attraction (`formation roa`, docs/adaptation.md): per update law and
true delay, the largest scale r of the initial deviation at which the adaptive loop regulates,
beside the proof's Omega(0) = Psi1(0) at that r and the certified M1.

A run at scale r: the followers start at target + r (initial formation - target), the actuator
line holds the pre-switch command r (g_initial - g) (`initial_line = "hold"`), the true delay is
D with Ts = Ts_design D / D_design: the design's ratio of D/K to Ts kept at every delay (Ts = D/K
for the aligned designs, where the runs test the update law and not the quadrature,
docs/simulation.md section 2; a design sampled off the grid stays off it by the same ratio).  It regulates when it does not diverge and
its error falls to `STOP` times its initial value within t_end (the run stops there).  Search: the
scan `GRID` (r = 1 is the design's own start), then a bisection on the lattice r_s STEP^j between
the largest regulating r_s of the scan and the next scanned r, so that the result brackets its
radius: the run at the radius regulates and the run at STEP times it does not.  r is capped at
`CAP` ("capped").  The printed law is not monotone in r (tau is quadratic in the state: scaling r
is a gain rho r^2), so the scan records every outcome and the result says whether the successes
are a prefix of the grid.  Delays (`roa_delays`): the design's D and n - 1 evenly spaced interior
points of [D_lo, D_hi]; at each, the known-delay loop is run first, and a delay at which it does
not regulate (K fixed: not every D is) is reported and left out of the worst case.

The runs are independent: they run on a process pool whose workers keep the compiled step, the
weights b1, b2 and the plant's discretisations of their design for the whole search.  The
workers leave SIGINT to the parent and die on SIGTERM: a search interrupted in the parent (or
failing there) cancels what is queued and stops the workers before it unwinds (`_stop`), so no
run outlives the command.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing as mp
import os
import signal
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass

from ..model.design import DelaySpec, Design
from ..proof.functional import NetworkFunctional
from ..proof.normalizer import certified_optimum, normalizer_weights, remember_optimum
from ..proof.psi1 import psi1
from .loop import initial_state, simulate
from .options import SimulationOptions
from .stepper import step_function

__all__ = ["CAP", "GRID", "STEP", "STOP", "EmpiricalRoa", "empirical_roa", "roa_delays", "sample_time"]

GRID = (0.01, 0.1, 1.0, 10.0, 100.0)
STEP = 1.05
CAP = 100.0
STOP = 1e-6
LAWS = ("paper", "normalized")


def roa_delays(design: Design, n: int) -> list[float]:
    """The design's true delay and n - 1 evenly spaced interior points of [D_lo, D_hi], sorted.

    Parameters
    ----------
    design : Design
        The design.
    n : int
        How many delays (>= 1).

    Returns
    -------
    list of float
        The delays.
    """
    dl = design.delay
    inner = [dl.lower + i * (dl.upper - dl.lower) / n for i in range(1, n)]
    return sorted({round(float(x), 12) for x in [dl.true, *inner]})


def _run_design(design: Design, D: float) -> Design:
    return design.replace(delay=DelaySpec(D, design.delay.lower, design.delay.upper, design.delay.initial_estimate))


def sample_time(design: Design, D: float) -> float:
    """Ts at the true delay D: the design's sample time scaled by D / delay.true (its ratio of the
    actuator grid's step D/K to Ts kept).

    Parameters
    ----------
    design : Design
        The design.
    D : float
        The true delay of a run.

    Returns
    -------
    float
        simulation.sample_time D / delay.true.
    """
    return design.simulation.sample_time * D / design.delay.true


def _options(design: Design, law: str, D: float, r: float, t_end: float, known: bool, how=("network", True)) -> SimulationOptions:
    return SimulationOptions(
        law=law, initial_scale=r, initial_line="hold", t_end=t_end, sample_time=sample_time(design, D), stop_ratio=STOP,
        output_interval=t_end, dhat=D if known else None, kernels=how[0], compiled=how[1],
    )


def run_once(design: Design, law: str, D: float, r: float, t_end: float, known: bool = False, how=("network", True)) -> dict:
    """One run of the search (module docstring): its outcome as plain data.

    Parameters
    ----------
    design : Design
        The design.
    law : {"paper", "normalized"}
        The update law.
    D : float
        The true delay (Ts: `sample_time`).
    r : float
        The scale of the initial deviation.
    t_end : float
        The longest run [s].
    known : bool
        Run with Dh = D fixed (the known-delay check) instead.
    how : (str, bool)
        The kernel family and whether the step is compiled.

    Returns
    -------
    dict
        r, D, law, regulated, diverged, ratio (error at the end over the initial one), t_last,
        dhat_final, samples, wall_s, cpu_s (the process's CPU time: the machine is shared).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    res = simulate(_run_design(design, D), _options(design, law, D, r, t_end, known, how))
    e = res.error_total
    ratio = float(e[-1] / e[0]) if e[0] > 0 else math.nan
    return {"r": r, "D": D, "law": "known" if known else law, "regulated": bool(not res.diverged and ratio <= STOP),
            "diverged": bool(res.diverged), "ratio": ratio, "t_last": float(res.t[-1]),
            "dhat_final": float(res.dhat[-1, 0]), "samples": int(res.t.size), "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0}


def _init_worker(design: Design, optimum, how) -> None:
    """A pool worker: SIGINT ignored (the parent stops the pool) and SIGTERM fatal (a forked worker
    inherits the parent's handlers), the design's gains optimum (its weights) preloaded, its step
    loaded once."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _load(design, optimum, how)


def _load(design: Design, optimum, how) -> None:
    """The design's gains optimum (its weights) remembered and its step loaded, for the runs."""
    remember_optimum(design, optimum)
    step_function(design, *how)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel the queued runs and terminate the workers (an interrupted or failed search)."""
    workers = list((getattr(pool, "_processes", None) or {}).values())  # the executor keeps them here
    pool.shutdown(wait=False, cancel_futures=True)
    for p in workers:
        p.terminate()
    for p in workers:
        p.join(5)


@dataclass(frozen=True)
class EmpiricalRoa:
    """The empirical region of attraction of a design (`to_dict()`: the JSON of `formation roa`)."""

    design: str
    certified: dict
    empirical: dict
    delays: list
    settings: dict
    wall_time_s: float

    def to_dict(self) -> dict:
        """Plain data.

        Returns
        -------
        dict
            design, certified {M1, log10_M1, norm}, empirical {law: {radius, capped, delay,
            omega0, log10_omega0, omega0_over_M1, monotone, per_delay, runs}}, delays, settings,
            wall_time_s.
        """
        return dataclasses.asdict(self)


class _Search:
    """One (law, D): the scan of its grid (`GRID` unless told), then the bisection on the lattice
    r_s q^j, j = 0..J, between the largest regulating scanned r_s (j = 0) and the next scanned r
    (j = J), with q = (r_J / r_s)^(1/J) <= STEP.  A scan whose top regulates is "capped" there."""

    def __init__(self, law: str, D: float, grid: tuple = GRID):
        self.law, self.D, self.grid = law, D, tuple(grid)
        self.scan: dict[float, dict] = {}
        self.bisection: list[dict] = []
        self.base = None
        self.lo = self.hi = 0
        self.q = STEP

    def record(self, run: dict) -> float | None:
        """Take a finished run; return the next r to run, or None (still scanning, or done)."""
        if len(self.scan) < len(self.grid):
            self.scan[run["r"]] = run
            if len(self.scan) < len(self.grid):
                return None
            succ = [r for r in self.grid if self.scan[r]["regulated"]]
            if not succ or max(succ) >= CAP or max(succ) == self.grid[-1]:  # the top of the scan: capped
                return None
            self.base = max(succ)
            above = min(r for r in self.grid if r > self.base)
            self.hi = math.ceil(math.log(above / self.base) / math.log(STEP) - 1e-9)
            self.q = (above / self.base) ** (1.0 / self.hi)
        else:
            self.bisection.append(run)
            j = round(math.log(run["r"] / self.base) / math.log(self.q))
            self.lo, self.hi = (j, self.hi) if run["regulated"] else (self.lo, j)
        return self.base * self.q ** ((self.lo + self.hi) // 2) if self.hi - self.lo > 1 else None

    @property
    def runs(self) -> list[dict]:
        return [self.scan[r] for r in self.grid if r in self.scan] + self.bisection

    def result(self) -> dict:
        succ = [r for r in self.grid if self.scan[r]["regulated"]]
        monotone = all(self.scan[r]["regulated"] for r in self.grid if succ and r <= max(succ))
        if not succ:
            radius, capped, fails = 0.0, False, self.grid[0]
        elif self.base is None:
            radius, capped, fails = max(succ), True, None
        else:
            radius, capped, fails = self.base * self.q**self.lo, False, self.base * self.q**self.hi
        return {"D": self.D, "radius": radius, "capped": capped, "fails_at": fails, "monotone": monotone,
                "successes": succ, "runs": len(self.runs)}


class _InProcess:
    """An executor that runs each task as it is submitted, in this process: one worker, or a
    process that may not start others (a daemonic worker of a certification batch or a Dask
    worker)."""

    def __init__(self, initargs: tuple):
        _load(*initargs)  # in this process: its signal handlers stay as they are

    def submit(self, fn, *args) -> Future:
        fut: Future = Future()
        try:
            fut.set_result(fn(*args))
        except Exception as exc:  # noqa: BLE001 - re-raised by fut.result(), as a pool would
            fut.set_exception(exc)
        return fut

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        """Nothing runs in the background."""


def _executor(workers: int, initargs: tuple):
    if workers <= 1 or mp.current_process().daemon:
        return _InProcess(initargs)
    return ProcessPoolExecutor(workers, initializer=_init_worker, initargs=initargs)


def empirical_roa(design: Design, laws=LAWS, delays: int = 3, workers: int | None = None, t_end: float | None = None,
                  kernels: str = "network", compiled: bool = True, progress=None, grid: tuple = GRID) -> EmpiricalRoa:
    """The empirical region of attraction (module docstring).

    Parameters
    ----------
    design : Design
        The design.
    laws : sequence of str
        "paper", "normalized" or both.
    delays : int
        How many true delays (`roa_delays`).
    workers : int, optional
        Processes of the pool (default: the machine's cores); 1, or a daemonic process (which may
        not start others), runs every run here, one after the other.
    t_end : float, optional
        The longest run [s] (default: twice the design's simulation.t_end).
    kernels : {"network", "continuum"}
        The kernel family.
    compiled : bool
        Run the compiled step (built once, before the pool); False: the uncompiled graph.
    progress : callable, optional
        progress(done, submitted), called after every run.
    grid : tuple of float
        The scan's scales, increasing (default `GRID`); the bisection refines between them.

    Returns
    -------
    EmpiricalRoa
        The radii per law (the worst delay) with every run, the certified M1 and Omega(0).
    """
    t0 = time.perf_counter()
    t_end = float(t_end if t_end is not None else 2.0 * design.simulation.t_end)
    workers = workers or os.cpu_count() or 1
    optimum = certified_optimum(design)
    how = (kernels, compiled)
    step_function(design, *how)  # compile once, before the pool
    Ds = roa_delays(design, delays)
    searches = [_Search(law, D, grid) for law in laws for D in Ds]
    checks: dict[float, dict] = {}
    pool = _executor(workers, (design, optimum, how))
    try:
        pending = {pool.submit(run_once, design, "normalized", D, 1.0, t_end, True, how): D for D in Ds}
        pending.update({pool.submit(run_once, design, s.law, s.D, r, t_end, False, how): s for s in searches for r in s.grid})
        done, submitted = 0, len(pending)
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                owner, done = pending.pop(fut), done + 1
                if not isinstance(owner, _Search):
                    checks[owner] = fut.result()
                    continue
                r = owner.record(fut.result())
                if r is not None:
                    pending[pool.submit(run_once, design, owner.law, owner.D, r, t_end, False, how)] = owner
                    submitted += 1
            if progress is not None:
                progress(done, submitted)
    except BaseException:
        _stop(pool)
        raise
    pool.shutdown()
    return _report(design, laws, Ds, searches, checks, optimum, t_end, workers, how, time.perf_counter() - t0)


def _report(design, laws, Ds, searches, checks, optimum, t_end, workers, how, wall) -> EmpiricalRoa:
    opt, weights = optimum.constants, normalizer_weights(design)
    nf = NetworkFunctional(design, weights, how[0])
    usable = [D for D in Ds if checks[D]["regulated"]]
    empirical = {}
    for law in laws:
        per = [s.result() for s in searches if s.law == law]
        runs = [run for s in searches if s.law == law for run in s.runs]
        cand = [p for p in per if p["D"] in usable]
        worst = min(cand, key=lambda p: p["radius"]) if cand else None
        entry = {"radius": None, "capped": None, "delay": None, "omega0": None, "log10_omega0": None,
                 "omega0_over_M1": None, "log10_omega0_over_M1": None, "monotone": all(p["monotone"] for p in per),
                 "per_delay": per, "runs": runs}
        if worst is not None:
            r, D = worst["radius"], worst["D"]
            omega = (D - design.delay.initial_estimate) ** 2  # Psi1 at r = 0: the state is zero
            if r > 0:
                pos, vt = initial_state(_run_design(design, D), _options(design, law, D, r, t_end, False, how))
                omega = psi1(nf, pos, vt, design.delay.initial_estimate, D)[0]
            entry.update(radius=r, capped=worst["capped"], delay=D, omega0=omega, log10_omega0=math.log10(omega),
                         omega0_over_M1=omega / opt.M1 if opt.M1 > 0 else math.inf,
                         log10_omega0_over_M1=(math.log10(omega) - opt.log10_M1) if opt.log10_M1 is not None else None)
        empirical[law] = entry
    delays = [{"D": D, "sample_time": sample_time(design, D), "known_delay_regulates": checks[D]["regulated"],
               "known_delay_ratio": checks[D]["ratio"], "used": D in usable} for D in Ds]
    certified = {"M1": opt.M1, "log10_M1": opt.log10_M1,
                 "norm": "Psi1 of Theorem 1 on the network (toolkit.proof.psi1), the discrete norms of docs/adaptation.md"}
    settings = {"grid": list(searches[0].grid) if searches else list(GRID), "step": STEP, "cap": CAP, "stop": STOP,
                "t_end": t_end, "initial_line": "hold",
                "workers": workers, "weights": weights.to_dict(), "laws": list(laws)}
    return EmpiricalRoa(design.name, certified, empirical, delays, settings, wall)

