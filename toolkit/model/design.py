"""The frozen, validated `Design` and its parts (read from TOML by toolkit.model.loader).

Every error names the key it is about and says why, on one line
(`DesignError: delay.lower: must be below delay.upper (4 >= 0.1)`).  The CLI
turns it into exit code 2 without a traceback.

Schema (docs/design-files.md has the full table)::

    name = "..."
    [delay]       true, lower, upper, initial_estimate
    [adaptation]  rho in (0, 1), estimate = "shared" | "separate", law = "normalized" | "paper",
                  functional = "L2" | "H2", scaling = "V/Dh" | "V"  (docs/adaptation.md)
    [u], [z]      lam, beta, f, g  (Fourier tables {"n" = value}); u may be complex
    [u.initial], [z.initial]   the same keys: the formation the agents start from
    [grid]        M, N, tolerance, optional actuator_nodes (default M)
    [simulation]  t_end, sample_time
    [control]     optional: implementation = "paper" | "safe" (default), kappa (default 0.5)
    [conditions]  optional overrides of the proof's constants: L1, R1, R2; of the normaliser's b1, b2
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from ..exceptions import DesignError
from ..numerics.entire import log_abs_sin_w_over_w
from .network import Chain, angular_eigenvalues, angular_modes

__all__ = [
    "ESTIMATES",
    "FUNCTIONALS",
    "IMPLEMENTATIONS",
    "LAWS",
    "RESONANCE_TOL",
    "SCALINGS",
    "AdaptationSpec",
    "ConditionsSpec",
    "ControlSpec",
    "DelaySpec",
    "Design",
    "FieldParams",
    "FieldSpec",
    "GridSpec",
    "SimulationSpec",
    "validate",
]

#: The update laws (docs/adaptation.md): "normalized" divides tau by 1 + N, N the Lyapunov
#: functional's L2 level over Dh (the default); "paper" is (equ-law1) as printed.
LAWS = ("normalized", "paper")
#: The functional of the normalised law: "L2" (V1's terms that bound |tau|, the default) or "H2"
#: (all of V1, kept for study: it freezes the estimate, docs/adaptation.md).
FUNCTIONALS = ("L2", "H2")
#: N = V/Dh (Bresch-Pietri and Krstic's scaling, the default) or N = V.
SCALINGS = ("V/Dh", "V")
#: One estimate for both fields (driven by tau_u + tau_z) or one per field.
ESTIMATES = ("shared", "separate")

#: |sin(w)/w| below this (w = sqrt(lam' - n^2)) counts as resonance: no steady state.
RESONANCE_TOL = 1e-9
#: How the control law is implemented (docs/robustness.md): "paper", the node quadrature of
#: (equ-disU) as printed; "safe", the same law through the command filter of
#: toolkit.control.command_filter, whose known-delay loop is stable at every admissible Ts.
IMPLEMENTATIONS = ("paper", "safe")


# --------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class FieldParams:
    """lam, beta and the leader profiles f (s=0), g (s=1) of one field at one time."""

    lam: complex
    beta: complex
    f: tuple[tuple[int, complex], ...]
    g: tuple[tuple[int, complex], ...]

    @property
    def lam_prime(self) -> complex:
        """lam' = lam - beta^2/4 (equ-phi-ori)."""
        return self.lam - self.beta**2 / 4.0

    def f_coeff(self, n: int) -> complex:
        return dict(self.f).get(n, 0.0)

    def g_coeff(self, n: int) -> complex:
        return dict(self.g).get(n, 0.0)

    @property
    def modes(self) -> tuple[int, ...]:
        """Fourier modes with non-zero leader data."""
        return tuple(sorted({n for n, v in self.f + self.g if v != 0}))

    def profile(self, which: str, theta) -> np.ndarray:
        """f(theta) or g(theta) as complex values."""
        table = self.f if which == "f" else self.g
        theta = np.asarray(theta, dtype=float)
        out = np.zeros(theta.shape, dtype=complex)
        for n, v in table:
            out += v * np.exp(1j * n * theta)
        return out


@dataclass(frozen=True)
class FieldSpec:
    """One field (u = x + jy, complex; z, real): target parameters and the start."""

    name: str
    complex_valued: bool
    target: FieldParams
    initial: FieldParams

    @property
    def lam_prime(self) -> complex:
        return self.target.lam_prime


@dataclass(frozen=True)
class DelaySpec:
    true: float
    lower: float
    upper: float
    initial_estimate: float


@dataclass(frozen=True)
class AdaptationSpec:
    """The update law: its gain rho, shared or separate estimates, and which law (`LAWS`) with the
    normalised law's functional (`FUNCTIONALS`) and scaling (`SCALINGS`)."""

    rho: float
    estimate: str = "shared"
    law: str = "normalized"
    functional: str = "L2"
    scaling: str = "V/Dh"


@dataclass(frozen=True)
class GridSpec:
    M: int
    N: int
    tolerance: float
    actuator_nodes: int

    @property
    def h(self) -> float:
        return 1.0 / (self.M - 1)


@dataclass(frozen=True)
class SimulationSpec:
    t_end: float
    sample_time: float


@dataclass(frozen=True)
class ControlSpec:
    """How the law is implemented: `implementation` in IMPLEMENTATIONS, and kappa, the safe
    command filter's bandwidth in units of the node rate K/Dh (toolkit.control.command_filter)."""

    implementation: str = "safe"
    kappa: float = 0.5


@dataclass(frozen=True)
class ConditionsSpec:
    """Optional overrides of the proof's constants (None: computed from the kernels), and of the
    normalised update law's weights b1, b2 (None: the gains optimum; research only, docs/adaptation.md)."""

    L1: float | None = None
    R1: float | None = None
    R2: float | None = None
    b1: float | None = None
    b2: float | None = None


@dataclass(frozen=True)
class Design:
    name: str
    delay: DelaySpec
    adaptation: AdaptationSpec
    u: FieldSpec
    z: FieldSpec
    grid: GridSpec
    simulation: SimulationSpec
    conditions: ConditionsSpec = field(default_factory=ConditionsSpec)
    control: ControlSpec = field(default_factory=ControlSpec)
    source: str = ""

    @property
    def fields(self) -> tuple[FieldSpec, FieldSpec]:
        return (self.u, self.z)

    def to_dict(self) -> dict:
        """Plain-data form of the design.

        Returns
        -------
        dict
            Every field, complex numbers as [re, im]; `source` left out.
        """

        def conv(x):
            if isinstance(x, complex):
                return [x.real, x.imag]
            if isinstance(x, tuple):
                return [conv(v) for v in x]
            if isinstance(x, dict):
                return {k: conv(v) for k, v in x.items()}
            return x

        d = dataclasses.asdict(self)
        d.pop("source", None)
        return conv(d)

    def digest(self) -> str:
        """SHA-256 of the canonical plain-data form: changes exactly when the design does.

        Returns
        -------
        str
            64 hex digits.
        """
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    def replace(self, **changes) -> Design:
        """A copy with top-level parts replaced, validated again.

        Parameters
        ----------
        **changes
            Top-level fields (delay, adaptation, u, z, grid, simulation, conditions, control,
            name).

        Returns
        -------
        Design
            The new design; `DesignError` naming the key if it is invalid.
        """
        new = dataclasses.replace(self, **changes)
        validate(new)
        return new


# --------------------------------------------------------------------------- validation


def _positive(x: float, key: str):
    if not x > 0:
        raise DesignError(key, f"must be positive, got {x}")


def validate(d: Design) -> None:
    """Cross-field checks; raises DesignError naming the key."""
    dl = d.delay
    _positive(dl.lower, "delay.lower")
    if not dl.lower < dl.upper:
        raise DesignError("delay.lower", f"must be below delay.upper ({dl.lower} >= {dl.upper})")
    for k in ("true", "initial_estimate"):
        v = getattr(dl, k)
        if not dl.lower <= v <= dl.upper:
            raise DesignError(f"delay.{k}", f"must lie in [delay.lower, delay.upper] = [{dl.lower}, {dl.upper}], got {v}")
    if not 0.0 < d.adaptation.rho < 1.0:
        raise DesignError("adaptation.rho", f"must lie in (0, 1) (equ-law1), got {d.adaptation.rho}")
    for key, allowed in (("estimate", ESTIMATES), ("law", LAWS), ("functional", FUNCTIONALS), ("scaling", SCALINGS)):
        value = getattr(d.adaptation, key)
        if value not in allowed:
            raise DesignError(f"adaptation.{key}", f"must be one of {', '.join(map(repr, allowed))}, got {value!r}")

    gr = d.grid
    if gr.M < 5:
        raise DesignError("grid.M", f"must be at least 5 (leaders plus three follower rings), got {gr.M}")
    if gr.N < 3:
        raise DesignError("grid.N", f"must be at least 3 agents around, got {gr.N}")
    if gr.actuator_nodes < 3:
        raise DesignError("grid.actuator_nodes", f"must be at least 3, got {gr.actuator_nodes}")
    if not 0.0 < gr.tolerance <= 1e-3:
        raise DesignError("grid.tolerance", f"must lie in (0, 1e-3], got {gr.tolerance}")

    sim = d.simulation
    _positive(sim.t_end, "simulation.t_end")
    _positive(sim.sample_time, "simulation.sample_time")
    if sim.sample_time > sim.t_end:
        raise DesignError("simulation.sample_time", f"exceeds simulation.t_end ({sim.sample_time} > {sim.t_end})")
    if sim.sample_time > dl.lower:
        raise DesignError(
            "simulation.sample_time",
            f"must not exceed delay.lower ({sim.sample_time} > {dl.lower}): the first-order hold needs D >= T_s",
        )

    ctl = d.control
    if ctl.implementation not in IMPLEMENTATIONS:
        raise DesignError("control.implementation", f"must be one of {', '.join(IMPLEMENTATIONS)}, got {ctl.implementation!r}")
    if not (np.isfinite(ctl.kappa) and ctl.kappa > 0):
        raise DesignError("control.kappa", f"must be a positive number, got {ctl.kappa}")

    for k in ("L1", "R1", "R2"):
        v = getattr(d.conditions, k)
        if v is not None:
            _positive(v, f"conditions.{k}")
    for k in ("b1", "b2"):
        v = getattr(d.conditions, k)
        if v is not None and not v >= 0:
            raise DesignError(f"conditions.{k}", f"must be >= 0, got {v}")

    for fs in d.fields:
        for when, params in (("", fs.target), (".initial", fs.initial)):
            _validate_formation(fs.name + when, params, gr)


def _validate_formation(key: str, p: FieldParams, gr: GridSpec) -> None:
    for which, table in (("f", p.f), ("g", p.g)):
        for n, _ in table:
            if 2 * abs(n) >= gr.N:
                raise DesignError(
                    f"{key}.{which}.{n}",
                    f"Fourier mode {n} is not resolved by grid.N = {gr.N} agents (need |n| < N/2)",
                )
    if abs(p.beta) / (gr.M - 1) >= 2.0:
        raise DesignError(
            "grid.M",
            f"too small for {key}.beta = {p.beta}: central differences need |beta| h < 2 (h = 1/(M-1))",
        )
    for n in p.modes:
        x = p.lam_prime - n * n
        if abs(x) * RESONANCE_TOL**2 >= 1.0:  # |sin(w)/w| <= 1/|w| below the tolerance whatever w
            raise DesignError(
                f"{key}.lam",
                f"lam' - n^2 = {x:.6g} for mode n = {n} is too large to tell the formation from a resonant "
                f"one (|sin(w)/w| <= 1/|w| < {RESONANCE_TOL:g})",
            )
        if log_abs_sin_w_over_w(x) < np.log(RESONANCE_TOL):
            raise DesignError(
                f"{key}.lam",
                f"resonant formation: sin(sqrt(lam' - n^2)) = 0 for mode n = {n} (lam' = {p.lam_prime}), "
                "so no steady state exists",
            )
    chain = Chain(p.lam, p.beta, gr.M)
    modes = angular_modes(gr.N)
    mu = angular_eigenvalues(gr.N)
    scale = 2.0 / chain.h**2 + abs(p.lam) + 1.0
    for n in p.modes:
        eig = chain.sigma - mu[np.flatnonzero(modes == n)[0]] if n in modes else None
        if eig is not None and np.min(np.abs(eig)) < 1e-12 * scale:
            raise DesignError(
                "grid.M",
                f"the {gr.M}-ring network is resonant for {key} mode n = {n}: no discrete steady state",
            )
