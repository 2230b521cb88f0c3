"""The resource budgets of `formation check` and `formation gains` (toolkit.model.budget).

check: `check_design` builds, one field at a time, the continuum kernels (at most
`Kernels.max_terms` series terms) and the network-exact kernels, whose backstepping matrix and its
inverse are (m+1) x m complex (m = M - 2) and formed by an m-step recursion over a dense m x m
chain (8 m^3 flops) and an LU inverse; then the kernel peaks of every unstable angular mode
(4 x 401 points of an m-term series per mode) and the two formations on the agent grid.

gains: the kernel norms (continuum kernels only: the grid does not enter), the paper's bounds on a
dense grid and the M1 optimiser; its cost does not depend on the design's sizes (measured 28 MB
and 4-7 s on the reference machine), so it is a constant scaled by the measured rate.  The same
optimum gives the normalised update law its weights b1, b2 (toolkit.proof.normalizer): every
command that builds that law's step (simulate, codegen, roa) pays it once per process
(`weights_items`), unless the design's [conditions] set both.
"""

from __future__ import annotations

import numpy as np

from ..model.budget import (
    Budget,
    MemoryItem,
    dominant_grid_key,
    formation_bytes,
    kernel_matrix_bytes,
    memory_limit,
)
from ..model.machine import machine_rates, slowdown

__all__ = ["check_budget_of", "gains_budget_of", "unstable_mode_bound", "weights_items"]

_GAINS_SECONDS = 7.0  # formation gains on the reference machine (4.3 s lam10-delay2, 7.1 s paper)
_GAINS_BYTES = 60e6  # measured 28 MB above the baseline; ipopt's work arrays vary with the start
_CHECK_SECONDS = 0.06  # the continuum kernels, the report, the formations at M = 51 (measured 0.057 s)
_RECURSION_EFFICIENCY = 0.125  # the recursion's vector-matrix products run at 1/8 of the batched rate


def unstable_mode_bound(design) -> int:
    """How many angular modes |n| <= N/2 can be open-loop unstable: Re lam' - pi^2 - n^2 > 0
    (the continuum rate, an upper bound of the network's), for the field with the larger lam'."""
    top = max(complex(fs.lam_prime).real for fs in design.fields) - np.pi**2
    if top <= 0:
        return 1
    return int(min(design.grid.N // 2 + 1, np.floor(np.sqrt(top)) + 1))


def check_budget_of(design, max_memory=None) -> Budget:
    """The budget of `formation check` (module docstring).

    Parameters
    ----------
    design : Design
        The design.
    max_memory : str or float, optional
        The limit (toolkit.model.budget.memory_limit).

    Returns
    -------
    Budget
        Phase "run": the network-exact kernel matrices of one field and the formations.
    """
    g = design.grid
    M, N = int(g.M), int(g.N)
    m = float(M - 2)
    items = (
        MemoryItem("the network-exact backstepping matrices (m x m complex, m = M - 2)", "grid.M", f"{M} rings",
                   kernel_matrix_bytes(M)),
        MemoryItem("the formations on the agent grid", dominant_grid_key(M, N), f"{M} x {N} agents", formation_bytes(M, N)),
    )
    rates = machine_rates()
    recursion = 2 * 8.0 * m**3
    inverse = 2 * 10.0 * m**3
    peaks = 2 * 2 * 4 * unstable_mode_bound(design) * 401 * m * 40.0
    seconds = (
        _CHECK_SECONDS * slowdown()
        + recursion / (_RECURSION_EFFICIENCY * rates["matvec_flops"])
        + inverse / rates["matmul_flops"]
        + peaks / rates["matvec_flops"]
    )
    return Budget("check", items, memory_limit(max_memory), flops=recursion + inverse + peaks, seconds=seconds)


def gains_budget_of(design, max_memory=None) -> Budget:
    """The budget of `formation gains`: a constant (module docstring).

    Parameters
    ----------
    design : Design
        The design (its sizes do not enter).
    max_memory : str or float, optional
        The limit.

    Returns
    -------
    Budget
    """
    items = (MemoryItem("the kernel norms and the M1 optimiser", "conditions", "the proof's constants", _GAINS_BYTES),)
    seconds = _GAINS_SECONDS * slowdown()
    return Budget("gains", items, memory_limit(max_memory), seconds=seconds)


def weights_items(design, phase: str = "weights") -> tuple[tuple[MemoryItem, ...], float]:
    """What the normalised law's weights b1, b2 cost a command: the gains optimum
    (toolkit.proof.normalizer.certified_optimum), or nothing when [conditions] sets b1 and b2.

    Parameters
    ----------
    design : Design
        The design.
    phase : str
        The phase of the item (the optimum is freed before the run allocates).

    Returns
    -------
    (tuple of MemoryItem, float)
        The optimiser's memory and its seconds on this machine.
    """
    over = design.conditions
    if over.b1 is not None and over.b2 is not None:
        return (), 0.0
    item = MemoryItem("the gains optimum (the normalised law's weights b1, b2)", "conditions", "the proof's constants",
                      _GAINS_BYTES, phase)
    return (item,), _GAINS_SECONDS * slowdown()
