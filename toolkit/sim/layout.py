"""The agent network (equ-disu) as one real linear ODE: the layout of its state and input, shared by
the simulator's whole-network backends (toolkit.sim.plant) and the exported CasADi model
(toolkit.sim.mol).  One layout, three coordinates:

* ``"agents"``: x holds the POSITIONS of the follower rings i = 1..M-2, as (equ-disu) writes the
  network.  Ring by ring, a block per part, each of the N agents j = 0..N-1 (theta_j = -pi +
  2 pi j/N): u parts "re" (the x coordinate) and "im" (y), z part "re" (z).  The ODE is affine,
  x' = A x + c + B U, c from the leaders f (ring 0) and g (ring M-1).
* ``"modes"``: x holds the angular Fourier coefficients v_n of the ERROR e = u - ubar about the
  target formation ubar (the network's exact steady state), e(theta_j) = sum_n v_n exp(j n
  theta_j) (model.network.to_angular_modes).  Mode by mode, a block per part, each of the m = M-2
  rings.  u: every mode in numpy FFT order (n = 0, 1, ..., -1), parts "re" and "im".  z is real,
  so v_{-n} = conj(v_n): only n = 0..floor(N/2) are kept, without the part "im" where it is zero
  (n = 0, and n = -N/2 for even N): N blocks, as many numbers as agents.  The ODE is linear,
  x' = A x + B U, A block diagonal with one chain per mode; x = 0 is the formation.
* ``"eigen"``: the network's exact modes, the modes coordinates with each mode's chain diagonalised:
  per angular mode n, the sine coefficients xi_{n,l} = 2 h sum_q sin(l pi q h) r^q v_{n,q} of
  phi_q = r^q v_{n,q} (`Chain.eigen_transform`), l = 1..M-2.  The same blocks (field, part,
  angular mode n) in the same order, each holding the m sine modes l instead of the m rings.  The
  ODE is diagonal, xi' = (sigma_l - mu_n) xi + b_l r^{M-1} U_n; x = 0 is the formation.  S is
  as well conditioned as max/min |r^q| (`EIGEN_CONDITION_LIMIT`); xi has the unit of e.

The three coordinates have 3 m N states.  The input U is the command at the leaders of ring M-1 (whose
value is g + U), the delayed one the plant receives, per agent and physical in all three:
[Re U_u (N), Im U_u (N), U_z (N)].  Units: positions and U in the design's unit of length L (that of
f and g), t in s, x' in L/s; a Fourier coefficient has the unit of what it expands.

Every operator is the real form [[Re Z, -Im Z], [Im Z, Re Z]] of the complex one, rows and columns
picked in the layout's order (`_real_form`): one code path for u and z and for all coordinates.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sps

from ..exceptions import SimulationError
from ..model.agents import FieldNetwork
from ..model.network import angular_modes, from_angular_modes, to_angular_modes

__all__ = ["COORDINATES", "EIGEN_CONDITION_LIMIT", "PARTS", "Block", "FieldLayout", "MolLayout", "modal_parts"]

COORDINATES = ("modes", "agents", "eigen")
#: what the entries of a block run over, per coordinates
INNER = {"agents": "agent", "modes": "ring", "eigen": "sine"}
#: the largest spread max/min |r^q| over the follower rings that eigen coordinates accept: their
#: round trip to positions loses about 1e-15 times it (the sweep of benchmarks/bench_export.py in
#: docs/export.md), so within it they agree with the modes coordinates to 1e-12
EIGEN_CONDITION_LIMIT = 1e3
PARTS = ("re", "im")


@dataclass(frozen=True)
class Block:
    """A run of x (or U) that belongs to one field, part and ring or angular mode."""

    field: str
    part: str
    kind: str  # "ring" (index: the ring i, 0-based, leaders 0 and M-1) or "mode" (index: n)
    index: int
    offset: int
    length: int
    inner: str = "agent"  # its entries: "agent" j = 0..N-1, "ring" i = 1..M-2 or "sine" mode l = 1..M-2

    def to_dict(self) -> dict:
        """Plain-data form.

        Returns
        -------
        dict
            field, part, kind, index, offset, length, inner.
        """
        return dataclasses.asdict(self)


def modal_parts(N: int, complex_valued: bool) -> list[tuple[int, str]]:
    """The (FFT index, part) pairs a field keeps of its N angular coefficients (module docstring).

    Parameters
    ----------
    N : int
        Agents around.
    complex_valued : bool
        The field is complex (u); a real field (z) keeps half the spectrum.

    Returns
    -------
    list of (int, str)
        N pairs (2N for a complex field) in layout order.
    """
    if complex_valued:
        return [(j, p) for j in range(N) for p in PARTS]
    return [(j, p) for j in range(N // 2 + 1) for p in PARTS if p == "re" or 0 < 2 * j < N]


def _real_form(Z) -> sps.csr_matrix:
    """[[Re Z, -Im Z], [Im Z, Re Z]]: Z acting on [Re v; Im v]."""
    Z = sps.csr_matrix(Z)
    R = sps.bmat([[Z.real, -Z.imag], [Z.imag, Z.real]], format="csr")
    R.eliminate_zeros()  # a real Z's imaginary blocks: no stored zeros (CVODES' pattern, the C)
    return R


class FieldLayout:
    """One field's share of x: its blocks, its maps to and from positions, its operators."""

    def __init__(self, net: FieldNetwork, coordinates: str, offset: int):
        self.net, self.name, self.coordinates, self.offset = net, net.name, coordinates, offset
        if coordinates == "eigen" and not net.chain.eigen_condition <= EIGEN_CONDITION_LIMIT:
            raise SimulationError("coordinates", f"eigen: field {net.name}'s scaling r^q spans {net.chain.eigen_condition:.3g} "
                                  f"over the rings (beta = {net.params.beta:g}, above {EIGEN_CONDITION_LIMIT:g}); use modes")
        N, m = net.N, net.m
        self.parts = PARTS if net.complex_valued else PARTS[:1]
        self.n_in = len(self.parts) * N  # reals per ring (and per command)
        self.modes = modal_parts(N, net.complex_valued)
        self._pidx = np.array([PARTS.index(p) for _, p in self.modes])
        self._jidx = np.array([j for j, _ in self.modes])
        # rows of the real form [Re v; Im v] of a complex vector in this layout's order: mode-major
        # for the angular coefficients (j m + i), ring-major for the positions ((i - 1) N + j)
        self._mode_perm = np.array([PARTS.index(p) * N * m + j * m + i for j, p in self.modes for i in range(m)])
        if coordinates == "agents":
            self.keys, self.inner = [(i, p) for i in range(1, m + 1) for p in self.parts], N
            self._perm = np.array([PARTS.index(p) * m * N + (i - 1) * N + j for i, p in self.keys for j in range(N)])
        else:
            self.keys, self.inner = self.modes, m
            self._perm = self._mode_perm
        self.size = len(self.keys) * self.inner
        kind = "ring" if coordinates == "agents" else "mode"
        number = (lambda k: k) if coordinates == "agents" else (lambda j: int(angular_modes(N)[j]))
        self.blocks = tuple(
            Block(self.name, p, kind, number(k), offset + b * self.inner, self.inner, INNER[coordinates])
            for b, (k, p) in enumerate(self.keys)
        )
        #: T (n_modal x n_in): a ring's physical reals -> its kept angular coefficients; Tinv its inverse
        self.T = self.to_modal(self.from_real(np.eye(self.n_in))).T
        self.Tinv = self.to_real(self.from_modal(np.eye(len(self.modes)))).T

    # ------------------------------------------------------------------ one ring's maps
    def to_real(self, values) -> np.ndarray:
        """(..., N) physical values -> (..., n_in) reals [Re, Im] (u) or [value] (z)."""
        values = np.asarray(values)
        if self.net.complex_valued:
            return np.concatenate([values.real, values.imag], axis=-1)
        return np.real(values).astype(float)

    def from_real(self, r) -> np.ndarray:
        """Inverse of `to_real`."""
        r = np.asarray(r, dtype=float)
        N = self.net.N
        return r[..., :N] + 1j * r[..., N:] if self.net.complex_valued else r

    def to_modal(self, values) -> np.ndarray:
        """(..., N) physical -> (..., n_modal) reals: the kept parts of the angular coefficients."""
        c = to_angular_modes(np.asarray(values, dtype=complex), axis=-1)[..., self._jidx]
        return np.where(self._pidx == 0, c.real, c.imag)

    def from_modal(self, q) -> np.ndarray:
        """Inverse of `to_modal` (a real field's coefficients completed by conjugate symmetry)."""
        q = np.asarray(q, dtype=float)
        N = self.net.N
        c = np.zeros((*q.shape[:-1], N), dtype=complex)
        np.add.at(c, (..., self._jidx), np.where(self._pidx == 0, q, 1j * q))
        if not self.net.complex_valued:
            j = np.arange(1, (N + 1) // 2)
            c[..., N - j] = np.conj(c[..., j])
        return self.net.physical(from_angular_modes(c, axis=-1))

    # ------------------------------------------------------------------ the field's state
    def pack(self, interior) -> np.ndarray:
        """Follower rings 1..M-2 (m x N, physical) -> this field's share of x."""
        interior = np.asarray(interior)
        if self.coordinates == "agents":
            return self.to_real(interior).reshape(-1)
        err = interior - self.net.formation[1:-1]
        if self.coordinates == "eigen":  # along the rings: commutes with the angular transform
            err = self.net.chain.eigen_transform @ err
        return self.to_modal(err).T.reshape(-1)

    def unpack(self, x) -> np.ndarray:
        """Inverse of `pack`: this field's share of x -> follower rings 1..M-2 (m x N)."""
        x = np.asarray(x, dtype=float)
        m = self.net.m
        if self.coordinates == "agents":
            return self.from_real(x.reshape(m, self.n_in))
        err = self.from_modal(x.reshape(len(self.modes), m).T)
        if self.coordinates == "eigen":
            err = self.net.physical(self.net.chain.eigen_inverse @ err)
        return self.net.formation[1:-1] + err

    # ------------------------------------------------------------------ operators
    def _select(self, Z, rows, cols) -> sps.csr_matrix:
        if not self.net.complex_valued and sps.csr_matrix(Z).imag.count_nonzero():
            raise ValueError(f"field {self.name}: a real field needs a real operator")
        return _real_form(Z)[rows][:, cols].tocsr()

    def modal_input_matrix(self, columns: np.ndarray) -> sps.csr_matrix:
        """(size x n_modal): the angular coefficients of the state (modes order, whatever the
        coordinates) get columns[j] * U_j from the coefficient U_j of a command: columns (N, m)
        complex, one m-vector per mode."""
        N, m = self.net.N, self.net.m
        Z = sps.block_diag([sps.csr_matrix(col.reshape(m, 1)) for col in columns])
        return self._select(Z, self._mode_perm, self._pidx * N + self._jidx)

    def imaginary_unit(self) -> sps.csr_matrix:
        """(n_modal x n_modal): multiplication by j of the kept coefficients, in their real form."""
        N = self.net.N
        cols = self._pidx * N + self._jidx
        return _real_form(1j * sps.identity(N))[cols][:, cols].tocsr()

    def operator(self) -> tuple[sps.csr_matrix, np.ndarray, sps.csr_matrix]:
        """(A, c, B) of this field: x' = A x + c + B U_field (U_field: n_in reals)."""
        net = self.net
        if self.coordinates == "agents":
            A, B0, B1 = net.operator()
            c = B0 @ np.asarray(net.leader0, dtype=complex) + B1 @ np.asarray(net.leader1, dtype=complex)
            c = np.concatenate([c.real, c.imag])[self._perm]
            return self._select(A, self._perm, self._perm), c, self._select(B1, self._perm, np.arange(self.n_in))
        if self.coordinates == "eigen":  # diagonal, index j m + l - 1 as the real form's rows
            A = sps.diags(net.eigenvalues.reshape(-1), format="csr")
        else:
            A = sps.block_diag([sps.csr_matrix(a) for a in net.mode_matrices], format="csr")
        B = self.mode_input() @ sps.csr_matrix(self.T)
        return self._select(A, self._perm, self._perm), np.zeros(self.size), B.tocsr()

    def mode_input(self) -> sps.csr_matrix:
        """(size x n_modal): the leader coupling a of ring M-1 into ring M-2 of every mode (modes
        coordinates; eigen: b_l r^{M-1} into every sine mode l), acting on the command's angular
        coefficients (B = mode_input T)."""
        col = np.zeros((self.net.N, self.net.m), dtype=complex)
        if self.coordinates == "eigen":
            col[:] = self.net.eigen_input
        else:
            col[:, -1] = self.net.input_matrix[-1, 1]
        return self.modal_input_matrix(col)


class MolLayout:
    """The state and input layout of the whole network, both fields (module docstring).

    `state_blocks` and `input_blocks` name every run of x and U (`state_slice`, `input_slice`: a
    field's share of them); `pack` / `unpack` map (M, N)
    position arrays to x and back (exact inverses on the follower rings); `operator` is the real
    linear ODE x' = A x + c + B U in these coordinates."""

    def __init__(self, networks, coordinates: str = "modes"):
        if coordinates not in COORDINATES:
            raise SimulationError("coordinates", f"must be one of {', '.join(COORDINATES)}, got {coordinates!r}")
        self.coordinates = coordinates
        self.fields: dict[str, FieldLayout] = {}
        off = 0
        for net in networks:
            self.fields[net.name] = FieldLayout(net, coordinates, off)
            off += self.fields[net.name].size
        self.size = off
        first = next(iter(self.fields.values())).net
        self.M, self.N, self.m = first.M, first.N, first.m
        self.input_blocks, woff = [], 0
        for name, fl in self.fields.items():
            for p in fl.parts:
                self.input_blocks.append(Block(name, p, "ring", self.M - 1, woff, self.N))
                woff += self.N
        self.input_blocks = tuple(self.input_blocks)
        self.input_size = woff
        self.state_blocks = tuple(b for fl in self.fields.values() for b in fl.blocks)
        #: field name -> where it sits in x, and where its command sits in U
        self.state_slice = {n: slice(fl.offset, fl.offset + fl.size) for n, fl in self.fields.items()}
        first_input = {n: min(b.offset for b in self.input_blocks if b.field == n) for n in self.fields}
        self.input_slice = {n: slice(first_input[n], first_input[n] + fl.n_in) for n, fl in self.fields.items()}

    def pack(self, positions: Mapping) -> np.ndarray:
        """The state of given positions.

        Parameters
        ----------
        positions : mapping
            Field name ("u", "z") -> (M, N) positions of every agent (u complex x + jy, z real);
            only the follower rings 1..M-2 enter (the leaders are not state).

        Returns
        -------
        numpy.ndarray
            x, shape (size,).
        """
        x = np.empty(self.size)
        for name, fl in self.fields.items():
            x[self.state_slice[name]] = fl.pack(np.asarray(positions[name])[1:-1])
        return x

    def unpack(self, x, U=None) -> dict:
        """Positions of every agent from a state (the inverse of `pack` on the follower rings).

        Parameters
        ----------
        x : array_like
            The state, shape (size,).
        U : array_like, optional
            The command at ring M-1, shape (input_size,) (default zero): ring M-1 is g + U, ring 0 f.

        Returns
        -------
        dict
            Field name -> (M, N) positions (u complex, z real).
        """
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != self.size:
            raise SimulationError("x", f"must have {self.size} entries, got {x.size}")
        cmd = self.unpack_input(np.zeros(self.input_size) if U is None else U)
        out = {}
        for name, fl in self.fields.items():
            net = fl.net
            out[name] = np.vstack([net.leader0, fl.unpack(x[self.state_slice[name]]), net.leader1 + cmd[name]])
        return out

    def pack_input(self, commands: Mapping) -> np.ndarray:
        """U of per-field commands.

        Parameters
        ----------
        commands : mapping
            Field name -> the N commands at ring M-1 (u complex, z real).

        Returns
        -------
        numpy.ndarray
            U, shape (input_size,).
        """
        U = np.empty(self.input_size)
        for name, fl in self.fields.items():
            U[self.input_slice[name]] = fl.to_real(np.asarray(commands[name]))
        return U

    def unpack_input(self, U) -> dict:
        """Per-field commands of U (the inverse of `pack_input`).

        Parameters
        ----------
        U : array_like
            Shape (input_size,).

        Returns
        -------
        dict
            Field name -> N commands (u complex, z real).
        """
        U = np.asarray(U, dtype=float).reshape(-1)
        if U.size != self.input_size:
            raise SimulationError("U", f"must have {self.input_size} entries, got {U.size}")
        return {name: fl.from_real(U[self.input_slice[name]]) for name, fl in self.fields.items()}

    def operator(self) -> tuple[sps.csr_matrix, np.ndarray, sps.csr_matrix]:
        """The whole network's x' = A x + c + B U.

        Returns
        -------
        (scipy.sparse.csr_matrix, numpy.ndarray, scipy.sparse.csr_matrix)
            A (size x size), c (size,), B (size x input_size).
        """
        parts = [fl.operator() for fl in self.fields.values()]
        A = sps.block_diag([p[0] for p in parts], format="csr")
        B = sps.block_diag([p[2] for p in parts], format="csr")
        return A, np.concatenate([p[1] for p in parts]), B

    def to_dict(self) -> dict:
        """Plain-data form (layout.json).

        Returns
        -------
        dict
            coordinates, M, N, sizes and the state and input blocks (eigen: eigen_condition).
        """
        return {
            "coordinates": self.coordinates, "M": self.M, "N": self.N, "follower_rings": self.m,
            "state_size": self.size, "input_size": self.input_size,
            "state_blocks": [b.to_dict() for b in self.state_blocks],
            "input_blocks": [b.to_dict() for b in self.input_blocks],
            # eigen: each field's max/min |r^q|, the ring transform's condition number
            **({"eigen_condition": {n: fl.net.chain.eigen_condition for n, fl in self.fields.items()}}
               if self.coordinates == "eigen" else {}),
        }
