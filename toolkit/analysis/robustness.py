"""The robustness map: the spectral radius of the implemented loop over a grid of true delays
D in [D_lo, D_hi] and fixed estimates Dh in [D_lo, D_hi], and the true delays each fixed estimate
stabilises (docs/robustness.md §6).  It is the target that adaptation must reach: a fixed Dh that
stabilises the true D is the least an estimate must find.

Every point is a `toolkit.sampled_loop_certificate`; along a column (one D, the loop's size fixed)
Newton starts from the roots found at the previous Dh (continuation), the law's gains are
computed once per Dh and the plant's part once per D.  Points with D/K < Ts break the loader's rule and are left out
(NaN; null in JSON).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..exceptions import AnalysisError
from ..model.design import Design
from .certificate import point_arguments, sampled_loop_certificate
from .loopmodel import DesignLoops
from .timing import admissible

__all__ = ["RobustnessMap", "robustness_map", "stable_delays"]


@dataclass(frozen=True)
class RobustnessMap:
    """The spectral radius over (true D, fixed Dh).

    Attributes
    ----------
    design : str
        The design's name.
    sample_time : float
        Ts.
    implementation : str
        "paper" or "safe".
    delays : tuple of float
        The true delays (columns).
    estimates : tuple of float
        The fixed estimates (rows).
    spectral_radius : ndarray
        (len(estimates), len(delays)); NaN where D/K < Ts.
    dhat : float
        The estimate of `stable_delays`.
    stable_delays : tuple of (float, float)
        The intervals of true delays that Dh = dhat stabilises, ends refined by bisection.
    seconds : float
        Wall time.
    counts : dict
        Certificates computed.
    """

    design: str
    sample_time: float
    implementation: str
    delays: tuple
    estimates: tuple
    spectral_radius: np.ndarray
    dhat: float
    stable_delays: tuple
    seconds: float = 0.0
    counts: dict = field(default_factory=dict)

    @property
    def stable(self) -> np.ndarray:
        """r < 1 per point (False where inadmissible)."""
        with np.errstate(invalid="ignore"):
            return np.nan_to_num(self.spectral_radius, nan=np.inf) < 1.0

    def to_dict(self) -> dict:
        """Plain data: the `map` and `stable_delays` of `formation robustness --map --json`.

        Returns
        -------
        dict
            {"map": {delays, estimates, spectral_radius (rows: estimates; null where
            inadmissible)}, "stable_delays": [[lo, hi], ...], "dhat", "seconds"}.
        """
        rows = [[None if not math.isfinite(v) else float(v) for v in row] for row in self.spectral_radius]
        return {
            "map": {"delays": list(self.delays), "estimates": list(self.estimates), "spectral_radius": rows},
            "stable_delays": [[lo, hi] for lo, hi in self.stable_delays],
            "dhat": self.dhat,
            "seconds": self.seconds,
        }


def _grid(design: Design, values, points: int) -> np.ndarray:
    if values is not None:
        return np.asarray(values, dtype=float)
    if not (isinstance(points, int) and points >= 2):
        raise AnalysisError("points", f"must be an integer >= 2, got {points!r}")
    return np.linspace(design.delay.lower, design.delay.upper, points)


def robustness_map(design: Design, delays=None, estimates=None, points: int = 21, sample_time=None,
                   implementation=None, dhat=None, *, hold: str = "foh", kernels: str = "network",
                   rtol: float = 1e-6, refine: int = 8) -> RobustnessMap:
    """The spectral radius over a grid of (true D, fixed Dh), and the true delays Dh = dhat
    stabilises.

    Parameters
    ----------
    design : Design
        The design.
    delays, estimates : array_like, optional
        The grids of D and Dh (default: `points` values spanning [delay.lower, delay.upper]).
    points : int
        Grid size when a grid is not given.
    sample_time : float, optional
        Ts (default simulation.sample_time).
    implementation : {"paper", "safe"}, optional
        Default: the design's control.implementation.
    dhat : float, optional
        The estimate of `stable_delays` (default delay.true).
    hold : {"foh", "zoh"}
        The hold.
    kernels : {"network", "continuum"}
        The law's kernel family.
    rtol : float
        Relative tolerance of each radius.
    refine : int
        Bisection steps at each end of a stable interval.

    Returns
    -------
    RobustnessMap
    """
    t0 = time.perf_counter()
    dl = design.delay
    _, dh0, Ts, impl = point_arguments(design, dl.true, dl.true if dhat is None else dhat, sample_time, implementation)
    Ds, Dhs = _grid(design, delays, points), _grid(design, estimates, points)
    for key, grid in (("delays", Ds), ("estimates", Dhs)):
        if grid.ndim != 1 or grid.size < 1 or not np.all(np.isfinite(grid)) or np.any(grid <= 0):
            raise AnalysisError(key, "must be a non-empty list of positive numbers")
    loops = DesignLoops(design, kernels)
    K = loops.K
    R = np.full((Dhs.size, Ds.size), np.nan)
    count = 0
    for b, D in enumerate(Ds):  # along Dh at a fixed D the loop's size is fixed: its roots move smoothly
        if not admissible(D, Ts, K):
            continue
        guesses: dict = {}
        for a, dh in enumerate(Dhs):
            c = sampled_loop_certificate(design, D, dh, Ts, impl, hold=hold, rtol=rtol, loops=loops, guesses=guesses)
            R[a, b] = c.spectral_radius
            count += 1
    intervals, n2 = stable_delays(design, dh0, Ds, Ts, impl, hold=hold, loops=loops, rtol=rtol, refine=refine)
    return RobustnessMap(design.name, Ts, impl, tuple(map(float, Ds)), tuple(map(float, Dhs)), R, dh0,
                         intervals, time.perf_counter() - t0, {"certificates": count + n2})


def stable_delays(design: Design, dhat: float, delays, sample_time: float, implementation: str, *,
                  hold: str = "foh", loops: DesignLoops | None = None, rtol: float = 1e-6,
                  refine: int = 8) -> tuple[tuple, int]:
    """The intervals of true delays that the fixed estimate dhat stabilises: the stable runs of
    the grid, each end moved by bisection towards the stability boundary (refine steps).

    Parameters
    ----------
    design : Design
        The design.
    dhat : float
        The fixed estimate.
    delays : array_like
        The grid of true delays (increasing).
    sample_time : float
        Ts.
    implementation : {"paper", "safe"}
        The implementation.
    hold : {"foh", "zoh"}
        The hold.
    loops : DesignLoops, optional
        Reused static data.
    rtol : float
        Relative tolerance of each radius.
    refine : int
        Bisection steps per end.

    Returns
    -------
    (tuple of (float, float), int)
        The intervals [lo, hi] and the number of certificates computed.
    """
    loops = loops or DesignLoops(design)
    Ds = np.sort(np.asarray(delays, dtype=float))
    count = [0]

    def stable(D: float) -> bool | None:
        if not admissible(D, sample_time, loops.K):
            return None
        count[0] += 1
        return sampled_loop_certificate(design, D, dhat, sample_time, implementation, hold=hold, rtol=rtol,
                                        loops=loops).stable

    flags = [stable(D) for D in Ds]

    def edge(inside: float, outside: float) -> float:
        for _ in range(refine):
            mid = 0.5 * (inside + outside)
            if stable(mid):
                inside = mid
            else:
                outside = mid
        return inside

    out = []
    i = 0
    while i < len(Ds):
        if not flags[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(Ds) and flags[j + 1]:
            j += 1
        if i == 0:
            lo = Ds[i]
        elif flags[i - 1] is None:  # the loader's limit D = K Ts lies between
            lo = loops.K * sample_time * (1 + 1e-12)
            lo = lo if stable(lo) else edge(Ds[i], lo)
        else:
            lo = edge(Ds[i], Ds[i - 1])
        hi = Ds[j] if j == len(Ds) - 1 else edge(Ds[j], Ds[j + 1])
        out.append((float(lo), float(hi)))
        i = j + 1
    return tuple(out), count[0]
