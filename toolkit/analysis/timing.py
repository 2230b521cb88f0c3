"""Where the implemented loop reads its delay line: the taps of one sample (docs/robustness.md §1).

The commands c_k (the modal values Phi_n issued at t_k = k Ts) enter an exact delay line; the
plant sees their hold delayed by the TRUE delay D, and the law reads the actuator state at the
nodes tau_j = j/K (toolkit.sim.delay; SPEC section 3).  Every value the loop uses at sample k is
then a fixed linear combination of past commands c_{k-i}, i >= 0 (a "tap" of lag i):

* the plant over [t_k, t_{k+1}]: the delayed hold S(t - D) is linear (FOH) or constant (ZOH) on
  one piece when D/Ts is an integer, and on two pieces split at the kink t_k + delta Ts otherwise
  (D/Ts = d + delta): `pieces` gives each piece's length and the taps of its start and end
  values (toolkit.numerics.hold.piece_points, hold_taps);
* the actuator state vartheta(tau_j, t_k) = S(t_k - D (1 - tau_j)): `nodes`, the taps of each
  node (lags >= 1 by the loader's rule D/K >= Ts).

The lags are those of the hold rules the simulator's delay line uses (one definition:
toolkit.numerics.hold), so the model and the simulator read the same samples with the same
weights.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..exceptions import AnalysisError
from ..numerics.hold import HOLDS, SNAP, hold_taps, locate_scalar, piece_points

__all__ = ["LoopTiming", "admissible"]


def admissible(delay: float, sample_time: float, K: int) -> bool:
    """The loader's rule for a true delay: D/K >= Ts (the node next to tau = 1 reads a sample
    already issued), which with K >= 1 implies D >= Ts (the delayed FOH is causal).

    Parameters
    ----------
    delay, sample_time : float
        D and Ts.
    K : int
        Actuator intervals.

    Returns
    -------
    bool
    """
    return delay / K >= sample_time * (1.0 - SNAP)


def _lags(taps, k: int = 0) -> tuple[tuple[int, float], ...]:
    """Sample indices relative to sample k as lags (i = k - index)."""
    return tuple((k - i, w) for i, w in taps)


@dataclass(frozen=True)
class LoopTiming:
    """The taps of one sample of the loop for true delay D, sample time Ts, K actuator intervals
    and a hold.

    Attributes
    ----------
    delay, sample_time : float
        D and Ts.
    K : int
        Actuator intervals (nodes tau_j = j/K, j = 0..K-1, read from the line).
    hold : {"foh", "zoh"}
        The hold of the delay line.
    """

    delay: float
    sample_time: float
    K: int
    hold: str = "foh"

    def __post_init__(self):
        if self.hold not in HOLDS:
            raise AnalysisError("hold", f"must be one of {', '.join(HOLDS)}, got {self.hold!r}")
        if not (self.delay > 0 and self.sample_time > 0):
            raise AnalysisError("delay", f"D = {self.delay} and Ts = {self.sample_time} must be positive")
        if not admissible(self.delay, self.sample_time, self.K):
            raise AnalysisError(
                "delay",
                f"D/K = {self.delay / self.K:.4g} s is below the sample time {self.sample_time:g} s "
                "(the loader's rule D/K >= Ts)",
            )

    @cached_property
    def ratio(self) -> tuple[int, float]:
        """(d, delta): D/Ts = d + delta, 0 <= delta < 1 (snapped as the delay line snaps)."""
        return locate_scalar(self.delay / self.sample_time)

    @cached_property
    def pieces(self) -> tuple[tuple[float, tuple, tuple], ...]:
        """The plant step over one sample: (length h, start taps, end taps) per piece, taps as
        ((lag, weight), ...) on c_{k - lag}; one piece when D/Ts is an integer, else two."""
        _, delta = self.ratio
        cuts = (0.0, 1.0) if delta == 0.0 else (0.0, delta, 1.0)
        x0 = -self.delay / self.sample_time  # t_k - D in samples, relative to sample k
        out = []
        for a, b in itertools.pairwise(cuts):
            xs, xe = piece_points(x0 + a, x0 + b, self.hold)
            out.append(((b - a) * self.sample_time, _lags(hold_taps(xs, self.hold)), _lags(hold_taps(xe, self.hold))))
        return tuple(out)

    @cached_property
    def nodes(self) -> tuple[tuple[tuple[int, float], ...], ...]:
        """The taps of vartheta(tau_j, t_k), j = 0..K-1 (the delay line's actuator_state)."""
        tau = np.arange(self.K) / self.K
        return tuple(_lags(hold_taps(-self.delay * (1.0 - t) / self.sample_time, self.hold)) for t in tau)

    @cached_property
    def plant_lags(self) -> tuple[int, ...]:
        """The lags the plant step reads (at most three: d - 1, d, d + 1)."""
        return tuple(sorted({i for _, s, e in self.pieces for i, _ in (*s, *e)}))

    @cached_property
    def L(self) -> int:
        """Length of the shift register [c_{k-1}, ..., c_{k-L}]: the largest lag read (>= 1)."""
        lags = set(self.plant_lags) | {i for t in self.nodes for i, _ in t}
        if min(lags) < 0:
            raise AssertionError("a tap reads a future sample (non-causal)")
        if min(i for t in self.nodes for i, _ in t) < 1:
            raise AssertionError("an actuator node reads the sample being computed")
        return max(max(lags), 1)

    @cached_property
    def node_matrix(self) -> np.ndarray:
        """T[j, i], the weight of lag i in node j, (K, L + 1): the law's history sum over the
        nodes is the FIR f = W^T T on the command line."""
        T = np.zeros((self.K, self.L + 1))
        for j, taps in enumerate(self.nodes):
            for i, w in taps:
                T[j, i] += w
        return T

    @property
    def key(self) -> tuple:
        """What the taps depend on (for caches)."""
        return (self.delay, self.sample_time, self.K, self.hold)

    def node_fir(self, W: np.ndarray) -> np.ndarray:
        """f[i] = sum_j W_j (weight of lag i in node j): the history sum as an FIR, lags 0..L.

        Parameters
        ----------
        W : ndarray
            The law's history gains of one mode, (K,).

        Returns
        -------
        ndarray
            (L + 1,) complex; f[0] = 0 (the nodes read past samples only).
        """
        return np.asarray(W, dtype=complex) @ self.node_matrix
