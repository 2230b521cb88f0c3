"""Steady states: closed form against an independent shooting solution; the network steady state
against the sparse 2-D network operator; continuum and network converge at O(h^2)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from support import ROOT

from toolkit.model.design import FieldParams, GridSpec
from toolkit.model.formation import continuum_mode, formation_pair, network_formation
from toolkit.model.loader import load_design
from toolkit.model.network import Chain
from toolkit.numerics.entire import sin_ratio


def _params(lam, beta, f, g):
    return FieldParams(lam=complex(lam), beta=complex(beta), f=tuple(f.items()), g=tuple(g.items()))


def _shooting(p: FieldParams, n: int, s):
    """ubar'' + beta ubar' + (lam - n^2) ubar = 0 by two initial-value problems (DOP853)."""

    def rhs(_, y):
        u, du = y[:2], y[2:]
        return np.concatenate([du, -p.beta * du - (p.lam - n * n) * u])

    y0 = np.array([p.f_coeff(n), 0.0, 0.0, 1.0], dtype=complex)  # two solutions side by side
    sol = solve_ivp(rhs, (0, 1), y0, method="DOP853", rtol=1e-13, atol=1e-14, dense_output=True)
    y1 = sol.y[:, -1]
    slope = (p.g_coeff(n) - y1[0]) / y1[1]
    ys = sol.sol(s)
    return ys[0] + slope * ys[1]


CASES = [
    _params(30, 1, {1: 1}, {1: 1}),
    _params(10, 0, {1: -1, -2: 1}, {1: 1, -2: -1}),
    _params("12+2j", "0.5-0.3j", {1: 1 + 0.5j}, {1: 1, -1: 0.3j}),
    _params(-5, 2.0, {0: 1}, {0: -2}),  # lam' < 0: hyperbolic functions through the same formula
]


@pytest.mark.parametrize("p", CASES)
def test_closed_form_matches_shooting(p):
    s = np.linspace(0, 1, 41)
    for n in p.modes:
        closed = continuum_mode(p, n, s)
        ref = _shooting(p, n, s)
        assert np.max(np.abs(closed - ref)) <= 1e-10 * max(1.0, np.max(np.abs(ref)))
        assert abs(closed[0] - p.f_coeff(n)) <= 1e-14 and abs(closed[-1] - p.g_coeff(n)) <= 1e-13


def test_closed_form_at_lam_prime_equal_n2():
    # w = 0: the entire-function form gives the straight line without a special case.
    p = _params(4.25, 1.0, {2: 1.0}, {2: 3.0})
    s = np.linspace(0, 1, 11)
    assert np.max(np.abs(continuum_mode(p, 2, s) - _shooting(p, 2, s))) < 1e-10


@pytest.mark.parametrize("name", ["paper", "complex-spiral"])
def test_network_steady_state_is_an_equilibrium(name):
    d = load_design(ROOT / "designs" / f"{name}.toml")
    for fs in d.fields:
        for p in (fs.target, fs.initial):
            ub = network_formation(p, d.grid.M, d.grid.N)
            A, B0, B1 = Chain(p.lam, p.beta, d.grid.M).operator(d.grid.N)
            rate = A @ ub[1:-1].ravel() + B0 @ ub[0] + B1 @ ub[-1]
            assert np.max(np.abs(rate)) <= 1e-10 * np.max(np.abs(A.diagonal())) * np.max(np.abs(ub))
            theta = -np.pi + 2 * np.pi * np.arange(d.grid.N) / d.grid.N
            assert np.allclose(ub[0], p.profile("f", theta), atol=1e-14)
            assert np.allclose(ub[-1], p.profile("g", theta), atol=1e-14)


def test_real_field_formation_is_real():
    d = load_design(ROOT / "designs" / "complex-spiral.toml")
    ub = network_formation(d.z.target, d.grid.M, d.grid.N)
    assert np.max(np.abs(ub.imag)) < 1e-14


def test_continuum_network_difference_is_second_order():
    p = _params(30, 1, {1: 1, 0: 0.5}, {1: 1})
    diffs = []
    for M in (11, 21, 41, 81):
        fp = formation_pair("u", p, GridSpec(M=M, N=M - 1, tolerance=1e-12, actuator_nodes=M))
        diffs.append(fp.max_difference)
    rates = np.log2(np.array(diffs[:-1]) / np.array(diffs[1:]))
    assert np.all(rates > 1.9) and np.all(rates < 2.1), rates


@pytest.mark.parametrize("x", [30.0, -5.0, 4.0 + 3.0j, -200.0, 0.3])
def test_sin_ratio_against_the_direct_quotient(x):
    """Where sin(w) is representable, the bounded form equals sin(w a)/sin(w) computed directly."""
    a = np.linspace(0, 1, 11)
    w = np.sqrt(complex(x))
    direct = np.sin(w * a) / np.sin(w)
    np.testing.assert_allclose(sin_ratio(x, a), direct, rtol=1e-12, atol=1e-14)


def test_very_negative_lam_prime_is_finite_and_decays_like_its_asymptote():
    """lam' - n^2 = -5e6: cosh and sinh overflow (the fuzzer found it at -5e5), their ratio
    sinh(w a)/sinh(w) = e^{-w (1 - a)} (1 - e^{-2 w a}) / (1 - e^{-2 w}) does not."""
    p = _params(-5e6, 0.0, {0: 1.0}, {0: 2.0})
    s = np.linspace(0, 1, 21)
    v = continuum_mode(p, 0, s)
    k = np.sqrt(5e6)
    expected = np.exp(-k * s) + 2.0 * np.exp(-k * (1 - s))  # both end layers, exact to e^{-2k}
    np.testing.assert_allclose(v, expected, rtol=1e-12, atol=1e-300)
