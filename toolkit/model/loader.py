"""Design files (TOML) -> a frozen, validated `Design` (toolkit.model.design).

Every error names the key it is about and says why, on one line
(`DesignError: delay.lower: must be below delay.upper (4 >= 0.1)`).  The CLI turns it into exit
code 2 without a traceback.  Before `validate` computes anything on the agent grid, the grid's
sizes are held against the memory limit (toolkit.model.budget.design_budget): an oversized design
is refused by arithmetic on its sizes, before any array exists.  The schema is in docs/design-files.md and in the module docstring
of `toolkit.model.design`.
"""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import DesignError
from .budget import design_budget
from .design import (
    AdaptationSpec,
    ConditionsSpec,
    ControlSpec,
    DelaySpec,
    Design,
    FieldParams,
    FieldSpec,
    GridSpec,
    SimulationSpec,
    validate,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["load_design", "parse_design"]

_TOP_KEYS = {"name", "delay", "adaptation", "u", "z", "grid", "simulation", "conditions", "control"}


def _quoted(k: str) -> str:
    """A key as TOML writes it: bare when it can be, else a quoted string (so "" or "a.b" stay
    visible and unambiguous in the message)."""
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _table(parent: dict, key: str, required: set[str], optional: set[str] = frozenset(), path: str = "") -> dict:
    path = path or key
    if key not in parent:
        raise DesignError(path, "missing table")
    t = parent[key]
    if not isinstance(t, dict):
        raise DesignError(path, f"must be a table, got {type(t).__name__}")
    for k in t:
        if k not in required and k not in optional:
            raise DesignError(f"{path}.{_quoted(k)}", "unknown key")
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
            raise DesignError(f"{key}.{_quoted(k)}", "Fourier mode must be an integer") from None
        if str(n) != k.strip().lstrip("+"):
            raise DesignError(f"{key}.{_quoted(k)}", "Fourier mode must be an integer")
        if n in out:
            raise DesignError(f"{key}.{_quoted(k)}", "Fourier mode given twice")
        out[n] = _complex(v, f"{key}.{_quoted(k)}", allow_complex=True)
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


def parse_design(doc: dict, source: str = "", max_memory=None) -> Design:
    """Build and validate a Design from a parsed TOML document.

    Parameters
    ----------
    doc : dict
        The document as `tomllib.loads` returns it (tables as dicts).
    source : str
        Where it came from (kept in `Design.source`, left out of the digest).
    max_memory : str or float, optional
        The memory limit the agent grid is held against (toolkit.model.budget.memory_limit;
        default a third of this machine's memory).

    Returns
    -------
    Design
        Frozen and validated; `DesignError` naming the key otherwise.
    """
    if not isinstance(doc, dict):
        raise DesignError("(top level)", "must be a TOML table")
    for k in doc:
        if k not in _TOP_KEYS:
            raise DesignError(_quoted(k), "unknown key")
    if "name" not in doc:
        raise DesignError("name", "missing key")
    if not isinstance(doc["name"], str) or not doc["name"].strip():
        raise DesignError("name", "must be a non-empty string")

    d = _table(doc, "delay", {"true", "lower", "upper", "initial_estimate"})
    delay = DelaySpec(**{k: _real(d[k], f"delay.{k}") for k in ("true", "lower", "upper", "initial_estimate")})

    a = _table(doc, "adaptation", {"rho"}, {"estimate", "law", "functional", "scaling"})
    choices = {}
    for key in ("estimate", "law", "functional", "scaling"):
        if key in a:
            if not isinstance(a[key], str):
                raise DesignError(f"adaptation.{key}", f"must be a string, got {a[key]!r}")
            choices[key] = a[key]
    adaptation = AdaptationSpec(rho=_real(a["rho"], "adaptation.rho"), **choices)  # validated below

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
        c = _table(doc, "conditions", set(), {"L1", "R1", "R2", "b1", "b2"})
        conditions = ConditionsSpec(**{k: _real(v, f"conditions.{k}") for k, v in c.items()})

    control = ControlSpec()
    if "control" in doc:
        c = _table(doc, "control", set(), {"implementation", "kappa"})
        impl = c.get("implementation", control.implementation)
        if not isinstance(impl, str):
            raise DesignError("control.implementation", f'must be "paper" or "safe", got {impl!r}')
        kappa = _real(c["kappa"], "control.kappa") if "kappa" in c else control.kappa
        control = ControlSpec(implementation=impl, kappa=kappa)

    design = Design(
        name=doc["name"].strip(),
        delay=delay,
        adaptation=adaptation,
        u=_field(doc, "u", complex_valued=True),
        z=_field(doc, "z", complex_valued=False),
        grid=grid,
        simulation=simulation,
        conditions=conditions,
        control=control,
        source=source,
    )
    design_budget(design, max_memory).enforce()  # sizes only: before validate allocates
    validate(design)
    _check_actuator_grid(design)
    return design


def _check_actuator_grid(design: Design) -> None:
    """The loader's rule D/K >= Ts (K = grid.actuator_nodes - 1): the actuator node next to
    tau = 1 reads a sample already issued.  With it and Ts <= D_lo the known-delay loop of the
    safe implementation is stable at every sample time on the shipped designs that allow one
    (docs/robustness.md); the paper's quadrature only near D/K = Ts.  Checked at load, not in
    `validate`: finer grids of a loaded design (the simulator's diagnostics) are not loaded."""
    dl, K, Ts = design.delay, design.grid.actuator_nodes - 1, design.simulation.sample_time
    if dl.true / K < Ts * (1 - 1e-9):
        raise DesignError(
            "grid.actuator_nodes",
            f"D/K = {dl.true / K:.4g} s is below simulation.sample_time = {Ts:g} s: the actuator node next to "
            "tau = 1 would need the sample being computed; use at most D/Ts + 1 nodes",
        )


def load_design(path, max_memory=None) -> Design:
    """Read and validate a design file (TOML; keys in docs/design-files.md).

    Parameters
    ----------
    path : str or os.PathLike
        The design file.
    max_memory : str or float, optional
        The memory limit the agent grid is held against (see `parse_design`).

    Returns
    -------
    Design
        Frozen and validated; `DesignError` naming the key at fault otherwise (one line, e.g.
        ``delay.lower: must be below delay.upper (4 >= 0.1)``).

    Examples
    --------
    >>> import toolkit
    >>> d = toolkit.load_design("designs/paper.toml")
    >>> (d.grid.M, d.grid.N, d.delay.true)
    (51, 50, 2.0)
    """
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
    return parse_design(doc, source=str(path), max_memory=max_memory)
