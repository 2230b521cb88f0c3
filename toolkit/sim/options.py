"""How to run the closed loop (`SimulationOptions`) and the design a run uses, with the options'
overrides applied and validated (`prepare_design`: every error names the option or key)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..control.field import KERNEL_FAMILIES
from ..exceptions import SimulationError
from ..model.design import IMPLEMENTATIONS, AdaptationSpec, Design, SimulationSpec
from .delay import HOLDS
from .plant import BACKENDS

__all__ = ["SimulationOptions", "prepare_design"]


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
    t_end, sample_time   override the design's [simulation] values
    output_interval      time between stored position frames (default: about 400 frames)
    diagnostics  evaluate h, P1 (both forms) and tau per field at every sample (slow, for tests)
    diagnostic_refinement  the diagnostics use an actuator grid this many times finer than the
                 controller's (the delay line supplies vartheta there exactly), so that the
                 piecewise-linear quadrature of ||h||^2 resolves h between the controller's nodes
    divergence_factor    the divergence bound, see the module docstring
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
    t_end: float | None = None
    sample_time: float | None = None
    output_interval: float | None = None
    diagnostics: bool = False
    diagnostic_refinement: int = 1
    divergence_factor: float = 1e6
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
        ("implementation", options.implementation or IMPLEMENTATIONS[0], IMPLEMENTATIONS),
    ):
        if value not in allowed:
            raise SimulationError(key, f"must be one of {', '.join(allowed)}, got {value!r}")
    if options.estimate is not None and options.estimate not in ("shared", "separate"):
        raise SimulationError("estimate", f'must be "shared" or "separate", got {options.estimate!r}')
    for key in ("t_end", "sample_time", "output_interval", "dhat"):
        v = getattr(options, key)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise SimulationError(key, f"must be a positive number, got {v}")
    if not (isinstance(options.diagnostic_refinement, int) and options.diagnostic_refinement >= 1):
        raise SimulationError("diagnostic_refinement", f"must be a positive integer, got {options.diagnostic_refinement!r}")
    if not options.divergence_factor > 1:
        raise SimulationError("divergence_factor", f"must exceed 1, got {options.divergence_factor}")
    sim = design.simulation
    new_sim = SimulationSpec(
        t_end=options.t_end if options.t_end is not None else sim.t_end,
        sample_time=options.sample_time if options.sample_time is not None else sim.sample_time,
    )
    est = options.estimate or design.adaptation.estimate
    control = design.control
    if options.implementation is not None:
        control = dataclasses.replace(control, implementation=options.implementation)
    d = design.replace(simulation=new_sim, adaptation=AdaptationSpec(design.adaptation.rho, est), control=control)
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
