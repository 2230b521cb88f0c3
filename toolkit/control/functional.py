"""The proof's Lyapunov functional V1 (equ-6-V-adp) measured by the controller, per field, as
CasADi expressions of what the step already forms (docs/adaptation.md).

V1 without its Dtilde^2/(2 rho) term, with Dh where V1 has the unknown D:

    V_L2 = b1 (||m||^2 + ||m_t||^2) + Dh int int (1+s)|h|^2 + b2 Dh (||h(0)||^2 + ||h_t(0)||^2),

the "L2" functional (the default: the terms that bound |tau|), or all of V1 ("H2": the
derivatives of m, h and h(0) as well, kept for study).  Per angular mode n (Parseval: every norm
is 2 pi sum_n mult_n (...), mult_n = 2 for the +-n pairs of a real field):

* w = T phi on the interior rings (T the network's backstepping matrix,
  `toolkit.kernels.network_exact.NetworkKernels.transformation`), from the rings' angular modes
  of phi;
* h(0), the transformation at s = 0, and h^H M1 h with the actuator grid's mass matrix
  (`update.tau`'s quadrature), from the update law's tail; on the network h(0) = w(1)
  (bnd-aw-adp), to round-off;
* m = w - s h(0) (equ-m-w); d_t w from the target network, nu (w_{q+1} - 2 w_q + w_{q-1}) -
  mu_n w_q with w(1) = h(0) (exact on the network: T d_t phi); m_t = d_t w - s h_t(0);
* h_t(0) = K (vartheta_1 - vartheta_0)/Dh - P1_n(0): the time derivative of h(0) = vartheta(0) -
  int gamma_n(0, tau) phi dtau, with d_t vartheta(0) = d_s vartheta(0)/D read with Dh.

Ring norms are the exact discrete ones (h sum_q, the rings' forward differences with zero ends,
the five-point Laplacian); the h-norms are exact for h piecewise linear in tau, except the second
s-derivatives of "H2" (second differences: grid-dependent, docs/adaptation.md).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cache

import casadi as ca
import numpy as np

from ..kernels.network_exact import NetworkKernels
from ..numerics.cx import Cx
from .field import FieldLaw
from .operators import dense_as_sparse, mass_matrix
from .update import row_sums

__all__ = [
    "H2_PIECES",
    "L2_PIECES",
    "NormalizerWeights",
    "combine",
    "field_functional",
    "graph_sums",
    "h_weights",
    "network_transformation",
    "ring_transformation",
]

#: The pieces of the "L2" functional (field totals): ||m||^2, ||m_t||^2, int int (1+s)|h|^2,
#: ||h(0)||^2, ||h_t(0)||^2.
L2_PIECES = ("m", "mt", "h", "h0", "ht0")
#: The further pieces of "H2" (all of V1): derivatives of m, m_t, h, h(0), h_t(0).
H2_PIECES = ("m_s", "m_th", "lap_m", "mt_s", "mt_th", "h_s", "h_th", "lap_h", "h_sthth", "h_ssth",
             "h0_th", "h0_thth", "ht0_th")
_M = ("m", "m_s", "m_th", "lap_m", "mt", "mt_s", "mt_th")
_H = ("h", "h_s", "h_th", "lap_h", "h_sthth", "h_ssth")
_H0 = ("h0", "h0_th", "h0_thth", "ht0", "ht0_th")


@dataclass(frozen=True)
class NormalizerWeights:
    """The weights b1, b2 of V1 (equ-6-V-adp) in the normalised update law: the optimum of the
    proof's gains layer (`toolkit.proof.normalizer.normalizer_weights`), not typed in.

    Attributes
    ----------
    b1, b2 : float
        Positive weights of the m-terms and of the h(0)-terms.
    """

    b1: float
    b2: float

    def __post_init__(self):
        for key in ("b1", "b2"):
            v = getattr(self, key)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{key} must be a finite number >= 0, got {v}")

    def to_dict(self) -> dict:
        """Plain data.

        Returns
        -------
        dict
            {"b1": ..., "b2": ...}.
        """
        return asdict(self)


def combine(p: dict, dhat, weights: NormalizerWeights, functional: str = "L2"):
    """V of one field from its piece totals p (`L2_PIECES`, and `H2_PIECES` for "H2"): the L2
    level b1 (m + mt) + Dh (h + b2 (h0 + ht0)), or all of V1 (equ-6-V-adp); numbers or CasADi."""
    b1, b2 = weights.b1, weights.b2
    if functional == "L2":
        return b1 * (p["m"] + p["mt"]) + dhat * (p["h"] + b2 * (p["h0"] + p["ht0"]))
    if functional == "H2":
        total = lambda keys: sum((p[k] for k in keys[1:]), p[keys[0]])
        return b1 * total(_M) + dhat * (total(_H) + b2 * total(_H0))
    raise ValueError(f"functional must be 'L2' or 'H2', got {functional!r}")


@cache
def _transformation(c: complex, beta: complex, M: int, N: int) -> np.ndarray:
    return NetworkKernels(c, M, N, beta=beta).transformation


def network_transformation(law: FieldLaw) -> np.ndarray:
    """The network's own backstepping matrix ((M-1) x (M-2), whichever kernel family the law
    uses): w = T[:M-2] phi on the interior rings, w(1) = phi(1) + T[M-2] . phi."""
    return _transformation(complex(law.spec.lam_prime), complex(law.spec.target.beta), law.M, law.N)


def ring_transformation(law: FieldLaw) -> np.ndarray:
    """T ((M-2) x (M-2), lower triangular): w = T phi on the interior rings
    (`network_transformation` without its last row)."""
    return network_transformation(law)[: law.M - 2]


def h_weights(K: int) -> tuple[np.ndarray, np.ndarray]:
    """(cell, node) weights of the H2 h-sums: int_cell (1+s)|h_s|^2 = K (1 + s_mid) |Delta h|^2
    per cell (K), and (1 + s_k)/K for the second differences at the interior nodes (K - 1)."""
    s = np.arange(K + 1) / K
    return K * (1.0 + 0.5 * (s[:-1] + s[1:])), (1.0 + s[1:-1]) / K


def graph_sums(law: FieldLaw, h: Cx, h2: bool) -> dict:
    """Per-mode sums of h (Nm x 1 each, modes as rows), each over the nodes left to right, real
    parts then imaginary (the order of `toolkit.codegen.cupdate.update_tail_c`): "hMh" = Re h^H M1 h
    (M1 the weighted mass matrix), and with h2 "h_s" = sum_cells K (1+s_mid)|Delta h|^2, "lap_h"
    and "h_ss" = sum_interior (1+s_k)/K |d2 - mu h|^2 and |d2|^2 (d2 = K^2 second differences)."""
    K = law.K
    Mm = ca.sparsify(ca.DM(mass_matrix(K)))
    parts = [p for p in (h.re, h.im) if p is not None]
    total = lambda fn: sum((row_sums(fn(p)) for p in parts[1:]), row_sums(fn(parts[0])))
    out = {"hMh": total(lambda p: p * ca.mtimes(p, Mm))}
    if h2:
        cw, nw = h_weights(K)
        Nm = law.Nm
        CW, NW = ca.DM(np.tile(cw, (Nm, 1))), ca.DM(np.tile(nw, (Nm, 1)))
        MU = ca.DM(np.tile(law.mu[:, None], (1, K - 1)))
        diff = lambda p: p[:, 1:] - p[:, :-1]
        d2 = lambda p: ((p[:, 2:] - 2.0 * p[:, 1:K]) + p[:, : K - 1]) * float(K * K)
        sq = lambda fn: (lambda p: fn(p) * fn(p))
        # the cell and node sums add Re^2 + Im^2 first, then weight (the C loop's order)
        both = lambda fn: fn(parts[0]) if len(parts) == 1 else fn(parts[0]) + fn(parts[1])
        out["h_s"] = row_sums(both(sq(diff)) * CW)
        out["lap_h"] = row_sums(both(sq(lambda p: d2(p) - MU * p[:, 1:K])) * NW)
        out["h_ss"] = row_sums(both(sq(d2)) * NW)
    return out


def _ring_sums(law: FieldLaw, f: Cx, h2: bool, laplacian: bool) -> dict:
    """Per-mode discrete norms of a ring function f (Nm x (M-2), zero at both leader rings):
    h sum_q |f|^2, the forward differences' h sum |Delta f / h|^2, and the five-point
    Laplacian's h sum |(f_{q+1} - 2 f_q + f_{q-1})/h^2 - mu f_q|^2."""
    hs = 1.0 / (law.M - 1)
    parts = [p for p in (f.re, f.im) if p is not None]
    both = lambda fn: fn(parts[0]) if len(parts) == 1 else fn(parts[0]) + fn(parts[1])
    out = {"": ca.sum2(both(lambda p: p * p)) * hs}
    if h2:
        z = lambda p: ca.MX.zeros(p.shape[0], 1)
        pad = lambda p: ca.horzcat(z(p), p, z(p))
        d = lambda p: pad(p)[:, 1:] - pad(p)[:, :-1]  # the M-1 forward differences
        out["_s"] = ca.sum2(both(lambda p: d(p) * d(p))) * (1.0 / hs)
        if laplacian:
            MU = ca.DM(np.tile(law.mu[:, None], (1, law.M - 2)))
            lap = lambda p: (d(p)[:, 1:] - d(p)[:, :-1]) * (1.0 / hs**2) - MU * p
            out["_lap"] = ca.sum2(both(lambda p: lap(p) * lap(p))) * hs
    return out


def field_functional(law: FieldLaw, rings: Cx, theta_rows: Cx, tail: dict, dhat, functional: str) -> dict:
    """The per-field totals of V1's pieces (`L2_PIECES`, with "H2" also `H2_PIECES`), MX scalars.

    rings: phi's angular modes on the interior rings (Nm x (M-2), modes as rows); theta_rows:
    vartheta_n(tau_k), Nm x (K+1); tail: the update law's per-mode "h0", "p1_0" (Cx, Nm x 1) and
    `graph_sums` ("hMh", with "H2" also "h_s", "lap_h", "h_ss")."""
    h2 = functional == "H2"
    m, K = law.M - 2, law.K
    sq = ca.DM(np.arange(1, m + 1) / (law.M - 1)).T  # s of the interior rings, 1 x m
    # sparse constants: T is lower triangular, the stencil tridiagonal, h(0) enters the last ring
    w = rings @ dense_as_sparse(ring_transformation(law).T)
    h0, p10 = tail["h0"], tail["p1_0"]
    nu = complex(law.chain.nu)
    L = np.diag(np.full(m, -2.0 * nu)) + nu * (np.eye(m, k=1) + np.eye(m, k=-1))
    last = np.zeros((1, m), dtype=complex)
    last[0, -1] = nu
    MU = ca.DM(np.tile(law.mu[:, None], (1, m)))
    dw = w @ dense_as_sparse(L.T) + h0 @ dense_as_sparse(last) - w.map(lambda p: MU * p)  # the target network
    vt0, vt1 = theta_rows[:, 0], theta_rows[:, 1]
    ht0 = (vt1 - vt0) * (float(K) / dhat) - p10
    mm = w - h0 @ Cx(sq)
    mt = dw - ht0 @ Cx(sq)
    per_mode = {}
    for name, f, lap in (("m", mm, True), ("mt", mt, False)):
        for suffix, v in _ring_sums(law, f, h2, lap).items():
            per_mode[{"": name, "_s": f"{name}_s", "_lap": f"lap_{name}"}[suffix]] = v
    per_mode["h"] = tail["hMh"]
    per_mode["h0"] = h0.abs2()
    per_mode["ht0"] = ht0.abs2()
    mu = ca.DM(law.mu)
    if h2:
        per_mode.update(m_th=mu * per_mode["m"], mt_th=mu * per_mode["mt"], h_s=tail["h_s"], h_th=mu * tail["hMh"],
                        lap_h=tail["lap_h"], h_sthth=(mu * mu) * tail["h_s"], h_ssth=mu * tail["h_ss"],
                        h0_th=mu * per_mode["h0"], h0_thth=(mu * mu) * per_mode["h0"], ht0_th=mu * per_mode["ht0"])
    mult = ca.DM(law.multiplicity)
    return {k: 2.0 * np.pi * ca.mtimes(v.T, mult) for k, v in per_mode.items()}
