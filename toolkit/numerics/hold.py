"""The hold of a sampled signal: which samples it reads at a time, with which weights.

A controller issues samples S_k at t_k = k Ts; before the switch nothing was commanded (S_k = 0
for k < 0).  The held signal at t = x Ts (x in samples, `locate`: x = k + a, 0 <= a < 1, snapped
to the integer within SNAP) is

* "foh" (first-order hold): S(x Ts) = (1 - a) S_k + a S_{k+1}, linear between the samples;
* "zoh" (zero-order hold): S(x Ts) = S_k.

`hold_taps` returns those (sample index, weight) pairs; `piece_points` says where the start and
end values of a piece [xa, xb] without a break inside are read (FOH: at its ends, the signal is
linear there; ZOH: both at the midpoint, the signal is constant there).  The simulator's delay
line (toolkit.sim.delay.DelayLine) reads its samples by these rules, and the model of the
implemented loop (toolkit.analysis.timing) turns them into the taps of its shift register: one
definition of the hold for both.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["HOLDS", "SNAP", "hold_taps", "locate", "locate_scalar", "piece_points"]

HOLDS = ("foh", "zoh")
#: A time this close (relative, at least 1 sample) to a sample time is that sample time.
SNAP = 1e-9


def locate(x) -> tuple[np.ndarray, np.ndarray]:
    """Sample index k and fraction a with x = k + a, 0 <= a < 1, snapped to the nearest integer
    when within SNAP * max(1, |x|).

    Parameters
    ----------
    x : array_like
        Times in samples (t / Ts).

    Returns
    -------
    (ndarray of int, ndarray of float)
        k and a, both of x's shape.
    """
    x = np.asarray(x, dtype=float)
    r = np.rint(x)
    near = np.abs(x - r) < SNAP * np.maximum(1.0, np.abs(x))
    k = np.where(near, r, np.floor(x)).astype(int)
    return k, np.where(near, 0.0, x - k)


def locate_scalar(x: float) -> tuple[int, float]:
    """`locate` for one time (the simulator's hot path; the same arithmetic).

    Parameters
    ----------
    x : float
        A time in samples.

    Returns
    -------
    (int, float)
        k and a with x = k + a, 0 <= a < 1 (a = 0 when x is within SNAP of k).
    """
    r = round(x)
    if abs(x - r) < SNAP * max(1.0, abs(x)):
        return int(r), 0.0
    k = math.floor(x)
    return int(k), x - k


def hold_taps(x: float, hold: str) -> tuple[tuple[int, float], ...]:
    """The held signal at t = x Ts as weights on the samples: S(x Ts) = sum_i w_i S_{k_i}.

    Parameters
    ----------
    x : float
        The time in samples (t / Ts).
    hold : {"foh", "zoh"}
        The hold.

    Returns
    -------
    tuple of (int, float)
        (k, 1 - a) and, when a > 0, (k + 1, a) for the FOH; ((k, 1.0),) for the ZOH.  Sample
        indices may be negative: those samples are zero (nothing commanded before t = 0).
    """
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    k, a = locate_scalar(x)
    if hold == "zoh" or a == 0.0:
        return ((k, 1.0),)
    return ((k, 1.0 - a), (k + 1, a))


def piece_points(xa: float, xb: float, hold: str) -> tuple[float, float]:
    """Where a piece [xa, xb] of the held signal (no sample time strictly inside) reads its start
    and end values, so that the signal on the piece is linear between them.

    Parameters
    ----------
    xa, xb : float
        The piece's ends (times, in any unit: the points are returned in the same unit).
    hold : {"foh", "zoh"}
        The hold.

    Returns
    -------
    (float, float)
        (xa, xb) for the FOH; the midpoint twice for the ZOH (constant on the piece).
    """
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
    if hold == "zoh":
        mid = 0.5 * (xa + xb)
        return mid, mid
    return xa, xb
