"""Network-exact kernels (SPEC section 8): the series of `toolkit.kernels.base` on the agent
network's exact modes (toolkit.model.network.Chain).

sigma_i = lam - 2/h^2 + 2 nu cos(i pi h) replaces c - i^2 pi^2, mu_n = (2 - 2cos(n h_th))/h_th^2
replaces n^2, b_i = 2 h nu sin(i pi (1-h)), and the gains kappa_i come from the discrete
backstepping transformation of the chain (a unit lower-triangular matrix built by the recursion
that discretises k_ss = k_tautau + c k, (equ-kn)), which shifts every network eigenvalue by
-lam'_h exactly.  `NetworkKernels.gains_by_residues` gives the same gains by the residue formula,
an independent check.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from ..exceptions import KernelError
from ..model.network import Chain, angular_eigenvalues, angular_modes, s_grid, sine_basis
from .base import KernelSeries, SeriesKernels

__all__ = ["NetworkKernels"]


class NetworkKernels(SeriesKernels):
    """Network-exact kernels for one field on the M-ring, N-agent network.

    c is the continuum lam'; the network's reaction is reconstructed as lam = c + beta^2/4.
    `k` and `l` are defined on the grid nodes below the diagonal (tau < s).
    """

    def __init__(self, c: complex, M: int, N: int, tolerance: float = 1e-12, beta: complex = 0.0):
        self.c_continuum = complex(c)
        self.beta = complex(beta)
        self.M, self.N = int(M), int(N)
        self.tolerance = float(tolerance)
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
        # Network backstepping kernel: w_q = phi_q - h sum_{p<q} k(s_q, tau_p) phi_p. (grid nodes, tau < s)
        return self._nodal(-self.transformation, s, tau)

    def l(self, s, tau):
        # Inverse kernel: phi_q = w_q + h sum_{p<q} l(s_q, tau_p) w_p. (grid nodes, tau < s)
        return self._nodal(self.inverse_transformation, s, tau)

    @cached_property
    def kappa(self) -> np.ndarray:
        """Network gains kappa_i = sum_q k_q sin(i pi q h), from the backstepping matrix."""
        return (-self.transformation[-1]) @ sine_basis(self.M).T

    @cached_property
    def ell(self) -> np.ndarray:
        return self.inverse_transformation[-1] @ sine_basis(self.M).T

    def gains_by_residues(self) -> tuple[np.ndarray, np.ndarray]:
        """The gains by the residue formula, an independent check of `kappa`, `ell`.

        Returns
        -------
        (ndarray, ndarray)
            kappa, ell (M-2 each) from b_i kappa_i = -c prod_{j != i}(1 + c/(sigma_i - sigma_j)),
            and likewise with -c for ell.
        """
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
