"""Control law (equ-controller), transformation (equ-transformation2), P1 and the update law
(equ-law1)-(equ-law2), as CasADi Functions with numpy wrappers.

One `FieldLaw` serves u and z alike.  Per angular mode n (SPEC sections 5, 6):

    Phi_n  = Dh int_0^1 p_n(1, tau) vartheta_n(tau) dtau + int_0^1 gamma_n(1, tau) phi_n(tau) dtau,
    h_n(s) = vartheta_n(s) - Dh int_0^s p_n(s, tau) vartheta_n dtau - int_0^1 gamma_n(s, tau) phi_n dtau,
    P1_n(s) = -d_tau gamma_n(s, 1) vartheta_n(0) + (1/Dh) int_0^1 d_s gamma_n(s, tau) phi_n dtau,
    tau(t) = -4 pi sum_n int_0^1 (1 + s) Re(conj(h_n) P1_n) ds,
    Dh'    = rho Proj_[D_lo, D_hi]{tau}.

Discretisation (docs/controller.md):
* phi lives on the agent grid; int gamma phi dtau is the trapezoid rule on the rings, which in
  sine coordinates is phi_l = 2 h sum_q sin(l pi s_q) phi_q (exact for the network kernels).
* vartheta lives on a uniform actuator grid tau_k = k/K, k = 0..K, read as piecewise linear
  (exact for a first-order hold); p_n is integrated against it exactly (series.psi0/psi1).
  vartheta_n(1) = Phi_n: the law is implicit and is solved per mode as a scalar linear equation.
* Everything D-hat-dependent uses the separable structure exp(Dh (sigma_l - mu_n) s) =
  exp(Dh sigma_l s) exp(-Dh mu_n s): arrays are (modes l) x (nodes k) and (modes n) x (nodes k),
  nothing 4-D is formed.
* The actuator state enters in angular Fourier coordinates (rows k = 0..K-1; row K is the
  unknown Phi).  `to_angular_modes` converts measured values at the leaders.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import casadi as ca
import numpy as np

from .cx import Cx
from .design import Design, FieldSpec
from .formation import network_formation
from .kernels import Kernels, KernelSeries, NetworkKernels
from .network import Chain, angular_modes, from_angular_modes, theta_grid, to_angular_modes
from .series import psi_function

__all__ = ["KERNEL_FAMILIES", "Controller", "FieldLaw", "NumericalOverflow", "projection"]

KERNEL_FAMILIES = ("network", "continuum")


class NumericalOverflow(ArithmeticError):
    """A controller quantity is not finite: reported, never passed on as NaN."""


def _dft_matrix(N: int) -> np.ndarray:
    """F[n, j] with v_n = sum_j F[n, j] v_j (network.to_angular_modes as a matrix)."""
    return to_angular_modes(np.eye(N), axis=0)


def _idft_matrix(N: int) -> np.ndarray:
    return from_angular_modes(np.eye(N), axis=0)


@lru_cache(maxsize=None)
def _half_spectrum(N: int):
    """Constants of the real-input DFT: rows of the DFT matrix for n = 0..N/2 (FFT order) and the
    sparse maps that rebuild all N coefficients of a real signal (c_{-n} = conj c_n)."""
    F = _dft_matrix(N)
    H = N // 2 + 1
    FH = F[:H]
    keep_re = np.zeros((H, N))
    keep_im = np.zeros((H, N))
    for k in range(N):
        src = k if k < H else N - k  # FFT index of -n is N - k
        keep_re[src, k] = 1.0
        keep_im[src, k] = 1.0 if k < H else -1.0
    import scipy.sparse as sps

    return (
        ca.DM(np.ascontiguousarray(FH.real.T)),
        ca.DM(np.ascontiguousarray(FH.imag.T)),
        _csp(sps.coo_matrix(keep_re)).re,
        _csp(sps.coo_matrix(keep_im)).re,
    )


def _angular_dft(X: Cx, used: np.ndarray) -> Cx:
    """Columns `used` (FFT indices) of X @ F^T, the angular Fourier coefficients of every row, by
    real-input half-spectrum products (half the multiply-adds of a complex-by-complex product)."""
    N = X.re.shape[1]
    FHr, FHi, keep_re, keep_im = _half_spectrum(N)
    half = len(used) == N // 2 + 1 and np.array_equal(used, np.arange(N // 2 + 1))
    if X.im is None and half:
        return Cx(ca.mtimes(X.re, FHr), ca.mtimes(X.re, FHi))

    def real_dft(x):
        return ca.mtimes(ca.mtimes(x, FHr), keep_re), ca.mtimes(ca.mtimes(x, FHi), keep_im)

    ar, ai = real_dft(X.re)
    out = Cx(ar, ai)
    if X.im is not None:
        br, bi = real_dft(X.im)
        out = Cx(ar - bi, ai + br)
    if len(used) == N:
        return out
    cols = used.tolist()
    return Cx(out.re[:, cols], out.im[:, cols])


def _mass_matrix(K: int) -> np.ndarray:
    """int_0^1 (1 + s) f g ds = f^T M g for piecewise-linear f, g on s_k = k/K (exact)."""
    x, w = np.polynomial.legendre.leggauss(3)
    Mm = np.zeros((K + 1, K + 1))
    d = 1.0 / K
    for k in range(K):
        s = k * d + (x + 1) * d / 2
        wt = w * d / 2 * (1 + s)
        phi0 = (s - k * d) / d
        basis = np.vstack([1 - phi0, phi0])
        Mm[k : k + 2, k : k + 2] += (basis * wt) @ basis.T
    return Mm


def projection(dhat, tau, lower: float, upper: float):
    """Proj_[lower, upper]{tau} (equ-law2); works on numbers and CasADi expressions."""
    at_lower = ca.logic_and(dhat <= lower, tau < 0)
    at_upper = ca.logic_and(dhat >= upper, tau > 0)
    return ca.if_else(ca.logic_or(at_lower, at_upper), 0.0, tau)


@dataclass(frozen=True)
class FieldLaw:
    """Kernels, control law, transformation and P1 of one field on the agent network."""

    spec: FieldSpec
    M: int
    N: int
    K: int  # actuator-grid intervals
    family: str
    lower: float
    tol: float

    # ------------------------------------------------------------------ static data
    @cached_property
    def chain(self) -> Chain:
        return Chain(self.spec.target.lam, self.spec.target.beta, self.M)

    @cached_property
    def kernels(self):
        c = self.spec.lam_prime
        if self.family == "network":
            return NetworkKernels(c, self.M, self.N, tol=self.tol, beta=self.spec.target.beta)
        if self.family == "continuum":
            return Kernels(c, tol=self.tol)
        raise ValueError(f"kernels must be one of {KERNEL_FAMILIES}, got {self.family!r}")

    @cached_property
    def terms(self) -> int:
        """Series terms: all M-2 network modes; for the continuum at least M-2 and enough for tol
        in every actuator cell at Dh >= D_lo (the last cell's tail is summed in closed form)."""
        m = self.M - 2
        if self.family == "network":
            return m
        c = self.spec.lam_prime
        delta = 1.0 / self.K
        need = (np.log(1.0 / self.tol) + np.log(max(1.0, abs(c))) + 5.0) / (self.lower * delta * np.pi**2)
        need += max(0.0, np.real(c)) / np.pi**2
        return max(m, int(np.ceil(np.sqrt(need))))

    @cached_property
    def series(self) -> KernelSeries:
        return self.kernels.series(self.terms)

    @cached_property
    def mu(self) -> np.ndarray:
        """Angular eigenvalue of each mode, numpy FFT order."""
        return np.asarray(self.kernels.mu(angular_modes(self.N)[self.used_modes]), dtype=float)

    @cached_property
    def weights(self) -> np.ndarray:
        """phi_i = weights_i (u_i - ubar_i): r^i on the network, exp(beta s/2) for continuum kernels."""
        if self.family == "network":
            return self.chain.weights
        return np.exp(self.spec.target.beta * np.linspace(0, 1, self.M) / 2)

    @cached_property
    def formation(self) -> np.ndarray:
        """The desired formation: exact steady state of the network (M x N)."""
        return network_formation(self.spec.target, self.M, self.N)

    @cached_property
    def projector(self) -> np.ndarray:
        """S[l, q] = 2 h sin(l pi s_q) for interior rings: phi_l = S phi (trapezoid rule)."""
        h = 1.0 / (self.M - 1)
        q = np.arange(1, self.M - 1) * h
        return 2.0 * h * np.sin(np.outer(self.series.wavenumber, q))

    @cached_property
    def singular_tails(self) -> tuple[np.ndarray, np.ndarray]:
        """(T1_n, T2_n) of the continuum series beyond the last term (zero on the network)."""
        if self.family == "network":
            z = np.zeros(self.Nm, dtype=complex)
            return z, z
        t = [self.kernels.singular_tail("p", mu, self.terms) for mu in self.mu]
        return np.array([a for a, _ in t]), np.array([b for _, b in t])

    @property
    def real_field(self) -> bool:
        return not self.spec.complex_valued

    @cached_property
    def used_modes(self) -> np.ndarray:
        """FFT indices of the angular modes computed: all N for u; n = 0..N/2 for the real z, whose
        other modes are the complex conjugates (c_{-n} = conj c_n)."""
        return np.arange(self.N // 2 + 1) if self.real_field else np.arange(self.N)

    @property
    def Nm(self) -> int:
        return len(self.used_modes)

    @cached_property
    def multiplicity(self) -> np.ndarray:
        """How often each computed mode counts in a sum over all N modes (2 for +-n of a real field)."""
        w = np.ones(self.Nm)
        if self.real_field:
            w[1:] = 2.0
            if self.N % 2 == 0:
                w[-1] = 1.0  # the Nyquist mode is its own partner
        return w

    def full_spectrum(self, X: Cx) -> Cx:
        """All N angular coefficients from the computed ones (identity for u)."""
        if not self.real_field:
            return X
        _, _, keep_re, keep_im = _half_spectrum(self.N)
        return Cx(ca.mtimes(X.re, keep_re), None if X.im is None else ca.mtimes(X.im, keep_im))

    @cached_property
    def mode_mask(self) -> np.ndarray:
        """Sparsity of exp(Dh sigma_l s_k): entry (l, k) is kept unless |c_l| exp(D_lo Re sigma_l s_k)
        is below tol * 1e-4 of the largest |c_l| for every admissible Dh >= D_lo (k = 0 always kept)."""
        ser = self.series
        s = np.arange(self.K + 1) / self.K
        c = np.abs(ser.input_gain * ser.gain) + np.abs(ser.gain)
        logmag = np.log(c + 1e-300)[:, None] + self.lower * np.real(ser.sigma)[:, None] * s[None, :]
        keep = logmag > np.log(self.tol * 1e-4) + np.log(c.max())
        keep[:, 0] = True
        return keep.astype(float)

    @property
    def complex_kernels(self) -> bool:
        return self.series.complex_valued

    @cached_property
    def angular_classes(self) -> tuple[np.ndarray, np.ndarray]:
        """(distinct mu values, index of each mode's value): mu_n = mu_{-n}, so every Dh-dependent
        array is computed once per |n| and copied."""
        uniq, index = np.unique(np.round(self.mu, 12), return_inverse=True)
        return self.mu[[int(np.flatnonzero(index == u)[0]) for u in range(len(uniq))]], index

    @cached_property
    def small_pairs(self) -> np.ndarray:
        """Flat (column-major) indices of the (|n|, l) pairs whose z = Dh Delta (sigma_l - mu) can be
        small (|z| < 1/2 for some Dh >= D_lo): only they need the Taylor branch of psi0, psi1."""
        mu_u, _ = self.angular_classes
        gap = np.abs(self.series.sigma[None, :] - mu_u[:, None]) * self.lower / self.K
        return np.flatnonzero((gap < 0.5).ravel(order="F"))

    # ------------------------------------------------------------------ CasADi graph
    def kernel_arrays(self, dhat) -> dict:
        """Everything that depends on Dh, as Cx of MX: E (I x K+1), F (N x K+1), A, B (N x K), G1 (m).

        exp(Dh sigma_l s_k) and exp(-Dh mu s_k) are powers of their first column (one exponential
        per mode, relative error below K eps); entries below tol for every Dh >= D_lo are dropped
        (`mode_mask`); psi0, psi1 are evaluated per distinct mu with e^z from those exponentials.
        """
        ser, K = self.series, self.K
        d = 1.0 / K
        I = len(ser.sigma)
        mu_u, index = self.angular_classes
        U = len(mu_u)
        sig = Cx(ca.DM(np.real(ser.sigma)), ca.DM(np.imag(ser.sigma)) if self.complex_kernels else None)
        e_sig = (sig * (dhat * d)).exp()  # I x 1
        E_full = _powers(e_sig, K)  # I x (K+1)
        mask = ca.sparsify(ca.DM(self.mode_mask))
        E = E_full.map(lambda x: x * mask)  # terms below tol at every Dh >= D_lo dropped
        e_mu = ca.exp(-dhat * d * ca.DM(mu_u))  # U x 1
        Fu = _powers(Cx(e_mu), K).re  # U x (K+1)
        Z = (Cx(ca.DM.ones(U, 1)) @ sig.T() - Cx(ca.DM(mu_u) @ ca.DM.ones(1, I))) * (dhat * d)  # U x I
        eZ = Cx(e_mu) @ e_sig.T()  # e^Z, separable
        p0, p1 = _psi_matrix(Z, eZ, self.small_pairs)
        rowcoef = _cdm(ser.input_gain * ser.gain * d).T()  # c_l Delta
        ones = Cx(ca.DM.ones(U, 1))
        EK = E[:, :K]
        Au = ((p0 * (ones @ rowcoef)) @ EK) * Cx(Fu[:, :K])
        Bu = ((p1 * (ones @ rowcoef)) @ EK) * Cx(Fu[:, :K])
        t1, t2 = self.singular_tails
        if np.any(t1 != 0):
            first = [int(np.flatnonzero(index == u)[0]) for u in range(U)]
            t1u, t2u = t1[first], t2[first]
            Au = _add_column0(Au, _cdm(t1u) * (1.0 / dhat) - _cdm(t2u) * (1.0 / (dhat * dhat * d)))
            Bu = _add_column0(Bu, _cdm(t2u) * (1.0 / (dhat * dhat * d)))
        expand = _csp_dm(np.eye(U)[index])  # N x U selection
        A, B = expand @ Au, expand @ Bu
        F = ca.mtimes(expand.re, Fu)
        G1 = _cdm(self.projector.T) @ (_cdm(ser.gain) * E[:, K])  # m: gamma_0(1, tau_q) h
        return {"E": E, "F": F, "A": A, "B": B, "G1": G1}

    def kernel_arrays_numpy(self, dhat: float) -> dict:
        """The same arrays as `kernel_arrays`, in plain numpy (an independent second path)."""
        ser, K = self.series, self.K
        d = 1.0 / K
        s = np.arange(K + 1) * d
        E = np.exp(dhat * np.outer(ser.sigma, s))
        F = np.exp(-dhat * np.outer(self.mu, s))
        Z = dhat * d * (ser.sigma[None, :] - self.mu[:, None])
        p0, p1 = _psi_numpy(Z)
        coef = (ser.input_gain * ser.gain * d)[None, :]
        A = ((p0 * coef) @ E[:, :K]) * F[:, :K]
        B = ((p1 * coef) @ E[:, :K]) * F[:, :K]
        t1, t2 = self.singular_tails
        A[:, 0] += t1 / dhat - t2 / (dhat * dhat * d)
        B[:, 0] += t2 / (dhat * dhat * d)
        G1 = self.projector.T @ (ser.gain * E[:, K])
        return {"E": E, "F": F, "A": A, "B": B, "G1": G1}

    def phi(self, u: Cx) -> Cx:
        """phi on the interior rings from positions u (M x N): weights (u - ubar)."""
        w = _cdm(self.weights[1:-1])
        e = u[1:-1, :] - _cdm(self.formation[1:-1, :])
        return e * (w @ Cx(ca.DM.ones(1, self.N)))

    def control_law(self, arrays: dict, dhat, phi: Cx, theta_hat: Cx) -> Cx:
        """Phi_n (1 x N) solving the implicit law (equ-controller); theta_hat is K x N (k < K)."""
        K = self.K
        A, B, F = arrays["A"], arrays["B"], arrays["F"]
        g = arrays["G1"].T() @ phi  # 1 x N, physical
        gamma_term = _angular_dft(g, self.used_modes) * Cx(F[:, K].T)
        rev = _csp_dm(np.fliplr(np.eye(K))) @ theta_hat  # rev[j] = vartheta(tau_{K-1-j})
        At, Bt = A.T(), B.T()  # K x N, row d
        known = _colsum(At[1:, :] * rev[: K - 1, :]) + _colsum(Bt * rev)
        return (gamma_term + known * dhat) / (1.0 - At[0, :] * dhat)

    def modal_phi(self, phi: Cx) -> Cx:
        """phi_{l, n} (I x N): sine coefficients of each angular mode."""
        return _angular_dft(_cdm(self.projector) @ phi, self.used_modes)

    def transformation(self, arrays: dict, dhat, phi_ln: Cx, theta_full: Cx) -> Cx:
        """h_n(tau_k), (K+1) x N (equ-transformation2), theta_full including row K = Phi."""
        A, B, E, F = arrays["A"].T(), arrays["B"].T(), arrays["E"], arrays["F"]
        conv = _convolve(self.K, self.Nm, A, B, theta_full)
        gain = _cdm(self.series.gain)
        pred = (E.T() @ (phi_ln * (gain @ Cx(ca.DM.ones(1, self.Nm))))) * Cx(F.T)
        return theta_full - conv * dhat - pred

    def p1(self, arrays: dict, phi_ln: Cx, theta0: Cx, phidot_ln: Cx | None = None) -> Cx:
        """P1_n(tau_k), (K+1) x N.  Form A (plant variables, SPEC section 6) unless phidot_ln is
        given, then form B: int gamma_n(s, tau) d_t phi_n dtau with d_t phi from the network."""
        ser = self.series
        E, F = arrays["E"], arrays["F"]
        gain = _cdm(ser.gain)
        ones = Cx(ca.DM.ones(1, self.Nm))
        if phidot_ln is None:
            sig = _cdm(ser.sigma) @ ones - Cx(ca.DM.ones(len(ser.sigma), 1)) @ Cx(ca.DM(self.mu).T)
            drive = sig * phi_ln + (_cdm(ser.input_gain) @ ones) * (Cx(ca.DM.ones(len(ser.sigma), 1)) @ theta0)
        else:
            drive = phidot_ln
        return (E.T() @ (drive * (gain @ ones))) * Cx(F.T)

    def tau(self, h: Cx, p1: Cx):
        """tau = -4 pi sum_n int (1+s) Re(conj h_n P1_n) ds (equ-tau, Parseval; a real field's
        modes +-n are counted through their multiplicity)."""
        Mm = ca.sparsify(ca.DM(_mass_matrix(self.K)))
        per_mode = ca.sum1(h.re * ca.mtimes(Mm, p1.re))
        if h.im is not None and p1.im is not None:
            per_mode += ca.sum1(h.im * ca.mtimes(Mm, p1.im))
        return -4.0 * np.pi * ca.mtimes(per_mode, ca.DM(self.multiplicity))

    def network_rate(self, u: Cx) -> Cx:
        """d_t phi on the interior rings from the network's central differences (equ-disu)."""
        A, B0, B1 = self.chain.operator(self.N)
        m = self.M - 2
        vec = lambda x: ca.reshape(x.T, m * self.N, 1)
        ui = u[1:-1, :].map(vec)
        u0 = u[0, :].map(lambda x: x.T)
        u1 = u[self.M - 1, :].map(lambda x: x.T)
        rate = _csp(A) @ ui + _csp(B0) @ u0 + _csp(B1) @ u1
        rate = rate.map(lambda x: ca.reshape(x, self.N, m).T)
        w = _cdm(self.weights[1:-1])
        return rate * (w @ Cx(ca.DM.ones(1, self.N)))


# ---------------------------------------------------------------------- Cx helpers


def _powers(base: Cx, K: int) -> Cx:
    """[1, b, b^2, ..., b^K] column by column for a column vector b."""
    ones = ca.DM.ones(base.re.shape[0], 1)
    cols = [Cx(ones, None if base.im is None else 0 * ones), base]
    for _ in range(K - 1):
        cols.append(cols[-1] * base)
    re = ca.horzcat(*[c.re for c in cols])
    im = None if base.im is None else ca.horzcat(*[c.im for c in cols])
    return Cx(re, im)


def _psi_matrix(Z: Cx, eZ: Cx, small: np.ndarray) -> tuple[Cx, Cx]:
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
    pick = lambda x: ca.vec(x)[small.tolist()].T  # noqa: E731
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


def _psi_numpy(z: np.ndarray):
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


def _cdm(x) -> Cx:
    x = np.asarray(x)
    if x.ndim == 1:
        x = x.reshape(-1, 1)
    if np.iscomplexobj(x) and np.any(x.imag != 0):
        return Cx(ca.DM(np.ascontiguousarray(x.real)), ca.DM(np.ascontiguousarray(x.imag)))
    return Cx(ca.DM(np.ascontiguousarray(np.real(x)).astype(float)))


def _csp(mat) -> Cx:
    """A scipy sparse matrix as Cx of sparse DM (DM.triplet sorts the entries)."""
    mat = mat.tocoo()
    n, m = mat.shape
    part = lambda v: ca.DM.triplet(mat.row.tolist(), mat.col.tolist(), ca.DM(v), n, m)
    data = np.asarray(mat.data)
    if np.iscomplexobj(data) and np.any(data.imag != 0):
        return Cx(part(data.real), part(data.imag))
    return Cx(part(np.real(data)))


def _colsum(x: Cx) -> Cx:
    return Cx(ca.sum1(x.re), None if x.im is None else ca.sum1(x.im))


def _csp_dm(mat) -> Cx:
    import scipy.sparse as sps

    return _csp(sps.coo_matrix(mat))


@lru_cache(maxsize=None)
def _convolution_function(K: int) -> ca.Function:
    """c[k] = sum_{d<k} a[d] v[k-d] + b[d] v[k-d-1]: the product integration of p_n against
    a piecewise-linear vartheta on every node at once (one mode; real parts)."""
    a, b, v = ca.SX.sym("a", K), ca.SX.sym("b", K), ca.SX.sym("v", K + 1)
    rows = [ca.SX(0)]
    for k in range(1, K + 1):
        rows.append(sum(a[d] * v[k - d] + b[d] * v[k - d - 1] for d in range(k)))
    return ca.Function("convolve", [a, b, v], [ca.vertcat(*rows)])


def _convolve(K: int, N: int, A: Cx, B: Cx, v: Cx) -> Cx:
    """Per-mode convolution (columns are modes), complex via four (or two) real ones."""
    fn = _convolution_function(K).map(N)
    out_re = fn(A.re, B.re, v.re)
    out_im = fn(A.re, B.re, v.im) if v.im is not None else None
    if A.im is not None:
        out_re = out_re - fn(A.im, B.im, v.im) if v.im is not None else out_re
        extra = fn(A.im, B.im, v.re)
        out_im = extra if out_im is None else out_im + extra
    return Cx(out_re, out_im)


def _add_column0(X: Cx, col: Cx) -> Cx:
    n, k = X.re.shape
    pad = lambda c: ca.horzcat(c, ca.DM.zeros(n, k - 1))
    return X + Cx(pad(col.re), None if col.im is None else pad(col.im))


# ---------------------------------------------------------------------- Controller


@dataclass(frozen=True)
class StepOutput:
    """One controller step, numpy: U at the leaders, Phi modes, tau, next Dh per field."""

    U: dict
    Phi: dict
    tau: dict
    dhat_next: dict


class Controller:
    """The delay-adaptive controller for both fields of a design.

    kernels: "network" (network-exact, the default for the agent network) or "continuum".
    """

    def __init__(self, design: Design, kernels: str = "network"):
        if kernels not in KERNEL_FAMILIES:
            raise ValueError(f"kernels must be one of {KERNEL_FAMILIES}, got {kernels!r}")
        self.design = design
        self.family = kernels
        g = design.grid
        self.K = g.actuator_nodes - 1
        self.laws = {
            fs.name: FieldLaw(fs, g.M, g.N, self.K, kernels, design.delay.lower, g.tolerance) for fs in design.fields
        }

    @property
    def shape(self) -> tuple[int, int]:
        return (self.design.grid.M, self.design.grid.N)

    # ---------------------------------------------------------------- symbolic inputs
    def _inputs(self):
        M, N, K = self.design.grid.M, self.design.grid.N, self.K
        x, y, z = (ca.MX.sym(n, M, N) for n in ("x", "y", "z"))
        th_u_re, th_u_im, th_z_re, th_z_im = (ca.MX.sym(n, K, N) for n in ("vt_u_re", "vt_u_im", "vt_z_re", "vt_z_im"))
        dhat = ca.MX.sym("dhat", 2)
        ts = ca.MX.sym("Ts")
        return x, y, z, th_u_re, th_u_im, th_z_re, th_z_im, dhat, ts

    def _positions(self, x, y, z) -> dict:
        return {"u": Cx(x, y), "z": Cx(z)}

    def _field_outputs(self, name: str, u: Cx, th: Cx, dhat, update: bool) -> dict:
        law = self.laws[name]
        N = self.design.grid.N
        arrays = law.kernel_arrays(dhat)
        phi = law.phi(u)
        if law.Nm < N:  # a real field reads modes n = 0..N/2 of its actuator state
            cols = law.used_modes.tolist()
            th = Cx(th.re[:, cols], th.im[:, cols])
        Phi = law.control_law(arrays, dhat, phi, th)
        Phi_all = law.full_spectrum(Phi)
        U = (Phi_all @ _cdm(_idft_matrix(N).T)) * (1.0 / complex(law.weights[-1]))
        out = {"Phi": Phi_all, "U": U}
        if update:
            full = Cx(ca.vertcat(th.re, Phi.re), ca.vertcat(th.im, Phi.im))
            phi_ln = law.modal_phi(phi)
            h = law.transformation(arrays, dhat, phi_ln, full)
            p1 = law.p1(arrays, phi_ln, full[0, :])
            out.update(h=h, P1=p1, tau=law.tau(h, p1))
        return out

    @cached_property
    def step_function(self) -> ca.Function:
        """controller_step(x, y, z, vt_u_re, vt_u_im, vt_z_re, vt_z_im, dhat[2], Ts)
        -> (U_u_re, U_u_im, U_z, Phi_u_re, Phi_u_im, Phi_z_re, Phi_z_im, tau[2], dhat_next[2])."""
        x, y, z, a, b, c, d, dhat, ts = self._inputs()
        pos = self._positions(x, y, z)
        ou = self._field_outputs("u", pos["u"], Cx(a, b), dhat[0], True)
        oz = self._field_outputs("z", pos["z"], Cx(c, d), dhat[1], True)
        tau = ca.vertcat(ou["tau"], oz["tau"])
        dl = self.design.delay
        rho = self.design.adaptation.rho
        if self.design.adaptation.estimate == "shared":
            drive = ca.vertcat(tau[0] + tau[1], tau[0] + tau[1])
        else:
            drive = tau
        nxt = []
        for i in range(2):
            step = rho * projection(dhat[i], drive[i], dl.lower, dl.upper) * ts
            nxt.append(ca.fmin(ca.fmax(dhat[i] + step, dl.lower), dl.upper))
        Uu, Uz, Pu, Pz = ou["U"], oz["U"], ou["Phi"], oz["Phi"]
        return ca.Function(
            "controller_step",
            [x, y, z, a, b, c, d, dhat, ts],
            [*Uu.parts(), Uz.parts()[0], *Pu.parts(), *Pz.parts(), tau, ca.vertcat(*nxt)],
            ["x", "y", "z", "vt_u_re", "vt_u_im", "vt_z_re", "vt_z_im", "dhat", "Ts"],
            ["U_u_re", "U_u_im", "U_z", "Phi_u_re", "Phi_u_im", "Phi_z_re", "Phi_z_im", "tau", "dhat_next"],
        )

    @cached_property
    def kernel_function(self) -> ca.Function:
        """kernels(dhat[2]) -> every Dh-dependent array of one step, both fields (benchmarks)."""
        dhat = ca.MX.sym("dhat", 2)
        outs, names = [], []
        for i, name in enumerate(("u", "z")):
            arrays = self.laws[name].kernel_arrays(dhat[i])
            for key in ("E", "A", "B", "G1"):
                outs += arrays[key].parts()
                names += [f"{key}_{name}_re", f"{key}_{name}_im"]
            outs.append(arrays["F"])
            names.append(f"F_{name}")
        return ca.Function("kernels", [dhat], outs, ["dhat"], names)

    @cached_property
    def law_function(self) -> ca.Function:
        """control_law(x, y, z, vt_u_re, vt_u_im, vt_z_re, vt_z_im, dhat[2]) -> U and Phi only."""
        x, y, z, a, b, c, d, dhat, _ = self._inputs()
        pos = self._positions(x, y, z)
        ou = self._field_outputs("u", pos["u"], Cx(a, b), dhat[0], False)
        oz = self._field_outputs("z", pos["z"], Cx(c, d), dhat[1], False)
        return ca.Function(
            "control_law",
            [x, y, z, a, b, c, d, dhat],
            [*ou["U"].parts(), oz["U"].parts()[0], *ou["Phi"].parts(), *oz["Phi"].parts()],
            ["x", "y", "z", "vt_u_re", "vt_u_im", "vt_z_re", "vt_z_im", "dhat"],
            ["U_u_re", "U_u_im", "U_z", "Phi_u_re", "Phi_u_im", "Phi_z_re", "Phi_z_im"],
        )

    def field_function(self, name: str) -> ca.Function:
        """Per-field diagnostics: (pos_re, pos_im, vt_re, vt_im, dhat) -> Phi, h, P1 (form A), P1 (form B), tau."""
        cache = self.__dict__.setdefault("_field_fns", {})
        if name in cache:
            return cache[name]
        law = self.laws[name]
        M, N, K = self.design.grid.M, self.design.grid.N, self.K
        pr, pi = ca.MX.sym("pos_re", M, N), ca.MX.sym("pos_im", M, N)
        tr, ti = ca.MX.sym("vt_re", K, N), ca.MX.sym("vt_im", K, N)
        dhat = ca.MX.sym("dhat")
        u = Cx(pr, None if law.real_field else pi)  # a real field ignores pos_im
        out = self._field_outputs(name, u, Cx(tr, ti), dhat, True)
        arrays = law.kernel_arrays(dhat)
        rate_ln = law.modal_phi(law.network_rate(u))
        p1b = law.p1(arrays, law.modal_phi(law.phi(u)), None, phidot_ln=rate_ln)
        full = law.full_spectrum
        fn = ca.Function(
            f"field_{name}",
            [pr, pi, tr, ti, dhat],
            [*out["Phi"].parts(), *full(out["h"]).parts(), *full(out["P1"]).parts(), *full(p1b).parts(), out["tau"]],
            ["pos_re", "pos_im", "vt_re", "vt_im", "dhat"],
            ["Phi_re", "Phi_im", "h_re", "h_im", "P1_re", "P1_im", "P1B_re", "P1B_im", "tau"],
        )
        cache[name] = fn
        return fn

    # ---------------------------------------------------------------- numpy wrappers
    def evaluate_field(self, name: str, positions, vartheta_modes, dhat: float) -> dict:
        """Numpy diagnostics for one field: Phi (N), h and P1 (K+1 x N, both forms), tau."""
        positions = np.asarray(positions, dtype=complex)
        th = np.asarray(vartheta_modes, dtype=complex)
        res = self.field_function(name)(positions.real, positions.imag, th.real, th.imag, float(dhat))
        res = [np.asarray(r) for r in res]
        out = {
            "Phi": (res[0] + 1j * res[1]).ravel(),
            "h": res[2] + 1j * res[3],
            "P1": res[4] + 1j * res[5],
            "P1_form_b": res[6] + 1j * res[7],
            "tau": float(res[8].item()),
        }
        _check_finite(out)
        return out

    def step(self, x, y, z, vartheta_u, vartheta_z, dhat, sample_time: float) -> StepOutput:
        """One controller step from numpy arrays; vartheta_* are K x N angular modes."""
        vu = np.asarray(vartheta_u, dtype=complex)
        vz = np.asarray(vartheta_z, dtype=complex)
        dh = np.broadcast_to(np.asarray(dhat, dtype=float), (2,))
        r = [np.asarray(v) for v in self.step_function(x, y, z, vu.real, vu.imag, vz.real, vz.imag, dh, sample_time)]
        out = StepOutput(
            U={"u": (r[0] + 1j * r[1]).ravel(), "z": r[2].ravel()},
            Phi={"u": (r[3] + 1j * r[4]).ravel(), "z": (r[5] + 1j * r[6]).ravel()},
            tau={"u": float(r[7].ravel()[0]), "z": float(r[7].ravel()[1])},
            dhat_next={"u": float(r[8].ravel()[0]), "z": float(r[8].ravel()[1])},
        )
        _check_finite({"U": out.U, "tau": out.tau, "dhat": out.dhat_next})
        return out

    @staticmethod
    def actuator_modes(values_at_leaders) -> np.ndarray:
        """Measured vartheta(tau_k, theta_j) (K x N) -> angular modes (K x N)."""
        return to_angular_modes(np.asarray(values_at_leaders), axis=-1)

    @property
    def theta(self) -> np.ndarray:
        return theta_grid(self.design.grid.N)


def _check_finite(values: dict) -> None:
    for k, v in values.items():
        arr = np.asarray(list(v.values()) if isinstance(v, dict) else v, dtype=complex)
        if not np.all(np.isfinite(arr)):
            raise NumericalOverflow(f"controller output {k} is not finite (kernels beyond double precision?)")
