"""Resource budgets: what a command will allocate and how long it will take, estimated from the
design before anything is allocated (docs/reliability.md).

A `Budget` is a list of `MemoryItem`s, each an array (or a group of arrays) a command allocates,
with the design-file key (or option) whose value drives its size, in the *phase* of the command in
which it is alive.  The peak is `BASELINE` (the interpreter and its libraries) plus the largest
phase total; over the limit, `Budget.enforce` raises `BudgetError` naming the largest item of that
phase, e.g. ``grid.M: 100000 rings need about 298 GiB for the network-exact backstepping
matrices ...``.  The limit is `DEFAULT_FRACTION` of this machine's memory (the smaller of the
physical memory and a cgroup limit) unless ``--max-memory`` sets it.

This module holds the estimates that need only the design's sizes (each names the function that
allocates what it counts); which of them a command allocates, and in which phase, is accounted
where the command lives: toolkit.proof.budget (check, gains, the normalised law's weights),
toolkit.codegen.budget (codegen and the compile a simulation may need), toolkit.sim.budget
(simulate, roa, export), toolkit.analysis.budget (robustness, check's sampling verdict); the one
entry point for all of them, `check_budget`, is toolkit.budget (the layer above sim and analysis).
Every estimate was compared with measured peaks (tests/test_budget.py, benchmarks/bench_budget.py).

Work: the floating-point operations of the heavy kernels, divided by this machine's rates
(toolkit.model.machine.machine_rates, measured once and cached), plus fixed costs recorded on the
reference machine and scaled by the measured rate.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field

from ..exceptions import BudgetError
from .machine import machine_memory

__all__ = [
    "BASELINE",
    "DEFAULT_FRACTION",
    "FIGURE_BYTES",
    "PLOTTING_LIBRARIES",
    "Budget",
    "MemoryItem",
    "chain_bytes",
    "design_budget",
    "dominant_grid_key",
    "format_bytes",
    "formation_bytes",
    "kernel_matrix_bytes",
    "memory_limit",
    "parse_size",
]

#: The limit, as a fraction of the machine's memory, when --max-memory is not given.
DEFAULT_FRACTION = 1.0 / 3.0
#: Resident memory of a command before its own arrays: Python, numpy, scipy, casadi, the toolkit
#: (measured 124-127 MB with every layer imported; simulate adds xarray, netCDF4 and matplotlib:
#: `PLOTTING_LIBRARIES`; robustness python-control: toolkit.analysis.budget).
BASELINE = 130e6
#: matplotlib (and, to write a run, xarray and netCDF4), imported by a command that writes figures.
PLOTTING_LIBRARIES = 80e6
#: One figure at 150 dpi: its canvas and PNG buffer (five figures of a run measured 60 MB).
FIGURE_BYTES = 12e6
_COMPLEX = 16
_REAL = 8
_UNITS = {"": 1, "b": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40, "p": 2**50}
_DECIMAL = {"kb": 1e3, "mb": 1e6, "gb": 1e9, "tb": 1e12, "pb": 1e15}


# --------------------------------------------------------------------------- sizes and limits


def parse_size(text) -> float:
    """Bytes from "8G", "8GiB", "500M", "1.5T", "8GB" (decimal), "123456" (bytes).

    Parameters
    ----------
    text : str or float
        A size: a number with an optional unit (K, M, G, T, P binary, with or without "iB";
        KB, MB, GB, TB, PB decimal).

    Returns
    -------
    float
        Bytes; `BudgetError` naming ``--max-memory`` if it cannot be read or is not positive.
    """
    bad = BudgetError("--max-memory", f"cannot read {text!r} as a size (write e.g. 8G, 500M, 16GiB)")
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        value = float(text)
    else:
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([a-zA-Z]*)\s*", str(text))
        if not m:
            raise bad
        unit = m.group(2).lower()
        scale = _DECIMAL[unit] if unit in _DECIMAL else _UNITS.get(unit.removesuffix("ib"))
        if scale is None:
            raise bad
        value = float(m.group(1)) * scale
    if not (math.isfinite(value) and value > 0):
        raise BudgetError("--max-memory", f"must be a positive size, got {text!r}")
    return value


def format_bytes(n: float) -> str:
    """A size in binary units, three significant digits ("149 GiB", "2.18 TiB", "512 MiB").

    Parameters
    ----------
    n : float
        Bytes.

    Returns
    -------
    str
    """
    for unit, scale in (("PiB", 2**50), ("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("kiB", 2**10)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n:.0f} B"


def memory_limit(max_memory=None) -> float:
    """The memory a command may plan for.

    Parameters
    ----------
    max_memory : str or float, optional
        --max-memory (see `parse_size`); default `DEFAULT_FRACTION` of `machine_memory()`.

    Returns
    -------
    float
        Bytes.
    """
    return parse_size(max_memory) if max_memory is not None else DEFAULT_FRACTION * machine_memory()


# --------------------------------------------------------------------------- the budget


@dataclass(frozen=True)
class MemoryItem:
    """One array (or group) a command allocates: what it is, the key driving its size and how
    ("100000 rings"), its estimated bytes and the phase of the command in which it is alive."""

    what: str
    key: str
    cause: str
    nbytes: float
    phase: str = "run"


@dataclass(frozen=True)
class Budget:
    """A command's estimated peak memory and work for one design.

    `items` grouped by `phase`; `peak` = `BASELINE` + the largest phase total.  `flops` and
    `seconds` estimate the work (seconds on this machine's measured rates); `samples` and
    `modes` are the simulator's controller samples (all runs) and per-mode chains (0 otherwise).
    `adjustments` are options the budget chose instead of refusing (the simulator's
    output_interval), with a line each in `notes`.
    """

    command: str
    items: tuple[MemoryItem, ...]
    limit: float
    flops: float = 0.0
    seconds: float = 0.0
    samples: int = 0
    modes: int = 0
    adjustments: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def phases(self) -> dict:
        out: dict = {}
        for it in self.items:
            out[it.phase] = out.get(it.phase, 0.0) + it.nbytes
        return out

    @property
    def peak(self) -> float:
        return BASELINE + max(self.phases.values(), default=0.0)

    @property
    def driver(self) -> MemoryItem | None:
        """The largest item of the largest phase (what the refusal names)."""
        phases = self.phases
        if not phases:
            return None
        top = max(phases, key=phases.get)
        return max((it for it in self.items if it.phase == top), key=lambda it: it.nbytes)

    @property
    def fits(self) -> bool:
        return self.peak <= self.limit

    def message(self) -> str:
        """The one line of a refusal.

        Returns
        -------
        str
            What drives the peak, its estimate, the peak and the limit (the key is put first by
            `BudgetError`).
        """
        d = self.driver
        return (
            f"{d.cause} need about {format_bytes(d.nbytes)} for {d.what} (peak {format_bytes(self.peak)} "
            f"for `{self.command}`, limit {format_bytes(self.limit)}; --max-memory raises it)"
        )

    def enforce(self) -> Budget:
        """This budget if it fits the limit, else `BudgetError` naming the driving key.

        Returns
        -------
        Budget
            self.
        """
        if not self.fits:
            raise BudgetError(self.driver.key, self.message())
        return self

    def to_dict(self) -> dict:
        """Plain data (the `budget` entries of `formation check --json`, docs/cli.md).

        Returns
        -------
        dict
            command, peak_bytes, limit_bytes, fits, driver (key and what), phases (bytes), items,
            flops, seconds, samples, modes, adjustments, notes.
        """
        d = self.driver
        return {
            "command": self.command,
            "peak_bytes": self.peak,
            "limit_bytes": self.limit,
            "fits": self.fits,
            "driver": None if d is None else {"key": d.key, "what": d.what, "bytes": d.nbytes},
            "phases": self.phases,
            "items": [asdict(it) for it in self.items],
            "flops": self.flops,
            "seconds": self.seconds,
            "samples": self.samples,
            "modes": self.modes,
            "adjustments": dict(self.adjustments),
            "notes": list(self.notes),
        }


# --------------------------------------------------------------------------- design-only estimates


def dominant_grid_key(M: int, N: int) -> str:
    """The grid key named for an array over the M x N agents: the larger of the two."""
    return "grid.M" if M >= N else "grid.N"


def formation_bytes(M: int, N: int) -> float:
    """The formations of both fields on the M x N agents (model.formation.formation_pair: the
    continuum and the network one, complex, and an outer product being summed): 96 M N."""
    return 2 * 3 * _COMPLEX * float(M) * N


def kernel_matrix_bytes(M: int, fields_alive: int = 1) -> float:
    """The network-exact backstepping matrix T and its inverse (kernels.network_exact, (m+1) x m
    complex each, m = M - 2), with the dense chain and the inverse's work arrays while they are
    formed: 4 complex m x m per field being built, 2 per field already built (measured 3.6)."""
    m = float(M - 2)
    return _COMPLEX * m * m * (4 + 2 * (fields_alive - 1))


def chain_bytes(M: int, N: int, steps: int) -> float:
    """The exact backend's per-mode chains (model.agents.mode_matrices, N complex m x m per field)
    and their exact discretisations, one set per distinct sub-interval length (sim.plant
    ExactBackend.discretisation), with the per-mode list that is stacked: both fields."""
    m = float(M - 2)
    return 2 * _COMPLEX * N * m * m * (1 + steps) + _COMPLEX * N * m * m


def design_budget(design, max_memory=None) -> Budget:
    """What every command but `gains` allocates for a design's agent grid: the loader's own check
    (toolkit.model.loader.parse_design enforces it before `validate` computes on the grid).

    Parameters
    ----------
    design : Design
        A design whose fields have been read (sizes only are used).
    max_memory : str or float, optional
        The limit (`memory_limit`).

    Returns
    -------
    Budget
        Command "load": the formations on the agent grid and the chain's O(M) vectors.
    """
    g = design.grid
    M, N = int(g.M), int(g.N)
    items = (
        MemoryItem("the formations on the agent grid", dominant_grid_key(M, N), f"{M} x {N} agents", formation_bytes(M, N)),
        MemoryItem("the chain's eigenvalues and weights", "grid.M", f"{M} rings", 8.0 * _COMPLEX * M),
    )
    return Budget("load", items, memory_limit(max_memory))
