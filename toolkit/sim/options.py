"""How to run the closed loop (`SimulationOptions`) and the design a run uses, with the options'
overrides applied and validated (`prepare_design`: every error names the option or key)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..control.field import KERNEL_FAMILIES
from ..exceptions import SimulationError
from ..model.design import ESTIMATES, IMPLEMENTATIONS, LAWS, Design, SimulationSpec
from .delay import HOLDS
from .plant import BACKENDS

__all__ = ["INITIAL_LINES", "SimulationOptions", "prepare_design"]

#: What the actuator line holds before the switch at t = 0 (docs/simulation.md): nothing, or the
#: command that kept the initial formation's leaders in place.
INITIAL_LINES = ("zero", "hold")


@dataclass(frozen=True)
class SimulationOptions:
    """How to run the loop.  None means: take it from the design.

    backend      "exact" (per-mode exact discretisation, default), "casadi" (CVODES, the reference),
                 "scipy" (solve_ivp BDF of the agent network, the benchmark baseline)
    kernels      "network" (network-exact, default) or "continuum"
    implementation  "paper" | "safe" (overrides control.implementation; docs/robustness.md)
    hold         "foh" (default) or "zoh"
    adapt        run the update law (equ-law1); False freezes Dh
    dhat         freeze Dh at this value (implies adapt=False): the mismatch study
    estimate     "shared" | "separate" (overrides adaptation.estimate)
    law          "normalized" | "paper" (overrides adaptation.law; docs/adaptation.md)
    initial_scale  r: the followers start at target + r (initial formation - target), and a
                 held line (initial_line "hold") at r (g_initial - g); 1 is the design's start
    initial_line "zero" (default: nothing was commanded before t = 0) or "hold" (the line holds
                 the command that kept the initial formation's leaders in place)
    t_end, sample_time   override the design's [simulation] values
    output_interval      time between stored position frames (default: about 400 frames)
    diagnostics  evaluate h, P1 (both forms) and tau per field at every sample (slow, for tests)
    diagnostic_refinement  the diagnostics use an actuator grid this many times finer than the
                 controller's (the delay line supplies vartheta there exactly), so that the
                 piecewise-linear quadrature of ||h||^2 resolves h between the controller's nodes
    divergence_factor    the divergence bound, see the module docstring
    stop_ratio   stop early, "regulated", once the L2 error is at most this times its initial
                 value (the region-of-attraction runs; default: run to t_end)
    rtol, atol   tolerances of the casadi and scipy backends
    compiled     use the compiled controller (toolkit.codegen) when available
    """

    backend: str = "exact"
    kernels: str = "network"
    implementation: str | None = None
    hold: str = "foh"
    adapt: bool = True
    dhat: float | None = None
    estimate: str | None = None
    law: str | None = None
    initial_scale: float = 1.0
    initial_line: str = "zero"
    t_end: float | None = None
    sample_time: float | None = None
    output_interval: float | None = None
    diagnostics: bool = False
    diagnostic_refinement: int = 1
    divergence_factor: float = 1e6
    stop_ratio: float | None = None
    rtol: float = 1e-10
    atol: float = 1e-12
    compiled: bool = True

    def replace(self, **changes) -> SimulationOptions:
        """A copy with some options changed.

        Parameters
        ----------
        **changes
            Option names and their new values.

        Returns
        -------
        SimulationOptions
        """
        return dataclasses.replace(self, **changes)

    @property
    def adaptive(self) -> bool:
        return self.adapt and self.dhat is None


def prepare_design(design: Design, options: SimulationOptions) -> Design:
    """The design with the options' overrides applied and validated (errors name the key)."""
    for key, value, allowed in (
        ("backend", options.backend, BACKENDS),
        ("kernels", options.kernels, KERNEL_FAMILIES),
        ("hold", options.hold, HOLDS),
        ("initial_line", options.initial_line, INITIAL_LINES),
    ):
        if value not in allowed:
            raise SimulationError(key, f"must be one of {', '.join(allowed)}, got {value!r}")
    for key, allowed in (("estimate", ESTIMATES), ("law", LAWS), ("implementation", IMPLEMENTATIONS)):
        value = getattr(options, key)
        if value is not None and value not in allowed:
            raise SimulationError(key, f"must be one of {', '.join(allowed)}, got {value!r}")
    if not (isinstance(options.initial_scale, (int, float)) and math.isfinite(options.initial_scale)
            and options.initial_scale > 0):
        raise SimulationError("initial_scale", f"must be a positive number, got {options.initial_scale!r}")
    for key in ("t_end", "sample_time", "output_interval", "dhat"):
        v = getattr(options, key)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise SimulationError(key, f"must be a positive number, got {v}")
    if not (isinstance(options.diagnostic_refinement, int) and options.diagnostic_refinement >= 1):
        raise SimulationError("diagnostic_refinement", f"must be a positive integer, got {options.diagnostic_refinement!r}")
    if options.stop_ratio is not None and not 0 < options.stop_ratio < 1:
        raise SimulationError("stop_ratio", f"must lie in (0, 1), got {options.stop_ratio}")
    if not options.divergence_factor > 1:
        raise SimulationError("divergence_factor", f"must exceed 1, got {options.divergence_factor}")
    sim = design.simulation
    new_sim = SimulationSpec(
        t_end=options.t_end if options.t_end is not None else sim.t_end,
        sample_time=options.sample_time if options.sample_time is not None else sim.sample_time,
    )
    ad = design.adaptation
    adaptation = dataclasses.replace(ad, estimate=options.estimate or ad.estimate, law=options.law or ad.law)
    control = design.control
    if options.implementation is not None:
        control = dataclasses.replace(control, implementation=options.implementation)
    d = design.replace(simulation=new_sim, adaptation=adaptation, control=control)
    dl = d.delay
    if options.dhat is not None and not dl.lower <= options.dhat <= dl.upper:
        raise SimulationError("dhat", f"must lie in [delay.lower, delay.upper] = [{dl.lower}, {dl.upper}], got {options.dhat}")
    K = d.grid.actuator_nodes - 1
    if dl.true / K < d.simulation.sample_time * (1 - 1e-9):
        raise SimulationError(
            "grid.actuator_nodes",
            f"D/K = {dl.true / K:.4g} s is below the sample time {d.simulation.sample_time:g} s: the actuator node "
            "next to tau = 1 would need the sample being computed; use at most D/Ts + 1 nodes",
        )
    return d
