"""The agent-network plant: the exact FOH/ZOH discretisation against independent integrations, the
three backends against each other, and the steady state they must leave alone."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from support import load, on_grid

from toolkit.model.agents import field_networks
from toolkit.numerics.discretise import foh_discretisation
from toolkit.sim.plant import CasadiBackend, ExactBackend, ScipyBackend


def _random_system(seed=0, n=6, p=2):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n)) - 3 * np.eye(n)
    B = rng.standard_normal((n, p)) + 1j * rng.standard_normal((n, p))
    return A, B, rng


def test_foh_discretisation_matches_an_independent_integration():
    """x(h) = E x0 + G0 w0 + G1 w1 for w linear on [0, h], against DOP853 at rtol 1e-13."""
    A, B, rng = _random_system()
    n, p = B.shape
    x0 = rng.standard_normal(n) + 1j * rng.standard_normal(n)
    w0, w1 = rng.standard_normal(p), rng.standard_normal(p) + 0.5j
    h = 0.3
    E, G0, G1 = foh_discretisation(A, B, h)

    def rhs(t, y):
        x = y[:n] + 1j * y[n:]
        dx = A @ x + B @ (w0 + (w1 - w0) * t / h)
        return np.concatenate([dx.real, dx.imag])

    sol = solve_ivp(rhs, (0, h), np.concatenate([x0.real, x0.imag]), method="DOP853", rtol=1e-13, atol=1e-15)
    ref = sol.y[:n, -1] + 1j * sol.y[n:, -1]
    got = E @ x0 + G0 @ w0 + G1 @ w1
    assert np.max(np.abs(got - ref)) <= 1e-11 * np.max(np.abs(ref))


def test_zoh_is_the_closed_form():
    """w0 = w1 (zero-order hold): G0 + G1 = A^{-1}(e^{Ah} - I) B, E = e^{Ah} (expm of the real form)."""
    import scipy.linalg as sla

    A, B, _ = _random_system(1)
    h = 0.05
    E, G0, G1 = foh_discretisation(A, B, h)
    assert np.allclose(E, sla.expm(A * h), rtol=0, atol=1e-13)
    assert np.allclose(G0 + G1, np.linalg.solve(A, (E - np.eye(len(A))) @ B), rtol=0, atol=1e-13)


def _at_formation(backend, nets):
    for net in nets:
        backend.set_positions(net.name, net.formation[1:-1])


@pytest.mark.parametrize("name", ["exact", "casadi"])
def test_steady_state_is_conserved_on_the_full_grid(name):
    """Starting at the target formation (51 x 50, both fields) with zero command, nothing moves."""
    nets = field_networks(load("lam14-delay1"))
    backend = ExactBackend(nets) if name == "exact" else CasadiBackend(nets)
    _at_formation(backend, nets)
    zero = {"u": (np.zeros(50, complex),) * 2, "z": (np.zeros(50),) * 2}
    for _ in range(20):
        backend.advance(0.01, zero)
    for net in nets:
        assert np.max(np.abs(backend.positions(net.name) - net.formation[1:-1])) <= 1e-12


def test_cvodes_on_the_positions_keeps_the_formation():
    """Agent coordinates integrate the positions with the leaders as constants ((equ-disu) as
    written): started at the target formation with zero command, the positions stay put."""
    nets = field_networks(on_grid(load("complex-spiral"), 21, 16))
    backend = CasadiBackend(nets, "agents")
    _at_formation(backend, nets)
    zero = {"u": (np.zeros(16, complex),) * 2, "z": (np.zeros(16),) * 2}
    for _ in range(5):
        backend.advance(0.01, zero)
    for net in nets:
        assert np.max(np.abs(backend.positions(net.name) - net.formation[1:-1])) <= 1e-12 * np.max(np.abs(net.formation))


def _inputs(theta, t, Ts):
    u = lambda s: (np.exp(1j * theta) + 0.3j * np.exp(-2j * theta)) * np.sin(3 * s)
    z = lambda s: np.cos(theta) * s + 0.2
    return {"u": (u(t), u(t + Ts)), "z": (z(t), z(t + Ts))}


def _drive(backends, nets, steps=40, Ts=0.01):
    for b in backends:
        _at_formation(b, nets)
    for k in range(steps):
        inp = _inputs(nets[0].theta, k * Ts, Ts)
        for b in backends:
            b.advance(Ts, inp)


def test_backends_agree_and_the_integrators_converge_to_the_exact_one():
    """Exact (modes) vs CVODES and BDF in agent coordinates (the network as equ-disu writes it) and
    CVODES in mode coordinates, small grid with a complex beta: the adaptive integrators' distance
    to the exact discretisation shrinks with their tolerance."""
    d = on_grid(load("complex-spiral"), 11, 8)
    nets = field_networks(d)
    exact = ExactBackend(nets)
    gaps = {}
    for tol in (1e-7, 1e-10):
        others = [
            CasadiBackend(nets, "agents", rtol=tol, atol=tol * 1e-2),
            CasadiBackend(nets, "modes", rtol=tol, atol=tol * 1e-2),
            ScipyBackend(nets, rtol=tol, atol=tol * 1e-2),
        ]
        exact = ExactBackend(nets)
        _drive([exact, *others], nets)
        scale = max(np.max(np.abs(exact.positions(f.name))) for f in nets)
        gaps[tol] = [max(np.max(np.abs(exact.positions(f.name) - o.positions(f.name))) for f in nets) / scale
                     for o in others]
    assert max(gaps[1e-10]) <= 1e-7
    for coarse, fine in zip(gaps[1e-7], gaps[1e-10]):
        assert fine < 0.05 * coarse


def test_real_field_stays_real_and_modes_are_conjugate_symmetric():
    """z is a real field: the exact backend's modal state keeps z_{-n} = conj(z_n)."""
    d = on_grid(load("lam14-delay1"), 11, 8)
    nets = field_networks(d)
    b = ExactBackend(nets)
    _drive([b], nets, steps=10)
    X = b._modes["z"]
    partner = (-np.arange(8)) % 8  # index of mode -n (numpy FFT order; Nyquist is its own partner)
    assert np.max(np.abs(X[partner] - X.conj())) <= 1e-12 * np.max(np.abs(X))
    assert np.isrealobj(b.positions("z"))
