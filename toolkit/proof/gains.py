"""Everything Section 5 asks of a design, in one plain-data report (`formation gains`).

design -> norms (L1, R1, R2) -> conditions (admissibility, the paper's bounds) -> chain (mu1, M1)
-> roa (optimal b1, b2, eps1; sigmas beyond the paper).  `GainsReport.to_dict()` is the JSON of
`formation gains --json` (keys in docs/cli-gains.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .conditions import SIGMA_PAPER, ConditionSet
from .lyapunov import ChainInputs, GainConstants, paper_constants
from .norms import ProofConstants, proof_constants
from .paper import PaperAssessment, assess_paper_bounds
from .roa import DEFAULT_MARGIN, Optimum, optimise_M1
from .sigmas import SigmaOptimum, maximise_area, maximise_kappa1

__all__ = ["GainsReport", "gain_optimum", "gains_report"]


@dataclass(frozen=True)
class GainsReport:
    """Section 5 for one design: norms, the paper's bounds, the paper's choice, the optimum, the sigmas."""

    design: str
    digest: str
    margin: float
    norms: ProofConstants
    paper: PaperAssessment
    paper_choice: dict  # b1, b2, eps1_printed_midpoint, "corrected" and "printed" GainConstants
    optimum: Optimum  # optimum.constants carries the printed chain at the same point too
    sigma_kappa1: SigmaOptimum
    sigma_area: SigmaOptimum

    def to_dict(self) -> dict:
        """The report as plain data.

        Returns
        -------
        dict
            The JSON of `formation gains --json` (keys in docs/cli.md).
        """
        g = self.optimum.constants
        pc: GainConstants = self.paper_choice["corrected"]
        pm: GainConstants = self.paper_choice["printed"]
        return {
            "design": self.design,
            "digest": self.digest,
            "b1": g.b1,
            "b2": g.b2,
            "eps1": g.eps1,
            "kappa1": g.kappa1,
            "zeta1": g.zeta1,
            "alpha": list(g.alpha),
            "L1": g.L1,
            "R1": g.R1,
            "R2": g.R2,
            "mu1": g.mu1,
            "mu1_terms": list(g.mu1_terms),
            "c_up": g.c_up,
            "M1": g.M1,
            "M1_paper_formula": g.M1_paper_formula,
            "M1_paper_choice": pc.M1,
            "paper_bounds_sound": self.paper.sound,
            "b2_conservatism": self.paper.b2_conservatism,
            "sigma_optimised": {
                "kappa1": self.sigma_kappa1.value,
                "sigmas": list(self.sigma_kappa1.sigmas),
                "kappa1_paper_sigmas": self.sigma_kappa1.paper_value,
                "kappa1_ratio": self.sigma_kappa1.ratio,
                "area_ratio": self.sigma_area.ratio,
                "area_sigmas": list(self.sigma_area.sigmas),
                "area_box_decades": self.paper.area_box_decades,
            },
            "area_ratio": self.paper.area_ratio,
            "log10": {
                "eps1": g.log10_eps1,
                "mu1": g.log10_mu1,
                "c_up": g.log10_c_up,
                "M1": g.log10_M1,
                "M1_paper_choice": pc.log10_M1,
                "L1": self.norms.log_L1 / math.log(10),
                "R1": self.norms.log_R1 / math.log(10),
                "R2": self.norms.log_R2 / math.log(10),
            },
            "eps1_bound": g.eps1_bound,
            "eps1_bound_printed": g.eps1_bound_printed,
            "active_term": g.active_term,
            "active_terms": list(self.optimum.active_terms),
            "deltas": list(g.deltas),
            "multipliers": self.optimum.multipliers,
            "mu1_terms_printed": list(g.mu1_terms_printed),
            "mu2": g.mu2,
            "R1_script": g.R1_script,
            "kappa1_paper_formula": g.kappa1_paper_formula,
            "margin": self.margin,
            "optimiser": {
                "starts": self.optimum.starts,
                "converged": self.optimum.converged,
                "wall_time": self.optimum.wall_time,
                "log_M1": self.optimum.log_M1,
            },
            "paper": {
                **self.paper.to_dict(),
                "b1": self.paper_choice["b1"],
                "b2": self.paper_choice["b2"],
                "eps1": pc.eps1,
                "constants": pc.to_dict(),
                "printed_midpoint_eps1": self.paper_choice["eps1_printed_midpoint"],
                "M1_paper_formula_midpoint_eps1": pm.M1_paper_formula,
                "mu1_terms_printed_midpoint_eps1": list(pm.mu1_terms_printed),
            },
            "norms": self.norms.to_dict(),
            "sigma_kappa1": self.sigma_kappa1.to_dict(),
            "sigma_area": self.sigma_area.to_dict(),
        }


def _chain(design, norms: ProofConstants) -> tuple[ChainInputs, ConditionSet]:
    d = design.delay
    inp = ChainInputs(design.adaptation.rho, d.lower, d.upper, norms.log_L1, norms.log_R1, norms.log_R2)
    return inp, ConditionSet(SIGMA_PAPER, d.lower, d.upper)


def gain_optimum(design, margin: float = DEFAULT_MARGIN, norms: ProofConstants | None = None) -> Optimum:
    """The optimum of M1 over (b1, b2, eps1) alone: `GainsReport.optimum` of `gains_report` with
    the same arguments, without the rest of the report (the paper's bounds, the sigmas)."""
    inp, cs = _chain(design, norms or proof_constants(design))
    return optimise_M1(cs, inp, margin)


def gains_report(design, margin: float = DEFAULT_MARGIN, norms: ProofConstants | None = None) -> GainsReport:
    """Everything Section 5 asks of a design (`formation gains`; a few seconds, the kernel norms
    dominate).

    Parameters
    ----------
    design : Design
        The validated design.
    margin : float
        Relative margin kept on every strict inequality of the optimisation.
    norms : ProofConstants, optional
        L1, R1, R2 computed beforehand (default: `toolkit.proof.norms.proof_constants(design)`).

    Returns
    -------
    GainsReport
        The norms, the paper's bounds and choice, the optimum of M1 and the sigma optima.
    """
    d = design.delay
    norms = norms or proof_constants(design)
    inp, cs = _chain(design, norms)
    opt = optimise_M1(cs, inp, margin)
    return GainsReport(
        design=design.name,
        digest=design.digest(),
        margin=margin,
        norms=norms,
        paper=assess_paper_bounds(d.lower, d.upper),
        paper_choice=paper_constants(cs, inp, margin),
        optimum=opt,
        sigma_kappa1=maximise_kappa1(d.lower, d.upper, True, margin),
        sigma_area=maximise_area(d.lower, d.upper, margin),
    )
