"""Backstepping kernels k, l (equ-kn1), (equ-ln1) and the delay kernels gamma_n, p_n, eta_n,
q_n (equ-gamman5), (equ-eta5), (equ-rn2), (equ-qn2), for the continuum and for the network.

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

Network (`NetworkKernels`): the same series on the network's exact modes (network.Chain):
sigma_i = lam - 2/h^2 + 2 nu cos(i pi h) replaces c - i^2 pi^2, mu_n = (2 - 2cos(n h_th))/h_th^2
replaces n^2, b_i = 2 h nu sin(i pi (1-h)), and the gains kappa_i come from the discrete
backstepping transformation of the chain (a unit lower-triangular matrix built by the
recursion that discretises k_ss = k_tautau + c k), which shifts every network eigenvalue by
-lam'_h exactly.  `gains_by_residues` gives the same gains by the residue formula, an
independent check.

Both classes evaluate the series through CasADi expressions in (s, tau, dhat, mu), so that
d/d dhat comes from AD (`*_dhat` methods).  Argument order everywhere: (s, tau, n, dhat).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np
import scipy.special as sp

from .entire import i1_over_w, j1_over_w, sin_w_over_w
from .network import Chain, angular_eigenvalues, angular_modes, s_grid, sine_basis
from .series import flux_series, sine_series

__all__ = ["KernelError", "KernelSeries", "Kernels", "NetworkKernels", "series_function"]


class KernelError(ValueError):
    """A kernel was asked for outside its domain or beyond what its series can give."""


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


class _SeriesKernels(ABC):
    """Numeric evaluation of gamma, p, eta, q (and d/d dhat) through CasADi expressions."""

    tol: float

    # --- provided by subclasses ---------------------------------------------------------
    @abstractmethod
    def mu(self, n) -> np.ndarray:
        """Angular eigenvalue of mode n."""

    @property
    @abstractmethod
    def full_series(self) -> KernelSeries:
        """All the modal data the series are built from."""

    def _needs_all_terms(self) -> bool:
        return False

    # --- term selection -----------------------------------------------------------------
    def terms_for(self, kind: str, rate_time: float, mu_min: float) -> int:
        """Fewest terms whose neglected tail is below tol * max(1, |sum|) for every point with
        dhat * x >= rate_time (x = s for gamma, eta; x = s - tau for p, q)."""
        full = self.full_series
        if self._needs_all_terms() or rate_time <= 0.0:
            return full.terms
        coef, sigma = _coefficients(full, kind)
        logmag = np.log(np.abs(coef) + 1e-300) + rate_time * (np.real(sigma) - mu_min)
        mag = np.exp(logmag - logmag.max())
        suffix = np.cumsum(mag[::-1])[::-1]
        ok = np.flatnonzero(suffix <= self.tol * max(1.0, mag.sum()) * np.exp(min(0.0, -logmag.max())))
        if len(ok) == 0:
            raise KernelError(
                f"{kind}: {full.terms} series terms do not reach tol = {self.tol:g} at dhat*x = {rate_time:g}"
            )
        return max(int(ok[0]), 1)

    def series(self, terms: int | None = None) -> KernelSeries:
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
        """gamma_n(s, tau, dhat) (equ-gamman5)."""
        return self._evaluate("gamma", s, tau, n, dhat)

    def p(self, s, tau, n, dhat):
        """p_n(s, tau, dhat) = -d_2 gamma_n(s - tau, 1, dhat); tau < s."""
        return self._evaluate("p", s, tau, n, dhat)

    def eta(self, s, tau, n, dhat):
        """eta_n(s, tau, dhat) (equ-rn2), with eta_n(0, tau) = l(1, tau) (SPEC section 4)."""
        return self._evaluate("eta", s, tau, n, dhat)

    def q(self, s, tau, n, dhat):
        """q_n(s, tau, dhat) = -d_2 eta_n(s - tau, 1, dhat) (equ-qn2); tau < s."""
        return self._evaluate("q", s, tau, n, dhat)

    def gamma_dhat(self, s, tau, n, dhat):
        """d gamma_n / d dhat by CasADi AD."""
        return self._evaluate("gamma", s, tau, n, dhat, derivative=True)

    def p_dhat(self, s, tau, n, dhat):
        return self._evaluate("p", s, tau, n, dhat, derivative=True)

    def eta_dhat(self, s, tau, n, dhat):
        return self._evaluate("eta", s, tau, n, dhat, derivative=True)

    def q_dhat(self, s, tau, n, dhat):
        return self._evaluate("q", s, tau, n, dhat, derivative=True)

    def growth_rate(self, n) -> np.ndarray:
        """Open-loop growth rate of the slowest s-mode of angular mode n: max_i Re sigma_i - mu_n."""
        return float(np.max(np.real(self.full_series.sigma))) - self.mu(n)


def _sine_coefficient(c: complex, i, sign: float) -> np.ndarray:
    """-sign * w sin(sqrt(w^2 - sign c))/sqrt(w^2 - sign c), w = i pi, without cancellation.

    For w^2 >> |c|, sqrt(w^2 - sign c) = w - delta with delta = sign c/(w + sqrt(w^2 - sign c)),
    and sin(i pi - delta) = (-1)^{i+1} sin(delta): evaluating sin of the small delta keeps full
    relative precision where sin of the large argument would lose eps * w / |delta| of it.
    """
    i = np.asarray(i)
    w = i.astype(float) * np.pi
    x = w * w - sign * c
    direct = -sign * w * sin_w_over_w(x)
    root = np.sqrt(x + 0j)
    big = np.abs(x) > 4.0 * abs(c) + 1.0
    delta = sign * c / (w + np.where(big, root, 1.0))
    parity = np.where(i % 2 == 0, 1.0, -1.0)
    stable = sign * w * parity * np.sin(delta) / np.where(big, root, 1.0)
    return np.where(big, stable, direct)


def kappa_closed_form(c: complex, i) -> np.ndarray:
    """kappa_i = -i pi sin(sqrt(i^2 pi^2 - c))/sqrt(i^2 pi^2 - c)."""
    return _sine_coefficient(complex(c), i, 1.0)


def ell_closed_form(c: complex, i) -> np.ndarray:
    """ell_i = i pi sin(sqrt(i^2 pi^2 + c))/sqrt(i^2 pi^2 + c)."""
    return _sine_coefficient(complex(c), i, -1.0)


class Kernels(_SeriesKernels):
    """Continuum kernels for one field with c = lam' (real or complex)."""

    def __init__(self, c: complex, tol: float = 1e-12, max_terms: int = 4000):
        self.c = complex(c)
        self.tol = float(tol)
        self.max_terms = int(max_terms)

    def mu(self, n) -> np.ndarray:
        return np.asarray(n, dtype=float) ** 2

    def k(self, s, tau):
        """k(s, tau) = -c tau I1(sqrt(c(s^2 - tau^2)))/sqrt(...) (equ-kn1, with lam' for lambda)."""
        s, tau = np.broadcast_arrays(np.asarray(s, float), np.asarray(tau, float))
        return -self.c * tau * i1_over_w(self.c * (s**2 - tau**2))

    def l(self, s, tau):
        """l(s, tau) = -c tau J1(sqrt(c(s^2 - tau^2)))/sqrt(...) (equ-ln1)."""
        s, tau = np.broadcast_arrays(np.asarray(s, float), np.asarray(tau, float))
        return -self.c * tau * j1_over_w(self.c * (s**2 - tau**2))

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


class NetworkKernels(_SeriesKernels):
    """Network-exact kernels for one field on the M-ring, N-agent network.

    c is the continuum lam'; the network's reaction is reconstructed as lam = c + beta^2/4.
    `k` and `l` are defined on the grid nodes below the diagonal (tau < s).
    """

    def __init__(self, c: complex, M: int, N: int, tol: float = 1e-12, beta: complex = 0.0):
        self.c_continuum = complex(c)
        self.beta = complex(beta)
        self.M, self.N = int(M), int(N)
        self.tol = float(tol)
        self.chain = Chain(self.c_continuum + self.beta**2 / 4.0, self.beta, self.M)
        self.c = complex(self.chain.lam_prime)

    def _needs_all_terms(self) -> bool:
        return True

    def mu(self, n) -> np.ndarray:
        h_theta = 2.0 * np.pi / self.N
        return (2.0 - 2.0 * np.cos(np.asarray(n, dtype=float) * h_theta)) / h_theta**2

    @cached_property
    def transformation(self) -> np.ndarray:
        """Rows 1..M-1 of the backstepping matrix T (w = T phi on rings 1..M-2, last row: -k).

        Row q+1 from rows q, q-1:  nu T[q+1] = T[q] A - nu T[q-1] - (d - lam'_h) T[q],
        the discrete form of k_ss = k_tautau + lam' k (equ-kn), with A the symmetrised chain.
        """
        ch = self.chain
        m = self.M - 2
        d = ch.lam - 2.0 / ch.h**2
        A = np.diag(np.full(m, d, dtype=complex)) + ch.nu * (np.eye(m, k=1) + np.eye(m, k=-1))
        T = np.zeros((m + 1, m), dtype=complex)
        T[0, 0] = 1.0
        for q in range(m):
            prev = T[q - 1] if q > 0 else 0.0
            T[q + 1] = (T[q] @ A - ch.nu * prev - (d - self.c) * T[q]) / ch.nu
        return T

    @cached_property
    def inverse_transformation(self) -> np.ndarray:
        """Rows of T^{-1} in the same layout (last row: the inverse gains l_q)."""
        T = self.transformation
        m = self.M - 2
        Tinv = np.linalg.inv(T[:m])
        return np.vstack([Tinv, (-T[m]) @ Tinv])

    def _grid_index(self, x, name: str) -> np.ndarray:
        q = np.rint(np.asarray(x, float) * (self.M - 1))
        if np.any(np.abs(q - np.asarray(x, float) * (self.M - 1)) > 1e-9):
            raise KernelError(f"NetworkKernels: {name} must be a grid node s_i = i/(M-1)")
        return q.astype(int)

    def _nodal(self, matrix, s, tau):
        s, tau = np.broadcast_arrays(np.asarray(s, float), np.asarray(tau, float))
        qs, qt = self._grid_index(s, "s"), self._grid_index(tau, "tau")
        if np.any(qt >= qs) and np.any((qt >= qs) & (qt > 0)):
            raise KernelError("NetworkKernels: k and l are defined for tau < s on the grid (no diagonal term)")
        out = np.zeros(s.shape, dtype=complex)
        ok = (qt > 0) & (qt < qs)
        out[ok] = matrix[qs[ok] - 1, qt[ok] - 1] / self.chain.h
        return out

    def k(self, s, tau):
        """Network backstepping kernel: w_q = phi_q - h sum_{p<q} k(s_q, tau_p) phi_p."""
        return self._nodal(-self.transformation, s, tau)

    def l(self, s, tau):
        """Inverse kernel: phi_q = w_q + h sum_{p<q} l(s_q, tau_p) w_p."""
        return self._nodal(self.inverse_transformation, s, tau)

    @cached_property
    def kappa(self) -> np.ndarray:
        """Network gains kappa_i = sum_q k_q sin(i pi q h), from the backstepping matrix."""
        return (-self.transformation[-1]) @ sine_basis(self.M).T

    @cached_property
    def ell(self) -> np.ndarray:
        return self.inverse_transformation[-1] @ sine_basis(self.M).T

    def gains_by_residues(self) -> tuple[np.ndarray, np.ndarray]:
        """(kappa, ell) from b_i kappa_i = -c prod_{j != i}(1 + c/(sigma_i - sigma_j)), and -c for ell."""
        sig, b, c = self.chain.sigma, self.chain.input_gain, self.c
        diff = sig[:, None] - sig[None, :]
        np.fill_diagonal(diff, np.inf)
        kap = -c * np.prod(1.0 + c / diff, axis=1) / b
        ell = -c * np.prod(1.0 - c / diff, axis=1) / b
        return kap, ell

    @cached_property
    def full_series(self) -> KernelSeries:
        i = np.arange(1, self.M - 1)
        return KernelSeries(
            c=self.c,
            wavenumber=i * np.pi,
            sigma=np.asarray(self.chain.sigma, dtype=complex),
            gain=np.asarray(self.kappa, dtype=complex),
            inverse_gain=np.asarray(self.ell, dtype=complex),
            input_gain=np.asarray(self.chain.input_gain, dtype=complex),
        )

    @property
    def grid(self) -> np.ndarray:
        return s_grid(self.M)

    @property
    def modes(self) -> np.ndarray:
        return angular_modes(self.N)

    @property
    def angular_eigenvalues(self) -> np.ndarray:
        return angular_eigenvalues(self.N)
