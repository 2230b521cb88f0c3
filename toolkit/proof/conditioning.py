"""How far a design is from what double precision can compute (SPEC section 8).

Per angular mode n the slowest s-mode grows like exp(a_n t) open loop, a_n = Re lam' - pi^2 - n^2
(continuum; the network's own a_n = Re sigma_1 - mu_n).  Over one delay the predictor multiplies
by exp(a_n D), and the kernels at Dh reach max_tau |gamma_n(1, tau, Dh)| ~ exp(a_n Dh).  A loop
whose kernels cancel a growth of exp(a D) loses that many digits, so

    feasibility_n = eps * exp(a_n D_hi)

is the relative error with which the predictor can be evaluated at the upper delay bound; above
FEASIBILITY_LIMIT (1e-5) the design is reported "ill-conditioned".  The report also carries
the difference between the continuum and the network-exact formation.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..kernels.continuum import Kernels
from ..kernels.network_exact import NetworkKernels
from ..model.design import Design, FieldSpec
from ..model.formation import formation_pair
from .norms import field_key_errors

__all__ = ["FEASIBILITY_LIMIT", "CheckReport", "FieldReport", "ModeReport", "check_design"]

FEASIBILITY_LIMIT = 1e-5
_EPS = float(np.finfo(float).eps)
_LOG_MAX = math.log(float(np.finfo(float).max))


@dataclass(frozen=True)
class ModeReport:
    n: int
    growth_rate: float
    growth_over_delay: float
    kernel_peak_lower: float
    kernel_peak_upper: float
    feasibility: float


@dataclass(frozen=True)
class FieldReport:
    name: str
    lam_prime: tuple[float, float]
    kernels: str
    modes: tuple[ModeReport, ...]
    steady_state_difference: float
    steady_state_relative: float

    @property
    def unstable_modes(self) -> list[int]:
        return sorted(m.n for m in self.modes if m.growth_rate > 0)

    @property
    def worst(self) -> ModeReport:
        return max(self.modes, key=lambda m: m.growth_rate)

    def to_dict(self) -> dict:
        """The field's report as plain data.

        Returns
        -------
        dict
            The keys of `formation check --json` for one field (docs/cli.md).
        """
        w = self.worst
        return {
            "lam_prime": list(self.lam_prime),
            "kernels": self.kernels,
            "unstable_modes": self.unstable_modes,
            "growth_rate": w.growth_rate,
            "growth_over_delay": w.growth_over_delay,
            "kernel_peak": {
                "lower": max(m.kernel_peak_lower for m in self.modes),
                "upper": max(m.kernel_peak_upper for m in self.modes),
            },
            "feasibility": max(m.feasibility for m in self.modes),
            "modes": [asdict(m) for m in self.modes],
            "steady_state_difference": {"max_abs": self.steady_state_difference, "relative": self.steady_state_relative},
        }


@dataclass(frozen=True)
class CheckReport:
    design: str
    fields: dict
    network: dict
    messages: tuple[str, ...] = field(default_factory=tuple)

    @property
    def verdict(self) -> str:
        bad = any(max(m.feasibility for m in f.modes) > FEASIBILITY_LIMIT for f in self.fields.values())
        return "ill-conditioned" if bad else "ok"

    def to_dict(self) -> dict:
        """The report as plain data.

        Returns
        -------
        dict
            The JSON of `formation check --json` (keys in docs/cli.md).
        """
        return {
            "design": self.design,
            "verdict": self.verdict,
            "fields": {k: v.to_dict() for k, v in self.fields.items()},
            "network": {k: v.to_dict() for k, v in self.network.items()},
            "messages": list(self.messages),
        }


def _exp(x: float) -> float:
    """e^x, or inf once it leaves double precision (the report says "inf", never NaN)."""
    return math.exp(x) if x < _LOG_MAX else math.inf


def _kernel_peak(kern, n: int, dhat: float) -> float:
    """max |gamma_n(1, tau, Dh)| on 401 points; inf when the series' terms overflow (their sum is
    then inf - inf, NaN, in double precision)."""
    tau = np.linspace(0.0, 1.0, 401)
    with np.errstate(over="ignore", invalid="ignore"):
        peak = float(np.max(np.abs(kern.gamma(1.0, tau, n, dhat))))
    return peak if math.isfinite(peak) else math.inf


def _field_report(design: Design, fs: FieldSpec, kern, family: str) -> FieldReport:
    dl = design.delay
    modes_considered = np.arange(design.grid.N // 2 + 1)  # the |n| of angular_modes(N)
    rates = np.asarray(kern.growth_rate(modes_considered), dtype=float)  # one array: N may be large
    reports = []
    for n, a in zip(modes_considered.tolist(), rates.tolist()):
        if a <= 0 and n > 0:
            continue
        reports.append(
            ModeReport(
                n=n,
                growth_rate=a,
                growth_over_delay=_exp(a * dl.true),
                kernel_peak_lower=_kernel_peak(kern, n, dl.lower),
                kernel_peak_upper=_kernel_peak(kern, n, dl.upper),
                feasibility=_EPS * _exp(a * dl.upper),
            )
        )
    pair = formation_pair(fs.name, fs.target, design.grid)
    c = complex(fs.lam_prime)
    return FieldReport(
        name=fs.name,
        lam_prime=(c.real, c.imag),
        kernels=family,
        modes=tuple(reports),
        steady_state_difference=pair.max_difference,
        steady_state_relative=pair.relative_difference,
    )


def check_design(design: Design) -> CheckReport:
    """What double precision can compute of a design (`formation check`).

    Parameters
    ----------
    design : Design
        The validated design.

    Returns
    -------
    CheckReport
        Per field and kernel family (continuum, network-exact): the unstable modes, their growth
        over one delay, the kernel peaks at D_lo and D_hi, eps * exp(a D_hi), the verdict
        ("ok" or "ill-conditioned") and the continuum vs network formation difference.
    """
    g = design.grid
    fields, network, messages = {}, {}, []
    for fs in design.fields:
        with field_key_errors(fs.name):
            cont = Kernels(fs.lam_prime, tolerance=g.tolerance)
            net = NetworkKernels(fs.lam_prime, g.M, g.N, tolerance=g.tolerance, beta=fs.target.beta)
            fields[fs.name] = _field_report(design, fs, cont, "continuum")
            network[fs.name] = _field_report(design, fs, net, "network")
        for m in fields[fs.name].modes:
            if m.feasibility > FEASIBILITY_LIMIT:
                messages.append(
                    f"{fs.name}: mode n = {m.n} grows like exp({m.growth_rate:.3g} t); at D_hi = {design.delay.upper:g} "
                    f"the predictor cancels exp({m.growth_rate * design.delay.upper:.3g}) = {_exp(m.growth_rate * design.delay.upper):.3g}, "
                    f"so eps * exp(a D_hi) = {m.feasibility:.3g} > {FEASIBILITY_LIMIT:g}: beyond double precision"
                )
    return CheckReport(design=design.name, fields=fields, network=network, messages=tuple(messages))
