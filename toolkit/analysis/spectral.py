"""The spectral radius of one mode's closed loop by the argument principle
(toolkit.analysis.winding), without an eigen-solver (docs/robustness.md §4).

Newton from a guess (continuation in a map), certified by one count n_out(|z*| (1 + rtol)) = 0;
otherwise bracketing and bisection of n_out in log R, then Newton from the point of the inner
circle where |chi| is smallest, certified by one count.  A root z* of chi is an eigenvalue, so
r >= |z*|; the count certifies r <= |z*| (1 + rtol).

Round-off floor: the delay line's nilpotent block, perturbed by eps, has eigenvalues of modulus
eps^(1/L) (0.942 for L = 500): radii below (1e-13)^(1/L) are reported as that floor, since
neither this method nor a dense eigen-solve resolves them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .lagloop import LagLoop
from .winding import WindingError, chi, count_outside, newton_root, winding

__all__ = ["Radius", "nilpotent_floor", "round_off_bound", "spectral_radius"]


@dataclass(frozen=True)
class Radius:
    """The spectral radius of one loop.

    Attributes
    ----------
    r : float
        max |eig(A_cl)| (to the requested relative tolerance).
    z : complex or None
        A dominant eigenvalue (None when the radius was only bracketed, or is the floor).
    counts : int
        Winding counts used.
    method : str
        How it was certified ("newton+count", "bracket+newton+count", "bisection+newton",
        "bisection (plant pole)", "bisection", "below floor", "dense fallback").
    """

    r: float
    z: complex | None
    counts: int
    method: str

    def rate(self, sample_time: float) -> float:
        """-ln(r)/Ts: the decay rate per second (negative: growth).

        Parameters
        ----------
        sample_time : float
            Ts.

        Returns
        -------
        float
        """
        return -math.log(self.r) / sample_time


def nilpotent_floor(loop: LagLoop, eps: float = 1e-13) -> float:
    """eps^(1/L): below this radius the delay line's eigenvalues are round-off.

    Parameters
    ----------
    loop : LagLoop
        The mode's loop.
    eps : float
        The perturbation's size.

    Returns
    -------
    float
    """
    return eps ** (1.0 / max(loop.L, 1))


def round_off_bound(loop: LagLoop, z: complex) -> float:
    """How far a root z of chi can move when every term of G is perturbed by its round-off:
    4 eps |F(z)| sum |terms(z)| / |chi'(z)| (first order).  Kernels like exp(a Dh) make the terms
    huge while chi stays O(1): then the radius is not resolved in double precision (the paper's
    design, docs/robustness.md).

    Parameters
    ----------
    loop : LagLoop
        The mode's loop.
    z : complex
        A root of chi.

    Returns
    -------
    float
    """
    idx = np.arange(loop.f.size, dtype=float)
    az = abs(z)
    terms = float(np.abs(loop.f) @ (az**-idx))
    for col, i in enumerate(loop.plant_lags):
        terms += float(np.sum(np.abs(loop.residues[:, col]) / np.abs(z - loop.rho))) * az ** (-float(i))
    if loop.filt is not None:
        terms *= abs(complex(loop.filt.response(np.array([z]))[0]))
    _, d = chi(loop, z, derivative=True)
    slope = abs(complex(d[0]))
    return math.inf if slope == 0 else 4 * np.finfo(float).eps * terms / slope


def spectral_radius(loop: LagLoop, rtol: float = 1e-7, guess: complex | None = None, start: float | None = None,
                    floor: float | None = None, stats: dict | None = None) -> Radius:
    """max |eig(A_cl)| of one mode's loop, certified by counts (module docstring).

    Parameters
    ----------
    loop : LagLoop
        The mode's loop.
    rtol : float
        Relative tolerance of r.
    guess : complex, optional
        A root near the dominant one (continuation).
    start : float, optional
        A radius to start the bracketing from.
    floor : float, optional
        Radii below it are reported as it (default `nilpotent_floor`).
    stats : dict, optional
        Counters, incremented.

    Returns
    -------
    Radius
        r is NaN (method "unresolved") when roots crowd the circle.
    """
    counts = [0]
    floor = nilpotent_floor(loop) if floor is None else floor

    def n_out(R, deflate=()):
        counts[0] += 1
        return count_outside(loop, R, stats, deflate)

    def certified(z):
        if z is None or abs(z) <= floor:
            return False
        roots = (z,)
        if abs(z.imag) > 1e-12 * abs(z) and abs(chi(loop, np.conj(z))[0]) < 1e-9:
            roots = (z, np.conj(z))
        return n_out(abs(z) * (1 + rtol), roots) == 0

    def newton_at_min(R):
        try:
            _, zmin = winding(loop, R, return_min=True)
        except WindingError:
            return None
        return newton_root(loop, zmin)

    if guess is not None:
        z = newton_root(loop, guess)
        if certified(z):
            return Radius(abs(z), z, counts[0], "newton+count")
    u0 = math.log(start) if start else 0.0
    step = max(loop.sample_time, 1e-6)
    try:
        if n_out(math.exp(u0)) > 0:
            lo, hi = u0, u0 + step
            while n_out(math.exp(hi)) > 0:
                lo, step = hi, 2 * step
                hi += step
        else:
            hi, lo = u0, u0 - step
            while n_out(math.exp(lo)) == 0:
                hi, step = lo, 2 * step
                lo = max(lo - step, math.log(floor))
                if lo <= math.log(floor) and n_out(floor) == 0:
                    return Radius(floor, None, counts[0], "below floor")
        tried = False
        while hi - lo > rtol:
            if not tried and hi - lo < 1e-3:
                tried = True
                z = newton_at_min(math.exp(lo))
                if z is not None and math.exp(lo) * (1 - rtol) <= abs(z) and certified(z):
                    return Radius(abs(z), z, counts[0], "bracket+newton+count")
            mid = 0.5 * (lo + hi)
            if n_out(math.exp(mid)) > 0:
                lo = mid
            else:
                hi = mid
    except WindingError:
        return Radius(float("nan"), None, counts[0], "unresolved")
    r = math.exp(0.5 * (lo + hi))
    z = newton_at_min(math.exp(lo))
    if z is not None and abs(abs(z) - r) <= 2 * rtol * r:
        return Radius(abs(z), z, counts[0], "bisection+newton")
    poles = loop.open_loop_poles
    if poles.size and abs(np.max(np.abs(poles)) - r) <= 2 * rtol * r:  # a decoupled open-loop pole
        p = complex(poles[np.argmax(np.abs(poles))])
        return Radius(abs(p), p, counts[0], "bisection (open-loop pole)")
    return Radius(r, None, counts[0], "bisection")
