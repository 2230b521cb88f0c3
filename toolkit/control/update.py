"""The update law's pieces for one field (SPEC section 6): the rings' angular modes of phi and
their sine coefficients (`ring_modes`, `sine_coefficients`, `modal_phi`), the predicted terms,
the transformation h_n (equ-transformation2), P1_n in two forms, tau (equ-tau), the projection
(equ-law2), the update law's rate and its projected Euler step (`estimate_rate`, `estimate_step`:
either law of docs/adaptation.md).  Modes as rows throughout: h and P1 are Nm x (K+1) on the actuator grid.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..numerics.cx import Cx
from .field import FieldLaw
from .fourier import angular_dft_columns
from .operators import const, convolve, hcat, mass_matrix, outer, sparse_const
from .reductions import Reductions

__all__ = [
    "e_gain",
    "estimate_rate",
    "estimate_step",
    "input_row",
    "modal_phi",
    "network_rate",
    "p1",
    "predicted",
    "predicted_pairs",
    "projection",
    "ring_modes",
    "row_sums",
    "sine_coefficients",
    "tau",
    "tau_of_modes",
    "transformation",
]


def ring_modes(law: FieldLaw, phi: Cx) -> Cx:
    """The angular modes of phi on every interior ring, Nm x (M - 2) (modes as rows): the
    straight-line FFT of each ring mapped over the rings."""
    # dense, so that a real field's zero Im of modes 0, N/2 does not send the products of
    # `sine_coefficients` to the general kernel
    return angular_dft_columns(phi.T(), law.used_modes).map(ca.densify)


def sine_coefficients(law: FieldLaw, rings: Cx) -> Cx:
    """phi_{n, l} (Nm x I) from `ring_modes`: times the factors of S^T (`FieldLaw.projector_factors`:
    data on the left, sparse constants on the right)."""
    out = rings
    for factor in law.projector_factors:
        out = out.map(lambda x, f=factor: ca.mtimes(x, f))
    return out


def modal_phi(law: FieldLaw, phi: Cx) -> Cx:
    """phi_{n, l} (Nm x I, modes as rows): sine coefficients of each angular mode,
    `sine_coefficients` of `ring_modes`."""
    return sine_coefficients(law, ring_modes(law, phi))


def e_gain(law: FieldLaw, arrays: dict) -> tuple[Cx, Cx]:
    """E scaled by the series gain, and by gain * sigma: I x (K+1), masked."""
    ser = law.series
    ones = Cx(ca.DM.ones(1, law.K + 1))
    E = arrays["E"]
    return E * (const(ser.gain) @ ones), E * (const(ser.gain * ser.sigma) @ ones)


def predicted_pairs(law: FieldLaw, arrays: dict, phi_ln: Cx) -> Cx:
    """The two terms of `predicted` interleaved, Nm x 2(K+1) (column 2k the first, 2k + 1 the
    second), as one product of phi_ln (modes as rows) with the columns of E g and E g sigma
    interleaved: adjacent columns of one pattern, which the generated C takes in one pass
    (`cproducts.product_c`), and which the update law's C loop reads in place."""
    Eg, Egs = e_gain(law, arrays)
    k1 = law.K + 1
    order = [c for k in range(k1) for c in (k, k1 + k)]
    return phi_ln @ hcat(Eg, Egs).map(lambda x: x[:, order])


def predicted(law: FieldLaw, arrays: dict, phi_ln: Cx) -> tuple[Cx, Cx]:
    """(int gamma_n(s_k, tau) phi_n dtau, the same with gamma's s-derivative kernel): Nm x (K+1)
    each (`predicted_pairs`, split)."""
    both = predicted_pairs(law, arrays, phi_ln)
    return both[:, 0::2], both[:, 1::2]


def transformation(law: FieldLaw, arrays: dict, dhat, phi_ln: Cx, theta_rows: Cx, terms=None) -> Cx:
    """h_n(tau_k), Nm x (K+1) (modes as rows) (equ-transformation2), from theta_rows
    (vartheta_n(tau_k), Nm x (K+1), column K = Phi); terms: `predicted(law, arrays, phi_ln)` if
    already formed (shared with `p1`)."""
    conv = convolve(arrays["A"], arrays["B"], theta_rows, Reductions.convolve_rows)
    pred = (terms if terms is not None else predicted(law, arrays, phi_ln))[0] * Cx(arrays["F"])
    return theta_rows - conv * dhat - pred


def p1(law: FieldLaw, arrays: dict, phi_ln: Cx, theta0: Cx, phidot_ln: Cx | None = None, terms=None) -> Cx:
    """P1_n(tau_k), Nm x (K+1) (modes as rows); theta0: vartheta_n(0), Nm x 1.  Form A (plant
    variables, SPEC section 6) unless phidot_ln is given, then form B: int gamma_n(s, tau)
    d_t phi_n dtau with d_t phi from the network.  Form A: sum_l g_l E_l(k) ((sigma_l - mu_n)
    phi_nl + b_l vartheta_n(0)) F_n(k).  terms: `predicted(law, arrays, phi_ln)` if formed."""
    F = Cx(arrays["F"])
    if phidot_ln is not None:
        Eg, _ = e_gain(law, arrays)
        return (phidot_ln @ Eg) * F
    plain, weighted = terms if terms is not None else predicted(law, arrays, phi_ln)
    mu = const(law.mu) @ Cx(ca.DM.ones(1, law.K + 1))
    return (weighted - mu * plain + outer(theta0, input_row(law, arrays))) * F


def input_row(law: FieldLaw, arrays: dict) -> Cx:
    """1 x (K+1): sum_l b_l g_l E_l(k), the weight of vartheta_n(0) in P1 (form A)."""
    ser = law.series
    return const(ser.input_gain * ser.gain).T() @ arrays["E"]


def tau(law: FieldLaw, h: Cx, p1: Cx):
    """tau = -4 pi sum_n int (1+s) Re(conj h_n P1_n) ds (equ-tau, Parseval; a real field's
    modes +-n are counted through their multiplicity); h and p1 are Nm x (K+1) (modes as
    rows).  Each mode's sum runs over the nodes left to right (`cupdate.update_tail_c`
    repeats this order)."""
    Mm = ca.sparsify(ca.DM(mass_matrix(law.K)))  # symmetric: (M P1_n)^T = P1^T M
    per_mode = row_sums(h.re * ca.mtimes(p1.re, Mm))
    if h.im is not None and p1.im is not None:
        per_mode += row_sums(h.im * ca.mtimes(p1.im, Mm))
    return tau_of_modes(law, per_mode)


def tau_of_modes(law: FieldLaw, per_mode):
    """-4 pi sum_n multiplicity_n per_mode_n (equ-tau over all N modes)."""
    return -4.0 * np.pi * ca.mtimes(per_mode.T, ca.DM(law.multiplicity))


def network_rate(law: FieldLaw, u: Cx) -> Cx:
    """d_t phi on the interior rings from the network's central differences (equ-disu)."""
    A, B0, B1 = law.chain.operator(law.N)
    m = law.M - 2
    vec = lambda x: ca.reshape(x.T, m * law.N, 1)
    ui = u[1:-1, :].map(vec)
    u0 = u[0, :].map(lambda x: x.T)
    u1 = u[law.M - 1, :].map(lambda x: x.T)
    rate = sparse_const(A) @ ui + sparse_const(B0) @ u0 + sparse_const(B1) @ u1
    rate = rate.map(lambda x: ca.reshape(x, law.N, m).T)
    w = const(law.weights[1:-1])
    return rate * (w @ Cx(ca.DM.ones(1, law.N)))

def row_sums(x: ca.MX) -> ca.MX:
    """sum_j x_ij (R x 1), the columns added left to right (one running sum per row)."""
    acc = x[:, 0]
    for j in range(1, x.shape[1]):
        acc = acc + x[:, j]
    return acc


def projection(dhat, tau, lower: float, upper: float):
    """Proj_[lower, upper]{tau} (equ-law2); works on numbers and CasADi expressions (numbers by
    Python's comparisons: the simulator calls it at every sample)."""
    if isinstance(dhat, (int, float, np.floating)) and isinstance(tau, (int, float, np.floating)):
        return 0.0 if (dhat <= lower and tau < 0) or (dhat >= upper and tau > 0) else float(tau)
    at_lower = ca.logic_and(dhat <= lower, tau < 0)
    at_upper = ca.logic_and(dhat >= upper, tau > 0)
    return ca.if_else(ca.logic_or(at_lower, at_upper), 0.0, tau)


def estimate_rate(dhat, drive, rho: float, lower: float, upper: float):
    """Dh' = rho Proj_[lower, upper]{drive} (equ-law1)-(equ-law2): the rate the step integrates
    and the simulator records.  Numbers or CasADi expressions.  The normalised law's drive is
    tau / (1 + N) (docs/adaptation.md), the printed law's tau."""
    return rho * projection(dhat, drive, lower, upper)


def estimate_step(dhat, drive, rho: float, sample_time, lower: float, upper: float, normaliser=None):
    """Dh(k+1) = clip(Dh(k) + Ts rho Proj{drive / normaliser}, [lower, upper]): one forward-Euler
    step of the update law (equ-law1) with the projection (equ-law2); the clip keeps the estimate
    in [lower, upper] exactly when a step would overshoot.  normaliser None is the law as printed;
    the normalised law passes 1 + N.  Numbers or CasADi expressions: the controller's graph and
    the simulator share it."""
    if normaliser is not None:
        drive = drive / normaliser
    step = estimate_rate(dhat, drive, rho, lower, upper) * sample_time
    return ca.fmin(ca.fmax(dhat + step, lower), upper)
