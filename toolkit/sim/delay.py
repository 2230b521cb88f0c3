"""The unknown input delay: an exact delay line of controller samples, its hold, and the actuator
state the controller measures (SPEC section 3, (equ-phi)-(initial-vartheta)).

The controller issues samples S_k at t_k = k Ts (the plant input U_k and its modal, scaled form
Phi_k).  Before the switch nothing was commanded: S_k = 0 for k < 0.  The held signal is

* "foh" (first-order hold, default): S(t) = (1 - a) S_k + a S_{k+1}, t = (k + a) Ts, 0 <= a < 1,
  i.e. piecewise linear through the samples, continuous, S(t) = 0 for t <= -Ts.  The first
  interval [-Ts, 0] ramps from the pre-switch value 0 to S_0.
* "zoh" (zero-order hold): S(t) = S_k on [t_k, t_{k+1}), S(t) = 0 for t < 0.

`hold_before` replaces the pre-switch value 0 by a held command S_{-1} (the one that kept the
initial formation's leaders in place): then S(t) = S_{-1} for t <= -Ts (FOH) or t < 0 (ZOH).

The plant receives S(t - D) with the TRUE delay D, which the controller never sees.  With the FOH,
S(t - D) on [t, t + Ts] needs the sample at t - D + Ts <= t (D >= Ts, enforced by the design
loader), so the delayed FOH is causal: physically a causal FOH whose own lag of one sample is
counted in D.

Actuator state.  vartheta(tau, t) = S(t + D (tau - 1)) (SPEC section 3) is a measured state: the
delay line returns it on the controller's grid tau_j = j/K, j = 0..K-1 (the node tau = 1 is the
controller's own output, solved for implicitly).  The values are the hold's own interpolation of
the samples (linear for FOH, piecewise constant for ZOH); no other interpolation is involved.  The
controller reads vartheta as piecewise linear in tau, which is exact for the FOH whenever the grid
is aligned with the samples (D/K a multiple of Ts).  Nodes must lie at or before t - Ts
(D/K >= Ts): a node inside the current sample interval would need the sample being computed.
"""

from __future__ import annotations

import math

import numpy as np

from ..exceptions import DelayError
from ..numerics.hold import HOLDS, SNAP, hold_taps, locate, piece_points

__all__ = ["HOLDS", "DelayLine", "kink_fraction"]


def kink_fraction(delay: float, sample_time: float) -> float | None:
    """Where the delayed hold S(t - D) kinks (FOH) or jumps (ZOH) inside each sample [t_k, t_k + Ts]:
    at t_k + a Ts with a = frac(D/Ts), the place `DelayLine.breakpoints` splits the plant's step.

    Parameters
    ----------
    delay : float
        D [s], positive.
    sample_time : float
        Ts [s], positive.

    Returns
    -------
    float or None
        a in (0, 1); None when D/Ts is a whole number (to within the line's snap, 1e-9 of a sample):
        the held input is then linear (or constant) over every sample.
    """
    x = delay / sample_time
    a = x - math.floor(x)
    return a if SNAP < a < 1.0 - SNAP else None


class DelayLine:
    """Samples of named channels at t_k = k Ts, k = 0, 1, ..., with their hold.

    channels: name -> number of values per sample (N agents or N modes)."""

    def __init__(self, channels: dict[str, int], sample_time: float, capacity: int, hold: str = "foh"):
        if hold not in HOLDS:
            raise ValueError(f"hold must be one of {HOLDS}, got {hold!r}")
        if not sample_time > 0:
            raise ValueError(f"sample_time must be positive, got {sample_time}")
        self.Ts = float(sample_time)
        self.hold = hold
        self.count = 0
        # row j + 1 holds sample j; row 0 is the pre-switch sample S_{-1} = 0
        self._data = {name: np.zeros((capacity + 2, n), dtype=complex) for name, n in channels.items()}

    def hold_before(self, values: dict) -> None:
        """The pre-switch sample S_{-1} of every channel (default 0), held for all earlier times;
        before the first `push` only."""
        if self.count:
            raise DelayError("the pre-switch sample is set before the first sample")
        for name, arr in self._data.items():
            arr[0] = values[name]

    def push(self, values: dict) -> None:
        """Append sample k = count for every channel."""
        for name, arr in self._data.items():
            if self.count + 1 >= arr.shape[0]:
                raise DelayError(f"delay line full ({arr.shape[0] - 2} samples)")
            arr[self.count + 1] = values[name]
        self.count += 1

    def _locate(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Sample index k and fraction a with t = (k + a) Ts, snapped to sample times
        (toolkit.numerics.hold.locate)."""
        return locate(np.asarray(t, dtype=float) / self.Ts)

    def value(self, name: str, t) -> np.ndarray:
        """The held signal S(t) (shape t.shape + (n,)): the hold's weights on the samples
        (toolkit.numerics.hold.hold_taps), vectorised over t."""
        if np.isscalar(t):
            return self._value_at(name, float(t))
        k, a = self._locate(t)
        data = self._data[name]
        if self.hold == "zoh":
            self._check(np.max(k))
            return data[np.clip(k, -1, None) + 1]
        hi = np.where(a > 0, k + 1, k)
        self._check(np.max(hi))
        k0 = np.clip(k, -1, None) + 1
        k1 = np.clip(k + 1, -1, None) + 1
        a = np.where(k < -1, 0.0, a)[..., None]
        return (1.0 - a) * data[k0] + a * data[np.minimum(k1, data.shape[0] - 1)]

    def _value_at(self, name: str, t: float) -> np.ndarray:
        """`value` at one time (the loop's hot path): sum of weight x sample over `hold_taps`
        (a sample before t = 0 is the zero row 0)."""
        taps = hold_taps(t / self.Ts, self.hold)
        data = self._data[name]
        if taps[-1][0] < -1:
            return data[0]
        self._check(taps[-1][0])
        if len(taps) == 1:
            return data[taps[0][0] + 1]
        (k0, w0), (k1, w1) = taps
        return w0 * data[max(k0, -1) + 1] + w1 * data[k1 + 1]

    def _check(self, k_max: int) -> None:
        if k_max >= self.count:
            raise DelayError(f"needs sample {k_max}, only {self.count} computed (non-causal request)")

    def segment(self, name: str, ta: float, tb: float) -> tuple[np.ndarray, np.ndarray]:
        """End values (w0, w1) of the held signal on [ta, tb], linear in between (no breakpoint
        inside, see `breakpoints`): FOH the values at the ends, ZOH the held value twice
        (toolkit.numerics.hold.piece_points)."""
        xa, xb = piece_points(ta, tb, self.hold)
        if xa == xb:
            v = self.value(name, xa)
            return v, v
        return self.value(name, xa), self.value(name, xb)

    def breakpoints(self, ta: float, tb: float, delay: float) -> list[float]:
        """[ta, ..., tb]: the plant times where the delayed signal S(t - delay) has a kink (FOH) or
        a jump (ZOH) strictly inside (ta, tb), i.e. t = t_j + delay, with the ends."""
        k_lo, _ = self._locate(ta - delay)
        inner = []
        for j in range(int(k_lo), int(k_lo) + int(np.ceil((tb - ta) / self.Ts)) + 2):
            t = j * self.Ts + delay
            if ta + SNAP * self.Ts < t < tb - SNAP * self.Ts:
                inner.append(t)
        return [ta, *inner, tb]

    def actuator_state(self, name: str, t: float, delay: float, K: int) -> np.ndarray:
        """vartheta(tau_j, t) = S(t - delay (1 - tau_j)), tau_j = j/K, j = 0..K-1: (K, n)."""
        tau = np.arange(K) / K
        times = t - delay * (1.0 - tau)
        return self.value(name, times)
