"""The loop as implemented, per field and angular mode, for a fixed delay estimate Dh: a
discrete-time linear system (docs/robustness.md §1), built only from the toolkit's own pieces.

For one field and one angular mode n (FFT index j) the simulator's loop (toolkit.sim.loop) is:

* plant (toolkit.sim.plant.ExactBackend): the follower error e_n in C^m (m = M - 2),
  de/dt = A_n e + b U_n(t - D), A_n = FieldNetwork.mode_matrices[j], b = input_matrix[:, 1],
  U_n = Phi_n / w_M (w_M = FieldLaw.weights[-1]); each piece of the sample stepped exactly
  (toolkit.numerics.discretise.foh_discretisation) with the taps of `LoopTiming.pieces`;
* the law at Dh (toolkit.control.law.fixed_gains): y_k = cg_n G1w^T e_n(t_k) + sum_j W[j, n]
  vartheta_n(tau_j, t_k), the actuator state read through `LoopTiming.nodes`;
* the command: c_k = y_k ("paper") or the command filter's output ("safe",
  toolkit.control.command_filter.filter_matrices), entering the delay line.

With the delay line as a shift register the state is x_k = [e_n(t_k); c_{k-1}, ..., c_{k-L};
q_k] (q: the filter's two states).  Broken at the actuator -- input the command c_k entering the
delay line, output the command the controller issues -- the mode is (A, B, C, 0), and the loop
closes with c = output: x_{k+1} = (A + B C) x_k.  `ModeLoop.statespace` returns it as a
python-control StateSpace with dt = Ts (a complex-coefficient mode in its real 2 x 2 form).  The
same loop with the chain in its exact sine eigenbasis is `toolkit.analysis.lagloop.LagLoop`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..control.arrays import kernel_arrays_numpy
from ..control.command_filter import filter_matrices
from ..control.field import FieldLaw
from ..control.law import fixed_gains
from ..model.agents import FieldNetwork, field_networks
from ..model.design import Design
from ..model.network import sine_basis
from ..numerics.discretise import foh_discretisation
from .timing import LoopTiming

__all__ = ["CommandFilterModel", "DesignLoops", "FieldLoop", "ModeLoop", "real_form"]


@dataclass(frozen=True)
class CommandFilterModel:
    """The command filter between the law's output y and the command c, the same for every
    mode: q_{k+1} = Af q_k + Bf y_k, c_k = Cf q_k + Df y_k (toolkit.control.command_filter;
    two states)."""

    Af: np.ndarray
    Bf: np.ndarray
    Cf: np.ndarray
    Df: float

    @classmethod
    def of(cls, design: Design, dhat: float, sample_time: float, implementation: str) -> CommandFilterModel | None:
        """The filter of an implementation at (Dh, Ts): None for "paper"."""
        if implementation == "paper":
            return None
        K = design.grid.actuator_nodes - 1
        return cls(*filter_matrices(dhat, sample_time, K, design.control.kappa))

    @property
    def order(self) -> int:
        return self.Af.shape[0]

    @cached_property
    def poles(self) -> np.ndarray:
        """The filter's poles (Af is lower triangular: its diagonal, a double pole)."""
        if np.allclose(np.triu(self.Af, 1), 0):
            return np.diag(self.Af).astype(complex)
        return np.linalg.eigvals(self.Af)

    def _solve(self, z: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """(zI - Af)^{-1} rhs at every point, rhs (P, 2): the 2 x 2 inverse in closed form."""
        (a, b), (c, d) = self.Af
        det = (z - a) * (z - d) - b * c
        return np.stack([((z - d) * rhs[:, 0] + b * rhs[:, 1]) / det, (c * rhs[:, 0] + (z - a) * rhs[:, 1]) / det], 1)

    def response(self, z) -> np.ndarray:
        """F(z) = Df + Cf (zI - Af)^{-1} Bf at an array of points."""
        z = np.asarray(z, dtype=complex)
        zr = z.ravel()
        X = self._solve(zr, np.broadcast_to(self.Bf[:, 0].astype(complex), (zr.size, 2)))
        return (self.Df + X @ self.Cf[0].astype(complex)).reshape(z.shape)

    def response_derivative(self, z) -> np.ndarray:
        """dF/dz = -Cf (zI - Af)^{-2} Bf at an array of points."""
        z = np.asarray(z, dtype=complex)
        zr = z.ravel()
        X = self._solve(zr, np.broadcast_to(self.Bf[:, 0].astype(complex), (zr.size, 2)))
        return (-(self._solve(zr, X) @ self.Cf[0].astype(complex))).reshape(z.shape)

    def max_gain(self, R: float, points: int = 2048) -> float:
        """max |F| on |z| = R, sampled, with a 5 % margin (for the small-gain test); cached per R."""
        cache = self.__dict__.setdefault("_max_gain", {})
        if R not in cache:
            z = R * np.exp(2j * np.pi * np.arange(points) / points)
            cache[R] = 1.05 * float(np.max(np.abs(self.response(z))))
        return cache[R]


class DesignLoops:
    """The static data of both fields of a design for the loop models (FieldLaw, FieldNetwork)
    and their laws' gains at each Dh asked for (computed once).

    Parameters
    ----------
    design : Design
        The design.
    kernels : {"network", "continuum"}
        The kernel family of the law.
    """

    def __init__(self, design: Design, kernels: str = "network"):
        g = design.grid
        self.design = design
        self.K = g.actuator_nodes - 1
        self.laws = {
            fs.name: FieldLaw(fs, g.M, g.N, self.K, kernels, design.delay.lower, g.tolerance) for fs in design.fields
        }
        self.networks = {net.name: net for net in field_networks(design)}
        self._fields: dict = {}

    def field(self, name: str, dhat: float) -> FieldLoop:
        """The field's loop source at a fixed Dh (cached)."""
        key = (name, float(dhat))
        if key not in self._fields:
            if len(self._fields) > 256:
                self._fields.clear()
            self._fields[key] = FieldLoop(self.laws[name], self.networks[name], float(dhat))
        return self._fields[key]


class FieldLoop:
    """One field with its law's gains at a fixed Dh: the source of every mode's loop.

    Parameters
    ----------
    law : FieldLaw
        The field's law (toolkit.control.field).
    network : FieldNetwork
        The field's network with its target parameters (toolkit.model.agents).
    dhat : float
        The fixed estimate.
    """

    def __init__(self, law: FieldLaw, network: FieldNetwork, dhat: float):
        self.law, self.network, self.dhat = law, network, float(dhat)
        self.name = law.spec.name
        self.gains = fixed_gains(law, kernel_arrays_numpy(law, self.dhat), self.dhat)
        self.wM = complex(law.weights[-1])

    @property
    def modes(self) -> np.ndarray:
        """FFT indices of the computed modes (`FieldLaw.used_modes`)."""
        return self.law.used_modes

    @cached_property
    def classes(self) -> list[int]:
        """One FFT index per angular class (n and -n share mu, the gains and the loop): the
        non-negative n = 0..N/2."""
        return [int(self.law.used_modes[i]) for i in self.law.class_modes]

    def mu(self, j: int) -> float:
        """The angular eigenvalue of FFT index j."""
        return float(self.law.mu[int(np.flatnonzero(self.law.used_modes == j)[0])])

    def output_row(self, j: int) -> np.ndarray:
        """cg_n G1w on the follower rings: the law's plant term y = row . e_n + history, (m,)."""
        return self.gains["cg"][j] * self.gains["G1w"][1:-1]

    def history(self, j: int) -> np.ndarray:
        """W[:, n], the law's gains on the actuator nodes, (K,)."""
        return self.gains["W"][:, j]

    @cached_property
    def sine(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sigma_l, b_l, Psi): the chain's exact modes (toolkit.model.network.Chain, sine_basis)."""
        ch = self.network.chain
        return np.asarray(ch.sigma, dtype=complex), np.asarray(ch.input_gain, dtype=complex), sine_basis(self.network.M)

    def sine_output(self, j: int) -> np.ndarray:
        """The law's plant term on the chain's sine modes xi: (row / r^q) Psi^T, (m,)."""
        cache = self.__dict__.setdefault("_sine_output", {})
        if j not in cache:
            cache[j] = (self.output_row(j) / self.network.chain.weights[1:-1]) @ self.sine[2].T
        return cache[j]

    def mode_loop(self, j: int, timing: LoopTiming, filt: CommandFilterModel | None = None) -> ModeLoop:
        """The loop of FFT index j in plant coordinates (`ModeLoop`)."""
        return ModeLoop.build(self, j, timing, filt)


def real_form(X: np.ndarray) -> np.ndarray:
    """[[Re, -Im], [Im, Re]]: a complex matrix as a real one of twice the size."""
    return np.block([[X.real, -X.imag], [X.imag, X.real]])


@dataclass(frozen=True)
class ModeLoop:
    """The broken loop of one mode in plant coordinates: x_{k+1} = A x_k + B c_k, output
    C x_k + D c_k (the command the controller issues), state [e_n (m); c_{k-1..k-L} (L);
    filter states]; closed by c = output.  Dense and complex (the reference form)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    sample_time: float
    m: int
    L: int
    j: int
    field: str

    @classmethod
    def build(cls, fl: FieldLoop, j: int, timing: LoopTiming, filt: CommandFilterModel | None = None) -> ModeLoop:
        """The loop of FFT index j of a field at the timing's (D, Ts, K, hold)."""
        net = fl.network
        m, L = net.m, timing.L
        An = net.mode_matrices[j]
        Bn = net.input_matrix[:, 1:2] / fl.wM  # the plant reads U_n = Phi_n / w_M
        E_bar = np.eye(m, dtype=complex)
        g = np.zeros((L + 1, m), dtype=complex)  # e_{k+1} = E_bar e_k + sum_i g[i] c_{k-i}
        for h, start, end in timing.pieces:
            E, G0, G1 = foh_discretisation(An, Bn, h)
            g = g @ E.T  # the earlier pieces propagate through this one
            E_bar = E @ E_bar
            for i, w in start:
                g[i] += w * G0[:, 0]
            for i, w in end:
                g[i] += w * G1[:, 0]
        f = timing.node_fir(fl.history(j))
        n = m + L
        A = np.zeros((n, n), dtype=complex)
        A[:m, :m] = E_bar
        A[:m, m:] = g[1:].T
        A[m + 1 :, m : m + L - 1] = np.eye(L - 1)
        B = np.zeros((n, 1), dtype=complex)
        B[:m, 0] = g[0]
        B[m, 0] = 1.0
        C = np.zeros((1, n), dtype=complex)
        C[0, :m] = fl.output_row(j)
        C[0, m:] = f[1:]
        if filt is not None:
            A, B, C = _with_filter(A, B, C, filt)
        return cls(A, B, C, np.zeros((1, 1), dtype=complex), timing.sample_time, m, L, j, fl.name)

    @property
    def closed(self) -> np.ndarray:
        """The closed-loop matrix A + B C (c = output)."""
        return self.A + self.B @ self.C

    @property
    def is_real(self) -> bool:
        """All coefficients real (every mode except those of complex-coefficient fields)."""
        return not any(np.any(X.imag) for X in (self.A, self.B, self.C, self.D))

    def statespace(self, loop_gain: bool = True):
        """python-control StateSpace with dt = Ts.

        Parameters
        ----------
        loop_gain : bool
            True: the loop gain L = -P (the negative-feedback convention of
            `control.stability_margins`: closed loop 1 + L = 1 - P = 0); False: P itself.

        Returns
        -------
        control.StateSpace
            SISO for a real mode; the real 2 x 2 form [[Re, -Im], [Im, Re]] for a complex one.
        """
        import control

        s = -1.0 if loop_gain else 1.0
        if self.is_real:
            return control.ss(self.A.real, self.B.real, s * self.C.real, s * self.D.real, self.sample_time)
        return control.ss(real_form(self.A), real_form(self.B), s * real_form(self.C), s * real_form(self.D),
                          self.sample_time)

    def simulate(self, x0: np.ndarray, steps: int, v: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The closed loop with an additive command perturbation v_k (c_k = output_k + v_k).

        Parameters
        ----------
        x0 : ndarray
            The initial state (m + L + filter states,).
        steps : int
            Samples to run.
        v : ndarray, optional
            (steps + 1,) perturbations.

        Returns
        -------
        (ndarray, ndarray)
            States (steps + 1, n) and commands c_k (steps + 1,).
        """
        x = np.array(x0, dtype=complex)
        X = np.zeros((steps + 1, x.size), dtype=complex)
        c = np.zeros(steps + 1, dtype=complex)
        for k in range(steps + 1):
            X[k] = x
            c[k] = (self.C @ x)[0] + (0.0 if v is None else v[k])
            x = self.A @ x + self.B[:, 0] * c[k]
        return X, c


def _with_filter(A, B, C, filt: CommandFilterModel):
    """Append the command filter: y = C x enters it, the output Cf q + Df y is the command."""
    n, r = A.shape[0], filt.order
    A2 = np.zeros((n + r, n + r), dtype=complex)
    A2[:n, :n] = A
    A2[n:, :n] = filt.Bf @ C
    A2[n:, n:] = filt.Af
    B2 = np.vstack([B, np.zeros((r, 1))])
    C2 = np.hstack([filt.Df * C, filt.Cf.astype(complex)])
    return A2, B2, C2
