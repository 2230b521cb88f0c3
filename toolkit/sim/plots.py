"""Figures of a simulation run (Section 6: fig:6-formation, fig:6-control, figure2, fig:6-error).

Only finite data is ever plotted: a diverged run is cut at its last finite sample by the
simulator, and logarithmic axes mask non-positive values.  matplotlib runs with the Agg backend.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .loop import SNAPSHOT_TIMES, TRACKED_RINGS

__all__ = [
    "FIGURES",
    "make_figures",
    "plot_formation",
    "plot_controls",
    "plot_delay_estimate",
    "plot_tracking_errors",
    "plot_l2_comparison",
    "plot_roa",
]

FIGURES = ("formation.png", "control.png", "delay_estimate.png", "tracking_errors.png", "l2_error.png")



def _save(fig, path: Path) -> Path:
    """Lay out, write the PNG and free the figure."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

def _finite(*arrays) -> bool:
    return all(np.all(np.isfinite(a)) for a in arrays)


def _positive(y):
    y = np.asarray(y, dtype=float)
    return np.where(y > 0, y, np.nan)


def _title(result) -> str:
    tail = f", diverged at t = {result.diverged_at:.3g} s" if result.diverged else ""
    return f"{result.design_name} ({result.backend}, {result.kernels} kernels{tail})"


def _snapshot_frames(result) -> list[tuple[int, str]]:
    """Frame indices at the paper's times within the run, and the last frame of a diverged run."""
    tf = result.t_frame
    picks = []
    for t in SNAPSHOT_TIMES:
        if t <= tf[-1] + 1e-9:
            i = int(np.argmin(np.abs(tf - t)))
            picks.append((i, f"t = {tf[i]:.3g} s"))
    if result.diverged and (not picks or picks[-1][0] != tf.size - 1):
        picks.append((tf.size - 1, f"t = {tf[-1]:.3g} s (last before divergence)"))
    return picks


def plot_formation(result, path: Path) -> Path:
    """3-D snapshots of the agents (fig:6-formation): the agent grid as a wireframe, closed around."""
    picks = _snapshot_frames(result)
    cols = min(3, len(picks))
    rows = int(np.ceil(len(picks) / cols))
    fig = plt.figure(figsize=(4.2 * cols, 3.8 * rows))
    for j, (i, label) in enumerate(picks):
        ax = fig.add_subplot(rows, cols, j + 1, projection="3d")
        X, Y, Z = (np.concatenate([a, a[:, :1]], axis=1) for a in (result.frames[k][i] for k in "xyz"))
        if _finite(X, Y, Z):
            ax.plot_wireframe(X, Y, Z, rstride=max(1, X.shape[0] // 25), cstride=1, linewidth=0.4)
        tx, ty, tz = (result.formation["u"].real, result.formation["u"].imag, result.formation["z"].real)
        ax.scatter(tx[[0, -1]].ravel(), ty[[0, -1]].ravel(), tz[[0, -1]].ravel(), s=2, c="tab:red", alpha=0.4)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("z")
    fig.suptitle(_title(result) + "; red: target leader rings", fontsize=10)
    return _save(fig, path)


def plot_controls(result, path: Path) -> Path:
    """The commands issued at the leaders (fig:6-control), every agent of ring M."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    U = result.U
    for ax, (vals, name) in zip(axes, ((U["u"].real, "Re U (x)"), (U["u"].imag, "Im U (y)"), (U["z"].real, "Z (z)"))):
        ax.plot(result.t, vals, linewidth=0.5)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(_title(result) + ": commands issued at t (applied at t + D)", fontsize=10)
    return _save(fig, path)


def plot_delay_estimate(result, path: Path) -> Path:
    """Dh' and Dh (figure2), with the true delay and the bounds, and beside them the Lyapunov
    functional V(t) = V_u + V_z with the normaliser (docs/adaptation.md)."""
    fig, (a, b, c) = plt.subplots(3, 1, figsize=(8, 8.5), sharex=True)
    same = np.array_equal(result.dhat[:, 0], result.dhat[:, 1])
    labels = ("shared",) if same else ("u", "z")
    for i, lab in enumerate(labels):
        a.plot(result.t, result.dhat_dot[:, i], label=lab, linewidth=0.8)
        b.plot(result.t, result.dhat[:, i], label=lab, linewidth=1.0)
    a.set_ylabel("dDh/dt = rho Proj{tau / n}")
    a.set_yscale("symlog", linthresh=1e-3)
    for y, style, lab in ((result.delay_true, "--", "D"), (result.delay_lower, ":", "D_lo"), (result.delay_upper, ":", "D_hi")):
        b.axhline(y, linestyle=style, color="k", linewidth=0.8, label=lab)
    b.set_ylabel("Dh")
    b.legend(fontsize=8)
    c.semilogy(result.t, _positive(result.V.sum(axis=1)), label="V = V_u + V_z", linewidth=1.0)
    norm = result.normaliser[:, 0]
    if np.any(np.isfinite(norm) & (norm != 1.0)):
        c.semilogy(result.t, _positive(norm - 1.0), "--", label="N (normaliser - 1)", linewidth=0.8)
    c.axhline(1.0, color="k", linestyle=":", linewidth=0.8)
    c.set_ylabel(f"Lyapunov functional ({result.options.get('functional', 'L2')})")
    c.set_xlabel("t [s]")
    c.legend(fontsize=8)
    for ax in (a, b, c):
        ax.grid(alpha=0.3)
    a.set_title(_title(result) + f"; law: {result.options.get('law', 'paper')}", fontsize=10)
    return _save(fig, path)


def _tracked(M: int) -> list[int]:
    """The paper's rings i = 5, 15, 30, 51 (1-based), scaled to M rings when M != 51."""
    return sorted({min(M, max(1, round(i * M / 51))) for i in TRACKED_RINGS})


def plot_tracking_errors(result, path: Path) -> Path:
    """Ring errors of rings i = 5, 15, 30, 51 and the average over all agents (fig:6-error a, b)."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    M = result.s.size
    for ax, f, name in zip(axes, ("u", "z"), ("horizontal |u - ubar|", "vertical |z - zbar|")):
        for i in _tracked(M):
            ax.semilogy(result.t, _positive(result.error_ring[f][:, i - 1]), linewidth=0.8, label=f"ring i = {i}")
        ax.semilogy(result.t, _positive(result.error_mean[f]), "k", linewidth=1.2, label="average, all agents")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(_title(result) + ": RMS error of each ring", fontsize=10)
    return _save(fig, path)


def plot_l2_comparison(result, companion, path: Path) -> Path:
    """L2 tracking error with adaptation versus a fixed (mismatched) Dh (fig:6-error c, d)."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for ax, f in zip(axes, ("u", "z")):
        lab = "adaptive" if result.options.get("adaptive") else f"Dh = {result.dhat_initial:g}"
        ax.semilogy(result.t, _positive(result.error_l2[f]), label=lab)
        if companion is not None:
            tail = f", diverged at {companion.diverged_at:.3g} s" if companion.diverged else ""
            ax.semilogy(companion.t, _positive(companion.error_l2[f]), "--",
                        label=f"fixed Dh = {companion.dhat_initial:g} (D = {companion.delay_true:g}){tail}")
        ax.set_ylabel(f"||{f} - {f}bar||_L2")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(_title(result), fontsize=10)
    return _save(fig, path)


def make_figures(result, companion, out_dir) -> list[Path]:
    """All five figures into out_dir; returns their paths."""
    out = Path(out_dir)
    names = dict(zip(("formation", "control", "delay", "errors", "l2"), FIGURES))
    return [
        plot_formation(result, out / names["formation"]),
        plot_controls(result, out / names["control"]),
        plot_delay_estimate(result, out / names["delay"]),
        plot_tracking_errors(result, out / names["errors"]),
        plot_l2_comparison(result, companion, out / names["l2"]),
    ]


def plot_roa(report: dict, path: Path) -> Path:
    """The empirical region of attraction (`formation roa`): every run over (r, D), regulated
    (o), not regulated (s) or diverged (x), one panel per law, the radius at each delay marked."""
    laws = list(report["empirical"])
    fig, axes = plt.subplots(1, len(laws), figsize=(6 * len(laws), 4.2), squeeze=False, sharey=True)
    styles = {"regulated": ("o", "tab:green"), "not regulated": ("s", "tab:orange"), "diverged": ("x", "tab:red")}
    for ax, law in zip(axes[0], laws):
        entry = report["empirical"][law]
        for run in entry["runs"]:
            kind = "regulated" if run["regulated"] else ("diverged" if run["diverged"] else "not regulated")
            marker, color = styles[kind]
            ax.scatter(run["r"], run["D"], marker=marker, c=color, s=28)
        for p in entry["per_delay"]:
            if p["radius"] > 0:
                ax.plot([p["radius"]], [p["D"]], "k|", markersize=18)
        for kind, (marker, color) in styles.items():
            ax.scatter([], [], marker=marker, c=color, label=kind)
        ax.set_xscale("log")
        ax.set_xlabel("scale r of the initial deviation")
        radius = entry["radius"]
        ax.set_title(f"{law}: radius {radius:.3g}{' (capped)' if entry['capped'] else ''}" if radius is not None else law,
                     fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("true delay D [s]")
    fig.suptitle(f"{report['design']}: empirical region of attraction (|: radius at each D)", fontsize=10)
    return _save(fig, path)
