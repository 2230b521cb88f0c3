"""The C-loop forms of one field's law (code generation only): the kernel arrays and gains
(`ckarrays`), phi with the rings' FFTs and the sine projector (`cmap`), and the update law's
convolution and tail (`cupdate`), for a `toolkit.control.field.FieldLaw`.  Each computes what its
plain form in toolkit.control computes, with the same operations in the same order, so the
generated C equals the plain CasADi graph bit for bit (tests/test_ckernel.py).  Data flow: the
code generator's backend (toolkit.codegen.backend.CBackend) -> here -> the loop generators; the
plain-graph Functions do not use it."""

from __future__ import annotations

from functools import cache

import casadi as ca
import numpy as np

from ..control.arrays import exponentials
from ..control.field import FieldLaw
from ..control.fourier import deviation_dft_function
from ..control.operators import const, convolve, flush_tiny, mass_matrix
from ..control.update import input_row, tau_of_modes
from ..kernels.series import psi_function
from ..numerics.cx import Cx
from .ckarrays import ArraysLayout, kernel_sweep_c, node_sweep_c
from .cmap import product_chain_rows_c, rows_map_c, transpose_c
from .creductions import CReductions
from .cupdate import update_tail_c

__all__ = ["arrays_layout", "kernel_arrays", "modal_positions", "ring_modes", "sine_coefficients", "tau", "update_tail"]


@cache
def arrays_layout(law: FieldLaw) -> ArraysLayout | None:
    """The constants of the `ckarrays` loops for `law`, or None where they do not apply (complex
    kernels, complex coefficients or tails, coefficients that differ between the classes)."""
    if law.complex_kernels:
        return None
    rate, coef = law.rate_and_coef()
    t1, t2 = law.singular_tails
    coef_rows = np.asarray(coef.re)
    if coef.im is not None or rate.im is not None or np.any(np.imag(t1) != 0) or np.any(np.imag(t2) != 0):
        return None
    if not np.array_equal(coef_rows, np.repeat(coef_rows[:1], coef_rows.shape[0], axis=0)):
        return None
    _, index = law.angular_classes
    first = law.class_modes
    sp = ca.sparsify(ca.DM(law.mode_mask)).sparsity()
    flat = lambda a: tuple(float(v) for v in np.asarray(a, dtype=float).ravel(order="F"))
    return ArraysLayout(
        K=law.K,
        index=tuple(int(i) for i in index),
        rate=flat(rate.re),
        small=tuple(int(f) for f in law.small_pairs),
        coef=flat(coef_rows[0]),
        colind=tuple(int(v) for v in sp.colind()),
        row=tuple(int(v) for v in sp.row()),
        gain=flat(np.real(law.series.gain)),
        projector_t=flat(law.projector.T),
        tails=(flat(np.real(t1[first])), flat(np.real(t2[first]))) if np.any(t1 != 0) else None,
    )


def kernel_arrays(law: FieldLaw, dhat) -> dict:
    """`toolkit.control.arrays.kernel_arrays` for real kernels (`arrays_layout(law)` not None): the exponentials
    and the small pairs' psi values as in the graph, the rest in the two sweeps of `ckarrays`,
    which also form the gains W, cg (key "gains") and A + [0 | B] (key "AB")."""
    lay, d = arrays_layout(law), 1.0 / law.K
    e_sig, e_mu = exponentials(law, dhat)
    e_sig = e_sig.re
    args = [dhat, e_sig, e_mu]
    if lay.small:
        small = np.asarray(lay.small)
        z = ca.DM(np.asarray(lay.rate)[small]) * (dhat * d)
        ez = flush_tiny(Cx(e_mu[(small % lay.U).tolist()] * e_sig[(small // lay.U).tolist()])).re
        g0, _, g1, _ = psi_function(False).map(len(small))(z.T, ez.T)
        args += [g0.T, g1.T]
    E, Ac, Bc, G1 = kernel_sweep_c(lay)(*args)
    F, A, B, AB, W, cg = node_sweep_c(lay)(dhat, e_mu, Ac, Bc)
    gains = {"cg": Cx(cg), "W": Cx(W)}
    return {"E": Cx(E), "F": F, "A": Cx(A), "B": Cx(B), "G1": Cx(G1), "AB": Cx(AB), "gains": gains}


def modal_positions(law: FieldLaw, u: Cx) -> Cx:
    """`toolkit.control.update.modal_phi` of phi from the positions u (M x N): `sine_coefficients`
    of `ring_modes`."""
    return sine_coefficients(law, ring_modes(law, u))


def ring_modes(law: FieldLaw, u: Cx) -> Cx:
    """`toolkit.control.update.ring_modes` of phi from the positions u (M x N): phi and the rings'
    FFTs in one C loop over the rings that gcc vectorises (`fourier.deviation_dft_function`
    through `cmap.rows_map_c`, reading the interior rows of u in place), and a transpose."""
    M = law.M
    form, w = const(law.formation[1:-1, :]), const(law.weights[1:-1])
    pos, ref, ws = ([p for p in (c.re, c.im) if p is not None] for c in (u, form, w))
    if any(p.shape != (M, law.N) for p in pos):
        raise ValueError(f"positions must be {M} x {law.N}")
    used = tuple(int(n) for n in law.used_modes)
    fn = deviation_dft_function(law.N, used, len(pos) == 2, len(ref) == 2, len(ws) == 2)
    windows = ((1, M),) * len(pos) + ((0, M - 2),) * (len(ref) + len(ws))
    rows = rows_map_c(fn, M - 2, windows)(*pos, *ref, *ws)
    return Cx(*[transpose_c(M - 2, law.Nm)(p) for p in rows])


def sine_coefficients(law: FieldLaw, rings: Cx) -> Cx:
    """`toolkit.control.update.sine_coefficients`: the factors of S^T as one loop over the modes
    (`cmap.product_chain_rows_c`)."""
    chain = product_chain_rows_c(law.projector_factors, law.Nm)
    return rings.map(chain)


def tau(law: FieldLaw, arrays: dict, dhat, theta_rows: Cx, pairs: Cx):
    """`toolkit.control.update.tau` of `transformation` and `p1` (form A) (equ-tau), with h, P1 and the per-mode
    sums in one C loop (`cupdate.update_tail_c`) and the convolution in another; pairs:
    `toolkit.control.update.predicted_pairs`, theta_rows: vartheta_n(tau_k), Nm x (K+1)."""
    return update_tail(law, arrays, dhat, theta_rows, pairs)["tau"]


def update_tail(law: FieldLaw, arrays: dict, dhat, theta_rows: Cx, pairs: Cx, functional: str | None = None) -> dict:
    """{"tau": `tau`} and, with a functional ("L2" or "H2"), what `GraphBackend.update_law` adds:
    h(0) and P1(0) per mode (column 0 of `transformation` and `p1`, the same operations) and the
    per-mode sums of `functional.graph_sums`, which the tail loop forms beside tau's."""
    conv = convolve(arrays["A"], arrays["B"], theta_rows, CReductions.convolve_rows, arrays.get("AB"))
    ig = input_row(law, arrays)
    parts = [theta_rows, conv, pairs]
    if any(p.re is None or p.im is None for p in parts) or ig.re is None:
        raise ValueError("the update law's C loop takes complex vartheta, convolution and predicted terms")
    Mm = mass_matrix(law.K)
    tail = update_tail_c(law.Nm, law.K, tuple(law.mu), tuple(Mm.ravel()), ig.im is not None, functional)
    args = [x for p in parts for x in (p.re, p.im)] + [arrays["F"], ig.re]
    res = tail(*args, *([ig.im] if ig.im is not None else []), dhat)
    if functional is None:
        return {"tau": tau_of_modes(law, res)}
    F0 = Cx(arrays["F"][:, 0])
    mu = ca.DM(law.mu)
    plain, weighted = pairs[:, 0], pairs[:, 1]
    out = {"tau": tau_of_modes(law, res[0]), "hMh": res[1]}
    out["h0"] = (theta_rows[:, 0] - conv[:, 0] * dhat) - plain * F0
    out["p1_0"] = ((weighted - plain.map(lambda p: mu * p)) + theta_rows[:, 0] * ig[:, 0]) * F0
    if functional == "H2":
        out.update(h_s=res[2], lap_h=res[3], h_ss=res[4])
    return out
