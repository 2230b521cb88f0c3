"""The model of the implemented loop (toolkit.analysis) against the simulator, two ways.

* Model against simulator: the per-mode state-space model, started from the simulator's initial
  error with an empty delay line, reproduces the simulator's modal states and commands (its
  plant, delay line and controller in closed loop) to 1e-10 relative: aligned (D/Ts an integer)
  and not (a kink of the delayed FOH inside every sample), ZOH, a mismatched fixed Dh, the safe
  implementation's filter, and a complex-coefficient design (the real 2 x 2 form).
* The diagonalised form (LagLoop) against the plant-coordinate form (ModeLoop): the same
  closed-loop spectrum; python-control's frequency response of the StateSpace against the
  structured loop response.
* The hold rules: the delay line's values are the weights of `numerics.hold.hold_taps` on its
  samples, and the model's taps read the samples the delay line reads.
"""

from __future__ import annotations

import numpy as np
import pytest
from support import variant

from toolkit.analysis.lagloop import LagLoop
from toolkit.analysis.loopmodel import CommandFilterModel, DesignLoops
from toolkit.analysis.timing import LoopTiming
from toolkit.model.network import to_angular_modes
from toolkit.numerics.hold import hold_taps
from toolkit.sim.delay import DelayLine
from toolkit.sim.loop import simulate
from toolkit.sim.options import SimulationOptions

TOL = 1e-10


def small(name: str, implementation: str = "paper"):
    """A shipped design on a 21 x 8 network, its 51 actuator nodes kept (K = 50)."""
    return variant(name, grid={"M": 21, "N": 8}, control={"implementation": implementation})


def model_errors(design, Ts: float, hold: str = "foh", dhat: float | None = None, t_end: float = 0.8):
    """Worst relative differences (states, commands) between the per-mode model and the simulator
    over every excited mode of both fields; and how many modes were compared."""
    D = design.delay.true
    dhat = D if dhat is None else dhat
    opts = SimulationOptions(adapt=False, dhat=dhat, sample_time=Ts, t_end=t_end, output_interval=Ts, hold=hold,
                             compiled=False)
    res = simulate(design, opts)
    assert not res.diverged
    loops = DesignLoops(design)
    timing = LoopTiming(D, Ts, loops.K, hold)
    filt = CommandFilterModel.of(design, dhat, Ts, design.control.implementation)
    n = res.t.size
    worst_state = worst_command = 0.0
    compared = 0
    for f in ("u", "z"):
        fl = loops.field(f, dhat)
        pos = res.frames["x"] + 1j * res.frames["y"] if f == "u" else res.frames["z"].astype(complex)
        en = to_angular_modes((pos - fl.network.formation[None])[:, 1:-1, :], axis=2)  # (n, m, N)
        Phi = fl.wM * to_angular_modes(res.U[f], axis=1)  # the commands issued, modal
        scale = np.abs(Phi).max()
        for j in fl.modes:
            if np.abs(en[0, :, j]).max() < 1e-9 * np.abs(en[0]).max():
                continue
            ml = fl.mode_loop(int(j), timing, filt)
            x0 = np.zeros(ml.A.shape[0], dtype=complex)
            x0[: ml.m] = en[0, :, j]
            X, c = ml.simulate(x0, n - 1)
            worst_state = max(worst_state, np.abs(X[:, : ml.m] - en[:, :, j]).max() / np.abs(en[:, :, j]).max())
            worst_command = max(worst_command, np.abs(c - Phi[:, j]).max() / scale)
            compared += 1
    return worst_state, worst_command, compared


@pytest.mark.parametrize(
    "name,Ts,hold,dhat,implementation",
    [
        ("lam12-delay05", 0.01, "foh", None, "paper"),  # aligned: D/Ts = 50, D/K = Ts
        ("lam12-delay05", 0.0035, "foh", None, "paper"),  # D/Ts = 142.857: a FOH kink in every sample
        ("lam12-delay05", 0.0035, "zoh", None, "paper"),
        ("lam12-delay05", 0.01, "foh", 0.45, "paper"),  # mismatched fixed estimate
        ("lam12-delay05", 0.0035, "foh", None, "safe"),  # the command filter
        ("lam12-delay05", 0.01, "foh", 0.45, "safe"),
        ("complex-spiral", 0.0035, "foh", None, "safe"),  # complex coefficients, kink
    ],
)
def test_model_reproduces_the_simulator(name, Ts, hold, dhat, implementation):
    es, ec, compared = model_errors(small(name, implementation), Ts, hold, dhat)
    assert compared >= 2
    assert es <= TOL and ec <= TOL, (es, ec)


@pytest.mark.parametrize("Ts,implementation", [(0.01, "paper"), (0.0035, "safe"), (0.0035, "paper")])
def test_diagonal_form_has_the_plant_form_spectrum(Ts, implementation):
    """LagLoop (sine eigenbasis) and ModeLoop (plant coordinates): the same closed-loop
    eigenvalues (above the delay line's round-off ring), for every angular class."""
    d = small("complex-spiral", implementation)
    loops = DesignLoops(d)
    timing = LoopTiming(d.delay.true, Ts, loops.K)
    filt = CommandFilterModel.of(d, 0.45, Ts, implementation)
    for f in ("u", "z"):
        fl = loops.field(f, 0.45)
        for j in fl.classes:
            a = np.linalg.eigvals(fl.mode_loop(j, timing, filt).closed)
            b = np.linalg.eigvals(LagLoop.build(fl, j, timing, filt).dense_closed())
            ring = 1e-13 ** (1.0 / timing.L)
            big_a, big_b = a[np.abs(a) > 1.2 * ring], b[np.abs(b) > 1.2 * ring]
            assert big_a.size == big_b.size
            if not big_a.size:
                continue
            gap = np.abs(big_a[:, None] - big_b[None, :])  # each eigenvalue has its twin
            assert max(gap.min(axis=0).max(), gap.min(axis=1).max()) <= 1e-9, (f, j)


def test_statespace_frequency_response_is_the_structured_loop_gain():
    """python-control's response of ModeLoop.statespace() (SISO real mode; the 2 x 2 real form of
    a complex one) equals -G(e^{j w Ts}) of the structured form."""
    for name, f in (("lam12-delay05", "u"), ("complex-spiral", "u")):
        d = small(name, "safe")
        loops = DesignLoops(d)
        Ts = 0.005
        timing = LoopTiming(d.delay.true, Ts, loops.K)
        filt = CommandFilterModel.of(d, 0.5, Ts, "safe")
        fl = loops.field(f, 0.5)
        ml, ll = fl.mode_loop(1, timing, filt), LagLoop.build(fl, 1, timing, filt)
        sys = ml.statespace(loop_gain=True)
        assert sys.dt == Ts
        w = np.linspace(0.3, np.pi / Ts - 0.3, 7)
        G = ll.loop_response(np.exp(1j * w * Ts))
        resp = sys(np.exp(1j * w * Ts))
        if ml.is_real:
            got = np.asarray(resp).ravel()
        else:  # the real form of a complex gain g: [[Re g, -Im g], [Im g, Re g]]
            got = resp[0, 0] + 1j * resp[1, 0]
        assert np.max(np.abs(got + G)) <= 1e-10 * np.max(np.abs(G)), name
        assert ml.is_real == (name == "lam12-delay05")


def test_delay_line_reads_its_samples_by_the_hold_taps():
    """DelayLine.value (vectorised and scalar) = sum of hold_taps weights x samples, zero before 0."""
    rng = np.random.default_rng(3)
    Ts = 0.01
    for hold in ("foh", "zoh"):
        line = DelayLine({"c": 2}, Ts, 40, hold)
        samples = rng.standard_normal((30, 2)) + 1j * rng.standard_normal((30, 2))
        for s in samples:
            line.push({"c": s})
        times = np.concatenate([rng.uniform(-0.05, 0.29, 50), np.arange(-3, 29) * Ts])
        vec = line.value("c", times)
        for t, v in zip(times, vec):
            ref = sum(w * (samples[k] if k >= 0 else 0.0) for k, w in hold_taps(t / Ts, hold))
            assert np.max(np.abs(line.value("c", float(t)) - ref)) <= 1e-15
            assert np.max(np.abs(v - ref)) <= 1e-15


def test_timing_taps_are_causal_and_sum_to_one():
    """Each node and each piece end reads weights summing to 1 on lags >= 0 (nodes >= 1); the
    kink splits the sample at delta = frac(D/Ts)."""
    for D, Ts, hold in ((0.5, 0.01, "foh"), (0.5, 0.0035, "foh"), (0.5, 0.0035, "zoh")):
        t = LoopTiming(D, Ts, 50, hold)
        for taps in t.nodes:
            assert min(i for i, _ in taps) >= 1 and sum(w for _, w in taps) == pytest.approx(1.0, abs=1e-15)
        lengths = [h for h, _, _ in t.pieces]
        assert sum(lengths) == pytest.approx(Ts, rel=1e-14)
        assert len(lengths) == (1 if abs(D / Ts - round(D / Ts)) < 1e-9 else 2)
        if len(lengths) == 2:
            assert lengths[0] / Ts == pytest.approx(D / Ts - np.floor(D / Ts), rel=1e-12)
