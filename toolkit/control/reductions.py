"""The control law's reductions along a column, as plain CasADi operations in a fixed order of
additions: the ring sums G1w^T (u - ubar) and the per-mode weighted sums over the actuator history
of the law from its gains, and the update law's product-integration convolution.

Each sums with four partial sums in the order `lanes` gives (rows r0 + l, r0 + l + 4, ... for
lane l, the rest into lane 0, then (s0 + s2) + (s1 + s3)).  That is the order of the C loops the
code generator substitutes for them (toolkit.codegen.creductions), so the compiled C equals the
uncompiled Function bit for bit, and an ill-conditioned sum (the paper's kernels cancel in up to
five digits) does not make the two differ.  `straight_line` wraps short-vector work (the law's
1 x N transforms) in an SX Function, whose C is straight-line code rather than loops over
sparsity tables.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..numerics.cx import Cx
from .operators import convolution_function

__all__ = ["Reductions", "bilinear", "four_way", "lanes", "straight_line", "support"]


def bilinear(op, a: Cx, b: Cx) -> Cx:
    """(a_re + j a_im) op (b_re + j b_im) for an op that is real-bilinear."""
    pair = lambda p, q: None if p is None or q is None else op(p, q)
    rr, ii, ri, ir = pair(a.re, b.re), pair(a.im, b.im), pair(a.re, b.im), pair(a.im, b.re)
    add = lambda p, q: q if p is None else (p if q is None else p + q)
    return Cx(add(rr, None if ii is None else -ii), add(ri, ir))


def support(w: Cx) -> tuple[int, int]:
    """[r0, r1): the rows between the first and the last nonzero gain (the loops skip the rest)."""
    # a constant MX (gains flushed to structural zeros: a very stable field) is evaluated, not cast
    value = lambda p: ca.evalf(p) if isinstance(p, ca.MX) else ca.DM(p)
    parts = [np.asarray(value(p)).ravel() for p in (w.re, w.im) if p is not None]
    rows = np.flatnonzero(np.any(np.vstack(parts) != 0, axis=0)) if parts else np.array([], dtype=int)
    return (int(rows[0]), int(rows[-1]) + 1) if rows.size else (0, 1)


def lanes(r0: int, r1: int) -> list[list[int]]:
    """The rows each of the C loops' four partial sums takes, in its order: s[l] gets r0 + l,
    r0 + l + 4, ... while a whole group of four fits, and s[0] then the remaining rows."""
    m = (r1 - r0) // 4
    lanes = [[r0 + 4 * q + lane for q in range(m)] for lane in range(4)]
    lanes[0] += list(range(r0 + 4 * m, r1))
    return lanes


def four_way(partial, r0: int, r1: int) -> ca.MX:
    """(s0 + s2) + (s1 + s3) with s_l = partial(rows of lane l), the C loops' order exactly."""
    s = [partial(rows) if rows else None for rows in lanes(r0, r1)]
    add = lambda a, b: b if a is None else (a if b is None else a + b)
    return add(add(s[0], s[2]), add(s[1], s[3]))


class Reductions:
    """The two reductions as plain CasADi operations, evaluable, in the C loops' order of
    additions (four partial sums, `lanes`): the generated C and this reference agree bit for bit,
    and an ill-conditioned sum (the paper's kernels cancel in up to five digits) does not make
    the two differ."""

    @staticmethod
    def column_dots(w: Cx, X: Cx, ref: Cx, rows: tuple[int, int] | None = None) -> Cx:
        """w^T (X - ref) (1 x C) for a column w (R) and a constant ref (R x C), summed over the
        rows [r0, r1) = rows (default: those between w's first and last nonzero, w constant)."""
        r0, r1 = rows if rows is not None else support(w)

        def op(p, q):
            return four_way(lambda rows: ca.mtimes(p[rows, :].T, q[rows, :]), r0, r1)

        return bilinear(op, w, X - ref)

    @staticmethod
    def weighted_column_sums(W: Cx, X: Cx) -> Cx:
        """sum_i W_ij X_ij (1 x cols) over the first cols = W.shape[1] columns of X."""
        R, cols = (W.re if W.re is not None else W.im).shape
        take = lambda q: q if q.shape[1] == cols else q[:, :cols]

        def op(p, q):
            return four_way(lambda rows: ca.sum1(p[rows, :] * take(q)[rows, :]), 0, R)

        return bilinear(op, W, X)

    @staticmethod
    def convolve_rows(ab: ca.MX, b: ca.MX, v: ca.MX) -> ca.MX:
        """`convolution_rows_c` (R x (K+1)) as the SX Function of one mode
        (`operators.convolution_function`, the same order of additions) mapped over the rows."""
        R, K = ab.shape
        return convolution_function(K).map(R)(ab.T, b.T, v.T).T


def straight_line(name: str, fn, *args: Cx) -> tuple[Cx, ...]:
    """fn(*args) -> tuple of Cx, evaluated through an SX Function `name` called on the MX args: its
    C is straight-line code (constants inlined, no loops over sparsity tables), which suits short
    vectors such as the 1 x N transforms of the fixed-kernel law."""
    sym, syms = [], []

    def part(p, tag: str):
        return None if p is None else ca.SX.sym(tag, *p.shape)

    mx = lambda p: p if isinstance(p, ca.MX) else ca.MX(p)  # constants become MX arguments
    args = [Cx(None if a.re is None else mx(a.re), None if a.im is None else mx(a.im)) for a in args]
    for k, a in enumerate(args):
        c = Cx(part(a.re, f"a{k}_re"), part(a.im, f"a{k}_im"))
        sym.append(c)
        syms += [p for p in (c.re, c.im) if p is not None]
    outs = fn(*sym)
    flat = [p for o in outs for p in (o.re, o.im) if p is not None]
    f = ca.Function(name, syms, [ca.densify(p) for p in flat])
    it = iter(f.call([p for a in args for p in (a.re, a.im) if p is not None]))
    return tuple(Cx(None if o.re is None else next(it), None if o.im is None else next(it)) for o in outs)
