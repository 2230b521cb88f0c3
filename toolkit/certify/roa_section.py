"""The certificate's `roa` section: the empirical region of attraction of the design's own update
law (`formation roa`, docs/adaptation.md), beside the proof's Omega(0) and the certified M1.

Its part of the verdict: an empirical radius of at least 1 at the design's delay (r = 1 is the
design's own initial condition).  `--quick` runs r = 1 only (is the design's start inside?); the
full certificate scans r = 0.1, 1, 10, 100 and bisects to 5 % (`formation roa --delays N`
searches more delays; the known-delay spectrum over [D_lo, D_hi] is the sampled_loop section's).
The runs are serial: a certificate runs on one worker of the batch (a process of the pool or a
Dask worker); measured, a pool of two for one design's search saved nothing (its start-up cost
what the parallel runs gained).  Beside it, what the theorem says: whether M1 covers the
design's initial condition, Omega(0) at the radius against M1."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

from ..model.design import Design
from ..sim.plots import plot_roa
from ..sim.roa import empirical_roa
from .section import CertifySettings, Figure, Section

__all__ = ["roa_section"]


def _figure(doc: dict) -> Figure:
    with tempfile.TemporaryDirectory() as tmp:
        p = plot_roa(doc, Path(tmp) / "roa.png")
        return Figure("roa.png", "Empirical region of attraction: every run over (scale r, true delay D)", p.read_bytes())


def _theorem_note(entry: dict, log10_M1: float | None) -> str:
    """Whether the theorem's region covers the initial condition at the empirical radius."""
    lo = entry.get("log10_omega0")
    if lo is None or log10_M1 is None:
        return "the theorem gives no region to compare with"
    covered = lo < log10_M1
    return (
        f"the theorem's region Psi1(0) < M1 = 10^{log10_M1:.1f} {'covers' if covered else 'does not cover'} the "
        f"initial condition at the empirical radius (Omega(0) = 10^{lo:.2f}, {lo - log10_M1:.1f} decades "
        f"{'below' if covered else 'above'} M1): the verdict rests on the runs, not on the theorem"
    )


def roa_section(design: Design, settings: CertifySettings, context: dict) -> Section:
    """roa: the empirical radius of the design's law (worst delay), Omega(0) and M1; passes when the
    radius is at least 1."""
    law = design.adaptation.law
    report = empirical_roa(design, (law,), delays=settings.roa_delays, workers=1,
                           grid=settings.roa_grid)
    doc = report.to_dict()
    entry = doc["empirical"][law]
    log10_M1 = doc["certified"]["log10_M1"]
    radius = entry["radius"]
    reasons = []
    if radius is None:
        reasons.append("no true delay of the search lets even the known-delay loop regulate: no radius to measure")
    elif radius < 1.0:
        reasons.append(
            f"the {law} law's empirical region of attraction has radius {radius:.3g} < 1 at D = {entry['delay']:.4g} s: "
            "the design's own initial condition is outside it"
        )
    skipped = [d["D"] for d in doc["delays"] if not d["used"]]
    notes = [_theorem_note(entry, log10_M1)]
    if skipped:
        notes.append("left out (the known-delay loop does not regulate there): D = " + ", ".join(f"{d:.4g}" for d in skipped))
    if entry.get("capped"):
        notes.append(f"the radius reached the search's cap ({radius:g}): the region is at least that large")
    data = {
        "law": law,
        "radius": radius,
        "capped": entry.get("capped"),
        "worst_delay": entry.get("delay"),
        "monotone": entry.get("monotone"),
        "omega0": entry.get("omega0"),
        "log10_omega0": entry.get("log10_omega0"),
        "M1": doc["certified"]["M1"],
        "log10_M1": log10_M1,
        "log10_omega0_over_M1": entry.get("log10_omega0_over_M1"),
        "covered_by_theorem": (entry.get("log10_omega0") is not None and log10_M1 is not None
                               and entry["log10_omega0"] < log10_M1),
        "per_delay": [{k: p[k] for k in ("D", "radius", "capped", "fails_at", "monotone", "runs")} for p in entry["per_delay"]],
        "delays": doc["delays"],
        "runs": len(entry["runs"]),
        "norm": doc["certified"]["norm"],
    }
    if radius is not None and not math.isfinite(radius):
        data["radius"] = None
    return Section("roa", data, not reasons, tuple(reasons), tuple(notes), (_figure(doc),))
