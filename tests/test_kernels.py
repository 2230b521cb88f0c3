"""Kernels verified two ways: series against scipy's Bessel functions, closed-form sine
coefficients against quadrature, kernel PDEs and boundary conditions by finite differences,
AD against finite differences, the inverse pairs, network-exact against continuum."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.special as sp
from scipy.integrate import quad

from toolkit.exceptions import KernelError
from toolkit.kernels.continuum import Kernels
from toolkit.kernels.network_exact import NetworkKernels
from toolkit.kernels.transform import ExpSum, forward_transport, inverse_transport

CS = [29.75, 10.0, -7.5, 11.96 + 2.075j]


def _bessel_ref(c, s, tau, fn):
    x = np.sqrt(complex(c) * (s**2 - tau**2) + 0j)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(np.abs(x) > 0, fn(1, x) / np.where(np.abs(x) > 0, x, 1), 0.5)
    return -c * tau * ratio


@pytest.mark.parametrize("c", CS)
def test_k_l_series_against_scipy(c):
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 1, 200)
    tau = s * rng.uniform(0, 1, 200)
    K = Kernels(c)
    for mine, fn in ((K.k(s, tau), sp.iv), (K.l(s, tau), sp.jv)):
        ref = _bessel_ref(c, s, tau, fn)
        assert np.max(np.abs(mine - ref)) <= 1e-13 * max(1.0, np.max(np.abs(ref)))


@pytest.mark.parametrize("c", CS)
def test_k_boundary_values(c):
    K = Kernels(c)
    s = np.linspace(0, 1, 21)
    assert np.max(np.abs(K.k(s, 0 * s))) == 0.0
    assert np.max(np.abs(K.k(s, s) + c * s / 2)) <= 1e-14 * abs(c)
    assert np.max(np.abs(K.l(s, s) + c * s / 2)) <= 1e-14 * abs(c)


def _fd1(f, x, h):
    return (-f(x + 2 * h) + 8 * f(x + h) - 8 * f(x - h) + f(x - 2 * h)) / (12 * h)


def _fd2(f, x, h):
    return (-f(x + 2 * h) + 16 * f(x + h) - 30 * f(x) + 16 * f(x - h) - f(x - 2 * h)) / (12 * h * h)


@pytest.mark.parametrize("c", CS)
def test_k_l_pde_residual(c):
    K = Kernels(c)
    rng = np.random.default_rng(1)
    s = rng.uniform(0.3, 0.95, 30)
    tau = s * rng.uniform(0.1, 0.9, 30)
    h = 2e-3
    for fn, sign in ((K.k, 1.0), (K.l, -1.0)):
        kss = _fd2(lambda x: fn(x, tau), s, h)
        ktt = _fd2(lambda x: fn(s, x), tau, h)
        res = kss - ktt - sign * c * fn(s, tau)
        assert np.max(np.abs(res)) <= 1e-6 * abs(c) ** 2


def _volterra_gl(kernel, f, s, nodes=40):
    x, w = np.polynomial.legendre.leggauss(nodes)
    tau = (x + 1) * s / 2
    return np.sum(w * s / 2 * kernel(s, tau) * f(tau))


@pytest.mark.parametrize("c", CS)
def test_l_inverts_k(c):
    """T^{-1}[T[f]] = f for w = f - int_0^s k f, f = w + int_0^s l w (nested Gauss-Legendre)."""
    K = Kernels(c)

    def f(t):
        return np.sin(2.3 * t) + t**2 - 0.4 * np.cos(5 * t) * t

    def w(t):
        t = np.atleast_1d(t)
        return np.array([f(ti) - _volterra_gl(K.k, f, ti) for ti in t])

    for s in (0.2, 0.55, 0.9, 1.0):
        back = w(s)[0] + _volterra_gl(K.l, w, s)
        assert abs(back - f(s)) <= 1e-10 * max(1, abs(f(s)))


@pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")
@pytest.mark.parametrize("c", [29.75, 10.0, -7.5])
def test_sine_coefficients_against_quadrature(c):
    K = Kernels(c)

    def k1(x):
        return np.real(_bessel_ref(c, 1.0, x, sp.iv)) if x < 1 else -c / 2

    def l1(x):
        return np.real(_bessel_ref(c, 1.0, x, sp.jv)) if x < 1 else -c / 2

    for i in (1, 2, 3, 5, 8, 13, 21, 34):
        for f, coeffs in ((k1, K.kappa), (l1, K.ell)):
            ref = quad(f, 0, 1, weight="sin", wvar=i * np.pi, epsabs=1e-16, epsrel=1e-15, limit=200)[0]
            assert abs(coeffs[i - 1] - ref) <= 1e-14 * max(1.0, abs(c))


def test_sine_coefficients_complex_c_gauss_legendre():
    c = 11.96 + 2.075j
    K = Kernels(c)
    x, w = np.polynomial.legendre.leggauss(200)
    xi = (x + 1) / 2
    for i in (1, 2, 7, 30):
        ref = np.sum(w / 2 * np.sin(i * np.pi * xi) * K.k(1.0, xi))
        assert abs(K.kappa[i - 1] - ref) <= 1e-14 * abs(c)


@pytest.mark.parametrize("c", CS)
def test_gamma_eta_pde_and_boundaries(c):
    K = Kernels(c)
    dh, n = 0.8, 2
    rng = np.random.default_rng(2)
    s = rng.uniform(0.2, 0.9, 20)
    tau = rng.uniform(0.1, 0.9, 20)
    h = 1e-3
    for kern, shift in ((K.gamma, c - n * n), (K.eta, -(n * n))):
        gs = _fd1(lambda x: kern(x, tau, n, dh), s, h)
        gtt = _fd2(lambda t: kern(s, t, n, dh), tau, h)
        res = gs - dh * (gtt + shift * kern(s, tau, n, dh))
        assert np.max(np.abs(res)) <= 1e-7 * np.max(np.abs(gs) + 1)
        assert np.max(np.abs(kern(s, 0 * s, n, dh))) <= 1e-13
        assert np.max(np.abs(kern(s, 0 * s + 1, n, dh))) <= 1e-13 * np.max(np.abs(kern(s, tau, n, dh)))


@pytest.mark.parametrize("c", [29.75, -7.5])
def test_gamma_initial_condition_in_L2(c):
    """gamma_n(0, .) = k(1, .) in L2 (initial-gamman), from `Kernels.gamma` itself: at s = 0 the
    series is the sine series of k(1, .) whatever n and Dh, so ||gamma_n(0, .) - k(1, .)||^2 is
    the Parseval tail ||k(1,.)||^2 - 2 sum_i |kappa_i|^2 of the terms used (which holds only if
    the kappa_i are the true sine coefficients); and gamma_n(s, .) -> k(1, .) as s -> 0."""
    K = Kernels(c)
    x, w = np.polynomial.legendre.leggauss(1000)
    tau = (x + 1) / 2
    k1 = K.k(1.0, tau)
    norm2 = np.sum(w / 2 * np.abs(k1) ** 2)
    terms = K.full_series.terms
    tail = norm2 - 2 * np.sum(np.abs(K.kappa[:terms]) ** 2)
    assert 0 < tail < 1e-3 * norm2
    first = None
    for n, dhat in ((0, 0.5), (3, 4.0)):
        g0 = K.gamma(0.0, tau, n, dhat)
        first = g0 if first is None else first
        np.testing.assert_array_equal(g0, first)  # no n, no Dh at s = 0
        err2 = np.sum(w / 2 * np.abs(g0 - k1) ** 2)
        assert abs(err2 - tail) <= 2e-3 * tail  # the quadrature's own error near the Gibbs jump
    away = [np.sum(w / 2 * np.abs(K.gamma(s, tau, 3, 4.0) - k1) ** 2) for s in (1e-2, 1e-4)]
    assert away[0] > away[1] > err2


@pytest.mark.parametrize("c", CS)
def test_flux_kernels(c):
    """p_s = -p_tau and p(s, 0) = -gamma_tau(s, 1); the same for q and eta."""
    K = Kernels(c)
    dh, n, h = 1.3, 1, 1e-4
    s = np.array([0.4, 0.7, 1.0])
    tau = np.array([0.1, 0.3, 0.55])
    for flux, sine in ((K.p, K.gamma), (K.q, K.eta)):
        ps = (flux(s + h, tau, n, dh) - flux(s - h, tau, n, dh)) / (2 * h)
        pt = (flux(s, tau + h, n, dh) - flux(s, tau - h, n, dh)) / (2 * h)
        assert np.max(np.abs(ps + pt)) <= 1e-6 * np.max(np.abs(ps))
        gt = (3 * sine(s, 1.0, n, dh) - 4 * sine(s, 1 - h, n, dh) + sine(s, 1 - 2 * h, n, dh)) / (2 * h)
        assert np.max(np.abs(flux(s, 0 * s, n, dh) + gt)) <= 1e-6 * np.max(np.abs(gt))
    with pytest.raises(KernelError):
        K.p(0.5, 0.5, 0, 1.0)


@pytest.mark.parametrize("c", CS)
def test_dhat_derivative_by_ad(c):
    K = Kernels(c)
    s, tau, n, dh, h = 0.7, np.linspace(0.05, 0.95, 7), 1, 1.7, 1e-5
    for kern, dkern in ((K.gamma, K.gamma_dhat), (K.eta, K.eta_dhat)):
        fd = (kern(s, tau, n, dh + h) - kern(s, tau, n, dh - h)) / (2 * h)
        assert np.max(np.abs(dkern(s, tau, n, dh) - fd)) <= 1e-7 * np.max(np.abs(fd))
    fd = (K.p(1.0, tau, n, dh + h) - K.p(1.0, tau, n, dh - h)) / (2 * h)
    assert np.max(np.abs(K.p_dhat(1.0, tau, n, dh) - fd)) <= 1e-7 * np.max(np.abs(fd))


NETWORK_CASES = [(10.0, 0.0), (13.9375, 0.5), (11.96 + 2.075j, 0.5 - 0.3j)]


@pytest.mark.parametrize("c,beta", NETWORK_CASES)
def test_network_gains_two_ways(c, beta):
    """Discrete backstepping recursion and the residue formula give the same gains."""
    NK = NetworkKernels(c, 31, 24, beta=beta)
    kap, ell = NK.gains_by_residues()
    assert np.max(np.abs(kap - NK.kappa)) <= 1e-11 * np.max(np.abs(NK.kappa))
    assert np.max(np.abs(ell - NK.ell)) <= 1e-11 * np.max(np.abs(NK.ell))


@pytest.mark.parametrize("c,beta", NETWORK_CASES)
def test_network_backstepping_shifts_spectrum(c, beta):
    """A + b k^T on the network has the target eigenvalues sigma_l - lam'_h exactly."""
    NK = NetworkKernels(c, 31, 24, beta=beta)
    ch = NK.chain
    m = NK.M - 2
    A = np.diag(np.full(m, ch.lam - 2 / ch.h**2, dtype=complex)) + ch.nu * (np.eye(m, k=1) + np.eye(m, k=-1))
    k = -NK.transformation[-1]
    Acl = A.copy()
    Acl[-1] += ch.nu * k
    eig = np.sort_complex(np.linalg.eigvals(Acl))
    target = np.sort_complex(ch.sigma - NK.c)
    assert np.max(np.abs(eig - target)) <= 1e-8 * np.max(np.abs(target))


def _modal_identity(series, mu, dhat, phi_l, w_l, rng):
    theta = ExpSum(rng.standard_normal(4) + 1j * rng.standard_normal(4), rng.uniform(-3, 3, 4))
    h = forward_transport(series, mu, dhat, phi_l, theta)
    back = inverse_transport(series, mu, dhat, w_l, h)
    s = np.linspace(0, 1, 201)
    return np.max(np.abs(back(s) - theta(s))) / np.max(np.abs(theta(s)))


@pytest.mark.parametrize("c,beta", NETWORK_CASES)
def test_transformation_inverse_identity_per_mode(c, beta):
    """(phi, vartheta) -> (w, h) -> (phi, vartheta) is the identity on random smooth data."""
    rng = np.random.default_rng(3)
    NK = NetworkKernels(c, 31, 24, beta=beta)
    m = NK.M - 2
    S = 2 / (NK.M - 1) * np.sin(np.outer(np.arange(1, m + 1), np.arange(1, m + 1)) * np.pi / (NK.M - 1))
    s = np.arange(1, m + 1) / (NK.M - 1)
    for n in (0, 1, 5):
        phi = np.sin(np.pi * s * rng.uniform(0.5, 2)) * (1 + 1j * rng.uniform()) + s**2
        w = NK.transformation[:m] @ phi
        assert np.max(np.abs(np.linalg.solve(NK.transformation[:m], w) - phi)) <= 1e-12
        assert np.max(np.abs(NK.inverse_transformation[:m] @ w - phi)) <= 1e-10
        err = _modal_identity(NK.series(), float(NK.mu(n)), 0.9, S @ phi, S @ w, rng)
        assert err <= 1e-8


def test_transformation_inverse_identity_2d():
    """The same identity assembled in 2-D: physical data -> angular modes -> maps -> back."""
    from toolkit.model.network import from_angular_modes, to_angular_modes

    rng = np.random.default_rng(4)
    M, N, dh = 21, 16, 1.1
    NK = NetworkKernels(12.0, M, N, beta=0.4)
    m = M - 2
    S = 2 / (M - 1) * np.sin(np.outer(np.arange(1, m + 1), np.arange(1, m + 1)) * np.pi / (M - 1))
    th = -np.pi + 2 * np.pi * np.arange(N) / N
    s = np.arange(1, m + 1) / (M - 1)
    phi = np.outer(np.sin(np.pi * s), np.cos(th)) + 0.3j * np.outer(s**2, np.sin(2 * th) + 0.2)
    rates = rng.uniform(-2, 2, 3)
    amp = rng.standard_normal((3, N)) + 1j * rng.standard_normal((3, N))  # vartheta(s, theta_j) = sum amp e^{rate s}
    phi_n = to_angular_modes(phi, axis=1)
    amp_n = to_angular_modes(amp, axis=1)
    grid = np.linspace(0, 1, 51)
    back = np.zeros((grid.size, N), dtype=complex)
    for j, n in enumerate(NK.modes):
        w = NK.transformation[:m] @ phi_n[:, j]
        theta = ExpSum(amp_n[:, j], rates.astype(complex))
        h = forward_transport(NK.series(), float(NK.mu(n)), dh, S @ phi_n[:, j], theta)
        back[:, j] = inverse_transport(NK.series(), float(NK.mu(n)), dh, S @ w, h)(grid)
    physical = from_angular_modes(back, axis=1)
    ref = np.exp(np.outer(grid, rates)) @ amp
    assert np.max(np.abs(physical - ref)) <= 1e-8 * np.max(np.abs(ref))


def test_network_kernels_converge_to_continuum():
    """gamma_n(1, tau) and kappa_i of the network converge to the continuum at O(h^2)."""
    c, dh, n = 12.0, 1.0, 1
    K = Kernels(c)
    tau = np.array([0.25, 0.5, 0.75])
    errs, kerrs = [], []
    for M in (11, 21, 41, 81):
        NK = NetworkKernels(c, M, M - 1)
        errs.append(np.max(np.abs(NK.gamma(1.0, tau, n, dh) - K.gamma(1.0, tau, n, dh))))
        kerrs.append(np.max(np.abs(NK.kappa[:3] - K.kappa[:3])))
    rate = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    krate = np.log2(np.array(kerrs[:-1]) / np.array(kerrs[1:]))
    assert np.all(rate > 1.8), rate
    assert np.all(krate > 1.8), krate


@pytest.mark.parametrize("which", ["k", "l"])
def test_network_transformation_converges_to_continuum(which):
    """As operators, h sum_p k_net(s_q, tau_p) f(tau_p) -> int_0^s k(s, tau) f(tau) dtau at O(h^2).

    (Pointwise the discrete kernel alternates between neighbouring nodes, the usual parity
    decoupling of the discrete wave equation; only its action on smooth data converges.)"""
    c = 12.0
    K = Kernels(c)
    kern = K.k if which == "k" else K.l
    x, w = np.polynomial.legendre.leggauss(60)

    def f(t):
        return np.sin(2 * t) + t

    errs = []
    for M in (11, 21, 41, 81):
        NK = NetworkKernels(c, M, 8)
        h, m = 1.0 / (M - 1), M - 2
        mat = -NK.transformation if which == "k" else NK.inverse_transformation
        off = mat - np.vstack([np.eye(m), np.zeros((1, m))]) * (1 if which == "l" else -1)
        discrete = off @ f(np.arange(1, m + 1) * h)
        s = np.arange(1, M) * h
        ref = np.array([np.sum(w * si / 2 * kern(si, (x + 1) * si / 2) * f((x + 1) * si / 2)) for si in s])
        errs.append(np.max(np.abs(discrete - ref)))
    rate = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rate > 1.9), rate


def test_singular_tail_matches_direct_sum():
    """The closed-form tail of the last-cell weights equals a long direct sum."""
    from toolkit.kernels.continuum import kappa_closed_form

    c, mu, first, last = 29.75, 4.0, 60, 4_000_000
    t1, t2 = Kernels(c).singular_tail("p", mu=mu, first=first)
    i = np.arange(first + 1, last + 1)
    w2 = (i * np.pi) ** 2
    ci = 2 * np.sqrt(w2) * np.where(i % 2 == 1, 1, -1) * kappa_closed_form(c, i)
    d = w2 + mu - c
    direct1 = np.sum(ci / d) + (-c) / (np.pi**2 * (last + 0.5))  # c_i -> -c beyond
    direct2 = np.sum(ci / d**2)
    assert abs(t1 - direct1) <= 1e-10 * abs(t1)
    assert abs(t2 - direct2) <= 1e-12 * abs(t2)


@pytest.mark.parametrize("c", CS)
def test_sine_coefficients_against_mpmath(c):
    """kappa_i, ell_i to 1e-14 for i up to 2e5 (40-digit reference)."""
    import mpmath as mp

    from toolkit.kernels.continuum import ell_closed_form, kappa_closed_form

    mp.mp.dps = 40
    for i in (1, 2, 3, 4, 7, 50, 999, 4000, 200_000):
        w = mp.mpf(i) * mp.pi
        ref_k = complex(-w * mp.sin(mp.sqrt(w * w - c)) / mp.sqrt(w * w - c))
        ref_l = complex(w * mp.sin(mp.sqrt(w * w + c)) / mp.sqrt(w * w + c))
        assert abs(kappa_closed_form(c, np.array([i]))[0] - ref_k) <= 1e-14 * max(1.0, abs(ref_k))
        assert abs(ell_closed_form(c, np.array([i]))[0] - ref_l) <= 1e-14 * max(1.0, abs(ref_l))
