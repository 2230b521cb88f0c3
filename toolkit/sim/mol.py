"""The method-of-lines model of the agent network (equ-disu), (equ-bdu), (bnd-U), (equ-bdz),
(equ-bdz1) as CasADi objects other CasADi tools can load (docs/export.md):

* `mol_model`: the ODE x' = f(x, U) as a `Function` `ode(x, U) -> xdot`, with its `MolLayout`;
* `mol_integrator`: CVODES over one sample with the held input, the options of the simulator's
  reference backend (`CasadiBackend` builds its integrator here, `network_integrator`);
* `mol_discrete` (toolkit.sim.discrete): the exact per-mode discretisation, the fast path's matrices;
* `layout_functions`: the layout's pack and unpack as Functions, for users without the toolkit.

The three models share the state and input layout (toolkit.sim.layout) and the held input of one
sample (`SampleHold`): the plant receives the command through the unknown delay, so within a sample
[t_k, t_k + Ts] the held input is linear (first-order hold) or constant (zero-order hold) between
the sample's ends, or, when D/Ts is not an integer, between the ends and the hold's kink at
t_k + a Ts, a = frac(D/Ts) (`kink`).  Their inputs are the held input's values there: "U0" at t_k,
"Ukink" at the kink, "U1" at t_k + Ts (FOH); the value on each piece, "U0" then "Ukink" (ZOH).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sps

from ..codegen.cproducts import with_c_products
from ..exceptions import SimulationError
from ..model.agents import field_networks
from ..model.design import Design
from .delay import HOLDS
from .layout import FieldLayout, MolLayout

__all__ = [
    "INTEGRATOR_OPTIONS",
    "SampleHold",
    "mol_integrator",
    "mol_layout",
    "mol_model",
    "network_integrator",
    "along_rings",
    "error_coefficients",
    "error_positions",
    "layout_functions",
    "sample_symbols",
    "sparse_dm",
    "with_c_loops",
]

#: The reference backend's CVODES options (toolkit.sim.plant.CasadiBackend).
INTEGRATOR_OPTIONS = {"rtol": 1e-10, "atol": 1e-12, "linear_solver": "qr"}


def sparse_dm(mat) -> ca.DM:
    """A scipy sparse matrix as a sparse CasADi DM (the same pattern)."""
    coo = sps.coo_matrix(mat)
    return ca.DM.triplet(coo.row.tolist(), coo.col.tolist(), ca.DM(coo.data.astype(float)), *coo.shape)


@dataclass(frozen=True)
class SampleHold:
    """The held input over one sample [0, Ts]: its pieces and the values that define it.

    hold "foh": linear between knots, inputs the values at the knots; "zoh": constant on each
    piece, inputs the value on each piece.  kink: None (one piece) or a in (0, 1), a second knot
    at a Ts (where a delayed hold turns: a = frac(D/Ts), `toolkit.sim.delay.kink_fraction`)."""

    sample_time: float
    hold: str = "foh"
    kink: float | None = None

    def __post_init__(self):
        if self.hold not in HOLDS:
            raise SimulationError("hold", f"must be one of {', '.join(HOLDS)}, got {self.hold!r}")
        if not (np.isfinite(self.sample_time) and self.sample_time > 0):
            raise SimulationError("sample_time", f"must be a positive number, got {self.sample_time}")
        if self.kink is not None and not 0.0 < self.kink < 1.0:
            raise SimulationError("kink", f"must lie in (0, 1) (a fraction of the sample), got {self.kink}")

    @property
    def inputs(self) -> tuple[str, ...]:
        """Names of the held input's values, in call order."""
        names = ("U0",) if self.kink is None else ("U0", "Ukink")
        return (*names, "U1") if self.hold == "foh" else names

    @property
    def pieces(self) -> tuple[tuple[float, int, int], ...]:
        """(duration, index of the value at its start, at its end) of each piece."""
        Ts = self.sample_time
        ends = (Ts,) if self.kink is None else (self.kink * Ts, Ts - self.kink * Ts)
        if self.hold == "foh":
            return tuple((h, i, i + 1) for i, h in enumerate(ends))
        return tuple((h, i, i) for i, h in enumerate(ends))

    def to_dict(self) -> dict:
        """Plain-data form.

        Returns
        -------
        dict
            sample_time, hold, kink, inputs, pieces.
        """
        return {"sample_time": self.sample_time, "hold": self.hold, "kink": self.kink,
                "inputs": list(self.inputs), "pieces": [list(p) for p in self.pieces]}


def mol_layout(design: Design, coordinates: str = "modes") -> MolLayout:
    """The state and input layout of a design's network (toolkit.sim.layout).

    Parameters
    ----------
    design : Design
        The design (its M x N grid and target parameters).
    coordinates : {"modes", "agents", "eigen"}
        Angular modes of the error about the formation, positions of the follower rings, or the
        network's exact modes (each angular mode's chain diagonalised).

    Returns
    -------
    MolLayout
        Its blocks, `pack` / `unpack` and the real linear ODE.
    """
    return MolLayout(field_networks(design), coordinates)


def _rhs(layout: MolLayout, x, U):
    """A x + c + B U as sparse DM times MX (a modes or eigen coordinate B as the mode input matrix times
    the angular transform of the command: its dense product would have 4 N^2 entries for u)."""
    out = []
    for name, fl in layout.fields.items():
        A, c, B = fl.operator()
        xs, Us = x[layout.state_slice[name]], U[layout.input_slice[name]]
        if layout.coordinates != "agents":
            drive = ca.mtimes(sparse_dm(fl.mode_input()), ca.mtimes(ca.DM(fl.T), Us))
        else:
            drive = ca.mtimes(sparse_dm(B), Us) + ca.DM(c)
        out.append(ca.mtimes(sparse_dm(A), xs) + drive)
    return ca.vertcat(*out)


def mol_model(design: Design, coordinates: str = "modes") -> tuple[ca.Function, MolLayout]:
    """The network's ODE as a CasADi Function `ode(x, U) -> xdot` (equ-disu).

    Parameters
    ----------
    design : Design
        The design (grid, target parameters, leaders f and g).
    coordinates : {"modes", "agents", "eigen"}
        "modes": x the angular coefficients of the error about the target formation (x' = A x + B U);
        "agents": x the follower positions (x' = A x + c + B U); "eigen": x the network's exact
        modes (x' = A x + B U, A diagonal).  toolkit.sim.layout.

    Returns
    -------
    (casadi.Function, MolLayout)
        ode with inputs x (3 m N) and U (3 N: the command at ring M-1 [Re U_u, Im U_u, U_z]),
        output xdot (3 m N) in L/s; and the layout of x and U.
    """
    layout = mol_layout(design, coordinates)
    x = ca.MX.sym("x", layout.size)
    U = ca.MX.sym("U", layout.input_size)
    ode = ca.Function("ode", [x, U], [_rhs(layout, x, U)], ["x", "U"], ["xdot"])
    return ode, layout


def network_integrator(layout: MolLayout, rtol: float = INTEGRATOR_OPTIONS["rtol"],
                       atol: float = INTEGRATOR_OPTIONS["atol"],
                       linear_solver: str = INTEGRATOR_OPTIONS["linear_solver"]) -> ca.Function:
    """CVODES over a unit interval in scaled time r = (t - t_a)/h with parameters (h, w0, w1):
    dx/dr = h f(x, w0 + (w1 - w0) r), the input linear on [t_a, t_a + h].

    Parameters
    ----------
    layout : MolLayout
        The coordinates.
    rtol, atol : float
        CVODES' relative and absolute tolerances.
    linear_solver : str
        CVODES' linear solver (the Jacobian A is sparse).

    Returns
    -------
    casadi.Function
        The integrator `network` (x0, p = [h, w0, w1]) -> xf.
    """
    n, p = layout.size, layout.input_size
    x = ca.MX.sym("x", n)
    par = ca.MX.sym("p", 1 + 2 * p)
    r = ca.MX.sym("r")
    h, w0, w1 = par[0], par[1 : 1 + p], par[1 + p :]
    ode = h * _rhs(layout, x, w0 + (w1 - w0) * r)
    opts = {"abstol": atol, "reltol": rtol, "linear_solver": linear_solver, "max_num_steps": 1_000_000}
    return ca.integrator("network", "cvodes", {"x": x, "p": par, "t": r, "ode": ode}, 0.0, 1.0, opts)


def sample_symbols(layout: MolLayout, hold: SampleHold) -> tuple[ca.MX, list]:
    """The symbols of a one-sample model: x, and one U per value of the held input."""
    return ca.MX.sym("x", layout.size), [ca.MX.sym(nm, layout.input_size) for nm in hold.inputs]


def mol_integrator(design: Design, sample_time: float, hold: str = "foh", coordinates: str = "modes",
                   kink: float | None = None, rtol: float = INTEGRATOR_OPTIONS["rtol"],
                   atol: float = INTEGRATOR_OPTIONS["atol"],
                   linear_solver: str = INTEGRATOR_OPTIONS["linear_solver"]) -> ca.Function:
    """One sample of the network under the held input, integrated by CVODES (the reference backend).

    Parameters
    ----------
    design : Design
        The design.
    sample_time : float
        Ts [s].
    hold : {"foh", "zoh"}
        First-order hold (inputs: the values at the knots) or zero-order hold (the value on each piece).
    coordinates : {"modes", "agents", "eigen"}
        The state's coordinates (toolkit.sim.layout).
    kink : float, optional
        Split the sample at kink * Ts (a delayed hold's kink, frac(D/Ts)); None: one piece.
    rtol, atol, linear_solver
        CVODES' options, by default those of the reference backend (`INTEGRATOR_OPTIONS`).

    Returns
    -------
    casadi.Function
        `integrator(x, U0[, Ukink][, U1]) -> x_next` (`SampleHold.inputs`), each U of size 3 N;
        one CVODES call per piece, in scaled time.
    """
    sh = SampleHold(sample_time, hold, kink)
    layout = mol_layout(design, coordinates)
    integ = network_integrator(layout, rtol, atol, linear_solver)
    x, knots = sample_symbols(layout, sh)
    xk = x
    for h, i0, i1 in sh.pieces:
        xk = integ(x0=xk, p=ca.vertcat(h, knots[i0], knots[i1]))["xf"]
    return ca.Function("integrator", [x, *knots], [xk], ["x", *sh.inputs], ["x_next"])


def along_rings(fl: FieldLayout, Z: np.ndarray, X):
    """CasADi: a complex m x m Z acting along the rings on the m x n_modal real coefficients X
    (column b: block b), Re Z X + Im Z (X K^T), K the multiplication by j of the kept coefficients
    (`FieldLayout.imaginary_unit`); a real Z is one product."""
    Y = ca.mtimes(ca.DM(Z.real), X)
    if np.any(Z.imag):
        Y = ca.mac(ca.DM(Z.imag), ca.mtimes(X, sparse_dm(fl.imaginary_unit().T)), Y)
    return Y


def error_coefficients(fl: FieldLayout, R):
    """CasADi: m x n_in follower positions (the real form of each ring, `FieldLayout.to_real`) ->
    m x n_modal angular coefficients of the error about the formation (column b: block b)."""
    return ca.mtimes(R - ca.DM(fl.to_real(fl.net.formation[1:-1])), ca.DM(fl.T.T))


def error_positions(fl: FieldLayout, Q):
    """The inverse of `error_coefficients`."""
    return ca.DM(fl.to_real(fl.net.formation[1:-1])) + ca.mtimes(Q, ca.DM(fl.Tinv.T))


def layout_functions(layout: MolLayout) -> tuple[ca.Function, ca.Function]:
    """The layout's `pack` and `unpack` as Functions of the M x N coordinates x, y, z of every
    agent, for users without the toolkit.

    Parameters
    ----------
    layout : MolLayout
        The layout.

    Returns
    -------
    (casadi.Function, casadi.Function)
        `pack(px, py, pz) -> x` (M x N each: x and y of u = x + jy, and z; the leader rings are not
        read) and `unpack(x, U) -> (px, py, pz)` (ring 0 at f, ring M-1 at g + U).
    """
    M, N, m = layout.M, layout.N, layout.m
    P = [ca.MX.sym(nm, M, N) for nm in ("px", "py", "pz")]
    x, U = ca.MX.sym("x", layout.size), ca.MX.sym("U", layout.input_size)
    given = {"u": P[:2], "z": P[2:]}
    states, rows = [], []
    for name, fl in layout.fields.items():
        R = ca.horzcat(*[p[1:-1, :] for p in given[name]])  # m x n_in
        xs = x[layout.state_slice[name]]
        if layout.coordinates == "agents":
            states.append(ca.vec(R.T))
            R = ca.reshape(xs, fl.n_in, m).T
        elif layout.coordinates == "modes":
            states.append(ca.vec(error_coefficients(fl, R)))
            R = error_positions(fl, ca.reshape(xs, m, len(fl.modes)))
        else:  # eigen: the ring transform after the angular one (Chain.eigen_transform)
            states.append(ca.vec(along_rings(fl, fl.net.chain.eigen_transform, error_coefficients(fl, R))))
            R = error_positions(fl, along_rings(fl, fl.net.chain.eigen_inverse, ca.reshape(xs, m, len(fl.modes))))
        first = ca.DM(fl.to_real(fl.net.leader0)).T
        last = ca.DM(fl.to_real(fl.net.leader1)).T + U[layout.input_slice[name]].T
        full = ca.vertcat(first, R, last)  # M x n_in
        rows += [full[:, k * N : (k + 1) * N] for k in range(len(fl.parts))]
    pack = ca.Function("pack", P, [ca.vertcat(*states)], ["px", "py", "pz"], ["x"])
    return pack, ca.Function("unpack", [x, U], rows, ["x", "U"], ["px", "py", "pz"])


def with_c_loops(fn: ca.Function) -> ca.Function:
    """fn with its products as the code generator's C loops (toolkit.codegen.cproducts), for
    `Function.generate` only: the same arithmetic in the same order, vectorised by the compiler;
    the returned Function has no evaluation in Python.

    Parameters
    ----------
    fn : casadi.Function
        An MX Function (the discrete model).

    Returns
    -------
    casadi.Function
        The same name, inputs and outputs.
    """
    ins = [ca.MX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
    outs = fn.call(ins, True, False)
    return ca.Function(fn.name(), ins, with_c_products(ins, outs), fn.name_in(), fn.name_out())
