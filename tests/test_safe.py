"""The safe implementation (design key control.implementation = "safe"; docs/robustness.md §7).

* The certificate shows it: its known-delay loop is stable at every sample time of a scan that
  holds D/K, D/(2K), D/(10K), a non-integer D/Ts and the weak spot just above alignment, on the
  three shipped designs it is meant for; the paper's quadrature is unstable at most of them.
  lam14-delay1 is the documented limit (not made safe).
* Its filter: the paper's law exactly at alignment, unit DC gain everywhere, coefficients that
  tend continuously to the alignment values, and the controller step's filter (CasADi) is the
  recursion of `filter_matrices` (numpy) on the law's output.
The simulation of the safe law (rates, decay) is in tests/test_certificate.py and
tests/test_loopmodel.py; its generated C = Python in tests/test_codegen.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from support import load, random_inputs, variant

from toolkit.analysis.certificate import sampled_loop_certificate
from toolkit.analysis.loopmodel import DesignLoops
from toolkit.control.command_filter import filter_coefficients, filter_matrices
from toolkit.control.controller import Controller
from toolkit.proof.normalizer import normalizer_weights
from toolkit.sim.loop import initial_state, simulate
from toolkit.sim.options import SimulationOptions

#: p = D/(K Ts): D/K, just above it, 1.46 (where the paper's law turns unstable on lam-12), D/(2K),
#: the non-integer D/Ts = 1000/7 of lam-12 (p = 20/7), 5 and D/(10K).
RATIOS = (1.0, 1.05, 1.46, 2.0, 20 / 7, 5.0, 10.0)


@pytest.mark.parametrize("name", ["lam12-delay05", "lam10-delay2", "complex-spiral"])
def test_safe_law_is_certified_stable_over_the_sample_times(name):
    d = load(name)
    D, K = d.delay.true, d.grid.actuator_nodes - 1
    loops = DesignLoops(d)
    safe, paper = [], []
    for p in RATIOS:
        Ts = D / (K * p)
        safe.append(sampled_loop_certificate(d, sample_time=Ts, implementation="safe", loops=loops))
        paper.append(sampled_loop_certificate(d, sample_time=Ts, implementation="paper", loops=loops))
    assert all(c.stable and c.resolved for c in safe), [(c.sample_time, c.decay_rate) for c in safe]
    assert safe[0].spectral_radius == paper[0].spectral_radius  # at alignment: the paper's law
    assert sum(not c.stable for c in paper) >= 4  # p >= 2: the quadrature's copies grow


def test_lam14_is_not_made_safe():
    """The honest limit (docs/robustness.md §7.4): lam14-delay1 needs about 1/263 of attenuation
    at the node rate, more than any filter gives without more lag than its 2 % delay error
    tolerates.  Stable at alignment, unstable at p = 1.46 and D/(10K) with either law (the safe
    law is stable only in a sliver around p = 2)."""
    d = load("lam14-delay1")
    D, K = d.delay.true, d.grid.actuator_nodes - 1
    loops = DesignLoops(d)
    assert sampled_loop_certificate(d, sample_time=D / K, loops=loops).stable
    for p in (1.46, 10.0):
        for impl in ("safe", "paper"):
            assert not sampled_loop_certificate(d, sample_time=D / (K * p), implementation=impl, loops=loops).stable


def test_filter_is_the_identity_at_alignment_and_continuous_through_it():
    K, kappa, Ts = 50, 0.5, 0.01
    Af, Bf, Cf, Df = filter_matrices(K * Ts, Ts, K, kappa)
    assert not Af.any() and not Cf.any() and Df == 1.0 and np.array_equal(Bf, [[1.0], [1.0]])
    # approaching alignment from either side, the coefficients tend to 0 (no switch)
    prev = None
    for eps in (1e-1, 1e-2, 1e-3, 1e-4):
        both = [filter_coefficients(K * Ts * (1 + s * eps), Ts, K, kappa) for s in (-1, 1)]
        a = max(max(ab) for ab in both)
        assert prev is None or a < prev
        prev = a
    assert prev < 1e-30
    # unit DC gain, F(1) = 1, at every ratio
    for p in (0.3, 0.9, 1.1, 2.0, 20 / 7, 10.0):
        Af, Bf, Cf, Df = filter_matrices(p * K * Ts, Ts, K, kappa)
        dc = Df + (Cf @ np.linalg.solve(np.eye(2) - Af, Bf))[0, 0]
        assert dc == pytest.approx(1.0, abs=1e-14)


@pytest.mark.parametrize("law", ["paper", "normalized"])
def test_step_filters_the_laws_output(law):
    """The safe step's commands are the paper step's through the filter recursion (numpy, from
    filter_matrices), its next states too, under either update law (the filter's states are the
    step's last inputs and outputs)."""
    d = variant("complex-spiral", grid={"M": 9, "N": 8, "actuator_nodes": 9}, adaptation={"law": law})
    w = normalizer_weights(d)
    safe = Controller(d, weights=w)
    paper = Controller(d.replace(control=dataclasses.replace(d.control, implementation="paper")), weights=w)
    fs, fp = safe.function("step"), paper.function("step")
    q_names = ["q_u_re", "q_u_im", "q_z_re", "q_z_im"]
    assert fs.name_in() == [*fp.name_in(), *q_names]
    assert fs.name_out() == [*fp.name_out(), *(f"{n}_next" for n in q_names)]
    rng = np.random.default_rng(4)
    K = safe.K
    for _ in range(10):
        args = random_inputs(d, safe, rng, 0.3, rng.uniform(-1, 1), tuple(rng.uniform(0, 1, 2)), rng.uniform(0.1, 1))
        out_s = dict(zip(fs.name_out(), (np.asarray(v) for v in fs(*args))))
        out_p = dict(zip(fp.name_out(), (np.asarray(v) for v in fp(*args[:9]))))
        Ts = float(args[8])
        for i, (name, law_) in enumerate(safe.laws.items()):
            Af, Bf, Cf, Df = filter_matrices(float(args[7][i]), Ts, K, d.control.kappa)
            q = args[9 + 2 * i] + 1j * args[10 + 2 * i]
            y = (out_p[f"Phi_{name}_re"] + 1j * out_p[f"Phi_{name}_im"]).ravel()[law_.used_modes]
            c = (Cf @ q)[0] + Df * y
            got = (out_s[f"Phi_{name}_re"] + 1j * out_s[f"Phi_{name}_im"]).ravel()[law_.used_modes]
            assert np.max(np.abs(got - c)) <= 1e-12 * max(1.0, np.max(np.abs(c)))
            q_next = Af @ q + Bf @ y[None, :]
            q_got = out_s[f"q_{name}_re_next"] + 1j * out_s[f"q_{name}_im_next"]
            assert np.max(np.abs(q_got - q_next)) <= 1e-12 * max(1.0, np.max(np.abs(q_next)))


def test_a_held_line_starts_the_filter_at_rest_on_the_held_command():
    """initial_line = "hold": the line held the pre-switch command for all t < 0, so the filter
    issued it and rests on it (q1 = q2 = its modes); the first issued command and the next states
    are one filter step from there, on the law's output at the first measured state (zero states
    would issue another command)."""
    d = variant("complex-spiral", grid={"M": 9, "N": 8, "actuator_nodes": 9})
    opts = SimulationOptions(initial_line="hold", initial_scale=2.0, t_end=d.simulation.sample_time, compiled=False)
    first = []
    simulate(d, opts, monitor=lambda k, t, pos, vt, dhat, out: first.append((pos, vt, dhat, out)) if k == 0 else None)
    pos, vt, dhat, out = first[0]
    _, held = initial_state(d, opts)
    Ts, K = d.simulation.sample_time, d.grid.actuator_nodes - 1
    law_only = Controller(d.replace(control=dataclasses.replace(d.control, implementation="paper")),
                          weights=normalizer_weights(d))
    y = law_only.step(pos["u"].real, pos["u"].imag, pos["z"].real, vt["u"], vt["z"], dhat, Ts).Phi
    for i, (f, law) in enumerate(law_only.laws.items()):
        Af, Bf, Cf, Df = filter_matrices(float(dhat[i]), Ts, K, d.control.kappa)
        assert Df < 0.99  # Dh(0) = 0.8 is far from K Ts: the filter acts
        q = np.tile(held[f][0][law.used_modes], (2, 1))
        want = (Cf @ q)[0] + Df * y[f][law.used_modes]
        got = out.Phi[f][law.used_modes]
        assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))
        assert np.max(np.abs(got - Df * y[f][law.used_modes])) > 1e-3 * np.max(np.abs(want))
        q_next = Af @ q + Bf @ y[f][law.used_modes][None, :]
        assert np.max(np.abs(out.filter_next[f] - q_next)) <= 1e-12 * np.max(np.abs(q_next))
