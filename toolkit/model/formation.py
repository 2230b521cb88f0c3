"""Desired formations (Remark 1): steady states of the plant with U = 0.

Per Fourier mode n the continuum steady state solves (SPEC section 2)

    ubar_n'' + beta ubar_n' + (lam - n^2) ubar_n = 0,  ubar_n(0) = f_n,  ubar_n(1) = g_n,

whose solution, with x = lam' - n^2 and v = exp(beta s / 2) ubar_n, is

    v(s) = f_n cos(w s) + (exp(beta/2) g_n - f_n cos w) sin(w s) / sin(w),   w = sqrt(x),
         = f_n R(1 - s) + exp(beta/2) g_n R(s),   R(a) = sin(w a) / sin(w),

evaluated as ubar_n = f_n e^{-beta s/2} R(1-s) + g_n e^{beta (1-s)/2} R(s), each term by
toolkit.numerics.entire.sin_ratio: branch-free, and without the overflow of cos w and sin w
once lam' - n^2 < -5e5 (the exponents are summed before they are taken).  A formation that does leave double
precision is reported (NumericalOverflow), not passed on.  The agent network's own steady state (the exact solution of the
central-difference network, equ-disu, with leaders on rings 0 and M-1) is a tridiagonal
solve per angular mode.  Both are offered; `FormationPair` reports their difference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..exceptions import NumericalOverflow
from ..numerics.entire import sin_ratio
from .design import FieldParams, GridSpec
from .network import Chain, angular_eigenvalues, angular_modes, s_grid, theta_grid

__all__ = ["FormationPair", "continuum_formation", "continuum_mode", "formation_pair", "network_formation"]


def continuum_mode(params: FieldParams, n: int, s) -> np.ndarray:
    """ubar_n(s) in closed form (Remark 1); resonance is rejected when the design loads."""
    s = np.asarray(s, dtype=float)
    x = params.lam_prime - n * n
    f, g, beta = params.f_coeff(n), params.g_coeff(n), params.beta
    with np.errstate(over="ignore", invalid="ignore"):
        out = f * sin_ratio(x, 1.0 - s, -beta * s / 2) + g * sin_ratio(x, s, beta * (1.0 - s) / 2)
    if not np.all(np.isfinite(out)):
        raise NumericalOverflow(f"the continuum formation of mode n = {n} leaves double precision (lam' = {x + n * n})")
    return out


def continuum_formation(params: FieldParams, s, theta) -> np.ndarray:
    """ubar(s, theta) = sum_n ubar_n(s) exp(j n theta) on the grid s x theta."""
    s = np.asarray(s, dtype=float)
    theta = np.asarray(theta, dtype=float)
    out = np.zeros((s.size, theta.size), dtype=complex)
    for n in params.modes:
        out += np.outer(continuum_mode(params, n, s), np.exp(1j * n * theta))
    return out


def network_formation(params: FieldParams, M: int, N: int) -> np.ndarray:
    """Exact steady state of the M x N agent network (rings x agents), leaders included."""
    chain = Chain(params.lam, params.beta, M)
    modes = angular_modes(N)
    mu = angular_eigenvalues(N)
    theta = theta_grid(N)
    out = np.zeros((M, N), dtype=complex)
    for n in params.modes:
        k = int(np.flatnonzero(modes == n)[0])
        col = chain.steady_state(mu[k], params.f_coeff(n), params.g_coeff(n))
        out += np.outer(col, np.exp(1j * n * theta))
    return out


@dataclass(frozen=True)
class FormationPair:
    """The continuum and the network-exact formation of one field on the agent grid."""

    field: str
    s: np.ndarray
    theta: np.ndarray
    continuum: np.ndarray
    network: np.ndarray

    @property
    def max_difference(self) -> float:
        return float(np.max(np.abs(self.continuum - self.network)))

    @property
    def relative_difference(self) -> float:
        return self.max_difference / max(float(np.max(np.abs(self.network))), 1e-300)


def formation_pair(name: str, params: FieldParams, grid: GridSpec) -> FormationPair:
    """Both formations of one field on the design's agent grid."""
    s, theta = s_grid(grid.M), theta_grid(grid.N)
    return FormationPair(
        field=name,
        s=s,
        theta=theta,
        continuum=continuum_formation(params, s, theta),
        network=network_formation(params, grid.M, grid.N),
    )
