"""Entire functions of x = w**2 that the kernels and formations are built from.

The backstepping kernels (equ-kn1), (equ-ln1) contain I1(w)/w and J1(w)/w with
w = sqrt(lam' (s^2 - tau^2)); the steady states of Remark 1 contain cos(w) and
sin(w)/w with w = sqrt(lam' - n^2).  All four are even in w, hence entire in
x = w**2: written in x there is no square-root branch to choose, and the same
formula serves lam' of either sign or complex lam'.

I1 and J1 are summed as power series (SPEC section 4).  The alternating series
of J1(w)/w loses digits when |x| is large; the loss is estimated term by term
(eps * sum|terms| / |sum|) and, beyond 1e-13, the function falls back to
scipy's Bessel routines on a complex square root (still even in w, so still
branch-free).
"""

from __future__ import annotations

import numpy as np
import scipy.special as sp

__all__ = [
    "bessel_series_coefficients",
    "cos_w",
    "i1_over_w",
    "j1_over_w",
    "log_abs_sin_w_over_w",
    "sin_ratio",
    "sin_w_over_w",
]

_EPS = np.finfo(float).eps
_LOSS_LIMIT = 1e-13


def bessel_series_coefficients(sign: int, terms: int) -> np.ndarray:
    """Coefficients a_k with I1(w)/w (sign=+1) or J1(w)/w (sign=-1) = sum_k a_k x^k.

    a_k = sign^k / (2 * 4^k * k! * (k+1)!).
    """
    k = np.arange(terms)
    log_mag = -np.log(2.0) - k * np.log(4.0) - sp.gammaln(k + 1) - sp.gammaln(k + 2)
    return np.exp(log_mag) * (float(sign) ** k)


def _terms_needed(xmax: float) -> int:
    """Terms of sum (x/4)^k/(k!(k+1)!) until the tail is below eps of the leading term."""
    k = 0
    log_ratio_max = np.log(max(xmax, 1e-300) / 4.0)
    log_term = 0.0
    while True:
        k += 1
        log_term += log_ratio_max - np.log(k) - np.log(k + 1)
        if k > 4 and log_term < np.log(_EPS * 1e-3):
            return k + 1
        if k > 2000:
            return k


def _bessel_over_w(x, sign: int):
    x = np.asarray(x, dtype=complex)
    xmax = float(np.max(np.abs(x))) if x.size else 0.0
    n_terms = _terms_needed(xmax)
    coeffs = bessel_series_coefficients(sign, n_terms)
    # Horner for the value, and the sum of |terms| for the cancellation estimate.
    value = np.zeros_like(x)
    for a in coeffs[::-1]:
        value = value * x + a
    abs_sum = np.zeros(x.shape)
    ax = np.abs(x)
    for a in np.abs(coeffs)[::-1]:
        abs_sum = abs_sum * ax + a
    loss = _EPS * abs_sum / np.maximum(np.abs(value), 1e-300)
    bad = loss > _LOSS_LIMIT
    if np.any(bad):
        w = np.sqrt(x[bad])
        fn = sp.iv if sign > 0 else sp.jv
        value[bad] = fn(1, w) / w
    return value


def i1_over_w(x):
    """I1(w)/w as an entire function of x = w**2 (complex array in, complex array out)."""
    return _bessel_over_w(x, +1)


def j1_over_w(x):
    """J1(w)/w as an entire function of x = w**2."""
    return _bessel_over_w(x, -1)


def cos_w(x):
    """cos(w) for x = w**2; even in w, so the principal square root serves every x."""
    return np.cos(np.sqrt(np.asarray(x, dtype=complex)))


def sin_w_over_w(x):
    """sin(w)/w for x = w**2, with its Taylor series near x = 0."""
    x = np.asarray(x, dtype=complex)
    small = np.abs(x) < 1e-4
    w = np.sqrt(np.where(small, 1.0, x))
    out = np.sin(w) / w
    xs = x[small]
    out[small] = 1.0 - xs / 6.0 + xs**2 / 120.0 - xs**3 / 5040.0
    return out


def _upper_root(x: complex) -> complex:
    """The square root w of x with Im w >= 0: e^{i w a} is bounded for a >= 0."""
    w = np.sqrt(complex(x))
    return -w if w.imag < 0 else w


def sin_ratio(x: complex, a, log_scale=0.0) -> np.ndarray:
    """exp(log_scale) sin(w a) / sin(w) for x = w**2 and a in [0, 1], without overflow for any x.

    For |x| <= 1 the entire-function form a sin_w_over_w(a^2 x) / sin_w_over_w(x); beyond, with
    Im w >= 0, exp(log_scale + i w (1 - a)) (e^{2 i w a} - 1) / (e^{2 i w} - 1), whose factors are
    bounded (sin(w) alone overflows once |Im w| > 710, i.e. x < -5e5) and whose exponent sums
    log_scale with the ratio's own decay (so e^{beta (1-s)/2} sinh(w s)/sinh(w) stays finite when
    it is).  Even in w: branch-free.
    """
    a = np.asarray(a, dtype=float)
    if abs(x) <= 1.0:
        return np.exp(log_scale) * a * sin_w_over_w(x * a**2) / sin_w_over_w(np.array([x]))[0]
    w = _upper_root(x)
    return np.exp(log_scale + 1j * w * (1.0 - a)) * (np.exp(2j * w * a) - 1.0) / (np.exp(2j * w) - 1.0)


def log_abs_sin_w_over_w(x: complex) -> float:
    """ln |sin(w)/w| for x = w**2, finite for every finite x (|sin w| = e^{Im w} |e^{2iw} - 1| / 2
    with Im w >= 0); -inf exactly at the zeros w = k pi, k != 0."""
    if abs(x) <= 1.0:
        return float(np.log(abs(sin_w_over_w(np.array([x]))[0])))
    w = _upper_root(x)
    d = abs(np.exp(2j * w) - 1.0)
    return float(w.imag + (np.log(d) if d > 0 else -np.inf) - np.log(2.0 * abs(w)))
