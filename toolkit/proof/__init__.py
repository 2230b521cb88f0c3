"""The proof layer (Section 5): what double precision can compute of a design (`conditioning`),
the gain conditions of (equ-P11-adp) as CasADi expressions (`conditions`), the paper's closed-form
bounds against them (`paper`), the Lyapunov chain to mu1 and M1 (`lyapunov`), L1, R1, R2 from the
kernels (`norms`), the region of attraction M1 maximised over (b1, b2, eps1) (`roa`), the sigmas
beyond the paper (`sigmas`), the whole report of `formation gains` (`gains`), and what the
normalised update law takes from the proof (`normalizer`: b1, b2; `functional`, `ratebound`,
`psi1`: the Lyapunov functional in numpy, the rate bound |Dh'| <= rho C, Psi1 of Theorem 1).  Depends on the
kernels, model and numerics layers."""

from .conditioning import CheckReport, check_design
from .gains import GainsReport, gains_report
from .normalizer import normalizer_weights

__all__ = ["CheckReport", "GainsReport", "check_design", "gains_report", "normalizer_weights"]
