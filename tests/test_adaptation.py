"""The normalised update law (docs/adaptation.md): its design keys, the Lyapunov functional's pieces
two ways, V of the step (graph and compiled C) against the independent numpy functional, the rate
bound |Dh'| <= rho C on every sample, the normalised loop regulating where the printed one
diverges, and the decrease of W = D log(1 + H) + Dtilde^2/(2 rho) as derived."""

from __future__ import annotations

import dataclasses
import itertools
import math

import casadi as ca
import numpy as np
import pytest
import support
from support import require_cc

from toolkit.codegen import fieldloops
from toolkit.control.arrays import kernel_arrays
from toolkit.control.backend import GRAPH
from toolkit.control.controller import Controller
from toolkit.control.functional import NormalizerWeights
from toolkit.control.update import network_rate, predicted_pairs
from toolkit.exceptions import DesignError, SimulationError
from toolkit.model.design import ConditionsSpec, GridSpec, SimulationSpec
from toolkit.model.loader import parse_design
from toolkit.model.network import from_angular_modes, to_angular_modes
from toolkit.numerics.cx import Cx
from toolkit.proof.functional import NetworkFunctional
from toolkit.proof.normalizer import normalizer_weights
from toolkit.proof.ratebound import c_analytic, c_net, l1_net, mode_forms
from toolkit.sim.loop import simulate
from toolkit.sim.options import SimulationOptions, prepare_design
from toolkit.sim.outputs import write_run
from toolkit.sim.stepper import BoundStep, step_function

W = NormalizerWeights(2e-3, 5e-4)  # weights of the two-way checks (any b1, b2 > 0 will do)


def paper_implementation(d):
    """The design with the law implemented as printed: the functional's derivation (and the numpy
    functional) take vartheta(1) = the law's output, h(1) = 0; the safe implementation issues the
    law through its command filter (tests/test_safe.py)."""
    return d.replace(control=dataclasses.replace(d.control, implementation="paper"))


def lam12(M=21, N=16, nodes=11, t_end=10.0, **adaptation):
    """designs/lam12-delay05 (the issue's design) on a smaller network, still Ts = D/K, the law
    implemented as printed."""
    d = paper_implementation(support.load("lam12-delay05"))
    d = d.replace(grid=GridSpec(M, N, 1e-12, nodes), simulation=SimulationSpec(t_end, d.delay.true / (nodes - 1)))
    return d.replace(adaptation=dataclasses.replace(d.adaptation, **adaptation)) if adaptation else d


def consistent_state(ctrl: Controller, rng, spread=0.2, amp=1.0) -> tuple[dict, dict]:
    """Positions near the formation and an actuator state with phi(1) = vartheta(0): the leader
    ring sits where the line's node tau = 0 says (a state the closed loop can be in)."""
    pos, vt = {}, {}
    M, N, K = ctrl.design.grid.M, ctrl.design.grid.N, ctrl.K
    for f, law in ctrl.laws.items():
        cplx = not law.real_field
        noise = lambda *shape: rng.standard_normal(shape) + (1j * rng.standard_normal(shape) if cplx else 0)
        p = law.formation + spread * noise(M, N)
        act = amp * noise(K, N)
        p[0] = law.formation[0]  # the leaders at s = 0 sit at f
        p[-1] = law.formation[-1] + act[0] / law.weights[-1]
        pos[f], vt[f] = (p if cplx else p.real), to_angular_modes(act, axis=1)
    return pos, vt


# ------------------------------------------------------------------------------------ design keys


@pytest.mark.parametrize("key,value", [("law", "adaptive"), ("functional", "H1"), ("scaling", "V/D"), ("law", 3)])
def test_adaptation_keys_are_validated_naming_the_key(key, value):
    doc = support.toml_doc("lam12-delay05")
    doc["adaptation"][key] = value
    with pytest.raises(DesignError, match=rf"^adaptation\.{key}: "):
        parse_design(doc)
    doc = support.toml_doc("lam12-delay05")
    doc["conditions"] = {"b1": -1.0}
    with pytest.raises(DesignError, match=r"^conditions\.b1: "):
        parse_design(doc)
    with pytest.raises(SimulationError, match="^law: "):
        prepare_design(support.load("lam12-delay05"), SimulationOptions(law="fast"))
    with pytest.raises(SimulationError, match="^initial_line: "):
        prepare_design(support.load("lam12-delay05"), SimulationOptions(initial_line="full"))


def test_default_law_is_normalized_and_weights_come_from_the_gains_optimum():
    """b1, b2 are the optimum of M1 that `formation gains` reports (its optimiser run again here,
    on a design with another true delay and grid: the weights do not depend on them)."""
    from toolkit.proof.gains import gain_optimum

    d = support.load("complex-spiral")
    assert (d.adaptation.law, d.adaptation.functional, d.adaptation.scaling) == ("normalized", "L2", "V/Dh")
    other = support.on_grid(d, 11, 8, 11).replace(delay=dataclasses.replace(d.delay, true=0.3))
    g = gain_optimum(other).constants
    w = normalizer_weights(d)
    assert (w.b1, w.b2) == (g.b1, g.b2)
    # a research override in [conditions] replaces them
    assert normalizer_weights(d.replace(conditions=ConditionsSpec(b1=0.0, b2=0.0))) == NormalizerWeights(0.0, 0.0)
    with pytest.raises(ValueError, match="weights"):
        Controller(d).function("step")


# ------------------------------------------------------------------------------------ V two ways


@pytest.mark.parametrize("name,grid", [("complex-spiral", (11, 8, 11)), ("lam10-delay2", (13, 10, 9))])
def test_functional_pieces_two_ways(name, grid):
    """REPORT section 1: h(0) = w(1) on the network, T d_t phi = the target network's stencil,
    d_t phi per mode = the network's rate (equ-disu), and every piece of V (L2 and H2) from the
    step's graph (physical ring sums; h_t(0) from P1(0)) = the numpy functional (sine transform,
    Parseval; h_t(0) = d_t w(1)); V and tau of the step = the numpy ones."""
    d = paper_implementation(support.on_grid(support.load(name), *grid))
    ctrl = Controller(d, weights=W)
    nf = NetworkFunctional(d, W)
    rng = np.random.default_rng(3)
    for _ in range(3):
        pos, vt = consistent_state(ctrl, rng)
        dhat = rng.uniform(d.delay.lower, d.delay.upper)
        ev = nf.evaluate(pos, vt, dhat)
        out = ctrl.step(pos["u"].real, pos["u"].imag, pos["z"].real, vt["u"], vt["z"], dhat, 0.01)
        for f, law in ctrl.laws.items():
            q, tot = ev[f]["linear"], ev[f]["totals"]
            rel = lambda a, b: float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
            assert rel(q["h0"], q["w1"]) < 1e-12
            assert rel(q["phi1"], q["phi1_measured"]) < 1e-12
            nu, w = complex(law.chain.nu), q["w"]
            up = np.vstack([w[1:], q["h0"][None, :]])
            down = np.vstack([np.zeros((1, w.shape[1])), w[:-1]])
            assert rel(q["dw"], nu * (up - 2 * w + down) - q["mu"][None, :] * w) < 1e-10
            u = Cx(ca.DM(pos[f].real), None if law.real_field else ca.DM(pos[f].imag))
            rate = network_rate(law, u)
            rate = np.asarray(ca.evalf(rate.re)) + (0 if rate.im is None else 1j * np.asarray(ca.evalf(rate.im)))
            modes = to_angular_modes(rate, axis=1)[:, law.used_modes]
            assert rel(q["phidot"], modes) < 1e-10
            graph = ctrl.evaluate_field(f, pos[f], vt[f], dhat).pieces
            for k, v in graph.items():
                assert v == pytest.approx(tot[k], rel=1e-10), k
            assert out.V[f] == pytest.approx(tot["V_L2"], rel=1e-12)
            assert out.tau[f] == pytest.approx(tot["tau"], rel=1e-9)
            assert out.normaliser[f] == pytest.approx(1 + (ev["u"]["totals"]["V_L2"] + ev["z"]["totals"]["V_L2"]) / dhat,
                                                      rel=1e-12)


def test_ring_norms_in_physical_space_equal_parseval():
    """||m||^2, ||m_s||^2, ||Laplacian m||^2 summed over the agents in physical space (rings x
    angles) = the numpy functional's sine-transform sums (Parseval)."""
    d = support.on_grid(support.load("complex-spiral"), 11, 8, 11)
    ctrl = Controller(d, weights=W)
    nf = NetworkFunctional(d, W)
    pos, vt = consistent_state(ctrl, np.random.default_rng(5))
    ev = nf.evaluate(pos, vt, 0.6)
    for f, law in ctrl.laws.items():
        ff, q, tot = nf.fields[f], ev[f]["linear"], ev[f]["totals"]
        full = np.zeros((ff.M - 2, ff.N), complex)
        full[:, law.used_modes] = q["m"]
        if law.real_field:
            for j in range(1, ff.N // 2 + ff.N % 2):
                full[:, ff.N - j] = np.conj(full[:, j])
        mp = from_angular_modes(full, axis=1)
        h, hth = ff.h, 2 * np.pi / ff.N
        pad = np.vstack([np.zeros((1, ff.N)), mp, np.zeros((1, ff.N))])
        lap = (pad[2:] - 2 * mp + pad[:-2]) / h**2 + (np.roll(mp, -1, 1) - 2 * mp + np.roll(mp, 1, 1)) / hth**2
        assert h * hth * np.sum(np.abs(mp) ** 2) == pytest.approx(tot["m"], rel=1e-12)
        assert h * hth * np.sum(np.abs(np.diff(pad, axis=0) / h) ** 2) == pytest.approx(tot["m_s"], rel=1e-12)
        assert h * hth * np.sum(np.abs(lap) ** 2) == pytest.approx(tot["lap_m"], rel=1e-12)


@pytest.mark.parametrize("functional", ["L2", "H2"])
def test_c_tail_is_the_graph_bit_for_bit(functional, tmp_path):
    """The update law's C tail with the functional's sums (h^H M1 h and, for H2, the cell and node
    sums) and h(0), P1(0) formed beside it = the plain graph's, bit for bit, both fields."""
    require_cc()
    from test_ckernel import _compiled

    d = support.on_grid(support.load("complex-spiral"), 9, 8, 9)
    ctrl = Controller(d)
    rng = np.random.default_rng(1)
    for name, law in ctrl.laws.items():
        I = len(law.series.sigma)
        syms = [ca.MX.sym(f"{s}{p}", law.Nm, n) for s, n in (("v", law.K + 1), ("f", I)) for p in ("r", "i")]
        dhat = ca.MX.sym("dhat")
        rows, phi_ln = Cx(syms[0], syms[1]), Cx(syms[2], syms[3])
        arrays = kernel_arrays(law, dhat)
        keys = ["tau", "hMh", "h0", "p1_0"] + (["h_s", "lap_h", "h_ss"] if functional == "H2" else [])
        flat = lambda out: [p for k in keys for p in (out[k].parts() if isinstance(out[k], Cx) else [out[k]])]
        plain = ca.Function("plain", [*syms, dhat], flat(GRAPH.update_law(law, arrays, dhat, rows, phi_ln, functional)))
        pairs = predicted_pairs(law, arrays, phi_ln)
        tail = fieldloops.update_tail(law, arrays, dhat, rows, pairs, functional)
        fused = _compiled(ca.Function(f"vtail_{name}_{functional}", [*syms, dhat], flat(tail)), tmp_path)
        for _ in range(5):
            vals = [rng.standard_normal(s.shape) * 10.0 ** rng.uniform(-2, 2) for s in syms]
            dh = rng.uniform(d.delay.lower, d.delay.upper)
            for a, b in zip(plain(*vals, dh), fused(*vals, dh)):
                assert np.array_equal(np.asarray(a), np.asarray(b))


def test_compiled_step_V_equals_numpy():
    """V and the normaliser of the simulator's compiled step (C) = the numpy functional at
    closed-loop-like states."""
    require_cc()
    d = lam12(M=13, N=10, nodes=11)
    fn, kind = step_function(d, "network")
    assert kind == "compiled"
    step = BoundStep(fn, d.grid.M, d.grid.N, d.grid.actuator_nodes - 1)
    w = normalizer_weights(d)
    nf, ctrl = NetworkFunctional(d, w), Controller(d, weights=w)
    rng = np.random.default_rng(9)
    for _ in range(5):
        pos, vt = consistent_state(ctrl, rng, amp=10.0 ** rng.uniform(-2, 2))
        dhat = rng.uniform(d.delay.lower, d.delay.upper)
        out = step(pos["u"], pos["z"].real, vt["u"], vt["z"], np.array([dhat, dhat]), 0.05)
        ev = nf.evaluate(pos, vt, dhat)
        V = {f: ev[f]["totals"]["V_L2"] for f in ("u", "z")}
        for f in ("u", "z"):
            assert out.V[f] == pytest.approx(V[f], rel=1e-12)
        assert out.normaliser["u"] == pytest.approx(1 + (V["u"] + V["z"]) / dhat, rel=1e-12)


# ------------------------------------------------------------------------------------ closed loop


@pytest.fixture(scope="module")
def runs():
    """lam12-delay05 on 21 x 16 agents, K = 10, Ts = D/K: both laws and the known delay, 10 s."""
    d = lam12()
    return d, {law: simulate(d, SimulationOptions(law=law, compiled=False)) for law in ("paper", "normalized")} | {
        "known": simulate(d, SimulationOptions(dhat=d.delay.true, compiled=False))}


def test_normalised_loop_regulates_where_the_printed_one_diverges(runs):
    d, r = runs
    assert r["known"].to_dict()["error_ratio"] < 1e-12  # the design is sound: D known, it regulates
    assert r["paper"].diverged
    norm = r["normalized"].to_dict()
    assert not r["normalized"].diverged and norm["error_ratio"] < 1e-4
    assert norm["dhat_min"] < 0.9 * d.delay.initial_estimate  # the estimate moved
    assert norm["V_final"] < 1e-6 * norm["V_initial"]


def test_normalised_rate_is_within_its_derived_bound_on_every_sample(runs):
    """|Dh'| <= rho Dh C(Dh) on every sample (C with the gains layer's L1: rigorous given norms.py),
    |tau| <= C_net(Dh) V at samples (the exact network constant at that Dh), and the chain of the
    derivation C(L_net) >= C_net, attained: the step at C_net's maximiser gives tau/V = C_net."""
    d, r = runs
    res = r["normalized"]
    w = normalizer_weights(d)
    import scipy.linalg as sla

    from toolkit.proof.norms import proof_constants

    L1 = proof_constants(d).value("L1")
    rho, dh, rate = d.adaptation.rho, res.dhat[:, 0], np.abs(res.dhat_dot[:, 0])
    bound = np.array([rho * x * c_analytic(L1, w.b1, w.b2, x) for x in dh])
    assert np.all(rate <= bound) and rate.max() > 0
    nf = NetworkFunctional(d, w)
    tau, V = np.abs(res.tau.sum(axis=1)), res.V.sum(axis=1)
    for k in np.linspace(0, res.t.size - 2, 2).astype(int):
        assert tau[k] <= c_net(nf, float(dh[k]))[0] * V[k] * (1 + 1e-9)
    ctrl, ff = Controller(d, weights=w), nf.fields["u"]
    m, n_modes = ff.M - 2, ff.law.used_modes
    for x in (d.delay.lower, d.delay.upper):
        cn = c_net(nf, x)[0]
        assert c_analytic(l1_net(nf, x), w.b1, w.b2, x) >= cn
        # the complex field's largest ratio over its modes, and its maximiser as a network state
        ratios = []
        for col in ff.law.class_modes:
            vals, vecs = sla.eigh(*mode_forms(ff, x, col, w))
            i = int(np.argmax(np.abs(vals)))
            ratios.append((abs(vals[i]), col, vecs[:, i]))
        top, col, v = max(ratios, key=lambda t: t[0])
        assert top <= cn * (1 + 1e-12)
        e, modes = np.zeros((ff.M, ff.N), complex), np.zeros((ff.K, ff.N), complex)
        e[1:-1, n_modes[col]], modes[:, n_modes[col]], e[-1, n_modes[col]] = v[:m], v[m:], v[m] / ff.r[-1]
        pos_u = ff.law.formation + from_angular_modes(e, axis=1)
        z0 = ctrl.laws["z"].formation.real
        out = ctrl.step(pos_u.real, pos_u.imag, z0, modes, np.zeros_like(modes), x, 0.01)
        assert abs(out.tau["u"]) / out.V["u"] == pytest.approx(top, rel=1e-8)


def test_outputs_record_V_and_the_normaliser(runs, tmp_path):
    import json

    import xarray as xr

    _, r = runs
    summary = write_run(tmp_path, r["normalized"], figures=True)
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["law"] == "normalized" and doc["V_initial"] == summary["V_initial"] > doc["V_final"] > 0
    ds = xr.open_dataset(tmp_path / "trajectory.nc")
    assert np.allclose(ds["V"].values, r["normalized"].V, equal_nan=True)
    assert np.allclose(ds["normaliser"].values[:-1, 0], 1 + r["normalized"].V[:-1].sum(axis=1) / r["normalized"].dhat[:-1, 0])
    assert (tmp_path / "delay_estimate.png").stat().st_size > 10_000


# ------------------------------------------------------------------------------------ decrease


def test_normalised_W_decreases_as_derived():
    """REPORT section 3 with N = H = int int (1+s)|h|^2 (b1 = b2 = 0 in [conditions]), the law
    Dh' = rho Proj{tau/(1 + H)} and W = D log(1 + H) + Dtilde^2/(2 rho), per sample interval
    [t_a, t_b]: (a) the flow identity D dH/dt = -|h(0)|^2 - ||h||^2 + Dtilde tau (Dh frozen at
    Dh_a; h(1) = 0) in the trapezoid rule; (b) Delta W = pred + zoh + jump + euler + residual with
    pred = -Ts mean((|h0|^2 + ||h||^2)/(1 + H)) <= 0 (the Dtilde tau term cancelled), the sampling
    terms (the update's zero-order hold, the Dh jump at t_b, forward Euler) and a small residual;
    (c) W rises only where the sampling terms exceed |pred|, and falls overall.  H, h(0), ||h||,
    tau at (state_k, Dh_k) and (state_k, Dh_{k-1}) from the numpy functional; the step's own
    normaliser is checked to be 1 + H."""
    d = lam12(M=21, N=16, nodes=51, t_end=4.0).replace(conditions=ConditionsSpec(b1=0.0, b2=0.0))
    nf = NetworkFunctional(d, NormalizerWeights(0.0, 0.0))
    rows = []

    def pieces(pos, vt, dhat):
        ev = nf.evaluate(pos, vt, dhat)
        return {k: ev["u"]["totals"][k] + ev["z"]["totals"][k] for k in ("h", "h0", "h_plain", "tau")}

    def monitor(k, t, pos, vt, dhat, out):
        row = {"now": pieces(pos, vt, dhat[0]), "normaliser": out.normaliser["u"]}
        if rows:
            row["before"] = pieces(pos, vt, rows[-1]["dhat"])  # the end of the flow at Dh_{k-1}
        rows.append(row | {"dhat": dhat[0]})

    res = simulate(d, SimulationOptions(compiled=False), monitor=monitor)
    assert not res.diverged and len(rows) == res.t.size
    D, rho, Ts = d.delay.true, d.adaptation.rho, res.sample_time
    assert np.allclose([r["normaliser"] for r in rows], [1 + r["now"]["h"] for r in rows], rtol=1e-12)
    rel_a, res_rel, rises, sum_dW = [], [], 0, 0.0
    for a, b in itertools.pairwise(rows):
        A, B, Bp = a["now"], b["now"], b["before"]
        dta, dtb = D - a["dhat"], D - b["dhat"]
        fa, fb = -A["h0"] - A["h_plain"] + dta * A["tau"], -Bp["h0"] - Bp["h_plain"] + dta * Bp["tau"]
        scale = 0.5 * Ts * sum(abs(x) for x in (A["h0"], A["h_plain"], dta * A["tau"], Bp["h0"], Bp["h_plain"], dta * Bp["tau"]))
        rel_a.append(abs(D * (Bp["h"] - A["h"]) - 0.5 * Ts * (fa + fb)) / scale)
        dW = D * (math.log1p(B["h"]) - math.log1p(A["h"])) + (dtb**2 - dta**2) / (2 * rho)
        pred = -0.5 * Ts * ((A["h0"] + A["h_plain"]) / (1 + A["h"]) + (Bp["h0"] + Bp["h_plain"]) / (1 + Bp["h"]))
        jump = D * (math.log1p(B["h"]) - math.log1p(Bp["h"]))
        euler = (b["dhat"] - a["dhat"]) ** 2 / (2 * rho)
        cancelled = 0.5 * Ts * dta * (A["tau"] / (1 + A["h"]) + Bp["tau"] / (1 + Bp["h"]))
        zoh = cancelled - dta * (b["dhat"] - a["dhat"]) / rho
        residual = dW - (pred + zoh + jump + euler)
        res_rel.append(abs(residual) / (abs(pred) + abs(cancelled)))
        rises += dW > abs(zoh) + abs(jump) + euler + abs(residual) + 1e-12
        sum_dW += dW
        assert pred <= 0
    assert np.percentile(rel_a, 95) < 0.05
    assert np.percentile(res_rel, 95) < 0.05
    assert rises == 0 and sum_dW < 0
