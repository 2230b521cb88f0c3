"""Control law (equ-controller), transformation (equ-transformation2), P1 and the update law
(equ-law1)-(equ-law2), as CasADi Functions with numpy wrappers.

One `FieldLaw` (toolkit/fieldlaw.py) serves u and z alike; this module assembles the two fields
into the CasADi Functions and the numpy wrappers.  Per angular mode n (SPEC sections 5, 6):

    Phi_n  = Dh int_0^1 p_n(1, tau) vartheta_n(tau) dtau + int_0^1 gamma_n(1, tau) phi_n(tau) dtau,
    h_n(s) = vartheta_n(s) - Dh int_0^s p_n(s, tau) vartheta_n dtau - int_0^1 gamma_n(s, tau) phi_n dtau,
    P1_n(s) = -d_tau gamma_n(s, 1) vartheta_n(0) + (1/Dh) int_0^1 d_s gamma_n(s, tau) phi_n dtau,
    tau(t) = -4 pi sum_n int_0^1 (1 + s) Re(conj(h_n) P1_n) ds,
    Dh'    = rho Proj_[D_lo, D_hi]{tau}.

Discretisation (docs/controller.md):
* phi lives on the agent grid; int gamma phi dtau is the trapezoid rule on the rings, which in
  sine coordinates is phi_l = 2 h sum_q sin(l pi s_q) phi_q (exact for the network kernels).
* vartheta lives on a uniform actuator grid tau_k = k/K, k = 0..K, read as piecewise linear
  (exact for a first-order hold); p_n is integrated against it exactly (series.psi0/psi1).
  vartheta_n(1) = Phi_n: the law is implicit and is solved per mode as a scalar linear equation.
* Everything D-hat-dependent uses the separable structure exp(Dh (sigma_l - mu_n) s) =
  exp(Dh sigma_l s) exp(-Dh mu_n s): arrays are (modes l) x (nodes k) and (modes n) x (nodes k),
  nothing 4-D is formed.
* The actuator state enters in angular Fourier coordinates (rows k = 0..K-1; row K is the
  unknown Phi).  `to_angular_modes` converts measured values at the leaders.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from . import fieldlaw_c
from .ckernel import CReductions, Reductions, straight_line
from .cproducts import with_c_products
from .cx import Cx
from .design import Design
from .fieldlaw import KERNEL_FAMILIES, FieldLaw
from .fourier import angular_idft
from .network import theta_grid, to_angular_modes

__all__ = ["KERNEL_FAMILIES", "Controller", "FieldLaw", "NumericalOverflow", "StepOutput", "projection"]


#: Inputs (without dhat) and outputs of every control-law Function.
_LAW_IN = ["x", "y", "z", "vt_u_re", "vt_u_im", "vt_z_re", "vt_z_im"]
_LAW_OUT = ["U_u_re", "U_u_im", "U_z", "Phi_u_re", "Phi_u_im", "Phi_z_re", "Phi_z_im"]


class NumericalOverflow(ArithmeticError):
    """A controller quantity is not finite: reported, never passed on as NaN."""


def projection(dhat, tau, lower: float, upper: float):
    """Proj_[lower, upper]{tau} (equ-law2); works on numbers and CasADi expressions."""
    at_lower = ca.logic_and(dhat <= lower, tau < 0)
    at_upper = ca.logic_and(dhat >= upper, tau > 0)
    return ca.if_else(ca.logic_or(at_lower, at_upper), 0.0, tau)


@dataclass(frozen=True)
class StepOutput:
    """One controller step, numpy: U at the leaders, Phi modes, tau, next Dh per field."""

    U: dict
    Phi: dict
    tau: dict
    dhat_next: dict


class Controller:
    """The delay-adaptive controller for both fields of a design.

    kernels: "network" (network-exact, the default for the agent network) or "continuum".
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

    @property
    def shape(self) -> tuple[int, int]:
        return (self.design.grid.M, self.design.grid.N)

    # ---------------------------------------------------------------- symbolic inputs
    def _inputs(self):
        M, N, K = self.design.grid.M, self.design.grid.N, self.K
        x, y, z = (ca.MX.sym(n, M, N) for n in ("x", "y", "z"))
        th_u_re, th_u_im, th_z_re, th_z_im = (ca.MX.sym(n, K, N) for n in ("vt_u_re", "vt_u_im", "vt_z_re", "vt_z_im"))
        dhat = ca.MX.sym("dhat", 2)
        ts = ca.MX.sym("Ts")
        return x, y, z, th_u_re, th_u_im, th_z_re, th_z_im, dhat, ts

    def _positions(self, x, y, z) -> dict:
        return {"u": Cx(x, y), "z": Cx(z)}

    def _leader_values(self, law: FieldLaw, Phi: Cx) -> tuple[Cx, Cx]:
        """All N modes of Phi, and U at the leaders: vartheta(1) = w_M U."""
        U = angular_idft(Phi, law.N, law.real_field) * (1.0 / complex(law.weights[-1]))
        return law.full_spectrum(Phi), U

    @staticmethod
    def _used_columns(law: FieldLaw, th: Cx) -> Cx:
        """A real field reads modes n = 0..N/2 of its actuator state."""
        if law.Nm == law.N:
            return th
        cols = law.used_modes.tolist()
        return Cx(th.re[:, cols], th.im[:, cols])

    def _law_modes(self, name: str, u: Cx, th: Cx, gains: dict, c_loops: bool) -> tuple[Cx, Cx, Cx]:
        """(Phi of the computed modes, Phi of all N modes, U at the leaders) of one field from its
        gains (`FieldLaw.gains`: expressions of Dh, input symbols or constants): the ring and
        history sums (`ckernel.Reductions`, or its C loops when c_loops), then the short
        transforms of the 1 x N results as straight-line code (fast in C), in the reference too,
        so that the two agree bit for bit.  Constant gains cg are written into that code, where
        the modes whose cg is zero fold away (|n| >= 16 at Dh = 4 on the paper's design:
        0.15 us); others are passed."""
        law = self.laws[name]
        sums = law.fixed_reductions(gains, u, th, CReductions if c_loops else Reductions)

        def tail(ring, hist, cg):
            Phi = law.fixed_modes({"cg": cg}, ring, hist)
            return (Phi, *self._leader_values(law, Phi))

        cg = gains["cg"]
        if all(p is None or isinstance(p, ca.DM) for p in (cg.re, cg.im)):
            return straight_line(f"fixed_modes_{name}", lambda ring, hist: tail(ring, hist, cg), *sums)
        return straight_line(f"fixed_modes_{name}", tail, *sums, cg)

    def _field_outputs(self, name: str, u: Cx, th: Cx, dhat, update: bool, c_loops: bool = False) -> dict:
        """The control law at dhat through its gains (the one implementation of the law), and with
        update the transformation h, P1 and tau of the update law."""
        law = self.laws[name]
        arrays = law.kernel_arrays(dhat, c_loops)
        Phi, Phi_all, U = self._law_modes(name, u, th, law.gains(arrays, dhat), c_loops)
        out = {"Phi": Phi_all, "U": U, "arrays": arrays}
        if update:
            th = self._used_columns(law, th)
            rows = Cx(ca.horzcat(th.re.T, Phi.re.T), ca.horzcat(th.im.T, Phi.im.T))  # Nm x (K+1)
            phi_ln = law.modal_positions(u, c_loops)
            if c_loops:  # h, P1 and tau in C loops only: nothing else reads h and P1
                out.update(tau=fieldlaw_c.tau(law, arrays, dhat, rows, law.predicted_pairs(arrays, phi_ln)), phi_ln=phi_ln)
            else:
                pred = law.predicted(arrays, phi_ln)
                h = law.transformation(arrays, dhat, phi_ln, rows, predicted=pred)
                p1 = law.p1(arrays, phi_ln, rows[:, 0], predicted=pred)
                out.update(h=h, P1=p1, tau=law.tau(h, p1), phi_ln=phi_ln)
        return out

    @cached_property
    def step_function(self) -> ca.Function:
        """controller_step(x, y, z, vt_u_re, vt_u_im, vt_z_re, vt_z_im, dhat[2], Ts)
        -> (U_u_re, U_u_im, U_z, Phi_u_re, Phi_u_im, Phi_z_re, Phi_z_im, tau[2], dhat_next[2])."""
        return self._step(c_loops=False)

    @cached_property
    def step_function_c(self) -> ca.Function:
        """`step_function` with the law's reductions as C loops, for code generation only (no
        evaluation in Python); the generated C equals `step_function` bit for bit."""
        return self._step(c_loops=True)

    def _step(self, c_loops: bool) -> ca.Function:
        x, y, z, a, b, c, d, dhat, ts = self._inputs()
        pos = self._positions(x, y, z)
        ou = self._field_outputs("u", pos["u"], Cx(a, b), dhat[0], True, c_loops)
        oz = self._field_outputs("z", pos["z"], Cx(c, d), dhat[1], True, c_loops)
        tau = ca.vertcat(ou["tau"], oz["tau"])
        dl = self.design.delay
        rho = self.design.adaptation.rho
        if self.design.adaptation.estimate == "shared":
            drive = ca.vertcat(tau[0] + tau[1], tau[0] + tau[1])
        else:
            drive = tau
        nxt = []
        for i in range(2):
            step = rho * projection(dhat[i], drive[i], dl.lower, dl.upper) * ts
            nxt.append(ca.fmin(ca.fmax(dhat[i] + step, dl.lower), dl.upper))
        Uu, Uz, Pu, Pz = ou["U"], oz["U"], ou["Phi"], oz["Phi"]
        ins = [x, y, z, a, b, c, d, dhat, ts]
        outs = [*Uu.parts(), Uz.parts()[0], *Pu.parts(), *Pz.parts(), tau, ca.vertcat(*nxt)]
        return ca.Function(
            "controller_step",
            ins,
            _generated(ins, outs, c_loops),
            ["x", "y", "z", "vt_u_re", "vt_u_im", "vt_z_re", "vt_z_im", "dhat", "Ts"],
            ["U_u_re", "U_u_im", "U_z", "Phi_u_re", "Phi_u_im", "Phi_z_re", "Phi_z_im", "tau", "dhat_next"],
        )

    @cached_property
    def kernel_function(self) -> ca.Function:
        """kernels(dhat[2]) -> every Dh-dependent array of one step, both fields (benchmarks)."""
        dhat = ca.MX.sym("dhat", 2)
        outs, names = [], []
        for i, name in enumerate(("u", "z")):
            arrays = self.laws[name].kernel_arrays(dhat[i])
            for key in ("E", "A", "B", "G1"):
                outs += arrays[key].parts()
                names += [f"{key}_{name}_re", f"{key}_{name}_im"]
            outs.append(arrays["F"])
            names.append(f"F_{name}")
        return ca.Function("kernels", [dhat], outs, ["dhat"], names)

    @cached_property
    def law_function(self) -> ca.Function:
        """control_law(x, y, z, vt_u_re, vt_u_im, vt_z_re, vt_z_im, dhat[2]) -> U and Phi only."""
        return self._law(c_loops=False)

    @cached_property
    def law_function_c(self) -> ca.Function:
        """`law_function` with C loops, for code generation only (as `step_function_c`)."""
        return self._law(c_loops=True)

    def _law(self, c_loops: bool) -> ca.Function:
        x, y, z, a, b, c, d, dhat, _ = self._inputs()
        pos = self._positions(x, y, z)
        ou = self._field_outputs("u", pos["u"], Cx(a, b), dhat[0], False, c_loops)
        oz = self._field_outputs("z", pos["z"], Cx(c, d), dhat[1], False, c_loops)
        ins = [x, y, z, a, b, c, d, dhat]
        outs = [*ou["U"].parts(), oz["U"].parts()[0], *ou["Phi"].parts(), *oz["Phi"].parts()]
        return ca.Function(
            "control_law",
            ins,
            _generated(ins, outs, c_loops),
            [*_LAW_IN, "dhat"],
            _LAW_OUT,
        )

    def _symbolic_gains(self, c_loops: bool = False) -> tuple[ca.MX, dict]:
        """(dhat[2], {field: FieldLaw.gains at dhat[i]}): the graph of the gains, built once per
        c_loops (the kernel arrays as C loops, `FieldLaw.kernel_arrays`) for `gain_layout` and
        `gain_function`."""
        cache = self.__dict__.setdefault("_gain_graphs", {})
        if c_loops not in cache:
            dhat = ca.MX.sym("dhat", 2)
            laws = enumerate(self.laws.items())
            cache[c_loops] = dhat, {name: law.gains(law.kernel_arrays(dhat[i], c_loops), dhat[i]) for i, (name, law) in laws}
        return cache[c_loops]

    @cached_property
    def gain_layout(self) -> tuple[tuple[str, str, str, tuple[int, int]], ...]:
        """The gains of the control law as the generated code passes them: (field, array, part,
        shape) for every part of `FieldLaw.gains` that is not zero for every Dh (Im is absent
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
        return [f"{key}_{name}_{part}" for name, key, part, _ in layout]

    def _gains_from_parts(self, parts) -> dict:
        """{field: {array: Cx}} from the flat parts in `gain_layout` order."""
        gains: dict = {name: {} for name in self.laws}
        for (name, key, part, _), x in zip(self.gain_layout, parts):
            c = gains[name].setdefault(key, Cx(None, None))
            setattr(c, part, x)
        return gains

    @cached_property
    def gain_function(self) -> ca.Function:
        """controller_gains(dhat[2]) -> the control law's gains at Dh (`gain_layout`: G1w, cg, W
        of u, then of z): everything of the law that depends on Dh.  `control_law_gains` with
        these gains is the control law at Dh; computing them once per new Dh (after the update,
        before the next sample) takes the kernels off the sample's critical path."""
        return self._gains(c_loops=False)

    @cached_property
    def gain_function_c(self) -> ca.Function:
        """`gain_function` with its products as C loops (`cproducts.with_c_products`), for code
        generation only; the generated C equals `gain_function` bit for bit."""
        return self._gains(c_loops=True)

    def _gains(self, c_loops: bool) -> ca.Function:
        dhat, gains = self._symbolic_gains(c_loops)
        outs = [getattr(gains[name][key], part) for name, key, part, _ in self.gain_layout]
        outs = _generated([dhat], outs, c_loops)
        return ca.Function("controller_gains", [dhat], outs, ["dhat"], self.gain_names(self.gain_layout))

    def _law_from_gains(self, gains: dict, c_loops: bool):
        """Symbolic inputs (x, y, z, vt_*) and the outputs U, Phi of the law from the gains
        {field: {array: Cx}} (constants or symbols)."""
        x, y, z, a, b, c, d, _, _ = self._inputs()
        pos, th = self._positions(x, y, z), {"u": Cx(a, b), "z": Cx(c, d)}
        outs = {name: self._law_modes(name, pos[name], th[name], gains[name], c_loops) for name in self.laws}
        (_, Pu, Uu), (_, Pz, Uz) = outs["u"], outs["z"]
        return [x, y, z, a, b, c, d], [*Uu.parts(), Uz.parts()[0], *Pu.parts(), *Pz.parts()]

    def law_gains_function(self, c_loops: bool = False) -> ca.Function:
        """control_law_gains(x, y, z, vt_u_re, vt_u_im, vt_z_re, vt_z_im, *gains) -> U and Phi:
        the control law from gains computed beforehand by `gain_function` (at the current Dh);
        same outputs as `law_function` at that Dh, without computing a kernel.
        c_loops: its reductions as C loops (`ckernel.CReductions`) and its transforms as SX
        straight-line code, for code generation only (the Function has no evaluation in Python)."""
        cache = self.__dict__.setdefault("_gain_law_fns", {})
        if c_loops not in cache:
            names = self.gain_names(self.gain_layout)
            syms = [ca.MX.sym(n, *shape) for n, (*_, shape) in zip(names, self.gain_layout)]
            ins, outs = self._law_from_gains(self._gains_from_parts(syms), c_loops)
            outs = _generated(ins + syms, outs, c_loops)
            cache[c_loops] = ca.Function(
                "control_law_gains", ins + syms, outs, _LAW_IN + names, _LAW_OUT
            )
        return cache[c_loops]

    def law_fixed_function(self, dhat: float | None = None, c_loops: bool = False) -> ca.Function:
        """control_law_fixed(x, y, z, vt_u_re, vt_u_im, vt_z_re, vt_z_im) -> U and Phi: the control
        law with its gains (`gain_function`) computed once, at dhat (default: the design's initial
        estimate), for operation with a known delay (Dh constant); the gains are constants of
        the generated code.  Same outputs as `law_function` at that Dh.  c_loops: as in
        `law_gains_function`."""
        dh = float(self.design.delay.initial_estimate if dhat is None else dhat)
        cache = self.__dict__.setdefault("_fixed_fns", {})
        if (dh, c_loops) in cache:
            return cache[dh, c_loops]
        lo, hi = self.design.delay.lower, self.design.delay.upper
        if not lo <= dh <= hi:
            raise ValueError(f"dhat = {dh} is outside [delay.lower, delay.upper] = [{lo}, {hi}]")
        values = [ca.DM(v) for v in self.gain_function.call([ca.DM([dh, dh])])]
        ins, outs = self._law_from_gains(self._gains_from_parts(values), c_loops)
        outs = _generated(ins, outs, c_loops)
        fn = ca.Function("control_law_fixed", ins, outs, _LAW_IN, _LAW_OUT)
        cache[dh, c_loops] = fn
        return fn

    def field_function(self, name: str) -> ca.Function:
        """Per-field diagnostics: (pos_re, pos_im, vt_re, vt_im, dhat) -> Phi, h, P1 (form A), P1 (form B), tau."""
        cache = self.__dict__.setdefault("_field_fns", {})
        if name in cache:
            return cache[name]
        law = self.laws[name]
        M, N, K = self.design.grid.M, self.design.grid.N, self.K
        pr, pi = ca.MX.sym("pos_re", M, N), ca.MX.sym("pos_im", M, N)
        tr, ti = ca.MX.sym("vt_re", K, N), ca.MX.sym("vt_im", K, N)
        dhat = ca.MX.sym("dhat")
        u = Cx(pr, None if law.real_field else pi)  # a real field ignores pos_im
        out = self._field_outputs(name, u, Cx(tr, ti), dhat, True)
        rate_ln = law.modal_phi(law.network_rate(u))
        p1b = law.p1(out["arrays"], out["phi_ln"], None, phidot_ln=rate_ln)  # the same kernel arrays
        full = law.full_spectrum
        fn = ca.Function(
            f"field_{name}",
            [pr, pi, tr, ti, dhat],
            [*out["Phi"].parts(), *full(out["h"].T()).parts(), *full(out["P1"].T()).parts(), *full(p1b.T()).parts(), out["tau"]],
            ["pos_re", "pos_im", "vt_re", "vt_im", "dhat"],
            ["Phi_re", "Phi_im", "h_re", "h_im", "P1_re", "P1_im", "P1B_re", "P1B_im", "tau"],
        )
        cache[name] = fn
        return fn

    # ---------------------------------------------------------------- numpy wrappers
    def evaluate_field(self, name: str, positions, vartheta_modes, dhat: float) -> dict:
        """Numpy diagnostics for one field: Phi (N), h and P1 (K+1 x N, both forms), tau."""
        positions = np.asarray(positions, dtype=complex)
        th = np.asarray(vartheta_modes, dtype=complex)
        res = self.field_function(name)(positions.real, positions.imag, th.real, th.imag, float(dhat))
        res = [np.asarray(r) for r in res]
        out = {
            "Phi": (res[0] + 1j * res[1]).ravel(),
            "h": res[2] + 1j * res[3],
            "P1": res[4] + 1j * res[5],
            "P1_form_b": res[6] + 1j * res[7],
            "tau": float(res[8].item()),
        }
        _check_finite(out)
        return out

    def step(self, x, y, z, vartheta_u, vartheta_z, dhat, sample_time: float) -> StepOutput:
        """One controller step from numpy arrays; vartheta_* are K x N angular modes."""
        vu = np.asarray(vartheta_u, dtype=complex)
        vz = np.asarray(vartheta_z, dtype=complex)
        dh = np.broadcast_to(np.asarray(dhat, dtype=float), (2,))
        r = [np.asarray(v) for v in self.step_function(x, y, z, vu.real, vu.imag, vz.real, vz.imag, dh, sample_time)]
        out = StepOutput(
            U={"u": (r[0] + 1j * r[1]).ravel(), "z": r[2].ravel()},
            Phi={"u": (r[3] + 1j * r[4]).ravel(), "z": (r[5] + 1j * r[6]).ravel()},
            tau={"u": float(r[7].ravel()[0]), "z": float(r[7].ravel()[1])},
            dhat_next={"u": float(r[8].ravel()[0]), "z": float(r[8].ravel()[1])},
        )
        _check_finite({"U": out.U, "tau": out.tau, "dhat": out.dhat_next})
        return out

    @staticmethod
    def actuator_modes(values_at_leaders) -> np.ndarray:
        """Measured vartheta(tau_k, theta_j) (K x N) -> angular modes (K x N)."""
        return to_angular_modes(np.asarray(values_at_leaders), axis=-1)

    @property
    def theta(self) -> np.ndarray:
        return theta_grid(self.design.grid.N)


def _generated(ins: list, outs: list, c_loops: bool) -> list:
    """outs, with the products as C loops (`cproducts.with_c_products`) in a code-generation
    variant (c_loops)."""
    return with_c_products(ins, outs) if c_loops else outs


def _check_finite(values: dict) -> None:
    for k, v in values.items():
        arr = np.asarray(list(v.values()) if isinstance(v, dict) else v, dtype=complex)
        if not np.all(np.isfinite(arr)):
            raise NumericalOverflow(f"controller output {k} is not finite (kernels beyond double precision?)")
