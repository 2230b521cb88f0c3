"""What a report of the implemented loop shows beside its spectral radius (`formation robustness`,
the certificate's `sampled_loop` section): each field's worst mode with its margins, their summary
in the issue's keys, and the worst mode's loop gain L = -G over frequency for its Nyquist and Bode
figures (docs/robustness.md)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..model.design import Design
from .certificate import SampledLoopCertificate, sampled_loop_certificate
from .lagloop import LagLoop
from .loopmodel import CommandFilterModel, DesignLoops
from .margins import ModeMargins, frequency_grid, mode_margins
from .timing import LoopTiming

__all__ = ["field_margins", "margins_summary", "worst_mode_response"]


def field_margins(design: Design, cert: SampledLoopCertificate, loops: DesignLoops) -> dict[str, ModeMargins]:
    """Each field's worst mode at the certificate's point, and its margins (fields with equal
    target parameters share their loop, so their margins are computed once).

    Parameters
    ----------
    design : Design
        The design.
    cert : SampledLoopCertificate
        The point (D, Dh, Ts, implementation) over both fields.
    loops : DesignLoops
        Its static data.

    Returns
    -------
    dict
        field name -> ModeMargins of that field's worst mode.
    """
    D, Dh, Ts, impl = cert.delay, cert.dhat, cert.sample_time, cert.implementation
    margins, done = {}, {}
    for fs in design.fields:
        key = (complex(fs.target.lam), complex(fs.target.beta))
        if key in done:
            margins[fs.name] = dataclasses.replace(done[key], field=fs.name)
            continue
        own = sampled_loop_certificate(design, D, Dh, Ts, impl, loops=loops, fields=(fs.name,))
        margins[fs.name] = done[key] = mode_margins(design, fs.name, own.worst[1], D, Dh, Ts, impl, loops=loops,
                                                    radius=own.spectral_radius)
    return margins


def margins_summary(m: ModeMargins) -> dict:
    """One field's margins in the keys of `formation robustness --json`: the delay margin of a
    loop already unstable at D is None (no extra delay is tolerated, not even none).

    Parameters
    ----------
    m : ModeMargins
        The margins of a mode.

    Returns
    -------
    dict
        mode, gain {lower, upper}, phase (degrees), disk (alpha), delay (seconds or None).
    """
    d = m.to_dict()
    delay = d["delay"]["seconds"]
    return {"mode": d["mode"], "gain": {"lower": d["gain"]["lower"], "upper": d["gain"]["upper"]},
            "phase": d["phase"]["degrees"], "disk": d["disk"]["alpha"], "delay": None if math.isnan(delay) else delay}


def worst_mode_response(design: Design, loops: DesignLoops, cert: SampledLoopCertificate) -> tuple[np.ndarray, np.ndarray, str]:
    """The worst mode's loop gain, broken at the actuator, on its frequency grid.

    Parameters
    ----------
    design : Design
        The design.
    loops : DesignLoops
        Its static data.
    cert : SampledLoopCertificate
        The point; its worst field and mode are taken.

    Returns
    -------
    (ndarray, ndarray, str)
        w (P,) rad/s, L (P,) complex, and a title naming the point.
    """
    name, n = cert.worst
    timing = LoopTiming(cert.delay, cert.sample_time, loops.K, cert.hold)
    filt = CommandFilterModel.of(design, cert.dhat, cert.sample_time, cert.implementation)
    loop = LagLoop.build(loops.field(name, cert.dhat), n, timing, filt)
    w, L = frequency_grid(loop)
    title = f"{design.name}: {name}, n = {n}, D = {cert.delay:g}, Dh = {cert.dhat:g} ({cert.implementation})"
    return w, L, title
