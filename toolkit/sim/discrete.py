"""The exact discretisation of the agent network over one sample as a CasADi Function: the
simulator's fast path (`ExactBackend`, `FieldNetwork.mode_discretisation`) for users who want a
discrete-time model (docs/export.md).

Per angular mode n the error about the formation obeys e_n' = A_n e_n + a U_n e_{M-2}, and over a
piece of length h, with the command linear on it,
    e_n(h) = E_n(h) e_n(0) + g0_n(h) U_n(0) + g1_n(h) U_n(h)        (FOH; ZOH: U_n(0) = U_n(h)).
The pieces of a sample (`SampleHold`) compose to x_next = E_n x + sum_k G_{k,n} U_{k,n}, one
gain per value of the held input.  Since A_n = A_0 - mu_n I (mu_n the ring Laplacian's eigenvalue),
E_n = exp(-mu_n Ts) E_0: the Function stores E_0 once per field (m x m) and scales its product
per mode, instead of N matrices: one m x m by m x (2)N product per field and step.

In eigen coordinates (the network's exact modes xi = S e, toolkit.sim.layout) the same map is
diagonal: xi_nl <- E_nl xi_nl + sum_k G_{k,nl} U_{k,n}, E_nl = exp((sigma_l - mu_n) Ts), the pieces
composed entry by entry (`FieldNetwork.eigen_discretisation`): a few multiply-adds per state.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model.agents import FieldNetwork
from ..model.design import Design
from ..model.network import angular_eigenvalues
from .layout import FieldLayout, MolLayout
from .mol import (
    SampleHold,
    along_rings,
    error_coefficients,
    error_positions,
    mol_layout,
    sample_symbols,
    sparse_dm,
)

__all__ = ["composed_discretisation", "mol_discrete"]


def composed_discretisation(net: FieldNetwork, hold: SampleHold, coordinates: str = "modes"
                            ) -> tuple[np.ndarray, np.ndarray]:
    """One sample's exact map per angular mode, its pieces composed from the fast path's matrices
    (or, in eigen coordinates, from the diagonal steps of the network's exact modes).

    Parameters
    ----------
    net : FieldNetwork
        One field's network.
    hold : SampleHold
        The held input over the sample.
    coordinates : {"modes", "eigen"}
        The per-ring error coefficients (`FieldNetwork.mode_discretisation`, E_n an m x m matrix)
        or the network's exact modes (`FieldNetwork.eigen_discretisation`, E_n diagonal).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        E (N, m, m), or its diagonal (N, m) in eigen coordinates, and G (len(hold.inputs), N, m):
        e_n <- E_n e_n + sum_k G[k, n] U_{k,n}.
    """
    N, m = net.N, net.m
    diagonal = coordinates == "eigen"
    discretise = net.eigen_discretisation if diagonal else net.mode_discretisation
    E = np.ones((N, m), dtype=complex) if diagonal else np.broadcast_to(np.eye(m, dtype=complex), (N, m, m)).copy()
    G = np.zeros((len(hold.inputs), N, m), dtype=complex)
    for h, i0, i1 in hold.pieces:
        Ep, g0, g1 = discretise(h)
        E = Ep * E if diagonal else Ep @ E
        G = Ep * G if diagonal else np.einsum("nij,knj->kni", Ep, G)
        G[i0] += g0
        G[i1] += g1
    return E, G


def _with_inputs(fl: FieldLayout, G: np.ndarray, knots: list, Y: ca.MX) -> ca.MX:
    """Y plus the held input's terms, m x n_modal (column b: block b = (j, p)): a gain g_j times a
    command coefficient q -> Re g_j q + Im g_j (K q) (K: `FieldLayout.imaginary_unit`); a real
    field has no Im terms.  All of them as one product [gains] [diag(q); ...] (each column of the
    right factor holds its block's coefficients): one pass over Y in the generated C."""
    jb = [j for j, _ in fl.modes]
    K = sparse_dm(fl.imaginary_unit())
    Q = ca.mtimes(ca.DM(fl.T), ca.horzcat(*knots))  # the knots' command coefficients, one column each
    gains, coefficients = [], []
    for k in range(len(knots)):
        g = G[k][jb].T  # m x n_modal: column b the gain of block b's coefficient
        gains.append(g.real)
        coefficients.append(ca.diag(Q[:, k]))
        if np.any(g.imag):
            gains.append(g.imag)
            coefficients.append(ca.diag(ca.mtimes(K, Q[:, k])))
    return ca.mac(ca.DM(np.hstack(gains)), ca.vertcat(*coefficients), Y)


def _modes_step(fl: FieldLayout, hold: SampleHold, X: ca.MX, knots: list) -> ca.MX:
    """One field's x_next in modes coordinates as an m x n_modal matrix (column b: block b).

    E_n = exp(-mu_n Ts) E_0: the columns scaled first (E0 (X S) = E0 X S), then E_0 along the rings
    (`along_rings`), every term accumulated by a product (mac): in the generated C each is one pass
    of a vectorised loop (toolkit.codegen.cproducts)."""
    E, G = composed_discretisation(fl.net, hold)
    jb = [j for j, _ in fl.modes]
    scale = np.exp(-angular_eigenvalues(fl.net.N) * hold.sample_time)[jb]
    Xs = ca.mtimes(X, ca.DM(ca.Sparsity.diag(len(scale)), scale))
    return _with_inputs(fl, G, knots, along_rings(fl, E[0], Xs))  # E[0]: mode n = 0, mu = 0


def _eigen_step(fl: FieldLayout, hold: SampleHold, X: ca.MX, knots: list) -> ca.MX:
    """One field's x_next in eigen coordinates as an m x n_modal matrix (column b: block b, row l):
    elementwise, Re E * X + Im E * (X K^T), E_nl = exp((sigma_l - mu_n) Ts) (composed over
    the pieces), then the inputs' terms."""
    E, G = composed_discretisation(fl.net, hold, "eigen")
    Eb = E[[j for j, _ in fl.modes]].T  # m x n_modal: column b the factors of block b's mode
    Y = X * ca.DM(Eb.real)
    if np.any(Eb.imag):
        Y = Y + ca.mtimes(X, sparse_dm(fl.imaginary_unit().T)) * ca.DM(Eb.imag)
    return _with_inputs(fl, G, knots, Y)


def mol_discrete(design: Design, sample_time: float, hold: str = "foh", coordinates: str = "modes",
                 kink: float | None = None) -> ca.Function:
    """The exact discretisation of the network over one sample, `x_next = F(x, U0, U1)`.

    Parameters
    ----------
    design : Design
        The design: its network with the target parameters, the fast path's matrices.
    sample_time : float
        Ts [s], the step from x to x_next.
    hold : {"foh", "zoh"}
        First-order hold: F(x, U0, U1), the held input linear from U0 at t_k to U1 at t_k + Ts;
        zero-order hold: F(x, U0).
    coordinates : {"modes", "agents", "eigen"}
        The state's coordinates (toolkit.sim.layout); "agents" goes through the angular transform
        and back around the per-mode step; "eigen" steps every exact mode on its own (diagonal).
    kink : float, optional
        Split the sample at kink * Ts (a delayed hold's kink, frac(D/Ts)): F(x, U0, Ukink, U1)
        (FOH) or F(x, U0, Ukink) (ZOH).  None: one piece.

    Returns
    -------
    casadi.Function
        `discrete(x, U0[, Ukink][, U1]) -> x_next`, x of size 3 m N, each U of size 3 N.
    """
    sh = SampleHold(sample_time, hold, kink)
    layout: MolLayout = mol_layout(design, coordinates)
    x, knots = sample_symbols(layout, sh)
    out = []
    for name, fl in layout.fields.items():
        m, nc, xs = fl.net.m, len(fl.modes), x[layout.state_slice[name]]
        Us = [U[layout.input_slice[name]] for U in knots]
        if coordinates != "agents":
            step = _eigen_step if coordinates == "eigen" else _modes_step
            out.append(ca.vec(step(fl, sh, ca.reshape(xs, m, nc), Us)))
        else:  # positions -> the error's coefficients -> the step -> positions
            Y = _modes_step(fl, sh, error_coefficients(fl, ca.reshape(xs, fl.n_in, m).T), Us)
            out.append(ca.vec(error_positions(fl, Y).T))
    return ca.Function("discrete", [x, *knots], [ca.vertcat(*out)], ["x", *sh.inputs], ["x_next"])
