"""Design files (TOML) -> a frozen, validated `Design`.

Every error names the key it is about and says why, on one line
(`DesignError: delay.lower: must be below delay.upper (4 >= 0.1)`).  The CLI
turns it into exit code 2 without a traceback.

Schema (docs/design-files.md has the full table)::

    name = "..."
    [delay]       true, lower, upper, initial_estimate
    [adaptation]  rho in (0, 1), estimate = "shared" | "separate"
    [u], [z]      lam, beta, f, g  (Fourier tables {"n" = value}); u may be complex
    [u.initial], [z.initial]   the same keys: the formation the agents start from
    [grid]        M, N, tolerance, optional actuator_nodes (default M)
    [simulation]  t_end, sample_time
    [conditions]  optional overrides of the proof's constants: L1, R1, R2
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .entire import sin_w_over_w
from .network import Chain, angular_eigenvalues, angular_modes

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "RESONANCE_TOL",
    "AdaptationSpec",
    "ConditionsSpec",
    "DelaySpec",
    "Design",
    "DesignError",
    "FieldParams",
    "FieldSpec",
    "GridSpec",
    "SimulationSpec",
    "load_design",
    "parse_design",
]

#: |sin(w)/w| below this (w = sqrt(lam' - n^2)) counts as resonance: no steady state.
RESONANCE_TOL = 1e-9


class DesignError(ValueError):
    """A design file is invalid.  `key` is the dotted TOML key at fault."""

    def __init__(self, key: str, reason: str):
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}")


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
    rho: float
    estimate: str = "shared"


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
class ConditionsSpec:
    """Optional overrides of the proof's constants (None: computed from the kernels)."""

    L1: float | None = None
    R1: float | None = None
    R2: float | None = None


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
    source: str = ""

    @property
    def fields(self) -> tuple[FieldSpec, FieldSpec]:
        return (self.u, self.z)

    def to_dict(self) -> dict:
        """Plain-data form (complex numbers as [re, im]); `source` left out."""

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
        """SHA-256 of the canonical plain-data form: changes exactly when the design does."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()

    def replace(self, **changes) -> Design:
        """A copy with top-level parts replaced, validated again."""
        new = dataclasses.replace(self, **changes)
        validate(new)
        return new


# --------------------------------------------------------------------------- parsing

_TOP_KEYS = {"name", "delay", "adaptation", "u", "z", "grid", "simulation", "conditions"}


def _table(parent: dict, key: str, required: set[str], optional: set[str] = frozenset(), path: str = "") -> dict:
    path = path or key
    if key not in parent:
        raise DesignError(path, "missing table")
    t = parent[key]
    if not isinstance(t, dict):
        raise DesignError(path, f"must be a table, got {type(t).__name__}")
    for k in t:
        if k not in required and k not in optional:
            raise DesignError(f"{path}.{k}", "unknown key")
    for k in sorted(required):
        if k not in t:
            raise DesignError(f"{path}.{k}", "missing key")
    return t


def _real(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DesignError(key, f"must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise DesignError(key, f"must be finite, got {value!r}")
    return x


def _complex(value: Any, key: str, allow_complex: bool) -> complex:
    if isinstance(value, str):
        try:
            x = complex(value.replace(" ", ""))
        except ValueError:
            raise DesignError(key, f"cannot read {value!r} as a number (write e.g. \"1-0.5j\")") from None
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DesignError(key, f"must be a number or a complex string, got {value!r}")
    else:
        x = complex(value)
    if not (math.isfinite(x.real) and math.isfinite(x.imag)):
        raise DesignError(key, f"must be finite, got {value!r}")
    if not allow_complex and x.imag != 0.0:
        raise DesignError(key, f"must be real for this field, got {value!r}")
    return x


def _integer(value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise DesignError(key, f"must be an integer, got {value!r}")
    return value


def _fourier(value: Any, key: str, real_field: bool) -> tuple[tuple[int, complex], ...]:
    if not isinstance(value, dict):
        raise DesignError(key, 'must be a table of Fourier coefficients, e.g. { "1" = -1, "-2" = 1 }')
    out: dict[int, complex] = {}
    for k, v in value.items():
        try:
            n = int(k)
        except ValueError:
            raise DesignError(f"{key}.{k}", "Fourier mode must be an integer") from None
        if str(n) != k.strip().lstrip("+"):
            raise DesignError(f"{key}.{k}", "Fourier mode must be an integer")
        if n in out:
            raise DesignError(f"{key}.{k}", "Fourier mode given twice")
        out[n] = _complex(v, f"{key}.{k}", allow_complex=True)
    if real_field:
        for n, v in out.items():
            partner = out.get(-n, 0.0)
            if abs(partner - np.conj(v)) > 1e-12 * max(1.0, abs(v)):
                raise DesignError(
                    f"{key}.{n}",
                    f"a real field needs conjugate-symmetric coefficients: mode {-n} must be {np.conj(v)}",
                )
    return tuple(sorted((n, v) for n, v in out.items() if v != 0))


def _field_params(t: dict, key: str, complex_valued: bool) -> FieldParams:
    return FieldParams(
        lam=_complex(t["lam"], f"{key}.lam", complex_valued),
        beta=_complex(t["beta"], f"{key}.beta", complex_valued),
        f=_fourier(t["f"], f"{key}.f", not complex_valued),
        g=_fourier(t["g"], f"{key}.g", not complex_valued),
    )


def _field(doc: dict, name: str, complex_valued: bool) -> FieldSpec:
    t = _table(doc, name, {"lam", "beta", "f", "g", "initial"})
    init = _table(t, "initial", {"lam", "beta", "f", "g"}, path=f"{name}.initial")
    return FieldSpec(
        name=name,
        complex_valued=complex_valued,
        target=_field_params(t, name, complex_valued),
        initial=_field_params(init, f"{name}.initial", complex_valued),
    )


def parse_design(doc: dict, source: str = "") -> Design:
    """Build and validate a Design from a parsed TOML document."""
    if not isinstance(doc, dict):
        raise DesignError("(top level)", "must be a TOML table")
    for k in doc:
        if k not in _TOP_KEYS:
            raise DesignError(k, "unknown key")
    if "name" not in doc:
        raise DesignError("name", "missing key")
    if not isinstance(doc["name"], str) or not doc["name"].strip():
        raise DesignError("name", "must be a non-empty string")

    d = _table(doc, "delay", {"true", "lower", "upper", "initial_estimate"})
    delay = DelaySpec(**{k: _real(d[k], f"delay.{k}") for k in ("true", "lower", "upper", "initial_estimate")})

    a = _table(doc, "adaptation", {"rho"}, {"estimate"})
    estimate = a.get("estimate", "shared")
    if estimate not in ("shared", "separate"):
        raise DesignError("adaptation.estimate", f'must be "shared" or "separate", got {estimate!r}')
    adaptation = AdaptationSpec(rho=_real(a["rho"], "adaptation.rho"), estimate=estimate)

    g = _table(doc, "grid", {"M", "N", "tolerance"}, {"actuator_nodes"})
    M = _integer(g["M"], "grid.M")
    grid = GridSpec(
        M=M,
        N=_integer(g["N"], "grid.N"),
        tolerance=_real(g["tolerance"], "grid.tolerance"),
        actuator_nodes=_integer(g.get("actuator_nodes", M), "grid.actuator_nodes"),
    )

    s = _table(doc, "simulation", {"t_end", "sample_time"})
    simulation = SimulationSpec(
        t_end=_real(s["t_end"], "simulation.t_end"), sample_time=_real(s["sample_time"], "simulation.sample_time")
    )

    conditions = ConditionsSpec()
    if "conditions" in doc:
        c = _table(doc, "conditions", set(), {"L1", "R1", "R2"})
        conditions = ConditionsSpec(**{k: _real(v, f"conditions.{k}") for k, v in c.items()})

    design = Design(
        name=doc["name"].strip(),
        delay=delay,
        adaptation=adaptation,
        u=_field(doc, "u", complex_valued=True),
        z=_field(doc, "z", complex_valued=False),
        grid=grid,
        simulation=simulation,
        conditions=conditions,
        source=source,
    )
    validate(design)
    return design


def load_design(path) -> Design:
    """Read a design file; raise DesignError naming the key at fault."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DesignError("(file)", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DesignError("(file)", f"cannot read ({exc.__class__.__name__})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError("(toml)", f"malformed TOML: {exc}") from None
    return parse_design(doc, source=str(path))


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

    for k in ("L1", "R1", "R2"):
        v = getattr(d.conditions, k)
        if v is not None:
            _positive(v, f"conditions.{k}")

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
        if abs(sin_w_over_w(np.array([x]))[0]) < RESONANCE_TOL:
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
