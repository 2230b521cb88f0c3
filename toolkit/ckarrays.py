"""The Dh-dependent kernel arrays of one field (`FieldLaw.kernel_arrays`) as one C loop, for the
generated code: E, F, A, B and G1 from the exponentials exp(Dh Delta sigma_l), exp(-Dh Delta mu)
and the Taylor-branch psi values of the few small pairs, which the graph computes.

The plain graph forms these arrays in some 150 whole-array operations on U x I, I x (K+1) and
U x K arrays (powers, masks, flushes, psi0 and psi1, their products with E, the row copies);
here they are two sweeps that keep at most 6 U doubles on the stack: one over the series modes
l (psi0, psi1 of the column l, the powers of row l of E, their terms of A, B and G1), one over
the nodes k (the powers of exp(-Dh Delta mu), F, and A, B as their classes' rows).  Every value
is the plain graph's arithmetic in the plain graph's order, so the compiled C equals it bit for
bit (tests/test_ckernel.py); real kernels only (the complex series keep the graph).  No
evaluation in Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import casadi as ca
import numpy as np

from .cbody import JIT_OPTS, int_array, real_array, tag
from .operators import TINY

__all__ = ["ArraysLayout", "kernel_arrays_c"]


@dataclass(frozen=True)
class ArraysLayout:
    """The constants of one field's kernel arrays (tuples, so that the loop is cached per layout).

    K: actuator intervals; index: the class (distinct mu) of each of the Nm modes; rate: U x I,
    column-major, sigma_l - mu_u as the graph's constant; small: flat column-major indices of the
    (u, l) pairs on the Taylor branch; coef: c_l Delta; colind, row: the sparsity of E
    (I x (K+1), `FieldLaw.mode_mask`); gain: g_l; projector_t: S^T (m x I, column-major);
    tails: (T1_u, T2_u) of the continuum's last cell, or None."""

    K: int
    index: tuple
    rate: tuple
    small: tuple
    coef: tuple
    colind: tuple
    row: tuple
    gain: tuple
    projector_t: tuple
    tails: tuple | None

    @property
    def U(self) -> int:
        return len(self.rate) // len(self.coef)

    @property
    def I(self) -> int:
        """Series terms."""
        return len(self.coef)

    @property
    def Nm(self) -> int:
        return len(self.index)

    @property
    def m(self) -> int:
        return len(self.projector_t) // len(self.coef)

    @property
    def E_sparsity(self) -> ca.Sparsity:
        return ca.Sparsity(self.I, self.K + 1, list(self.colind), list(self.row))


def _row_major(lay: ArraysLayout) -> tuple[list[int], list[int], list[int]]:
    """The nonzeros of E by rows: (row pointer over l, node k, position in E's column-major
    nonzeros) for every nonzero, k ascending within a row."""
    per_row: list[list[tuple[int, int]]] = [[] for _ in range(lay.I)]
    for k in range(lay.K + 1):
        for p in range(lay.colind[k], lay.colind[k + 1]):
            per_row[lay.row[p]].append((k, p))
    ptr, nodes, pos = [0], [], []
    for entries in per_row:
        nodes += [k for k, _ in entries]
        pos += [p for _, p in entries]
        ptr.append(len(nodes))
    return ptr, nodes, pos


@cache
def kernel_arrays_c(lay: ArraysLayout) -> ca.Function:
    """fx_karr_<tag>(dhat, esig[I], emu[U][, g0[S], g1[S]]) -> E[I x (K+1), sparse], F[Nm x (K+1)],
    A[Nm x K], B[Nm x K], G1[m]: `FieldLaw.kernel_arrays` for real kernels, from esig_l =
    exp(Dh Delta sigma_l), emu_u = exp(-Dh Delta mu_u) and psi0, psi1 of the S small pairs
    (`operators.psi_matrix`), in the order of the plain graph:

    * E_lk = flush(esig_l^k) (powers by repeated products, masked), F_nk = flush(emu_u^k), u the
      class of mode n (flush: x (TINY <= |x|), `operators.flush_tiny`);
    * z = rate_ul Dh Delta, e = flush(emu_u esig_l), s = z + 0 (z + 1 on a small pair, whose
      value is replaced), psi0 = ((e - 1) - s) / s^2, psi1 = (e (s - 1) + 1) / s^2, each times c_l
      Delta;
    * A_uk = (0 + sum over the nonzeros l of E's column k, l ascending, of psi0_ul c_l Delta E_lk)
      F_uk (+ the tail on k = 0), B likewise with psi1; G1 = 0 + sum_l S^T_ql (g_l E_lK).

    The sweep over l adds each term of A, B, G1 in that order (the outputs hold the sums).  A null
    output is not written."""
    U, I, K, Nm, m = lay.U, lay.I, lay.K, lay.Nm, lay.m
    S = len(lay.small)
    d = 1.0 / K
    ptr, nodes, pos = _row_major(lay)
    small_ptr = np.searchsorted(np.asarray(lay.small, dtype=int) // U, np.arange(I + 1)).tolist()
    small_u = [f % U for f in lay.small]
    tails = lay.tails is not None
    bias = "z + 0.0" if S else "z"  # psi_matrix adds its bump (zero off the small pairs) only if S

    def classes(out: str, acc: str, tail: str) -> str:
        """Column k of out from the sums of its U classes (rows 0 .. U-1 of the column)."""
        return (
            f"      if ({out}) {{\n"
            f"        for (u = 0; u < {U}; ++u) {acc}[u] = {out}[u + k * {Nm}] * fu[u]{tail};\n"
            f"        for (n = 0; n < {Nm}; ++n) {out}[n + k * {Nm}] = {acc}[cls[n]];\n"
            "      }\n"
        )

    first_tail = (" + ta[u]", " + tb[u]") if tails else ("", "")
    later_tail = " + 0.0" if tails else ""
    body = (
        "  casadi_int j, k, l, n, p, q, u;\n"
        f"  casadi_real dh, t, el, pw, v, z, e, s, z2, gk, P0[{U}], P1[{U}], pm[{U}], fu[{U}], xa[{U}], xb[{U}];\n"
        + (f"  casadi_real r2, ta[{U}], tb[{U}];\n" if tails else "")
        + int_array("cls", lay.index)
        + int_array("ptr", ptr)
        + int_array("node", nodes or (0,))
        + int_array("pos", pos or (0,))
        + (int_array("sptr", small_ptr) + int_array("su", small_u) if S else "")
        + real_array("rate", lay.rate)
        + real_array("coef", lay.coef)
        + real_array("gain", lay.gain)
        + real_array("pt", lay.projector_t)
        + (real_array("t1", lay.tails[0]) + real_array("t2", lay.tails[1]) if tails else "")
        + "  if (!dhat || !esig || !emu"
        + (" || !g0 || !g1" if S else "")
        + ") return 1;  /* never all zero: exponentials, and psi values near 1/2 */\n"
        f"  dh = dhat[0];\n  t = dh * {d!r};\n"
        f"  if (A) for (p = 0; p < {Nm * K}; ++p) A[p] = 0;\n"
        f"  if (B) for (p = 0; p < {Nm * K}; ++p) B[p] = 0;\n"
        f"  if (G1) for (q = 0; q < {m}; ++q) G1[q] = 0;\n"
        f"  for (l = 0; l < {I}; ++l) {{\n"
        "    el = esig[l];\n"
        f"    for (u = 0; u < {U}; ++u) {{\n"
        f"      z = rate[u + l * {U}] * t;\n"
        f"      e = emu[u] * el;\n      e = e * ({TINY!r} <= fabs(e));\n"
        f"      s = {bias};\n      z2 = s * s;\n"
        "      P0[u] = (((e - 1.0) - s) / z2) * coef[l];\n"
        "      P1[u] = ((e * (s - 1.0) + 1.0) / z2) * coef[l];\n"
        "    }\n"
        + (
            "    for (j = sptr[l]; j < sptr[l + 1]; ++j) {\n"
            "      P0[su[j]] = g0[j] * coef[l];\n      P1[su[j]] = g1[j] * coef[l];\n"
            "    }\n"
            if S
            else ""
        )
        + "    pw = 1.0;\n    k = 0;\n"
        "    for (p = ptr[l]; p < ptr[l + 1]; ++p) {\n"
        "      for (; k < node[p]; ++k) pw = k == 0 ? el : pw * el;  /* esig_l^(k + 1) */\n"
        f"      v = pw * ({TINY!r} <= fabs(pw));\n"
        "      if (E) E[pos[p]] = v;\n"
        f"      if (k < {K}) {{\n"
        f"        if (A) for (u = 0; u < {U}; ++u) A[u + k * {Nm}] += P0[u] * v;\n"
        f"        if (B) for (u = 0; u < {U}; ++u) B[u + k * {Nm}] += P1[u] * v;\n"
        "      } else if (G1) {\n"
        "        gk = gain[l] * v;\n"
        f"        for (q = 0; q < {m}; ++q) G1[q] += pt[q + l * {m}] * gk;\n"
        "      }\n"
        "    }\n"
        "  }\n"
        + (
            # CasADi reads c * (1 / x) as c / x
            f"  r2 = (dh * dh) * {d!r};\n"
            f"  for (u = 0; u < {U}; ++u) {{\n    ta[u] = t1[u] / dh - t2[u] / r2;\n    tb[u] = t2[u] / r2;\n  }}\n"
            if tails
            else ""
        )
        + f"  for (u = 0; u < {U}; ++u) pm[u] = 1.0;\n"
        f"  for (k = 0; k <= {K}; ++k) {{\n"
        f"    if (k == 1) for (u = 0; u < {U}; ++u) pm[u] = emu[u];\n"
        f"    if (k >= 2) for (u = 0; u < {U}; ++u) pm[u] = pm[u] * emu[u];\n"
        f"    for (u = 0; u < {U}; ++u) fu[u] = pm[u] * ({TINY!r} <= fabs(pm[u]));\n"
        f"    if (F) for (n = 0; n < {Nm}; ++n) F[n + k * {Nm}] = fu[cls[n]];\n"
        "    if (k == 0) {\n"
        + classes("A", "xa", first_tail[0])
        + classes("B", "xb", first_tail[1])
        + f"    }} else if (k < {K}) {{\n"
        + classes("A", "xa", later_tail)
        + classes("B", "xb", later_tail)
        + "    }\n  }\n"
        "  (void)j;\n  return 0;\n"
    )
    names_in = ["dhat", "esig", "emu"] + (["g0", "g1"] if S else [])
    sp_in = [ca.Sparsity.dense(1, 1), ca.Sparsity.dense(I, 1), ca.Sparsity.dense(U, 1)]
    sp_in += [ca.Sparsity.dense(S, 1)] * (2 if S else 0)
    sp_out = [lay.E_sparsity, ca.Sparsity.dense(Nm, K + 1), ca.Sparsity.dense(Nm, K), ca.Sparsity.dense(Nm, K), ca.Sparsity.dense(m, 1)]
    name = f"fx_karr_{U}x{I}x{K}_{tag(lay)}"
    return ca.Function.jit(name, body, names_in, ["E", "F", "A", "B", "G1"], sp_in, sp_out, JIT_OPTS)
