"""Figures of the analysis (`formation robustness --out DIR`): the robustness map as a heat map of
the spectral radius over (true D, Dh) with the stability boundary r = 1, and the Nyquist and Bode
diagrams of the worst mode's loop gain L = -G broken at the actuator.  matplotlib runs with the
Agg backend; only finite values are drawn."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .robustness import RobustnessMap

__all__ = ["FIGURES", "plot_bode", "plot_map", "plot_nyquist"]

FIGURES = ("robustness_map.png", "nyquist.png", "bode.png")


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_map(rmap: RobustnessMap, path) -> Path:
    """The spectral radius over (true D, Dh), log colour scale centred on r = 1, with the contour
    r = 1 and the diagonal D = Dh (the known delay).

    Parameters
    ----------
    rmap : RobustnessMap
        The map.
    path : str or os.PathLike
        The PNG to write.

    Returns
    -------
    pathlib.Path
    """
    D, Dh = np.asarray(rmap.delays), np.asarray(rmap.estimates)
    logr = np.log10(np.ma.masked_invalid(rmap.spectral_radius))
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    span = float(np.nanmax(np.abs(logr.filled(np.nan)))) if logr.count() else 1.0
    span = span if np.isfinite(span) and span > 0 else 1.0
    mesh = ax.pcolormesh(D, Dh, logr, cmap="RdBu_r", vmin=-span, vmax=span, shading="nearest")
    fig.colorbar(mesh, ax=ax, label="log10 spectral radius (> 0: unstable)")
    if logr.count() and np.nanmin(logr.filled(np.nan)) < 0 < np.nanmax(logr.filled(np.nan)):
        ax.contour(D, Dh, logr.filled(np.nan), levels=[0.0], colors="k", linewidths=1.5)
    ax.plot([D.min(), D.max()], [D.min(), D.max()], "k:", lw=1, label="Dh = D")
    for lo, hi in rmap.stable_delays:
        ax.plot([lo, hi], [rmap.dhat, rmap.dhat], color="limegreen", lw=4, solid_capstyle="butt")
    ax.set_xlabel("true delay D [s]")
    ax.set_ylabel("fixed estimate Dh [s]")
    ax.set_title(f"{rmap.design}: {rmap.implementation}, Ts = {rmap.sample_time:g} s (black: r = 1)")
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, Path(path))


def plot_nyquist(w: np.ndarray, L: np.ndarray, title: str, path) -> Path:
    """The Nyquist diagram of L(e^{j w Ts}) with the critical point -1 and the unit circle.

    Parameters
    ----------
    w : ndarray
        Frequencies (rad/s).
    L : ndarray
        The loop gain there.
    title : str
        The figure's title.
    path : str or os.PathLike
        The PNG to write.

    Returns
    -------
    pathlib.Path
    """
    ok = np.isfinite(L)
    fig, ax = plt.subplots(figsize=(5.6, 5.2))
    ax.plot(L[ok].real, L[ok].imag, "b-", lw=1, label="L(e^{j w Ts})")
    if np.all(w >= 0):
        ax.plot(L[ok].real, -L[ok].imag, "b--", lw=0.7, alpha=0.6, label="w < 0")
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(t), np.sin(t), "k:", lw=0.8)
    ax.plot([-1], [0], "r+", ms=12, mew=2, label="-1")
    lim = max(2.0, min(10.0, 1.2 * float(np.max(np.abs(L[ok]))) if ok.any() else 2.0))
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save(fig, Path(path))


def plot_bode(w: np.ndarray, L: np.ndarray, title: str, path) -> Path:
    """The Bode diagram of L(e^{j w Ts}) up to the Nyquist frequency.

    Parameters
    ----------
    w : ndarray
        Frequencies (rad/s).
    L : ndarray
        The loop gain there.
    title : str
        The figure's title.
    path : str or os.PathLike
        The PNG to write.

    Returns
    -------
    pathlib.Path
    """
    keep = (w > 0) & np.isfinite(L)
    w, L = w[keep], L[keep]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    a1.semilogx(w, 20 * np.log10(np.maximum(np.abs(L), 1e-300)), "b-", lw=1)
    a1.axhline(0.0, color="k", lw=0.6)
    a1.set_ylabel("|L| [dB]")
    a1.set_title(title)
    a2.semilogx(w, np.degrees(np.unwrap(np.angle(L))), "b-", lw=1)
    a2.axhline(-180.0, color="r", lw=0.6, ls="--")
    a2.set_ylabel("arg L [deg]")
    a2.set_xlabel("w [rad/s]")
    return _save(fig, Path(path))
