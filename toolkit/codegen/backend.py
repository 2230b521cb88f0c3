"""The code generator's backend (toolkit.control.backend protocol): the same graph as the plain
backend, with its heavy pieces as C loops that CasADi's CodeGenerator embeds (`creductions`,
`fieldloops`, `cproducts`).  Functions built with it have no numerical evaluation in Python; the
generated C equals the plain graph's Function bit for bit (tests/test_ckernel.py,
tests/test_codegen.py)."""

from __future__ import annotations

from ..control import update as _update
from ..control.backend import GraphBackend
from ..control.field import FieldLaw
from ..numerics.cx import Cx
from . import fieldloops
from .cproducts import with_c_products
from .creductions import CReductions

__all__ = ["C", "CBackend"]


class CBackend(GraphBackend):
    """C loops for the kernel arrays (real kernels), the law's reductions, phi with the rings'
    FFTs and the sine projector, the update law's convolution and tail, and every product with a
    dense left factor (`cproducts.with_c_products`).

    Attributes
    ----------
    name : str
        "c".
    evaluable : bool
        False: the Functions are for code generation only.
    reductions : type
        `toolkit.codegen.creductions.CReductions`.
    """

    name = "c"
    evaluable = False
    reductions = CReductions

    def kernel_arrays(self, law: FieldLaw, dhat) -> dict:
        """The two C sweeps of `ckarrays` where they apply (real kernels: `fieldloops.arrays_layout`
        not None), which also form the gains W, cg and the convolution's A + [0 | B]; else the
        plain graph's arrays."""
        if fieldloops.arrays_layout(law) is not None:
            return fieldloops.kernel_arrays(law, dhat)
        return super().kernel_arrays(law, dhat)

    def ring_modes(self, law: FieldLaw, u: Cx) -> Cx:
        """phi and the rings' FFTs as a vectorised C loop (`fieldloops.ring_modes`)."""
        return fieldloops.ring_modes(law, u)

    def sine_coefficients(self, law: FieldLaw, rings: Cx) -> Cx:
        """The sine projector as a C loop over the modes (`fieldloops.sine_coefficients`)."""
        return fieldloops.sine_coefficients(law, rings)

    def update_law(self, law: FieldLaw, arrays: dict, dhat, rows: Cx, phi_ln: Cx, functional: str | None = None) -> dict:
        """{"tau": tau}: h, P1 and tau's per-mode sums in one C loop (nothing else reads h, P1),
        with a functional also h(0), P1(0) and the sums of h the functional needs
        (`fieldloops.update_tail`)."""
        pairs = _update.predicted_pairs(law, arrays, phi_ln)
        return fieldloops.update_tail(law, arrays, dhat, rows, pairs, functional)

    def finish(self, ins: list, outs: list) -> list:
        """Every product with a dense left factor as a C loop (`cproducts.with_c_products`)."""
        return with_c_products(ins, outs)


#: The code generator's backend.
C = CBackend()
