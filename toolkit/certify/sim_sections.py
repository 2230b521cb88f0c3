"""The certificate's simulations: the loop as implemented, run on the agent network (exact backend,
compiled controller) with the delay known, with the estimate fixed at Dh(0), and adaptive under
each update law.  The adaptive run under the design's own law, from the design's own initial
condition, is the verdict's run: it must not diverge (that it regulates, L2 error <= 1e-6 of
error(0), the roa section's run at r = 1 decides, over twice t_end).  The other law's run is
reported beside it (docs/adaptation.md compares them)."""

from __future__ import annotations

import numpy as np

from ..model.design import LAWS, Design
from ..sim.loop import simulate
from ..sim.options import SimulationOptions
from ..sim.result import SimulationResult
from .section import CertifySettings, Figure, Section, png

__all__ = ["REGULATION_RATIO", "run_summary", "simulations_section"]

#: A run regulates when its L2 error at t_end is at most this fraction of the initial one.
REGULATION_RATIO = 1e-6


def run_summary(r: SimulationResult) -> dict:
    """The numbers a certificate keeps of one run: error ratio, Dh(t_end), divergence, time to
    1e-3 of the initial error, peak command, wall time."""
    e = r.error_total
    ratio = float(e[-1] / e[0]) if e[0] > 0 else None
    below = np.flatnonzero(e <= 1e-3 * e[0]) if e[0] > 0 else np.array([], dtype=int)
    peak = max(float(np.max(np.abs(r.U[f]))) for f in r.U) if r.t.size else 0.0
    return {
        "regulates": bool(not r.diverged and ratio is not None and ratio <= REGULATION_RATIO),
        "diverged": bool(r.diverged),
        "diverged_at": r.diverged_at,
        "message": r.message,
        "error_initial": float(e[0]),
        "error_final": float(e[-1]),
        "error_ratio": ratio,
        "dhat_initial": float(r.dhat[0, 0]),
        "dhat_final": float(r.dhat[-1, 0]),
        "time_to_1e-3": float(r.t[below[0]]) if below.size else None,
        "peak_command": peak,
        "t_end": float(r.t[-1]),
        "wall_time_s": float(r.wall_time_s),
    }


def _runs(design: Design) -> dict[str, SimulationOptions]:
    dl = design.delay
    runs = {"known_delay": SimulationOptions(adapt=False, dhat=dl.true)}
    if dl.initial_estimate != dl.true:
        runs["fixed_dhat0"] = SimulationOptions(adapt=False, dhat=dl.initial_estimate)
    for law in LAWS:
        runs[f"adaptive_{law}"] = SimulationOptions(law=law)
    return runs


def _figures(design: Design, results: dict[str, SimulationResult]) -> tuple[Figure, ...]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    for name, r in results.items():
        e = r.error_total
        ax.semilogy(r.t, np.where(e > 0, e, np.nan), label=name.replace("_", " ") + (" (diverged)" if r.diverged else ""))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("L2 tracking error")
    ax.set_title(f"{design.name}: the loop as implemented")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    figs = [Figure("simulations_error.png", "L2 tracking error of every run (log scale)", png(fig))]
    adaptive = {k: r for k, r in results.items() if k.startswith("adaptive")}
    if adaptive:
        fig, ax = plt.subplots(figsize=(7, 3.0))
        for name, r in adaptive.items():
            ax.plot(r.t, r.dhat[:, 0], label=name.replace("_", " "))
        for y, style, lab in ((design.delay.true, "--", "D"), (design.delay.lower, ":", "D_lo"), (design.delay.upper, ":", "D_hi")):
            ax.axhline(y, ls=style, c="k", lw=0.8, label=lab)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("delay estimate Dh")
        ax.legend(fontsize=8)
        figs.append(Figure("simulations_dhat.png", "The delay estimate of the adaptive runs against D", png(fig)))
    return tuple(figs)


def simulations_section(design: Design, settings: CertifySettings, context: dict) -> Section:
    """simulations: every run's summary over the design's t_end; passes when the adaptive run under
    the design's law does not diverge (whether it regulates, to 1e-6 of its initial error, is the
    roa section's run at r = 1, over twice t_end)."""
    results = {name: simulate(design, opts) for name, opts in _runs(design).items()}
    data = {name: run_summary(r) for name, r in results.items()}
    context["runs"] = results
    verdict_run = f"adaptive_{design.adaptation.law}"
    data["verdict_run"] = verdict_run
    ad = data[verdict_run]
    reasons = ()
    if ad["diverged"]:
        law, at = design.adaptation.law, ad["diverged_at"]
        why = f"the adaptive loop ({law} law) from the design's own initial condition diverged at t = {at:.3g} s"
        reasons = (f"{why} ({ad['message']})",)
    notes = []
    kd = data["known_delay"]
    if not kd["regulates"]:
        notes.append(
            "even with the delay known the loop does not regulate: "
            + (f"it diverged at t = {kd['diverged_at']:.3g} s" if kd["diverged"] else f"error ratio {kd['error_ratio']:.3g}")
        )
    if not ad["diverged"] and not ad["regulates"]:
        notes.append(
            f"by t_end = {ad['t_end']:.3g} s the adaptive error fell to {ad['error_ratio']:.3g} of the initial one, not yet "
            f"{REGULATION_RATIO:g}: the roa section's run at r = 1 (twice as long) decides whether it regulates"
        )
    if ad["regulates"] and abs(ad["dhat_final"] - design.delay.true) > 0.05 * design.delay.true:
        notes.append(
            f"the estimate settled at Dh = {ad['dhat_final']:.4g}, not at D = {design.delay.true:g}: "
            "the loop regulates without identifying the delay"
        )
    return Section("simulations", data, not ad["diverged"], reasons, tuple(notes), _figures(design, results))
