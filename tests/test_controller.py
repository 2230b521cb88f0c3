"""Control law, transformation, P1 and update law: against independent numpy references built
on the public kernel API, the exact exponential-sum transformation, and their own identities."""

from __future__ import annotations

import itertools

import casadi as ca
import numpy as np
import pytest
from support import ROOT, load, random_inputs

from toolkit.control.arrays import kernel_arrays, kernel_arrays_function, kernel_arrays_numpy
from toolkit.control.controller import Controller
from toolkit.control.fieldgraph import used_columns
from toolkit.control.law import control_law, fixed_gains
from toolkit.exceptions import NumericalOverflow
from toolkit.kernels.transform import ExpSum, forward_transport
from toolkit.model.loader import parse_design
from toolkit.model.network import from_angular_modes, to_angular_modes


@pytest.fixture(scope="module", params=[("lam10-delay2", "network"), ("complex-spiral", "network"),
                                        ("complex-spiral", "continuum")], ids=lambda p: f"{p[0]}-{p[1]}")
def setup(request):
    name, family = request.param
    d = load(name)
    return d, Controller(d, family)


def _consistent_data(ctrl: Controller, field: str, seed=0, scale=0.05):
    """Positions near the formation with leaders at s=0 in place, and an actuator state whose
    tau = 0 node equals the leader error at s = 1 (phi(1) = vartheta(0))."""
    d = ctrl.design
    law = ctrl.laws[field]
    M, N, K = d.grid.M, d.grid.N, ctrl.K
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 1, M)[:, None]
    th = ctrl.theta[None, :]
    cplx = 1j if field == "u" else 0.0
    e = scale * (np.sin(np.pi * s) * np.cos(th + rng.uniform()) + s * (1 + cplx) * np.sin(2 * th) + s**2)
    pos = law.formation + e
    tau = np.arange(K)[:, None] / K
    act = scale * (np.cos(3 * tau + th) + cplx * tau * np.sin(th) + 0.3 * rng.standard_normal((K, N))) + 0j
    act[0] = (pos[-1] - law.formation[-1]) * law.weights[-1]
    return pos, to_angular_modes(act, axis=1)


def test_h_vanishes_at_tau_1(setup):
    """h(1) = 0: the implicit law is solved exactly (the defining property of equ-controller)."""
    d, ctrl = setup
    for field in ("u", "z"):
        pos, vt = _consistent_data(ctrl, field)
        out = ctrl.evaluate_field(field, pos, vt, d.delay.true)
        scale = np.max(np.abs(out.h))
        assert np.max(np.abs(out.h[-1])) <= 1e-10 * scale
        assert np.allclose(out.h[-1], 0 * out.Phi, atol=1e-10 * scale)


@pytest.mark.parametrize("name", ["lam10-delay2", "complex-spiral", "lam14-delay1"])
def test_p1_two_forms_agree_network(name):
    """P1 in plant variables vs int gamma d_t phi with d_t phi from the network stencil."""
    d = load(name)
    ctrl = Controller(d, "network")
    for field in ("u", "z"):
        pos, vt = _consistent_data(ctrl, field, seed=1)
        out = ctrl.evaluate_field(field, pos, vt, 0.5 * (d.delay.lower + d.delay.upper))
        err = np.max(np.abs(out.P1 - out.P1_form_b)) / np.max(np.abs(out.P1))
        assert err <= 1e-8


def test_real_coefficients_decouple_x_and_y():
    d = load("lam10-delay2")
    ctrl = Controller(d, "network")
    pos, vt = _consistent_data(ctrl, "u", seed=2)
    law = ctrl.laws["u"]
    pos_x = law.formation + (pos - law.formation).real  # e_y = 0
    vt_x = to_angular_modes(from_angular_modes(vt, axis=1).real, axis=1)
    out = ctrl.evaluate_field("u", pos_x, vt_x, 2.0)
    U = from_angular_modes(out.Phi[None, :], axis=1)[0]
    assert np.max(np.abs(U.imag)) <= 1e-12 * np.max(np.abs(U.real))
    # and the law on x + j y is law(x) + j law(y)
    pos_y = law.formation + 1j * (pos - law.formation).imag
    vt_y = to_angular_modes(1j * from_angular_modes(vt, axis=1).imag, axis=1)
    both = ctrl.evaluate_field("u", pos, vt, 2.0).Phi
    parts = out.Phi + ctrl.evaluate_field("u", pos_y, vt_y, 2.0).Phi
    assert np.max(np.abs(both - parts)) <= 1e-12 * np.max(np.abs(both))


def test_complex_coefficients_couple_x_and_y():
    d = load("complex-spiral")
    ctrl = Controller(d, "network")
    pos, vt = _consistent_data(ctrl, "u", seed=2)
    law = ctrl.laws["u"]
    pos_x = law.formation + (pos - law.formation).real
    vt_x = to_angular_modes(from_angular_modes(vt, axis=1).real, axis=1)
    U = from_angular_modes(ctrl.evaluate_field("u", pos_x, vt_x, 0.5).Phi[None, :], axis=1)[0]
    assert np.max(np.abs(U.imag)) > 1e-3 * np.max(np.abs(U.real))


def _graded_integral(fn, a, b, nodes=24, levels=40):
    """int_a^b fn(x) dx, geometrically graded towards x = a (stiff exponentials near x = 0)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    edges = [a] + [a + (b - a) * 2.0 ** (-k) for k in range(levels, -1, -1)] if a == 0 else [a, b]
    total = 0.0
    for lo, hi in itertools.pairwise(edges):
        t = (x + 1) * (hi - lo) / 2 + lo
        total = total + np.sum(w * (hi - lo) / 2 * fn(t))
    return total


@pytest.mark.parametrize("name", ["lam10-delay2", "complex-spiral"])
def test_control_law_against_kernel_api(name):
    """Phi_n from the controller = the law assembled from NetworkKernels.gamma/.p, with the
    p-integral done by graded Gauss-Legendre quadrature (independent of series.psi0/psi1)."""
    d = load(name)
    ctrl = Controller(d, "network")
    field = "u"
    law = ctrl.laws[field]
    pos, vt = _consistent_data(ctrl, field, seed=3)
    dhat = d.delay.true * 1.1
    out = ctrl.evaluate_field(field, pos, vt, dhat)
    kern = law.kernels
    M, K = d.grid.M, ctrl.K
    h = 1.0 / (M - 1)
    s_int = np.arange(1, M - 1) * h
    phi = (pos[1:-1] - law.formation[1:-1]) * law.weights[1:-1, None]
    phi_n = to_angular_modes(phi, axis=1)
    tau = np.arange(K + 1) / K
    for j, n in enumerate(kern.modes[:6]):
        gamma_term = h * np.sum(kern.gamma(1.0, s_int, n, dhat) * phi_n[:, j])

        def P(x):  # p_n(1, 1 - x) = p_n(x, 0): the kernel depends on s - tau only
            return kern.p(x, 0.0 * x, n, dhat)

        weights = []
        for k in range(K + 1):
            xk = 1.0 - tau[k]  # node k sits at x = 1 - tau_k
            total = 0.0
            for lo, hi in ((xk - 1.0 / K, xk), (xk, xk + 1.0 / K)):
                if lo < -1e-12 or hi > 1 + 1e-12:
                    continue
                lo = 0.0 if abs(lo) < 1e-12 else lo  # grade the stiff cell next to x = 0
                hi = min(hi, 1.0)
                total += _graded_integral(lambda x: P(x) * np.clip(1 - np.abs(x - xk) * K, 0, None), lo, hi)
            weights.append(total)
        weights = np.array(weights)
        known = np.sum(weights[:K] * vt[:, j])
        ref = (gamma_term + dhat * known) / (1 - dhat * weights[K])
        assert abs(out.Phi[j] - ref) <= 1e-9 * max(1.0, abs(ref)), (n, out.Phi[j], ref)


def test_transformation_converges_to_exact_reference():
    """h at the actuator nodes vs the exact exponential-sum transformation: O(Delta^2) in K."""
    import copy

    import tomllib

    doc = tomllib.loads((ROOT / "designs" / "complex-spiral.toml").read_text())
    errs = []
    rng = np.random.default_rng(5)
    rates = rng.uniform(-2, 2, 3) + 1j * rng.uniform(-3, 3, 3)
    amps = rng.standard_normal(3) + 1j * rng.standard_normal(3)
    for nodes in (11, 21, 41):
        dd = copy.deepcopy(doc)
        dd["grid"]["actuator_nodes"] = nodes

        d = parse_design(dd)
        ctrl = Controller(d, "network")
        law = ctrl.laws["u"]
        K = ctrl.K
        n_idx = 2
        pos, _ = _consistent_data(ctrl, "u", seed=6)
        phi = (pos[1:-1] - law.formation[1:-1]) * law.weights[1:-1, None]
        phi_n = to_angular_modes(phi, axis=1)
        theta = ExpSum(amps, rates)
        tau = np.arange(K + 1) / K
        vt = np.zeros((K, d.grid.N), dtype=complex)
        vt[:, n_idx] = theta(tau[:K])
        # h(tau_k) involves vartheta on [0, tau_k] only: the nodes compared below (k <= K - 2)
        # do not see the last cell, where the controller's vartheta(1) = Phi differs from theta(1)
        out = ctrl.evaluate_field("u", pos, vt, 0.6)
        series = law.series
        mu = float(law.mu[n_idx])
        S = law.projector
        exact_theta = ExpSum(np.concatenate([amps, [0]]), np.concatenate([rates, [0]]))
        h_exact = forward_transport(series, mu, 0.6, S @ phi_n[:, n_idx], exact_theta)(tau[:-1])
        errs.append(np.max(np.abs(out.h[:-2, n_idx] - h_exact[:-1])) / np.max(np.abs(h_exact)))
    rate = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(rate > 1.7), (errs, rate)


def test_continuum_singular_weight_against_richardson():
    """The continuum law's last-cell weight (explicit terms + closed-form tail) against explicit
    partial sums with 10k/20k/40k terms, Richardson-extrapolated in 1/I."""
    d = load("lam14-delay1")
    ctrl = Controller(d, "continuum")
    law = ctrl.laws["u"]
    import casadi as ca

    dh = ca.MX.sym("dh")
    arrays = kernel_arrays(law, dh)
    fn = ca.Function("w", [dh], [arrays["A"].re, arrays["B"].re])
    dhat = 0.8
    A, B = (np.asarray(x) for x in fn(dhat))
    K = ctrl.K
    delta = 1.0 / K
    c = complex(d.u.lam_prime).real
    from toolkit.kernels.continuum import kappa_closed_form

    def partial(I, n):
        i = np.arange(1, I + 1)
        w = i * np.pi
        ci = 2 * w * np.where(i % 2 == 1, 1, -1) * kappa_closed_form(c, i).real
        z = dhat * delta * (c - w * w - float(law.mu[n]))
        psi0 = (np.expm1(z) - z) / z**2
        psi1 = (np.exp(z) * (z - 1) + 1) / z**2
        return np.sum(ci * delta * psi0), np.sum(ci * delta * psi1)

    for n in (0, 3):
        s1, s2, s4 = (np.array(partial(I, n)) for I in (10_000, 20_000, 40_000))
        r1, r2 = 2 * s2 - s1, 2 * s4 - s2  # remove the 1/I term
        ref = (4 * r2 - r1) / 3  # and the 1/I^2 term
        assert abs(A[n, 0] - ref[0]) <= 1e-9 * abs(ref[0])
        assert abs(B[n, 0] - ref[1]) <= 1e-9 * abs(ref[1])


def test_projection_at_both_bounds():
    import casadi as ca

    from toolkit.control.update import projection

    lo, hi = 0.1, 4.0
    f = ca.Function("p", [d := ca.SX.sym("d"), t := ca.SX.sym("t")], [projection(d, t, lo, hi)])
    assert float(f(lo, -1.0)) == 0.0 and float(f(lo, 1.0)) == 1.0
    assert float(f(hi, 1.0)) == 0.0 and float(f(hi, -1.0)) == -1.0
    assert float(f(2.0, -3.0)) == -3.0 and float(f(2.0, 3.0)) == 3.0


def test_overflow_is_reported_not_nan():
    d = load("lam10-delay2")
    ctrl = Controller(d, "network")
    pos, vt = _consistent_data(ctrl, "u")
    big = np.full_like(pos, 1e300) + pos
    with pytest.raises(NumericalOverflow):
        ctrl.evaluate_field("u", big, vt * 1e300, 2.0)


def test_paper_design_outputs_are_finite():
    d = load("paper")
    ctrl = Controller(d, "network")
    pos, vt = _consistent_data(ctrl, "u")
    out = ctrl.evaluate_field("u", pos, vt, d.delay.upper)
    assert np.all(np.isfinite(out.Phi)) and np.max(np.abs(out.Phi)) > 1e10  # kernels ~ exp(80)


@pytest.mark.parametrize("name", ["lam10-delay2", "complex-spiral"])
def test_tau_is_the_parseval_sum(name):
    """tau = -4 pi sum over all N modes of int (1+s) Re(conj h_n P1_n), with the integral done
    independently (composite Gauss-Legendre on the piecewise-linear h, P1); for the real field the
    controller computes only n = 0..N/2 and counts the partners through their multiplicity."""
    d = load(name)
    ctrl = Controller(d, "network")
    K = ctrl.K
    x, w = np.polynomial.legendre.leggauss(4)
    for field in ("u", "z"):
        pos, vt = _consistent_data(ctrl, field, seed=11)
        out = ctrl.evaluate_field(field, pos, vt, 0.5 * (d.delay.lower + d.delay.upper))
        h, p1 = out.h, out.P1
        total = 0.0
        for k in range(K):
            t = (x + 1) / 2  # position inside cell k
            s = (k + t) / K
            hk = np.outer(1 - t, h[k]) + np.outer(t, h[k + 1])
            pk = np.outer(1 - t, p1[k]) + np.outer(t, p1[k + 1])
            total += np.sum((w / 2 / K * (1 + s))[:, None] * np.real(np.conj(hk) * pk))
        assert out.tau == pytest.approx(-4 * np.pi * total, rel=1e-10, abs=1e-14)
        if field == "z":  # the full spectrum handed back is conjugate-symmetric
            from toolkit.model.network import angular_modes

            n = angular_modes(d.grid.N)
            mirror = [int(np.flatnonzero(n == -m)[0]) if -m in n else j for j, m in enumerate(n)]
            assert np.allclose(h[:, mirror], np.conj(h), atol=1e-12 * np.max(np.abs(h)))


@pytest.mark.parametrize("name", ["paper", "complex-spiral"])
@pytest.mark.parametrize("kernels", ["network", "continuum"])
def test_fixed_gain_law_equals_the_law_at_that_estimate(name, kernels):
    """The law with its kernels computed once (known delay) = the law recomputing them, at two
    estimates; an estimate outside [D_lo, D_hi] is refused."""
    from toolkit import codegen

    design = load(name)
    ctrl = Controller(design, kernels)
    args = [np.asarray(a) for a in codegen.example_inputs(design, kernels, "law")]
    dl = design.delay
    for dh in (dl.initial_estimate, 0.3 * dl.lower + 0.7 * dl.upper):
        args[-1] = np.array([dh, dh])
        ref = [np.asarray(v) for v in ctrl.function("law")(*args)]
        got = [np.asarray(v) for v in ctrl.function("law_fixed", dhat=dh)(*args[:-1])]
        for a, b in zip(ref, got):
            assert np.max(np.abs(a - b)) <= 1e-12 * max(np.max(np.abs(a)), 1e-300)
    with pytest.raises(ValueError, match="delay.lower"):
        ctrl.function("law_fixed", dhat=dl.upper * 1.01)


@pytest.mark.parametrize("name", ["paper", "complex-spiral"])
@pytest.mark.parametrize("kernels", ["network", "continuum"])
def test_gain_function_equals_the_numpy_gains(name, kernels):
    """controller_gains (CasADi, kernel_arrays) = FieldLaw.fixed_gains on kernel_arrays_numpy
    (numpy, an independent evaluation of the same arrays) at three estimates, relative to each
    gain's largest entry; the law from those gains = the law with them fixed (1e-13)."""
    from toolkit import codegen

    design = load(name)
    ctrl = Controller(design, kernels)
    dl = design.delay
    args = [np.asarray(a) for a in codegen.example_inputs(design, kernels, "law")]
    for dh in (dl.lower, dl.initial_estimate, 0.6 * dl.lower + 0.4 * dl.upper):
        got = dict(zip(ctrl.gain_names(ctrl.gain_layout), ctrl.function("gains").call([ca.DM([dh, dh])])))
        for field, law in ctrl.laws.items():
            ref = fixed_gains(law, kernel_arrays_numpy(law, dh), dh)
            for key, value in ref.items():
                value = np.asarray(value).reshape(-1, order="F")
                re = np.asarray(got[f"{key}_{field}_re"]).reshape(-1, order="F")
                im = got.get(f"{key}_{field}_im")
                c = re + 1j * (0.0 if im is None else np.asarray(im).reshape(-1, order="F"))
                if im is None:  # a part absent from the layout is zero for every Dh
                    assert np.max(np.abs(value.imag)) <= 1e-14 * np.max(np.abs(value))
                assert np.max(np.abs(c - value)) <= 1e-13 * np.max(np.abs(value)), (field, key, dh)
        gains = [ca.DM(g) for g in ctrl.function("gains").call([ca.DM([dh, dh])])]
        a = ctrl.function("law_gains")(*args[:-1], *gains)
        b = ctrl.function("law_fixed", dhat=dh)(*args[:-1])
        for x, y in zip(a, b):  # the fixed law's constants fold into its code: rounding apart
            x, y = np.asarray(x), np.asarray(y)
            assert np.max(np.abs(x - y)) <= 1e-13 * np.max(np.abs(y))


@pytest.mark.parametrize("name", ["paper", "complex-spiral"])
@pytest.mark.parametrize("kernels", ["network", "continuum"])
def test_law_through_gains_equals_the_direct_implicit_law(name, kernels):
    """The controller's law (gains G1w, cg, W, then the ring and history sums) = FieldLaw.control_law,
    which solves the implicit law (equ-controller) per mode from A, B, F, G1 and phi directly:
    the same map evaluated in two orders, within 1e-12 of each output's largest entry."""
    from toolkit.numerics.cx import Cx

    design = load(name)
    ctrl = Controller(design, kernels)
    M, N, K = design.grid.M, design.grid.N, ctrl.K
    pos = {"u": Cx(ca.MX.sym("x", M, N), ca.MX.sym("y", M, N)), "z": Cx(ca.MX.sym("z", M, N))}
    th = {f: Cx(ca.MX.sym(f"t{f}r", K, N), ca.MX.sym(f"t{f}i", K, N)) for f in ("u", "z")}
    dh = ca.MX.sym("dh", 2)
    outs = []
    for i, (field, law) in enumerate(ctrl.laws.items()):
        Phi = control_law(law, kernel_arrays(law, dh[i]), dh[i], law.phi(pos[field]), used_columns(law, th[field]))
        outs += law.full_spectrum(Phi).parts()
    ins = [pos["u"].re, pos["u"].im, pos["z"].re, th["u"].re, th["u"].im, th["z"].re, th["z"].im, dh]
    direct = ca.Function("direct", ins, outs)
    rng = np.random.default_rng(17)
    for _ in range(20):
        args = random_inputs(design, ctrl, rng, 0.3, rng.uniform(-2, 2), tuple(rng.uniform(0, 1, 2)), 0.5, law=True)
        ref = [np.asarray(v) for v in direct(*args)]
        got = [np.asarray(v) for v in ctrl.function("law")(*args)][3:]
        for a, b in zip(ref, got):
            assert np.max(np.abs(a - b)) <= 1e-12 * max(np.max(np.abs(a)), 1e-300)


def _fixed_law_exact(law, gains: dict, pos: np.ndarray, theta: np.ndarray):
    """Phi_n (n = 0..Nm-1) of the fixed-kernel law in 80-bit arithmetic from the float64 gains,
    and S_n, the same sums over the magnitudes of their terms (what rounding is relative to)."""
    L, CL = np.longdouble, np.clongdouble
    N, Nm = law.N, law.Nm
    d = pos.astype(CL) - law.formation.astype(CL)
    g = gains["G1w"].astype(CL) @ d
    g_abs = np.abs(gains["G1w"]).astype(L) @ np.abs(d)
    n, j = np.arange(Nm, dtype=L)[:, None], np.arange(N, dtype=L)[None, :]
    theta0 = -np.pi  # network.theta_grid: theta_j = -pi + 2 pi j / N
    kern = np.exp(-1j * n * (L(theta0) + 2 * L(np.pi) * j / N)).astype(CL) / N
    cg = gains["cg"].astype(CL)
    W = gains["W"].astype(CL)
    th = theta[:, :Nm].astype(CL)
    exact = cg * (kern @ g) + (W * th).sum(axis=0)
    scale = np.abs(cg) * g_abs.sum() / N + (np.abs(W) * np.abs(th)).sum(axis=0)
    return exact, scale


@pytest.mark.parametrize("kernels", ["network", "continuum"])
def test_fixed_and_recomputed_law_differ_by_rounding_only(kernels):
    """On the paper's design the position and history parts of Phi can cancel in up to five
    digits (a real or imaginary part of Phi far below the terms it is summed from), so the
    fixed-kernel law and the law recomputing its kernels can differ by more than 1e-12 of that
    part.  Both must be within 200 eps of the magnitude of the terms (S_n) from an 80-bit
    evaluation of the same map: the difference is the conditioning, not an error."""

    design = load("paper")
    ctrl = Controller(design, kernels)
    dl = design.delay
    dh = dl.initial_estimate
    fr = (dh - dl.lower) / (dl.upper - dl.lower)
    kf = kernel_arrays_function(ctrl.laws)
    out = {k: np.asarray(v) for k, v in zip(kf.name_out(), kf(np.array([dh, dh])))}
    fixed, law_fn = ctrl.function("law_fixed", dhat=dh), ctrl.function("law")
    rng = np.random.default_rng(11)
    eps = np.finfo(float).eps
    for _ in range(50):
        args = random_inputs(design, ctrl, rng, rng.uniform(0, 0.5), rng.uniform(-3, 3), (fr, fr), 0.5, law=True)
        got = {"fixed": [np.asarray(v) for v in fixed(*args[:-1])], "law": [np.asarray(v) for v in law_fn(*args)]}
        for name, pos, th, (re, im) in (
            ("u", args[0] + 1j * args[1], args[3] + 1j * args[4], (3, 4)),
            ("z", args[2] + 0j, args[5] + 1j * args[6], (5, 6)),
        ):
            law = ctrl.laws[name]
            arrays = {k: out[f"{k}_{name}_re"] + 1j * out[f"{k}_{name}_im"] for k in ("A", "B", "G1")}
            arrays["F"] = out[f"F_{name}"]
            exact, scale = _fixed_law_exact(law, fixed_gains(law, arrays, dh), pos, th)
            for which, res in got.items():
                phi = (res[re] + 1j * res[im]).ravel()[: law.Nm]
                err = np.abs(phi.astype(np.clongdouble) - exact)
                assert np.all(err <= 200 * eps * scale), (which, name, float(np.max(err / scale)))


def test_a_very_stable_field_whose_ring_gains_flush_to_zero():
    """u.lam = -229: exp(D_lo sigma_l s) is below the tolerance past s = 0 for every sine mode, so
    the ring gains G1w flush to structural zeros, a constant MX (the fuzzer found the step failing
    to build: reductions.support cast it with DM()).  The law still builds, h(1) = 0 on
    consistent data, and at the formation with no actuator history the command is zero."""
    from test_simulate import small

    from toolkit.control.law import gains

    d = small(lam=-229)
    ctrl = Controller(d, "network")
    law = ctrl.laws["u"]
    g1w = gains(law, kernel_arrays(law, d.delay.lower), d.delay.lower)["G1w"]
    assert g1w.re.is_constant() and not np.any(np.asarray(ca.evalf(g1w.re)))
    pos, vt = _consistent_data(ctrl, "u")
    out = ctrl.evaluate_field("u", pos, vt, d.delay.true)
    assert np.max(np.abs(out.h[-1])) <= 1e-10 * np.max(np.abs(out.h))
    step = ctrl.function("step")
    N, K = d.grid.N, ctrl.K
    fu, fz = ctrl.laws["u"].formation, ctrl.laws["z"].formation
    res = step(fu.real, fu.imag, fz.real, *[np.zeros((K, N))] * 4, np.full(2, d.delay.true), d.simulation.sample_time)
    assert all(np.all(np.isfinite(np.asarray(r))) for r in res)
    assert np.max(np.abs(np.asarray(res[0]))) <= 1e-12 and np.max(np.abs(np.asarray(res[2]))) <= 1e-12
