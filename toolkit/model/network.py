"""The agent network: M rings along s times N agents around, central differences (equ-disu).

Rings i = 0..M-1 sit at s_i = i h, h = 1/(M-1); ring 0 and ring M-1 are leaders.
Agents j = 0..N-1 sit at theta_j = -pi + 2 pi j / N (N distinct agents, SPEC section 1).

Around the cylinder the network's Laplacian is circulant, so in angular Fourier
coordinates every mode n is an independent chain along s.  Per mode, a follower
obeys

    du_i/dt = a u_{i+1} + b u_{i-1} + (lam - 2/h^2 - mu_n) u_i,
    a = 1/h^2 + beta/(2h),  b = 1/h^2 - beta/(2h),  mu_n = (2 - 2 cos(n h_theta)) / h_theta^2.

The discrete analogue of phi = exp(beta s/2) u (equ-phi) is phi_i = r^i u_i with
r = sqrt(a/b): it makes the chain symmetric, with off-diagonal nu = sqrt(a b).
The symmetric chain's eigenvectors are sin(l pi s_i), l = 1..M-2 (the discrete
sine transform), with eigenvalues sigma_l - mu_n,

    sigma_l = lam - 2/h^2 + 2 nu cos(l pi h)      -> lam' - l^2 pi^2 as h -> 0,

and the leader at s = 1 enters mode l with gain 2 h nu sin(l pi (1-h)).  These are
the network's exact modes (SPEC section 8).  Angular mode numbers follow numpy's
FFT order (`numpy.fft.fftfreq(N, 1/N)`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
import scipy.sparse as sps

__all__ = [
    "Chain",
    "angular_eigenvalues",
    "angular_modes",
    "from_angular_modes",
    "s_grid",
    "sine_basis",
    "theta_grid",
    "to_angular_modes",
]


def s_grid(M: int) -> np.ndarray:
    """Ring positions s_i = i/(M-1), i = 0..M-1 (leaders included)."""
    return np.linspace(0.0, 1.0, M)


def theta_grid(N: int) -> np.ndarray:
    """Agent angles theta_j = -pi + 2 pi j/N, j = 0..N-1."""
    return -np.pi + 2.0 * np.pi * np.arange(N) / N


def angular_modes(N: int) -> np.ndarray:
    """Angular Fourier mode numbers n in numpy FFT order."""
    return np.rint(np.fft.fftfreq(N, 1.0 / N)).astype(int)


def angular_eigenvalues(N: int) -> np.ndarray:
    """mu_n = (2 - 2 cos(n h_theta))/h_theta^2: the ring Laplacian's eigenvalues (-> n^2)."""
    h_theta = 2.0 * np.pi / N
    return (2.0 - 2.0 * np.cos(angular_modes(N) * h_theta)) / h_theta**2


@lru_cache(maxsize=16)
def _phase_cached(N: int) -> np.ndarray:
    out = np.where(angular_modes(N) % 2 == 0, 1.0, -1.0)
    out.setflags(write=False)
    return out


def _phase(N: int) -> np.ndarray:
    # exp(-j n pi) = (-1)^n: the grid starts at theta = -pi, not 0 (computed once per N: the
    # simulator converts at every sample)
    return _phase_cached(N)


def to_angular_modes(values, axis: int = -1) -> np.ndarray:
    """Fourier coefficients v_n with v(theta_j) = sum_n v_n exp(j n theta_j)."""
    values = np.asarray(values)
    N = values.shape[axis]
    shape = [1] * values.ndim
    shape[axis] = N
    return np.fft.fft(values, axis=axis) / N * _phase(N).reshape(shape)


def from_angular_modes(coeffs, axis: int = -1) -> np.ndarray:
    """Inverse of `to_angular_modes`."""
    coeffs = np.asarray(coeffs)
    N = coeffs.shape[axis]
    shape = [1] * coeffs.ndim
    shape[axis] = N
    return np.fft.ifft(coeffs * _phase(N).reshape(shape) * N, axis=axis)


def sine_basis(M: int) -> np.ndarray:
    """psi[l-1, q-1] = sin(l pi q h) for modes l and interior rings q = 1..M-2."""
    m = M - 2
    idx = np.arange(1, m + 1)
    return np.sin(np.pi * np.outer(idx, idx) / (M - 1))


@dataclass(frozen=True)
class Chain:
    """One field's network along s: the follower chain shared by every angular mode."""

    lam: complex
    beta: complex
    M: int

    @property
    def h(self) -> float:
        return 1.0 / (self.M - 1)

    @property
    def a(self) -> complex:
        """Coupling of ring i to ring i+1."""
        return 1.0 / self.h**2 + self.beta / (2.0 * self.h)

    @property
    def b(self) -> complex:
        """Coupling of ring i to ring i-1."""
        return 1.0 / self.h**2 - self.beta / (2.0 * self.h)

    @property
    def r(self) -> complex:
        """Discrete exp(beta h / 2): phi_i = r^i (u_i - ubar_i) symmetrises the chain."""
        return np.sqrt(complex(self.a) / complex(self.b))

    @property
    def nu(self) -> complex:
        """Off-diagonal of the symmetrised chain: a/r = b r, a square root of a b (-> 1/h^2)."""
        return complex(self.b) * self.r

    @cached_property
    def weights(self) -> np.ndarray:
        """r^i for rings i = 0..M-1 (discrete exp(beta s / 2))."""
        return self.r ** np.arange(self.M)

    @property
    def lam_prime(self) -> complex:
        """The network's effective lam': lam - 2/h^2 + 2 nu (-> lam - beta^2/4)."""
        return self.lam - 2.0 / self.h**2 + 2.0 * self.nu

    @property
    def diffusion(self) -> complex:
        """nu h^2: the symmetrised chain's diffusion coefficient (-> 1)."""
        return self.nu * self.h**2

    @cached_property
    def sigma(self) -> np.ndarray:
        """Eigenvalues sigma_l, l = 1..M-2, of the symmetrised chain without mu_n."""
        ell = np.arange(1, self.M - 1)
        return self.lam - 2.0 / self.h**2 + 2.0 * self.nu * np.cos(ell * np.pi * self.h)

    @cached_property
    def input_gain(self) -> np.ndarray:
        """b_l = 2 h nu sin(l pi (1 - h)): how the leader at s = 1 drives mode l."""
        ell = np.arange(1, self.M - 1)
        return 2.0 * self.h * self.nu * np.sin(ell * np.pi * (1.0 - self.h))

    @cached_property
    def eigen_transform(self) -> np.ndarray:
        """S (m x m): xi = S e, xi_l = 2 h sum_q sin(l pi q h) r^q e_q, the sine coefficients of
        phi_q = r^q e_q on the follower rings q = 1..M-2 (the chain's exact modes).  S A_n S^{-1}
        = diag(sigma_l - mu_n), S (a e_{M-2}) = b_l r^{M-1} (`input_gain`, `weights`)."""
        return 2.0 * self.h * sine_basis(self.M) * self.weights[1:-1][None, :]

    @cached_property
    def eigen_inverse(self) -> np.ndarray:
        """S^{-1} (m x m): e_q = r^{-q} sum_l sin(l pi q h) xi_l (the sine basis is its own inverse
        up to 2h)."""
        return sine_basis(self.M) / self.weights[1:-1][:, None]

    @property
    def eigen_condition(self) -> float:
        """The condition number of `eigen_transform` (2h psi^2 = I): the spread max/min |r^q| over
        the follower rings, |r|^(M-3) or its inverse (1 for beta = 0)."""
        w = np.abs(self.weights[1:-1])
        return float(w.max() / w.min())

    def mode_matrix(self, mu: float) -> np.ndarray:
        """Dense (M-2)x(M-2) matrix of the unsymmetrised follower chain for eigenvalue mu."""
        m = self.M - 2
        A = np.diag(np.full(m, self.lam - 2.0 / self.h**2 - mu, dtype=complex))
        A += np.diag(np.full(m - 1, self.a, dtype=complex), 1)
        A += np.diag(np.full(m - 1, self.b, dtype=complex), -1)
        return A

    def steady_state(self, mu: float, left, right) -> np.ndarray:
        """Exact steady state of the chain for angular eigenvalue mu (all M rings).

        Solves a u_{i+1} + (lam - 2/h^2 - mu) u_i + b u_{i-1} = 0 with u_0 = left,
        u_{M-1} = right.  Singular chains (resonance) are rejected at design load, see design.validate.
        """
        import scipy.linalg as sla

        m = self.M - 2
        ab = np.zeros((3, m), dtype=complex)
        ab[0, 1:] = self.a
        ab[1, :] = self.lam - 2.0 / self.h**2 - mu
        ab[2, :-1] = self.b
        rhs = np.zeros(m, dtype=complex)
        rhs[0] -= self.b * left
        rhs[-1] -= self.a * right
        interior = sla.solve_banded((1, 1), ab, rhs)
        return np.concatenate([[left], interior, [right]])

    def operator(self, N: int) -> sps.csr_matrix:
        """Sparse follower dynamics on interior rings x N agents (row-major: ring, agent).

        Returns (A, B0, B1): du/dt = A u + B0 u_leader0 + B1 u_leader1 for complex
        or real fields alike (the matrices are complex only when beta is).
        """
        m = self.M - 2
        h_theta = 2.0 * np.pi / N
        I_N = sps.identity(N, format="csr")
        ring = sps.diags([np.ones(N - 1), -2.0 * np.ones(N), np.ones(N - 1)], [-1, 0, 1], format="lil")
        ring[0, N - 1] = 1.0
        ring[N - 1, 0] = 1.0
        ring = ring.tocsr() / h_theta**2
        chain = sps.diags(
            [np.full(m - 1, self.b), np.full(m, self.lam - 2.0 / self.h**2), np.full(m - 1, self.a)],
            [-1, 0, 1],
            format="csr",
        )
        A = sps.kron(chain, I_N) + sps.kron(sps.identity(m), ring)
        e0 = sps.csr_matrix(([self.b], ([0], [0])), shape=(m, 1))
        e1 = sps.csr_matrix(([self.a], ([m - 1], [0])), shape=(m, 1))
        return A.tocsr(), sps.kron(e0, I_N).tocsr(), sps.kron(e1, I_N).tocsr()
