"""The certificate's sections that the proof layer computes: what double precision can compute
(`conditioning`, from `formation check`) and the stability proof's constants (`gains`, from
`formation gains`: the constants, M1, and whether the paper's bounds are sound)."""

from __future__ import annotations

import math

from ..model.design import Design
from ..proof.conditioning import FEASIBILITY_LIMIT, check_design
from ..proof.gains import gains_report
from .section import CertifySettings, Section

__all__ = ["conditioning_section", "gains_section"]


def conditioning_section(design: Design, settings: CertifySettings, context: dict) -> Section:
    """conditioning: the check report; passes when double precision can evaluate the predictor
    (eps exp(a D_hi) <= FEASIBILITY_LIMIT for every unstable mode, continuum kernels: the
    verdict of `formation check`)."""
    report = check_design(design)
    d = report.to_dict()
    passed = report.verdict == "ok"
    reasons = ()
    if not passed:
        worst = max(
            ((name, m) for name, f in report.fields.items() for m in f.modes), key=lambda nm: nm[1].feasibility
        )
        name, m = worst
        reasons = (
            (
                f"beyond double precision: the {name} mode n = {m.n} grows like exp({m.growth_rate:.3g} t), so the "
                f"predictor at D_hi = {design.delay.upper:g} cancels exp({m.growth_rate * design.delay.upper:.3g}) "
                f"and loses eps exp(a D_hi) = {m.feasibility:.3g} of its precision (limit {FEASIBILITY_LIMIT:g})"
            ),
        )
    summary = {
        "verdict": report.verdict,
        "feasibility": max(f["feasibility"] for f in d["fields"].values()),
        "unstable_modes": {k: f["unstable_modes"] for k, f in d["fields"].items()},
        "growth_over_delay": {k: f["growth_over_delay"] for k, f in d["fields"].items()},
        "kernel_peak": {k: f["kernel_peak"] for k, f in d["fields"].items()},
        "formation_difference": {k: f["steady_state_difference"] for k, f in d["fields"].items()},
        "messages": d["messages"],
    }
    context["check"] = report
    return Section("conditioning", summary, passed, reasons)


def gains_section(design: Design, settings: CertifySettings, context: dict) -> Section:
    """gains: L1, R1, R2, the optimised (b1, b2, eps1), mu1, c_up and M1 (corrected and as
    printed), whether the paper's closed-form bounds are sound.  Informative (passed None): the
    theorem's region enters the verdict only through the note on what M1 covers (roa)."""
    report = gains_report(design)
    g = report.to_dict()
    log10 = g["log10"]
    data = {
        "L1": g["L1"],
        "R1": g["R1"],
        "R2": g["R2"],
        "b1": g["b1"],
        "b2": g["b2"],
        "eps1": g["eps1"],
        "kappa1": g["kappa1"],
        "zeta1": g["zeta1"],
        "mu1": g["mu1"],
        "c_up": g["c_up"],
        "M1": g["M1"],
        "M1_paper_formula": g["M1_paper_formula"],
        "log10": {k: log10[k] for k in ("M1", "mu1", "c_up", "L1", "R1", "R2", "eps1")},
        "paper_bounds_sound": g["paper_bounds_sound"],
        "b2_conservatism": g["b2_conservatism"],
        "active_term": g["active_term"],
    }
    notes = [
        f"the proof's region of attraction is Psi1(0) < M1 = 10^{log10['M1']:.1f}"
        if log10["M1"] is not None
        else "the proof's chain gives no region (eps1 beyond its bound)"
    ]
    if not g["paper_bounds_sound"]:
        notes.append("the paper's closed-form bounds on b1, b2 admit inadmissible points")
    context["gains"] = report
    context["log10_M1"] = log10["M1"] if log10["M1"] is not None else -math.inf
    return Section("gains", data, None, (), tuple(notes))
