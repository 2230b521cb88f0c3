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
    Dh'    = rho Proj_[D_lo, D_hi]{tau}                (adaptation.law = "paper", as printed),
    Dh'    = rho Proj_[D_lo, D_hi]{tau / (1 + N)}      ("normalized"; N from the Lyapunov
             functional V1, toolkit.control.functional; docs/adaptation.md).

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

import casadi as ca
import numpy as np

from ..model.design import Design
from ..model.network import theta_grid, to_angular_modes
from ..numerics.cx import Cx
from . import update as _update
from .backend import GRAPH, GraphBackend
from .command_filter import StepFilter, state_arguments
from .evaluate import PIECES, FieldEvaluation, StepOutput, check_finite, field_function, step_output
from .field import KERNEL_FAMILIES, FieldLaw
from .fieldgraph import field_outputs
from .functional import NormalizerWeights, combine
from .variants import FUNCTIONS, LAW_INPUTS, LAW_OUTPUTS, GainVariants

__all__ = ["FUNCTIONS", "KERNEL_FAMILIES", "STEP_OUTPUTS", "Controller"]

STEP_INPUTS = [*LAW_INPUTS, "dhat", "Ts"]
#: The step's outputs; the normalised law adds `LYAPUNOV_OUTPUTS`.
STEP_OUTPUTS = [*LAW_OUTPUTS, "tau", "dhat_next"]
LYAPUNOV_OUTPUTS = ["V", "normaliser"]


class Controller(GainVariants):
    """The delay-adaptive controller for both fields of a design, as CasADi Functions.

    Parameters
    ----------
    design : Design
        The validated design (toolkit.model.design); its [adaptation] table chooses the update
        law (docs/adaptation.md).
    kernels : {"network", "continuum"}
        The kernel family: network-exact (the default for the agent network) or continuum.
    weights : NormalizerWeights, optional
        b1, b2 of the Lyapunov functional, needed by the normalised law's step
        (`toolkit.proof.normalizer_weights(design)` computes them from the design).

    Examples
    --------
    >>> import toolkit
    >>> d = toolkit.load_design("designs/complex-spiral.toml")
    >>> ctrl = toolkit.Controller(d, weights=toolkit.normalizer_weights(d))
    >>> ctrl.function("step").name_out()[-2:]
    ['V', 'normaliser']
    """

    def __init__(self, design: Design, kernels: str = "network", weights: NormalizerWeights | None = None):
        if kernels not in KERNEL_FAMILIES:
            raise ValueError(f"kernels must be one of {KERNEL_FAMILIES}, got {kernels!r}")
        self.design = design
        self.family = kernels
        self.weights = weights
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
            U_z, Phi_u_re, Phi_u_im, Phi_z_re, Phi_z_im, tau[2], dhat_next[2]), under the
            normalised law also V[2] (the functional of each field) and normaliser[2] (1 + N of
            each estimate), and with implementation "safe" the filter states q_* in (after Ts)
            and q_*_next out (last); law: the same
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

    @property
    def normalised(self) -> bool:
        """Whether the step runs the normalised law (adaptation.law = "normalized")."""
        return self.design.adaptation.law == "normalized"

    def _step(self, backend: GraphBackend) -> ca.Function:
        x, y, z, a, b, c, d, dhat, ts = self._inputs()
        pos = self._positions(x, y, z)
        ad, dl = self.design.adaptation, self.design.delay
        functional = ad.functional if self.normalised else None
        if functional is not None and self.weights is None:
            raise ValueError("the normalised law needs the weights b1, b2 (toolkit.proof.normalizer_weights(design))")
        filt = StepFilter(self.design, self.laws, dhat, ts)  # "safe": the command filter's states
        th = {"u": Cx(a, b), "z": Cx(c, d)}
        out = {
            f: field_outputs(self.laws[f], pos[f], th[f], dhat[i], True, backend, functional, filt.issue(f))
            for i, f in enumerate(th)
        }
        tau = ca.vertcat(out["u"]["tau"], out["z"]["tau"])
        shared = ad.estimate == "shared"
        drive = ca.vertcat(tau[0] + tau[1], tau[0] + tau[1]) if shared else tau
        extra, normaliser = [], [None, None]
        if functional is not None:
            V = ca.vertcat(*(combine(out[f]["pieces"], dhat[i], self.weights, functional) for i, f in enumerate(th)))
            scale = (lambda i: 1.0 / dhat[i]) if ad.scaling == "V/Dh" else (lambda i: 1.0)
            N = [(V[0] + V[1]) * scale(i) for i in range(2)] if shared else [V[i] * scale(i) for i in range(2)]
            normaliser = [1.0 + n for n in N]
            extra = [V, ca.vertcat(*normaliser)]
        nxt = [_update.estimate_step(dhat[i], drive[i], ad.rho, ts, dl.lower, dl.upper, normaliser[i]) for i in range(2)]
        Uu, Uz, Pu, Pz = out["u"]["U"], out["z"]["U"], out["u"]["Phi"], out["z"]["Phi"]
        ins = [x, y, z, a, b, c, d, dhat, ts, *filt.inputs]
        outs = [*Uu.parts(), Uz.parts()[0], *Pu.parts(), *Pz.parts(), tau, ca.vertcat(*nxt), *extra, *filt.outputs]
        names = [STEP_INPUTS + filt.input_names, STEP_OUTPUTS + (LYAPUNOV_OUTPUTS if extra else []) + filt.output_names]
        return ca.Function(FUNCTIONS["step"], ins, backend.finish(ins, outs), *names)

    def _law(self, backend: GraphBackend) -> ca.Function:
        x, y, z, a, b, c, d, dhat, _ = self._inputs()
        pos = self._positions(x, y, z)
        ou = field_outputs(self.laws["u"], pos["u"], Cx(a, b), dhat[0], False, backend)
        oz = field_outputs(self.laws["z"], pos["z"], Cx(c, d), dhat[1], False, backend)
        ins = [x, y, z, a, b, c, d, dhat]
        outs = [*ou["U"].parts(), oz["U"].parts()[0], *ou["Phi"].parts(), *oz["Phi"].parts()]
        return ca.Function(FUNCTIONS["law"], ins, backend.finish(ins, outs), [*LAW_INPUTS, "dhat"], LAW_OUTPUTS)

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
            (form A), P1 (form B) (re, im; (K+1) x N each), tau, and the Lyapunov functional's
            pieces (`evaluate.PIECES`, field totals).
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
            Phi (N,), h, P1 and P1 form B ((K+1, N)), tau and the functional's pieces;
            NumericalOverflow if any is not finite.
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
            pieces={k: float(v.item()) for k, v in zip(PIECES, res[9:])},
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
            U, Phi, tau and the next estimates per field (under the normalised law also V and
            the normaliser; with "safe" the filter states); NumericalOverflow if not finite.
        """
        vu = np.asarray(vartheta_u, dtype=complex)
        vz = np.asarray(vartheta_z, dtype=complex)
        dh = np.broadcast_to(np.asarray(dhat, dtype=float), (2,))
        fn = self.function("step")
        extra = state_arguments(self.laws, self.design.control.implementation, filter_state)
        r = fn(x, y, z, vu.real, vu.imag, vz.real, vz.imag, dh, sample_time, *extra)
        return step_output([np.asarray(v) for v in r], fn.name_out())
