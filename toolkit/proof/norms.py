"""L1, R1, R2 from the design's kernels, at the L2 level (Appendix), maximised over Dh in [D_lo, D_hi].

The Appendix bounds the inverse transformation by kernel norms; we do the same for the three
constants the proof leaves "sufficiently large", per angular mode n (Parseval makes the 2-D
operator norm the sup over n of the per-mode norms).  Every per-mode kernel is the n = 0 kernel
times exp(-Dh n^2 x) (x = s or s - tau), so n = 0 dominates pointwise, except for d/dDh, where
Dh n^2 x exp(-Dh n^2 x) <= 1/e gives an envelope valid for every n.  Inequalities (docs/conditions.md):

  R2:  ||w||^2 + ||h||^2 <= R2 (||phi||^2 + ||vartheta||^2)   direct maps (equ-transformation),
       w = (I - K) phi, h = (I - Dh P) vartheta - Gamma phi
  R1:  ||phi||^2 + ||vartheta||^2 <= R1 (||w||^2 + ||h||^2)   inverse maps (equ-trans3), (equ-trans4),
       phi = (I + L) w, vartheta = (I + Dh Q) h + Eta w
  L1:  ||P1||^2, |P1(0)|^2, |P1(1)|^2 <= L1 ||d_t w||^2 and ||P2||^2 <= L1 (||w||^2 + ||h||^2), L1 >= 1;
       P1_n = int gamma_n d_t phi_n (SPEC section 6) = Gamma_n (I + L) d_t w_n, and P2 in plant
       variables (SPEC section 6) composed with the inverse maps.

Block operators are bounded by the spectral norm of the 2x2 matrix of block norms.  Kernel norms:
Hilbert-Schmidt for gamma, d_Dh gamma, eta, k, l (closed-form sine-series sums in s, tau); for the
Volterra convolution kernels p, q, p + Dh d_Dh p, which behave like 1/sqrt(s - tau) so that their
Hilbert-Schmidt norms diverge, Young's inequality ||int_0^s K(s - tau) f|| <= ||K||_L1 ||f||, with
||K||_L1 by composite Gauss-Legendre quadrature above x0 ~ 1e-6 and an analytic bound below.
All in logarithms: the kernels of the paper's design reach exp(80).
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np
from scipy.optimize import minimize_scalar

from ..exceptions import KernelError, NormError
from ..kernels.continuum import Kernels

__all__ = [
    "field_key_errors",
    "kernel_components",
    "constants_at",
    "FieldConstants",
    "ProofConstants",
    "proof_constants",
]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_TAIL_EXPONENT = 42.0  # neglected series terms are below exp(-42) of the leading size


def _log_e0(r):
    """ln int_0^1 e^{r s} ds, vectorised, r real."""
    r = np.asarray(r, float)
    with np.errstate(all="ignore"):
        big = np.where(
            r > 0,
            r + np.log(-np.expm1(-np.abs(r))) - np.log(np.abs(r)),
            np.log(-np.expm1(-np.abs(r))) - np.log(np.abs(r)),
        )
    return np.where(np.abs(r) < 1e-8, r / 2, big)


def _log_e2(r):
    """ln int_0^1 s^2 e^{r s} ds, vectorised, r real (series for |r| < 1)."""
    r = np.asarray(r, float)
    out = np.empty(r.shape)
    small = np.abs(r) < 1
    k = np.arange(40)
    fact = np.exp(np.cumsum(np.log(np.maximum(k, 1))))
    out[small] = np.log(np.sum(r[small, None] ** k / (fact * (k + 3)), axis=-1))
    p, n = r >= 1, r <= -1
    rp, rn = r[p], r[n]
    out[p] = rp + np.log(1 / rp - 2 / rp**2 + 2 / rp**3 - 2 * np.exp(-rp) / rp**3)
    out[n] = np.log(-2 / rn**3 + np.exp(rn) * (1 / rn - 2 / rn**2 + 2 / rn**3))
    return out


def _logsumexp(x) -> float:
    x = np.asarray(x, float)
    m = float(np.max(x))
    return m + math.log(float(np.sum(np.exp(x - m))))


def _log_hs_sine(coef, log_weight) -> float:
    """ln of the Hilbert-Schmidt norm of 2 sum_i coef_i g_i(s) sin(i pi tau): 2 sum |coef_i|^2 int|g_i|^2."""
    return 0.5 * (math.log(2.0) + _logsumexp(2 * np.log(np.abs(coef) + 1e-300) + log_weight))


def _log_l1_flux(coef, rate, dhat: float, with_dhat: bool) -> float:
    """ln int_0^1 |K(x)| dx for K = sum_i coef_i (1 + [with_dhat] rate_i x) exp(rate_i x).

    rate_i = dhat (c - i^2 pi^2) (p) or -dhat i^2 pi^2 (q); K ~ 1/sqrt(x) at 0.  Above x0 the
    series is summed with as many terms as exp(-42) demands; below x0 (where that would need more
    terms than are available) |K| is bounded term by term and integrated in closed form.
    """
    n = len(coef)
    i = np.arange(1, n + 1)
    decay = dhat * (np.pi * i) ** 2  # -Re(rate_i) + Re(dhat c) for p; exact for q
    shift_re = float(np.max(np.real(rate) + decay))  # Re(dhat c) for p, 0 for q
    x0 = _TAIL_EXPONENT / (decay[-1] - max(shift_re, 0.0))
    M = max(float(np.max(np.real(rate))), 0.0)  # exp(rate x - M) <= 1 on [0, 1]
    # [0, x0]: |coef_i| <= cmax; sum_i exp(-dhat pi^2 i^2 x) <= sqrt(pi/y)/2, y = dhat pi^2 x
    cmax = float(np.max(np.abs(coef)))
    y0 = dhat * np.pi**2 * x0
    grow = math.exp(max(shift_re, 0.0) * x0 - M)
    dc = float(np.max(np.abs(rate + decay)))  # |dhat c| for p, 0 for q
    near = math.sqrt(math.pi * y0)  # int_0^y0 S, S(y) = sum_i e^{-y i^2} <= sqrt(pi/y)/2
    if with_dhat:  # |rate_i| x <= |dhat c| x + y i^2;  y T(y) <= sqrt(pi/y)/4 + 1/e
        near += dc * x0 * near + math.sqrt(math.pi * y0) / 2 + y0 / math.e
    near *= cmax * grow / (dhat * np.pi**2)
    # [x0, 1]: geometric panels to 0.02 (few nodes, many terms), then 98 uniform panels (one matrix)
    geo = np.geomspace(x0, 0.02, max(int(np.log2(0.02 / x0)) + 1, 2))
    groups = [(geo[j : j + 2],) for j in range(len(geo) - 1)] + [(np.linspace(0.02, 1, 99),)]
    total = 0.0
    for (edges,) in groups:
        a, b = edges[:-1, None], edges[1:, None]
        x = ((a + b) / 2 + (b - a) / 2 * _GL_X).ravel()
        terms = int(np.searchsorted(decay - max(shift_re, 0.0), _TAIL_EXPONENT / edges[0])) + 1
        c, r = coef[:terms], rate[:terms]
        e = np.exp(np.outer(x, r) - M)
        k = e @ c if not with_dhat else (e * (1 + np.outer(x, r))) @ c
        total += float(np.sum(((b - a) / 2 * _GL_W).ravel() * np.abs(k)))
    # every term below the smallest double (a large dhat): the integral is below 1e-300 (an upper bound)
    return M + math.log(max(total + near, 1e-300))


def _log_hs_triangle(f) -> float:
    """ln ||f||_HS over 0 <= tau <= s <= 1 (Duffy map tau = s v, Gauss-Legendre 48 x 48)."""
    x, w = np.polynomial.legendre.leggauss(48)
    x, w = (x + 1) / 2, w / 2
    s, v = np.meshgrid(x, x, indexing="ij")
    vals = np.abs(f(s, s * v)) ** 2 * s
    total = float(w @ vals @ w)
    return 0.5 * math.log(total) if 0 < total < math.inf else math.inf


@lru_cache(maxsize=64)
def _kernels(c: complex, tolerance: float) -> tuple[Kernels, float, float, float]:
    ker = Kernels(c, tolerance=tolerance)
    x, w = np.polynomial.legendre.leggauss(64)
    x, w = (x + 1) / 2, w / 2
    with np.errstate(over="ignore", invalid="ignore"):  # |lam'| so large that k, l overflow: said below
        sq = float(w @ np.abs(ker.l(np.ones_like(x), x)) ** 2)
        out = (0.5 * math.log(sq) if 0 < sq < math.inf else math.inf, _log_hs_triangle(ker.k), _log_hs_triangle(ker.l))
    if not all(math.isfinite(v) for v in out):
        raise NormError(f"the kernels k, l leave double precision for lam' = {complex(c):.6g}: no norm to compute")
    row_l, hs_k, hs_l = out
    return ker, hs_k, hs_l, row_l


@lru_cache(maxsize=4096)
def kernel_components(c: complex, dhat: float, tolerance: float = 1e-12) -> dict:
    """ln of every kernel norm the constants use, for field c = lam' at Dh = dhat (n = 0 kernels)."""
    if not dhat > 0:
        raise NormError(f"dhat: must be positive, got {dhat}")
    ker, hs_k, hs_l, row_l = _kernels(complex(c), float(tolerance))
    kap, ell = np.asarray(ker.kappa, complex), np.asarray(ker.ell, complex)
    i = np.arange(1, len(kap) + 1)
    w2 = (np.pi * i) ** 2
    b = 2 * np.pi * i * np.where(i % 2 == 1, 1.0, -1.0)  # p_n = sum b_i kappa_i e^{rate x}
    rate_p, rate_q = dhat * (c - w2), -dhat * w2 + 0j
    out = {
        "hs_k": hs_k,
        "hs_l": hs_l,
        "row_l1": row_l,  # ||l(1, .)||: the s = 0 row of Gamma (I + L), since k(1,.) (I + L) = l(1,.)
        "hs_gamma": _log_hs_sine(kap, _log_e0(2 * rate_p.real)),
        "row_gamma1": _log_hs_sine(kap, 2 * rate_p.real),
        "hs_gamma_dhat": _log_hs_sine(kap * np.abs(c - w2), _log_e2(2 * rate_p.real)),
        "hs_eta": _log_hs_sine(ell, _log_e0(2 * rate_q.real)),
        "l1_p": _log_l1_flux(b * kap, rate_p, dhat, False),
        "l1_p_dhat": _log_l1_flux(b * kap, rate_p, dhat, True),  # p + Dh d_Dh p
        "l1_q": _log_l1_flux(b * ell, rate_q, dhat, False),
    }
    for k, v in out.items():
        if not math.isfinite(v):
            raise NormError(f"kernel norm {k} at dhat = {dhat} is not finite ({v})")
    return out


def _log_block(a, b, c) -> float:
    """ln of the spectral norm of [[e^a, 0], [e^b, e^c]] (entries given as logs)."""
    m = max(a, b, c)
    mat = np.array([[math.exp(a - m), 0.0], [math.exp(b - m), math.exp(c - m)]])
    return m + math.log(float(np.linalg.norm(mat, 2)))


def _log1pexp(x: float) -> float:
    """ln(1 + e^x)."""
    return x + math.log1p(math.exp(-x)) if x > 0 else math.log1p(math.exp(x))


def constants_at(c: complex, dhat: float, tolerance: float = 1e-12) -> dict:
    """ln R1, ln R2, ln L1 (and the two P bounds) for one field at one Dh."""
    k = kernel_components(complex(c), float(dhat), tolerance)
    ld = math.log(dhat)
    r2 = 2 * _log_block(_log1pexp(k["hs_k"]), k["hs_gamma"], _log1pexp(ld + k["l1_p"]))
    r1 = 2 * _log_block(_log1pexp(k["hs_l"]), k["hs_eta"], _log1pexp(ld + k["l1_q"]))
    il = _log1pexp(k["hs_l"])  # ln ||I + L|| bound
    p1 = 2 * max(k["hs_gamma"] + il, k["row_gamma1"] + il, k["row_l1"])
    a_p = np.logaddexp(k["l1_p_dhat"], k["l1_p"] - 1.0)  # envelope over n: + |p_0|/e
    a_g = np.logaddexp(k["hs_gamma_dhat"], k["hs_gamma"] - 1.0 - ld)  # + |gamma_0|/(e Dh)
    x = a_p + _log1pexp(ld + k["l1_q"])
    y = np.logaddexp(a_p + k["hs_eta"], a_g + il)
    p2 = float(np.logaddexp(2 * x, 2 * y))
    return {"R1": r1, "R2": r2, "L1": max(0.0, p1, p2), "P1": p1, "P2": p2}


@dataclass(frozen=True)
class FieldConstants:
    """One field's ln R1, ln R2, ln L1, each maximised over Dh, with the maximising Dh."""

    field: str
    lam_prime: tuple[float, float]
    log_values: dict  # name -> ln value (R1, R2, L1; P1, P2 at the Dh maximising L1)
    dhat: dict  # name -> the maximising Dh
    components: dict  # kernel norms (ln) at the Dh maximising L1

    def to_dict(self) -> dict:
        return asdict(self)


def _maximise(f, lo: float, hi: float, points: int) -> tuple[float, float]:
    """max of f on [lo, hi]: a grid, then bounded Brent in the best grid cell (no monotonicity assumed)."""
    grid = np.linspace(lo, hi, points)
    vals = np.array([f(x) for x in grid])
    j = int(np.argmax(vals))
    best = (float(vals[j]), float(grid[j]))
    a, b = grid[max(j - 1, 0)], grid[min(j + 1, points - 1)]
    if j not in (0, points - 1):
        res = minimize_scalar(
            lambda x: -f(x), bounds=(a, b), method="bounded", options={"xatol": 1e-6 * (hi - lo)}
        )
        if -res.fun > best[0]:
            best = (float(-res.fun), float(res.x))
    return best


def field_constants(
    name: str, c: complex, d_lo: float, d_hi: float, tolerance: float = 1e-12, points: int = 9
) -> FieldConstants:
    logs, where = {}, {}
    for key in ("R1", "R2", "L1"):
        logs[key], where[key] = _maximise(lambda d, key=key: constants_at(c, d, tolerance)[key], d_lo, d_hi, points)
    at = constants_at(c, where["L1"], tolerance)
    logs["P1"], logs["P2"] = at["P1"], at["P2"]
    where["P1"] = where["P2"] = where["L1"]
    return FieldConstants(
        field=name,
        lam_prime=(complex(c).real, complex(c).imag),
        log_values=logs,
        dhat=where,
        components=kernel_components(complex(c), where["L1"], tolerance),
    )


@dataclass(frozen=True)
class ProofConstants:
    """L1, R1, R2 for a design: max over the fields (u, z) of the computed values, or the overrides."""

    log_L1: float
    log_R1: float
    log_R2: float
    source: dict  # name -> "computed" | "design"
    fields: tuple[FieldConstants, ...]

    def value(self, name: str) -> float:
        v = getattr(self, f"log_{name}")
        return math.exp(v) if v < 709.7 else math.inf

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("L1", "R1", "R2"):
            d[k] = self.value(k)
            d[f"log10_{k}"] = getattr(self, f"log_{k}") / math.log(10)
        return d


@contextlib.contextmanager
def field_key_errors(name: str):
    """A kernel or a norm of field `name` that cannot be computed (KernelError, NormError: its
    kernels leave double precision, |lam'| beyond about 5e5) names the key that drives it,
    ``<name>.lam``, as every bad-input message names its key; the class stays.

    Parameters
    ----------
    name : str
        The field ("u" or "z").
    """
    try:
        yield
    except (KernelError, NormError) as exc:
        raise type(exc)(f"{name}.lam: {exc}") from None


def proof_constants(design, points: int = 9) -> ProofConstants:
    """L1, R1, R2 of a `Design`: the kernels of both fields, Dh over [D_lo, D_hi]; design overrides win."""
    d = design.delay
    fields = []
    for f in design.fields:
        with field_key_errors(f.name):
            fields.append(
                field_constants(f.name, f.lam_prime, d.lower, d.upper, design.grid.tolerance, points)
            )
    fields = tuple(fields)
    out, source = {}, {}
    for k in ("L1", "R1", "R2"):
        override = getattr(design.conditions, k)
        if override is not None:
            out[k], source[k] = math.log(override), "design"
        else:
            out[k], source[k] = max(f.log_values[k] for f in fields), "computed"
    if out["L1"] < 0:
        raise NormError(
            f"conditions.L1: must be at least 1 (the chain uses sqrt(L1) <= L1), got {math.exp(out['L1'])}"
        )
    return ProofConstants(log_L1=out["L1"], log_R1=out["R1"], log_R2=out["R2"], source=source, fields=fields)
