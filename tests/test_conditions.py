"""Gain conditions of Section 5: coefficients, admissibility, the paper's bounds, the chain to M1.

The sympy transcription below is typed from the paper's (equ-P11-adp), independently of
toolkit.conditions.coefficient_parts, and every expected value is derived from it here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.exceptions import ConditionError
from toolkit.proof.conditions import COEFFICIENTS, SIGMA_PAPER, ConditionSet, coefficient_function, log_area
from toolkit.proof.lyapunov import (
    ChainInputs,
    alphas,
    best_eps1,
    deltas_at,
    eps1_bounds,
    gain_constants,
    kappa1_paper_formula,
    paper_constants,
)
from toolkit.proof.paper import assess_paper_bounds, paper_b1_bound, paper_b2_bound

S = sp.symbols("sigma1:15", positive=True)
B1, B2, D = sp.symbols("b1 b2 D", positive=True)


def _paper_coefficients():
    """The 17 coefficients of (equ-P11-adp), read off the paper, in its order (key -> expression)."""
    s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11, s12, s13, s14 = S
    return {
        "m": B1 * (sp.Rational(3, 8) - 1 / s2 - 1 / s3),
        "m_th": 2 * B1,
        "m_s": B1 / 2,
        "lap_m": B1 * (2 - 1 / s1 - 1 / s4 - 1 / s5),
        "m_t": B1 * (sp.Rational(3, 8) - 1 / s6 - 1 / s7),
        "m_ts": B1 / 2,
        "m_tth": 2 * B1,
        "lap_m_t": B1 * (2 - s1 - s8 - s9),
        "h": sp.Integer(1),
        "h0": 1 - B2 * s10,
        "h0_s": 1 - B2 / s10 - 3 * B2 * s13 / D - B1 * (s3 + s5) / D**2,
        "h0_th": 1 - B2 / s11,
        "h0_ss": 1 - 7 * B2 / (D**3 * s13) - 7 * B1 / (3 * D**4) * (s7 + 1 / s9),
        "h0_thth": 1 - B1 * (s2 + s4) / 3 - B2 / s12,
        "h0_ssth": 1 - 7 * B2 / (D**3 * s14),
        "h0_sth": 2 - B2 * s11 - 3 * B2 * s14 / D,
        "h0_sthth": 1 - s12 * B2 - B1 / D**2 * (s6 + 1 / s8),
    }


PAPER_SUBS = dict(zip(S, [1, 8, 8, 3, 3, 8, 8, sp.Rational(1, 3), sp.Rational(1, 3), 1, 1, 1, 1, 1]))
SYMPY = _paper_coefficients()


def _direct_admissible(sigma, b1, b2, d_lo, d_hi, n=2001) -> bool:
    """Every coefficient positive on a dense uniform delay grid, evaluated point by point in CasADi."""
    f = coefficient_function().map(n)
    Ds = np.linspace(d_lo, d_hi, n)
    pos, neg = (np.asarray(v) for v in f(np.tile(np.reshape(sigma, (14, 1)), (1, n)), b1, b2, Ds[None, :]))
    return bool(np.all(pos - neg > 0))


def test_keys_follow_the_paper():
    assert [c.key for c in COEFFICIENTS] == list(SYMPY)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-2.5, 2.5), min_size=14, max_size=14),
    st.floats(-8, 0),
    st.floats(-8, 0),
    st.floats(-2, 1),
)
def test_casadi_coefficients_equal_the_sympy_transcription(log_sigma, lb1, lb2, lD):
    sigma, b1, b2, d = np.exp(log_sigma), math.exp(lb1), math.exp(lb2), math.exp(lD)
    pos, neg = (np.asarray(v).ravel() for v in coefficient_function()(sigma, b1, b2, d))
    subs = {**dict(zip(S, sigma)), B1: b1, B2: b2, D: d}
    expected = np.array([float(e.subs(subs)) for e in SYMPY.values()])
    np.testing.assert_allclose(pos - neg, expected, rtol=1e-12, atol=1e-12 * np.max(np.abs(pos)))


def test_monotonicity_matches_the_symbolic_derivative():
    """sympy: d coef / dD is a sum of positive terms (or zero) for positive symbols; no assumption."""
    cs = ConditionSet(SIGMA_PAPER, 0.1, 4.0)
    for key, verdict in zip(SYMPY, cs.monotonicity):
        d = sp.expand(sp.diff(SYMPY[key].subs(PAPER_SUBS), D))
        if d == 0:
            assert verdict == "constant", key
        else:
            assert all(t.is_positive for t in sp.Add.make_args(d)), key
            assert verdict == "increasing", key
    assert all(w == 0.1 for w in cs.worst_delays)


def _roots(var, fixed):
    """For each coefficient (paper's sigmas) that involves var: the var that zeroes it, as f(b1 or b2, D)."""
    out = []
    for e in SYMPY.values():
        e = sp.expand(e.subs(PAPER_SUBS).subs(fixed))
        if e.has(var) and e.subs(var, 0) != 0:
            (root,) = sp.solve(sp.Eq(e, 0), var)
            out.append(sp.lambdify((B1, B2, D), root, "math"))
    return out


B2_ROOTS = _roots(B2, {})  # b2 that zeroes a coefficient, given b1 and D
B1_ROOTS = _roots(B1, {B2: 0})  # b1 that zeroes a coefficient at b2 -> 0+


def _sympy_b2_bound(b1, d_lo):
    """min over coefficients of the b2 that zeroes it, at D = D_lo (worst case by the test above)."""
    return min(f(b1, 0.0, d_lo) for f in B2_ROOTS)


@settings(max_examples=25, deadline=None)
@given(st.floats(0.02, 3.0), st.floats(1.05, 20.0), st.floats(0.01, 0.99))
def test_exact_bounds_equal_the_sympy_derivation(d_lo, stretch, frac):
    cs = ConditionSet(SIGMA_PAPER, d_lo, d_lo * stretch)
    b1_sym = min(f(0.0, 0.0, d_lo) for f in B1_ROOTS)
    assert cs.b1_bound() == pytest.approx(b1_sym, rel=1e-12)
    b1 = frac * b1_sym
    assert float(cs.b2_bound(np.array(b1))) == pytest.approx(_sympy_b2_bound(b1, d_lo), rel=1e-10)


def test_coupled_b2_bound_is_the_one_the_spec_states():
    """SPEC section 7: the ||d_s^2 h(0)|| coefficient gives b2 < (3 D_lo^4 - 77 b1)/(21 D_lo)."""
    (root,) = sp.solve(sp.Eq(SYMPY["h0_ss"].subs(PAPER_SUBS), 0), B2)
    assert sp.simplify(root - (3 * D**4 - 77 * B1) / (21 * D)) == 0


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1.5, 2.5), min_size=14, max_size=14),
    st.floats(0.05, 2.0),
    st.floats(1.1, 10.0),
    st.floats(0.3, 3.0),
    st.floats(0.3, 3.0),
)
def test_admissibility_agrees_with_direct_evaluation(log_sigma, d_lo, stretch, f1, f2):
    sigma = np.exp(log_sigma)
    cs = ConditionSet(sigma, d_lo, d_lo * stretch)
    b1 = f1 * max(cs.b1_bound(), 1e-6)
    b2 = f2 * max(float(cs.b2_bound(np.array(min(b1, cs.b1_bound() * 0.999)))), 1e-6)
    if min(abs(f1 - 1), abs(f2 - 1)) < 1e-6:
        return
    assert bool(cs.admissible(b1, b2)) == _direct_admissible(sigma, b1, b2, d_lo, d_lo * stretch)


def test_admissible_set_is_downward_closed_and_open():
    cs = ConditionSet(SIGMA_PAPER, 0.1, 4.0)
    b1 = 0.5 * cs.b1_bound()
    top = float(cs.b2_bound(np.array(b1)))
    assert cs.admissible(b1, top * (1 - 1e-9)) and not cs.admissible(b1, top * (1 + 1e-9))
    assert not cs.admissible(b1, top)  # strict inequalities
    assert np.all(cs.admissible(b1 * np.geomspace(1e-6, 1, 50), top * np.geomspace(1e-6, 1 - 1e-9, 50)))


@settings(max_examples=30, deadline=None)
@given(st.floats(0.01, 3.0), st.floats(1.01, 100.0))
def test_paper_bounds_are_sound(d_lo, stretch):
    a = assess_paper_bounds(d_lo, d_lo * stretch, samples=512)
    assert a.sound and a.violations == 0
    assert a.b2_conservatism >= 1 - 1e-12 and a.area_ratio >= 1 - 1e-9


def test_b2_conservatism_of_the_paper_design():
    """Exact (sympy, at the paper's b1) over the paper's printed b2 bound; SPEC: hundreds."""
    a = assess_paper_bounds(0.1, 4.0)
    b1 = 0.5 * float(paper_b1_bound(0.1, 4.0))
    expected = _sympy_b2_bound(b1, 0.1) / float(paper_b2_bound(b1, 0.1, 4.0))
    assert a.b2_conservatism == pytest.approx(expected, rel=1e-10)
    assert a.b2_conservatism > 100


def test_area_ratio_by_monte_carlo():
    """Independent estimate: uniform points in the log box, admissible by the sympy conditions."""
    d_lo, d_hi = 0.1, 4.0
    a = assess_paper_bounds(d_lo, d_hi)
    cond = [sp.lambdify((B1, B2), e.subs(PAPER_SUBS).subs(D, d_lo), "numpy") for e in SYMPY.values()]
    hi1, hi2 = a.b1_exact, _sympy_b2_bound(0.0, d_lo)
    k = a.area_box_decades * math.log(10)
    rng = np.random.default_rng(7)
    x = rng.uniform(math.log(hi1) - k, math.log(hi1), 400_000)
    y = rng.uniform(math.log(hi2) - k, math.log(hi2), 400_000)
    b1, b2 = np.exp(x), np.exp(y)
    exact = np.all([np.broadcast_to(c(b1, b2), b1.shape) > 0 for c in cond], axis=0)
    paper = (b1 < float(paper_b1_bound(d_lo, d_hi))) & (b2 < np.asarray(paper_b2_bound(b1, d_lo, d_hi)))
    ratio = exact.sum() / paper.sum()
    err = 4 * ratio * math.sqrt(1 / exact.sum() + 1 / paper.sum())
    assert abs(a.area_ratio - ratio) < err


def test_log_area_of_a_rectangle_and_a_triangle():
    assert log_area(lambda b: np.full(b.shape, math.e**2), 1.0, math.e**3, 1.0) == pytest.approx(
        6.0, rel=1e-12
    )
    # b2 < 1/b1 over b1 in [1, e^4], b2 >= e^-4: height 4 - x, area 8
    assert log_area(lambda b: 1 / b, 1.0, math.e**4, math.e**-4) == pytest.approx(8.0, rel=1e-6)


# ---------------------------------------------------------------------- the chain


def _inputs(rho=0.05, d=(0.5, 1.5)):
    """Moderate synthetic constants (L1 = 30, R1 = 3, R2 = 40): every product fits a double."""
    return ChainInputs(rho, d[0], d[1], math.log(30.0), math.log(3.0), math.log(40.0))


def _linear_terms(b1, b2, e, k1, z, inp):
    """mu1's corrected terms in plain arithmetic, transcribed from docs/conditions.md."""
    rho, L1, Db = inp.rho, math.exp(inp.log_L1), inp.d_hi
    a1, a2, a3, a4 = alphas(b1, b2, inp.d_lo, Db)
    A, B = max(8 * rho + 1, 12 * rho), max(8, 11 * rho)
    c5 = max(a2 + 13 * a4, 2 * a2 + 12 * a4)
    return (
        e * (k1 * rho - A * L1 * e) / (2 * rho * L1 * (A + 2 * a1 * rho * e)),
        math.sqrt(k1) / (4 * rho * math.sqrt(a2 * L1)),
        math.sqrt(a1) * z / (math.sqrt(c5) * L1),
        rho * c5 * z**2 / (14 * a4 * L1**2),
        z * (A * z - B * Db * L1 * e) / (e * (8 * rho**2 * a2 * z**2 + (a3 + 12 * a4) * L1**2)),
    )


@pytest.mark.parametrize("rho", [0.05, 0.3, 0.9, 1e-6])
def test_chain_terms_equal_the_formulas(rho):
    inp = _inputs(rho=rho)
    cs = ConditionSet(SIGMA_PAPER, inp.d_lo, inp.d_hi)
    b1 = 0.4 * cs.b1_bound()
    b2 = 0.6 * float(cs.b2_bound(np.array(b1)))
    e = best_eps1(cs, inp, b1, b2)
    g = gain_constants(cs, inp, b1, b2, e)
    np.testing.assert_allclose(g.mu1_terms, _linear_terms(b1, b2, e, g.kappa1, g.zeta1, inp), rtol=1e-10)
    cup = max(max(b1, 2 * inp.d_hi, b2 * inp.d_hi) * 40.0, 1 / (2 * rho))
    assert g.c_up == pytest.approx(cup, rel=1e-12) and g.M1 == pytest.approx(g.mu1 / cup, rel=1e-12)
    assert g.M1_paper_formula == pytest.approx(
        g.mu1_printed * max(3.0, 1) / min(b1, inp.d_lo, b2 * inp.d_lo, 1 / (2 * rho)), rel=1e-12
    )


def _dot_v_rhs(V2, Dt, g, inp):
    """Right side of (equ-6-dot_V) with the corrected coefficients (max(8 + 1/rho, 12), ...)."""
    rho, L1, Db = inp.rho, math.exp(inp.log_L1), inp.d_hi
    a1, a2, a3, a4 = g.alpha
    return (
        -g.kappa1 * V2
        + abs(Dt) * max(8 + 1 / rho, 12) * L1 * V2
        + max(8, 11 * rho) * Db * L1**2 * V2**2
        + Dt**2 * a1 * L1 * V2
        + Dt**2 * max(a2 + 13 * a4, 2 * a2 + 12 * a4) * L1**3 * V2**3
        + Dt**4 * a2 * L1 * V2
        + (a3 + 12 * a4) * L1**3 * V2**3
        + 28 * a4 * L1**5 * V2**5
    )


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(1e-6, 1.0), st.floats(0.0, 1.0), st.sampled_from([0.05, 0.5]))
def test_corrected_mu1_makes_dot_v1_nonpositive(v1_frac, v2_frac, dt_frac, rho):
    """For V1 <= mu1, every (V2, Dtilde) that V1 allows (zeta1 V2 + Dtilde^2/(2 rho) <= V1) gives
    a non-positive right side of (equ-6-dot_V): the conclusion of the chain, checked directly."""
    inp = _inputs(rho=rho)
    cs = ConditionSet(SIGMA_PAPER, inp.d_lo, inp.d_hi)
    b1 = 0.5 * cs.b1_bound()
    b2 = 0.5 * float(cs.b2_bound(np.array(b1)))
    g = gain_constants(cs, inp, b1, b2, best_eps1(cs, inp, b1, b2))
    V1 = v1_frac * g.mu1
    V2 = v2_frac * V1 / g.zeta1
    Dt = dt_frac * math.sqrt(2 * rho * max(V1 - g.zeta1 * V2, 0.0))
    assert _dot_v_rhs(V2, Dt, g, inp) <= 1e-12 * g.kappa1 * V2


@pytest.mark.parametrize("rho", [0.05, 1e-6])
def test_deltas_vanish_at_their_own_term(rho):
    inp = _inputs(rho=rho)
    cs = ConditionSet(SIGMA_PAPER, inp.d_lo, inp.d_hi)
    b1, b2 = 0.3 * cs.b1_bound(), 0.3 * float(cs.b2_bound(np.array(0.3 * cs.b1_bound())))
    e = best_eps1(cs, inp, b1, b2)
    g = gain_constants(cs, inp, b1, b2, e)
    pairing = {1: 0, 2: 1, 3: 3, 4: 4, 5: 2}  # t_k -> delta index
    for k, t in enumerate(g.mu1_terms, 1):
        assert abs(deltas_at(cs, inp, b1, b2, e, t)[pairing[k]]) < 1e-9
    assert min(g.deltas) > -1e-12 and abs(g.deltas[pairing[g.active_term]]) < 1e-9


def test_a_tiny_rho_stays_in_logarithms():
    """rho = 1e-300 (valid: 0 < rho < 1): rho^2 underflows, the chain's logarithms must not (the
    fuzzer found ValueError: math domain error from log(8 rho^2 alpha2))."""
    inp = _inputs(rho=1e-300)
    cs = ConditionSet(SIGMA_PAPER, inp.d_lo, inp.d_hi)
    b1 = 0.4 * cs.b1_bound()
    b2 = 0.6 * float(cs.b2_bound(np.array(b1)))
    e = best_eps1(cs, inp, b1, b2)
    g = gain_constants(cs, inp, b1, b2, e)
    assert g.valid and all(math.isfinite(v) for v in (g.log10_mu1, g.log10_c_up, g.log10_M1, g.log10_eps1))
    assert all(math.isfinite(d) for d in deltas_at(cs, inp, b1, b2, e, g.mu1))


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 14.0), st.floats(0.1, 0.9), st.floats(0.1, 0.9))
def test_mu1_scales_with_L1_as_the_formulas_say(log_s, f1, f2):
    """t2 ~ L1^-1/2, t3 ~ L1^-1, t4 ~ L1^-2 at fixed eps1; the best mu1 falls with L1, by at most s^2."""
    s = math.exp(log_s)
    inp = _inputs()
    big = ChainInputs(inp.rho, inp.d_lo, inp.d_hi, inp.log_L1 + log_s, inp.log_R1, inp.log_R2)
    cs = ConditionSet(SIGMA_PAPER, inp.d_lo, inp.d_hi)
    b1 = f1 * cs.b1_bound()
    b2 = f2 * float(cs.b2_bound(np.array(b1)))
    e = best_eps1(cs, inp, b1, b2)
    g, h = gain_constants(cs, inp, b1, b2, e), gain_constants(cs, big, b1, b2, e / s)
    np.testing.assert_allclose(np.array(h.mu1_terms[1:4]) * [s**0.5, s, s**2], g.mu1_terms[1:4], rtol=1e-10)
    assert h.mu1_terms[0] >= g.mu1_terms[0] / s**2 * (1 - 1e-12)
    assert h.mu1_terms[4] >= g.mu1_terms[4] / s * (1 - 1e-12)
    best = gain_constants(cs, big, b1, b2, best_eps1(cs, big, b1, b2)).mu1
    assert g.mu1 / s**2 * (1 - 1e-9) <= best <= g.mu1 * (1 + 1e-9)


def test_printed_eps1_bound_can_make_t5_negative():
    """SPEC: the printed second eps1 bound is 1/rho too loose."""
    inp = _inputs(rho=0.05, d=(0.1, 4.0))
    cs = ConditionSet(SIGMA_PAPER, 0.1, 4.0)
    b1 = 0.9 * cs.b1_bound()
    b2 = 0.01 * float(cs.b2_bound(np.array(b1)))  # small zeta1: the second eps1 bound binds
    eb = eps1_bounds(b1, b2, cs, inp)
    assert eb["printed"] - eb["corrected"] == pytest.approx(-math.log(0.05), rel=1e-9)
    g = gain_constants(cs, inp, b1, b2, 0.99 * math.exp(eb["printed"]))
    assert not g.valid and g.mu1_terms_printed[4] < 0 and g.M1_paper_formula < 0


def test_paper_choice_is_inside_the_paper_bounds():
    inp = _inputs(d=(0.1, 4.0))
    cs = ConditionSet(SIGMA_PAPER, 0.1, 4.0)
    pc = paper_constants(cs, inp)
    assert pc["b1"] < float(paper_b1_bound(0.1, 4.0)) and pc["b2"] < float(paper_b2_bound(pc["b1"], 0.1, 4.0))
    assert pc["corrected"].valid and pc["corrected"].M1 > 0


def test_bad_input_names_the_field():
    with pytest.raises(ConditionError, match="sigma_3"):
        ConditionSet((1, 1, -1) + SIGMA_PAPER[3:], 0.1, 4.0)
    with pytest.raises(ConditionError, match="sigma: need 14"):
        ConditionSet(SIGMA_PAPER[:5], 0.1, 4.0)
    with pytest.raises(ConditionError, match="delay"):
        ConditionSet(SIGMA_PAPER, 4.0, 0.1)
    with pytest.raises(ConditionError, match="rho"):
        ChainInputs(1.5, 0.1, 4.0, 1.0, 1.0, 1.0)
    with pytest.raises(ConditionError, match="L1"):
        ChainInputs(0.5, 0.1, 4.0, -1.0, 1.0, 1.0)
    cs = ConditionSet(SIGMA_PAPER, 0.1, 4.0)
    with pytest.raises(ConditionError, match="not admissible"):
        gain_constants(cs, _inputs(d=(0.1, 4.0)), 1.0, 1.0, 1e-9)


def test_alphas_are_the_printed_ones():
    """alpha1..alpha4 after (equ-V0-L1), typed here from the paper's LaTeX (Dbar = D_hi,
    Dunder = D_lo), at random arguments (no coefficient can hide behind a special value)."""
    rng = np.random.default_rng(4)
    for b1, b2, dl, dh in rng.uniform(0.05, 3.0, (6, 4)):
        printed = (
            11 * (13 * dh**2 + 7) * b1 / (3 * dl**4) + 2 * (10 * dh**2 + 7) * b2 / dl**3 + 24 * dh**2 + 40,
            77 * b1 / (3 * dl**2) + 14 * b2 / dl + 24 * dh**2,
            11 * (13 * dh**2 + 14) * b1 / (3 * dl**2) + 4 * (5 * dh**2 + 7) * b2 / dl + 64 * dh**2 + 24 * dh**4,
            77 * b1 / 3 + 14 * dh * b2 + 24 * dh**4,
        )
        assert alphas(b1, b2, dl, dh) == pytest.approx(printed, rel=1e-14)


def test_the_chain_on_branches_the_paper_design_does_not_reach():
    """With R2 = 1e-3, c_up = 1/(2 rho) (V1 <= c_up Psi1: the Dtilde^2/(2 rho) part dominates);
    the printed kappa1 formula's second branch; eps1 and b2 must be positive; log10 eps1."""
    cs = ConditionSet(SIGMA_PAPER, 0.5, 1.5)
    rho = 0.45
    inp = ChainInputs(rho, 0.5, 1.5, math.log(30.0), math.log(3.0), math.log(1e-3))
    b1 = 0.5 * cs.b1_bound()
    b2 = 0.5 * float(cs.b2_bound(np.array(b1)))
    eps = 0.5 * gain_constants(cs, inp, b1, b2, 1e-9).eps1_bound
    g = gain_constants(cs, inp, b1, b2, eps)
    assert max(b1, 2 * 1.5, b2 * 1.5) * 1e-3 < 1 / (2 * rho)
    assert g.c_up == pytest.approx(1 / (2 * rho), rel=1e-12) and g.M1 == pytest.approx(g.mu1 * 2 * rho, rel=1e-12)
    assert g.log10_eps1 == pytest.approx(math.log10(eps), rel=1e-12)
    for bad in (0.0, -eps, math.inf):
        with pytest.raises(ConditionError, match="eps1"):
            gain_constants(cs, inp, b1, b2, bad)
    with pytest.raises(ConditionError, match="not admissible"):
        gain_constants(cs, inp, b1, 0.0, eps)
    # kappa1 as printed after (equ-P12-adp): min{b1/8, 1 - 11 b1/D_lo^2 - b2 - 3 b2/D_lo}, both branches
    for b1_, b2_, dl in ((0.01, 0.001, 0.5), (0.01, 0.2, 0.5), (0.2, 0.01, 1.0)):
        printed = min(b1_ / 8, 1 - 11 * b1_ / dl**2 - b2_ - 3 * b2_ / dl)
        assert kappa1_paper_formula(b1_, b2_, dl) == pytest.approx(printed, rel=1e-14)
    assert kappa1_paper_formula(0.01, 0.2, 0.5) < 0.01 / 8  # the second branch is the one taken


def test_chain_inputs_accept_exactly_their_domain():
    """0 < rho < 1, 0 < D_lo < D_hi, finite logs, L1 >= 1: each boundary on the right side."""
    ok = ChainInputs(1e-9, 1e-9, 2e-9, 0.0, -5.0, 0.0)  # L1 = 1 and R1 < 1 are allowed
    assert ok.log_L1 == 0.0
    ChainInputs(1 - 1e-12, 0.1, 0.1 + 1e-12, 300.0, 300.0, 300.0)
    for bad, key in (
        ((0.0, 0.1, 4.0, 1.0, 1.0, 1.0), "rho"),
        ((1.0, 0.1, 4.0, 1.0, 1.0, 1.0), "rho"),
        ((0.5, 0.0, 4.0, 1.0, 1.0, 1.0), "delay"),
        ((0.5, 2.0, 2.0, 1.0, 1.0, 1.0), "delay"),
        ((0.5, 0.1, 4.0, -1e-12, 1.0, 1.0), "L1"),
        ((0.5, 0.1, 4.0, math.inf, 1.0, 1.0), "L1"),
        ((0.5, 0.1, 4.0, 1.0, math.nan, 1.0), "R1"),
        ((0.5, 0.1, 4.0, 1.0, 1.0, -math.inf), "R2"),
    ):
        with pytest.raises(ConditionError, match=key):
            ChainInputs(*bad)


def test_dot_v1_check_is_sharp_up_to_youngs_factor():
    """The check above can fail: at 5 mu1 some admissible (V2, Dtilde) makes (equ-6-dot_V) positive.
    (The chain gives away a factor 4 in t1 through |Dtilde| <= eps1/2 + Dtilde^2/(2 eps1).)"""
    inp = _inputs()
    cs = ConditionSet(SIGMA_PAPER, inp.d_lo, inp.d_hi)
    b1 = 0.5 * cs.b1_bound()
    b2 = 0.5 * float(cs.b2_bound(np.array(b1)))
    g = gain_constants(cs, inp, b1, b2, best_eps1(cs, inp, b1, b2))
    assert g.active_term == 1
    V1 = 5 * g.mu1
    V2 = 1e-6 * V1 / g.zeta1
    Dt = math.sqrt(2 * inp.rho * (V1 - g.zeta1 * V2))
    assert _dot_v_rhs(V2, Dt, g, inp) > 0


def test_paper_bounds_as_casadi_expressions():
    import casadi as ca

    b1 = ca.SX.sym("b1")
    f = ca.Function("b2p", [b1], [paper_b2_bound(b1, 0.1, 4.0)])
    x = np.linspace(0, float(paper_b1_bound(0.1, 4.0)), 7)
    np.testing.assert_allclose(np.asarray(f(x[None, :])).ravel(), paper_b2_bound(x, 0.1, 4.0), rtol=1e-14)


def test_non_monotone_fallback_agrees_with_the_monotone_answer():
    """If a coefficient were not monotone in D, the worst case is the delay-grid maximum of its
    negative part; for a monotone one that maximum is at D_lo, so both paths must agree."""
    cs = ConditionSet(SIGMA_PAPER, 0.1, 4.0)
    rng = np.random.default_rng(5)
    b1, b2 = cs.b1_bound() * rng.random(50), 1e-4 * rng.random(50)
    before = cs.values(b1, b2)
    cs.worst_index = [None] * len(cs.worst_index)
    np.testing.assert_allclose(cs.values(b1, b2), before, rtol=1e-13, atol=1e-16)
    assert float(cs.b2_bound(np.array(0.5 * cs.b1_bound()))) > 0
