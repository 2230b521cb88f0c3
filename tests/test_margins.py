"""Margins with the loop broken at the actuator (toolkit.analysis.margins), checked on the closed
loop itself and against python-control.

* Gain margins: scaling the loop by each gain margin puts an eigenvalue of the closed loop on the
  unit circle (| |lambda| - 1 | <= 1e-6), for a real mode and for a complex one (full circle).
* Delay margin: the true delay D + i Ts (i the margin in samples) is stable and D + (i + 1) Ts is
  not: the crossing lies within one sample; the loop-delay margin likewise with extra samples at
  the actuator.
* python-control: the same phase margin (stability_margins on the frequency-response data) and
  disk margin (disk_margins of the StateSpace).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from support import load, variant

from toolkit.analysis.certificate import sampled_loop_certificate
from toolkit.analysis.loopmodel import CommandFilterModel, DesignLoops
from toolkit.analysis.margins import mode_margins
from toolkit.analysis.timing import LoopTiming

CASES = [  # design, field, mode, Ts, Dh, implementation
    ("lam12-delay05", "u", 0, 0.01, 0.5, "paper"),  # aligned, known delay
    ("lam12-delay05", "u", 0, 0.01, 0.45, "paper"),  # mismatched
    ("lam12-delay05", "u", 1, 0.01, 0.5, "safe"),
    ("complex-spiral", "u", 0, 0.01, 0.5, "paper"),  # complex coefficients: the whole circle
]


def _mode_loop(d, name, mode, Ts, dhat, impl, loops):
    timing = LoopTiming(d.delay.true, Ts, loops.K)
    return loops.field(name, dhat).mode_loop(mode, timing, CommandFilterModel.of(d, dhat, Ts, impl))


def _closed_with_loop_delay(ml, extra: int) -> np.ndarray:
    """The closed loop with `extra` samples of delay at the actuator (the command reaches the
    delay line `extra` samples later)."""
    n = ml.A.shape[0]
    if extra == 0:
        return ml.closed
    A = np.zeros((n + extra, n + extra), dtype=complex)
    A[:n, :n] = ml.A
    A[:n, n + extra - 1] = ml.B[:, 0]
    A[n + 1 :, n : n + extra - 1] = np.eye(extra - 1)
    A[n, :n] = ml.C[0]
    return A


@pytest.mark.parametrize("name,field,mode,Ts,dhat,impl", CASES)
def test_gain_margins_put_an_eigenvalue_on_the_unit_circle(name, field, mode, Ts, dhat, impl):
    d = load(name)
    loops = DesignLoops(d)
    m = mode_margins(d, field, mode, sample_time=Ts, dhat=dhat, implementation=impl, loops=loops, true_delay=False)
    assert len(m.gain_margins) >= 2 and m.gain_margin_lower < 1 < m.gain_margin_upper
    ml = _mode_loop(d, field, mode, Ts, dhat, impl, loops)
    for k, _ in m.gain_margins:
        ev = np.linalg.eigvals(ml.A + k * (ml.B @ ml.C))
        assert np.min(np.abs(np.abs(ev) - 1.0)) <= 1e-6, k
    # and the loop-delay margin: floor(Delta) extra samples keep it stable, ceil(Delta) do not
    lo = math.floor(m.loop_delay_margin)
    r = [float(np.max(np.abs(np.linalg.eigvals(_closed_with_loop_delay(ml, i))))) for i in (lo, lo + 1)]
    assert r[0] < 1.0 <= r[1], (m.loop_delay_margin, r)


@pytest.mark.parametrize("name,Ts,dhat,impl", [("lam12-delay05", 0.01, 0.5, "paper"), ("lam12-delay05", 0.01, 0.45, "safe")])
def test_delay_margin_crossing_lies_within_one_sample(name, Ts, dhat, impl):
    d = load(name)
    loops = DesignLoops(d)
    m = mode_margins(d, "u", 0, sample_time=Ts, dhat=dhat, implementation=impl, loops=loops)
    i = m.delay_margin_samples
    assert 0 <= i < round(d.delay.true / Ts) and m.delay_margin == pytest.approx(i * Ts)
    cert = lambda extra: sampled_loop_certificate(d, d.delay.true + extra * Ts, dhat, Ts, impl, loops=loops,
                                                  fields=("u",))
    assert cert(i).stable and not cert(i + 1).stable


@pytest.mark.parametrize("mode,dhat,impl", [(0, 0.5, "paper"), (0, 0.45, "paper"), (1, 0.5, "safe")])
def test_margins_agree_with_python_control(mode, dhat, impl):
    d = load("lam12-delay05")
    m = mode_margins(d, "u", mode, dhat=dhat, implementation=impl, true_delay=False)
    pc = m.python_control
    frd = pc["stability_margins_frd"]
    assert frd["phase_degrees"] == pytest.approx(m.phase_margin, rel=1e-6)
    assert math.isinf(frd["gain"])  # it misses the crossings at w = 0 and pi/Ts (module docstring)
    assert all(w in (0.0, pytest.approx(math.pi / 0.01)) for _, w in m.gain_margins)
    disk = pc["disk_margins"]  # on a sub-grid of ours: its alpha is never below ours
    assert m.disk_margin <= disk["alpha"] * (1 + 1e-12)
    assert disk["alpha"] == pytest.approx(m.disk_margin, rel=1e-5)
    assert disk["gain_db"] == pytest.approx(m.disk_gain_margin_db, rel=1e-4)
    assert disk["phase_degrees"] == pytest.approx(m.disk_phase_margin, rel=1e-4)


def test_complex_mode_uses_the_whole_circle():
    """A complex-coefficient mode's loop is not real: its crossings come from the whole circle
    (w < 0 too) and python-control's SISO margins are not called for it."""
    d = variant("complex-spiral", grid={"M": 21, "N": 8})
    m = mode_margins(d, "u", 0, implementation="paper", true_delay=False)
    assert any(w < 0 for _, w in m.gain_margins) or m.phase_crossover < 0
    assert m.python_control == {}
    assert 0 < m.disk_margin < 2
