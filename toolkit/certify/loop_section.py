"""The certificate's `sampled_loop` section: the loop as implemented (sample time, hold, actuator
nodes, implementation) with a fixed estimate, computed exactly by the analysis layer
(docs/robustness.md).  Its part of the verdict: with the delay known, the implemented loop is
stable at every true delay of [D_lo, D_hi] (a grid of `CertifySettings.delay_points` delays, the
design's own among them) and defined there (D/K >= Ts, else the node next to the actuator reads a
command not yet issued).  Beside it, informative: the worst modes' margins at the design's delay,
the robustness map over (D, Dh) and the true delays that the initial estimate Dh(0) stabilises
(what adaptation starts from)."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from ..analysis.certificate import sampled_loop_certificate
from ..analysis.figures import plot_bode, plot_map, plot_nyquist
from ..analysis.loopmodel import DesignLoops
from ..analysis.report import field_margins, margins_summary, worst_mode_response
from ..analysis.robustness import robustness_map
from ..analysis.timing import admissible
from ..model.design import Design
from .section import CertifySettings, Figure, Section, png

__all__ = ["sampled_loop_section"]


def _delays(design: Design, points: int) -> np.ndarray:
    dl = design.delay
    return np.unique(np.append(np.linspace(dl.lower, dl.upper, points), dl.true))


def _spectrum_figure(design: Design, rows: list[dict], limit: float) -> Figure:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    D = np.array([r["delay"] for r in rows])
    rad = np.array([np.nan if r["spectral_radius"] is None else r["spectral_radius"] for r in rows])
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ok = np.isfinite(rad)
    ax.plot(D[ok], rad[ok], "o-", label="known-delay spectral radius")
    if not ok.all():
        ax.axvspan(design.delay.lower, limit, color="0.85", zorder=0, label="D/K < Ts: not defined")
    ax.axhline(1.0, color="k", lw=1, ls="--", label="r = 1")
    ax.axvline(design.delay.true, color="k", lw=0.8, ls=":", label="design's D")
    ax.set_xlabel("true delay D = Dh [s]")
    ax.set_ylabel("spectral radius r")
    ax.set_title(f"{design.name}: the loop as implemented, delay known")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return Figure("sampled_loop_spectrum.png", "Spectral radius of the implemented loop, delay known, over [D_lo, D_hi]", png(fig))


def _file_figures(design: Design, loops: DesignLoops, cert, rmap) -> tuple[Figure, ...]:
    w, L, title = worst_mode_response(design, loops, cert)
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        made = (
            (plot_map(rmap, t / "robustness_map.png"), "Spectral radius over (true D, fixed Dh); green: the delays Dh(0) stabilises"),
            (plot_nyquist(w, L, title, t / "nyquist.png"), "Nyquist diagram of the worst mode, loop broken at the actuator"),
            (plot_bode(w, L, title, t / "bode.png"), "Bode diagram of the worst mode"),
        )
        return tuple(Figure(p.name, caption, p.read_bytes()) for p, caption in made)


def sampled_loop_section(design: Design, settings: CertifySettings, context: dict) -> Section:
    """sampled_loop: the known-delay spectral radius over [D_lo, D_hi], the margins at the design's
    delay, the robustness map and the stable delays at Dh(0); passes when the known-delay loop is
    defined and stable on the whole delay grid."""
    dl, Ts = design.delay, design.simulation.sample_time
    loops = DesignLoops(design)
    K = loops.K
    rows, gaps, unstable = [], [], []
    for D in _delays(design, settings.delay_points):
        if not admissible(float(D), Ts, K):
            rows.append({"delay": float(D), "admissible": False, "spectral_radius": None, "decay_rate": None, "worst": None})
            gaps.append(float(D))
            continue
        c = sampled_loop_certificate(design, float(D), float(D), loops=loops)
        rows.append({"delay": float(D), "admissible": True, "spectral_radius": c.spectral_radius,
                     "decay_rate": c.decay_rate, "worst": {"field": c.worst[0], "mode": c.worst[1]},
                     "resolved": c.resolved})
        if not c.stable or not c.resolved:
            unstable.append(c)
    own = sampled_loop_certificate(design, dl.true, dl.true, loops=loops)
    margins = field_margins(design, own, loops)
    rmap = robustness_map(design, points=settings.map_points, dhat=dl.initial_estimate)
    reasons = []
    if gaps:
        k_max = math.floor(dl.lower / Ts * (1 + 1e-12))
        reasons.append(
            f"the implemented loop is not defined for true delays below K Ts = {K * Ts:.4g} s (D/K < Ts: the node next "
            f"to the actuator would read a command not yet issued), {len(gaps)} of the {len(rows)} delays checked in "
            f"[{dl.lower:g}, {dl.upper:g}]: take grid.actuator_nodes <= {k_max + 1} or simulation.sample_time <= "
            f"{dl.lower / K:.4g}"
        )
    if unstable:
        worst = max(unstable, key=lambda c: c.spectral_radius)
        what = "unstable" if not worst.stable else "not resolved in double precision"
        reasons.append(
            f"with the delay known the implemented loop ({worst.implementation}, Ts = {Ts:g} s) is {what} at "
            f"{len(unstable)} of the {len(rows) - len(gaps)} delays checked: spectral radius {worst.spectral_radius:.6g} "
            f"at D = {worst.delay:.4g} s ({worst.worst[0]} mode n = {worst.worst[1]}, "
            f"{'grows' if worst.decay_rate < 0 else 'decays'} like exp({-worst.decay_rate:.3g} t))"
        )
    stable_at_dh0 = [list(iv) for iv in rmap.stable_delays]
    notes = [
        "with Dh fixed at Dh(0) = {:g} the loop is stable for D in {}".format(
            dl.initial_estimate, ", ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in stable_at_dh0) or "no delay of the grid"
        )
    ]
    data = {
        "implementation": own.implementation,
        "sample_time": Ts,
        "actuator_nodes": design.grid.actuator_nodes,
        "hold": own.hold,
        "known_delay": rows,
        "at_design_delay": {k: v for k, v in own.to_dict().items() if k not in ("modes", "counts")},
        "margins": {name: margins_summary(m) for name, m in margins.items()},
        "robustness_map": rmap.to_dict()["map"],
        "stable_delays_at_dhat0": {"dhat": dl.initial_estimate, "intervals": stable_at_dh0},
    }
    figures = (_spectrum_figure(design, rows, K * Ts), *_file_figures(design, loops, own, rmap))
    return Section("sampled_loop", data, not reasons, tuple(reasons), tuple(notes), figures)
