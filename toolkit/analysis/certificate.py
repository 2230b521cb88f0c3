"""The spectral certificate of the implemented loop at one point (true D, Dh, Ts, hold,
implementation): the spectral radius over every angular mode of both fields, the decay rate
-ln(r)/Ts, and the worst field and mode (docs/robustness.md §2, §4).

The mode classes (n and -n share a loop) are visited from n = 0 upward; loops that are the same
(u and z with equal parameters) are certified once.  The first class is solved
(toolkit.analysis.spectral.spectral_radius); once a radius r* is known, a class only needs
n_out(r* (1 + rtol)) = 0 -- usually the free small-gain test -- to be certified below it;
otherwise it is solved and r* raised.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..exceptions import AnalysisError
from ..model.design import IMPLEMENTATIONS, Design
from ..model.formation import network_formation
from ..model.network import to_angular_modes
from .lagloop import LagLoop
from .loopmodel import CommandFilterModel, DesignLoops
from .spectral import Radius, round_off_bound, spectral_radius
from .timing import LoopTiming, admissible
from .winding import WindingError, count_outside

__all__ = ["SampledLoopCertificate", "excited_modes", "point_arguments", "sampled_loop_certificate"]


@dataclass(frozen=True)
class SampledLoopCertificate:
    """The spectral radius of the implemented loop at one point, over both fields and every mode.

    Attributes
    ----------
    design : str
        The design's name.
    delay, dhat, sample_time : float
        The true delay D, the fixed estimate Dh and Ts.
    actuator_nodes : int
        K + 1.
    implementation : str
        "paper" or "safe".
    hold : str
        "foh" or "zoh".
    spectral_radius : float
        max over fields and modes of max |eig|.
    worst : tuple of (str, int)
        (field, angular mode n >= 0) where it is reached.
    root : complex or None
        A dominant eigenvalue (None when only bracketed).
    modes : tuple
        ((field, n, radius, solved), ...): solved False means "certified below radius".
    radius_error : float
        The round-off bound on the worst root (`spectral.round_off_bound`, at z = r on the real
        axis when bisection located no root): the verdict is resolved when it is below |1 - r|.
    counts : dict
        Small-gain tests, winding counts, solved classes, dense fallbacks.
    seconds : float
        Wall time.
    """

    design: str
    delay: float
    dhat: float
    sample_time: float
    actuator_nodes: int
    implementation: str
    hold: str
    spectral_radius: float
    worst: tuple
    root: complex | None
    modes: tuple
    radius_error: float = math.inf
    counts: dict = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def stable(self) -> bool:
        """r < 1."""
        return bool(self.spectral_radius < 1.0)

    @property
    def resolved(self) -> bool:
        """The verdict survives round-off: radius_error < |1 - r|."""
        return bool(self.radius_error < abs(1.0 - self.spectral_radius))

    @property
    def decay_rate(self) -> float:
        """-ln(r)/Ts per second (negative: growth)."""
        return -math.log(self.spectral_radius) / self.sample_time

    @property
    def frequency(self) -> float:
        """|arg z*|/Ts of the dominant eigenvalue (rad/s); NaN when not located."""
        return abs(float(np.angle(self.root))) / self.sample_time if self.root is not None else float("nan")

    def radius_of(self, name: str, n: int) -> float:
        """The radius (or its certified bound) of one class.

        Parameters
        ----------
        name : {"u", "z"}
            The field.
        n : int
            The angular mode (|n|).

        Returns
        -------
        float
        """
        return next(r for f, k, r, _ in self.modes if f == name and k == abs(n))

    def radius_over(self, modes: dict) -> float:
        """The largest radius over some classes (e.g. `excited_modes`: a simulation's late rate is
        that of the modes its start excites; the others are seeded by round-off only).

        Parameters
        ----------
        modes : dict
            {field: iterable of n >= 0}.

        Returns
        -------
        float
        """
        return max(self.radius_of(f, n) for f, ns in modes.items() for n in ns)

    def to_dict(self) -> dict:
        """Plain data (the `point` of `formation robustness --json`).

        Returns
        -------
        dict
            delay, dhat, stable, spectral_radius, decay_rate, worst {field, mode}, and the
            details (root, frequency, per-mode radii, counts, seconds).
        """
        return {
            "delay": self.delay,
            "dhat": self.dhat,
            "stable": self.stable,
            "spectral_radius": self.spectral_radius,
            "decay_rate": self.decay_rate,
            "worst": {"field": self.worst[0], "mode": self.worst[1]},
            "radius_error": self.radius_error,
            "root": None if self.root is None else [self.root.real, self.root.imag],
            "frequency": None if self.root is None else self.frequency,
            "modes": {f: {str(n): r for g, n, r, _ in self.modes if g == f} for f in dict.fromkeys(m[0] for m in self.modes)},
            "counts": dict(self.counts),
            "seconds": self.seconds,
        }


def excited_modes(design: Design) -> dict:
    """The angular classes the simulator's start excites: the initial formation's network steady
    state minus the target one, on the follower rings, per field.

    Parameters
    ----------
    design : Design
        The design.

    Returns
    -------
    dict
        {field: sorted list of n >= 0 with an error above 1e-9 of the field's largest}.
    """
    g = design.grid
    out = {}
    for fs in design.fields:
        e0 = network_formation(fs.initial, g.M, g.N) - network_formation(fs.target, g.M, g.N)
        amp = np.abs(to_angular_modes(e0[1:-1], axis=1)).max(axis=0)
        out[fs.name] = sorted({min(int(j), g.N - int(j)) for j in np.flatnonzero(amp > 1e-9 * amp.max())})
    return out


def point_arguments(design: Design, delay=None, dhat=None, sample_time=None, implementation=None):
    """The point's (D, Dh, Ts, implementation) with the design's defaults, validated.

    Parameters
    ----------
    design : Design
        The design.
    delay, dhat, sample_time : float, optional
        D (default delay.true), Dh (default D), Ts (default simulation.sample_time).
    implementation : str, optional
        "paper" or "safe" (default control.implementation).

    Returns
    -------
    (float, float, float, str)
        AnalysisError naming the option when one is out of range.
    """
    dl, K = design.delay, design.grid.actuator_nodes - 1
    D = float(dl.true if delay is None else delay)
    Ts = float(design.simulation.sample_time if sample_time is None else sample_time)
    Dh = float(D if dhat is None else dhat)
    impl = design.control.implementation if implementation is None else implementation
    if impl not in IMPLEMENTATIONS:
        raise AnalysisError("implementation", f"must be one of {', '.join(IMPLEMENTATIONS)}, got {impl!r}")
    if not (math.isfinite(Ts) and 0 < Ts <= dl.lower):
        raise AnalysisError("sample_time", f"must lie in (0, delay.lower] = (0, {dl.lower}], got {Ts}")
    if not (math.isfinite(D) and D > 0):
        raise AnalysisError("delay", f"must be a positive number, got {D}")
    if not admissible(D, Ts, K):
        raise AnalysisError("delay", f"D/K = {D / K:.4g} s is below the sample time {Ts:g} s (loader rule D/K >= Ts)")
    if not (math.isfinite(Dh) and dl.lower <= Dh <= dl.upper):
        raise AnalysisError("dhat", f"must lie in [delay.lower, delay.upper] = [{dl.lower}, {dl.upper}], got {Dh}")
    return D, Dh, Ts, impl


def _loop_key(fl, j: int) -> tuple:
    """Loops that are the same within one point: fixed by the field's target parameters, the
    kernel family and the angular eigenvalue (u and z with equal parameters; n and -n)."""
    p = fl.law.spec.target
    return (complex(p.lam), complex(p.beta), fl.law.family, round(fl.mu(j), 12))


def sampled_loop_certificate(design: Design, delay=None, dhat=None, sample_time=None, implementation=None, *,
                             hold: str = "foh", kernels: str = "network", rtol: float = 1e-7, all_modes: bool = False,
                             loops: DesignLoops | None = None, guesses: dict | None = None,
                             fields: tuple | None = None, modes: tuple | None = None,
                             command_filter: CommandFilterModel | None = None) -> SampledLoopCertificate:
    """The spectral certificate of the implemented loop with a fixed estimate (module docstring).

    Parameters
    ----------
    design : Design
        The design.
    delay : float, optional
        The true delay D (default delay.true); D/K >= Ts.
    dhat : float, optional
        The fixed estimate Dh in [delay.lower, delay.upper] (default: D, the known delay).
    sample_time : float, optional
        Ts in (0, delay.lower] (default simulation.sample_time).
    implementation : {"paper", "safe"}, optional
        Default: the design's control.implementation.
    hold : {"foh", "zoh"}
        The delay line's hold.
    kernels : {"network", "continuum"}
        The law's kernel family.
    rtol : float
        Relative tolerance of the radius.
    all_modes : bool
        Solve every class instead of certifying the others below the worst.
    loops : DesignLoops, optional
        Reused static data and gains (maps).
    guesses : dict, optional
        {(field, n): root} from a neighbouring point, updated in place (continuation).
    fields : tuple of str, optional
        Certify only these fields (default both).
    modes : tuple of int, optional
        Certify only these angular modes n >= 0 (default all).
    command_filter : CommandFilterModel, optional
        A filter to use instead of the implementation's (studies of other filters,
        docs/robustness.md).

    Returns
    -------
    SampledLoopCertificate
        r, the decay rate -ln(r)/Ts and the worst field and mode.
    """
    t0 = time.perf_counter()
    D, Dh, Ts, impl = point_arguments(design, delay, dhat, sample_time, implementation)
    loops = loops or DesignLoops(design, kernels)
    timing = LoopTiming(D, Ts, loops.K, hold)
    filt = command_filter if command_filter is not None else CommandFilterModel.of(design, Dh, Ts, impl)
    stats: dict = {}
    best, root, worst, worst_loop = 0.0, None, None, None
    found, seen = [], {}
    for fs in design.fields:
        if fields is not None and fs.name not in fields:
            continue
        fl = loops.field(fs.name, Dh)
        for j in fl.classes:
            if modes is not None and j not in modes:
                continue
            key = _loop_key(fl, j)
            if key in seen:
                r, solved = seen[key]
                found.append((fs.name, j, r, solved))
                continue
            loop = LagLoop.build(fl, j, timing, filt)
            if not all_modes and best > 0.0 and _below(loop, best * (1 + rtol), stats):
                seen[key] = (best, False)
                found.append((fs.name, j, best, False))
                continue
            g = guesses.get((fs.name, j)) if guesses is not None else None
            res = spectral_radius(loop, rtol, guess=g, start=None if g is not None else (best or None), stats=stats)
            stats["solved"] = stats.get("solved", 0) + 1
            if not math.isfinite(res.r):
                res = _dense(loop, res)
                stats["dense_fallback"] = stats.get("dense_fallback", 0) + 1
            if guesses is not None and res.z is not None:
                guesses[(fs.name, j)] = res.z
            seen[key] = (res.r, True)
            found.append((fs.name, j, float(res.r), True))
            if res.r > best:
                best, root, worst, worst_loop = res.r, res.z, (fs.name, j), loop
    err = math.inf
    if worst_loop is not None:  # at the root, or where bisection put the radius (on the real axis)
        err = round_off_bound(worst_loop, root if root is not None else complex(best))
    return SampledLoopCertificate(design.name, D, Dh, Ts, design.grid.actuator_nodes, impl, hold, float(best), worst,
                                  root, tuple(found), float(err), stats, time.perf_counter() - t0)


def _below(loop: LagLoop, R: float, stats: dict) -> bool:
    try:
        return count_outside(loop, R, stats) == 0
    except WindingError:
        return False


def _dense(loop: LagLoop, res: Radius) -> Radius:
    """The dense eigenvalues of one class, where the count cannot resolve a crowded circle."""
    ev = np.linalg.eigvals(loop.dense_closed())
    i = int(np.argmax(np.abs(ev)))
    return Radius(float(abs(ev[i])), complex(ev[i]), res.counts, "dense fallback")
