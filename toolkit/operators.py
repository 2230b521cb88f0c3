"""Discrete operators of the control law: the angular DFT (real-input half spectrum), the
(1 + s)-weighted mass matrix of piecewise-linear functions, the product-integration convolution
along the actuator grid, powers of separable exponentials, psi0/psi1 on matrices, and CasADi
constants (dense and sparse) as `Cx`.  Used by `fieldlaw`; nothing here knows the design."""

from __future__ import annotations

from functools import cache

import casadi as ca
import numpy as np
import scipy.sparse as sps

from .cx import Cx, cx_const
from .network import from_angular_modes, to_angular_modes
from .series import psi_function

__all__ = [
    "dft_matrix",
    "idft_matrix",
    "half_spectrum",
    "angular_dft",
    "angular_idft",
    "real_dft_factors",
    "sine_factors",
    "mass_matrix",
    "powers",
    "psi_matrix",
    "psi_numpy",
    "const",
    "sparse_const",
    "dense_as_sparse",
    "colsum",
    "rowsum",
    "convolution_function",
    "convolve",
    "add_to_first_column",
]


def dft_matrix(N: int) -> np.ndarray:
    """F[n, j] with v_n = sum_j F[n, j] v_j (network.to_angular_modes as a matrix)."""
    return to_angular_modes(np.eye(N), axis=0)


def idft_matrix(N: int) -> np.ndarray:
    """G[j, n] with v_j = sum_n G[j, n] v_n (network.from_angular_modes as a matrix)."""
    return from_angular_modes(np.eye(N), axis=0)


@cache
def half_spectrum(N: int):
    """Constants of the real-input DFT.  CS (N x N) holds the columns Re F_n for n = 0..N/2 and
    Im F_n for n = 1..(N-1)/2 (FFT order): the imaginary parts of modes 0 and N/2 are identically
    zero and are left out, so that `data @ CS` has no structurally zero column and CasADi generates
    it as a vectorisable dense-times-sparse product (casadi_mtimes_dense_sparse needs a dense
    result).  keep_re, keep_im (H x N) rebuild all N coefficients of a real signal
    (c_{-n} = conj c_n) from its half spectrum."""
    F = dft_matrix(N)
    H = N // 2 + 1
    FH = F[:H]
    S = (N - 1) // 2
    cs = np.hstack([FH.real.T, FH.imag[1 : 1 + S].T])
    cs[np.abs(cs) < 1e-14 / N] = 0.0  # the zeros of sin(2 pi n j / N), exact in the formula
    keep_re = np.zeros((H, N))
    keep_im = np.zeros((H, N))
    for k in range(N):
        src = k if k < H else N - k  # FFT index of -n is N - k
        keep_re[src, k] = 1.0
        keep_im[src, k] = 1.0 if k < H else -1.0
    return dense_as_sparse(cs).re, keep_re, keep_im


def _complex_dft_factors(L: int) -> list[np.ndarray]:
    """F_L = G_r ... G_1 (column convention, F_L[k, m] = exp(-2 pi j m k / L)) by mixed-radix
    decimation in time: L = p q, p the smallest prime factor; each G has p or q entries per row."""
    p = next((d for d in range(2, int(np.sqrt(L)) + 1) if L % d == 0), L)
    m, k = np.arange(L), np.arange(L)
    if p == L:
        return [np.exp(-2j * np.pi * np.outer(k, m) / L)]
    q = L // p
    G1 = np.zeros((L, L), dtype=complex)  # Y[m2 p + k1] = W_L^(m2 k1) sum_m1 W_p^(m1 k1) z[q m1 + m2]
    for m2 in range(q):
        for k1 in range(p):
            for m1 in range(p):
                G1[m2 * p + k1, q * m1 + m2] = np.exp(-2j * np.pi * (m2 * k1 / L + m1 * k1 / p))
    inner = _complex_dft_factors(q)  # for each k1 a q-point DFT over m2, output Z[k1 + p k2]
    P_in = np.zeros((L, L))
    P_out = np.zeros((L, L))
    for k1 in range(p):
        for j in range(q):
            P_in[k1 * q + j, j * p + k1] = 1.0
            P_out[k1 + p * j, k1 * q + j] = 1.0
    stages = [np.kron(np.eye(p), H) for H in inner]
    stages[0] = stages[0] @ P_in
    stages[-1] = P_out @ stages[-1]
    return [G1, *stages]


def _real_form(G: np.ndarray) -> np.ndarray:
    return np.block([[G.real, -G.imag], [G.imag, G.real]])


@cache
def real_dft_factors(N: int) -> tuple:
    """Sparse factors with data @ f_1 @ ... @ f_r = data @ CS (`half_spectrum`): the N real samples
    packed as N/2 complex ones, a mixed-radix FFT of length N/2, and the split into the half
    spectrum (about half the multiply-adds of CS for N = 50).  Verified against CS; (CS,) when N
    is odd or the factors would not save work."""
    CS = half_spectrum(N)[0]
    cs = np.asarray(ca.DM(CS))
    if N % 2 or N < 8:
        return (CS,)
    L, H, S = N // 2, N // 2 + 1, (N - 1) // 2
    pack = np.zeros((2 * L, N))
    pack[np.arange(L), 2 * np.arange(L)] = 1.0  # Re z_m = x_2m
    pack[L + np.arange(L), 2 * np.arange(L) + 1] = 1.0  # Im z_m = x_2m+1
    stages = [_real_form(G) for G in _complex_dft_factors(L)]
    stages[0] = stages[0] @ pack
    scale = dft_matrix(N)[:H, 0]  # c_n = scale_n X_n (1/N and the grid's phase)
    Q = np.zeros((N, 2 * L))
    for n in range(H):
        w = np.exp(-2j * np.pi * n / N)
        a, b = scale[n] * (0.5 + w / 2j), scale[n] * (0.5 - w / 2j)  # c_n = a Z_n + b conj Z_r
        i, r = n % L, (L - n) % L
        cols = [i, L + i, r, L + r]  # i = r for n = 0 and n = L: accumulate
        np.add.at(Q[n], cols, [a.real, -a.imag, b.real, b.imag])
        if 1 <= n <= S:
            np.add.at(Q[H + n - 1], cols, [a.imag, a.real, b.imag, -b.real])
    mats = [*stages, Q]
    for k, A in enumerate(mats):
        A[np.abs(A) < 1e-15 * np.abs(A).max()] = 0.0
    total = mats[0]
    for A in mats[1:]:
        total = A @ total
    exact = np.allclose(total, cs.T, rtol=0, atol=1e-13 * np.abs(cs).max())
    dense_rows = all(np.all(np.any(A != 0, axis=1)) for A in mats)  # no structurally zero output
    if not (exact and dense_rows) or sum(np.count_nonzero(A) for A in mats) >= np.count_nonzero(cs):
        return (CS,)
    return tuple(dense_as_sparse(A.T).re for A in mats)


@cache
def _full_spectrum_maps(N: int):
    """Sparse maps from [Xh | Yh] (n x 2N, the half spectra of two real signals x, y as `data @ CS`
    gives them) to the full spectrum of x + j y: re = [Xh | Yh] @ P_re, im = [Xh | Yh] @ P_im."""
    _, keep_re, keep_im = half_spectrum(N)
    H, S = N // 2 + 1, (N - 1) // 2
    z_re, z_im = np.zeros((H, N)), np.zeros((S, N))
    im = keep_im[1 : 1 + S]
    re_map = np.vstack([keep_re, z_im, z_re, -im])  # Re(x_n) - Im(y_n)
    im_map = np.vstack([z_re, im, keep_re, z_im])  # Im(x_n) + Re(y_n)
    return dense_as_sparse(re_map).re, dense_as_sparse(im_map).re


def angular_dft(X: Cx, used: np.ndarray) -> Cx:
    """Columns `used` (FFT indices) of X @ F^T, the angular Fourier coefficients of every row: one
    dense-times-sparse product per real part with the half-spectrum constant (half the
    multiply-adds of a complex product), then sparse +-1 maps to the modes asked for."""
    N = X.re.shape[1]
    H = N // 2 + 1
    xh = _times_all(X.re, real_dft_factors(N))
    if X.im is None and len(used) == H and np.array_equal(used, np.arange(H)):
        n = X.re.shape[0]
        zero = ca.DM(n, 1)  # structurally zero Im of mode 0 (and of N/2 for even N)
        im = ca.horzcat(zero, xh[:, H:], *([zero] if N % 2 == 0 else []))
        return Cx(xh[:, :H], im)
    if X.im is None:
        X = Cx(X.re, ca.DM(*X.re.shape))
    both = ca.horzcat(xh, _times_all(X.im, real_dft_factors(N)))
    P_re, P_im = _full_spectrum_maps(N)
    re, im = ca.mtimes(both, P_re), ca.mtimes(both, P_im)
    if len(used) == N:
        return Cx(re, im)
    cols = used.tolist()
    return Cx(re[:, cols], im[:, cols])


@cache
def _inverse_factors(N: int) -> tuple:
    """v = half @ g_1 @ ... @ g_r: a real signal from its half spectrum (the layout of CS), by the
    transposed factors of `real_dft_factors` with the weights N (n = 0, N/2) and 2N folded in."""
    H, S = N // 2 + 1, (N - 1) // 2
    w = np.full(H + S, 2.0 * N)
    w[0] = N
    if N % 2 == 0:
        w[H - 1] = N
    mats = [np.asarray(ca.DM(f)).T for f in reversed(real_dft_factors(N))]
    mats[0] = w[:, None] * mats[0]
    return tuple(dense_as_sparse(m).re for m in mats)


@cache
def _complex_split(N: int):
    """[Re Phi | Im Phi] (1 x 2N, all N modes) @ P = [half spectrum of a | half spectrum of b]
    for Phi the spectrum of a + j b (a, b real): A_n = (Phi_n + conj Phi_-n)/2,
    B_n = (Phi_n - conj Phi_-n)/(2j)."""
    H, S = N // 2 + 1, (N - 1) // 2
    P = np.zeros((2 * N, 2 * (H + S)))
    neg = lambda n: (N - n) % N
    for n in range(H):
        for src, sign in ((n, 1.0), (neg(n), 1.0)):
            P[src, n] += 0.5  # Re A_n
            P[N + src, H + S + n] += 0.5  # Re B_n
        if 1 <= n <= S:
            P[N + n, H + n - 1] += 0.5  # Im A_n = (Im Phi_n - Im Phi_-n)/2
            P[N + neg(n), H + n - 1] -= 0.5
            P[n, 2 * H + S + n - 1] -= 0.5  # Im B_n = -(Re Phi_n - Re Phi_-n)/2
            P[neg(n), 2 * H + S + n - 1] += 0.5
    return dense_as_sparse(P).re


def angular_idft(X: Cx, N: int, real_signal: bool) -> Cx:
    """v_j = sum_n X_n exp(j n theta_j) for every row, the inverse of `angular_dft`.  X holds all
    N modes (FFT order), or, for a real signal, the modes 0..N/2 (the others are their
    conjugates) and the result is real.  By the transposed FFT factors: no dense N x N product."""
    H, S = N // 2 + 1, (N - 1) // 2
    inv = _inverse_factors(N)
    n = X.re.shape[0]
    im = X.im if X.im is not None else ca.DM.zeros(n, X.re.shape[1])
    if real_signal:
        half = ca.densify(ca.horzcat(X.re, im[:, 1 : 1 + S]))  # [Re X_0..X_N/2, Im X_1..X_S]
        return Cx(_times_all(half, inv))
    both = ca.densify(ca.horzcat(X.re, im)) @ _complex_split(N)  # half spectra of Re v, Im v
    return Cx(_times_all(both[:, : H + S], inv), _times_all(both[:, H + S :], inv))


def _times_all(x, factors):
    for f in factors:
        x = ca.mtimes(x, f)
    return x


def sine_factors(S: np.ndarray, tol: float = 1e-12) -> tuple[ca.DM, ca.DM] | None:
    """S^T = Fold @ Blk for a sine projector S[l, q] = c sin(w_l pi q / P), q = 1..P-1, with integer
    w_l: sin(w pi (P - q)/P) = -(-1)^w sin(w pi q / P), so odd w see x_q + x_{P-q} and even w see
    x_q - x_{P-q} (and the middle node, for even P, only odd w).  Both factors are sparse; the
    product has 1/2 + O(1/P) of the multiply-adds of S^T.  None if S has not this symmetry."""
    I, m = S.shape
    P = m + 1
    half = (P - 1) // 2
    q = np.arange(1, half + 1)
    fold = np.zeros((m, 2 * half + (P % 2 == 0)))
    fold[q - 1, q - 1] = 1.0
    fold[P - q - 1, q - 1] = 1.0  # sums a_q
    fold[q - 1, half + q - 1] = 1.0
    fold[P - q - 1, half + q - 1] = -1.0  # differences d_q
    if P % 2 == 0:
        fold[P // 2 - 1, -1] = 1.0  # the middle node
    mirrored = S[:, ::-1]
    odd = np.all(np.abs(mirrored - S) <= tol * np.abs(S).max(), axis=1)
    even = np.all(np.abs(mirrored + S) <= tol * np.abs(S).max(), axis=1)
    if not np.all(odd | even):
        return None
    blk = np.zeros((fold.shape[1], I))
    blk[:half, odd] = S[odd][:, :half].T
    blk[half : 2 * half, even] = S[even][:, :half].T
    if P % 2 == 0:
        blk[-1, odd] = S[odd, P // 2 - 1]
    if not np.allclose(fold @ blk, S.T, rtol=0, atol=tol * np.abs(S).max()):
        return None
    return dense_as_sparse(fold).re, dense_as_sparse(blk).re


def mass_matrix(K: int, weighted: bool = True) -> np.ndarray:
    """int_0^1 (1 + s) f g ds = f^T M g (weighted) or int_0^1 f g ds = f^T M g, for piecewise-linear
    f, g on s_k = k/K (exact: 3-point Gauss per cell)."""
    x, w = np.polynomial.legendre.leggauss(3)
    Mm = np.zeros((K + 1, K + 1))
    d = 1.0 / K
    for k in range(K):
        s = k * d + (x + 1) * d / 2
        wt = w * d / 2 * ((1 + s) if weighted else 1.0)
        phi0 = (s - k * d) / d
        basis = np.vstack([1 - phi0, phi0])
        Mm[k : k + 2, k : k + 2] += (basis * wt) @ basis.T
    return Mm


def powers(base: Cx, K: int) -> Cx:
    """[1, b, b^2, ..., b^K] column by column for a column vector b."""
    ones = ca.DM.ones(base.re.shape[0], 1)
    cols = [Cx(ones, None if base.im is None else 0 * ones), base]
    for _ in range(K - 1):
        cols.append(cols[-1] * base)
    re = ca.horzcat(*[c.re for c in cols])
    im = None if base.im is None else ca.horzcat(*[c.im for c in cols])
    return Cx(re, im)


def psi_matrix(Z: Cx, eZ: Cx, small: np.ndarray) -> tuple[Cx, Cx]:
    """psi0, psi1 elementwise: closed forms everywhere, the guarded version (series.psi_function)
    on the entries that can be small."""
    shape = Z.re.shape
    safe = Z
    if len(small):
        bump = np.zeros(shape[0] * shape[1])
        bump[small] = 1.0
        safe = Z + Cx(ca.reshape(ca.DM(bump), *shape))  # keeps the unused closed forms finite
    z2 = safe * safe
    p0 = (eZ - 1.0 - safe) / z2
    p1 = (eZ * (safe - 1.0) + 1.0) / z2
    if not len(small):
        return p0, p1
    cplx = Z.im is not None
    fn = psi_function(cplx).map(len(small))
    pick = lambda x: ca.vec(x)[small.tolist()].T
    ins = [pick(Z.re)] + ([pick(Z.im)] if cplx else []) + [pick(eZ.re)] + ([pick(eZ.im)] if cplx else [])
    g0r, g0i, g1r, g1i = fn(*ins)

    def put(full: Cx, re, im) -> Cx:
        out_re = ca.vec(full.re)
        out_re[small.tolist()] = re.T
        out_im = None
        if full.im is not None:
            out_im = ca.vec(full.im)
            out_im[small.tolist()] = im.T
        return Cx(ca.reshape(out_re, *shape), None if out_im is None else ca.reshape(out_im, *shape))

    return put(p0, g0r, g0i), put(p1, g1r, g1i)


def psi_numpy(z: np.ndarray):
    """psi0, psi1 of series.py in numpy: Taylor series for |z| < 1, closed forms beyond."""
    z = np.asarray(z, dtype=complex)
    small = np.abs(z) < 1.0
    zs = np.where(small, 1.0, z)
    p0 = (np.expm1(zs) - zs) / zs**2
    p1 = (np.exp(zs) * (zs - 1.0) + 1.0) / zs**2
    t0 = np.zeros_like(z)
    t1 = np.zeros_like(z)
    for k in range(17, -1, -1):
        fact = float(np.prod(np.arange(1, k + 3)))
        t0 = t0 * z + 1.0 / fact
        t1 = t1 * z + (k + 1) / fact
    return np.where(small, t0, p0), np.where(small, t1, p1)


const = cx_const  # a numpy constant as Cx of dense DM (toolkit.cx)


def sparse_const(mat) -> Cx:
    """A scipy sparse matrix as Cx of sparse DM (DM.triplet sorts the entries)."""
    mat = mat.tocoo()
    n, m = mat.shape
    part = lambda v: ca.DM.triplet(mat.row.tolist(), mat.col.tolist(), ca.DM(v), n, m)
    data = np.asarray(mat.data)
    if np.iscomplexobj(data) and np.any(data.imag != 0):
        return Cx(part(data.real), part(data.imag))
    return Cx(part(np.real(data)))


def colsum(x: Cx) -> Cx:
    """Column sums (a row)."""
    return Cx(ca.sum1(x.re), None if x.im is None else ca.sum1(x.im))


def rowsum(x: Cx) -> Cx:
    """Row sums (a column)."""
    return Cx(ca.sum2(x.re), None if x.im is None else ca.sum2(x.im))


def dense_as_sparse(mat) -> Cx:
    """A dense numpy matrix as Cx of sparse DM (its zeros become structural)."""
    return sparse_const(sps.coo_matrix(mat))


@cache
def convolution_function(K: int) -> ca.Function:
    """c[k] = sum_{d<k} a[d] v[k-d] + b[d] v[k-d-1]: the product integration of p_n against
    a piecewise-linear vartheta on every node at once (one mode; real parts).  Written as
    c[k] = sum_{j<k} (a[j] + b[j-1]) v[k-j] + b[k-1] v[0] (b[-1] = 0): one Toeplitz sweep,
    half the multiply-adds of the two sums."""
    a, b, v = ca.SX.sym("a", K), ca.SX.sym("b", K), ca.SX.sym("v", K + 1)
    ab = [a[0]] + [a[j] + b[j - 1] for j in range(1, K)]
    rows = [ca.SX(0)]
    for k in range(1, K + 1):
        rows.append(_pairwise_sum([b[k - 1] * v[0]] + [ab[j] * v[k - j] for j in range(k)]))
    return ca.Function("convolve", [a, b, v], [ca.vertcat(*rows)])


def _pairwise_sum(terms: list):
    """Sum as a balanced tree: independent partial sums the CPU overlaps (the C keeps CasADi's
    order of operations, so a left fold would be one chain of dependent additions)."""
    while len(terms) > 1:
        pairs = [terms[i] + terms[i + 1] for i in range(0, len(terms) - 1, 2)]
        terms = pairs + ([terms[-1]] if len(terms) % 2 else [])
    return terms[0]


def convolve(K: int, N: int, A: Cx, B: Cx, v: Cx) -> Cx:
    """Per-mode convolution (columns are modes), complex via four (or two) real ones."""
    fn = convolution_function(K).map(N)
    out_re = fn(A.re, B.re, v.re)
    out_im = fn(A.re, B.re, v.im) if v.im is not None else None
    if A.im is not None:
        out_re = out_re - fn(A.im, B.im, v.im) if v.im is not None else out_re
        extra = fn(A.im, B.im, v.re)
        out_im = extra if out_im is None else out_im + extra
    return Cx(out_re, out_im)


def add_to_first_column(X: Cx, col: Cx) -> Cx:
    """X with col added to its first column."""
    n, k = X.re.shape
    pad = lambda c: ca.horzcat(c, ca.DM.zeros(n, k - 1))
    return X + Cx(pad(col.re), None if col.im is None else pad(col.im))


# ---------------------------------------------------------------------- Controller
