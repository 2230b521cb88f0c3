"""The weights b1, b2 of the normalised update law (docs/adaptation.md): the optimum of the gains
layer (`gain_optimum`, the b1, b2 of `formation gains`), computed from the design, never typed in,
and cached by what they depend on (rho, [D_lo, D_hi], each field's lam', the series tolerance and
the [conditions] overrides: not the true delay, the initial estimate, the grid or [simulation])."""

from __future__ import annotations

import json

from ..control.functional import NormalizerWeights
from ..model.design import Design
from .gains import gain_optimum
from .roa import Optimum

__all__ = ["certified_optimum", "normalizer_weights", "remember_optimum", "weights_key"]

_CACHE: dict[str, Optimum] = {}


def weights_key(design: Design) -> str:
    """The part of the design the weights depend on, as canonical JSON (the cache key): rho,
    delay.lower, delay.upper, each field's lam' (re, im), grid.tolerance and the [conditions]
    overrides."""
    d = design.delay
    lam = {f.name: [complex(f.lam_prime).real, complex(f.lam_prime).imag] for f in design.fields}
    cond = {k: getattr(design.conditions, k) for k in ("L1", "R1", "R2", "b1", "b2")}
    parts = {"rho": design.adaptation.rho, "lower": d.lower, "upper": d.upper, "lam_prime": lam,
             "tolerance": design.grid.tolerance, "conditions": cond}
    return json.dumps(parts, sort_keys=True)


def normalizer_weights(design: Design) -> NormalizerWeights:
    """b1, b2 of the Lyapunov functional V1 (equ-6-V-adp) at the optimum of M1 (`formation gains`).

    Parameters
    ----------
    design : Design
        The design.

    Returns
    -------
    NormalizerWeights
        b1, b2 (computed once per `weights_key`, a few seconds: the kernel norms dominate); a
        design's [conditions] b1, b2 replace them (research: N = int int (1+s)|h|^2 is b1 = b2 = 0).
    """
    over = design.conditions
    if over.b1 is not None and over.b2 is not None:
        return NormalizerWeights(over.b1, over.b2)
    c = certified_optimum(design).constants
    return NormalizerWeights(float(c.b1 if over.b1 is None else over.b1), float(c.b2 if over.b2 is None else over.b2))


def certified_optimum(design: Design) -> Optimum:
    """The gains optimum of the design (`gain_optimum`: b1, b2, eps1 and M1, the certified region),
    cached by `weights_key`."""
    key = weights_key(design)
    if key not in _CACHE:
        _CACHE[key] = gain_optimum(design)
    return _CACHE[key]


def remember_optimum(design: Design, optimum: Optimum) -> None:
    """Take a gains optimum computed elsewhere (`certified_optimum(design)` in a process pool's
    parent) as this design's."""
    _CACHE.setdefault(weights_key(design), optimum)
