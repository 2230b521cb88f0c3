"""Control law (equ-controller), transformation (equ-transformation2), P1 and the update law
(equ-law1)-(equ-law2), as CasADi Functions with numpy wrappers.

One `FieldLaw` (toolkit.control.field) serves u and z alike; this module assembles the two fields
into the CasADi Functions, one per variant of `FUNCTIONS`, each built with a backend
(toolkit.control.backend: the plain graph, or the code generator's C loops); the numpy wrappers are
in toolkit.control.evaluate.  Per angular mode n (SPEC sections 5, 6):

    Phi_n  = Dh int_0^1 p_n(1, tau) vartheta_n(tau) dtau + int_0^1 gamma_n(1, tau) phi_n(tau) dtau,
    h_n(s) = vartheta_n(s) - Dh int_0^s p_n(s, tau) vartheta_n dtau - int_0^1 gamma_n(s, tau) phi_n dtau,
    P1_n(s) = -d_tau gamma_n(s, 1) vartheta_n(0) + (1/Dh) int_0^1 d_s gamma_n(s, tau) phi_n dtau,
    tau(t) = -4 pi sum_n int_0^1 (1 + s) Re(conj(h_n) P1_n) ds,
    Dh'    = rho Proj_[D_lo, D_hi]{tau}.

Discretisation (docs/controller.md):
* phi lives on the agent grid; int gamma phi dtau is the trapezoid rule on the rings, which in
  sine coordinates is phi_l = 2 h sum_q sin(l pi s_q) phi_q (exact for the network kernels).
* vartheta lives on a uniform actuator grid tau_k = k/K, k = 0..K, read as piecewise linear
  (exact for a first-order hold); p_n is integrated against it exactly (psi0/psi1 of
  toolkit.kernels.series).
  vartheta_n(1) = Phi_n: the law is implicit and is solved per mode as a scalar linear equation.
* Everything D-hat-dependent uses the separable structure exp(Dh (sigma_l - mu_n) s) =
  exp(Dh sigma_l s) exp(-Dh mu_n s): arrays are (modes l) x (nodes k) and (modes n) x (nodes k),
  nothing 4-D is formed.
* The actuator state enters in angular Fourier coordinates (rows k = 0..K-1; row K is the
  unknown Phi).  `to_angular_modes` converts measured values at the leaders.
"""

from __future__ import annotations

from functools import cached_property

import casadi as ca
import numpy as np

from ..model.design import Design
from ..model.network import theta_grid, to_angular_modes
from ..numerics.cx import Cx
from . import law as _law
from . import update as _update
from .backend import GRAPH, GraphBackend
from .command_filter import StepFilter, next_states, state_arguments
from .evaluate import FieldEvaluation, StepOutput, check_finite, field_function
from .field import KERNEL_FAMILIES, FieldLaw
from .fieldgraph import field_outputs, law_modes

__all__ = ["FUNCTIONS", "KERNEL_FAMILIES", "Controller"]

#: The controller's variants, by key: the full step (control law and projected update law), the
#: control law alone (kernels recomputed from Dh), the law's gains at Dh, the law from those
#: gains, and the law with its gains fixed at one Dh.  Values: the Functions' names.
FUNCTIONS = {
    "step": "controller_step",
    "law": "control_law",
    "gains": "controller_gains",
    "law_gains": "control_law_gains",
    "law_fixed": "control_law_fixed",
}

#: Inputs (without dhat) and outputs of every control-law Function.
LAW_INPUTS = ["x", "y", "z", "vt_u_re", "vt_u_im", "vt_z_re", "vt_z_im"]
LAW_OUTPUTS = ["U_u_re", "U_u_im", "U_z", "Phi_u_re", "Phi_u_im", "Phi_z_re", "Phi_z_im"]
STEP_INPUTS = [*LAW_INPUTS, "dhat", "Ts"]
STEP_OUTPUTS = [*LAW_OUTPUTS, "tau", "dhat_next"]


class Controller:
    """The delay-adaptive controller for both fields of a design, as CasADi Functions.

    Parameters
    ----------
    design : Design
        The validated design (toolkit.model.design).
    kernels : {"network", "continuum"}
        The kernel family: network-exact (the default for the agent network) or continuum.

    Examples
    --------
    >>> import toolkit
    >>> ctrl = toolkit.Controller(toolkit.load_design("designs/complex-spiral.toml"))
    >>> ctrl.function("step").name()
    'controller_step'
    """

    def __init__(self, design: Design, kernels: str = "network"):
        if kernels not in KERNEL_FAMILIES:
            raise ValueError(f"kernels must be one of {KERNEL_FAMILIES}, got {kernels!r}")
        self.design = design
        self.family = kernels
        g = design.grid
        self.K = g.actuator_nodes - 1
        self.laws = {
            fs.name: FieldLaw(fs, g.M, g.N, self.K, kernels, design.delay.lower, g.tolerance) for fs in design.fields
        }
        self._functions: dict = {}

    @property
    def shape(self) -> tuple[int, int]:
        """(M, N): rings x agents of the network."""
        return (self.design.grid.M, self.design.grid.N)

    @property
    def theta(self) -> np.ndarray:
        """Agent angles theta_j (N)."""
        return theta_grid(self.design.grid.N)

    @staticmethod
    def actuator_modes(values_at_leaders) -> np.ndarray:
        """The measured actuator state in angular modes (the controller's input form).

        Parameters
        ----------
        values_at_leaders : array_like
            vartheta(tau_k, theta_j), (K, N): the values at the leaders' angles.

        Returns
        -------
        ndarray
            The angular modes (K, N), complex, numpy FFT order.
        """
        return to_angular_modes(np.asarray(values_at_leaders), axis=-1)

    # ---------------------------------------------------------------- the variants
    def function(self, kind: str = "step", backend: GraphBackend = GRAPH, dhat: float | None = None) -> ca.Function:
        """The CasADi Function of one variant of the controller (built once, then cached).

        Parameters
        ----------
        kind : str
            A key of `FUNCTIONS`: "step" (control law and update law), "law", "gains",
            "law_gains" or "law_fixed".
        backend : GraphBackend
            How the graph is built: `toolkit.control.backend.GRAPH` (plain CasADi, evaluable
            in Python; the default) or the code generator's (toolkit.codegen.backend.C: C
            loops, generated and compiled, bit for bit the same numbers).
        dhat : float, optional
            For "law_fixed" only: the Dh its gains are fixed at (default: the design's
            delay.initial_estimate); must lie in [delay.lower, delay.upper].

        Returns
        -------
        casadi.Function
            Named `FUNCTIONS[kind]`.  Inputs and outputs (shapes: M x N positions, K x N
            actuator modes; docs/codegen.md lists them):
            step (x, y, z, vt_u_re, vt_u_im, vt_z_re, vt_z_im, dhat[2], Ts) -> (U_u_re, U_u_im,
            U_z, Phi_u_re, Phi_u_im, Phi_z_re, Phi_z_im, tau[2], dhat_next[2]), with
            implementation "safe" also the filter states q_* in and q_*_next out; law: the same
            without Ts and without tau, dhat_next; gains (dhat[2]) -> the law's gains
            (`gain_layout`); law_gains: law inputs without dhat, then the gains; law_fixed: law
            inputs without dhat.
        """
        if kind not in FUNCTIONS:
            raise ValueError(f"kind must be one of {sorted(FUNCTIONS)}, got {kind!r}")
        if kind == "law_fixed":
            dhat = float(self.design.delay.initial_estimate if dhat is None else dhat)
            lo, hi = self.design.delay.lower, self.design.delay.upper
            if not lo <= dhat <= hi:
                raise ValueError(f"dhat = {dhat} is outside [delay.lower, delay.upper] = [{lo}, {hi}]")
        elif dhat is not None:
            raise ValueError(f"dhat is an argument of the law_fixed variant only, not of {kind!r}")
        key = (kind, backend.name, dhat)
        if key not in self._functions:
            build = {
                "step": self._step,
                "law": self._law,
                "gains": self._gains,
                "law_gains": self._law_gains,
            }
            self._functions[key] = self._law_fixed(backend, dhat) if kind == "law_fixed" else build[kind](backend)
        return self._functions[key]

    # ---------------------------------------------------------------- symbolic inputs
    def _inputs(self):
        M, N, K = self.design.grid.M, self.design.grid.N, self.K
        x, y, z = (ca.MX.sym(n, M, N) for n in ("x", "y", "z"))
        th_u_re, th_u_im, th_z_re, th_z_im = (ca.MX.sym(n, K, N) for n in ("vt_u_re", "vt_u_im", "vt_z_re", "vt_z_im"))
        dhat = ca.MX.sym("dhat", 2)
        ts = ca.MX.sym("Ts")
        return x, y, z, th_u_re, th_u_im, th_z_re, th_z_im, dhat, ts

    @staticmethod
    def _positions(x, y, z) -> dict:
        return {"u": Cx(x, y), "z": Cx(z)}

    def _step(self, backend: GraphBackend) -> ca.Function:
        x, y, z, a, b, c, d, dhat, ts = self._inputs()
        pos = self._positions(x, y, z)
        filt = StepFilter(self.design, self.laws, dhat, ts)  # "safe": the command filter's states
        ou = field_outputs(self.laws["u"], pos["u"], Cx(a, b), dhat[0], True, backend, filt.issue("u"))
        oz = field_outputs(self.laws["z"], pos["z"], Cx(c, d), dhat[1], True, backend, filt.issue("z"))
        tau = ca.vertcat(ou["tau"], oz["tau"])
        dl = self.design.delay
        rho = self.design.adaptation.rho
        if self.design.adaptation.estimate == "shared":
            drive = ca.vertcat(tau[0] + tau[1], tau[0] + tau[1])
        else:
            drive = tau
        nxt = []
        for i in range(2):
            step = rho * _update.projection(dhat[i], drive[i], dl.lower, dl.upper) * ts
            nxt.append(ca.fmin(ca.fmax(dhat[i] + step, dl.lower), dl.upper))
        Uu, Uz, Pu, Pz = ou["U"], oz["U"], ou["Phi"], oz["Phi"]
        ins = [x, y, z, a, b, c, d, dhat, ts, *filt.inputs]
        outs = [*Uu.parts(), Uz.parts()[0], *Pu.parts(), *Pz.parts(), tau, ca.vertcat(*nxt), *filt.outputs]
        names = [STEP_INPUTS + filt.input_names, STEP_OUTPUTS + filt.output_names]
        return ca.Function(FUNCTIONS["step"], ins, backend.finish(ins, outs), *names)

    def _law(self, backend: GraphBackend) -> ca.Function:
        x, y, z, a, b, c, d, dhat, _ = self._inputs()
        pos = self._positions(x, y, z)
        ou = field_outputs(self.laws["u"], pos["u"], Cx(a, b), dhat[0], False, backend)
        oz = field_outputs(self.laws["z"], pos["z"], Cx(c, d), dhat[1], False, backend)
        ins = [x, y, z, a, b, c, d, dhat]
        outs = [*ou["U"].parts(), oz["U"].parts()[0], *ou["Phi"].parts(), *oz["Phi"].parts()]
        return ca.Function(FUNCTIONS["law"], ins, backend.finish(ins, outs), [*LAW_INPUTS, "dhat"], LAW_OUTPUTS)

    # ---------------------------------------------------------------- the law's gains
    def _symbolic_gains(self, backend: GraphBackend = GRAPH) -> tuple[ca.MX, dict]:
        """(dhat[2], {field: `law.gains` at dhat[i]}): the graph of the gains, built once per
        backend, for `gain_layout` and the gains Function."""
        cache = self.__dict__.setdefault("_gain_graphs", {})
        if backend.name not in cache:
            dhat = ca.MX.sym("dhat", 2)
            laws = enumerate(self.laws.items())
            cache[backend.name] = dhat, {
                name: _law.gains(law, backend.kernel_arrays(law, dhat[i]), dhat[i]) for i, (name, law) in laws
            }
        return cache[backend.name]

    @cached_property
    def gain_layout(self) -> tuple[tuple[str, str, str, tuple[int, int]], ...]:
        """The gains of the control law as the generated code passes them: (field, array, part,
        shape) for every part of `law.gains` that is not zero for every Dh (Im is absent
        for real kernels), fields u then z, arrays G1w, cg, W, parts re then im."""
        _, gains = self._symbolic_gains()
        return tuple(
            (name, key, part, x.shape)
            for name, arrays in gains.items()
            for key, val in arrays.items()
            for part, x in (("re", val.re), ("im", val.im))
            if x is not None
        )

    @staticmethod
    def gain_names(layout) -> list[str]:
        """Input names of the gains.

        Parameters
        ----------
        layout : tuple
            `gain_layout` (or a part of it).

        Returns
        -------
        list of str
            G1w_u_re, ... in layout order.
        """
        return [f"{key}_{name}_{part}" for name, key, part, _ in layout]

    def _gains_from_parts(self, parts) -> dict:
        """{field: {array: Cx}} from the flat parts in `gain_layout` order."""
        gains: dict = {name: {} for name in self.laws}
        for (name, key, part, _), x in zip(self.gain_layout, parts):
            c = gains[name].setdefault(key, Cx(None, None))
            setattr(c, part, x)
        return gains

    def _gains(self, backend: GraphBackend) -> ca.Function:
        """controller_gains(dhat[2]) -> the control law's gains at Dh (`gain_layout`: G1w, cg, W
        of u, then of z): everything of the law that depends on Dh.  `control_law_gains` with
        these gains is the control law at Dh; computing them once per new Dh (after the update,
        before the next sample) takes the kernels off the sample's critical path."""
        dhat, gains = self._symbolic_gains(backend)
        outs = [getattr(gains[name][key], part) for name, key, part, _ in self.gain_layout]
        outs = backend.finish([dhat], outs)
        return ca.Function(FUNCTIONS["gains"], [dhat], outs, ["dhat"], self.gain_names(self.gain_layout))

    def _law_from_gains(self, gains: dict, backend: GraphBackend):
        """Symbolic inputs (x, y, z, vt_*) and the outputs U, Phi of the law from the gains
        {field: {array: Cx}} (constants or symbols)."""
        x, y, z, a, b, c, d, _, _ = self._inputs()
        pos, th = self._positions(x, y, z), {"u": Cx(a, b), "z": Cx(c, d)}
        outs = {name: law_modes(law, pos[name], th[name], gains[name], backend) for name, law in self.laws.items()}
        (_, Pu, Uu), (_, Pz, Uz) = outs["u"], outs["z"]
        return [x, y, z, a, b, c, d], [*Uu.parts(), Uz.parts()[0], *Pu.parts(), *Pz.parts()]

    def _law_gains(self, backend: GraphBackend) -> ca.Function:
        """control_law_gains(x, y, z, vt_*, *gains) -> U and Phi: the control law from gains
        computed beforehand by the gains Function (at the current Dh); the same outputs as the
        law at that Dh, without computing a kernel."""
        names = self.gain_names(self.gain_layout)
        syms = [ca.MX.sym(n, *shape) for n, (*_, shape) in zip(names, self.gain_layout)]
        ins, outs = self._law_from_gains(self._gains_from_parts(syms), backend)
        outs = backend.finish(ins + syms, outs)
        return ca.Function(FUNCTIONS["law_gains"], ins + syms, outs, LAW_INPUTS + names, LAW_OUTPUTS)

    def _law_fixed(self, backend: GraphBackend, dhat: float) -> ca.Function:
        """control_law_fixed(x, y, z, vt_*) -> U and Phi: the control law with its gains computed
        once, at dhat, for operation with a known delay (Dh constant); the gains are constants
        of the generated code."""
        values = [ca.DM(v) for v in self.function("gains").call([ca.DM([dhat, dhat])])]
        ins, outs = self._law_from_gains(self._gains_from_parts(values), backend)
        outs = backend.finish(ins, outs)
        return ca.Function(FUNCTIONS["law_fixed"], ins, outs, LAW_INPUTS, LAW_OUTPUTS)

    # ---------------------------------------------------------------- diagnostics
    def field_function(self, name: str) -> ca.Function:
        """Per-field diagnostics as one Function (plain graph; `evaluate.field_function`).

        Parameters
        ----------
        name : {"u", "z"}
            The field.

        Returns
        -------
        casadi.Function
            (pos_re, pos_im (M x N), vt_re, vt_im (K x N), dhat) -> Phi (re, im; 1 x N), h, P1
            (form A), P1 (form B) (re, im; (K+1) x N each), tau.
        """
        cache = self.__dict__.setdefault("_field_fns", {})
        if name not in cache:
            cache[name] = field_function(self.laws[name])
        return cache[name]

    # ---------------------------------------------------------------- numpy wrappers
    def evaluate_field(self, name: str, positions, vartheta_modes, dhat: float) -> FieldEvaluation:
        """One field's control law and update-law pieces at one state (`field_function`).

        Parameters
        ----------
        name : {"u", "z"}
            The field.
        positions : array_like
            Positions of every agent, (M, N), complex for u (x + jy), real for z.
        vartheta_modes : array_like
            The actuator state in angular modes, (K, N), complex (rows tau_k = k/K, k < K).
        dhat : float
            The delay estimate.

        Returns
        -------
        FieldEvaluation
            Phi (N,), h, P1 and P1 form B ((K+1, N)), tau; NumericalOverflow if any is not finite.
        """
        positions = np.asarray(positions, dtype=complex)
        th = np.asarray(vartheta_modes, dtype=complex)
        res = self.field_function(name)(positions.real, positions.imag, th.real, th.imag, float(dhat))
        res = [np.asarray(r) for r in res]
        out = FieldEvaluation(
            Phi=(res[0] + 1j * res[1]).ravel(),
            h=res[2] + 1j * res[3],
            P1=res[4] + 1j * res[5],
            P1_form_b=res[6] + 1j * res[7],
            tau=float(res[8].item()),
        )
        check_finite({"Phi": out.Phi, "h": out.h, "P1": out.P1, "P1_form_b": out.P1_form_b, "tau": out.tau})
        return out

    def step(self, x, y, z, vartheta_u, vartheta_z, dhat, sample_time: float, filter_state=None) -> StepOutput:
        """One controller step from numpy arrays (the plain-graph "step" Function).

        Parameters
        ----------
        x, y, z : array_like
            Measured positions of every agent, (M, N) each, leader rings included.
        vartheta_u, vartheta_z : array_like
            The actuator states in angular modes, (K, N) complex each.
        dhat : float or array_like
            The delay estimates [Dh_u, Dh_z] (a number for a shared estimate).
        sample_time : float
            Ts, over which the update law is integrated.
        filter_state : dict, optional
            Implementation "safe": the command filter's states {field: (2, Nm) complex}
            (default zero; `StepOutput.filter_next` of the previous step).

        Returns
        -------
        StepOutput
            U, Phi, tau and the next estimates (and filter states) per field; NumericalOverflow
            if not finite.
        """
        vu = np.asarray(vartheta_u, dtype=complex)
        vz = np.asarray(vartheta_z, dtype=complex)
        dh = np.broadcast_to(np.asarray(dhat, dtype=float), (2,))
        fn = self.function("step")
        impl = self.design.control.implementation
        extra = state_arguments(self.laws, impl, filter_state)
        r = [np.asarray(v) for v in fn(x, y, z, vu.real, vu.imag, vz.real, vz.imag, dh, sample_time, *extra)]
        out = StepOutput(
            U={"u": (r[0] + 1j * r[1]).ravel(), "z": r[2].ravel()},
            Phi={"u": (r[3] + 1j * r[4]).ravel(), "z": (r[5] + 1j * r[6]).ravel()},
            tau={"u": float(r[7].ravel()[0]), "z": float(r[7].ravel()[1])},
            dhat_next={"u": float(r[8].ravel()[0]), "z": float(r[8].ravel()[1])},
            filter_next=next_states(self.laws, impl, r[9:]),
        )
        check_finite({"U": out.U, "tau": out.tau, "dhat": out.dhat_next})
        return out
