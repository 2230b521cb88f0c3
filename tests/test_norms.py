"""L1, R1, R2 from the kernels: closed forms against quadrature, envelopes over the angular
modes, and the operator inequalities themselves on random functions."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from support import load, variant

from toolkit.exceptions import NormError
from toolkit.kernels.continuum import Kernels
from toolkit.proof.norms import constants_at, field_constants, kernel_components, proof_constants

CASES = [(29.75, 4.0), (29.75, 0.1), (19.75, 1.3), (11.96 + 2.08j, 0.5), (-5.0, 2.0)]


def _gl(n, a=0.0, b=1.0):
    x, w = np.polynomial.legendre.leggauss(n)
    return a + (b - a) * (x + 1) / 2, w * (b - a) / 2


def _graded(n_panels=40, a=1e-6, b=1.0, nodes=12):
    """Composite Gauss-Legendre on geometric panels: for integrands like 1/sqrt(x) near 0."""
    edges = np.geomspace(a, b, n_panels + 1)
    xs, ws = zip(*(_gl(nodes, lo, hi) for lo, hi in itertools.pairwise(edges)))
    return np.concatenate(xs), np.concatenate(ws)


@pytest.mark.parametrize("c,dhat", CASES)
def test_hilbert_schmidt_sums_match_quadrature(c, dhat):
    k = kernel_components(c, dhat)
    K = Kernels(c)
    s0 = 1e-5 / dhat  # below s0: gamma(s, .) ~ k(1, .), eta(s, .) ~ l(1, .), d_Dh gamma ~ 0
    s, ws = (np.concatenate(p) for p in zip(_graded(12, s0, 0.05, 8), _gl(64, 0.05, 1.0)))
    t, wt = _gl(120)
    S, T = np.meshgrid(s, t, indexing="ij")
    one = np.ones_like(t)

    def hs(vals, start=0.0):
        return math.log(float(ws @ np.abs(vals) ** 2 @ wt) + start) / 2

    k1, l1 = (float(wt @ np.abs(f(one, t)) ** 2) * s0 for f in (K.k, K.l))
    assert k["hs_gamma"] == pytest.approx(hs(K.gamma(S, T, 0, dhat), k1), abs=2e-3)
    assert k["hs_eta"] == pytest.approx(hs(K.eta(S, T, 0, dhat), l1), abs=2e-3)
    assert k["hs_gamma_dhat"] == pytest.approx(hs(K.gamma_dhat(S, T, 0, dhat)), abs=2e-3)
    row = math.log(float(wt @ np.abs(K.gamma(np.ones_like(t), t, 0, dhat)) ** 2)) / 2
    assert k["row_gamma1"] == pytest.approx(row, abs=1e-6)


@pytest.mark.parametrize("c,dhat", CASES)
def test_young_norms_match_quadrature(c, dhat):
    """int_0^1 |p|, |q|, |p + Dh d_Dh p|: graded quadrature above x1, the leading 1/sqrt term below."""
    k = kernel_components(c, dhat)
    K = Kernels(c)
    x1 = 2e-6 / dhat
    x, w = _graded(60, x1, 1.0, 12)
    near = abs(c) * math.sqrt(x1 / (math.pi * dhat))
    zero = np.zeros_like(x)
    kernels = {
        "l1_p": K.p(x, zero, 0, dhat),
        "l1_q": K.q(x, zero, 0, dhat),
        "l1_p_dhat": K.p(x, zero, 0, dhat) + dhat * K.p_dhat(x, zero, 0, dhat),
    }
    for name, vals in kernels.items():
        assert k[name] == pytest.approx(math.log(float(w @ np.abs(vals)) + near), abs=5e-3), name


@pytest.mark.parametrize("c,dhat", [(29.75, 2.0), (11.96 + 2.08j, 0.7)])
def test_mode_n_kernels_stay_under_the_envelopes(c, dhat):
    """|gamma_n| <= |gamma_0| etc. and, for d/dDh, the n-uniform envelopes the constants use."""
    K = Kernels(c)
    rng = np.random.default_rng(3)
    s = rng.uniform(0.01, 1, 400)
    tau = s * rng.uniform(0.0, 0.99, 400)
    g0, p0 = K.gamma(s, tau, 0, dhat), K.p(s, tau, 0, dhat)
    pd0 = p0 + dhat * K.p_dhat(s, tau, 0, dhat)
    gd0 = K.gamma_dhat(s, tau, 0, dhat)
    for n in range(1, 9):
        assert np.all(np.abs(K.gamma(s, tau, n, dhat)) <= np.abs(g0) * (1 + 1e-9) + 1e-300)
        assert np.all(np.abs(K.eta(s, tau, n, dhat)) <= np.abs(K.eta(s, tau, 0, dhat)) * (1 + 1e-9))
        assert np.all(np.abs(K.q(s, tau, n, dhat)) <= np.abs(K.q(s, tau, 0, dhat)) * (1 + 1e-9))
        pdn = K.p(s, tau, n, dhat) + dhat * K.p_dhat(s, tau, n, dhat)
        assert np.all(np.abs(pdn) <= (np.abs(pd0) + np.abs(p0) / math.e) * (1 + 1e-9))
        gdn = K.gamma_dhat(s, tau, n, dhat)
        assert np.all(np.abs(gdn) <= (np.abs(gd0) + np.abs(g0) / (math.e * dhat)) * (1 + 1e-9))


def _random_function(rng, modes=8):
    a = rng.normal(size=modes) / np.arange(1, modes + 1)
    k = np.arange(1, modes + 1)
    return lambda x: np.sum(a * np.sin(np.pi * np.asarray(x)[..., None] * k + a), axis=-1)


class _Quadrature:
    """Volterra and Fredholm integrals on Gauss-Legendre nodes.

    A singular Volterra kernel K(s - tau) ~ -c/sqrt(pi Dh (s - tau)) is integrated with
    s - tau = x_c + (s - x_c) u^2 above x_c = 1e-6/Dh and its leading term below.
    """

    def __init__(self, n=72):
        self.x, self.w = _gl(n)
        self.u, self.wu = _gl(48)

    def norm(self, vals):
        return math.sqrt(float(self.w @ np.abs(vals) ** 2))

    def fredholm(self, kernel, f):
        X, T = np.meshgrid(self.x, self.x, indexing="ij")
        return kernel(X, T) @ (self.w * f(self.x))

    def volterra(self, kernel, f):
        s = self.x[:, None]
        tau = s * self.u[None, :]
        return np.sum(kernel(s + 0 * tau, tau) * f(tau) * s * self.wu, axis=1)

    def singular(self, kernel, f, c, dhat):
        s = self.x[:, None]
        xc = np.minimum(1e-6 / dhat, s)
        gap = xc + (s - xc) * self.u[None, :] ** 2
        tau = s - gap
        body = np.sum(kernel(s + 0 * tau, tau) * f(tau) * 2 * (s - xc) * self.u * self.wu, axis=1)
        return body - c * np.sqrt(xc[:, 0] / (np.pi * dhat)) * f(self.x)


@pytest.mark.parametrize("c,dhat", [(10.0, 1.0), (29.75, 0.5), (11.96 + 2.08j, 0.7)])
def test_the_inequalities_hold_on_random_functions(c, dhat):
    K, Q = Kernels(c), _Quadrature()
    cons, comp = constants_at(c, dhat), kernel_components(c, dhat)
    rng = np.random.default_rng(11)
    for _ in range(2):
        phi, theta = _random_function(rng), _random_function(rng)
        n2 = Q.norm(phi(Q.x)) ** 2 + Q.norm(theta(Q.x)) ** 2
        # R2: w = phi - K phi, h = theta - Dh P theta - Gamma phi
        w = phi(Q.x) - Q.volterra(K.k, phi)
        p = Q.singular(lambda s, t: K.p(s, t, 0, dhat), theta, c, dhat)
        h = theta(Q.x) - dhat * p - Q.fredholm(lambda s, t: K.gamma(s, t, 0, dhat), phi)
        assert Q.norm(w) ** 2 + Q.norm(h) ** 2 <= math.exp(cons["R2"]) * n2
        assert Q.norm(p) <= math.exp(comp["l1_p"]) * Q.norm(theta(Q.x)) * (1 + 1e-6)
        # R1: phi = w + L w, theta = h + Dh Q h + Eta w   (w, h random here)
        back_phi = phi(Q.x) + Q.volterra(K.l, phi)
        q = Q.singular(lambda s, t: K.q(s, t, 0, dhat), theta, c, dhat)
        back_th = theta(Q.x) + dhat * q + Q.fredholm(lambda s, t: K.eta(s, t, 0, dhat), phi)
        assert Q.norm(back_phi) ** 2 + Q.norm(back_th) ** 2 <= math.exp(cons["R1"]) * n2
        # P1 = Gamma (I + L) d_t w: |P1|^2 <= L1 |d_t w|^2
        p1 = Q.fredholm(lambda s, t: K.gamma(s, t, 0, dhat), lambda x: np.interp(x, Q.x, back_phi))
        assert Q.norm(p1) ** 2 <= math.exp(cons["L1"]) * Q.norm(phi(Q.x)) ** 2


@pytest.mark.parametrize("c", [10.0, 29.75, 11.96 + 2.08j])
def test_first_row_of_gamma_composed_with_the_inverse_is_l(c):
    """k(1, .) (I + L) = l(1, .): why ||l(1, .)|| bounds the s = 0 row of P1's kernel."""
    K = Kernels(c)
    tau, xi_u = _gl(40)[0], _gl(40)
    xi = tau[:, None] + (1 - tau[:, None]) * xi_u[0][None, :]
    integral = np.sum(
        K.k(np.ones_like(xi), xi) * K.l(xi, tau[:, None] + 0 * xi) * (1 - tau[:, None]) * xi_u[1], axis=1
    )
    np.testing.assert_allclose(
        K.k(np.ones_like(tau), tau) + integral, K.l(np.ones_like(tau), tau), rtol=1e-9, atol=1e-12
    )


def test_dhat_maximisation_is_not_beaten_by_a_fine_scan():
    fc = field_constants("u", 14.0 - 0.25, 0.5, 1.5, points=9)
    scan = np.linspace(0.5, 1.5, 41)
    for key in ("R1", "R2", "L1"):
        best = max(constants_at(13.75, d)[key] for d in scan)
        assert fc.log_values[key] >= best - 1e-9
        assert 0.5 <= fc.dhat[key] <= 1.5


@pytest.fixture(scope="module")
def paper_norms():
    return proof_constants(load("paper"))


def test_paper_design_constants(paper_norms):
    pc = paper_norms
    u = next(f for f in pc.fields if f.field == "u")
    growth = 4.0 * (29.75 - math.pi**2)  # SPEC section 8: the kernels reach exp(~80) at Dh = 4
    assert abs(u.components["hs_gamma"] - growth) < 5.0
    assert u.dhat["L1"] == 4.0 and u.dhat["R2"] == 4.0
    assert pc.log_L1 >= 2 * growth - 10 and pc.log_R2 >= 2 * growth - 20
    assert pc.log_L1 == max(f.log_values["L1"] for f in pc.fields)
    assert all(v == "computed" for v in pc.source.values())
    assert all(math.isfinite(pc.value(k)) for k in ("L1", "R1", "R2"))


def test_design_overrides_win():
    pc = proof_constants(variant("paper", conditions={"L1": 5.0, "R2": 7.0}))
    assert pc.source == {"L1": "design", "R1": "computed", "R2": "design"}
    assert pc.value("L1") == pytest.approx(5.0) and pc.value("R2") == pytest.approx(7.0)


def test_bad_input():
    with pytest.raises(NormError, match="dhat"):
        kernel_components(10.0, 0.0)
    with pytest.raises(NormError, match="conditions.L1"):
        proof_constants(variant("paper", conditions={"L1": 0.5}))


def test_a_huge_delay_bound_underflows_to_a_bound_not_an_error():
    """At Dh = 1e6 every term of the Young integrand underflows (the fuzzer found log(0)); the
    norm is then bounded by 1e-300, and the norms still decrease with Dh for a stable c."""
    far, near = kernel_components(5.0, 1e6), kernel_components(5.0, 10.0)
    for key in ("l1_p", "l1_p_dhat", "l1_q"):
        assert math.isfinite(far[key]) and far[key] <= near[key]
