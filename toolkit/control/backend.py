"""How the controller's CasADi graph is built: the plain-graph backend, and the protocol another
backend (the code generator's C loops, toolkit.codegen.backend) follows.

The mathematics of a field (toolkit.control.arrays, law, update, functional) is written once.  A
backend decides only how a few of its pieces become CasADi operations: the kernel arrays, the law's
reductions, the rings' angular modes of phi from the positions and their sine coefficients, the
update law's tail (h, P1, tau, and the per-mode sums the Lyapunov functional needs), and a last
pass over the finished graph.  Every backend must compute the same numbers with
the same operations in the same order as `GraphBackend`, which is the reference: its Functions
evaluate in Python, and the tests hold every other backend to them bit for bit.
"""

from __future__ import annotations

from ..numerics.cx import Cx
from . import arrays as _arrays
from . import law as _law
from . import update as _update
from .field import FieldLaw
from .functional import graph_sums
from .reductions import Reductions

__all__ = ["GRAPH", "GraphBackend"]


class GraphBackend:
    """The plain CasADi graph: evaluable in Python, the reference of every other backend.

    Attributes
    ----------
    name : str
        Key of the backend in the controller's caches ("graph").
    evaluable : bool
        Whether Functions built with it evaluate in Python (True).
    reductions : type
        The ring and history sums and the convolution (`toolkit.control.reductions.Reductions`).
    """

    name = "graph"
    evaluable = True
    reductions = Reductions

    def kernel_arrays(self, law: FieldLaw, dhat) -> dict:
        """The kernel arrays of `law` at dhat (`toolkit.control.arrays.kernel_arrays`)."""
        return _arrays.kernel_arrays(law, dhat)

    def ring_modes(self, law: FieldLaw, u: Cx) -> Cx:
        """phi's angular modes on the interior rings (Nm x (M-2)) from the positions u (M x N):
        `update.ring_modes` of `FieldLaw.phi`."""
        return _update.ring_modes(law, law.phi(u))

    def sine_coefficients(self, law: FieldLaw, rings: Cx) -> Cx:
        """phi_{n, l} (Nm x I) from `ring_modes`: `update.sine_coefficients`."""
        return _update.sine_coefficients(law, rings)

    def modal_positions(self, law: FieldLaw, u: Cx) -> Cx:
        """phi_{n, l} (Nm x I) from the positions u (M x N): `update.modal_phi` of `FieldLaw.phi`."""
        return self.sine_coefficients(law, self.ring_modes(law, u))

    def update_law(self, law: FieldLaw, arrays: dict, dhat, rows: Cx, phi_ln: Cx, functional: str | None = None) -> dict:
        """{"tau": tau, "h": h, "P1": P1} of one field (equ-transformation2), SPEC section 6 (form
        A), (equ-tau); rows: vartheta_n(tau_k), Nm x (K+1), column K = Phi.  With a functional
        ("L2" or "H2", toolkit.control.functional) also the per-mode "h0" = h(0), "p1_0" = P1(0)
        and `functional.graph_sums` of h."""
        terms = _update.predicted(law, arrays, phi_ln)
        h = _update.transformation(law, arrays, dhat, phi_ln, rows, terms=terms)
        p1 = _update.p1(law, arrays, phi_ln, rows[:, 0], terms=terms)
        out = {"tau": _update.tau(law, h, p1), "h": h, "P1": p1}
        if functional is not None:
            out.update(h0=h[:, 0], p1_0=p1[:, 0], **graph_sums(law, h, functional == "H2"))
        return out

    def law_reductions(self, law: FieldLaw, gains: dict, u: Cx, theta: Cx) -> tuple[Cx, Cx]:
        """The law's ring and history sums (`toolkit.control.law.fixed_reductions`)."""
        return _law.fixed_reductions(law, gains, u, theta, self.reductions)

    def finish(self, ins: list, outs: list) -> list:
        """The outputs of a finished Function, as they are (another backend may rewrite them)."""
        return outs


#: The plain-graph backend, the default everywhere.
GRAPH = GraphBackend()
