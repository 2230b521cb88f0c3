"""One field's control law, transformation, P1 and update-law integrand on the agent network
(equ-controller), (equ-transformation2), SPEC section 6, (equ-tau): one implementation for u and
z (docs/controller.md).  `controller.Controller` assembles the two fields into CasADi Functions."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from . import fieldlaw_c
from .ckarrays import ArraysLayout
from .ckernel import Reductions
from .cx import Cx
from .design import FieldSpec
from .formation import network_formation
from .fourier import angular_dft, angular_dft_columns, half_spectrum
from .kernels import Kernels, KernelSeries, NetworkKernels
from .network import Chain, angular_modes
from .operators import (
    add_to_first_column,
    const,
    convolve,
    dense_as_sparse,
    flush_tiny,
    mass_matrix,
    outer,
    powers,
    psi_matrix,
    psi_numpy,
    rowsum,
    sine_factors,
    sparse_const,
    tile,
)

__all__ = ["FieldLaw", "KERNEL_FAMILIES", "history_weights"]

KERNEL_FAMILIES = ("network", "continuum")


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
        _, keep_re, keep_im = half_spectrum(self.N)
        keep = lambda k: dense_as_sparse(k).re
        return Cx(ca.mtimes(X.re, keep(keep_re)), None if X.im is None else ca.mtimes(X.im, keep(keep_im)))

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
    def _classes(self) -> tuple[list[int], np.ndarray]:
        """(the first mode of each distinct mu, the class of each mode)."""
        _, first, index = np.unique(np.round(self.mu, 12), return_index=True, return_inverse=True)
        return [int(n) for n in first], index

    @property
    def angular_classes(self) -> tuple[np.ndarray, np.ndarray]:
        """(distinct mu values, index of each mode's value): mu_n = mu_{-n}, so every Dh-dependent
        array is computed once per |n| and copied."""
        first, index = self._classes
        return self.mu[first], index

    @property
    def class_modes(self) -> list[int]:
        """The first mode of each distinct mu (the row a class's arrays are computed for)."""
        return self._classes[0]

    @cached_property
    def small_pairs(self) -> np.ndarray:
        """Flat (column-major) indices of the (|n|, l) pairs whose z = Dh Delta (sigma_l - mu) can be
        small (|z| < 1/2 for some Dh >= D_lo): only they need the Taylor branch of psi0, psi1."""
        mu_u, _ = self.angular_classes
        gap = np.abs(self.series.sigma[None, :] - mu_u[:, None]) * self.lower / self.K
        return np.flatnonzero((gap < 0.5).ravel(order="F"))

    # ------------------------------------------------------------------ CasADi graph
    def kernel_arrays(self, dhat, c_loops: bool = False) -> dict:
        """Everything that depends on Dh, as Cx of MX: E (I x K+1), F (N x K+1), A, B (N x K), G1 (m).

        exp(Dh sigma_l s_k) and exp(-Dh mu s_k) are powers of their first column (one exponential
        per mode, relative error below K eps); entries below tol for every Dh >= D_lo are dropped
        (`mode_mask`); psi0, psi1 are evaluated per distinct mu with e^z from those exponentials.
        c_loops: for real kernels, the same arrays from two C loops (`fieldlaw_c.kernel_arrays`,
        code generation only, bit for bit these), which also form the gains W and cg (key
        "gains", read by `gains`) and the sum AB = A + [0 | B] of the convolution
        (`operators.convolve`).
        """
        if c_loops and self.arrays_layout is not None:
            return fieldlaw_c.kernel_arrays(self, dhat)
        ser, K = self.series, self.K
        d = 1.0 / K
        _, index = self.angular_classes
        e_sig, e_mu = self.exponentials(dhat)
        E_full = powers(e_sig, K)  # I x (K+1)
        mask = ca.sparsify(ca.DM(self.mode_mask))
        E = flush_tiny(E_full.map(lambda x: x * mask))  # terms below tol at every Dh >= D_lo dropped
        Fu = flush_tiny(powers(Cx(e_mu), K)).re  # U x (K+1)
        rate, coef = self.rate_and_coef()
        Z = rate * (dhat * d)  # U x I
        eZ = flush_tiny(outer(Cx(e_mu), e_sig.T()))  # e^Z, separable
        p0, p1 = psi_matrix(Z, eZ, self.small_pairs)
        EK = E[:, :K]
        Au = ((p0 * coef) @ EK) * Cx(Fu[:, :K])
        Bu = ((p1 * coef) @ EK) * Cx(Fu[:, :K])
        t1, t2 = self.singular_tails
        if np.any(t1 != 0):
            t1u, t2u = t1[self.class_modes], t2[self.class_modes]
            Au = add_to_first_column(Au, const(t1u) * (1.0 / dhat) - const(t2u) * (1.0 / (dhat * dhat * d)))
            Bu = add_to_first_column(Bu, const(t2u) * (1.0 / (dhat * dhat * d)))
        rows = index.tolist()  # mode n reads its class's row
        A, B, F = Au[rows, :], Bu[rows, :], Fu[rows, :]
        G1 = const(self.projector.T) @ (const(ser.gain) * E[:, K])  # m: gamma_0(1, tau_q) h
        return {"E": E, "F": F, "A": A, "B": B, "G1": G1}

    @property
    def _sigma(self) -> Cx:
        """sigma_l as a Cx of DM (I x 1; no imaginary part for real kernels)."""
        sig = self.series.sigma
        return Cx(ca.DM(np.real(sig)), ca.DM(np.imag(sig)) if self.complex_kernels else None)

    def exponentials(self, dhat) -> tuple[Cx, ca.MX]:
        """(exp(Dh Delta sigma_l), I x 1, and exp(-Dh Delta mu_u) of the classes, U x 1)."""
        d = 1.0 / self.K
        mu_u, _ = self.angular_classes
        return (self._sigma * (dhat * d)).exp(), ca.exp(-dhat * d * ca.DM(mu_u))

    def rate_and_coef(self) -> tuple[Cx, Cx]:
        """(sigma_l - mu_u, U x I, and c_l Delta tiled to U x I) as the constants of `kernel_arrays`."""
        ser = self.series
        mu_u, _ = self.angular_classes
        U, I = len(mu_u), len(ser.sigma)
        rate = Cx(ca.DM.ones(U, 1)) @ self._sigma.T() - Cx(ca.DM(mu_u) @ ca.DM.ones(1, I))
        return rate, Cx(ca.DM.ones(U, 1)) @ const(ser.input_gain * ser.gain * (1.0 / self.K)).T()

    @cached_property
    def arrays_layout(self) -> ArraysLayout | None:
        """The constants of the `ckarrays` loops (`fieldlaw_c.arrays_layout`), or None where they do
        not apply (complex kernels, complex coefficients or tails: the graph computes those arrays)."""
        return fieldlaw_c.arrays_layout(self)

    def kernel_arrays_numpy(self, dhat: float) -> dict:
        """The same arrays as `kernel_arrays`, in plain numpy (an independent second path)."""
        ser, K = self.series, self.K
        d = 1.0 / K
        s = np.arange(K + 1) * d
        E = np.exp(dhat * np.outer(ser.sigma, s))
        F = np.exp(-dhat * np.outer(self.mu, s))
        Z = dhat * d * (ser.sigma[None, :] - self.mu[:, None])
        p0, p1 = psi_numpy(Z)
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
        w = const(self.weights[1:-1])
        e = u[1:-1, :] - const(self.formation[1:-1, :])
        return e * (w @ Cx(ca.DM.ones(1, self.N)))

    def control_law(self, arrays: dict, dhat, phi: Cx, theta_hat: Cx) -> Cx:
        """Phi_n (1 x N) solving the implicit law (equ-controller) directly from phi and the arrays
        A, B, F, G1; theta_hat is K x N (k < K).  The controller evaluates the law through `gains`
        instead; this direct form is the second evaluation the tests compare it with."""
        K = self.K
        A, B, F = arrays["A"], arrays["B"], arrays["F"]
        g = arrays["G1"].T() @ phi  # 1 x N, physical
        gamma_term = angular_dft(g, self.used_modes) * Cx(F[:, K].T)
        rev = theta_hat[list(range(K - 1, -1, -1)), :].T()  # N x K, column j = vartheta(tau_{K-1-j})
        known = rowsum(A[:, 1:] * rev[:, : K - 1]) + rowsum(B * rev)
        return (gamma_term + known.T() * dhat) / (1.0 - A[:, 0].T() * dhat)

    @cached_property
    def projector_factors(self):
        """S^T as two sparse factors (operators.sine_factors), or S^T dense if S lacks the symmetry."""
        f = sine_factors(self.projector)
        return f if f is not None else (ca.DM(self.projector.T),)

    def fixed_gains(self, arrays: dict, dhat: float) -> dict:
        """The gains of `gains` as numbers (numpy): Phi_n = cg_n DFT_n(G1w^T (u - ubar))
        + sum_k W[k, n] vartheta_n(tau_k), the implicit law (equ-controller) solved once; the
        independent reference the tests hold `gains` to (with `kernel_arrays_numpy` and the
        loop of `history_weights`).  arrays: the kernel arrays at dhat (numpy, complex)."""
        K = self.K
        A, B, F, G1 = (np.asarray(arrays[k], dtype=complex) for k in ("A", "B", "F", "G1"))
        den = 1.0 - A[:, 0] * dhat
        W = (dhat * history_weights(A, B)[:, :K] / den[:, None]).T
        G1w = np.zeros(self.M, dtype=complex)  # zero on the leader rings: u enters uncut (no copy)
        G1w[1:-1] = G1.ravel() * self.weights[1:-1]
        gains = {"G1w": G1w, "cg": F[:, K] / den, "W": W}
        return {k: flush_tiny(np.asarray(v, dtype=complex)) for k, v in gains.items()}

    def gains(self, arrays: dict, dhat) -> dict:
        """`fixed_gains` as CasADi expressions of Dh (arrays: `kernel_arrays(dhat)`): G1w (M x 1,
        zero on the leader rings), cg (Nm x 1) and W (K x Nm), each Cx (a part that is zero for
        every Dh, as Im of real kernels, is None), flushed below `operators.TINY`.  The control law
        at Dh is `control_law_fixed` with these gains: computing them is the whole Dh-dependent
        part of the law (`Controller.gain_function`)."""
        K = self.K
        A, B, G1 = arrays["A"], arrays["B"], arrays["G1"]
        w = const(self.weights[1:-1])
        g1w = flush_tiny((G1 * w).map(lambda x: ca.vertcat(0, x, 0)))
        if "gains" in arrays:  # W and cg formed with the arrays (kernel_arrays with c_loops)
            return {"G1w": g1w, **arrays["gains"]}
        F = Cx(arrays["F"])
        den = 1.0 - A[:, 0] * dhat  # Nm x 1
        scale = tile(dhat / den, 1, K)  # Nm x K
        # history_weights: vartheta(tau_0) meets B at lag K-1; vartheta(tau_k), k >= 1, B at lag
        # K-1-k and A at lag K-k
        lagged = lambda X, lags: X[:, lags]
        rest = lagged(B, list(range(K - 2, -1, -1))) + lagged(A, list(range(K - 1, 0, -1)))
        first = lagged(B, [K - 1])
        hist = _hcat(first, rest)
        out = {"cg": F[:, K] / den, "W": (hist * scale).T()}
        return {"G1w": g1w, **{k: flush_tiny(v) for k, v in out.items()}}

    def control_law_fixed(self, gains: dict, u: Cx, theta_hat: Cx, reductions=Reductions) -> Cx:
        """Phi_n (1 x Nm) from the gains of `gains` (Cx: constants for a known delay, or symbols
        passed in at run time): the same law as `control_law`, with every Dh-dependent array
        computed beforehand (no exponentials, no kernel products).  theta_hat is K x N (all
        modes; a real field reads its leading Nm columns)."""
        return self.fixed_modes(gains, *self.fixed_reductions(gains, u, theta_hat, reductions))

    def fixed_reductions(self, gains: dict, u: Cx, theta_hat: Cx, reductions=Reductions) -> tuple[Cx, Cx]:
        """The gain law's two reductions: the ring sum G1w^T (u - ubar) (1 x N, physical; ubar
        subtracted first, as in `phi`: near the formation, G1w^T u - G1w^T ubar would cancel in all
        digits of kernels up to exp(80)) and the history sum sum_k W[k, n] vartheta_n(tau_k)
        (1 x Nm); reductions: `ckernel.Reductions` (plain CasADi) or `ckernel.CReductions` (C
        loops, code generation).  Symbolic gains are summed over the interior rings (G1w is zero
        on the leader rings by construction); constant ones over their nonzero rows."""
        assert np.array_equal(self.used_modes, np.arange(self.Nm))  # a prefix of the columns
        w = gains["G1w"]
        symbolic = any(isinstance(p, ca.MX) and not p.is_constant() for p in (w.re, w.im))
        rows = (1, self.M - 1) if symbolic else None
        g = reductions.column_dots(w, u, const(self.formation), rows)
        return g, reductions.weighted_column_sums(gains["W"], theta_hat)

    def fixed_modes(self, gains: dict, g: Cx, history: Cx) -> Cx:
        """Phi_n = cg_n DFT_n(g) + history_n (1 x Nm), from `fixed_reductions`."""
        return angular_dft(g, self.used_modes) * gains["cg"].T() + history

    def modal_phi(self, phi: Cx) -> Cx:
        """phi_{n, l} (Nm x I, modes as rows): sine coefficients of each angular mode, the rings'
        FFTs (Nm x (M - 2), the straight-line FFT of each ring mapped over the rings) times the
        factors of S^T (`projector_factors`: data on the left, sparse constants on the right)."""
        # dense, so that a real field's zero Im of modes 0, N/2 does not send the products below
        # to the general kernel
        out = angular_dft_columns(phi.T(), self.used_modes).map(ca.densify)
        for factor in self.projector_factors:
            out = out.map(lambda x, f=factor: ca.mtimes(x, f))
        return out

    def modal_positions(self, u: Cx, c_loops: bool = False) -> Cx:
        """`modal_phi` of `phi(u)` from the positions u (M x N).  c_loops (code generation only, bit
        for bit the plain graph): phi, the rings' FFTs and the sine projector as vectorised C
        loops (`fieldlaw_c.modal_positions`)."""
        return fieldlaw_c.modal_positions(self, u) if c_loops else self.modal_phi(self.phi(u))

    def _e_gain(self, arrays: dict) -> tuple[Cx, Cx]:
        """E scaled by the series gain, and by gain * sigma: I x (K+1), masked."""
        ser = self.series
        ones = Cx(ca.DM.ones(1, self.K + 1))
        E = arrays["E"]
        return E * (const(ser.gain) @ ones), E * (const(ser.gain * ser.sigma) @ ones)

    def predicted_pairs(self, arrays: dict, phi_ln: Cx) -> Cx:
        """The two terms of `predicted` interleaved, Nm x 2(K+1) (column 2k the first, 2k + 1 the
        second), as one product of phi_ln (modes as rows) with the columns of E g and E g sigma
        interleaved: adjacent columns of one pattern, which the generated C takes in one pass
        (`cproducts.product_c`), and which the update law's C loop reads in place."""
        Eg, Egs = self._e_gain(arrays)
        k1 = self.K + 1
        order = [c for k in range(k1) for c in (k, k1 + k)]
        return phi_ln @ _hcat(Eg, Egs).map(lambda x: x[:, order])

    def predicted(self, arrays: dict, phi_ln: Cx) -> tuple[Cx, Cx]:
        """(int gamma_n(s_k, tau) phi_n dtau, the same with gamma's s-derivative kernel): Nm x (K+1)
        each (`predicted_pairs`, split)."""
        both = self.predicted_pairs(arrays, phi_ln)
        return both[:, 0::2], both[:, 1::2]

    def transformation(self, arrays: dict, dhat, phi_ln: Cx, theta_rows: Cx, predicted=None) -> Cx:
        """h_n(tau_k), Nm x (K+1) (modes as rows) (equ-transformation2), from theta_rows
        (vartheta_n(tau_k), Nm x (K+1), column K = Phi); predicted: `predicted(arrays, phi_ln)` if
        already formed (shared with `p1`)."""
        conv = convolve(arrays["A"], arrays["B"], theta_rows, Reductions.convolve_rows)
        pred = (predicted if predicted is not None else self.predicted(arrays, phi_ln))[0] * Cx(arrays["F"])
        return theta_rows - conv * dhat - pred

    def p1(self, arrays: dict, phi_ln: Cx, theta0: Cx, phidot_ln: Cx | None = None, predicted=None) -> Cx:
        """P1_n(tau_k), Nm x (K+1) (modes as rows); theta0: vartheta_n(0), Nm x 1.  Form A (plant
        variables, SPEC section 6) unless
        phidot_ln is given, then form B: int gamma_n(s, tau) d_t phi_n dtau with d_t phi from the
        network.  Form A: sum_l g_l E_l(k) ((sigma_l - mu_n) phi_nl + b_l vartheta_n(0)) F_n(k)."""
        F = Cx(arrays["F"])
        if phidot_ln is not None:
            Eg, _ = self._e_gain(arrays)
            return (phidot_ln @ Eg) * F
        plain, weighted = predicted if predicted is not None else self.predicted(arrays, phi_ln)
        mu = const(self.mu) @ Cx(ca.DM.ones(1, self.K + 1))
        return (weighted - mu * plain + outer(theta0, self.input_row(arrays))) * F

    def input_row(self, arrays: dict) -> Cx:
        """1 x (K+1): sum_l b_l g_l E_l(k), the weight of vartheta_n(0) in P1 (form A)."""
        ser = self.series
        return const(ser.input_gain * ser.gain).T() @ arrays["E"]

    def tau(self, h: Cx, p1: Cx):
        """tau = -4 pi sum_n int (1+s) Re(conj h_n P1_n) ds (equ-tau, Parseval; a real field's
        modes +-n are counted through their multiplicity); h and p1 are Nm x (K+1) (modes as
        rows).  Each mode's sum runs over the nodes left to right (`cupdate.update_tail_c`
        repeats this order)."""
        Mm = ca.sparsify(ca.DM(mass_matrix(self.K)))  # symmetric: (M P1_n)^T = P1^T M
        per_mode = _row_sums(h.re * ca.mtimes(p1.re, Mm))
        if h.im is not None and p1.im is not None:
            per_mode += _row_sums(h.im * ca.mtimes(p1.im, Mm))
        return self.tau_of_modes(per_mode)

    def tau_of_modes(self, per_mode):
        """-4 pi sum_n multiplicity_n per_mode_n (equ-tau over all N modes)."""
        return -4.0 * np.pi * ca.mtimes(per_mode.T, ca.DM(self.multiplicity))

    def network_rate(self, u: Cx) -> Cx:
        """d_t phi on the interior rings from the network's central differences (equ-disu)."""
        A, B0, B1 = self.chain.operator(self.N)
        m = self.M - 2
        vec = lambda x: ca.reshape(x.T, m * self.N, 1)
        ui = u[1:-1, :].map(vec)
        u0 = u[0, :].map(lambda x: x.T)
        u1 = u[self.M - 1, :].map(lambda x: x.T)
        rate = sparse_const(A) @ ui + sparse_const(B0) @ u0 + sparse_const(B1) @ u1
        rate = rate.map(lambda x: ca.reshape(x, self.N, m).T)
        w = const(self.weights[1:-1])
        return rate * (w @ Cx(ca.DM.ones(1, self.N)))


def history_weights(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """The product-integration weight of vartheta_n(tau_k) in int_0^1 p_n(1, tau) vartheta_n dtau,
    Nm x (K+1), from the arrays A, B of `kernel_arrays` (numpy): vartheta(tau_k) meets A at lag
    K - k (k >= 1) and B at lag K - 1 - k (`control_law`); column K, vartheta(1) = Phi, is A at 0."""
    K = A.shape[1]
    W = np.zeros((A.shape[0], K + 1), dtype=complex)
    for k in range(K):
        W[:, k] = B[:, K - 1 - k] + (A[:, K - k] if k >= 1 else 0.0)
    W[:, K] = A[:, 0]
    return W


def _row_sums(x: ca.MX) -> ca.MX:
    """sum_j x_ij (R x 1), the columns added left to right (one running sum per row)."""
    acc = x[:, 0]
    for j in range(1, x.shape[1]):
        acc = acc + x[:, j]
    return acc


# ---------------------------------------------------------------------- Cx helpers


def _hcat(X: Cx, Y: Cx) -> Cx:
    """[X, Y] for two Cx of as many rows, each with a real part: an imaginary part that is None in
    one of them is zero there, and stays None when it is None in both."""
    im = None
    if X.im is not None or Y.im is not None:
        part = lambda Z: ca.DM.zeros(*Z.re.shape) if Z.im is None else Z.im
        im = ca.horzcat(part(X), part(Y))
    return Cx(ca.horzcat(X.re, Y.re), im)
