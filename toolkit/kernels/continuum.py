"""Continuum backstepping kernels k, l (equ-kn1), (equ-ln1) and the delay kernels gamma_n, p_n,
eta_n, q_n (equ-gamman5), (equ-eta5), (equ-rn2), (equ-qn2) of the continuum (c = lam').

Continuum (`Kernels`), with c = lam' and x2 = c (s^2 - tau^2):

    k(s, tau) = -c tau I1(sqrt x2)/sqrt x2,     l(s, tau) = -c tau J1(sqrt x2)/sqrt x2,

and the sine coefficients kappa_i = int_0^1 sin(i pi xi) k(1, xi) dxi, ell_i likewise from l,
which have the closed forms

    kappa_i = -i pi sin(sqrt(i^2 pi^2 - c))/sqrt(i^2 pi^2 - c),
    ell_i   =  i pi sin(sqrt(i^2 pi^2 + c))/sqrt(i^2 pi^2 + c).

(Why: backstepping shifts every eigenvalue of the s-operator by -c.  For a diagonal system
with scalar input b_i = 2 i pi (-1)^{i+1} the gain that does so is unique, given by the
residues b_i kappa_i = -c prod_{j != i} (1 + c/(pi^2 (j^2 - i^2))), and the product is
Euler's sine product.  tests/test_kernels.py checks them against quadrature.)  Then

    gamma_n(s, tau) = 2 sum_i exp(dhat (c - n^2 - i^2 pi^2) s) sin(i pi tau) kappa_i,
    eta_n(s, tau)   = 2 sum_i exp(-dhat (n^2 + i^2 pi^2) s) sin(i pi tau) ell_i,
    p_n(s, tau)     = -d_2 gamma_n(s - tau, 1) = sum_i b_i kappa_i exp(dhat (c - n^2 - i^2 pi^2)(s - tau)),
    q_n(s, tau)     = sum_i b_i ell_i exp(-dhat (n^2 + i^2 pi^2)(s - tau)).

The series are evaluated through CasADi expressions in (s, tau, dhat, mu)
(`toolkit.kernels.base.SeriesKernels`), so that d/d dhat comes from AD (`*_dhat` methods).
Argument order everywhere: (s, tau, n, dhat).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.special as sp

from ..exceptions import KernelError
from ..numerics.entire import i1_over_w, j1_over_w, sin_w_over_w
from .base import KernelSeries, SeriesKernels

__all__ = ["Kernels", "ell_closed_form", "kappa_closed_form"]


def _sine_coefficient(c: complex, i, sign: float) -> np.ndarray:
    """-sign * w sin(sqrt(w^2 - sign c))/sqrt(w^2 - sign c), w = i pi, without cancellation.

    For w^2 >> |c|, sqrt(w^2 - sign c) = w - delta with delta = sign c/(w + sqrt(w^2 - sign c)),
    and sin(i pi - delta) = (-1)^{i+1} sin(delta): evaluating sin of the small delta keeps full
    relative precision where sin of the large argument would lose eps * w / |delta| of it.
    """
    i = np.asarray(i)
    w = i.astype(float) * np.pi
    x = w * w - sign * c
    with np.errstate(over="ignore", invalid="ignore"):
        direct = -sign * w * sin_w_over_w(x)
        root = np.sqrt(x + 0j)
        big = np.abs(x) > 4.0 * abs(c) + 1.0
        delta = sign * c / (w + np.where(big, root, 1.0))
        parity = np.where(i % 2 == 0, 1.0, -1.0)
        stable = sign * w * parity * np.sin(delta) / np.where(big, root, 1.0)
        out = np.where(big, stable, direct)
    if not np.all(np.isfinite(out)):
        # sinh(sqrt(|lam'|)) beyond double precision: lam' below about -5e5 or above 5e5
        raise KernelError(f"the kernel gains leave double precision for lam' = {c:.6g} (|lam'| must be below about 5e5)")
    return out


def kappa_closed_form(c: complex, i) -> np.ndarray:
    """kappa_i = -i pi sin(sqrt(i^2 pi^2 - c))/sqrt(i^2 pi^2 - c)."""
    return _sine_coefficient(complex(c), i, 1.0)


def ell_closed_form(c: complex, i) -> np.ndarray:
    """ell_i = i pi sin(sqrt(i^2 pi^2 + c))/sqrt(i^2 pi^2 + c)."""
    return _sine_coefficient(complex(c), i, -1.0)


class Kernels(SeriesKernels):
    """Continuum kernels for one field with c = lam' (real or complex)."""

    def __init__(self, c: complex, tolerance: float = 1e-12, max_terms: int = 4000):
        self.c = complex(c)
        self.tolerance = float(tolerance)
        self.max_terms = int(max_terms)

    def mu(self, n) -> np.ndarray:
        return np.asarray(n, dtype=float) ** 2

    def _bessel_kernel(self, over_w, s, tau) -> np.ndarray:
        """-c tau F(c (s^2 - tau^2)) with F = I1(w)/w (k) or J1(w)/w (l), entire in w^2."""
        s, tau = np.broadcast_arrays(np.asarray(s, float), np.asarray(tau, float))
        return -self.c * tau * over_w(self.c * (s**2 - tau**2))

    def k(self, s, tau):
        # k(s, tau) = -c tau I1(sqrt(c(s^2 - tau^2)))/sqrt(...) (equ-kn1, with lam' for lambda)
        return self._bessel_kernel(i1_over_w, s, tau)

    def l(self, s, tau):
        # l(s, tau) = -c tau J1(sqrt(c(s^2 - tau^2)))/sqrt(...) (equ-ln1)
        return self._bessel_kernel(j1_over_w, s, tau)

    @cached_property
    def kappa(self) -> np.ndarray:
        """kappa_i, i = 1..max_terms (closed form; see module docstring)."""
        return kappa_closed_form(self.c, np.arange(1, self.max_terms + 1))

    @cached_property
    def ell(self) -> np.ndarray:
        return ell_closed_form(self.c, np.arange(1, self.max_terms + 1))

    @cached_property
    def full_series(self) -> KernelSeries:
        i = np.arange(1, self.max_terms + 1)
        w = i * np.pi
        return KernelSeries(
            c=self.c,
            wavenumber=w,
            sigma=self.c - w * w + 0j,
            gain=self.kappa,
            inverse_gain=self.ell,
            input_gain=2.0 * w * np.where(i % 2 == 1, 1.0, -1.0),
        )

    def singular_tail(self, kind: str, mu: float, first: int, extra: int = 200_000) -> tuple[complex, complex]:
        """(T1, T2) = sum_{i > first} c_i / (w_i^2 + zeta)^{1, 2} for the last-cell weights.

        c_i = b_i kappa_i (kind "p") or b_i ell_i (kind "q"); zeta = mu - c for p, mu for q, so
        that w_i^2 + zeta = -(rate of term i).  Summed exactly (closed-form c_i) up to
        first + extra and, beyond, with c_i -> -c and Hurwitz zeta functions: the remainder
        is O(c^2 / (first + extra)^3).

        Parameters
        ----------
        kind : {"p", "q"}
            The flux kernel.
        mu : float
            The angular eigenvalue of the mode.
        first : int
            The last term summed by the series itself.
        extra : int
            Terms summed exactly beyond it before the Hurwitz-zeta remainder.

        Returns
        -------
        (complex, complex)
            T1, T2.
        """
        i = np.arange(first + 1, first + extra + 1)
        w2 = (i * np.pi) ** 2
        sign = np.where(i % 2 == 1, 1.0, -1.0)
        g = kappa_closed_form(self.c, i) if kind == "p" else ell_closed_form(self.c, i)
        ci = 2.0 * np.sqrt(w2) * sign * g
        zeta = mu - self.c if kind == "p" else mu + 0j
        d = w2 + zeta
        t1 = np.sum(ci / d)
        t2 = np.sum(ci / d**2)
        last = first + extra
        r1 = r2 = 0.0
        for r in range(12):
            h1 = sp.zeta(2 * r + 2, last + 1) / np.pi ** (2 * r + 2)
            h2 = sp.zeta(2 * r + 4, last + 1) / np.pi ** (2 * r + 4)
            r1 += (-zeta) ** r * h1
            r2 += (r + 1) * (-zeta) ** r * h2
        return complex(t1 - self.c * r1), complex(t2 - self.c * r2)
