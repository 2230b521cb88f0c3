"""The resource budget of `formation simulate`, and `check_budget`, the one function every command
(and the batch) calls before it allocates anything (toolkit.model.budget; docs/reliability.md).

A run (toolkit.sim.loop.simulate) allocates, with n = t_end / Ts samples, F stored frames,
m = M - 2, K = actuator_nodes - 1:

* the exact backend's per-mode chains and their discretisations (`chain_bytes`, ~ 16 N m^2 x 5);
* the delay line, 4 channels x (n + 4) x N complex (sim.delay.DelayLine), and the per-sample
  records, n (104 + 64 N + 16 M) bytes (commands, applied commands, ring errors, Dh, tau);
* the stored position frames, 3 x F x M x N doubles, held twice when they are stacked (48 F M N);
* the controller: the compiled step (its C constants and work arrays) or its CasADi graph.

Phases: "generate" (the controller compiled once into the cache: toolkit.codegen.budget), "run",
"companion" (the companion run while the main result is held) and "write" (both results, their
netCDF datasets and the figures).  Over the limit with `output_interval` unset, the frames are
thinned to the most that fit (`Budget.adjustments`) before a run is refused.
"""

from __future__ import annotations

import math

from ..codegen.budget import c_bytes_estimate, codegen_budget_of, compile_items, work_doubles_estimate
from ..exceptions import ToolkitError
from ..model.budget import Budget, MemoryItem, chain_bytes, design_budget, memory_limit
from ..model.machine import machine_rates, slowdown
from ..proof.budget import check_budget_of, gains_budget_of
from .loop import SNAPSHOT_TIMES
from .options import SimulationOptions, prepare_design

__all__ = ["COMMANDS", "check_budget", "command_budget", "command_budgets", "simulation_budget"]

#: The commands that have a budget (a later `certify` adds its own from these).
COMMANDS = ("check", "gains", "simulate", "codegen")
_LIBRARIES = 80e6  # xarray, netCDF4 and matplotlib, imported to write a run
_FIGURES = 60e6  # five figures at 150 dpi: canvases and PNG buffers
_STEP_OVERHEAD = 6e-3  # Python work per controller sample and run (delay line, errors, FFTs): 5-11 ms at 51 x 50
_ELEMENT_PASS = 40e-9  # the numpy passes over the M x N agents per sample (positions, errors, frames)
_REFERENCE_STEP = 140e-6  # the compiled step at sz_w = 68808 (benchmarks/bench_codegen.py)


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
    g, Ts, D = d.grid, d.simulation.sample_time, d.delay.true
    M, N, m = g.M, g.N, g.M - 2
    n_steps = max(1.0, round(d.simulation.t_end / Ts)) if d.simulation.t_end / Ts < 1e18 else d.simulation.t_end / Ts
    ratio = D / Ts
    aligned = abs(ratio - round(ratio)) <= 1e-9 * ratio
    lengths = 2 if aligned else 4  # sub-interval lengths the discretisation cache holds (round-off variants)
    runs = 2 if compare else 1
    n = n_steps + 1
    samples, key_n = f"{n_steps:.4g} samples", _sample_key(d, options)
    compile_needed = _needs_compile(d.replace(simulation=design.simulation), options)
    gen_items, gen_seconds = compile_items(d.replace(simulation=design.simulation), True) if compile_needed else ((), 0.0)
    c = c_bytes_estimate(d)
    ctrl = (c + 8 * work_doubles_estimate(d)) if options.compiled else (16e6 + 14 * c)
    grid_cause = f"{M} rings x {N} agents"

    def items(frames: float) -> tuple[MemoryItem, ...]:
        frame_key = "--output-interval" if options.output_interval else ("grid.M" if M >= N else "grid.N")
        frame = 48.0 * frames * M * N
        records = n * (104.0 + 64 * N + 16 * M)
        line = 64.0 * N * (n_steps + 4)
        chains = chain_bytes(M, N, lengths)
        run = [
            MemoryItem("the per-mode chains and their exact discretisations", "grid.M", grid_cause, chains, "run"),
            MemoryItem("the delay line", key_n, samples, line, "run"),
            MemoryItem("the per-sample records", key_n, samples, records, "run"),
            MemoryItem(f"{frames:.4g} stored frames of the positions", frame_key, f"{frames:.4g} frames", frame, "run"),
            MemoryItem("the controller step", "grid.N", grid_cause, ctrl, "run"),
        ]
        out = list(gen_items) + run
        if compare:
            out += [MemoryItem(it.what + (" (companion)" if it.phase == "run" else ""), it.key, it.cause, it.nbytes,
                               "companion") for it in run]
            out += [MemoryItem("the main run's records and frames, held", key_n, samples, records + frame, "companion")]
        out += [
            MemoryItem("the results' records and frames with their netCDF datasets", key_n, samples,
                       2 * runs * (records + frame), "write"),
            MemoryItem("the netCDF and plotting libraries" + (" and the figures" if figures else ""), "--no-figures",
                       "the figures", _LIBRARIES + (_FIGURES + 200.0 * n if figures else 0.0), "write"),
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
    rates = machine_rates()
    complex_u = any(complex(fs.target.lam).imag or complex(fs.target.beta).imag for fs in d.fields)
    n_e = 2 * (m + 2) if complex_u else m + 2
    disc = 2 * lengths * N * (30.0 * n_e**3 / rates["matmul_flops"] + 1e-3)
    pieces = 1 if aligned else 2
    plant = pieces * 2 * 8.0 * N * m * m
    scale = slowdown()
    step = ((_REFERENCE_STEP * work_doubles_estimate(d) / 68808 + _STEP_OVERHEAD + _ELEMENT_PASS * M * N) * scale
            + plant / rates["matvec_flops"])
    seconds = gen_seconds + runs * (disc + n * step) + (3.0 if figures else 1.0)
    return Budget("simulate", budget.items, limit, flops=runs * n * plant, seconds=seconds,
                  samples=int(min(runs * n, 2**62)), modes=2 * N * m, adjustments=adjustments, notes=notes)


def command_budget(design, command: str, max_memory=None, *, options: SimulationOptions | None = None,
                   compare: bool = True, figures: bool = True, build: bool = True) -> Budget:
    """The estimated peak memory and work of one command on a design (nothing is allocated).

    Parameters
    ----------
    design : Design
        The design.
    command : {"check", "gains", "simulate", "codegen"}
        The command.
    max_memory : str or float, optional
        The limit: bytes or a size such as "16G" (default: a third of this machine's memory).
    options : SimulationOptions, optional
        simulate: the run's options.
    compare, figures : bool
        simulate: the companion run, the figures.
    build : bool
        codegen: compile too.

    Returns
    -------
    Budget
        Whether it fits is `Budget.fits`; the load-level items (the agent grid) are included.
    """
    if command == "check":
        b = check_budget_of(design, max_memory)
    elif command == "gains":
        return gains_budget_of(design, max_memory)
    elif command == "simulate":
        b = simulation_budget(design, options, compare, figures, max_memory)
    elif command == "codegen":
        b = codegen_budget_of(design, build, max_memory)
    else:
        raise ValueError(f"command must be one of {COMMANDS}, got {command!r}")
    load = design_budget(design, max_memory)
    if load.peak > b.peak:
        return Budget(command, b.items + load.items, b.limit, b.flops, b.seconds, b.samples, b.modes,
                      b.adjustments, b.notes)
    return b


def check_budget(design, command: str, max_memory=None, *, options: SimulationOptions | None = None,
                 compare: bool = True, figures: bool = True, build: bool = True) -> Budget:
    """`command_budget`, enforced: the budget if the command fits the limit, else `BudgetError`
    (a `DesignError`) naming the key that drives the estimate, with the estimate and the limit,
    e.g. ``grid.M: 100000 rings need about 298 GiB for ...``.  Every command calls it before it
    allocates; so will the batch.

    Parameters
    ----------
    design : Design
        The design.
    command : {"check", "gains", "simulate", "codegen"}
        The command.
    max_memory : str or float, optional
        The limit (default: a third of this machine's memory).
    options : SimulationOptions, optional
        simulate: the run's options.
    compare, figures : bool
        simulate: the companion run, the figures.
    build : bool
        codegen: compile too.

    Returns
    -------
    Budget
        The budget that fits (for simulate, run with `Budget.adjustments` applied).
    """
    return command_budget(design, command, max_memory, options=options, compare=compare, figures=figures,
                          build=build).enforce()


def command_budgets(design, max_memory=None) -> dict:
    """Every command's budget with its default options (what `formation check` reports).

    Parameters
    ----------
    design : Design
        The design.
    max_memory : str or float, optional
        The limit.

    Returns
    -------
    dict
        command -> Budget, or the `ToolkitError` that stops the command before it allocates
        (e.g. a simulation whose actuator grid does not fit its sample time).
    """
    out = {}
    for c in COMMANDS:
        try:
            out[c] = command_budget(design, c, max_memory)
        except ToolkitError as exc:
            out[c] = exc
    return out
