"""The update law's step (equ-law1)-(equ-law2) against tau from an independent evaluation.

`Controller.step` returns dhat_next from its own graph; `Controller.evaluate_field` computes each
field's tau from another Function (the per-field diagnostics).  On interior estimates the step
must be Ts rho tau to round-off (the halved step fails); at a bound it must be zero exactly when
the projection blocks an outward drive and Ts rho tau when the drive points inwards; with a shared
estimate the drive is tau_u + tau_z, with separate ones each field's own.  The simulator's record
of Dh and Dh' is checked the same way against the diagnostics' tau at every sample."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from support import load, on_grid, random_inputs
from test_simulate import small

from toolkit.control.controller import Controller
from toolkit.control.update import estimate_rate, projection
from toolkit.model.design import AdaptationSpec
from toolkit.sim.loop import simulate
from toolkit.sim.options import SimulationOptions

EPS = np.finfo(float).eps
#: Relative agreement of a step with Ts rho tau: the step is formed in one rounding of
#: dhat + step, far below the 50 % a halved step is off by.
STEP_RTOL = 1e-9


@pytest.fixture(scope="module", params=["shared", "separate"])
def ctrl(request) -> Controller:
    d = on_grid(load("lam10-delay2"), 11, 8)
    # the update law as printed, on the paper's implementation: evaluate_field's tau reads the
    # law's own Phi as vartheta(1), the safe step the filtered command (tests/test_safe.py)
    d = d.replace(adaptation=AdaptationSpec(d.adaptation.rho, request.param, law="paper"),
                  control=dataclasses.replace(d.control, implementation="paper"))
    return Controller(d)


def _state(ctrl: Controller, rng, dfrac):
    d = ctrl.design
    x, y, z, ur, ui, zr, zi, dh, _ = random_inputs(d, ctrl, rng, rng.uniform(0, 0.5), rng.uniform(-2, 2), dfrac, 0.5)
    return (x, y, z, ur + 1j * ui, zr + 1j * zi), dh


def _drive(ctrl: Controller, state, dh) -> np.ndarray:
    """The drive of each estimate from evaluate_field's tau (not from the step)."""
    x, y, z, vu, vz = state
    tu = ctrl.evaluate_field("u", x + 1j * y, vu, dh[0]).tau
    tz = ctrl.evaluate_field("z", z, vz, dh[1]).tau
    return np.full(2, tu + tz) if ctrl.design.adaptation.estimate == "shared" else np.array([tu, tz])


def _positions(shared: bool):
    """(dfrac pairs): both estimates at D_lo, at D_hi, inside; separate ones also split."""
    both = [(0.0, 0.0), (1.0, 1.0), (0.37, 0.37)]
    return both if shared else [*both, (0.0, 1.0), (1.0, 0.0), (0.2, 0.8)]


def test_step_is_ts_rho_tau_inside_and_projected_at_the_bounds(ctrl):
    d = ctrl.design
    dl, rho = d.delay, d.adaptation.rho
    shared = d.adaptation.estimate == "shared"
    rng = np.random.default_rng(19)
    seen = {"inside +": 0, "inside -": 0, "lower out": 0, "lower in": 0, "upper out": 0, "upper in": 0}
    for dfrac in _positions(shared):
        for _ in range(10):
            state, dh = _state(ctrl, rng, dfrac)
            drive = _drive(ctrl, state, dh)
            # a step of 1e-3 of the range: never reaches a bound from inside
            ts = 1e-3 * (dl.upper - dl.lower) / (rho * float(np.max(np.abs(drive))))
            out = ctrl.step(*state, dh, ts)
            nxt = np.array([out.dhat_next["u"], out.dhat_next["z"]])
            if shared:
                assert nxt[0] == nxt[1]
            for i in range(2):
                at_lo, at_hi = dh[i] == dl.lower, dh[i] == dl.upper
                blocked = (at_lo and drive[i] < 0) or (at_hi and drive[i] > 0)
                where = "lower" if at_lo else "upper" if at_hi else "inside"
                if blocked:
                    seen[f"{where} out"] += 1
                    assert nxt[i] == dh[i]  # zero step, exactly
                    assert float(projection(dh[i], drive[i], dl.lower, dl.upper)) == 0.0
                else:
                    seen[f"{where} {'in' if where != 'inside' else '+' if drive[i] > 0 else '-'}"] += 1
                    want = ts * rho * drive[i]
                    assert abs((nxt[i] - dh[i]) - want) <= STEP_RTOL * abs(want) + 4 * EPS * dl.upper, (where, i)
    assert all(v > 0 for v in seen.values()), seen


def test_a_step_that_overshoots_stops_on_the_bound_it_points_at(ctrl):
    """Ts huge: the clip lands Dh on the bound in the drive's direction (not merely inside)."""
    d = ctrl.design
    dl = d.delay
    rng = np.random.default_rng(23)
    for _ in range(8):
        state, dh = _state(ctrl, rng, (0.5, 0.5))
        drive = _drive(ctrl, state, dh)
        out = ctrl.step(*state, dh, 1e9)
        for i, f in enumerate(("u", "z")):
            assert out.dhat_next[f] == (dl.upper if drive[i] > 0 else dl.lower)


@pytest.mark.parametrize("estimate", ["shared", "separate"])
def test_simulated_estimate_follows_the_law_at_every_sample(estimate):
    """An adaptive run that visits both bounds and the inside (small network, 1 s, rho = 1e-4
    so that the steps are neither all clipped nor all tiny): at every sample, with tau
    from the diagnostics (evaluate_field at the sampled state), Dh' = rho Proj{drive} in the
    record, and Dh(k+1) - Dh(k) = Ts rho drive(k) where that stays inside [D_lo, D_hi]; at a
    bound with the drive outwards, Dh stays, exactly."""
    d = small(t_end=1.0, rho=1e-4, estimate=estimate)
    r = simulate(d, SimulationOptions(compiled=False, diagnostics=True))
    dl, rho, ts = d.delay, d.adaptation.rho, d.simulation.sample_time
    tau = r.diagnostics["tau"]
    drive = np.repeat(tau.sum(axis=1, keepdims=True), 2, axis=1) if estimate == "shared" else tau
    assert np.allclose(r.tau, tau, rtol=1e-9, atol=0)  # the step's tau is the diagnostics'
    counts = {"inside": 0, "blocked lower": 0, "blocked upper": 0, "clipped": 0}
    for k in range(len(r.t) - 1):
        for i in range(2):
            dh, nxt = r.dhat[k, i], r.dhat[k + 1, i]
            rate = float(estimate_rate(dh, drive[k, i], rho, dl.lower, dl.upper))
            assert r.dhat_dot[k, i] == pytest.approx(rate, rel=1e-9, abs=0)
            blocked = (dh == dl.lower and drive[k, i] < 0) or (dh == dl.upper and drive[k, i] > 0)
            want = dh + ts * rho * drive[k, i]
            if blocked:
                counts["blocked lower" if dh == dl.lower else "blocked upper"] += 1
                assert r.dhat_dot[k, i] == 0.0 and nxt == dh
            elif dl.lower < want < dl.upper:
                counts["inside"] += 1
                assert abs((nxt - dh) - ts * rho * drive[k, i]) <= 1e-9 * abs(want - dh) + 4 * EPS * dl.upper
            else:
                counts["clipped"] += 1
                assert nxt == (dl.upper if want >= dl.upper else dl.lower)
    assert all(v > 0 for v in counts.values()), counts
    if estimate == "separate":
        assert not np.array_equal(r.dhat[:, 0], r.dhat[:, 1])


def test_the_projection_switches_at_zero_drive():
    """Proj{tau} (equ-law2) blocks only a drive pointing out of [D_lo, D_hi], however small; an
    inward drive passes unchanged however small, on numbers and on CasADi expressions."""
    import casadi as ca

    lo, hi = 0.1, 4.0
    d, t = ca.SX.sym("d"), ca.SX.sym("t")
    sym = ca.Function("proj", [d, t], [projection(d, t, lo, hi)])
    for f in (lambda a, b: float(projection(a, b, lo, hi)), lambda a, b: float(sym(a, b))):
        for tiny in (1e-300, 0.5, 0.999, 1.0, 7.0):
            assert f(lo, tiny) == tiny and f(lo, -tiny) == 0.0
            assert f(hi, -tiny) == -tiny and f(hi, tiny) == 0.0
            assert f(0.5 * (lo + hi), tiny) == tiny and f(0.5 * (lo + hi), -tiny) == -tiny
            assert f(lo - 1e-3, -tiny) == 0.0 and f(hi + 1e-3, tiny) == 0.0  # beyond a bound too
        assert f(lo, 0.0) == 0.0 and f(hi, 0.0) == 0.0


def test_h_and_p1_without_precomputed_terms_equal_those_with():
    """`update.transformation` and `update.p1` form their predicted terms themselves when not
    given them (the backend passes them once for both): the same h and P1 to round-off."""
    import casadi as ca

    from toolkit.control import update
    from toolkit.control.arrays import kernel_arrays
    from toolkit.numerics.cx import Cx

    law = Controller(on_grid(load("complex-spiral"), 9, 8)).laws["u"]
    dh = ca.MX.sym("dh")
    arrays = kernel_arrays(law, dh)
    I, Nm, K = law.series.terms, law.Nm, law.K
    phi = Cx(ca.MX.sym("pr", Nm, I), ca.MX.sym("pi", Nm, I))
    rows = Cx(ca.MX.sym("rr", Nm, K + 1), ca.MX.sym("ri", Nm, K + 1))
    terms = update.predicted(law, arrays, phi)
    pairs = [
        (update.transformation(law, arrays, dh, phi, rows), update.transformation(law, arrays, dh, phi, rows, terms)),
        (update.p1(law, arrays, phi, rows[:, 0]), update.p1(law, arrays, phi, rows[:, 0], terms=terms)),
    ]
    outs = [part for a, b in pairs for part in (*a.parts(), *b.parts())]
    fn = ca.Function("both", [dh, phi.re, phi.im, rows.re, rows.im], outs)
    rng = np.random.default_rng(29)
    vals = [np.asarray(v) for v in fn(0.7, *(rng.standard_normal(s) for s in ((Nm, I),) * 2 + ((Nm, K + 1),) * 2))]
    for k in range(0, len(vals), 4):
        for a, b in ((vals[k], vals[k + 2]), (vals[k + 1], vals[k + 3])):
            assert np.max(np.abs(a)) > 0
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.max(np.abs(a)))
