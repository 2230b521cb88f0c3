"""C loops of the update law for the generated code (equ-tau), modes as rows: the
product-integration convolution, and h, P1 and the per-mode sums of tau in one pass (with, for
the normalised law, the sums of h that its Lyapunov functional needs).

Each is a `casadi.Function.jit` body embedded by CasADi's code generator (as the law's loops of
`creductions`), bit for bit its reference in plain CasADi operations: `toolkit.control.reductions.Reductions` for the
first, `toolkit.control.update.transformation`, `p1` and `tau` for the second (tests/test_ckernel.py).  They
have no evaluation in Python.  Local arrays: at most 8 R doubles on the stack (R modes, in
`update_tail_c`); nothing is allocated.
"""

from __future__ import annotations

from functools import cache

import casadi as ca
import numpy as np

from ..control.functional import h_weights
from .cbody import JIT_OPTS, real_array, tag

__all__ = ["EXTRA_STACK_DOUBLES", "STACK_DOUBLES_PER_MODE", "convolution_rows_c", "update_tail_c"]

#: Local doubles per mode (row) of `update_tail_c`: three columns of P1, re and im, and the two
#: running sums; the largest stack use of this module's loops.
STACK_DOUBLES_PER_MODE = 8
#: The further running sums per mode of the functional's tail: "L2" h^H M1 h (re and im), "H2"
#: also the cell and the two node sums.
EXTRA_STACK_DOUBLES = {None: 0, "L2": 2, "H2": 5}

@cache
def convolution_rows_c(R: int, K: int) -> ca.Function:
    """fx_conv_RxK(ab[R x K], b[R x K], v[R x (K+1)]) -> out[R x (K+1)]: for every row (mode),
    out[0] = 0 and out[k] = b[k-1] v[0] + ab[0] v[k] + ab[1] v[k-1] + ... + ab[k-1] v[1], added
    left to right: the product integration of p_n against a piecewise-linear vartheta on every
    node (`operators.convolution_function`, ab[j] = a[j] + b[j-1]).  Eight rows and two nodes
    k, k+1 at a time (sixteen independent running sums, which gcc keeps in SSE2 registers; one
    load of ab[j] serves both nodes), the remaining rows one node at a time, each sum in the same
    order.  A null pointer (an all-zero input) reads as zeros."""
    blk = 8 * (R // 8)

    def sweep(ab: str, b: str, v: str, sab: str, sb: str, sv: str) -> str:
        return (
            f"  for (i = 0; i < {blk}; i += 8) {{\n"
            f"    for (k = 1; k + 1 <= {K}; k += 2) {{  /* nodes k and k + 1 */\n"
            f"      for (l = 0; l < 8; ++l) s[l] = {b}[i + l + (k - 1) * {sb}] * {v}[i + l];\n"
            f"      for (l = 0; l < 8; ++l) t[l] = {b}[i + l + k * {sb}] * {v}[i + l];\n"
            "      for (j = 0; j < k; ++j) {\n"
            f"        for (l = 0; l < 8; ++l) s[l] += {ab}[i + l + j * {sab}] * {v}[i + l + (k - j) * {sv}];\n"
            f"        for (l = 0; l < 8; ++l) t[l] += {ab}[i + l + j * {sab}] * {v}[i + l + (k + 1 - j) * {sv}];\n"
            "      }\n"
            f"      for (l = 0; l < 8; ++l) t[l] += {ab}[i + l + k * {sab}] * {v}[i + l + {sv}];\n"
            f"      for (l = 0; l < 8; ++l) out[i + l + k * {R}] = s[l];\n"
            f"      for (l = 0; l < 8; ++l) out[i + l + (k + 1) * {R}] = t[l];\n"
            "    }\n"
            f"    for (; k <= {K}; ++k) {{  /* the last node when K is odd */\n"
            f"      for (l = 0; l < 8; ++l) s[l] = {b}[i + l + (k - 1) * {sb}] * {v}[i + l];\n"
            "      for (j = 0; j < k; ++j)\n"
            f"        for (l = 0; l < 8; ++l) s[l] += {ab}[i + l + j * {sab}] * {v}[i + l + (k - j) * {sv}];\n"
            f"      for (l = 0; l < 8; ++l) out[i + l + k * {R}] = s[l];\n"
            "    }\n  }\n"
            f"  for (i = {blk}; i < {R}; ++i) {{\n"
            f"    for (k = 1; k <= {K}; ++k) {{\n"
            f"      a = {b}[i + (k - 1) * {sb}] * {v}[i];\n"
            f"      for (j = 0; j < k; ++j) a += {ab}[i + j * {sab}] * {v}[i + (k - j) * {sv}];\n"
            f"      out[i + k * {R}] = a;\n"
            "    }\n  }\n"
        )

    body = (
        "  casadi_int i, j, k, l, sab, sb, sv;\n"
        f"  static const casadi_real zeros[{R}] = {{0}};\n"
        "  casadi_real s[8], t[8], a;\n"
        "  const casadi_real *pab, *pb, *pv;\n"
        "  if (!out) return 0;\n"
        f"  sab = ab ? {R} : 0;\n  sb = b ? {R} : 0;\n  sv = v ? {R} : 0;\n"
        "  pab = ab ? ab : zeros;\n  pb = b ? b : zeros;\n  pv = v ? v : zeros;\n"
        f"  for (i = 0; i < {R}; ++i) out[i] = 0;\n"
        # (a copy of the sweep with the strides as constants, for non-null inputs, was slower:
        # measured, dropped; docs/codegen.md)
        + sweep("pab", "pb", "pv", "sab", "sb", "sv")
        + "  return 0;\n"
    )
    sp = [ca.Sparsity.dense(R, K), ca.Sparsity.dense(R, K), ca.Sparsity.dense(R, K + 1)]
    return ca.Function.jit(f"fx_conv_{R}x{K}", body, ["ab", "b", "v"], ["out"], sp, [ca.Sparsity.dense(R, K + 1)], JIT_OPTS)


@cache
def update_tail_c(R: int, K: int, mu: tuple, mass: tuple, complex_ig: bool, functional: str | None = None) -> ca.Function:
    """fx_tail_RxK(v_re, v_im, c_re, c_im [R x (K+1)], q_re, q_im [R x 2(K+1)], F[R x (K+1)],
    ig_re[, ig_im] [1 x (K+1)], dhat) -> dots[R]: per mode (row) n, Re <h_n, M P1_n> of the
    update law (equ-tau) from its parts, modes as rows: h = (v - c dhat) - p F
    (`toolkit.control.update.transformation`: v the actuator state, c the convolution, p the predicted term),
    P1 = ((w - mu p) + v(0) ig) F
    (`update.p1`, form A; p and w interleaved in q, columns 2k and 2k + 1, as
    `update.predicted_pairs` forms them), y = P1 M (M the tridiagonal mass matrix,
    `operators.mass_matrix`:
    each entry 0 + P1_(k-1) M_(k-1,k) + P1_k M_kk + P1_(k+1) M_(k+1,k), CasADi's order), dots =
    sum_k Re h Re y + sum_k Im h Im y, each sum left to right (`update.tau`): the same
    arithmetic in the same order as the plain graph, in one pass that keeps three columns of P1
    and the running sums (8 R doubles on the stack) instead of some twenty whole-array
    operations.  mu: the R angular eigenvalues; mass: the (K+1) x (K+1) mass matrix, row-major.

    With a functional ("L2" or "H2", toolkit.control.functional) also hmh[R] = Re h^H M1 h, and
    with "H2" hs, lap, ss [R]: `functional.graph_sums` (the same arithmetic in the same order;
    h at the neighbouring nodes is formed again where needed, no further buffers)."""
    M = np.asarray(mass, dtype=float).reshape(K + 1, K + 1)
    if np.any((np.abs(np.subtract.outer(np.arange(K + 1), np.arange(K + 1))) > 1) & (M != 0)):
        raise ValueError("the mass matrix must be tridiagonal")
    lower = [M[k - 1, k] if k > 0 else 0.0 for k in range(K + 1)]
    upper = [M[k + 1, k] if k < K else 0.0 for k in range(K + 1)]
    diag = [M[k, k] for k in range(K + 1)]
    ig_im = (" - t0i[i] * igi[{k}]", "t0r[i] * igi[{k}] + ") if complex_ig else ("", "")

    h_at = lambda p, k: (
        f"(v_{p}[i + {k} * {R}] - c_{p}[i + {k} * {R}] * dh) - q_{p}[i + 2 * {k} * {R}] * F[i + {k} * {R}]"
    )

    def extras(prev: bool, nxt: bool) -> str:
        """The functional's sums at node k: h at k - 1, k + 1 formed again, y = h M, and (H2) the
        cell sum of cell k and the node sums of the interior node k."""
        if functional is None:
            return ""
        hy = lambda p: (f"(0 + hp{p} * ml[k])" if prev else "0") + f" + h{p} * md[k]" + (f" + hn{p} * mp[k]" if nxt else "")
        code = "".join(f"        hp{p} = {h_at(q, '(k - 1)')};\n" for p, q in (("r", "re"), ("i", "im")) if prev)
        code += "".join(f"        hn{p} = {h_at(q, '(k + 1)')};\n" for p, q in (("r", "re"), ("i", "im")) if nxt)
        code += f"        er[i] += hr * ({hy('r')});\n        ei[i] += hi * ({hy('i')});\n"
        if functional == "H2" and nxt:
            code += "        dr_ = hnr - hr;\n        di_ = hni - hi;\n"
            code += "        hs_[i] += ((dr_ * dr_) + (di_ * di_)) * cw[k];\n"
        if functional == "H2" and prev and nxt:
            code += "        d2r = ((hnr - 2.0 * hr) + hpr) * kk;\n        d2i = ((hni - 2.0 * hi) + hpi) * kk;\n"
            code += "        lr = d2r - mu[i] * hr;\n        li = d2i - mu[i] * hi;\n"
            code += "        lap_[i] += ((lr * lr) + (li * li)) * nw[k - 1];\n"
            code += "        ss_[i] += ((d2r * d2r) + (d2i * d2i)) * nw[k - 1];\n"
        return code

    def node(k: str, prev: bool, nxt: bool, first: bool) -> str:
        """The pass over the modes at node k: y = P1 M there, h, and the running sums; the
        branches on k are taken outside the loop so that gcc vectorises it."""
        y = lambda p: (f"(0 + a0{p}[i] * ml[k])" if prev else "0") + f" + a1{p}[i] * md[k]" + (
            f" + a2{p}[i] * mp[k]" if nxt else ""
        )
        acc = "=" if first else "+="
        return (
            "    {\n"
            + "".join(
                f"      const casadi_real *restrict a{j}r = qr[{j}], *restrict a{j}i = qi[{j}];\n"
                for j, used in ((0, prev), (1, True), (2, nxt))
                if used
            )
            + f"      for (i = 0; i < {R}; ++i) {{\n"
            f"        yr = {y('r')};\n        yi = {y('i')};\n"
            f"        hr = (v_re[i + {k} * {R}] - c_re[i + {k} * {R}] * dh) - q_re[i + 2 * {k} * {R}] * F[i + {k} * {R}];\n"
            f"        hi = (v_im[i + {k} * {R}] - c_im[i + {k} * {R}] * dh) - q_im[i + 2 * {k} * {R}] * F[i + {k} * {R}];\n"
            f"        dr[i] {acc} hr * yr;\n        di[i] {acc} hi * yi;\n"
            + extras(prev, nxt)
            + "      }\n    }\n"
        )

    p1 = lambda slot, k: (
        "    {\n"
        f"      casadi_real *restrict sr = qr[{slot}], *restrict si = qi[{slot}];\n"
        f"      for (i = 0; i < {R}; ++i) {{\n"
        f"        sr[i] = ((q_re[i + (2 * ({k}) + 1) * {R}] - mu[i] * q_re[i + 2 * ({k}) * {R}]) + (t0r[i] * igr[{k}]{ig_im[0].format(k=k)})) * F[i + ({k}) * {R}];\n"
        f"        si[i] = ((q_im[i + (2 * ({k}) + 1) * {R}] - mu[i] * q_im[i + 2 * ({k}) * {R}]) + ({ig_im[1].format(k=k)}t0i[i] * igr[{k}])) * F[i + ({k}) * {R}];\n"
        "      }\n    }\n"
    )
    rotate = (
        "    tr = qr[0]; ti = qi[0];\n"
        "    qr[0] = qr[1]; qi[0] = qi[1]; qr[1] = qr[2]; qi[1] = qi[2]; qr[2] = tr; qi[2] = ti;\n"
    )
    outs = ["dots"] + (["hmh"] if functional else []) + (["hs", "lap", "ss"] if functional == "H2" else [])
    h2 = functional == "H2"
    cw, nw = h_weights(K)
    decl = "" if functional is None else (
        f"  casadi_real er[{R}], ei[{R}], hpr, hpi, hnr, hni;\n"
        + (f"  casadi_real hs_[{R}], lap_[{R}], ss_[{R}], dr_, di_, d2r, d2i, lr, li, kk = {float(K * K)!r};\n" if h2 else "")
        + (real_array("cw", cw) + real_array("nw", nw) if h2 else "")
    )
    zero_out = "".join(f"    if ({o}) for (i = 0; i < {R}; ++i) {o}[i] = 0;\n" for o in outs[1:])
    sums = ["er", "ei"] + (["hs_", "lap_", "ss_"] if h2 else []) if functional else []
    zero = f"  for (i = 0; i < {R}; ++i) {{{''.join(f' {a}[i] = 0;' for a in sums)} }}\n" if sums else ""
    copy = [("hmh", "er[i] + ei[i]")] + [(o, f"{o}_[i]") for o in ("hs", "lap", "ss")] if functional else []
    write = "".join(f"  if ({o}) for (i = 0; i < {R}; ++i) {o}[i] = {v};\n" for o, v in copy if o in outs)
    body = (
        "  casadi_int i, k;\n"
        f"  casadi_real buf[6][{R}], dr[{R}], di[{R}], yr, yi, hr, hi, dh;\n"
        "  casadi_real *qr[3], *qi[3], *tr, *ti;\n"
        "  const casadi_real *t0r, *t0i;\n"
        + decl
        + real_array("mu", mu)
        + real_array("ml", lower)
        + real_array("md", diag)
        + real_array("mp", upper)
        + "  if (!dots) return 0;\n"
        "  if (!v_re || !v_im || !c_re || !c_im || !q_re || !q_im || !F || !igr"
        + (" || !igi" if complex_ig else "")
        + f" || !dhat) {{\n    for (i = 0; i < {R}; ++i) dots[i] = 0;\n{zero_out}    return 0;\n  }}\n"
        + zero
        + "  dh = dhat[0];\n  t0r = v_re;\n  t0i = v_im;\n"
        "  for (k = 0; k < 3; ++k) { qr[k] = buf[2 * k]; qi[k] = buf[2 * k + 1]; }\n"
        "  k = 0;\n"
        + p1(1, "0")
        + (p1(2, "1") if K >= 1 else "")
        + node("k", False, K >= 1, True)
        + rotate
        + f"  for (k = 1; k < {K}; ++k) {{\n"
        + p1(2, "k + 1")
        + node("k", True, True, False)
        + rotate
        + "  }\n"
        + (f"  k = {K};\n" + node("k", True, False, False) if K >= 1 else "")
        + f"  for (i = 0; i < {R}; ++i) dots[i] = dr[i] + di[i];\n"
        + write
        + "  return 0;\n"
    )
    names = ["v_re", "v_im", "c_re", "c_im", "q_re", "q_im", "F", "igr"] + (["igi"] if complex_ig else []) + ["dhat"]
    sp = [ca.Sparsity.dense(R, K + 1)] * 4 + [ca.Sparsity.dense(R, 2 * (K + 1))] * 2 + [ca.Sparsity.dense(R, K + 1)]
    sp += [ca.Sparsity.dense(1, K + 1)] * (2 if complex_ig else 1) + [ca.Sparsity.dense(1, 1)]
    suffix = {None: "", "L2": "_v", "H2": "_v2"}[functional]
    name = f"fx_tail_{R}x{K}_{tag(mu, mass)}{suffix}"
    return ca.Function.jit(name, body, names, outs, sp, [ca.Sparsity.dense(R, 1)] * len(outs), JIT_OPTS)


