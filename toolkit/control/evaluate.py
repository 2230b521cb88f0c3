"""Numpy results of the controller's Functions: one controller step (`StepOutput`, from the
step's flat outputs by `step_output`) and one field's diagnostics (`FieldEvaluation`), frozen,
with `to_dict()`; and the finiteness check that turns a non-finite controller quantity into
`NumericalOverflow` (never passed on as NaN)."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..exceptions import NumericalOverflow
from ..numerics.cx import Cx
from . import update as _update
from .command_filter import next_states
from .field import FieldLaw
from .fieldgraph import field_outputs
from .functional import H2_PIECES, L2_PIECES

__all__ = ["FIELDS", "FieldEvaluation", "StepOutput", "check_finite", "field_function", "step_output"]

#: The two fields, in the order of every two-element array (dhat, tau): u = x + jy, then z.
FIELDS = ("u", "z")


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        if np.iscomplexobj(value):
            return {"re": value.real.tolist(), "im": value.imag.tolist()}
        return value.tolist()
    return value


@dataclass(frozen=True)
class StepOutput:
    """One controller step.

    Attributes
    ----------
    U : dict of str to ndarray
        The command at the leaders of ring M, per field ("u": complex (N,), "z": real (N,)),
        physical, issued now, arriving after the delay.
    Phi : dict of str to ndarray
        The modal actuator values Phi_n (N,) per field (complex), to append to the actuator line.
    tau : dict of str to float
        The update law's drive tau of each field (equ-tau).
    dhat_next : dict of str to float
        The delay estimates after one projected update step (equ-law1)-(equ-law2).
    V : dict of str to float or None
        The Lyapunov functional of each field (docs/adaptation.md); None for the law as printed.
    normaliser : dict of str to float or None
        1 + N, what the normalised law divided each estimate's drive by; None for the law as
        printed.
    filter_next : dict of str to ndarray, optional
        Implementation "safe": the command filter's next states per field, (2, Nm) complex
        (toolkit.control.command_filter); None for "paper".
    """

    U: dict
    Phi: dict
    tau: dict
    dhat_next: dict
    V: dict | None = None
    normaliser: dict | None = None
    filter_next: dict | None = None

    def to_dict(self) -> dict:
        """Plain data.

        Returns
        -------
        dict
            Every attribute; complex arrays as {"re": [...], "im": [...]}.
        """
        return {k: _plain(getattr(self, k)) for k in ("U", "Phi", "tau", "dhat_next", "V", "normaliser", "filter_next")}


def step_output(o: list, names: list[str]) -> StepOutput:
    """A `StepOutput` from the step Function's outputs: flat numpy arrays o, named by `names`
    (the Function's name_out(): `STEP_OUTPUTS`, then V and normaliser under the normalised law,
    then the command filter's q_*_next under the safe implementation); NumericalOverflow if
    anything is not finite."""
    v = dict(zip(names, o))
    pair = lambda a: None if a is None else {"u": float(a.ravel()[0]), "z": float(a.ravel()[1])}
    filt = next_states(v)
    out = StepOutput(
        U={"u": (v["U_u_re"] + 1j * v["U_u_im"]).ravel(), "z": v["U_z"].ravel().copy()},
        Phi={"u": (v["Phi_u_re"] + 1j * v["Phi_u_im"]).ravel(), "z": (v["Phi_z_re"] + 1j * v["Phi_z_im"]).ravel()},
        tau=pair(v["tau"]),
        dhat_next=pair(v["dhat_next"]),
        V=pair(v.get("V")),
        normaliser=pair(v.get("normaliser")),
        filter_next=filt,
    )
    checked = (("U", out.U), ("Phi", out.Phi), ("tau", out.tau), ("dhat_next", out.dhat_next), ("V", out.V),
               ("normaliser", out.normaliser), *((f"filter state {f}", q) for f, q in (filt or {}).items()))
    check_finite({k: x for k, x in checked if x is not None})
    return out


@dataclass(frozen=True)
class FieldEvaluation:
    """One field's control law and update-law pieces at one state (numpy).

    Attributes
    ----------
    Phi : ndarray
        Phi_n, all N angular modes (complex (N,)).
    h : ndarray
        The transformation h_n(tau_k) (equ-transformation2), complex (K+1, N).
    P1 : ndarray
        P1_n(tau_k) in plant variables (form A, SPEC section 6), complex (K+1, N).
    P1_form_b : ndarray
        P1_n(tau_k) as int gamma_n d_t phi_n (form B), complex (K+1, N).
    tau : float
        The update law's drive tau (equ-tau).
    pieces : dict of str to float
        The Lyapunov functional's pieces, field totals (`toolkit.control.functional.L2_PIECES`
        and `H2_PIECES`), at this Dh.
    """

    Phi: np.ndarray
    h: np.ndarray
    P1: np.ndarray
    P1_form_b: np.ndarray
    tau: float
    pieces: dict

    def to_dict(self) -> dict:
        """Plain data.

        Returns
        -------
        dict
            Every attribute; complex arrays as {"re": [...], "im": [...]}.
        """
        return {k: _plain(getattr(self, k)) for k in ("Phi", "h", "P1", "P1_form_b", "tau", "pieces")}


def check_finite(values: dict, what: str = "controller output") -> None:
    """Raise `NumericalOverflow` naming the first non-finite entry of values (arrays, numbers or
    dicts of them)."""
    for k, v in values.items():
        arr = np.asarray(list(v.values()) if isinstance(v, dict) else v, dtype=complex)
        if not np.all(np.isfinite(arr)):
            raise NumericalOverflow(f"{what} {k} is not finite (kernels beyond double precision?)")


#: The pieces of the Lyapunov functional among `field_function`'s outputs, in order.
PIECES = (*L2_PIECES, *H2_PIECES)


def field_function(law: FieldLaw) -> ca.Function:
    """field_<name>(pos_re, pos_im, vt_re, vt_im, dhat) -> Phi, h, P1 (form A), P1 (form B), tau
    and the Lyapunov functional's pieces (`PIECES`) of one field, plain graph
    (`Controller.field_function` caches it; `Controller.evaluate_field` calls it)."""
    name, M, N, K = law.spec.name, law.M, law.N, law.K
    pr, pi = ca.MX.sym("pos_re", M, N), ca.MX.sym("pos_im", M, N)
    tr, ti = ca.MX.sym("vt_re", K, N), ca.MX.sym("vt_im", K, N)
    dhat = ca.MX.sym("dhat")
    u = Cx(pr, None if law.real_field else pi)  # a real field ignores pos_im
    out = field_outputs(law, u, Cx(tr, ti), dhat, True, functional="H2")
    rate_ln = _update.modal_phi(law, _update.network_rate(law, u))
    p1b = _update.p1(law, out["arrays"], out["phi_ln"], None, phidot_ln=rate_ln)  # the same kernel arrays
    full = law.full_spectrum
    outs = [*out["Phi"].parts(), *full(out["h"].T()).parts(), *full(out["P1"].T()).parts(), *full(p1b.T()).parts()]
    return ca.Function(
        f"field_{name}",
        [pr, pi, tr, ti, dhat],
        [*outs, out["tau"], *(out["pieces"][k] for k in PIECES)],
        ["pos_re", "pos_im", "vt_re", "vt_im", "dhat"],
        ["Phi_re", "Phi_im", "h_re", "h_im", "P1_re", "P1_im", "P1B_re", "P1B_im", "tau", *PIECES],
    )
