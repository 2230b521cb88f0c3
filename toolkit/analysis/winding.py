"""The argument principle on chi(z) = 1 - G(z): how many eigenvalues of one mode's closed loop lie
outside a circle |z| = R, without an eigen-solver (docs/robustness.md §4).

With det(zI - A_cl) = z^L prod_l (z - rho_l) prod_f (z - pi_f) chi(z) (toolkit.analysis.lagloop),

    n_out(R) = #{open-loop poles with |pole| > R} - wind_R(chi)                              (*)

(the L poles at z = 0 lie inside every circle).  Tools, cheapest first:

* small gain: if sup_{|z|=R} |G| < 1 (bounded termwise in O(L + m)), wind_R(chi) = 0;
* winding: chi on about 8 (L + 1) points of the circle (the law's FIR by one FFT, z^{-lag} from
  a table of roots of unity, only the plant terms that can exceed 1e-14 there: the kernel weights
  decay like exp(Dh sigma_l)), arcs whose phase step reaches pi/3 subdivided locally, the grid
  doubled while many arcs are bad;
* Newton on chi with its analytic derivative, O(L + m) per step.
"""

from __future__ import annotations

import math

import numpy as np

from .lagloop import LagLoop

__all__ = ["ATOL", "WindingError", "chi", "circle_response", "count_outside", "newton_root", "small_gain", "winding"]

#: Plant terms whose bound on the circle is below this are left out of the winding count.
ATOL = 1e-14
#: Elements of the (points x modes) and (points x taps) products evaluated at once, and arcs
#: refined at once: the count's memory grows with the points and the modes, not with their
#: product (toolkit.analysis.budget).
ELEMENTS, BLOCK = 2**18, 4096


def _rows(width: int) -> int:
    """Points per block of a (points x width) product."""
    return max(64, ELEMENTS // max(int(width), 1))


class WindingError(RuntimeError):
    """The circle could not be resolved (roots crowd it to round-off)."""


def _fir(loop: LagLoop, z: np.ndarray, derivative: bool = False):
    """sum_i f_i z^{-i} (and its derivative): Horner in 1/z when many points meet a short FIR or
    the taps fill it, else the powers of the nonzero taps (at most 2K of them)."""
    idx = np.flatnonzero(loop.f)
    if idx.size == 0:
        zero = np.zeros(z.shape, dtype=complex)
        return (zero, zero) if derivative else zero
    if not derivative and z.size > 64 and 4 * idx.size > loop.f.size:
        return np.polynomial.polynomial.polyval(1.0 / z, loop.f)
    val = np.empty(z.shape, dtype=complex)
    dval = np.empty(z.shape, dtype=complex) if derivative else None
    rows = _rows(idx.size)
    for i in range(0, z.size, rows):  # the (points x taps) powers a block of points at a time
        P = np.exp(-np.outer(np.log(z[i : i + rows]), idx))
        val[i : i + rows] = P @ loop.f[idx]
        if derivative:
            dval[i : i + rows] = -(P @ (idx * loop.f[idx])) / z[i : i + rows]
    return (val, dval) if derivative else val


def _plant_terms(loop: LagLoop, R: float):
    """(rho, residues, lags) of the plant modes whose term can exceed ATOL on |z| = R."""
    lags = np.asarray(loop.plant_lags)
    a = loop.residues
    dist = np.abs(np.abs(loop.rho) - R)
    bound = np.abs(a).sum(1) * R ** (-lags.astype(float)).max() / np.maximum(dist, 1e-300)
    keep = bound > ATOL
    return loop.rho[keep], a[keep], lags


def _chi_on(loop: LagLoop, z: np.ndarray, rho, a, lags, fir=None, deflate=(), powers=None) -> np.ndarray:
    """chi(z) / prod_i (z - deflate_i) with the kept plant terms; fir and powers (z^{-lag}, one
    column per lag) may be supplied on a uniform grid."""
    G = (_fir(loop, z) if fir is None else fir).astype(complex)
    if rho.size:
        S = np.empty((z.size, a.shape[1]), dtype=complex)
        rows = _rows(rho.size)
        for i in range(0, z.size, rows):  # row by row the same product, a block of points at a time
            S[i : i + rows] = (1.0 / (z[i : i + rows, None] - rho[None, :])) @ a
        if powers is None:
            powers = np.exp(-np.outer(np.log(z), lags))
        G = G + (powers * S).sum(1)
    if loop.filt is not None:
        G = G * loop.filt.response(z)
    out = 1.0 - G
    for r in deflate:
        out = out / (z - r)
    return out


def chi(loop: LagLoop, z, derivative: bool = False):
    """chi(z) = 1 - G(z) at arbitrary points with every plant term, and chi'(z) if asked.

    Parameters
    ----------
    loop : LagLoop
        The mode's loop.
    z : array_like
        Points.
    derivative : bool
        Return (chi, chi') instead of chi.

    Returns
    -------
    ndarray or (ndarray, ndarray)
    """
    z = np.atleast_1d(np.asarray(z, dtype=complex))
    fir, dfir = _fir(loop, z, derivative=True)
    inv = 1.0 / (z[:, None] - loop.rho[None, :])
    P = np.zeros(z.shape, dtype=complex)
    dP = np.zeros(z.shape, dtype=complex)
    for col, i in enumerate(loop.plant_lags):
        S = inv @ loop.residues[:, col]
        dS = -(inv**2) @ loop.residues[:, col]
        P += z ** (-i) * S
        dP += -i * z ** (-i - 1.0) * S + z ** (-i) * dS
    G, dG = fir + P, dfir + dP
    if loop.filt is not None:
        F, dF = loop.filt.response(z), loop.filt.response_derivative(z)
        G, dG = F * G, dF * G + F * dG
    return (1.0 - G, -dG) if derivative else 1.0 - G


def _wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


_UNITY: dict = {}


def _unity(Np: int) -> np.ndarray:
    if Np not in _UNITY:
        if len(_UNITY) > 8:
            _UNITY.clear()
        _UNITY[Np] = np.exp(2j * np.pi * np.arange(Np) / Np)
    return _UNITY[Np]


def _circle_values(loop: LagLoop, R: float, Np: int, deflate=()):
    """(angles, chi) on the uniform grid plus clusters near plant poles close to the circle: the
    FIR by one FFT, z^{-lag} from the roots of unity (exact index arithmetic)."""
    rho, a, lags = _plant_terms(loop, R)
    w = _unity(Np)
    theta = 2.0 * np.pi * np.arange(Np) / Np
    f = loop.f * R ** (-np.arange(loop.f.size, dtype=float))
    if f.size > Np:  # z^{-i} is periodic in i with period Np on the grid: fold
        k = np.arange(f.size) % Np
        f = np.bincount(k, weights=f.real, minlength=Np) + 1j * np.bincount(k, weights=f.imag, minlength=Np)
    fir = np.fft.fft(f, n=Np)
    powers = None
    if rho.size:
        j = np.arange(Np)
        powers = np.stack([R ** (-float(i)) * w[(-i * j) % Np] for i in lags], axis=1)
    vals = _chi_on(loop, R * w, rho, a, lags, fir, deflate, powers)
    spacing = 2.0 * np.pi / Np
    poles = [*rho, *(loop.filt.poles if loop.filt is not None else ())]
    extra = [np.angle(p) + max(abs(abs(p) - R) / R, 1e-14) * np.linspace(-40, 40, 161)
             for p in poles if abs(abs(p) - R) / R < 4 * spacing]
    if extra:
        th2 = np.mod(np.concatenate(extra), 2 * np.pi)
        theta = np.concatenate([theta, th2])
        vals = np.concatenate([vals, _chi_on(loop, R * np.exp(1j * th2), rho, a, lags, deflate=deflate)])
        order = np.argsort(theta, kind="stable")
        theta, vals = theta[order], vals[order]
    return theta, vals


def circle_response(loop: LagLoop, R: float, points: int) -> tuple[np.ndarray, np.ndarray]:
    """G on |z| = R: the uniform grid of `points` angles (plus clusters near open-loop poles close
    to the circle), by the same FFT evaluation the winding count uses.

    Parameters
    ----------
    loop : LagLoop
        The mode's loop.
    R : float
        The circle's radius.
    points : int
        Points of the uniform grid.

    Returns
    -------
    (ndarray, ndarray)
        Angles in [0, 2 pi), increasing, and G there.
    """
    theta, vals = _circle_values(loop, R, points)
    return theta, 1.0 - vals


def winding(loop: LagLoop, R: float, max_step: float = np.pi / 3, min_arc: float = 1e-15,
            return_min: bool = False, deflate=()):
    """wind_R(chi) from sampled phase increments.

    The grid starts at 8 (L + 1) points (at least 256) and is doubled (up to 8 times) while more
    than 1/16 of the increments reach max_step; the remaining bad arcs are subdivided in batches
    (16 sub-arcs, recursively).  An arc shorter than min_arc that still jumps holds a root on the
    circle to round-off (either count is then right).  deflate: known roots of chi, divided out
    so that a root just inside the circle need not be resolved; they are counted back.

    Parameters
    ----------
    loop : LagLoop
        The mode's loop.
    R : float
        The circle's radius.
    max_step : float
        The largest phase increment accepted between neighbouring points.
    min_arc : float
        The shortest arc subdivided.
    return_min : bool
        Also return the point of the circle where |chi| is smallest.
    deflate : tuple of complex
        Known roots of chi.

    Returns
    -------
    int or (int, complex)
        The winding number of chi itself (and the point).
    """
    Np = max(256, 1 << math.ceil(math.log2(8 * (loop.L + 1))))
    cap = 8 * Np
    while True:
        theta, vals = _circle_values(loop, R, Np, deflate)
        th = np.concatenate([theta, theta[:1] + 2 * np.pi])
        ch = np.concatenate([vals, vals[:1]])
        d = _wrap(np.diff(np.angle(ch)))
        bad = np.abs(d) >= max_step
        if bad.sum() <= Np // 16 or Np >= cap:
            break
        Np *= 2
    best = (float(np.min(np.abs(vals))), float(theta[np.argmin(np.abs(vals))]))
    rho, a, lags = _plant_terms(loop, R)
    total = d[~bad].sum()
    idx = np.flatnonzero(bad)
    ta, tb, ca, cb = th[idx], th[idx + 1], ch[idx], ch[idx + 1]
    sub = np.linspace(0.0, 1.0, 17)
    budget = 64 * Np  # beyond this many extra points the roots crowd the circle
    for _level in range(40):
        tiny = (tb - ta) < min_arc
        total += _wrap(np.angle(cb[tiny]) - np.angle(ca[tiny])).sum()
        ta, tb, ca, cb = ta[~tiny], tb[~tiny], ca[~tiny], cb[~tiny]
        if ta.size == 0:
            break
        budget -= 15 * ta.size
        if budget < 0:
            raise WindingError(f"too many roots near |z| = {R}: not resolved")
        arcs = []
        for i in range(0, ta.size, BLOCK):  # a block of arcs at a time: memory O(BLOCK), not O(arcs)
            sl = slice(i, i + BLOCK)
            t = ta[sl, None] + (tb[sl] - ta[sl])[:, None] * sub[None, :]
            c = np.empty(t.shape, dtype=complex)
            c[:, 0], c[:, -1] = ca[sl], cb[sl]
            inner = (R * np.exp(1j * t[:, 1:-1])).ravel()
            c[:, 1:-1] = _chi_on(loop, inner, rho, a, lags, deflate=deflate).reshape(t.shape[0], 15)
            i_min = np.unravel_index(np.argmin(np.abs(c)), c.shape)
            if abs(c[i_min]) < best[0]:
                best = (float(abs(c[i_min])), float(t[i_min]))
            dd = _wrap(np.diff(np.angle(c), axis=1))
            b2 = np.abs(dd) >= max_step
            total += dd[~b2].sum()
            r, q = np.nonzero(b2)
            arcs.append((t[r, q], t[r, q + 1], c[r, q], c[r, q + 1]))
        ta, tb, ca, cb = (np.concatenate(x) for x in zip(*arcs))
    else:
        raise WindingError(f"chi not resolved on |z| = {R}")
    w = round(total / (2 * np.pi)) + sum(1 for r in deflate if abs(r) < R)
    return (w, R * np.exp(1j * best[1])) if return_min else w


def small_gain(loop: LagLoop, R: float) -> bool:
    """True when sup_{|z| = R} |G(z)| < 1 by the termwise bound (then wind_R(chi) = 0).

    Parameters
    ----------
    loop : LagLoop
        The mode's loop.
    R : float
        The circle's radius.

    Returns
    -------
    bool
    """
    i = np.arange(loop.f.size, dtype=float)
    fir = float(np.abs(loop.f) @ (R**-i))
    lags = np.asarray(loop.plant_lags, dtype=float)
    dist = np.abs(np.abs(loop.rho) - R)
    if np.any(dist <= 0):
        return False
    plant = float((np.abs(loop.residues) @ (R**-lags) / dist).sum())
    bound = fir + plant
    if loop.filt is not None:
        bound *= loop.filt.max_gain(R)
    return bound < 1.0 - 1e-12


def count_outside(loop: LagLoop, R: float, stats: dict | None = None, deflate=()) -> int:
    """n_out(R) of (*): the closed-loop eigenvalues with |z| > R.

    Parameters
    ----------
    loop : LagLoop
        The mode's loop.
    R : float
        The circle's radius.
    stats : dict, optional
        Counters "small_gain" and "winding", incremented.
    deflate : tuple of complex
        Known roots of chi (`winding`).

    Returns
    -------
    int
    """
    poles = int(np.sum(np.abs(loop.open_loop_poles) > R))
    if small_gain(loop, R):
        if stats is not None:
            stats["small_gain"] = stats.get("small_gain", 0) + 1
        return poles
    if stats is not None:
        stats["winding"] = stats.get("winding", 0) + 1
    return poles - winding(loop, R, deflate=deflate)


def newton_root(loop: LagLoop, z0: complex, tol: float = 1e-13, maxit: int = 40) -> complex | None:
    """A root of chi near z0 (Newton with step halving on |chi|), or None.

    Parameters
    ----------
    loop : LagLoop
        The mode's loop.
    z0 : complex
        The start.
    tol : float
        Relative step at which to stop.
    maxit : int
        Iterations.

    Returns
    -------
    complex or None
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        z = _newton(loop, complex(z0), tol, maxit)
    return z if z is not None and np.isfinite(z) else None


def _newton(loop: LagLoop, z: complex, tol: float, maxit: int):
    c, dc = (v[0] for v in chi(loop, z, derivative=True))
    for _ in range(maxit):
        if dc == 0 or not np.isfinite(dc):
            return None
        step = c / dc
        for _half in range(30):
            zn = z - step
            cn, dcn = (v[0] for v in chi(loop, zn, derivative=True))
            if abs(cn) < abs(c) or abs(step) < tol * abs(z):
                break
            step *= 0.5
        z, c, dc = zn, cn, dcn
        if abs(step) < tol * abs(z):
            return z
    return z if abs(c) < 1e-10 else None
