"""What every delay kernel is built from: the modal data (`KernelSeries`) and the numeric
evaluation of gamma_n, p_n, eta_n, q_n and their d/d dhat through CasADi expressions
(`SeriesKernels`, the common base of the continuum kernels `toolkit.kernels.continuum.Kernels`
and the network-exact ones `toolkit.kernels.network_exact.NetworkKernels`).

    gamma_n(s, tau) = 2 sum_i exp(dhat (sigma_i - mu_n) s) sin(i pi tau) kappa_i,
    eta_n(s, tau)   = 2 sum_i exp(dhat (sigma_i - c - mu_n) s) sin(i pi tau) ell_i,
    p_n(s, tau)     = sum_i b_i kappa_i exp(dhat (sigma_i - mu_n)(s - tau)),
    q_n(s, tau)     = sum_i b_i ell_i exp(dhat (sigma_i - c - mu_n)(s - tau)),

(equ-gamman5), (equ-eta5), (equ-rn2), (equ-qn2) with the continuum's sigma_i = c - i^2 pi^2,
mu_n = n^2.  d/d dhat comes from AD.  Argument order everywhere: (s, tau, n, dhat).
"""


from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..exceptions import KernelError
from .series import flux_series, sine_series

__all__ = ["KERNEL_ARGUMENTS", "KernelSeries", "SeriesKernels", "series_function"]


@dataclass(frozen=True)
class KernelSeries:
    """The modal data every delay kernel is built from (continuum or network-exact)."""

    c: complex  # the lam' the kernels remove (target shift)
    wavenumber: np.ndarray  # i pi
    sigma: np.ndarray  # s-operator eigenvalues (n-independent part)
    gain: np.ndarray  # kappa_i
    inverse_gain: np.ndarray  # ell_i
    input_gain: np.ndarray  # b_i

    @property
    def terms(self) -> int:
        return len(self.sigma)

    @property
    def complex_valued(self) -> bool:
        arrays = (self.sigma, self.gain, self.inverse_gain, self.input_gain)
        return any(np.any(np.imag(a) != 0) for a in arrays) or complex(self.c).imag != 0

    def truncated(self, terms: int) -> KernelSeries:
        t = min(terms, self.terms)
        return KernelSeries(
            self.c, self.wavenumber[:t], self.sigma[:t], self.gain[:t], self.inverse_gain[:t], self.input_gain[:t]
        )


# kind -> (shape, coefficient, shifted by c)
_KINDS = {
    "gamma": ("sine", "gain", False),
    "eta": ("sine", "inverse_gain", True),
    "p": ("flux", "gain", False),
    "q": ("flux", "inverse_gain", True),
}


def _coefficients(series: KernelSeries, kind: str) -> tuple[np.ndarray, np.ndarray]:
    shape, which, shifted = _KINDS[kind]
    g = getattr(series, which)
    coef = 2.0 * g if shape == "sine" else series.input_gain * g
    sigma = series.sigma - (series.c if shifted else 0.0)
    return coef, sigma


def series_function(series: KernelSeries, kind: str, derivative: bool = False) -> ca.Function:
    """CasADi Function (s, tau, dhat, mu) -> (re, im) of one kernel (or its d/d dhat by AD)."""
    coef, sigma = _coefficients(series, kind)
    s, tau, dhat, mu = (ca.SX.sym(n) for n in ("s", "tau", "dhat", "mu"))
    if _KINDS[kind][0] == "sine":
        expr = sine_series(s, tau, dhat, mu, sigma, coef, series.wavenumber)
    else:
        expr = flux_series(s - tau, dhat, mu, sigma, coef)
    parts = expr.parts((1, 1))
    if derivative:
        parts = [ca.jacobian(p, dhat) for p in parts]
    return ca.Function(f"{kind}{'_dhat' if derivative else ''}_{series.terms}", [s, tau, dhat, mu], parts)


#: The numpydoc sections every kernel evaluation shares (appended to each one's summary).
KERNEL_ARGUMENTS = """

    Parameters
    ----------
    s, tau : array_like
        Points in [0, 1]; tau < s for p and q, which are singular at tau = s.
    n : array_like of int
        Angular mode numbers (the angular eigenvalue is `mu(n)`).
    dhat : array_like
        Delay estimates, > 0.

    Returns
    -------
    ndarray
        Complex values in the broadcast shape of the arguments.
    """


#: The numpydoc sections of k and l (the nodal kernels of the backstepping transformation).
_NODAL_ARGUMENTS = """

    Parameters
    ----------
    s, tau : array_like
        Points of the triangle 0 <= tau <= s <= 1 (network kernels: grid nodes, tau < s).

    Returns
    -------
    ndarray
        Complex values in the broadcast shape of s and tau.
    """


class SeriesKernels(ABC):
    """Numeric evaluation of gamma, p, eta, q (and d/d dhat) through CasADi expressions."""

    tolerance: float  # the series tolerance (the design's grid.tolerance)

    # --- provided by subclasses ---------------------------------------------------------
    @abstractmethod
    def mu(self, n) -> np.ndarray:
        """Angular eigenvalue of mode n.

        Parameters
        ----------
        n : array_like of int
            Angular mode numbers.

        Returns
        -------
        ndarray
            mu_n (n^2 in the continuum, (2 - 2 cos(n h_theta))/h_theta^2 on the network).
        """

    @abstractmethod
    def k(self, s, tau):
        """(equ-kn1)"""

    @abstractmethod
    def l(self, s, tau):
        """(equ-ln1)"""

    k.__doc__ = "The backstepping kernel k(s, tau) (equ-kn1): w = phi - int_0^s k phi dtau." + _NODAL_ARGUMENTS
    l.__doc__ = "The inverse kernel l(s, tau) (equ-ln1): phi = w + int_0^s l w dtau." + _NODAL_ARGUMENTS

    @property
    @abstractmethod
    def full_series(self) -> KernelSeries:
        """All the modal data the series are built from."""

    def _needs_all_terms(self) -> bool:
        return False

    # --- term selection -----------------------------------------------------------------
    def terms_for(self, kind: str, rate_time: float, mu_min: float) -> int:
        """Fewest series terms whose neglected tail is below tolerance * max(1, |sum|).

        Parameters
        ----------
        kind : {"gamma", "eta", "p", "q"}
            The kernel.
        rate_time : float
            The least dhat * x over the points (x = s for gamma, eta; x = s - tau for p, q).
        mu_min : float
            The least angular eigenvalue over the points.

        Returns
        -------
        int
            The number of terms (all of them for the network kernels).
        """
        full = self.full_series
        if self._needs_all_terms() or rate_time <= 0.0:
            return full.terms
        coef, sigma = _coefficients(full, kind)
        logmag = np.log(np.abs(coef) + 1e-300) + rate_time * (np.real(sigma) - mu_min)
        mag = np.exp(logmag - logmag.max())
        suffix = np.cumsum(mag[::-1])[::-1]
        ok = np.flatnonzero(suffix <= self.tolerance * max(1.0, mag.sum()) * np.exp(min(0.0, -logmag.max())))
        if len(ok) == 0:
            raise KernelError(
                f"{kind}: {full.terms} series terms do not reach tolerance = {self.tolerance:g} at dhat*x = {rate_time:g}"
            )
        return max(int(ok[0]), 1)

    def series(self, terms: int | None = None) -> KernelSeries:
        """The modal data, truncated to `terms` terms.

        Parameters
        ----------
        terms : int, optional
            How many terms (default: all).

        Returns
        -------
        KernelSeries
        """
        return self.full_series if terms is None else self.full_series.truncated(terms)

    # --- evaluation ---------------------------------------------------------------------
    def _evaluate(self, kind: str, s, tau, n, dhat, derivative: bool = False) -> np.ndarray:
        s, tau, n, dhat = np.broadcast_arrays(
            np.asarray(s, float), np.asarray(tau, float), np.asarray(n), np.asarray(dhat, float)
        )
        shape = s.shape
        mu = self.mu(n)
        x = s if _KINDS[kind][0] == "sine" else s - tau
        if _KINDS[kind][0] == "flux" and np.any(x <= 0):
            raise KernelError(f"{kind}(s, tau) is singular at tau = s and defined for tau < s only")
        if np.any(dhat <= 0):
            raise KernelError(f"{kind}: dhat must be positive")
        positive = (x * dhat)[x * dhat > 0]
        rate_time = float(positive.min()) if positive.size == x.size and x.size else 0.0
        terms = self.terms_for(kind, rate_time, float(np.min(mu)) if mu.size else 0.0)
        cache = self.__dict__.setdefault("_functions", {})
        if (kind, terms, derivative) not in cache:
            cache[(kind, terms, derivative)] = series_function(self.series(terms), kind, derivative)
        fn = cache[(kind, terms, derivative)]
        flat = [a.reshape(1, -1) for a in (s, tau, dhat, mu)]
        npts = flat[0].shape[1]
        if npts == 0:
            return np.zeros(shape, dtype=complex)
        re, im = fn.map(npts)(*flat)
        return (np.asarray(re) + 1j * np.asarray(im)).reshape(shape)

    def gamma(self, s, tau, n, dhat):
        return self._evaluate("gamma", s, tau, n, dhat)

    def p(self, s, tau, n, dhat):
        return self._evaluate("p", s, tau, n, dhat)

    def eta(self, s, tau, n, dhat):
        return self._evaluate("eta", s, tau, n, dhat)

    def q(self, s, tau, n, dhat):
        return self._evaluate("q", s, tau, n, dhat)

    def gamma_dhat(self, s, tau, n, dhat):
        return self._evaluate("gamma", s, tau, n, dhat, derivative=True)

    def p_dhat(self, s, tau, n, dhat):
        return self._evaluate("p", s, tau, n, dhat, derivative=True)

    def eta_dhat(self, s, tau, n, dhat):
        return self._evaluate("eta", s, tau, n, dhat, derivative=True)

    def q_dhat(self, s, tau, n, dhat):
        return self._evaluate("q", s, tau, n, dhat, derivative=True)

    for _fn, _summary in (
        (gamma, "gamma_n(s, tau, dhat) (equ-gamman5)."),
        (p, "p_n(s, tau, dhat) = -d_2 gamma_n(s - tau, 1, dhat) (equ-rn2); tau < s."),
        (eta, "eta_n(s, tau, dhat) (equ-eta5), with eta_n(0, tau) = l(1, tau) (SPEC section 4)."),
        (q, "q_n(s, tau, dhat) = -d_2 eta_n(s - tau, 1, dhat) (equ-qn2); tau < s."),
        (gamma_dhat, "d gamma_n / d dhat, by CasADi AD."),
        (p_dhat, "d p_n / d dhat, by CasADi AD; tau < s."),
        (eta_dhat, "d eta_n / d dhat, by CasADi AD."),
        (q_dhat, "d q_n / d dhat, by CasADi AD; tau < s."),
    ):
        _fn.__doc__ = _summary + KERNEL_ARGUMENTS
    del _fn, _summary

    def growth_rate(self, n) -> np.ndarray:
        """Open-loop growth rate of the slowest s-mode of each angular mode.

        Parameters
        ----------
        n : array_like of int
            The modes whose rate max_i Re sigma_i - mu_n is wanted.

        Returns
        -------
        ndarray or float
            Per second; positive where the mode is open-loop unstable.
        """
        return float(np.max(np.real(self.full_series.sigma))) - self.mu(n)
