"""The resource budgets of `formation robustness` and of `formation check`'s sampling verdict
(toolkit.model.budget; docs/reliability.md).

One point certificate (toolkit.analysis.certificate) holds, with m = M - 2 follower rings, K
actuator intervals and a delay line of L ~ D/Ts + 2 taps:

* both fields' laws (their network-exact backstepping matrices while they are formed:
  `kernel_matrix_bytes`) and the chain's sine basis (m x m);
* the taps of the actuator nodes, K x (L + 1) doubles per timing (kept with the plant parts'
  cache), and each mode's FIR on the line (L + 1);
* the winding count on a circle of Np = max(256, 2^ceil(log2 8 (L + 1))) points: about
  `GRID_POINT_BYTES` per point (angles, values, the FIR's FFT, the plant's powers, the bad arcs),
  and the (points x modes) and (points x taps) products a block of `winding.ELEMENTS` elements
  at a time (four such blocks alive: `BLOCKS`).  Measured 1.1-1.7 times below this on the
  shipped designs with L from 50 to 10^4 and M to 401 (tests/test_budget.py).

`formation robustness` adds each field's worst mode's certificate and margins: the frequency
grid of max(2^14, Np) points, the true-delay margin's certificates up to D + D (L twice as long),
python-control's disk margins where the mode has at most `CONTROL_STATES` states (dense 2n x 2n
real matrices); with --map (or --out), points^2 certificates over (D, Dh) in [D_lo, D_hi]^2 with
the laws' gains cached per Dh (`DesignLoops`: up to 257 field loops of K x N gains) and the
plant parts per D (up to 4096 of m x 4); with --out, three figures.

Time, measured on the reference machine at a load below 1 (lam12-delay05, paper, lam10-delay2 at
L = 50-1000): a certificate with the laws already built 0.02-0.15 s, 0.01 s + 1.4e-5 s per circle
point (1 + m/200); each field's margins 0.3 s + 0.02 s per tap (1 + m/200) (the crossings of a
loop with L taps are about L, each refined by bisection: lam10-delay2 at L = 502 took 12.9 s); the
figures 1.5 s; all scaled by the measured rate.
"""

from __future__ import annotations

import math

from ..model.budget import (
    FIGURE_BYTES,
    PLOTTING_LIBRARIES,
    Budget,
    MemoryItem,
    kernel_matrix_bytes,
    memory_limit,
)
from ..model.machine import slowdown
from .margins import CONTROL_STATES
from .winding import ELEMENTS

__all__ = ["BLOCKS", "GRID_POINT_BYTES", "certificate_items", "robustness_budget_of", "sampling_budget_of"]

#: Bytes per point of the winding count's circle (module docstring).
GRID_POINT_BYTES = 250.0
#: Blocks of `winding.ELEMENTS` complex numbers alive at once.
BLOCKS = 4
_CERT_SECONDS, _POINT_SECONDS = 0.01, 1.4e-5
_MARGIN_SECONDS, _TAP_SECONDS = 0.3, 0.02
#: python-control, imported for the margins (measured 32 MB of resident memory).
_CONTROL_LIBRARY = 35e6


def _taps(delay: float, sample_time: float) -> float:
    """L: the delay line's taps the loop reads (lags up to floor(D/Ts) + 1, at least 1)."""
    ratio = delay / sample_time
    return math.floor(ratio) + 2.0 if ratio < 2.0**62 else ratio


def _circle(L: float) -> float:
    """The winding count's first grid: max(256, 2^ceil(log2 8 (L + 1)))."""
    return max(256.0, 2.0 ** math.ceil(math.log2(8.0 * (L + 1.0))))


def certificate_items(design, delay: float, sample_time: float, phase: str = "run", *, delay_key: str | None = None,
                      sample_key: str = "simulation.sample_time", circle: float | None = None, label: str = "D/Ts"):
    """What one point certificate allocates (module docstring), and its seconds.

    Parameters
    ----------
    design : Design
        The design.
    delay, sample_time : float
        The true delay D and Ts of the point.
    phase : str
        The items' phase.
    delay_key, sample_key : str
        The keys named when the line's length drives the estimate: delay_key (an option giving
        D) when D exceeds delay.upper, else sample_key (Ts short for its D).
    circle : float, optional
        Points of the largest circle evaluated (default: the count's first grid).
    label : str
        What the delay is, in the items' causes.

    Returns
    -------
    (tuple of MemoryItem, float)
    """
    g = design.grid
    M, K, m = int(g.M), float(g.actuator_nodes - 1), float(g.M - 2)
    L = _taps(delay, sample_time)
    Np = circle if circle is not None else _circle(L)
    line_key = delay_key if delay_key and delay > design.delay.upper else sample_key
    taps = f"{L:.4g} taps of the delay line ({label})"
    items = (
        MemoryItem("the laws' network-exact backstepping matrices and the chain's sine basis", "grid.M",
                   f"{M} rings", kernel_matrix_bytes(M, fields_alive=2) + 8.0 * m * m, phase),
        MemoryItem("the actuator nodes' taps and the modes' FIR on the delay line", line_key, taps,
                   8.0 * K * (L + 1) + 48.0 * (L + 1), phase),
        MemoryItem(f"the winding count on {Np:.4g} points of a circle", line_key, taps,
                   GRID_POINT_BYTES * Np + BLOCKS * 16.0 * ELEMENTS, phase),
    )
    seconds = (_CERT_SECONDS + _POINT_SECONDS * Np * (1 + m / 200)) * slowdown()
    return items, seconds


def _setup_seconds(design) -> float:
    """Building both fields' laws: the network kernels' recursion (as check's) and a fixed part."""
    m = float(design.grid.M - 2)
    return (0.05 + 2 * 8.0 * m**3 / 2e10) * slowdown()


def sampling_budget_of(design, max_memory=None) -> Budget:
    """The budget of `formation check`'s sampling verdict: one certificate at the design's own
    (D, Ts) (toolkit.cli.check.sampling_verdict).

    Parameters
    ----------
    design : Design
        The design.
    max_memory : str or float, optional
        The limit.

    Returns
    -------
    Budget
        Command "sampling", phase "run".
    """
    items, seconds = certificate_items(design, design.delay.true, design.simulation.sample_time)
    return Budget("sampling", items, memory_limit(max_memory), seconds=seconds + _setup_seconds(design))


def robustness_budget_of(design, max_memory=None, *, delay: float | None = None, with_map: bool = False,
                         points: int | None = None, figures: bool = False, sample_time: float | None = None) -> Budget:
    """The budget of `formation robustness` (module docstring).

    Parameters
    ----------
    design : Design
        The design.
    max_memory : str or float, optional
        The limit.
    delay : float, optional
        --delay (default delay.true).
    with_map : bool
        --map.
    points : int, optional
        --points (default 21).
    figures : bool
        --out: the figures (and the map they show).
    sample_time : float, optional
        Ts (default simulation.sample_time).

    Returns
    -------
    Budget
        Phases "point" (the certificates and margins) and "map".
    """
    g = design.grid
    D = float(design.delay.true if delay is None else delay)
    Ts = float(design.simulation.sample_time if sample_time is None else sample_time)
    K, m, N = float(g.actuator_nodes - 1), float(g.M - 2), float(g.N)
    dkey = "--delay" if delay is not None else None
    L = _taps(D, Ts)
    point, cert_s = certificate_items(design, D, Ts, "point", delay_key=dkey)
    margin = max(2.0**14, _circle(L))
    scan, _ = certificate_items(design, 2 * D, Ts, "point", delay_key=dkey, circle=max(margin, _circle(2 * L)),
                                label="2 D/Ts: the delay margin's scan")
    items = [*point[:1], *scan[1:],
             MemoryItem("python-control (the margins)", "--max-memory", "a library", _CONTROL_LIBRARY, "point")]
    n = m + L + 2
    if n <= CONTROL_STATES:
        items.append(MemoryItem("python-control's disk margins (dense real form)", "grid.M", f"{n:.4g} states",
                                12 * 8.0 * (2 * n) ** 2, "point"))
    fields = len({(complex(fs.target.lam), complex(fs.target.beta)) for fs in design.fields})
    margins = (_MARGIN_SECONDS + _TAP_SECONDS * L * (1 + m / 200)) * slowdown()
    seconds = _setup_seconds(design) + (1 + fields) * cert_s + fields * margins
    if with_map or figures:
        P = int(points or 21)
        hi = float(design.delay.upper)
        cert, map_s = certificate_items(design, hi, Ts, "map", sample_key="simulation.sample_time")
        classes = g.N // 2 + 1
        cache = min(257, P * 2) * (K * N + classes * m + g.M) * 16.0 + min(4096, P * classes * 2) * m * 64.0
        Lhi = _taps(hi, Ts)
        items += [*cert,
                  MemoryItem(f"the map's {P} x {P} radii and its caches (gains per Dh, plant parts per D)", "--points",
                             f"{P} points per axis", cache + 8.0 * P * P, "map"),
                  MemoryItem("the actuator nodes' taps of every delay of the map", "simulation.sample_time",
                             f"{P + 32} delays of up to {Lhi:.4g} taps (D/Ts)", (P + 32) * 8.0 * K * (Lhi + 1), "map")]
        seconds += (P * P + P + 16) * map_s
    if figures:
        items.append(MemoryItem("the plotting library and three figures", "--out", "the figures",
                                PLOTTING_LIBRARIES + 3 * FIGURE_BYTES, "figures"))
        seconds += 1.5
    return Budget("robustness", tuple(items), memory_limit(max_memory), seconds=seconds)
