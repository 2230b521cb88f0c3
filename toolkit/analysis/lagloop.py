"""The same loop as `toolkit.analysis.loopmodel.ModeLoop` with the follower chain in its exact
sine eigenbasis (docs/robustness.md §1.3): the structured form the certificate works on.

phi_q = r^q e_q symmetrises the chain; its exact modes are the discrete sines (Chain.sigma,
Chain.input_gain, sine_basis), so per mode

    xi_{k+1} = rho * xi_k + sum_i g[:, i] c_{k-i},   y_k = Cxi . xi_k + sum_i f[i] c_{k-i},

rho_l = exp((sigma_l - mu_n) Ts), g from the exact scalar FOH/ZOH discretisation of every piece
(psi0, psi1 of toolkit.control.operators), Cxi the law's plant term on the sine modes and f the
law's history FIR on the command line (`LoopTiming.node_fir`).  With the command filter F the loop
transfer (command in, command issued out) is

    G(z) = F(z) [Cxi (z - rho)^{-1} g(z) + f(z)],   g(z) = sum_i g_i z^{-i},

and, by the matrix determinant lemma (the law closes the loop through one row),

    det(zI - A_cl) = z^L prod_l (z - rho_l) prod_f (z - pi_f) (1 - G(z)).

The plant part does not depend on Dh: it is cached per (chain, mu, timing).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..control.operators import psi_numpy
from ..model.network import Chain
from .loopmodel import CommandFilterModel, FieldLoop, _with_filter
from .timing import LoopTiming

__all__ = ["LagLoop", "plant_part"]


def plant_part(fl: FieldLoop, j: int, timing: LoopTiming) -> tuple[np.ndarray, np.ndarray]:
    """(rho, g): the chain's sine modes over one sample, xi_{k+1} = rho xi_k + sum g[:, c] c_{k -
    plant_lags[c]}, exact for the hold (FOH: start weight b h psi1(lam h), end weight
    b h psi0(lam h), the scalar form of foh_discretisation).  Independent of Dh; cached."""
    ch = fl.network.chain
    return _plant_part(complex(ch.lam), complex(ch.beta), ch.M, round(fl.mu(j), 12), timing)


@lru_cache(maxsize=4096)
def _plant_part(lam: complex, beta: complex, M: int, mu: float, timing: LoopTiming):
    ch = Chain(lam, beta, M)
    rate = np.asarray(ch.sigma, dtype=complex) - mu
    b = np.asarray(ch.input_gain, dtype=complex)
    col = {i: c for c, i in enumerate(timing.plant_lags)}
    rho = np.ones(rate.size, dtype=complex)
    g = np.zeros((rate.size, len(col)), dtype=complex)
    for h, start, end in timing.pieces:
        Eh = np.exp(rate * h)
        p0, p1 = psi_numpy(rate * h)  # (e^z - 1 - z)/z^2, (e^z (z - 1) + 1)/z^2
        g *= Eh[:, None]
        rho *= Eh
        for i, w in start:
            g[:, col[i]] += w * b * h * p1
        for i, w in end:
            g[:, col[i]] += w * b * h * p0
    rho.setflags(write=False)
    g.setflags(write=False)
    return rho, g


@dataclass(frozen=True)
class LagLoop:
    """One mode's loop in the chain's sine eigenbasis (module docstring).

    Attributes
    ----------
    rho : ndarray
        (m,) the plant's discrete poles.
    g : ndarray
        (m, len(plant_lags)) the input taps on the plant's lags.
    Cxi : ndarray
        (m,) the law's plant term.
    f : ndarray
        (L + 1,) the law's history FIR (f[0] = 0).
    plant_lags : tuple of int
        The lags the plant reads.
    sample_time : float
        Ts.
    filt : CommandFilterModel or None
        The command filter ("safe") or None ("paper").
    """

    rho: np.ndarray
    g: np.ndarray
    Cxi: np.ndarray
    f: np.ndarray
    plant_lags: tuple
    sample_time: float
    filt: CommandFilterModel | None = None

    @classmethod
    def build(cls, fl: FieldLoop, j: int, timing: LoopTiming, filt: CommandFilterModel | None = None) -> LagLoop:
        """The loop of FFT index j of a field at the timing's (D, Ts, K, hold)."""
        rho, g = plant_part(fl, j, timing)
        return cls(rho, g, fl.sine_output(j), timing.node_fir(fl.history(j)), timing.plant_lags, timing.sample_time,
                   filt)

    @property
    def m(self) -> int:
        return self.rho.size

    @property
    def L(self) -> int:
        return self.f.size - 1

    @property
    def residues(self) -> np.ndarray:
        """a[l, c] = Cxi_l g[l, c]: the plant term of G is sum_c z^{-lag_c} sum_l a[l, c]/(z - rho_l)."""
        return self.Cxi[:, None] * self.g

    @property
    def open_loop_poles(self) -> np.ndarray:
        """The broken loop's poles other than the L at z = 0: the plant's and the filter's."""
        fp = self.filt.poles if self.filt is not None else np.zeros(0, dtype=complex)
        return np.concatenate([self.rho, fp])

    def taps_by_lag(self) -> np.ndarray:
        """The input taps by lag, (m, L + 1) (zero off the plant's lags)."""
        full = np.zeros((self.m, self.L + 1), dtype=complex)
        full[:, list(self.plant_lags)] = self.g
        return full

    def dense_closed(self) -> np.ndarray:
        """The closed-loop matrix of this form, dense: the reference of the dense eigen-solve
        (tests, benchmarks); the certificate never forms it."""
        m, L = self.m, self.L
        n = m + L
        g = self.taps_by_lag()
        A = np.zeros((n, n), dtype=complex)
        A[:m, :m] = np.diag(self.rho)
        A[:m, m:] = g[:, 1:]
        A[m + 1 :, m : m + L - 1] = np.eye(L - 1)
        B = np.zeros((n, 1), dtype=complex)
        B[:m, 0] = g[:, 0]
        B[m, 0] = 1.0
        C = np.zeros((1, n), dtype=complex)
        C[0, :m] = self.Cxi
        C[0, m:] = self.f[1:]
        if self.filt is not None:
            A, B, C = _with_filter(A, B, C, self.filt)
        return A + B @ C

    def loop_response(self, z) -> np.ndarray:
        """G(z) at arbitrary points, every term, directly (the certificate has the FFT form).

        Parameters
        ----------
        z : array_like
            Points of the complex plane (not at a pole).

        Returns
        -------
        ndarray
            G(z), the shape of z.
        """
        z = np.asarray(z, dtype=complex)
        zi = 1.0 / z.ravel()
        fir = np.polynomial.polynomial.polyval(zi, self.f)
        inv = 1.0 / (z.ravel()[:, None] - self.rho[None, :])
        plant = np.zeros(zi.shape, dtype=complex)
        for c, i in enumerate(self.plant_lags):
            plant += zi**i * (inv @ self.residues[:, c])
        G = fir + plant
        if self.filt is not None:
            G = G * self.filt.response(z.ravel())
        return G.reshape(z.shape)
