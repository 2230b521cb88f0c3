"""Margins of one mode of the implemented loop with the loop broken at the actuator
(docs/robustness.md §5).

Convention (`control.stability_margins`): the loop gain is L = -G, G the broken loop from the
command entering the delay line to the command issued (toolkit.analysis.lagloop), so that the
closed loop is 1 + L = 1 - G = 0.  L(e^{j w Ts}) is evaluated exactly from the structured form on
a grid of the unit circle (one FFT of the law's FIR) and refined by bisection at every crossing:

* gain margins: every crossing of the negative real axis, L = -1/k: scaling the loop by k puts an
  eigenvalue on the unit circle.  A real loop is real at w = 0 and w = pi/Ts, where such
  crossings sit at the ends of the half circle; a complex mode is read on the whole circle;
* phase margins: 180 + arg L at every |L| = 1 crossing;
* disk margin (balanced, skew 0): alpha = 1 / max_w |S - 1/2|, S = 1/(1 + L);
* loop-delay margin: the smallest extra delay at the actuator, in samples, that turns a crossover
  L(w_c) onto -1 (L e^{-j w Ts Delta});
* delay margin: how much extra TRUE delay the fixed-Dh loop tolerates, in whole samples
  (D + i Ts, i = 0, 1, ...; the plant and the actuator nodes both see D + i Ts), from the
  certificate of the field's every mode.

python-control's `stability_margins` on the frequency-response data gives the same phase margin
but misses the crossings at w = 0 and w = pi/Ts (it reports GM = inf there); its `disk_margins`
needs a StateSpace (order m + L + 2) and slycot for a complex mode's 2 x 2 form: it is called
where the state is small (`python_control` in the result), our own values are reported otherwise.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..model.design import Design
from .certificate import point_arguments, sampled_loop_certificate
from .lagloop import LagLoop
from .loopmodel import CommandFilterModel, DesignLoops, ModeLoop
from .timing import LoopTiming
from .winding import circle_response

__all__ = ["ModeMargins", "delay_margin", "frequency_grid", "mode_margins"]

#: python-control's disk_margins is called when the mode's state is at most this large; it and
#: stability_margins see at most this many frequencies of the grid (their cost grows with them).
CONTROL_STATES, DISK_POINTS, FRD_POINTS = 400, 500, 2000


def frequency_grid(loop: LagLoop, points: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(w, L(e^{j w Ts})) on the unit circle, w in [-pi/Ts, pi/Ts), exact (structured form).

    Parameters
    ----------
    loop : LagLoop
        The mode's loop.
    points : int, optional
        Points on the circle (default: 2^14 or 8 (L + 1), whichever is larger, a power of 2).

    Returns
    -------
    (ndarray, ndarray)
        Frequencies (rad/s), increasing, and the loop gain L = -G there.
    """
    Np = points or max(1 << 14, 1 << math.ceil(math.log2(8 * (loop.L + 1))))
    theta, G = circle_response(loop, 1.0, Np)
    w = np.where(theta > np.pi, theta - 2 * np.pi, theta) / loop.sample_time
    order = np.argsort(w)
    return w[order], -G[order]


def _golden_max(fun, a: float, b: float, it: int = 60) -> float:
    """max of a unimodal fun on [a, b] by golden-section search (the value)."""
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = fun(c), fun(d)
    for _ in range(it):
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = fun(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = fun(d)
    return max(fc, fd)


def _bisect(fun, a: float, b: float, it: int = 60) -> float:
    fa = fun(a)
    for _ in range(it):
        m = 0.5 * (a + b)
        fm = fun(m)
        if np.sign(fm) == np.sign(fa):
            a, fa = m, fm
        else:
            b = m
    return 0.5 * (a + b)


@dataclass(frozen=True)
class ModeMargins:
    """The margins of one mode (module docstring).

    Attributes
    ----------
    field : str
        "u" or "z".
    mode : int
        The angular mode n >= 0.
    spectral_radius : float
        Of the mode's closed loop.
    gain_margins : tuple of (float, float)
        (k, w): every k with k L(w) = -1 (k < 1: the loop tolerates a gain reduction down to k).
    gain_margin_lower, gain_margin_upper : float
        The nearest k below and above 1 (0 and inf when there is none).
    phase_margin : float
        Degrees, the smallest |180 + arg L| over the |L| = 1 crossings (inf: none).
    phase_crossover : float
        w (rad/s) of that crossing.
    disk_margin : float
        alpha = 1/max |S - 1/2|.
    disk_gain_margin_db, disk_phase_margin : float
        The disk's gain range (dB) and phase (degrees).
    loop_delay_margin : float
        Extra delay at the actuator, in samples, that destabilises (inf: none).
    delay_margin : float
        Extra true delay (seconds) the fixed-Dh loop tolerates, a whole number of samples; NaN
        when the loop is unstable at D already (or the margin was not asked for).
    delay_margin_samples : int
        The same in samples (i: D + i Ts stable, D + (i + 1) Ts not); -1 when unstable at D.
    python_control : dict
        python-control's stability_margins (frequency-response data) and disk_margins (when the
        state is small), for comparison.
    """

    field: str
    mode: int
    spectral_radius: float
    gain_margins: tuple
    gain_margin_lower: float
    gain_margin_upper: float
    phase_margin: float
    phase_crossover: float
    disk_margin: float
    disk_gain_margin_db: float
    disk_phase_margin: float
    loop_delay_margin: float
    delay_margin: float
    delay_margin_samples: int
    python_control: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain data (one field's `margins` of `formation robustness --json`).

        Returns
        -------
        dict
            mode, gain {lower, upper, crossings}, phase {degrees, frequency}, disk {alpha,
            gain_db, phase_degrees}, delay {seconds, samples}, loop_delay_samples, python_control.
        """
        return {
            "mode": self.mode,
            "spectral_radius": self.spectral_radius,
            "gain": {"lower": self.gain_margin_lower, "upper": self.gain_margin_upper,
                     "crossings": [[k, w] for k, w in self.gain_margins]},
            "phase": {"degrees": self.phase_margin, "frequency": self.phase_crossover},
            "disk": {"alpha": self.disk_margin, "gain_db": self.disk_gain_margin_db,
                     "phase_degrees": self.disk_phase_margin},
            "delay": {"seconds": self.delay_margin, "samples": self.delay_margin_samples},
            "loop_delay_samples": self.loop_delay_margin,
            "python_control": self.python_control,
        }


def _is_real(loop: LagLoop) -> bool:
    return not (np.any(loop.f.imag) or np.any(loop.residues.imag) or np.any(np.iscomplex(loop.rho)))


def mode_margins(design: Design, name: str, mode: int, delay=None, dhat=None, sample_time=None,
                 implementation=None, *, hold: str = "foh", loops: DesignLoops | None = None,
                 radius: float | None = None, true_delay: bool = True) -> ModeMargins:
    """The margins of one mode's loop (module docstring).

    Parameters
    ----------
    design : Design
        The design.
    name : {"u", "z"}
        The field.
    mode : int
        The angular mode n >= 0.
    delay, dhat, sample_time, implementation : optional
        The point, as `toolkit.sampled_loop_certificate` (defaults: the known delay at the
        design's Ts and implementation).
    hold : {"foh", "zoh"}
        The hold.
    loops : DesignLoops, optional
        Reused static data.
    radius : float, optional
        The mode's spectral radius, when already known.
    true_delay : bool
        Compute the true-delay margin (a scan of certificates).

    Returns
    -------
    ModeMargins
    """
    D, Dh, Ts, impl = point_arguments(design, delay, dhat, sample_time, implementation)
    loops = loops or DesignLoops(design)
    timing = LoopTiming(D, Ts, loops.K, hold)
    filt = CommandFilterModel.of(design, Dh, Ts, impl)
    fl = loops.field(name, Dh)
    loop = LagLoop.build(fl, int(mode), timing, filt)
    real = _is_real(loop)
    w, Lw = frequency_grid(loop)
    if real:
        keep = w >= 0
        w, Lw = w[keep], Lw[keep]
    Lf = lambda x: -complex(loop.loop_response(np.exp(1j * x * Ts)))

    gm = []
    s = np.sign(Lw.imag)
    inner = np.flatnonzero(s[:-1] * s[1:] < 0)
    if real:  # the ends, where a real loop is real, are taken below
        inner = inner[(inner > 0) & (inner < w.size - 2)]
    for i in inner:
        x = _bisect(lambda q: Lf(q).imag, w[i], w[i + 1])
        v = Lf(x)
        if v.real < 0:
            gm.append((1.0 / abs(v.real), x))
    if real:
        for x in (0.0, math.pi / Ts):
            v = Lf(x)
            if v.real < 0:
                gm.append((1.0 / abs(v.real), x))
    pm = []
    s = np.sign(np.abs(Lw) - 1.0)
    for i in np.flatnonzero(s[:-1] * s[1:] < 0):
        x = _bisect(lambda q: abs(Lf(q)) - 1.0, w[i], w[i + 1])
        v = Lf(x)
        pm.append((math.degrees(math.atan2(v.imag, v.real)) % 360.0 - 180.0, x, math.atan2(v.imag, v.real)))
    S = 1.0 / (1.0 + Lw)
    peak = lambda x: abs(1.0 / (1.0 + Lf(x)) - 0.5)
    i = int(np.argmax(np.abs(S - 0.5)))
    alpha = 1.0 / max(float(np.abs(S[i] - 0.5)), _golden_max(peak, w[max(i - 1, 0)], w[min(i + 1, w.size - 1)]))
    with np.errstate(divide="ignore"):
        dgm = 20 * math.log10((1 + alpha / 2) / (1 - alpha / 2)) if alpha < 2 else math.inf
    dpm = math.degrees(2 * math.atan(alpha / 2))
    ldm = math.inf
    for _, x, phi in pm:
        if abs(x) > 1e-12:
            for k in range(-3, 4):  # phi - w Ts Delta = -pi (mod 2 pi), Delta >= 0
                delta = (phi + math.pi + 2 * math.pi * k) / (x * Ts)
                if delta >= 0:
                    ldm = min(ldm, delta)
    lower = max((k for k, _ in gm if k < 1), default=0.0)
    upper = min((k for k, _ in gm if k > 1), default=math.inf)
    best_pm = min(pm, key=lambda p: abs(p[0])) if pm else (math.inf, math.nan, 0.0)
    r = radius if radius is not None else sampled_loop_certificate(
        design, D, Dh, Ts, impl, hold=hold, loops=loops, fields=(name,), modes=(int(mode),)).spectral_radius
    dm = delay_margin(design, name, D, Dh, Ts, impl, hold=hold, loops=loops) if true_delay else -1
    pc = _python_control(loop, fl, int(mode), timing, filt, w, Lw, real)
    return ModeMargins(name, int(mode), r, tuple(gm), lower, upper, abs(best_pm[0]), best_pm[1], alpha, dgm, dpm,
                       ldm, dm * Ts if dm >= 0 else math.nan, dm, pc)


def delay_margin(design: Design, name: str, delay: float, dhat: float, sample_time: float, implementation: str,
                 *, hold: str = "foh", loops: DesignLoops | None = None, max_samples: int | None = None) -> int:
    """The largest i such that the field's loop with true delay D + j Ts is stable for every
    j = 0..i (-1: already unstable at D).  A coarse scan, then bisection in whole samples.

    Parameters
    ----------
    design : Design
        The design.
    name : {"u", "z"}
        The field (every mode of it).
    delay, dhat, sample_time : float
        The point.
    implementation : {"paper", "safe"}
        The implementation.
    hold : {"foh", "zoh"}
        The hold.
    loops : DesignLoops, optional
        Reused static data.
    max_samples : int, optional
        Scan at most this many extra samples (default: D/Ts, doubling the delay).

    Returns
    -------
    int
        The margin in samples (max_samples when no instability was found up to there).
    """
    loops = loops or DesignLoops(design)
    cap = max_samples if max_samples is not None else max(1, round(delay / sample_time))

    def stable(i: int) -> bool:
        return sampled_loop_certificate(design, delay + i * sample_time, dhat, sample_time, implementation,
                                        hold=hold, loops=loops, fields=(name,)).stable

    if not stable(0):
        return -1
    step = max(1, cap // 40)
    lo = 0
    hi = None
    for i in range(step, cap + step, step):
        i = min(i, cap)
        if not stable(i):
            hi = i
            break
        lo = i
        if i == cap:
            return cap
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def _python_control(loop: LagLoop, fl, j: int, timing: LoopTiming, filt, w, Lw, real: bool) -> dict:
    """python-control's margins of the same loop, for comparison (module docstring)."""
    import control

    out: dict = {}
    if real:
        step = max(1, w.size // FRD_POINTS)
        ws, Ls = w[1::step], Lw[1::step]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gm, pm, sm, wg, wp, _ = control.stability_margins((np.abs(Ls), np.degrees(np.unwrap(np.angle(Ls))), ws))
        out["stability_margins_frd"] = {"gain": float(gm), "phase_degrees": float(pm), "stability": float(sm),
                                        "gain_frequency": float(wg), "phase_frequency": float(wp)}
        n = fl.network.m + timing.L + (filt.order if filt is not None else 0)
        if n <= CONTROL_STATES:
            ml = ModeLoop.build(fl, j, timing, filt)
            sub = w[(w > 0) & (w < math.pi / timing.sample_time)]
            sub = sub[:: max(1, sub.size // DISK_POINTS)]
            dm, dgm, dpm = control.disk_margins(ml.statespace(loop_gain=True), sub)
            out["disk_margins"] = {"alpha": float(dm), "gain_db": float(dgm), "phase_degrees": float(dpm)}
    return out
