"""The Lyapunov functional V1 (equ-6-V-adp) in plain numpy, from what the controller measures
(positions of every agent, vartheta at the K nodes, Dh): the second, independent evaluation of
`toolkit.control.functional` (the step's), and the linear maps the rate bound and Psi1 need
(`toolkit.proof.ratebound`, `toolkit.proof.psi1`).  docs/adaptation.md.

Independent of the step's graph in every piece it can be: the kernel arrays of
`kernel_arrays_numpy`, the law solved per mode, h by an FFT convolution, P1 in form B (the
network's own rate of phi), d_t w = T d_t phi (the step uses the target network's stencil),
h_t(0) = d_t w(1) (the step: K (vartheta_1 - vartheta_0)/Dh - P1(0)), and the ring norms by the
discrete sine transform (Parseval; the step sums in physical space).  Per angular mode n, every
piece is 2 pi mult_n times the column value `column_pieces` returns.
"""

from __future__ import annotations

import numpy as np

from ..control.arrays import kernel_arrays_numpy
from ..control.controller import Controller
from ..control.field import FieldLaw
from ..control.functional import NormalizerWeights, combine, h_weights, network_transformation
from ..control.operators import mass_matrix
from ..model.design import Design
from ..model.network import to_angular_modes

__all__ = ["FieldFunctional", "NetworkFunctional"]

TWO_PI = 2.0 * np.pi


class FieldFunctional:
    """V1's pieces for one field (`FieldLaw`), as numpy functions of the measured state.

    Parameters
    ----------
    law : FieldLaw
        The field's law (`Controller.laws`).
    """

    def __init__(self, law: FieldLaw):
        self.law = law
        self.M, self.N, self.K = law.M, law.N, law.K
        m = self.M - 2
        T = network_transformation(law)
        self.T_int, self.T_last = T[:m], T[m]
        self.h = 1.0 / (self.M - 1)
        self.r = np.asarray(law.weights)
        self.S = np.asarray(law.projector)  # phi_l = S phi (trapezoid rule on the rings)
        self.lam_s = (2.0 - 2.0 * np.cos(np.arange(1, m + 1) * np.pi * self.h)) / self.h**2
        self.mu = np.asarray(law.mu, float)
        self.mult = np.asarray(law.multiplicity, float)
        self.sq = np.arange(1, m + 1) * self.h
        self.gain = np.asarray(law.series.gain, complex)
        self.M1 = mass_matrix(self.K)
        self.M0 = mass_matrix(self.K, weighted=False)
        self.cell_w, self.node_w = h_weights(self.K)
        self._arrays: dict = {}

    def arrays(self, dhat: float) -> dict:
        """The kernel arrays at Dh (`kernel_arrays_numpy`) with the FFT of the convolution kernel."""
        key = float(dhat)
        if key not in self._arrays:
            if len(self._arrays) > 8:
                self._arrays.clear()
            a = kernel_arrays_numpy(self.law, key)
            A, B = np.asarray(a["A"], complex), np.asarray(a["B"], complex)
            K, L = self.K, 2 * (self.K + 1)
            ker = np.zeros((A.shape[0], L), complex)
            ker[:, :K] += A
            ker[:, 1 : K + 1] += B
            self._arrays[key] = {"A": A, "kerf": np.fft.fft(ker, axis=1).T, "L": L,
                                 "EgT": (self.gain[:, None] * np.asarray(a["E"], complex)).T.copy(),
                                 "F": np.asarray(a["F"], complex)}
        return self._arrays[key]

    def _conv(self, ar: dict, th: np.ndarray, cols) -> np.ndarray:
        """c[k] = sum_{d<k} A[d] th[k-d] + B[d] th[k-d-1] (k >= 1), c[0] = 0, per column (FFT)."""
        K = self.K
        full = np.fft.ifft(np.fft.fft(th, n=ar["L"], axis=0) * ar["kerf"][:, cols], axis=0)[: K + 1]
        out = full.copy()
        out[1:K] -= ar["A"][cols].T[1:K] * th[0][None, :]  # the law's sum has no A[k] th[0] term
        out[0] = 0.0
        return out

    def modal_inputs(self, positions, vt_modes) -> tuple:
        """(follower errors (M-2) x Nm, the leader ring's error (Nm), vartheta K x Nm) in angular
        modes from positions (M x N, physical) and vartheta (K x N, angular modes)."""
        e = to_angular_modes(np.asarray(positions, complex) - np.asarray(self.law.formation, complex), axis=1)
        used = self.law.used_modes
        return e[1:-1][:, used], e[-1][used], np.asarray(vt_modes, complex)[:, used]

    def linear(self, e_int, e1, vt, dhat: float, cols) -> dict:
        """Every linear quantity for columns with mode indices cols (into the used modes): phi, h
        ((K+1) x C), Phi, P1 (form B), w, d_t w, m, m_t, h(0), h_t(0), d_t phi, w(1)."""
        ar, cols = self.arrays(dhat), np.asarray(cols)
        K, r, ch = self.K, self.r, self.law.chain
        phi = r[1:-1, None] * e_int
        F = ar["F"][cols].T
        pred = (ar["EgT"] @ (self.S @ phi)) * F
        th = np.vstack([vt, np.zeros((1, vt.shape[1]), complex)])
        A0 = ar["A"][cols, 0]
        th[K] = (dhat * self._conv(ar, th, cols)[K] + pred[K]) / (1.0 - dhat * A0)  # h(1) = 0: the law
        h = th - dhat * self._conv(ar, th, cols) - pred
        mu = self.mu[cols]
        de = ((ch.lam - 2.0 / self.h**2) - mu)[None, :] * e_int  # the network's rate (equ-disu)
        de[:-1] += ch.a * e_int[1:]
        de[1:] += ch.b * e_int[:-1]
        de[-1] += ch.a * e1
        phidot = r[1:-1, None] * de
        phidot1 = K * (vt[1] - vt[0]) / dhat  # d_t vartheta(0) = d_s vartheta(0)/D, D -> Dh
        w, dw = self.T_int @ phi, self.T_int @ phidot
        ht0 = phidot1 + self.T_last @ phidot  # d_t w(1) = d_t h(0)
        return {"phi": phi, "phi1": vt[0], "phi1_measured": r[-1] * e1, "h": h, "Phi": th[K],
                "P1": (ar["EgT"] @ (self.S @ phidot)) * F, "w": w, "w1": vt[0] + self.T_last @ phi, "dw": dw,
                "h0": h[0], "ht0": ht0, "m": w - self.sq[:, None] * h[0][None, :],
                "mt": dw - self.sq[:, None] * ht0[None, :], "phidot": phidot, "mu": mu}

    def column_pieces(self, q: dict) -> dict:
        """Per column (mode) values of every piece (`L2_PIECES`, `H2_PIECES`) and of tau (form B),
        without the 2 pi mult_n: the ring norms by the sine transform (Parseval), h's by the
        mass matrix and the cellwise / second differences of `functional.h_weights`."""
        mu, lam = q["mu"], self.lam_s[:, None]
        out = {}
        for name in ("m", "mt"):
            a2 = 0.5 * np.abs(self.S @ q[name]) ** 2
            out[name] = a2.sum(0)
            out[f"{name}_s"] = (lam * a2).sum(0)
            out[f"{name}_th"] = mu * out[name]
            if name == "m":
                out["lap_m"] = (((lam + mu[None, :]) ** 2) * a2).sum(0)
        h = q["h"]
        n_h = np.real(np.sum(h.conj() * (self.M1 @ h), axis=0))
        n_hs = (self.cell_w[:, None] * np.abs(np.diff(h, axis=0)) ** 2).sum(0)
        d2 = (h[2:] - 2 * h[1:-1] + h[:-2]) * self.K**2
        out.update(h=n_h, h_s=n_hs, h_th=mu * n_h, h_sthth=mu**2 * n_hs,
                   lap_h=(self.node_w[:, None] * np.abs(d2 - mu[None, :] * h[1:-1]) ** 2).sum(0),
                   h_ssth=mu * (self.node_w[:, None] * np.abs(d2) ** 2).sum(0))
        out["h_plain"] = np.real(np.sum(h.conj() * (self.M0 @ h), axis=0))  # int |h|^2, no weight
        out["h1"] = np.abs(h[-1]) ** 2
        a0, at = np.abs(q["h0"]) ** 2, np.abs(q["ht0"]) ** 2
        out.update(h0=a0, h0_th=mu * a0, h0_thth=mu**2 * a0, ht0=at, ht0_th=mu * at)
        out["tau"] = -2.0 * np.real(np.sum(h.conj() * (self.M1 @ q["P1"]), axis=0))
        return out

    def totals(self, pieces: dict, cols) -> dict:
        """2 pi sum_n mult_n (...) of every piece: the field totals."""
        wt = TWO_PI * self.mult[np.asarray(cols)]
        return {k: float(np.sum(wt * v)) for k, v in pieces.items()}


class NetworkFunctional:
    """Both fields of a design: V (L2 or H2), its pieces and tau (form B), from measurements.

    Parameters
    ----------
    design : Design
        The design.
    weights : NormalizerWeights
        b1, b2 (`toolkit.proof.normalizer_weights`).
    kernels : {"network", "continuum"}
        The kernel family of h.
    """

    def __init__(self, design: Design, weights: NormalizerWeights, kernels: str = "network"):
        self.design, self.weights = design, weights
        self.fields = {name: FieldFunctional(law) for name, law in Controller(design, kernels).laws.items()}

    def evaluate(self, positions: dict, vt: dict, dhat) -> dict:
        """{field: {"totals": ..., "linear": ...}} with V_L2 and V_H2 in the totals.

        Parameters
        ----------
        positions : dict
            field -> (M, N) physical positions (leader rings included).
        vt : dict
            field -> (K, N) actuator state in angular modes.
        dhat : float or array_like
            The estimate (one, or one per field).

        Returns
        -------
        dict
            Per field the piece totals (with "V_L2", "V_H2", "tau") and the linear quantities.
        """
        dh = np.broadcast_to(np.asarray(dhat, float), (2,))
        res = {}
        for i, (name, ff) in enumerate(self.fields.items()):
            cols = np.arange(ff.law.Nm)
            q = ff.linear(*ff.modal_inputs(positions[name], vt[name]), float(dh[i]), cols)
            tot = ff.totals(ff.column_pieces(q), cols)
            for kind in ("L2", "H2"):
                tot[f"V_{kind}"] = combine(tot, float(dh[i]), self.weights, kind)
            res[name] = {"totals": tot, "linear": q}
        return res

