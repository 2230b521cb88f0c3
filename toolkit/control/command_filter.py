"""The safe implementation's command filter (docs/robustness.md): a critically damped
second-order low-pass between the control law's output and the command that enters the actuator
line, one implementation for u and z.

Why.  The law (equ-controller) reads its actuator state only at the K nodes, h = Dh/K apart.  For
Ts < h its history sum is a difference equation whose characteristic function repeats the plant's
unstable pole at every multiple of the node rate 2 pi/h; the samples between the nodes are applied
but never read again, and those copies grow at almost the open-loop rate, whatever Ts (Mondie and
Michiels 2003; docs/robustness.md, "the mechanism").  A low-pass with |F| (sum_k |W_k|) < 1 at the
copies removes them.

The filter.  (omega_c / (s + omega_c))^2, discretised exactly for a zero-order hold of the law's
output y_k, with the command taken at the end of the sample (one step ahead of the plain ZOH
discretisation, so it has a direct feedthrough and, as omega_c -> inf, tends to the identity):

    x = omega_c Ts,  a = exp(-x),  xa = x a,
    q1_{k+1} = a q1_k + (1 - a) y_k,
    c_k      = xa q1_k + a q2_k + (1 - a - xa) y_k,   q2_{k+1} = c_k,

per computed angular mode of each field (2 states per mode; the same coefficients for every mode,
so filtering the modes is filtering the physical command).  The bandwidth is tied to the node
spacing and grows without bound at alignment, p = Dh/(K Ts) = 1:

    omega_c = kappa (K / Dh) (1 + ALIGNMENT_WIDTH / |p - 1|),

so at p = 1 (a = xa = 0 exactly) the command is the paper's law, and the coefficients are smooth
(C-infinity) functions of Dh and Ts everywhere, alignment included: an adaptive Dh that passes
through alignment sees no switch.  kappa is the design's `control.kappa` (default 0.5;
docs/robustness.md measures the choice with the certificate).

`filter_coefficients` is the formula (CasADi expressions of Dh and Ts, or numbers); `StepFilter`
adds the filter to the controller step ("safe" only; with "paper" nothing changes);
`filter_matrices` gives the state-space form (numpy) that the analysis of the loop uses.
"""

from __future__ import annotations

from functools import cache

import casadi as ca
import numpy as np

from ..model.design import IMPLEMENTATIONS, Design
from ..numerics.cx import Cx
from .field import FieldLaw
from .fieldgraph import leader_values
from .reductions import straight_line

__all__ = [
    "ALIGNMENT_WIDTH",
    "IMPLEMENTATIONS",
    "STATES",
    "StepFilter",
    "filter_coefficients",
    "filter_matrices",
    "filtered_command",
    "next_states",
    "state_arguments",
]

#: gamma: at |Dh/(K Ts) - 1| = gamma the bandwidth is twice kappa K/Dh (docs/robustness.md).
ALIGNMENT_WIDTH = 0.03
#: Filter states per computed angular mode.
STATES = 2


def filter_coefficients(dhat, sample_time, K: int, kappa: float):
    """The filter's coefficients (a, xa) at Dh and Ts (module docstring).

    Parameters
    ----------
    dhat : float or casadi.MX
        The delay estimate Dh.
    sample_time : float or casadi.MX
        Ts.
    K : int
        Actuator intervals (node spacing Dh/K).
    kappa : float
        omega_c (Dh/K) away from alignment (`control.kappa`).

    Returns
    -------
    (a, xa)
        exp(-omega_c Ts) and omega_c Ts exp(-omega_c Ts): numbers for numeric input, CasADi
        expressions otherwise; both exactly 0 at alignment (Dh = K Ts).
    """
    if isinstance(dhat, (int, float)) and isinstance(sample_time, (int, float)):
        a, xa = _coefficient_function(K, float(kappa))(float(dhat), float(sample_time))
        return float(a), float(xa)
    p = dhat / (K * sample_time)
    x = (kappa / p) * (1.0 + ALIGNMENT_WIDTH / ca.fabs(p - 1.0))  # inf at p = 1
    a = ca.exp(-x)
    xa = ca.if_else(a > 0, x * a, 0.0)  # the limit 0 where x a would read inf * 0
    return a, xa


@cache
def _coefficient_function(K: int, kappa: float) -> ca.Function:
    """`filter_coefficients` as a Function of (Dh, Ts): the numbers come from the same formula."""
    dhat, ts = ca.MX.sym("dhat"), ca.MX.sym("Ts")
    return ca.Function("command_filter_coefficients", [dhat, ts], list(filter_coefficients(dhat, ts, K, kappa)))


def filter_matrices(dhat: float, sample_time: float, K: int, kappa: float):
    """The filter as a discrete state-space system, y_k in, c_k out (numpy).

    Parameters
    ----------
    dhat, sample_time : float
        Dh and Ts.
    K : int
        Actuator intervals.
    kappa : float
        `control.kappa`.

    Returns
    -------
    (Af, Bf, Cf, Df)
        q_{k+1} = Af q_k + Bf y_k, c_k = Cf q_k + Df y_k with Af (2 x 2), Bf (2 x 1), Cf (1 x 2)
        and Df a float; at alignment Af = 0, Cf = 0, Df = 1 (the identity).
    """
    a, xa = filter_coefficients(float(dhat), float(sample_time), K, kappa)
    Af = np.array([[a, 0.0], [xa, a]])
    Bf = np.array([[1.0 - a], [1.0 - a - xa]])
    return Af, Bf, np.array([[xa, a]]), float(1.0 - a - xa)


def filtered_command(y: Cx, q1: Cx, q2: Cx, a, xa) -> tuple[Cx, Cx]:
    """One filter step on every mode: (c_k, q1_{k+1}) from y_k and the states (q2_{k+1} = c_k).

    Parameters
    ----------
    y, q1, q2 : Cx
        The law's output and the two states, 1 x Nm each.
    a, xa : float or casadi expression
        `filter_coefficients`.

    Returns
    -------
    (Cx, Cx)
        The command c_k and the next first state.
    """
    c = q1 * xa + q2 * a + y * (1.0 - a - xa)
    return c, q1 * a + y * (1.0 - a)


class StepFilter:
    """The command filter inside the controller step, both fields: its inputs (the states), the
    map from the law's output to the issued command, and its outputs (the next states).  With
    implementation "paper" it has no inputs and no outputs and changes nothing.

    Parameters
    ----------
    design : Design
        The design (`control.implementation`, `control.kappa`).
    laws : dict
        {field: FieldLaw} (`Controller.laws`), u then z.
    dhat : casadi.MX
        The estimates [Dh_u, Dh_z] (the step's input).
    sample_time : casadi.MX
        Ts (the step's input).
    """

    def __init__(self, design: Design, laws: dict, dhat, sample_time):
        self.implementation = design.control.implementation
        if self.implementation not in IMPLEMENTATIONS:
            raise ValueError(f"implementation must be one of {IMPLEMENTATIONS}, got {self.implementation!r}")
        self.laws = laws
        self.inputs: list = []
        self.input_names: list[str] = []
        self._states: dict = {}
        self._coef: dict = {}
        self._next: dict = {}
        if self.implementation == "paper":
            return
        K = design.grid.actuator_nodes - 1
        for i, (name, law) in enumerate(laws.items()):
            parts = [ca.MX.sym(f"q_{name}_{p}", STATES, law.Nm) for p in ("re", "im")]
            self.inputs += parts
            self.input_names += [f"q_{name}_re", f"q_{name}_im"]
            self._states[name] = parts
            self._coef[name] = filter_coefficients(dhat[i], sample_time, K, design.control.kappa)

    def issue(self, name: str):
        """The map from the law's output to the command of field `name`, or None ("paper").

        Parameters
        ----------
        name : {"u", "z"}
            The field.

        Returns
        -------
        callable or None
            issue(Phi) -> (c, all N modes of c, U at the leaders), Phi the law's computed modes
            (Cx, 1 x Nm); it records the next states for `outputs`.
        """
        if self.implementation == "paper":
            return None
        law: FieldLaw = self.laws[name]
        re, im = self._states[name]
        a, xa = self._coef[name]

        def issue(Phi: Cx):
            def tail(y, q1, q2, a_, xa_):
                c, q1n = filtered_command(y, q1, q2, a_.re, xa_.re)
                return (c, q1n, *leader_values(law, c))

            q1, q2 = Cx(re[0, :], im[0, :]), Cx(re[1, :], im[1, :])
            c, q1n, c_all, U = straight_line(f"command_filter_{name}", tail, Phi, q1, q2, Cx(a), Cx(xa))
            (q1r, q1i), (cr, ci) = q1n.parts((1, law.Nm)), c.parts((1, law.Nm))
            self._next[name] = (ca.vertcat(q1r, cr), ca.vertcat(q1i, ci))
            return c, c_all, U

        return issue

    @property
    def outputs(self) -> list:
        """The next states, [q_u_re_next, q_u_im_next, q_z_re_next, q_z_im_next] (2 x Nm each);
        empty for "paper".  Valid after `issue` ran for every field."""
        return [p for name in self._states for p in self._next[name]]

    @property
    def output_names(self) -> list[str]:
        """Names of `outputs`."""
        return [f"{n}_next" for n in self.input_names]


def state_arguments(laws: dict, implementation: str, state: dict | None = None) -> list[np.ndarray]:
    """The filter's inputs of the controller step as numpy arrays.

    Parameters
    ----------
    laws : dict
        {field: FieldLaw}, u then z.
    implementation : {"paper", "safe"}
        The design's `control.implementation`.
    state : dict, optional
        {field: (2, Nm) complex}: the states (default zero: nothing commanded before).

    Returns
    -------
    list of ndarray
        [q_u_re, q_u_im, q_z_re, q_z_im] (2 x Nm each); empty for "paper".
    """
    if implementation == "paper":
        return []
    out = []
    for name, law in laws.items():
        q = np.zeros((STATES, law.Nm), dtype=complex) if state is None else np.asarray(state[name], dtype=complex)
        if q.shape != (STATES, law.Nm):
            raise ValueError(f"filter_state[{name!r}] must have shape {(STATES, law.Nm)}, got {q.shape}")
        out += [q.real.copy(), q.imag.copy()]
    return out


def next_states(values: dict) -> dict | None:
    """The filter's next states from the controller step's named outputs.

    Parameters
    ----------
    values : dict
        {output name: array} of the step (`toolkit.control.evaluate.step_output`); the filter's
        are q_<field>_re_next and q_<field>_im_next, 2 x Nm (column-major when flat).

    Returns
    -------
    dict or None
        {field: (2, Nm) complex} for the fields whose states are present; None if none is
        (implementation "paper").
    """
    shaped = lambda a: np.asarray(a, dtype=float).reshape(STATES, -1, order="F")
    fields = [n[2:-8] for n in values if n.startswith("q_") and n.endswith("_re_next")]
    return {f: shaped(values[f"q_{f}_re_next"]) + 1j * shaped(values[f"q_{f}_im_next"]) for f in fields} or None
