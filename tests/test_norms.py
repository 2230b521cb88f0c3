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


class _Nystrom:
    """The operators discretised on n Gauss-Legendre nodes, as matrices of the L2 inner product
    (W^(1/2) K W^(-1/2), W the weights): their spectral norms (dense SVD) approximate the
    operator norms, independently of the closed-form sums and Young's bounds of the module.
    Volterra kernels are cut at tau < s; the singular ones (p, q ~ 1/sqrt(s - tau)) are sampled
    off the diagonal, which converges slowly but from below."""

    def __init__(self, n=64):
        self.x, self.w = _gl(n)
        self.S, self.T = np.meshgrid(self.x, self.x, indexing="ij")
        self.I = np.eye(n)
        r = np.sqrt(self.w)
        self.scale = r[:, None] * self.w[None, :] / r[None, :]

    def fredholm(self, kernel):
        return kernel(self.S, self.T) * self.scale

    def volterra(self, kernel):
        vals = np.zeros(self.S.shape, dtype=complex)
        below = self.T < self.S
        vals[below] = kernel(self.S[below], self.T[below])
        return vals * self.scale

    @staticmethod
    def norm2(*blocks) -> float:
        """The squared spectral norm of a block matrix (rows of blocks)."""
        return float(np.linalg.norm(np.block([list(row) for row in blocks]), 2) ** 2)


#: The constants' looseness against the dense-SVD operator norms (measured on the cases below:
#: R2 1.6-2.7, R1 3.7-8.0, L1 81-181, 64 nodes; docs/testing.md).  L1 is the loosest: Young's inequality for p + Dh d_Dh p,
#: the envelope over n (+|p_0|/e, +|gamma_0|/(e Dh)) and the composition with the inverse maps
#: multiply.  An inflation that lifts a measured ratio above ATTAIN fails (148x lifts every one).
ATTAIN = {"R2": 10.0, "R1": 20.0, "L1": 600.0}


@pytest.mark.parametrize("c,dhat", [(10.0, 1.0), (29.75, 0.5), (11.96 + 2.08j, 0.7)])
def test_the_constants_are_attained_within_a_stated_factor(c, dhat):
    """Two-sided: the top singular value of each discretised operator (mode n = 0, which the
    module's envelopes say dominates) is at most the constant, and the constant at most ATTAIN
    times it.  R2: (phi, vartheta) -> (w, h); R1: (w, h) -> (phi, vartheta); L1: P1 = Gamma (I + L)
    d_t w and P2 = (p + Dh d_Dh p)-convolution and d_Dh Gamma composed with the inverse maps."""
    K, A = Kernels(c), _Nystrom()
    cons = {k: math.exp(v) for k, v in constants_at(c, dhat).items()}
    I, Z = A.I, 0 * A.I
    k, l = A.volterra(K.k), A.volterra(K.l)
    gamma = A.fredholm(lambda s, t: K.gamma(s, t, 0, dhat))
    eta = A.fredholm(lambda s, t: K.eta(s, t, 0, dhat))
    p = A.volterra(lambda s, t: K.p(s, t, 0, dhat))
    q = A.volterra(lambda s, t: K.q(s, t, 0, dhat))
    pd = A.volterra(lambda s, t: K.p(s, t, 0, dhat) + dhat * K.p_dhat(s, t, 0, dhat))
    gd = A.fredholm(lambda s, t: K.gamma_dhat(s, t, 0, dhat))
    attained = {
        "R2": A.norm2((I - k, Z), (-gamma, I - dhat * p)),
        "R1": A.norm2((I + l, Z), (eta, I + dhat * q)),
        "L1": max(1.0, A.norm2((gamma @ (I + l),)), A.norm2((pd @ eta + gd @ (I + l), pd @ (I + dhat * q)))),
    }
    for key, value in attained.items():
        ratio = cons[key] / value
        assert 1.0 <= ratio <= ATTAIN[key], (key, ratio)


def test_dhat_maximisation_is_not_beaten_by_a_fine_scan():
    fc = field_constants("u", 14.0 - 0.25, 0.5, 1.5, points=9)
    scan = np.linspace(0.5, 1.5, 41)
    for key in ("R1", "R2", "L1"):
        best = max(constants_at(13.75, d)[key] for d in scan)
        assert fc.log_values[key] >= best - 1e-9
        assert 0.5 <= fc.dhat[key] <= 1.5
    # L1 is the larger of its two parts, reported at the Dh that maximises L1
    lv = fc.log_values
    assert lv["L1"] == max(0.0, lv["P1"], lv["P2"]) and fc.dhat["P1"] == fc.dhat["P2"] == fc.dhat["L1"]


def test_maximisation_refines_an_interior_maximum():
    """The grid's best cell is refined (bounded Brent) when the maximum lies inside it, to 1e-6
    of the interval; at an end of the interval the grid node is the answer."""
    from toolkit.proof.norms import _maximise

    for peak in (0.37, 0.5 + 1e-3, 0.9):
        value, where = _maximise(lambda x: 2.0 - (x - peak) ** 2, 0.0, 1.0, 9)
        assert where == pytest.approx(peak, abs=2e-6) and value == pytest.approx(2.0, abs=1e-11)
    assert _maximise(lambda x: x, 0.2, 1.3, 5) == (1.3, 1.3)
    assert _maximise(lambda x: -x, 0.2, 1.3, 5) == (-0.2, 0.2)


@pytest.fixture(scope="module")
def paper_norms():
    return proof_constants(load("paper"))


def test_paper_design_constants(paper_norms):
    pc = paper_norms
    u = next(f for f in pc.fields if f.field == "u")
    # ||Gamma||_HS at Dh = 4 against the top singular value of the discretised operator: the
    # leading sine mode, exp(Dh (c - pi^2) s), makes Gamma nearly rank one, so they agree
    A, K = _Nystrom(48), Kernels(29.75)
    top = math.log(A.norm2((A.fredholm(lambda s, t: K.gamma(s, t, 0, 4.0)),))) / 2
    assert u.components["hs_gamma"] == pytest.approx(top, abs=1e-3)
    growth = 4.0 * (29.75 - math.pi**2)  # SPEC section 8: the kernels reach exp(~80) at Dh = 4
    assert u.dhat["L1"] == 4.0 and u.dhat["R2"] == 4.0
    assert pc.log_L1 >= 2 * growth - 10 and pc.log_R2 >= 2 * growth - 20
    assert pc.log_L1 == max(f.log_values["L1"] for f in pc.fields)
    assert all(v == "computed" for v in pc.source.values())
    assert all(math.isfinite(pc.value(k)) for k in ("L1", "R1", "R2"))


def test_design_overrides_win():
    """Overrides replace the computed values; L1 = 1, the least the chain accepts, is accepted."""
    pc = proof_constants(variant("paper", conditions={"L1": 1.0, "R2": 7.0}))
    assert pc.source == {"L1": "design", "R1": "computed", "R2": "design"}
    assert pc.value("L1") == 1.0 and pc.value("R2") == pytest.approx(7.0)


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


def test_reported_values_and_their_logs():
    """ProofConstants.value is e^log below the double's limit and inf above it (never an
    OverflowError), to_dict carries the values and their log10; FieldConstants.to_dict is its
    fields."""
    from toolkit.proof.norms import FieldConstants, ProofConstants

    fc = FieldConstants("u", (1.0, 0.0), {"L1": 709.8}, {"L1": 0.5}, {"hs_k": 0.1})
    pc = ProofConstants(log_L1=709.8, log_R1=1.0, log_R2=-2.0, source={"L1": "computed"}, fields=(fc,))
    assert pc.value("L1") == math.inf and pc.value("R1") == math.e and pc.value("R2") == math.exp(-2.0)
    assert ProofConstants(709.0, 0.0, 0.0, {}, ()).value("L1") == math.exp(709.0)
    d = pc.to_dict()
    assert (d["L1"], d["R1"], d["R2"]) == (math.inf, math.e, math.exp(-2.0))
    assert d["log10_L1"] == pytest.approx(709.8 / math.log(10)) and d["log10_R2"] == pytest.approx(-2.0 / math.log(10))
    assert d["log_R1"] == 1.0 and d["source"] == {"L1": "computed"}
    assert d["fields"][0] == fc.to_dict() == {
        "field": "u", "lam_prime": (1.0, 0.0), "log_values": {"L1": 709.8}, "dhat": {"L1": 0.5}, "components": {"hs_k": 0.1},
    }


def test_log1pexp_on_both_sides_of_zero():
    """ln(1 + e^x) without overflow or loss, for x of either sign."""
    from toolkit.proof.norms import _log1pexp

    for x in (-800.0, -30.0, -3.0, -1e-9, 0.0, 1e-9, 3.0, 30.0):
        assert _log1pexp(x) == pytest.approx(float(np.logaddexp(0.0, x)), rel=1e-14, abs=1e-300)
    assert _log1pexp(800.0) == 800.0


def test_moment_integrals_on_every_branch():
    """ln int_0^1 s^2 e^{r s} ds (series for |r| < 1, closed forms beyond, both exactly at |r| = 1)
    and ln int_0^1 e^{r s} ds against 200-point Gauss-Legendre."""
    from toolkit.proof.norms import _log_e0, _log_e2

    x, w = _gl(200)
    r = np.array([-60.0, -5.0, -1.0 - 1e-12, -1.0, -0.999, -0.3, 0.0, 1e-9, 0.5, 0.999, 1.0, 1.0 + 1e-12, 7.0, 60.0])
    ref2 = np.log(np.exp(np.outer(r, x)) * x**2 @ w)
    ref0 = np.log(np.exp(np.outer(r, x)) @ w)
    np.testing.assert_allclose(_log_e2(r), ref2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(_log_e0(r), ref0, rtol=0, atol=1e-12)


def test_triangle_norms_of_k_and_l_against_nested_quadrature():
    """||k||_HS, ||l||_HS over 0 <= tau <= s <= 1 and ||l(1, .)|| (the module: Duffy map, 48 x 48
    and 64 nodes) against nested Gauss-Legendre (80 nodes in s, 80 in tau on [0, s]); and the
    triangle rule itself on two polynomials with known integrals."""
    from toolkit.proof.norms import _log_hs_triangle

    assert _log_hs_triangle(lambda s, t: 1.0 + 0 * s) == pytest.approx(0.5 * math.log(0.5), abs=1e-14)
    assert _log_hs_triangle(lambda s, t: s * t) == pytest.approx(0.5 * math.log(1 / 18), abs=1e-14)
    xs, ws = _gl(80)
    for c in (29.75, -5.0, 11.96 + 2.08j):
        K, comp = Kernels(c), kernel_components(c, 1.0)
        for name, f in (("hs_k", K.k), ("hs_l", K.l)):
            total = sum(wi * si * float(ws @ np.abs(f(si + 0 * xs, si * xs)) ** 2) for si, wi in zip(xs, ws))
            assert comp[name] == pytest.approx(0.5 * math.log(total), abs=1e-10), (c, name)
        assert comp["row_l1"] == pytest.approx(0.5 * math.log(float(ws @ np.abs(K.l(1 + 0 * xs, xs)) ** 2)), abs=1e-10)


def test_l1_is_one_when_the_kernels_are_weak():
    """lam' = -0.5 at Dh = 4: both parts of L1 are below 1, and L1 is the floor 1 the chain
    needs (sqrt(L1) <= L1), not more."""
    cons = constants_at(-0.5, 4.0)
    assert cons["P1"] < 0 and cons["P2"] < 0 and cons["L1"] == 0.0
