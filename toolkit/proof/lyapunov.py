"""The Lyapunov chain of Section 5: (equ-6-dot_V) -> (equ-V1-last) -> mu1 (equ-initial-coditions1) -> M1.

For the paper's sigmas and a choice (b1, b2, eps1), with kappa1, zeta1 from `conditions`:

    zeta1 = min{b1, D_lo, b2 D_lo}                       (V1 >= zeta1 V2 + Dtilde^2/(2 rho))
    alpha1..alpha4                                       as printed after (equ-V0-L1)
    mu1 = min{t1, .., t5}                                (equ-initial-coditions1)
    c_up = max{max{b1, 2 Dbar, b2 Dbar} R2, 1/(2 rho)}   (V1 <= c_up Psi1, from (theo2))
    M1 = mu1 / c_up                                      (Psi1(0) < M1  =>  V1(0) < mu1)

Two variants are computed side by side.  "printed" is the chain exactly as the paper prints it,
including M1 = mu1 mu2.  "corrected" is the smallest change that makes every step follow from the
one before (docs/conditions.md derives each):

* the |Dtilde| L1 V2 coefficient of (equ-6-dot_V) is max(8 + 1/rho, 12): the printed bounds
  |E1| <= 11 L1 V2 and |Dh'| <= rho L1 V2 give 12, so 8 + 1/rho holds for rho <= 1/4 only; we write
  A = rho max(8 + 1/rho, 12) = max(8 rho + 1, 12 rho) where the paper has 8 rho + 1, and likewise
  B = max(8, 11 rho) for the 8 Dbar L1^2 V2^2 term;
* the Dtilde^2 V2^3 coefficient is max(alpha2 + 13 alpha4, 2 alpha2 + 12 alpha4): (equ-6-dot_V) prints
  the second, (equ-V1-last) uses the first;
* Dtilde^4 <= 8 rho^2 V1^2 + 8 rho^2 zeta1^2 V2^2 puts 8 rho^2 alpha2 zeta1 (not zeta1^2) into delta3, so
  t5's denominator is 8 rho^2 alpha2 zeta1^2 + (alpha3 + 12 alpha4) L1^2 (printed: 4 rho^2 alpha2 zeta1^2);
* delta5 >= 0 needs V1 <= rho c5 zeta1^2 / (14 alpha4 L1^2): t4 carries zeta1^2 (printed: zeta1);
* delta3 >= 0 at V1 = 0 needs eps1 < A zeta1 / (B Dbar L1) (printed: (8 rho + 1) zeta1 / (8 rho Dbar L1));
* M1 = mu1 / c_up (printed: mu1 mu2, with mu2 = max{R1, 1}/min{b1, D_lo, b2 D_lo, 1/(2 rho)}).

Everything is evaluated in logarithms: with L1 ~ e^160 the terms span hundreds of decades.
`log_terms` is generic in its arithmetic (numpy or CasADi) so that the optimiser (`roa`) and the
numbers reported here are the same formulas.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np
from scipy.optimize import minimize_scalar

from ..exceptions import ConditionError
from .conditions import SIGMA_PAPER, ConditionSet
from .paper import paper_b1_bound, paper_b2_bound

__all__ = [
    "ChainInputs",
    "alphas",
    "log_terms",
    "GainConstants",
    "gain_constants",
    "best_eps1",
    "kappa1_paper_formula",
    "deltas_at",
    "eps1_bounds",
    "paper_constants",
    "NP",
    "CA",
]


class _Ops:
    def __init__(self, lib):
        self.exp, self.log, self.sqrt = lib.exp, lib.log, lib.sqrt
        if lib is np:
            self.fmax, self.fmin, self.logaddexp = np.maximum, np.minimum, np.logaddexp
        else:
            self.fmax, self.fmin = ca.fmax, ca.fmin
            self.logaddexp = lambda a, b: ca.logsumexp(ca.vertcat(a, b))
        self.lib = lib

    def log1m(self, log_r):
        """log|1 - r| from log r (CasADi: log(1 - r), the optimiser keeps r < 1)."""
        if self.lib is np:
            with np.errstate(all="ignore"):
                r_small = np.log1p(-np.exp(np.minimum(log_r, 0.0)))
                r_big = np.log(np.abs(np.expm1(log_r)))
            return np.where(log_r < 0, r_small, r_big)
        return ca.log1p(-ca.exp(log_r))


NP, CA = _Ops(np), _Ops(ca)


@dataclass(frozen=True)
class ChainInputs:
    """The design-level numbers the chain needs; L1, R1, R2 as natural logarithms."""

    rho: float
    d_lo: float
    d_hi: float
    log_L1: float
    log_R1: float
    log_R2: float

    def __post_init__(self):
        if not 0 < self.rho < 1:
            raise ConditionError(f"rho: must lie in (0, 1) (equ-law1), got {self.rho}")
        if not 0 < self.d_lo < self.d_hi:
            raise ConditionError(f"delay: need 0 < D_lo < D_hi, got [{self.d_lo}, {self.d_hi}]")
        for k in ("log_L1", "log_R1", "log_R2"):
            v = getattr(self, k)
            if not math.isfinite(v):
                raise ConditionError(f"{k[4:]}: must be finite, got exp({v})")
        if self.log_L1 < 0:
            raise ConditionError(
                f"L1: must be at least 1 (products |h||P| <= L1 V2 use sqrt(L1) <= L1), got {math.exp(self.log_L1)}"
            )

    def corrections(self, variant: str) -> tuple[float, float]:
        """(A, B): the coefficients written 8 rho + 1 and 8 in the printed chain."""
        if variant == "printed":
            return 8 * self.rho + 1, 8.0
        if variant == "corrected":
            return max(8 * self.rho + 1, 12 * self.rho), max(8.0, 11 * self.rho)
        raise ConditionError(f"variant: must be 'corrected' or 'printed', got {variant!r}")


def alphas(b1, b2, d_lo, d_hi):
    """alpha1..alpha4 as printed after (equ-V0-L1) (derived there for the paper's sigmas)."""
    return (
        11 * (13 * d_hi**2 + 7) * b1 / (3 * d_lo**4)
        + 2 * (10 * d_hi**2 + 7) * b2 / d_lo**3
        + 24 * d_hi**2
        + 40,
        77 * b1 / (3 * d_lo**2) + 14 * b2 / d_lo + 24 * d_hi**2,
        11 * (13 * d_hi**2 + 14) * b1 / (3 * d_lo**2)
        + 4 * (5 * d_hi**2 + 7) * b2 / d_lo
        + 64 * d_hi**2
        + 24 * d_hi**4,
        77 * b1 / 3 + 14 * d_hi * b2 + 24 * d_hi**4,
    )


def log_terms(lb1, lb2, le1, lk, lz, inp: ChainInputs, variant: str = "corrected", ops: _Ops = NP) -> dict:
    """log t1..t5 of mu1 and the logs of the two eps1 ratios r1, r5 (each must stay below 1).

    Arguments are logs of b1, b2, eps1, kappa1, zeta1.  r1 = A L1 eps1/(kappa1 rho) < 1 is the first
    eps1 bound; r5 = B Dbar L1 eps1/(A zeta1) < 1 the second (corrected) one.  With numpy, t1 and t5
    are returned as log|t| with their signs in "sign1", "sign5" (the printed chain can make them < 0).
    """
    a1, a2, a3, a4 = alphas(ops.exp(lb1), ops.exp(lb2), inp.d_lo, inp.d_hi)
    A, B = inp.corrections(variant)
    rho, lL = inp.rho, inp.log_L1
    c3 = a3 + 12 * a4
    if variant == "corrected":
        c5, q4, w5 = ops.fmax(a2 + 13 * a4, 2 * a2 + 12 * a4), 2, 8
    else:
        c5, q4, w5 = a2 + 13 * a4, 1, 4
    lr1 = math.log(A / rho) + lL + le1 - lk
    lr5 = math.log(B * inp.d_hi / A) + lL + le1 - lz
    out = {
        "log_r1": lr1,
        "log_r5": lr5,
        "t1": le1 + lk + ops.log1m(lr1) - math.log(2.0) - lL - ops.log(A + 2 * a1 * rho * ops.exp(le1)),
        "t2": 0.5 * lk - math.log(4 * rho) - 0.5 * (ops.log(a2) + lL),
        "t3": 0.5 * ops.log(a1) + lz - 0.5 * ops.log(c5) - lL,
        "t4": math.log(rho) + ops.log(c5) + q4 * lz - ops.log(14 * a4) - 2 * lL,
        "t5": 2 * lz
        + math.log(A)
        + ops.log1m(lr5)
        - le1
        - ops.logaddexp(math.log(w5) + 2 * math.log(rho) + ops.log(a2) + 2 * lz, ops.log(c3) + 2 * lL),
        "alpha": (a1, a2, a3, a4),
        "c3": c3,
        "c5": c5,
    }
    if ops is NP:
        out["sign1"] = np.where(lr1 < 0, 1.0, -1.0)
        out["sign5"] = np.where(lr5 < 0, 1.0, -1.0)
    return out


def _log_sub(*logs):
    return float(np.logaddexp.reduce(np.array(logs, float)))


def _deltas(lmu, lb1, lb2, le1, lk, lz, inp: ChainInputs, terms: dict) -> tuple[float, ...]:
    """delta1..delta5 (corrected) at V1 = mu1, each divided by its positive part: 1 - sub/pos."""
    A, B = inp.corrections("corrected")
    rho, lL = inp.rho, inp.log_L1
    a1, a2, _, a4 = terms["alpha"]
    c3, c5 = terms["c3"], float(terms["c5"])
    pairs = (
        (  # delta1 = kappa1/2 - (A/rho) L1 (eps1/2 + rho V1/eps1) - 2 rho alpha1 L1 V1
            _log_sub(
                math.log(A / rho) + lL + _log_sub(le1 - math.log(2), math.log(rho) + lmu - le1),
                math.log(2 * a1) + math.log(rho) + lL + lmu,
            ),
            lk - math.log(2),
        ),
        (math.log(8 * a2) + 2 * math.log(rho) + lL + 2 * lmu, lk - math.log(2)),  # delta2
        (  # delta3 / L1 = A zeta1/eps1 - B Dbar L1 - (c3 L1^2/zeta1 + 8 rho^2 alpha2 zeta1) V1
            _log_sub(
                math.log(B * inp.d_hi) + lL,
                _log_sub(math.log(c3) + 2 * lL - lz, math.log(8 * a2) + 2 * math.log(rho) + lz) + lmu,
            ),
            math.log(A) + lz - le1,
        ),
        (math.log(c5) + 2 * lL + 2 * lmu - lz, math.log(a1) + lz),  # delta4 / (2 rho L1)
        (math.log(28 * a4) + 2 * lL + lmu - lz, math.log(2 * c5) + math.log(rho) + lz),  # delta5 / L1^3
    )
    return tuple(float(-math.expm1(s - p)) for s, p in pairs)


def deltas_at(
    cs: ConditionSet, inp: ChainInputs, b1: float, b2: float, eps1: float, v1: float
) -> tuple[float, ...]:
    """delta1..delta5 (corrected) at a given V1, relative to their positive parts (1 - sub/pos).

    delta1 = 0 at V1 = t1, delta2 at t2, delta3 at t5, delta4 at t3, delta5 at t4.
    """
    kappa1, zeta1 = _bounds(b1, b2, cs, inp)
    logs = [math.log(x) for x in (b1, b2, eps1, kappa1, zeta1)]  # moderate numbers only
    terms = log_terms(*logs, inp, "corrected", NP)
    return _deltas(math.log(v1), *logs, inp, terms)


def kappa1_paper_formula(b1, b2, d_lo):
    """kappa1 = min{b1/8, 1 - 11 b1/D_lo^2 - b2 - 3 b2/D_lo}, as printed after (equ-P12-adp)."""
    return min(b1 / 8, 1 - 11 * b1 / d_lo**2 - b2 - 3 * b2 / d_lo)


def _exp(x: float) -> float:
    return math.exp(x) if x < 709.7 else math.inf


@dataclass(frozen=True)
class GainConstants:
    """Every constant of the chain at one (b1, b2, eps1); corrected and printed side by side."""

    b1: float
    b2: float
    eps1: float  # 0.0 when below the double range: see log10_eps1
    log10_eps1: float
    kappa1: float  # least V2 coefficient of (equ-P11-adp), worst case over D
    kappa1_paper_formula: float
    zeta1: float
    alpha: tuple[float, float, float, float]
    eps1_bound: float  # corrected: min{kappa1 rho/(A L1), A zeta1/(B Dbar L1)}
    eps1_bound_printed: float  # min{kappa1 rho/((8 rho + 1) L1), (8 rho + 1) zeta1/(8 rho Dbar L1)}
    valid: bool  # eps1 below its corrected bound: every corrected term of mu1 is positive
    mu1_terms: tuple[float, ...]
    mu1: float
    active_term: int  # 1..5: which term of mu1 is the least
    log10_mu1: float | None
    c_up: float
    log10_c_up: float
    M1: float  # mu1 / c_up (< 0 when not valid: no region)
    log10_M1: float | None
    deltas: (
        tuple[float, ...] | None
    )  # delta_k / (its positive part) at V1 = mu1; >= 0 is what the proof needs
    mu1_terms_printed: tuple[float, ...]
    mu1_printed: float
    mu2: float
    M1_paper_formula: float  # mu1_printed * mu2, as printed
    R1_script: float  # mu2 c_up: Psi1(t) <= R1_script Psi1(0) (Theorem 1)
    L1: float
    R1: float
    R2: float
    A: float
    B: float

    def to_dict(self) -> dict:
        return asdict(self)


def _bounds(b1, b2, cs: ConditionSet, inp: ChainInputs) -> tuple[float, float]:
    kappa1 = float(cs.kappa1(b1, b2))
    zeta1 = min(b1, inp.d_lo, b2 * inp.d_lo)
    if not (b1 > 0 and b2 > 0 and bool(cs.admissible(b1, b2))):
        raise ConditionError(f"(b1, b2) = ({b1:g}, {b2:g}): not admissible for (equ-P11-adp) on [D_lo, D_hi]")
    return kappa1, zeta1


def eps1_bounds(b1: float, b2: float, cs: ConditionSet, inp: ChainInputs) -> dict:
    """The eps1 bounds, corrected and printed (see the module docstring)."""
    kappa1, zeta1 = _bounds(b1, b2, cs, inp)
    A, B = inp.corrections("corrected")
    lL = inp.log_L1
    lc = min(math.log(kappa1 / A) + math.log(inp.rho) - lL, math.log(A * zeta1 / (B * inp.d_hi)) - lL)
    Ap = 8 * inp.rho + 1
    lp = min(math.log(kappa1 / Ap) + math.log(inp.rho) - lL, math.log(Ap * zeta1 / (8 * inp.d_hi)) - math.log(inp.rho) - lL)
    return {"corrected": lc, "printed": lp}


def gain_constants(
    cs: ConditionSet,
    inp: ChainInputs,
    b1: float,
    b2: float,
    eps1: float | None = None,
    *,
    log_eps1: float | None = None,
) -> GainConstants:
    """All constants of the chain at (b1, b2, eps1); raises if (b1, b2) is inadmissible.

    eps1 may be given as its natural log instead (`log_eps1`: it can lie below the double range).
    An eps1 beyond its corrected bound is allowed (the printed bound admits such values): then
    `valid` is False and the corrected mu1 is not positive.
    """
    if tuple(cs.sigma) != SIGMA_PAPER:
        raise ConditionError("sigma: the chain's alpha1..alpha4 are printed for the paper's sigmas only")
    kappa1, zeta1 = _bounds(b1, b2, cs, inp)
    if log_eps1 is None:
        if eps1 is None or not (eps1 > 0 and math.isfinite(eps1)):
            raise ConditionError(f"eps1: must be positive and finite, got {eps1}")
        log_eps1 = math.log(eps1)
    elif not math.isfinite(log_eps1):
        raise ConditionError(f"eps1: its log must be finite, got {log_eps1}")
    le1 = float(log_eps1)
    lb1, lb2, lk, lz = (math.log(x) for x in (b1, b2, kappa1, zeta1))
    eb = eps1_bounds(b1, b2, cs, inp)
    cor = log_terms(lb1, lb2, le1, lk, lz, inp, "corrected", NP)
    pri = log_terms(lb1, lb2, le1, lk, lz, inp, "printed", NP)

    def signed(t):
        signs = [float(t["sign1"]), 1.0, 1.0, 1.0, float(t["sign5"])]
        return tuple(sg * _exp(float(t[f"t{k}"])) for sg, k in zip(signs, range(1, 6)))

    tc, tp = signed(cor), signed(pri)
    valid = le1 < eb["corrected"]  # then t1, t5 > 0: every corrected term is positive
    lt = np.array([float(cor[f"t{k}"]) for k in range(1, 6)])
    lmu = float(lt.min())
    lcup = max(math.log(max(b1, 2 * inp.d_hi, b2 * inp.d_hi)) + inp.log_R2, -math.log(2 * inp.rho))
    lmu2 = max(inp.log_R1, 0.0) - math.log(min(b1, inp.d_lo, b2 * inp.d_lo, 1 / (2 * inp.rho)))
    A, B = inp.corrections("corrected")
    return GainConstants(
        b1=b1,
        b2=b2,
        eps1=_exp(le1),
        log10_eps1=le1 / math.log(10),
        kappa1=kappa1,
        kappa1_paper_formula=kappa1_paper_formula(b1, b2, inp.d_lo),
        zeta1=zeta1,
        alpha=tuple(float(a) for a in cor["alpha"]),
        eps1_bound=_exp(eb["corrected"]),
        eps1_bound_printed=_exp(eb["printed"]),
        valid=bool(valid),
        mu1_terms=tc,
        mu1=min(tc),
        active_term=int(np.argmin(lt if valid else tc)) + 1,
        log10_mu1=lmu / math.log(10) if valid else None,
        c_up=_exp(lcup),
        log10_c_up=lcup / math.log(10),
        M1=min(tc) / _exp(lcup),
        log10_M1=(lmu - lcup) / math.log(10) if valid else None,
        deltas=_deltas(lmu, lb1, lb2, le1, lk, lz, inp, cor) if valid else None,
        mu1_terms_printed=tp,
        mu1_printed=min(tp),
        mu2=_exp(lmu2),
        M1_paper_formula=min(tp) * _exp(lmu2),
        R1_script=_exp(lmu2 + lcup),
        L1=_exp(inp.log_L1),
        R1=_exp(inp.log_R1),
        R2=_exp(inp.log_R2),
        A=A,
        B=B,
    )


def best_eps1(
    cs: ConditionSet, inp: ChainInputs, b1: float, b2: float, margin: float = 1e-3, log: bool = False
) -> float:
    """eps1 (its natural log when `log`) maximising the corrected mu1 at fixed (b1, b2), below
    (1 - margin) times its bound.

    log t1 is concave in log eps1 and t5 decreases, so min_k t_k is unimodal in log eps1.
    """
    kappa1, zeta1 = _bounds(b1, b2, cs, inp)
    hi = eps1_bounds(b1, b2, cs, inp)["corrected"] + math.log1p(-margin)
    lb1, lb2, lk, lz = (math.log(x) for x in (b1, b2, kappa1, zeta1))

    def neg_log_mu1(le1):
        t = log_terms(lb1, lb2, le1, lk, lz, inp, "corrected", NP)
        return -min(float(t[f"t{k}"]) for k in range(1, 6))

    res = minimize_scalar(neg_log_mu1, bounds=(hi - 60.0, hi), method="bounded", options={"xatol": 1e-11})
    best = float(res.x) if neg_log_mu1(res.x) <= neg_log_mu1(hi) else hi
    return best if log else math.exp(best)


def paper_constants(cs: ConditionSet, inp: ChainInputs, margin: float = 1e-3) -> dict:
    """The paper's own choice (midpoints of its b1, b2 intervals) through both chains.

    Returns {"corrected": constants with the best eps1, "printed": constants with eps1 the
    midpoint of the printed eps1 interval (read its printed-chain fields)}.
    """
    b1 = 0.5 * float(paper_b1_bound(inp.d_lo, inp.d_hi))
    b2 = 0.5 * float(paper_b2_bound(b1, inp.d_lo, inp.d_hi))
    corrected = gain_constants(cs, inp, b1, b2, log_eps1=best_eps1(cs, inp, b1, b2, margin, log=True))
    printed = gain_constants(cs, inp, b1, b2, log_eps1=eps1_bounds(b1, b2, cs, inp)["printed"] - math.log(2))
    return {
        "b1": b1,
        "b2": b2,
        "eps1_printed_midpoint": printed.eps1,
        "corrected": corrected,
        "printed": printed,
    }
