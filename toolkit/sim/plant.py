"""The agent network as the plant: central differences (equ-disu) on M rings x N agents, leaders on
rings 0 and M-1 (equ-bdu), (bnd-U), (equ-bdz), (equ-bdz1).  One code path for u and z.

After the switch at t = 0 every field has its TARGET parameters; the leaders on ring 0 sit at
f(theta_j), those on ring M-1 at g(theta_j) + U(theta_j, t - D).  The simulator hands every backend
the delayed leader input on one sub-interval [t_a, t_b] as its two end values (w0, w1) and the
statement that it is linear in between (a first-order hold; a zero-order hold is the case
w0 = w1, see `toolkit.sim.delay`).  Three backends integrate the same linear network:

* `ExactBackend`   per angular Fourier mode n the follower chain is an independent, exactly
                   discretised linear system: with A_n = Chain.mode_matrix(mu_n) and the leader
                   column B = a e_{M-2}, the error e = u - ubar (ubar the network steady state),
                       e_n(t_b) = E e_n(t_a) + G0 U_n(t_a) + G1 U_n(t_b),
                   (E, G0, G1) from one matrix exponential of the augmented matrix
                       h [[A, B, 0], [0, 0, I/h], [0, 0, 0]]   (first-order-hold discretisation).
                   Exact for piecewise-linear input; cost per step: N small mat-vecs.
* `CasadiBackend`  the whole network (every follower of both fields, real and imaginary parts)
                   as one ODE, operators as sparse DM times MX, integrated by CVODES (the reference;
                   its integrator is the one `toolkit.mol_integrator` exports).
* `ScipyBackend`   the same ODE through scipy `solve_ivp(method="BDF")` with its exact sparse
                   Jacobian: the straightforward baseline of the benchmark.

State convention: the whole-network backends use the exported model's layout (toolkit.sim.layout).
In "agents" coordinates they integrate the POSITIONS with the leader values as inputs, as
(equ-disu) writes the network, so "start at the target formation and nothing moves" tests them
non-trivially; in "modes" coordinates, like the exact backend, they step the angular modes of the
error about the formation (the formation is then kept exactly, and the backends' agreement also
checks the formation against the network).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from functools import lru_cache

import numpy as np

from ..model.agents import FieldNetwork
from ..model.network import from_angular_modes, to_angular_modes
from .layout import MolLayout
from .mol import INTEGRATOR_OPTIONS, network_integrator

__all__ = [
    "BACKENDS",
    "ExactBackend",
    "CasadiBackend",
    "ScipyBackend",
    "make_backend",
]

BACKENDS = ("exact", "casadi", "scipy")


# --------------------------------------------------------------------------- backends


class _Backend(ABC):
    """Common interface: positions of the follower rings, advanced over one sub-interval."""

    name = ""

    def __init__(self, networks: tuple[FieldNetwork, ...]):
        self.networks = {net.name: net for net in networks}

    @abstractmethod
    def set_positions(self, name: str, interior: np.ndarray) -> None:
        """Set the follower rings 1..M-2 (m x N)."""

    @abstractmethod
    def positions(self, name: str) -> np.ndarray:
        """Follower rings 1..M-2 (m x N), physical (complex for u, real for z)."""

    @abstractmethod
    def advance(self, h: float, inputs: dict) -> None:
        """Advance by h; inputs[name] = (w0, w1), the command U at ring M-1 at both ends (N each)."""


class ExactBackend(_Backend):
    """Per angular mode exact stepping (per-mode matrix exponential, FOH or ZOH input).

    The state is the error e_n = u_n - ubar_n about the target formation (its exact network
    steady state): de_n/dt = A_n e_n + a U_n e_{M-2}, the leader at ring 0 being at f exactly.
    Positions are ubar + e, so the formation itself is kept to the last bit."""

    name = "exact"

    def __init__(self, networks):
        super().__init__(networks)
        self._modes = {n: np.zeros((net.N, net.m), dtype=complex) for n, net in self.networks.items()}

    def discretisation(self, name: str, h: float) -> tuple:
        """(E (N,m,m), g0 (N,m), g1 (N,m)): e_n <- E e_n + g0 U_n(t_a) + g1 U_n(t_b)
        (`FieldNetwork.mode_discretisation`), E real when the field's chain is (half the memory
        the step reads), kept per network and h for the process (`_discretised`)."""
        return _discretised(self.networks[name], round(h, 15))

    def set_positions(self, name, interior):
        e = np.asarray(interior, dtype=complex) - self.networks[name].formation[1:-1]
        self._modes[name] = to_angular_modes(e, axis=1).T.copy()

    def positions(self, name):
        net = self.networks[name]
        return net.formation[1:-1] + net.physical(from_angular_modes(self._modes[name].T, axis=1))

    def advance(self, h, inputs):
        for name, (w0, w1) in inputs.items():
            E, g0, g1 = self.discretisation(name, h)
            X = self._modes[name]
            U0 = to_angular_modes(np.asarray(w0, dtype=complex))
            U1 = to_angular_modes(np.asarray(w1, dtype=complex))
            self._modes[name] = _times(E, X, not self.networks[name].complex_valued) + g0 * U0[:, None] + g1 * U1[:, None]


@lru_cache(maxsize=64)
def _discretised(net: FieldNetwork, h: float) -> tuple:
    E, g0, g1 = net.mode_discretisation(h)
    if not np.any(np.imag(E)):
        E = np.ascontiguousarray(np.real(E))
    out = (E, g0, g1)
    for a in out:
        a.setflags(write=False)
    return out


def _times(E: np.ndarray, X: np.ndarray, real_field: bool) -> np.ndarray:
    """E_n X_n for every angular mode n (X: N x m, modes as rows).  A real E multiplies the real
    and imaginary parts as two columns; for a real field with a real chain the modes -n are the
    conjugates of the modes n, which are all that is multiplied."""
    if np.iscomplexobj(E):
        return np.matmul(E, X[:, :, None])[:, :, 0]
    N = X.shape[0]
    H = N // 2 + 1 if real_field else N  # a prefix of the modes (views, no copies of E)
    W = np.matmul(E[:H], np.stack([X[:H].real, X[:H].imag], axis=2))
    if not real_field:
        return W[:, :, 0] + 1j * W[:, :, 1]
    Y = np.empty_like(X)
    Y[:H] = W[:, :, 0] + 1j * W[:, :, 1]
    pairs = np.arange(1, (N + 1) // 2)  # n and N - n, n = 1 .. (N-1)//2
    Y[N - pairs] = np.conj(Y[pairs])
    return Y


class _WholeNetwork(_Backend):
    """The whole network (both fields stacked) as one real linear ODE x' = A x + c + B w(t), in the
    layout of the exported model (toolkit.sim.layout): coordinates "agents" (every follower's
    position as in (equ-disu)), "modes" (angular coefficients of the error about the formation) or
    "eigen" (the network's exact modes, a diagonal ODE)."""

    def __init__(self, networks, coordinates: str = "agents"):
        super().__init__(networks)
        self.coordinates = coordinates
        self.layout = MolLayout(networks, coordinates)
        self.A, self.c, self.B = self.layout.operator()
        self.x = np.zeros(self.layout.size)

    def _inputs(self, inputs: dict) -> tuple[np.ndarray, np.ndarray]:
        w0, w1 = np.zeros(self.layout.input_size), np.zeros(self.layout.input_size)
        for name, (a, b) in inputs.items():
            fl, sl = self.layout.fields[name], self.layout.input_slice[name]
            w0[sl], w1[sl] = fl.to_real(np.asarray(a)), fl.to_real(np.asarray(b))
        return w0, w1

    def set_positions(self, name, interior):
        self.x[self.layout.state_slice[name]] = self.layout.fields[name].pack(interior)

    def positions(self, name):
        return self.layout.fields[name].unpack(self.x[self.layout.state_slice[name]])


class CasadiBackend(_WholeNetwork):
    """CVODES on the whole network (the reference): one integrator over a unit interval in scaled
    time r = (t - t_a)/h, parameters (h, w0, w1): dx/dr = h (A x + c + B (w0 + (w1 - w0) r))
    (`toolkit.sim.mol.network_integrator`, the integrator the model export ships).  Default
    coordinates "modes" (block-diagonal Jacobian, one chain per mode: CVODES' sparse factorisations
    of the agent-coordinate Jacobian cost ~100x more)."""

    name = "casadi"

    def __init__(self, networks, coordinates: str = "modes", rtol: float = INTEGRATOR_OPTIONS["rtol"],
                 atol: float = INTEGRATOR_OPTIONS["atol"], linear_solver: str = INTEGRATOR_OPTIONS["linear_solver"]):
        super().__init__(networks, coordinates)
        self.integrator = network_integrator(self.layout, rtol, atol, linear_solver)
        self.steps = 0

    def advance(self, h, inputs):
        w0, w1 = self._inputs(inputs)
        res = self.integrator(x0=self.x, p=np.concatenate([[h], w0, w1]))
        self.x = np.asarray(res["xf"]).ravel()
        self.steps += int(self.integrator.stats().get("nsteps", 0))


class ScipyBackend(_WholeNetwork):
    """scipy solve_ivp(BDF) on the whole network in agent coordinates with the exact sparse
    Jacobian: the straightforward baseline of the benchmark."""

    name = "scipy"

    def __init__(self, networks, coordinates: str = "agents", rtol: float = 1e-10, atol: float = 1e-12):
        super().__init__(networks, coordinates)
        self.rtol, self.atol = rtol, atol
        self.steps = 0

    def advance(self, h, inputs):
        from scipy.integrate import solve_ivp

        w0, w1 = self._inputs(inputs)
        A = self.A
        base = self.c + self.B @ w0
        slope = self.B @ ((w1 - w0) / h)

        def rhs(t, x):
            return A @ x + base + slope * t

        sol = solve_ivp(rhs, (0.0, h), self.x, method="BDF", jac=A, rtol=self.rtol, atol=self.atol)
        if not sol.success:
            raise FloatingPointError(f"solve_ivp(BDF) failed: {sol.message}")
        self.x = sol.y[:, -1].copy()
        self.steps += int(sol.t.size - 1)


def make_backend(name: str, networks, **kwargs) -> _Backend:
    """A backend by name ("exact", "casadi", "scipy")."""
    if name == "exact":
        return ExactBackend(networks)
    if name == "casadi":
        return CasadiBackend(networks, **kwargs)
    if name == "scipy":
        return ScipyBackend(networks, **kwargs)
    raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
