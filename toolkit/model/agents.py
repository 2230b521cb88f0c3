"""The agent network of one field as the plant sees it: the M x N network (equ-disu) with the
field's TARGET parameters, its leaders on rings 0 and M-1 (equ-bdu), (bnd-U), (equ-bdz),
(equ-bdz1), its exact steady state and its per-angular-mode chains.  The simulator's backends
(toolkit.sim.plant), the analysis of the implemented loop and the model export all start here.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sps

from ..numerics.discretise import foh_discretisation
from .design import Design, FieldParams, FieldSpec
from .formation import network_formation
from .network import Chain, angular_eigenvalues, theta_grid

__all__ = ["FieldNetwork", "field_networks", "initial_positions"]


@dataclass(frozen=True)
class FieldNetwork:
    """One field's agent network with its target parameters (equ-disu)."""

    name: str
    complex_valued: bool
    params: FieldParams
    M: int
    N: int

    @cached_property
    def chain(self) -> Chain:
        return Chain(self.params.lam, self.params.beta, self.M)

    @property
    def m(self) -> int:
        """Number of follower rings."""
        return self.M - 2

    @cached_property
    def theta(self) -> np.ndarray:
        return theta_grid(self.N)

    @cached_property
    def leader0(self) -> np.ndarray:
        """Ring 0: f(theta_j) (not delayed)."""
        return self._physical(self.params.profile("f", self.theta))

    @cached_property
    def leader1(self) -> np.ndarray:
        """Ring M-1 without the command: g(theta_j)."""
        return self._physical(self.params.profile("g", self.theta))

    @cached_property
    def formation(self) -> np.ndarray:
        """The network's exact steady state (Remark 1), M x N."""
        return self._physical(network_formation(self.params, self.M, self.N))

    def _physical(self, values) -> np.ndarray:
        values = np.asarray(values)
        return values if self.complex_valued else np.real(values).astype(float)

    def physical(self, values) -> np.ndarray:
        """Drop the (round-off) imaginary part for a real field."""
        return self._physical(values)

    @cached_property
    def mode_matrices(self) -> np.ndarray:
        """A_n for every angular mode (numpy FFT order): (N, m, m)."""
        mu = angular_eigenvalues(self.N)
        return np.stack([self.chain.mode_matrix(float(x)) for x in mu])

    @cached_property
    def input_matrix(self) -> np.ndarray:
        """B (m x 2): column 0 couples ring 0 into ring 1 (b), column 1 ring M-1 into ring M-2 (a)."""
        B = np.zeros((self.m, 2), dtype=complex)
        B[0, 0] = self.chain.b
        B[-1, 1] = self.chain.a
        return B

    def mode_discretisation(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The exact discretisation of every angular mode's chain over h, the command at ring M-1
        linear in time (first-order hold; a zero-order hold is U(0) = U(h)):
        e_n(h) = E_n e_n(0) + g0_n U_n(0) + g1_n U_n(h), e_n the mode n of the error about the
        formation (numerics.discretise.foh_discretisation).  The simulator's fast path.

        Returns (E (N, m, m), g0 (N, m), g1 (N, m)), modes in numpy FFT order."""
        B = self.input_matrix[:, 1:2]
        parts = [foh_discretisation(A, B, h) for A in self.mode_matrices]
        E = np.stack([p[0] for p in parts])
        g0 = np.stack([p[1][:, 0] for p in parts])
        g1 = np.stack([p[2][:, 0] for p in parts])
        return E, g0, g1

    @cached_property
    def eigenvalues(self) -> np.ndarray:
        """sigma_l - mu_n (N, m): the network's exact modes, angular mode n (numpy FFT order) times
        sine mode l = 1..M-2 (model.network: the chain diagonalised by `Chain.eigen_transform`)."""
        return self.chain.sigma[None, :] - angular_eigenvalues(self.N)[:, None]

    @cached_property
    def eigen_input(self) -> np.ndarray:
        """b_l r^{M-1} (m): how the command at ring M-1 drives sine mode l, of every angular mode."""
        return self.chain.input_gain * self.chain.weights[-1]

    def eigen_discretisation(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`mode_discretisation` in the network's exact modes xi = S e (`Chain.eigen_transform`),
        where it is diagonal: xi_nl(h) = E_nl xi_nl(0) + g0_nl U_n(0) + g1_nl U_n(h), E_nl =
        exp((sigma_l - mu_n) h) and g0, g1 the FOH weights of the input b_l r^{M-1} U_n (the
        same formula, numerics.discretise.foh_discretisation, on the diagonal chain).

        Returns (E, g0, g1), each (N, m), modes in numpy FFT order."""
        B = self.eigen_input[:, None]
        parts = [foh_discretisation(np.diag(lam), B, h) for lam in self.eigenvalues]
        E = np.stack([np.diagonal(p[0]) for p in parts])
        return E, np.stack([p[1][:, 0] for p in parts]), np.stack([p[2][:, 0] for p in parts])

    def operator(self) -> tuple[sps.csr_matrix, sps.csr_matrix, sps.csr_matrix]:
        """(A, B0, B1) of `Chain.operator`: du/dt = A u + B0 u_ring0 + B1 u_ringM-1 (ring-major)."""
        return self.chain.operator(self.N)


def field_networks(design: Design) -> tuple[FieldNetwork, ...]:
    """The u and z networks of a design, target parameters."""
    g = design.grid
    return tuple(_network(fs, g.M, g.N) for fs in design.fields)


def initial_positions(design: Design) -> dict[str, np.ndarray]:
    """Where the simulator starts: the initial formation, the network steady state of each field's
    INITIAL parameters (the parameters switch to the target ones at t = 0).

    Returns field name -> (M, N) positions (u complex, z real)."""
    g = design.grid
    return {fs.name: net.physical(network_formation(fs.initial, g.M, g.N))
            for fs, net in zip(design.fields, field_networks(design))}


def _network(fs: FieldSpec, M: int, N: int) -> FieldNetwork:
    return FieldNetwork(fs.name, fs.complex_valued, fs.target, M, N)
