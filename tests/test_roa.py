"""The optimiser of M1 against dense grids and the paper's choice; the sigmas; `formation gains`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import tomllib
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from support import ROOT

from toolkit.cli.common import jsonable
from toolkit.cli.gains import gains
from toolkit.model.loader import parse_design
from toolkit.proof.conditions import COEFFICIENTS, SIGMA_PAPER, ConditionSet, coefficient_function
from toolkit.proof.lyapunov import ChainInputs, best_eps1, gain_constants, paper_constants
from toolkit.proof.norms import proof_constants
from toolkit.proof.roa import grid_M1, optimise_M1
from toolkit.proof.sigmas import maximise_area, maximise_kappa1

PAPER = ROOT / "designs" / "paper.toml"


@pytest.fixture(scope="module")
def paper():
    design = parse_design(tomllib.loads(PAPER.read_text()))
    n = proof_constants(design)
    d = design.delay
    inp = ChainInputs(design.adaptation.rho, d.lower, d.upper, n.log_L1, n.log_R1, n.log_R2)
    return ConditionSet(SIGMA_PAPER, d.lower, d.upper), inp


@pytest.fixture(scope="module")
def paper_optimum(paper):
    return optimise_M1(*paper)


def test_optimum_equals_the_best_of_a_dense_grid(paper, paper_optimum):
    """>= 1e5 log-spaced points in relative coordinates (boundaries are grid nodes), 1e-6 relative."""
    cs, inp = paper
    u = np.geomspace(1e-3, 1.0, 9)
    g = grid_M1(cs, inp, u, np.geomspace(1e-4, 1.0, 20000), u)
    assert g["points"] >= 100_000
    rel = math.expm1(g["log_M1"] - paper_optimum.log_M1)
    assert -1e-6 <= rel <= 1e-9  # the grid never beats the optimiser, and it comes within 1e-6


def test_optimum_is_never_below_the_papers_choice(paper, paper_optimum):
    cs, inp = paper
    choice = paper_constants(cs, inp)["corrected"]
    assert paper_optimum.constants.M1 >= choice.M1
    assert paper_optimum.log_M1 == pytest.approx(paper_optimum.log_M1_solver, abs=1e-8)


def test_optimum_is_feasible_with_the_margin(paper, paper_optimum):
    cs, _ = paper
    o = paper_optimum
    assert cs.admissible(o.b1, o.b2, margin=1e-3 * (1 - 1e-9))
    assert o.eps1 <= (1 - 1e-3) * o.constants.eps1_bound * (1 + 1e-9)
    assert o.constants.valid and min(o.constants.deltas) > -1e-12


def test_multipliers_are_consistent(paper_optimum):
    """KKT: the objective t - u has unit weights, so the mu1 and c_up epigraph multipliers sum to 1."""
    m = paper_optimum.multipliers
    assert sum(v for k, v in m.items() if k.startswith("mu1:")) == pytest.approx(1.0, abs=1e-6)
    assert sum(v for k, v in m.items() if k.startswith("c_up:")) == pytest.approx(1.0, abs=1e-6)
    assert all(v >= -1e-8 for v in m.values())
    for k in paper_optimum.active_terms:
        assert m[f"mu1:t{k}"] > 1e-3


@settings(max_examples=12, deadline=None)
@given(
    st.floats(0.02, 0.9),
    st.floats(0.05, 1.0),
    st.floats(1.2, 20.0),
    st.floats(0.0, 200.0),
    st.floats(0.0, 5.0),
    st.floats(0.0, 200.0),
)
def test_optimiser_beats_grid_and_paper_on_random_inputs(rho, d_lo, stretch, lL1, lR1, lR2):
    inp = ChainInputs(rho, d_lo, d_lo * stretch, lL1, lR1, lR2)
    cs = ConditionSet(SIGMA_PAPER, d_lo, d_lo * stretch)
    o = optimise_M1(cs, inp)
    u = np.geomspace(1e-3, 1.0, 12)
    g = grid_M1(cs, inp, u, np.geomspace(1e-4, 1.0, 400), u)
    assert o.log_M1 >= g["log_M1"] - 1e-9 * abs(g["log_M1"])
    assert o.constants.M1 >= paper_constants(cs, inp)["corrected"].M1 * (1 - 1e-9)


def test_best_eps1_is_the_grid_optimum_in_eps1(paper):
    cs, inp = paper
    b1 = 0.7 * cs.b1_bound()
    b2 = 0.3 * float(cs.b2_bound(np.array(b1)))
    e = best_eps1(cs, inp, b1, b2)
    bound = gain_constants(cs, inp, b1, b2, e).eps1_bound * (1 - 1e-3)
    mus = [gain_constants(cs, inp, b1, b2, x).mu1 for x in bound * np.geomspace(1e-3, 1, 400)]
    assert gain_constants(cs, inp, b1, b2, e).mu1 >= max(mus) * (1 - 1e-9)


def _direct_kappa1(sigma, b1, b2, d_lo, d_hi, n=801):
    f = coefficient_function().map(n)
    pos, neg = (
        np.asarray(v)
        for v in f(np.tile(np.reshape(sigma, (14, 1)), (1, n)), b1, b2, np.linspace(d_lo, d_hi, n)[None, :])
    )
    c = pos - neg
    assert np.all(c > 0)
    return float(np.min(c[[k.in_v2 for k in COEFFICIENTS]]))


def test_sigma_optimisation_improves_kappa1_and_area():
    k = maximise_kappa1(0.1, 4.0)
    assert k.value == pytest.approx(_direct_kappa1(k.sigmas, k.b1, k.b2, 0.1, 4.0), rel=1e-9)
    paper = maximise_kappa1(0.1, 4.0, free_sigma=False)
    assert paper.sigmas == pytest.approx(SIGMA_PAPER)
    assert k.value >= paper.value and k.paper_value == pytest.approx(paper.value)
    cs = ConditionSet(SIGMA_PAPER, 0.1, 4.0)
    assert paper.value == pytest.approx(cs.b1_bound(1e-3) / 8, rel=1e-6)  # kappa1 = b1/8 at b2 -> 0
    a = maximise_area(0.1, 4.0)
    assert a.value >= a.paper_value > 0
    assert all(m in ("constant", "increasing") for m in a.monotonicity + k.monotonicity)


# ---------------------------------------------------------------------- the command


@pytest.fixture(scope="module")
def gains_json():
    result = CliRunner().invoke(gains, [str(PAPER), "--json"])
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


KEYS = [
    "b1",
    "b2",
    "eps1",
    "kappa1",
    "zeta1",
    "alpha",
    "L1",
    "R1",
    "R2",
    "mu1",
    "mu1_terms",
    "c_up",
    "M1",
    "M1_paper_formula",
    "M1_paper_choice",
    "paper_bounds_sound",
    "b2_conservatism",
    "sigma_optimised",
]


def test_gains_json_has_the_documented_keys(gains_json):
    d = gains_json
    assert set(KEYS) <= set(d)
    assert len(d["alpha"]) == 4 and len(d["mu1_terms"]) == 5
    assert set(d["sigma_optimised"]) >= {"kappa1", "sigmas"} and len(d["sigma_optimised"]["sigmas"]) == 14
    assert d["mu1"] == pytest.approx(min(d["mu1_terms"]), rel=1e-12)
    # c_up by its definition (SPEC section 7: V1 <= c_up Psi1) from the reported b1, b2, R2 and
    # the design's rho and D_hi, not from the code's formula: Dbar is D_hi, R2 multiplies all three
    design = parse_design(tomllib.loads(PAPER.read_text()))
    rho, d_hi = design.adaptation.rho, design.delay.upper
    c_up = max(max(d["b1"], 2 * d_hi, d["b2"] * d_hi) * d["R2"], 1 / (2 * rho))
    assert d["c_up"] == pytest.approx(c_up, rel=1e-9)
    assert d["c_up"] > 1 / (2 * rho)  # the R2 branch is the one taken: R2 enters M1
    assert d["paper_bounds_sound"] is True and d["b2_conservatism"] > 100
    assert d["M1"] >= d["M1_paper_choice"] > 0
    doc = (ROOT / "docs" / "cli.md").read_text()
    for k in KEYS:
        assert f"`{k}`" in doc, k


def test_gains_table_and_bad_design(tmp_path):
    r = CliRunner().invoke(gains, [str(PAPER)])
    assert r.exit_code == 0 and "M1 optimised" in r.output
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER.read_text().replace("rho = 0.05", "rho = 1.5"))
    r = CliRunner().invoke(gains, [str(bad)])
    assert r.exit_code == 2
    assert r.output.strip().count("\n") == 0 and "adaptation.rho" in r.output


def test_jsonable_writes_inf_and_refuses_nan():
    assert jsonable({"a": (math.inf, 1.0)}) == {"a": ["inf", 1.0]}
    with pytest.raises(ValueError, match="x.y"):
        jsonable({"x": {"y": math.nan}})


def test_overflow_is_reported_as_inf_with_its_log(tmp_path):
    """Kernels beyond exp(350): L1 overflows a double; JSON says "inf", log10 keeps the number."""
    text = PAPER.read_text().replace("lam = 30\n", "lam = 80\n").replace("upper = 4.0", "upper = 8.0")
    path = tmp_path / "extreme.toml"
    path.write_text(text)
    r = CliRunner().invoke(gains, [str(path), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["L1"] == "inf" and d["log10"]["L1"] > 308
    assert d["M1"] == 0.0 and d["log10"]["M1"] < -308
    assert d["log10"]["M1"] == pytest.approx(d["log10"]["mu1"] - d["log10"]["c_up"], abs=1e-9)
    assert "nan" not in r.output.lower()
