"""The resource budget of `formation codegen`, and of the compile a simulation needs when the
controller is not in the cache yet (toolkit.model.budget).

The generated C is mostly the controller's constants on the agent and actuator grids, so its size
follows the grid: fitted on 12 sizes of the `step` variant (M 51-401, N 50-400, K 25-400, real
kernels) to within 2.2 % as

    c_bytes = 276 k + 66 m^2 + 171 M N + 57.4 N K + 11.4 m K + 8.15 N^2      (m = M - 2)

and 1.6-1.7 times that with complex kernels, 1.1 times with beta != 0 (measured: complex-spiral,
paper); the other variants are smaller (law 0.46, gains 0.20 of the step), so the step's size
bounds them.  The C work array (`sz_w` doubles) fits, within 0.5 %, 1182 + 2.76 M N + 22.2 N K
+ 101 m (x 1.64 complex).  Measured costs of that C: generating it, 16 MB + 10 c_bytes of Python
(the MX graph and CasADi's code generator; 0.9-1.4 times the measured peaks); compiling it at -O3,
30 MB + 145 c_bytes for gcc (182 MB at 1.04 MB of C, 709 MB at 4.93 MB), and 6.5 s (c / 1.04 MB)^1.9
on the reference machine (the whole codegen measured 9.3 s and 141 s).  Complex kernels cost gcc
more per byte, and not in proportion to the size: complex-spiral's grids measured 180 MB at
0.476 MB of C (21 x 16, K = 21), 422 MB at 0.970 MB (31 x 24, K = 51) and 250 MB at 1.14 MB
(41 x 32, K = 41), i.e. 190-400 bytes per byte above 30 MB, so the estimate takes 30 MB + 420 c_bytes
(1.0-2.0 times those); their compiles took 7.2, 26.3 and 15.1 s, 2-5 times the real-kernel formula,
which is taken 4 times.
"""

from __future__ import annotations

from ..model.budget import Budget, MemoryItem, kernel_matrix_bytes, memory_limit
from ..model.machine import slowdown

__all__ = ["c_bytes_estimate", "codegen_budget_of", "compile_items", "work_doubles_estimate"]


def _complex_kernels(design) -> bool:
    return any(complex(fs.lam_prime).imag != 0 or complex(fs.target.beta).imag != 0 for fs in design.fields)


def _factor(design) -> float:
    if _complex_kernels(design):
        return 1.8
    return 1.2 if any(complex(fs.target.beta) != 0 for fs in design.fields) else 1.05


def _sizes(design) -> tuple[float, float, float, float]:
    """M, N, K (actuator intervals) and m = M - 2, the sizes the fits below are written in."""
    g = design.grid
    M, N, K = float(g.M), float(g.N), float(g.actuator_nodes - 1)
    return M, N, K, M - 2


def _grid_key(design) -> str:
    """The key of the largest term of the C size."""
    M, N, K, m = _sizes(design)
    terms = {"grid.M": 66.0 * m * m + 11.4 * m * K, "grid.N": 171.0 * M * N + 8.15 * N * N,
             "grid.actuator_nodes": 57.4 * N * K}
    return max(terms, key=terms.get)


def c_bytes_estimate(design) -> float:
    """Bytes of the generated C of the controller step (module docstring).

    Parameters
    ----------
    design : Design
        The design.

    Returns
    -------
    float
    """
    M, N, K, m = _sizes(design)
    base = 276e3 + 66 * m * m + 171 * M * N + 57.4 * N * K + 11.4 * m * K + 8.15 * N * N
    return _factor(design) * base


def work_doubles_estimate(design) -> float:
    """sz_w of the generated step: the doubles of the C work array (module docstring).

    Parameters
    ----------
    design : Design
        The design.

    Returns
    -------
    float
    """
    M, N, K, m = _sizes(design)
    return (1.8 if _complex_kernels(design) else 1.05) * (1182 + 2.76 * M * N + 22.2 * N * K + 101 * m)


def compile_items(design, build: bool = True, phase: str = "generate") -> tuple[tuple[MemoryItem, ...], float]:
    """What generating (and compiling) the controller costs: items and seconds.

    Parameters
    ----------
    design : Design
        The design.
    build : bool
        Count the C compiler too (in the same phase: the generator's memory is still resident
        while gcc runs).
    phase : str
        The phase of the generator's items.

    Returns
    -------
    (tuple of MemoryItem, float)
        The generator's Python memory (both fields' kernel matrices, the MX graph, the C text),
        the C work arrays, gcc's memory; and the estimated seconds.
    """
    g = design.grid
    c = c_bytes_estimate(design)
    key, mb = _grid_key(design), c / 1e6
    cause = f"{g.M} x {g.N} agents, {g.actuator_nodes} actuator nodes"
    items = [
        MemoryItem("the controller's backstepping matrices (both fields)", "grid.M", f"{g.M} rings",
                   kernel_matrix_bytes(g.M, fields_alive=2), phase),
        MemoryItem(f"the controller's CasADi graph and its generated C (about {mb:.3g} MB)", key, cause,
                   16e6 + 10 * c, phase),
        MemoryItem("the C step's work arrays (sz_w doubles)", key, cause, 8 * work_doubles_estimate(design), phase),
    ]
    scale = slowdown()
    seconds = (2.0 + 0.7 * mb) * scale
    if build:
        cplx = _complex_kernels(design)
        per_byte = 420.0 if cplx else 145.0
        items.append(MemoryItem(f"the C compiler on {mb:.3g} MB of generated C", key, cause, 30e6 + per_byte * c, phase))
        seconds += (4.0 if cplx else 1.0) * 6.5 * (mb / 1.04) ** 1.9 * scale
    return tuple(items), seconds


def codegen_budget_of(design, build: bool = True, max_memory=None) -> Budget:
    """The budget of `formation codegen`.

    Parameters
    ----------
    design : Design
        The design.
    build : bool
        Compile too (not --no-build).
    max_memory : str or float, optional
        The limit (toolkit.model.budget.memory_limit).

    Returns
    -------
    Budget
        Phase "generate" (with the compiler's memory); seconds of both.
    """
    items, seconds = compile_items(design, build)
    return Budget("codegen", items, memory_limit(max_memory), seconds=seconds)
