"""What the normalised update law bounds: |Dh'| <= rho C (docs/adaptation.md, the derivation).

With Y = b1 ||m_t||^2 + b2 Dh ||h_t(0)||^2 and V_tau = Dh ||h||_w^2 + Y (three terms of every V):
Cauchy-Schwarz in the weighted inner product, ||P1|| <= sqrt(L) ||d_t w|| (P1 = Gamma (I + L) d_t w,
L bounding that operator), d_t w = m_t + s h_t(0) with ||s||^2 <= 1/3, Cauchy-Schwarz in R^2 and
AM-GM give

    |tau| <= C(Dh) V_tau <= C(Dh) V,    C(Dh) = sqrt(2 L (1/b1 + 1/(3 b2 Dh)) / Dh),

so |Dh'| = rho |tau|/(1 + V/Dh) <= rho Dh C(Dh) (scaling "V/Dh") or <= rho C(Dh) ("V"), for every
sample of the sampled loop (the projection only zeroes the rate, the clip only shortens the step;
with a shared estimate |tau_u + tau_z| <= max(C_u, C_z) (V_u + V_z)).  L is the gains layer's L1
(`toolkit.proof.norms`, a bound of the continuum kernels; rigorous given its inequalities) or the
network's own operator norm L_net of d_t w -> P1 (`l1_net`, a maximum over a grid of Dh).  With Dh
frozen, tau and V are Hermitian forms of each angular mode's state (follower errors, vartheta at
the K nodes), so the exact constant is C_net(Dh) = max over fields and modes of the largest
|generalised eigenvalue| of (Q_tau, P_V) (`c_net`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import scipy.linalg as sla

from ..control.functional import H2_PIECES, L2_PIECES, NormalizerWeights
from ..model.design import Design
from .functional import FieldFunctional, NetworkFunctional
from .normalizer import normalizer_weights
from .norms import proof_constants

__all__ = ["RateBound", "c_analytic", "c_net", "l1_net", "mode_forms", "rate_bound"]


def c_analytic(L: float, b1: float, b2: float, dhat: float) -> float:
    """C(Dh) = sqrt(2 L (1/b1 + 1/(3 b2 Dh)) / Dh): |tau| <= C(Dh) V (module docstring).

    Parameters
    ----------
    L : float
        The bound of the operator d_t w -> P1 (L1 or L_net).
    b1, b2 : float
        The weights of V.
    dhat : float
        The estimate.

    Returns
    -------
    float
        C(Dh).
    """
    return math.sqrt(2.0 * L * (1.0 / b1 + 1.0 / (3.0 * b2 * dhat)) / dhat)


def l1_net(functional: NetworkFunctional, dhat: float) -> float:
    """L_net(Dh): max over the fields and angular classes of ||d_t w -> P1||^2, P1 in the L2 norm
    of the piecewise-linear actuator grid, d_t w in the rings' discrete L2 (h sum_q).

    Parameters
    ----------
    functional : NetworkFunctional
        The design's numpy functional.
    dhat : float
        The estimate.

    Returns
    -------
    float
        The squared operator norm (the network's version of L1's P1 bound).
    """
    best = 0.0
    for ff in functional.fields.values():
        ar = ff.arrays(dhat)
        R0 = np.linalg.cholesky(ff.M0).T
        base = ar["EgT"] @ ff.S @ np.linalg.inv(ff.T_int)  # d_t phi = T^{-1} d_t w
        for col in ff.law.class_modes:
            G = R0 @ (ar["F"][col][:, None] * base) / math.sqrt(ff.h)
            best = max(best, float(np.linalg.norm(G, 2) ** 2))
    return best


def _weights_of(dhat: float, w: NormalizerWeights, functional: str) -> dict:
    c = {k: 0.0 for k in (*L2_PIECES, *H2_PIECES)}
    groups = {"m": w.b1, "mt": w.b1, "h": dhat, "h0": w.b2 * dhat, "ht0": w.b2 * dhat}
    for k in c:
        if functional == "L2" and k in groups:
            c[k] = groups[k]
        elif functional == "H2":
            head = k.split("_")[0] if not k.startswith("lap_") else k[4:]
            c[k] = groups["mt" if head == "mt" else head]
    return c


def mode_forms(ff: FieldFunctional, dhat: float, col: int, weights: NormalizerWeights, functional: str = "L2"):
    """(Q, P): tau_col(x) = x^H Q x and V_col(x) = x^H P x (without the common 2 pi mult_n) on the
    state x = (follower errors, vartheta at the K nodes) of the mode in column col.

    Parameters
    ----------
    ff : FieldFunctional
        One field.
    dhat : float
        The frozen estimate.
    col : int
        The mode's column (index into the used modes).
    weights : NormalizerWeights
        b1, b2.
    functional : {"L2", "H2"}
        Which V.

    Returns
    -------
    (ndarray, ndarray)
        Hermitian Q and P, (M-2+K) square.
    """
    m, K = ff.M - 2, ff.K
    X = np.eye(m + K, dtype=complex)
    e_int, vt = X[:m], X[m:]
    q = ff.linear(e_int, vt[0] / ff.r[-1], vt, dhat, np.full(m + K, col))
    coef = _weights_of(dhat, weights, functional)
    P = np.zeros((m + K, m + K), complex)
    for name, val in _features(ff, q).items():
        if coef.get(name, 0.0):
            P += coef[name] * (val.conj().T @ val)
    G = q["h"].conj().T @ ff.M1 @ q["P1"]
    return -(G + G.conj().T), 0.5 * (P + P.conj().T)


def _features(ff: FieldFunctional, q: dict) -> dict:
    """Linear maps f_p with piece_p = |f_p x|^2 per column (the Gram factors of V's forms)."""
    mu = np.sqrt(q["mu"])[None, :]
    lam = np.sqrt(ff.lam_s)[:, None]
    out = {}
    for name in ("m", "mt"):
        fl = (ff.S @ q[name]) / math.sqrt(2.0)
        out.update({name: fl, f"{name}_s": lam * fl, f"{name}_th": mu * fl})
        if name == "m":
            out["lap_m"] = (lam**2 + mu**2) * fl
    h, K = q["h"], ff.K
    R = np.linalg.cholesky(ff.M1).T
    dh = np.diff(h, axis=0) * np.sqrt(ff.cell_w)[:, None]
    d2 = (h[2:] - 2 * h[1:-1] + h[:-2]) * K**2
    nw = np.sqrt(ff.node_w)[:, None]
    out.update(h=R @ h, h_s=dh, h_th=mu * (R @ h), lap_h=nw * (d2 - mu**2 * h[1:-1]), h_sthth=mu**2 * dh,
               h_ssth=mu * nw * d2, h0=q["h0"][None], h0_th=mu * q["h0"][None], h0_thth=mu**2 * q["h0"][None],
               ht0=q["ht0"][None], ht0_th=mu * q["ht0"][None])
    return out


def c_net(functional: NetworkFunctional, dhat: float, which: str = "L2") -> tuple[float, tuple[str, int]]:
    """C_net(Dh) = sup |tau|/V over every state of the network at Dh (frozen).

    Parameters
    ----------
    functional : NetworkFunctional
        The design's numpy functional (with its weights).
    dhat : float
        The estimate.
    which : {"L2", "H2"}
        Which V.

    Returns
    -------
    (float, (str, int))
        The constant and where it is attained (field, angular mode n).
    """
    best, where = 0.0, ("", 0)
    for name, ff in functional.fields.items():
        for col in ff.law.class_modes:
            Q, P = mode_forms(ff, dhat, col, functional.weights, which)
            d = np.sqrt(np.maximum(np.real(np.diag(P)), 1e-300))
            ev = sla.eigh(Q / np.outer(d, d), P / np.outer(d, d), eigvals_only=True)
            value = float(np.max(np.abs(ev)))
            if value > best:
                best, where = value, (name, int(ff.law.used_modes[col]))
    return best, where


@dataclass(frozen=True)
class RateBound:
    """The constants of |Dh'| <= rho C on a grid of Dh (module docstring).

    Attributes
    ----------
    dhat : tuple of float
        The grid over [D_lo, D_hi].
    L1, L1_net : float
        The gains layer's L1 and the network's max over the grid of `l1_net`.
    C_L1, C_L1_net, C_net : tuple of float
        C(Dh) with L1, with L_net(Dh), and the exact C_net(Dh), per grid point.
    rho, b1, b2 : float
        The gain and the weights.
    scaling : str
        "V/Dh" (|Dh'| <= rho Dh C) or "V" (|Dh'| <= rho C).
    """

    design: str
    dhat: tuple
    L1: float
    L1_net: float
    C_L1: tuple
    C_L1_net: tuple
    C_net: tuple
    rho: float
    b1: float
    b2: float
    scaling: str

    def rate(self, which: str = "C_L1") -> float:
        """max over the grid of the bound on |Dh'| with the constant `which`.

        Parameters
        ----------
        which : {"C_L1", "C_L1_net", "C_net"}
            The constant.

        Returns
        -------
        float
            rho max Dh C (scaling "V/Dh") or rho max C ("V").
        """
        c = np.asarray(getattr(self, which))
        factor = np.asarray(self.dhat) if self.scaling == "V/Dh" else 1.0
        return float(self.rho * np.max(factor * c))

    def to_dict(self) -> dict:
        """Plain data.

        Returns
        -------
        dict
            Every field and the three rates ("rate_C_L1", "rate_C_L1_net", "rate_C_net").
        """
        d = asdict(self)
        d.update({f"rate_{k}": self.rate(k) for k in ("C_L1", "C_L1_net", "C_net")})
        return d


def rate_bound(design: Design, points: int = 9, kernels: str = "network") -> RateBound:
    """The rate bound's constants for a design on `points` values of Dh in [D_lo, D_hi].

    Parameters
    ----------
    design : Design
        The design (its functional and scaling; b1, b2 from `normalizer_weights`).
    points : int
        Grid points in Dh.
    kernels : {"network", "continuum"}
        The kernel family of h.

    Returns
    -------
    RateBound
        The constants per grid point (0.4 s per point on 51 x 50: the eigenproblems).
    """
    w = normalizer_weights(design)
    L1 = proof_constants(design).value("L1")
    nf = NetworkFunctional(design, w, kernels)
    dl, ad = design.delay, design.adaptation
    grid = np.linspace(dl.lower, dl.upper, points)
    ln = [l1_net(nf, float(x)) for x in grid]
    return RateBound(
        design=design.name, dhat=tuple(float(x) for x in grid), L1=L1, L1_net=max(ln),
        C_L1=tuple(c_analytic(L1, w.b1, w.b2, float(x)) for x in grid),
        C_L1_net=tuple(c_analytic(v, w.b1, w.b2, float(x)) for v, x in zip(ln, grid)),
        C_net=tuple(c_net(nf, float(x), ad.functional)[0] for x in grid),
        rho=ad.rho, b1=w.b1, b2=w.b2, scaling=ad.scaling,
    )
