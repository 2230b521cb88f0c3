"""Psi1 of Theorem 1 on the agent network, in the discrete norms of the Lyapunov functional
(`toolkit.proof.functional`): the quantity whose bound Psi1(0) < M1 the theorem's region of
attraction is (docs/conditions.md, docs/adaptation.md),

    ||phi||_H2^2 + ||d_t phi||_H1^2 + ||vartheta||_H2^2 + ||d_s th th vartheta||^2 + ||d_ss th vartheta||^2
    + ||vartheta(0)||^2 + ||d_th vartheta(0)||^2 + ||d_th^2 vartheta(0)||^2 + ||d_t vartheta(0)||^2
    + ||d_t th vartheta(0)||^2 + Dtilde^2.

phi on the rings with its boundary values phi(0) = 0 and phi(1) = vartheta(0) (differences in
physical s: phi(1) is not zero); vartheta on the actuator grid with node K = Phi (the controller's
implicit solution at Dh), second differences at the interior nodes; d_t vartheta(0) =
K (vartheta_1 - vartheta_0)/D with the TRUE delay (the theorem's quantity, not the controller's).
"""

from __future__ import annotations

import numpy as np

from .functional import TWO_PI, NetworkFunctional

__all__ = ["psi1"]


def _ring_norms(f: np.ndarray, mu: np.ndarray, h: float) -> tuple:
    """(||f||^2, ||f_s||^2, ||f_th||^2, ||Laplacian f||^2) per column of ring values f (both ends
    included, M x C), trapezoid weights in s."""
    w = np.full(f.shape[0], h)
    w[0] = w[-1] = h / 2
    n0 = (w[:, None] * np.abs(f) ** 2).sum(0)
    ns = (np.abs(np.diff(f, axis=0)) ** 2).sum(0) / h
    lap = (f[2:] - 2 * f[1:-1] + f[:-2]) / h**2 - mu[None, :] * f[1:-1]
    return n0, ns, mu * n0, h * (np.abs(lap) ** 2).sum(0)


def psi1(functional: NetworkFunctional, positions: dict, vt: dict, dhat: float, delay: float) -> tuple[float, dict]:
    """Psi1 at one state of both fields.

    Parameters
    ----------
    functional : NetworkFunctional
        The design's numpy functional (its linear maps).
    positions : dict
        field -> (M, N) physical positions, leader rings included.
    vt : dict
        field -> (K, N) actuator state in angular modes (nodes k < K).
    dhat : float
        The delay estimate (node K of vartheta is the law's Phi at it).
    delay : float
        The true delay D.

    Returns
    -------
    (float, dict)
        Psi1 and its pieces summed over the fields ("Dtilde2" = (D - Dh)^2 among them).
    """
    pieces: dict = {}
    for name, ff in functional.fields.items():
        cols = np.arange(ff.law.Nm)
        e_int, e1, v = ff.modal_inputs(positions[name], vt[name])
        q = ff.linear(e_int, e1, v, float(dhat), cols)
        mu, h, K = q["mu"], ff.h, ff.K
        zero = np.zeros((1, cols.size))
        phi = np.vstack([zero, q["phi"], q["phi1"][None, :]])
        th = np.vstack([v, q["Phi"][None, :]])
        dth0 = K * (th[1] - th[0]) / delay
        phidot = np.vstack([zero, q["phidot"], dth0[None, :]])
        n0, ns, nth, nl = _ring_norms(phi, mu, h)
        t0, ts, tth, _ = _ring_norms(phidot, mu, h)
        v0 = np.real(np.sum(th.conj() * (ff.M0 @ th), axis=0))
        vs = (np.abs(np.diff(th, axis=0)) ** 2).sum(0) * K
        vss = (np.abs(th[2:] - 2 * th[1:-1] + th[:-2]) ** 2).sum(0) * K**3
        a0, at = np.abs(th[0]) ** 2, np.abs(dth0) ** 2
        parts = {
            "phi_H2": n0 + ns + nth + nl, "phit_H1": t0 + ts + tth,
            "vartheta_H2": v0 + vs + mu * v0 + vss + 2 * mu * vs + mu**2 * v0,
            "v_sthth": mu**2 * vs, "v_ssth": mu * vss, "v0": a0, "v0_th": mu * a0, "v0_thth": mu**2 * a0,
            "vt0": at, "vt0_th": mu * at,
        }
        wt = TWO_PI * ff.mult
        for k, val in parts.items():
            pieces[k] = pieces.get(k, 0.0) + float(np.sum(wt * val))
    pieces["Dtilde2"] = (delay - dhat) ** 2
    return float(sum(pieces.values())), pieces
