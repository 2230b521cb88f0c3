"""The resource budgets of `formation simulate`, `formation roa` and `formation export`
(toolkit.model.budget; docs/reliability.md).  The one entry point for every command,
`check_budget`, is toolkit.budget.

A run (toolkit.sim.loop.simulate) allocates, with n = t_end / Ts samples, F stored frames,
m = M - 2, K = actuator_nodes - 1:

* the normalised law's weights b1, b2: the gains optimum, once per process, before the run
  (toolkit.proof.budget.weights_items; every run computes them: its result records them);
* the exact backend's per-mode chains and their discretisations (`chain_bytes`, ~ 16 N m^2 x 5);
* the delay line, 4 channels x (n + 4) x N complex (sim.delay.DelayLine), and the per-sample
  records, n (136 + 64 N + 16 M) bytes (commands, applied commands, ring errors, Dh, its rate,
  tau, V and the normaliser of both fields), and with diagnostics 96 n more;
* the stored position frames, 3 x F x M x N doubles, held twice when they are stacked (48 F M N);
* the controller: the compiled step (its C constants and work arrays, the command filter's states
  and V among its inputs and outputs) or its CasADi graph.

Phases: "weights", "generate" (the controller compiled once into the cache:
toolkit.codegen.budget), "run", "companion" (the companion run while the main result is held)
and "write" (both results, their netCDF datasets and the figures).  Over the limit with
`output_interval` unset, the frames are thinned to the most that fit (`Budget.adjustments`)
before a run is refused.

roa: every run is a simulation without companion, figures or frames (output_interval = t_end) at
the scale r of the search, its Ts = simulation.sample_time D / delay.true; the pool's workers
run at once, each holding its own run and the discretisations of the delays it has met (up to
the plant's cache of 64), the parent the weights and the compile; the samples reported are the
runs' full length (an upper bound: the runs stop early), the seconds `_ROA_TIME` of it.  Over the limit with
``--workers`` unset, fewer workers are used (`adjustments["workers"]`) before the search is
refused.

export: the model's CasADi functions and the generated C of the ODE and the discrete step
(toolkit.sim.export); the files' bytes fitted on five grids (M 11-101, N 8-100) per coordinates
to within 3.5 % (`export_bytes`), the memory twice the files plus the composed discretisation
(7 x 16 N m^2: both fields' mode matrices and their composed E, N m x m complex each, with the
stack that forms them; 1.0-1.4 times the measured resident set), the seconds 0.2 + 3.4e-4
m N on the reference machine with one BLAS thread (within 11 % on six grids to 151 x 50, 0.2-3.0
s; with two OpenBLAS threads on the shared two cores the same exports took 2.6 to 25 times
longer: 38 s at 101 x 50).
"""

from __future__ import annotations

import dataclasses
import math
import os

from ..codegen.budget import c_bytes_estimate, compile_items, work_doubles_estimate
from ..model.budget import (
    BASELINE,
    FIGURE_BYTES,
    PLOTTING_LIBRARIES,
    Budget,
    MemoryItem,
    chain_bytes,
    memory_limit,
)
from ..model.machine import machine_rates, slowdown
from ..proof.budget import weights_items
from .loop import SNAPSHOT_TIMES
from .options import SimulationOptions, prepare_design
from .roa import GRID, STEP, roa_delays, sample_time

__all__ = ["export_budget_of", "export_bytes", "roa_budget_of", "simulation_budget"]

_STEP_OVERHEAD = 6e-3  # Python work per controller sample and run (delay line, errors, FFTs): 5-11 ms at 51 x 50
_ELEMENT_PASS = 40e-9  # the numpy passes over the M x N agents per sample (positions, errors, frames)
_REFERENCE_STEP = 140e-6  # the compiled step at sz_w = 68808 (benchmarks/bench_codegen.py)
_RECORD_BYTES = 136.0  # t, Dh (2), its rate (2), tau (2), V (2), normaliser (2), error and position maxima
_DIAGNOSTIC_BYTES = 96.0  # six diagnostics of both fields per sample
_PLANT_CACHE = 64  # sim.plant._discretised: discretisations a process keeps (per network and h)
#: roa's wall time per run against a full-length simulation's: the runs stop early (lam12-delay05,
#: both laws, three delays: 55 948 samples of the 172 569 at full length) and store no frames
#: (2.4-3.3 ms of CPU per sample against the simulator's 6 ms): 0.32 x 0.55.
_ROA_TIME = 0.175


def _frames(n_steps: float, Ts: float, interval: float | None) -> float:
    """How many frames sim.loop._frame_indices stores (without building the set)."""
    stride = max(1.0, round(interval / Ts)) if interval else max(1.0, math.ceil(n_steps / 400))
    return math.floor(n_steps / stride) + 1 + (1 if n_steps % stride else 0) + len(SNAPSHOT_TIMES)


def _sample_key(d, options: SimulationOptions) -> str:
    """Samples are too many because Ts is far below its natural D/K, or t_end is long."""
    natural = d.delay.true / max(1, d.grid.actuator_nodes - 1)
    if d.simulation.sample_time < natural / 100:
        return "--sample-time" if options.sample_time is not None else "simulation.sample_time"
    return "--t-end" if options.t_end is not None else "simulation.t_end"


def _needs_compile(d, options: SimulationOptions) -> bool:
    """Is the controller of d (its own [simulation] table: sim.loop keys the step by it) not built yet?"""
    if not options.compiled:
        return False
    from ..codegen.builder import find_compiler
    from ..codegen.library import cache_entry
    from ..codegen.writer import BUILD_STAMP
    from ..exceptions import CompilerNotFound

    try:
        find_compiler()
    except CompilerNotFound:
        return False
    return not (cache_entry(d, options.kernels) / BUILD_STAMP).exists()


def _n_steps(d) -> float:
    ratio = d.simulation.t_end / d.simulation.sample_time
    return max(1.0, round(ratio)) if ratio < 1e18 else ratio


def _aligned(d) -> bool:
    ratio = d.delay.true / d.simulation.sample_time
    return abs(ratio - round(ratio)) <= 1e-9 * ratio


def _run_items(d, options: SimulationOptions, frames: float, phase: str = "run", steps: int | None = None):
    """The arrays one run holds (module docstring), and the key and cause of its samples."""
    g = d.grid
    M, N = g.M, g.N
    n_steps = _n_steps(d)
    n = n_steps + 1
    key_n, samples = _sample_key(d, options), f"{n_steps:.4g} samples"
    c = c_bytes_estimate(d)
    ctrl = (c + 8 * work_doubles_estimate(d)) if options.compiled else (16e6 + 14 * c)
    per_sample = _RECORD_BYTES + (_DIAGNOSTIC_BYTES if options.diagnostics else 0.0) + 64 * N + 16 * M
    frame_key = "--output-interval" if options.output_interval else ("grid.M" if M >= N else "grid.N")
    grid_cause = f"{M} rings x {N} agents"
    lengths = steps if steps is not None else (2 if _aligned(d) else 4)
    items = (
        MemoryItem("the per-mode chains and their exact discretisations", "grid.M", grid_cause,
                   chain_bytes(M, N, lengths), phase),
        MemoryItem("the delay line", key_n, samples, 64.0 * N * (n_steps + 4), phase),
        MemoryItem("the per-sample records", key_n, samples, n * per_sample, phase),
        MemoryItem(f"{frames:.4g} stored frames of the positions", frame_key, f"{frames:.4g} frames",
                   48.0 * frames * M * N, phase),
        MemoryItem("the controller step", "grid.N", grid_cause, ctrl, phase),
    )
    return items, key_n, samples


def _run_seconds(d) -> tuple[float, float]:
    """(seconds of one run on this machine, its plant flops per sample)."""
    g = d.grid
    M, N, m = g.M, g.N, g.M - 2
    aligned = _aligned(d)
    lengths = 2 if aligned else 4
    rates = machine_rates()
    complex_u = any(complex(fs.target.lam).imag or complex(fs.target.beta).imag for fs in d.fields)
    n_e = 2 * (m + 2) if complex_u else m + 2
    disc = 2 * lengths * N * (30.0 * n_e**3 / rates["matmul_flops"] + 1e-3)
    plant = (1 if aligned else 2) * 2 * 8.0 * N * m * m
    step = ((_REFERENCE_STEP * work_doubles_estimate(d) / 68808 + _STEP_OVERHEAD + _ELEMENT_PASS * M * N) * slowdown()
            + plant / rates["matvec_flops"])
    return disc + (_n_steps(d) + 1) * step, plant


def simulation_budget(design, options: SimulationOptions | None = None, compare: bool = True,
                      figures: bool = True, max_memory=None) -> Budget:
    """The budget of `formation simulate` (module docstring).

    Parameters
    ----------
    design : Design
        The design.
    options : SimulationOptions, optional
        The run's options (their overrides of t_end and Ts are validated here, as in the run).
    compare : bool
        The companion run with Dh fixed is made too.
    figures : bool
        The figures are drawn.
    max_memory : str or float, optional
        The limit (toolkit.model.budget.memory_limit).

    Returns
    -------
    Budget
        Peak, driver and seconds; `adjustments["output_interval"]` when the frames were thinned.
    """
    options = options or SimulationOptions()
    d = prepare_design(design, options)
    limit = memory_limit(max_memory)
    g, Ts = d.grid, d.simulation.sample_time
    n_steps = _n_steps(d)
    runs = 2 if compare else 1
    n = n_steps + 1
    compile_needed = _needs_compile(d.replace(simulation=design.simulation), options)
    gen_items, gen_seconds = compile_items(d.replace(simulation=design.simulation), True) if compile_needed else ((), 0.0)
    w_items, w_seconds = weights_items(d)

    def items(frames: float) -> tuple[MemoryItem, ...]:
        run, key_n, samples = _run_items(d, options, frames)
        records, frame = run[2].nbytes, run[3].nbytes
        out = list(w_items) + list(gen_items) + list(run)
        if compare:
            out += [MemoryItem(it.what + " (companion)", it.key, it.cause, it.nbytes, "companion") for it in run]
            out += [MemoryItem("the main run's records and frames, held", key_n, samples, records + frame, "companion")]
        out += [
            MemoryItem("the results' records and frames with their netCDF datasets", key_n, samples,
                       2 * runs * (records + frame), "write"),
            MemoryItem("the netCDF and plotting libraries" + (" and the figures" if figures else ""), "--no-figures",
                       "the figures", PLOTTING_LIBRARIES + (5 * FIGURE_BYTES + 200.0 * n if figures else 0.0), "write"),
        ]
        return tuple(out)

    interval = options.output_interval
    frames = _frames(n_steps, Ts, interval)
    budget = Budget("simulate", items(frames), limit)
    adjustments, notes = {}, ()
    if not budget.fits and interval is None:
        fewest = Budget("simulate", items(_frames(n_steps, Ts, n_steps * Ts)), limit)
        if fewest.fits:  # thin the frames: the largest stride that still fits, by bisection
            lo, hi = max(1.0, math.ceil(n_steps / 400)), n_steps
            while hi - lo > max(1.0, 1e-6 * hi):
                mid = math.floor((lo + hi) / 2)
                if Budget("simulate", items(_frames(n_steps, Ts, mid * Ts)), limit).fits:
                    hi = mid
                else:
                    lo = mid
            interval = hi * Ts
            frames = _frames(n_steps, Ts, interval)
            budget = Budget("simulate", items(frames), limit)
            adjustments = {"output_interval": interval}
            note = f"output_interval set to {interval:.6g} s ({frames:.4g} frames) to fit the memory limit"
            notes = (note,)
    run_seconds, plant = _run_seconds(d)
    seconds = w_seconds + gen_seconds + runs * run_seconds + (3.0 if figures else 1.0)
    return Budget("simulate", budget.items, limit, flops=runs * n * plant, seconds=seconds,
                  samples=int(min(runs * n, 2**62)), modes=2 * g.N * (g.M - 2), adjustments=adjustments, notes=notes)


def roa_budget_of(design, max_memory=None, *, laws=("paper", "normalized"), delays: int = 3,
                  workers: int | None = None, t_end: float | None = None, compiled: bool = True) -> Budget:
    """The budget of `formation roa` (module docstring).

    Parameters
    ----------
    design : Design
        The design.
    max_memory : str or float, optional
        The limit.
    laws : sequence of str
        The update laws searched.
    delays : int
        The true delays (toolkit.sim.roa.roa_delays).
    workers : int, optional
        The pool's processes (default: the machine's cores, fewer if they do not fit).
    t_end : float, optional
        The longest run (default: twice simulation.t_end).
    compiled : bool
        The runs use the compiled step.

    Returns
    -------
    Budget
        Phases "weights" (the parent), "generate" and "runs" (every worker at once);
        `adjustments["workers"]` when fewer workers than the cores fit.
    """
    limit = memory_limit(max_memory)
    t_end = float(t_end if t_end is not None else 2.0 * design.simulation.t_end)
    Ds = roa_delays(design, delays)
    worst = min(Ds)  # Ts scales with D: the shortest delay has the most samples
    spec = dataclasses.replace(design.simulation, t_end=t_end, sample_time=sample_time(design, worst))
    run_design = design.replace(simulation=spec, delay=dataclasses.replace(design.delay, true=worst))
    opts = SimulationOptions(t_end=t_end, output_interval=t_end, compiled=compiled)
    per_search = len(GRID) + math.ceil(math.log2(math.ceil(math.log(10.0) / math.log(STEP)) + 1))
    n_runs = len(Ds) * (1 + len(laws) * per_search)
    lengths = min(_PLANT_CACHE // 2, len(Ds) * (2 if _aligned(design) else 4))
    run, _, _ = _run_items(run_design, opts, _frames(_n_steps(run_design), spec.sample_time, t_end), "runs", lengths)
    w_items, w_seconds = weights_items(design)
    gen_items, gen_seconds = compile_items(design, True) if _needs_compile(design, opts) else ((), 0.0)
    run_seconds, _ = _run_seconds(run_design)

    def budget(w: int, workers_key: bool = False) -> Budget:
        """w workers at once; workers_key: name --workers (one worker would fit) instead of the run's keys."""
        scaled = tuple(
            MemoryItem(it.what + (f" ({w} workers at once)" if w > 1 else ""), "--workers" if workers_key else it.key,
                       f"{w} workers x {it.cause}" if workers_key else it.cause, w * it.nbytes, "runs") for it in run)
        # a forked worker shares the libraries' pages with the parent: half an interpreter each
        interpreters = MemoryItem("the worker processes' interpreters", "--workers" if workers_key else "--max-memory",
                                  f"{w} workers", w * BASELINE / 2, "runs")
        seconds = w_seconds + gen_seconds + _ROA_TIME * n_runs * run_seconds / w
        return Budget("roa", (*w_items, *gen_items, *scaled, interpreters), limit, seconds=seconds,
                      samples=int(min(n_runs * (_n_steps(run_design) + 1), 2**62)),
                      modes=2 * design.grid.N * (design.grid.M - 2))

    asked = workers or os.cpu_count() or 1
    b = budget(asked)
    if b.fits or asked == 1 or not budget(1).fits:
        return b  # fits, or refused for what one run needs
    if workers is not None:
        return budget(asked, workers_key=True)  # refused: fewer --workers would fit
    w = next(w for w in range(asked - 1, 0, -1) if budget(w).fits)
    return dataclasses.replace(budget(w), adjustments={"workers": w},
                               notes=(f"{w} workers instead of {asked} to fit the memory limit",))


_EXPORT_FILES = {  # bytes of the exported files: c0 + c1 m N + c2 N^2 + c3 m N^2 (module docstring)
    "modes": (146e3, 3257.0, 940.0, 1.181),
    "agents": (70.5e3, 7098.0, 0.0, 38.8),
    "eigen": (124e3, 2548.0, 977.0, 0.0),
}


def export_bytes(design, coordinates: str = "modes") -> float:
    """The bytes `formation export` writes (module docstring: fitted to within 3.5 %, taken 1.1 times).

    Parameters
    ----------
    design : Design
        The design.
    coordinates : {"modes", "agents", "eigen"}
        The state's coordinates.

    Returns
    -------
    float
    """
    c0, c1, c2, c3 = _EXPORT_FILES.get(coordinates, _EXPORT_FILES["agents"])
    m, N = float(design.grid.M - 2), float(design.grid.N)
    return 1.1 * (c0 + c1 * m * N + c2 * N * N + c3 * m * N * N)


def export_budget_of(design, max_memory=None, *, coordinates: str = "modes") -> Budget:
    """The budget of `formation export` (module docstring).

    Parameters
    ----------
    design : Design
        The design.
    max_memory : str or float, optional
        The limit.
    coordinates : {"modes", "agents", "eigen"}
        The state's coordinates.

    Returns
    -------
    Budget
        Phase "export": the CasADi functions with their C and the composed discretisation.
    """
    g = design.grid
    m, N = float(g.M - 2), float(g.N)
    files = export_bytes(design, coordinates)
    cause = f"{g.M} rings x {g.N} agents"
    key = "grid.M" if m * m * N >= m * N * N else "grid.N"
    items = (
        MemoryItem(f"the model's CasADi functions and their C (about {files / 1e6:.3g} MB of files)", key, cause,
                   2.0 * files, "export"),
        MemoryItem("the composed discretisation of one sample (N m x m per field)", "grid.M", cause,
                   7 * 16.0 * N * m * m if coordinates != "eigen" else 7 * 16.0 * N * m, "export"),
    )
    seconds = (0.2 + 3.4e-4 * m * N) * slowdown()
    return Budget("export", items, memory_limit(max_memory), seconds=seconds)
