"""One field's part of the controller's graph: the control law through its gains, U at the
leaders, and (for the step) the update law's tau, from symbolic positions, actuator state and Dh.
`toolkit.control.controller.Controller` calls these for u and z and assembles the Functions; the
backend (toolkit.control.backend) decides how the pieces become CasADi operations."""

from __future__ import annotations

import casadi as ca

from ..numerics.cx import Cx
from . import law as _law
from .backend import GRAPH, GraphBackend
from .field import FieldLaw
from .fourier import angular_idft
from .functional import field_functional
from .reductions import straight_line

__all__ = ["field_outputs", "leader_values", "law_modes", "used_columns"]


def leader_values(law: FieldLaw, Phi: Cx) -> tuple[Cx, Cx]:
    """(All N modes of Phi, U at the leaders): vartheta(1) = w_M U, U = IDFT(Phi) / w_M."""
    U = angular_idft(Phi, law.N, law.real_field) * (1.0 / complex(law.weights[-1]))
    return law.full_spectrum(Phi), U


def used_columns(law: FieldLaw, th: Cx) -> Cx:
    """The columns of an actuator state (K x N modes) that `law` computes: all N for u, modes
    n = 0..N/2 for a real field."""
    if law.Nm == law.N:
        return th
    cols = law.used_modes.tolist()
    return Cx(th.re[:, cols], th.im[:, cols])


def law_modes(law: FieldLaw, u: Cx, th: Cx, gains: dict, backend: GraphBackend = GRAPH) -> tuple[Cx, Cx, Cx]:
    """(Phi of the computed modes, Phi of all N modes, U at the leaders) of one field from its
    gains (`law.gains`: expressions of Dh, input symbols or constants): the ring and history sums
    (the backend's reductions), then the short transforms of the 1 x N results as straight-line
    code (fast in C), in the reference too, so that the two agree bit for bit.  Constant gains cg
    are written into that code, where the modes whose cg is zero fold away (|n| >= 16 at Dh = 4
    on the paper's design); others are passed."""
    name = law.spec.name
    sums = backend.law_reductions(law, gains, u, th)

    def tail(ring, hist, cg):
        Phi = _law.fixed_modes(law, {"cg": cg}, ring, hist)
        return (Phi, *leader_values(law, Phi))

    cg = gains["cg"]
    if all(p is None or isinstance(p, ca.DM) for p in (cg.re, cg.im)):
        return straight_line(f"fixed_modes_{name}", lambda ring, hist: tail(ring, hist, cg), *sums)
    return straight_line(f"fixed_modes_{name}", tail, *sums, cg)


def field_outputs(
    law: FieldLaw,
    u: Cx,
    th: Cx,
    dhat,
    update: bool,
    backend: GraphBackend = GRAPH,
    functional: str | None = None,
    issue=None,
) -> dict:
    """The control law at dhat through its gains (the one implementation of the law): {"Phi":
    all N modes, "U": at the leaders, "arrays": the kernel arrays}, and with update the update
    law's "tau" (from the plain graph also "h" and "P1") and "phi_ln"; with a functional ("L2"
    or "H2") also "pieces", the totals of the Lyapunov functional's pieces
    (`functional.field_functional`).  issue: None (the law's output is the command), or a map
    Phi -> (command, its N modes, U), e.g. the safe implementation's filter
    (toolkit.control.command_filter.StepFilter.issue); the update law (and the functional)
    then read the issued command as vartheta(1)."""
    arrays = backend.kernel_arrays(law, dhat)
    Phi, Phi_all, U = law_modes(law, u, th, _law.gains(law, arrays, dhat), backend)
    if issue is not None:
        Phi, Phi_all, U = issue(Phi)
    out = {"Phi": Phi_all, "U": U, "arrays": arrays}
    if update:
        th = used_columns(law, th)
        rows = Cx(ca.horzcat(th.re.T, Phi.re.T), ca.horzcat(th.im.T, Phi.im.T))  # Nm x (K+1)
        if functional is None:
            phi_ln = backend.modal_positions(law, u)
            out.update(backend.update_law(law, arrays, dhat, rows, phi_ln), phi_ln=phi_ln)
        else:
            rings = backend.ring_modes(law, u)
            phi_ln = backend.sine_coefficients(law, rings)
            tail = backend.update_law(law, arrays, dhat, rows, phi_ln, functional)
            out.update(tail, phi_ln=phi_ln, pieces=field_functional(law, rings, rows, tail, dhat, functional))
    return out
