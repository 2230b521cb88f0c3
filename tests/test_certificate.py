"""The spectral certificate (toolkit.sampled_loop_certificate), two ways.

* Against the dense eigen-solve of the same loops on small cases (every class, paper and safe,
  aligned and not, ZOH, complex coefficients): the radii agree to 1e-9.
* Against simulation: the predicted decay rate -ln(r)/Ts matches the simulated L2 error's rate
  within 5 % at the known delay and at a mismatched fixed Dh on shipped designs, and "stable"
  agrees with "the simulation decays" on loops of both kinds, the unstable Ts = D/(10K)
  paper-quadrature loop among them.  The fit windows are late: the loop is strongly non-normal
  (hundreds of eigenvalues within 1 % of r at Ts = 1 ms), so early windows see transients that
  grow faster than the modulus (docs/robustness.md §3).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from support import load, variant

import toolkit
from toolkit.analysis.certificate import excited_modes, sampled_loop_certificate
from toolkit.analysis.lagloop import LagLoop
from toolkit.analysis.loopmodel import CommandFilterModel, DesignLoops
from toolkit.analysis.timing import LoopTiming
from toolkit.exceptions import AnalysisError
from toolkit.sim.loop import simulate
from toolkit.sim.options import SimulationOptions


def small(name: str, implementation: str = "paper", **grid):
    return variant(name, grid={"M": 21, "N": 8, **grid}, control={"implementation": implementation})


@pytest.mark.parametrize(
    "name,Ts,hold,dhat,implementation",
    [
        ("lam12-delay05", 0.01, "foh", 0.5, "paper"),
        ("lam12-delay05", 0.0035, "foh", 0.5, "paper"),
        ("lam12-delay05", 0.005, "zoh", 0.45, "paper"),
        ("lam12-delay05", 0.0035, "foh", 0.5, "safe"),
        ("complex-spiral", 0.004, "foh", 0.6, "safe"),
        ("lam10-delay2", 0.02, "foh", 2.0, "paper"),
    ],
)
def test_certificate_equals_the_dense_eigenvalues(name, Ts, hold, dhat, implementation):
    d = small(name, implementation)
    cert = sampled_loop_certificate(d, dhat=dhat, sample_time=Ts, hold=hold, all_modes=True, rtol=1e-11)
    loops = DesignLoops(d)
    timing = LoopTiming(d.delay.true, Ts, loops.K, hold)
    filt = CommandFilterModel.of(d, dhat, Ts, implementation)
    ring = 1e-13 ** (1.0 / timing.L)
    worst = 0.0
    for f, n, r, solved in cert.modes:
        assert solved
        ev = np.linalg.eigvals(LagLoop.build(loops.field(f, dhat), n, timing, filt).dense_closed())
        dense = float(np.max(np.abs(ev)))
        if dense > 1.05 * ring:  # below the delay line's round-off ring both are noise
            worst = max(worst, abs(r - dense) / dense)
            if r == cert.spectral_radius:
                assert cert.root is not None and np.min(np.abs(ev - cert.root)) <= 1e-8
    assert worst <= 1e-9, worst
    fast = sampled_loop_certificate(d, dhat=dhat, sample_time=Ts, hold=hold)  # the pruned one
    assert fast.spectral_radius == pytest.approx(cert.spectral_radius, rel=1e-6)
    assert fast.worst[0] in ("u", "z") and fast.stable == (cert.spectral_radius < 1)


def _l2_rate(t, e, t0, t1) -> float:
    """The least-squares slope of -ln e on [t0, t1], over the values above the round-off floor."""
    ok = (t >= t0) & (t <= t1) & np.isfinite(e) & (e > 1e-12 * e[0])
    assert ok.sum() >= 5, "the window lies in the round-off floor"
    slope = np.polyfit(t[ok], np.log(e[ok]), 1)[0]
    return -float(slope)


RATE_CASES = [
    # shipped design, Ts, fixed Dh, implementation, t_end, fit window
    ("lam12-delay05", 0.01, 0.5, "paper", 3.0, (1.5, 3.0)),  # known delay, aligned
    ("lam12-delay05", 0.01, 0.45, "paper", 6.0, (3.0, 6.0)),  # mismatched fixed Dh
    ("lam10-delay2", 0.04, 2.0, "paper", 5.0, (3.0, 5.0)),
    ("lam12-delay05", 0.005, 0.5, "safe", 4.5, (1.5, 4.5)),  # the safe law at D/(2K)
]


@pytest.mark.parametrize("name,Ts,dhat,implementation,t_end,window", RATE_CASES)
def test_predicted_rate_matches_the_simulated_l2_rate(name, Ts, dhat, implementation, t_end, window):
    d = variant(name, control={"implementation": implementation})
    cert = sampled_loop_certificate(d, dhat=dhat, sample_time=Ts, all_modes=True, rtol=1e-9)
    predicted = -math.log(cert.radius_over(excited_modes(d))) / Ts
    res = simulate(d, SimulationOptions(adapt=False, dhat=dhat, sample_time=Ts, t_end=t_end, compiled=False,
                                        output_interval=t_end, divergence_factor=1e30))
    simulated = _l2_rate(res.t, res.error_total, *window)
    assert abs(simulated - predicted) <= 0.05 * abs(predicted), (predicted, simulated)


@pytest.mark.parametrize(
    "Ts,implementation,expect_stable,t_end,window",
    [
        pytest.param(0.001, "paper", False, 4.5, (2.5, 4.5), marks=pytest.mark.slow),  # the loop: D/(10K)
        pytest.param(0.001, "safe", True, 3.0, (1.5, 3.0), marks=pytest.mark.slow),
        (0.005, "paper", False, 6.0, (3.0, 6.0)),  # D/(2K)
        (0.005, "safe", True, 3.0, (1.5, 3.0)),
        (0.01, "paper", True, 3.0, (1.5, 3.0)),  # aligned
    ],
)
def test_stable_agrees_with_the_simulation_decaying(Ts, implementation, expect_stable, t_end, window):
    """The certificate's verdict and the sign of the simulated L2 error's late rate agree (and
    the verdict is the expected one): the issue's lam-12 design (D = 0.5, K = 50) on a 21 x 8
    network, both fields."""
    d = small("lam12-delay05", implementation)
    cert = sampled_loop_certificate(d, sample_time=Ts)
    assert cert.stable == expect_stable and cert.resolved
    res = simulate(d, SimulationOptions(adapt=False, dhat=0.5, sample_time=Ts, t_end=t_end, compiled=False,
                                        output_interval=t_end, divergence_factor=1e30))
    late = _l2_rate(res.t, res.error_total, *window)
    assert (late > 0) == cert.stable, (cert.decay_rate, late)


def test_bad_points_name_the_argument():
    d = load("lam12-delay05")
    for kwargs, key in (({"dhat": 1.5}, "dhat"), ({"delay": 0.2}, "delay"), ({"sample_time": 0.2}, "sample_time"),
                        ({"implementation": "fast"}, "implementation"), ({"delay": -1.0}, "delay")):
        with pytest.raises(AnalysisError, match=f"^{key}"):
            toolkit.sampled_loop_certificate(d, **kwargs)


def test_certificate_to_dict_is_plain_and_public():
    c = toolkit.sampled_loop_certificate(small("lam12-delay05"), sample_time=0.005)
    d = c.to_dict()
    assert set(d) >= {"delay", "dhat", "stable", "spectral_radius", "decay_rate", "worst"}
    assert d["decay_rate"] == pytest.approx(-math.log(d["spectral_radius"]) / 0.005)
    assert d["worst"] == {"field": c.worst[0], "mode": c.worst[1]}
    with pytest.raises(AttributeError):
        c.spectral_radius = 0.5  # frozen


def test_port_reproduces_the_prototypes_results(root):
    """The layered package against the research prototype's recorded results (an earlier,
    independent run on the flat-layout toolkit, tests/data/prototype15.json): the same spectral
    radii (paper quadrature, known and mismatched Dh, aligned to D/(10K)) and margins."""
    ref = json.loads((root / "tests" / "data" / "prototype15.json").read_text())
    loops = {}
    for case in ref["radius"]:
        d = variant(case["design"], control={"implementation": "paper"})
        lp = loops.setdefault(case["design"], DesignLoops(d))
        c = sampled_loop_certificate(d, dhat=case["dhat"], sample_time=case["sample_time"], loops=lp)
        tol = max(1e-7, c.radius_error / c.spectral_radius)  # lam10 aligned: round-off 3e-7 (chi at |z| = 0.67)
        assert c.spectral_radius == pytest.approx(case["spectral_radius"], rel=tol), case
        assert list(c.worst) == case["worst"]
    for case in ref["margins"]:
        d = variant(case["design"], control={"implementation": "paper"})
        # the prototype's true-delay margin is of the one mode; ours of the field's every mode: they
        # agree where the mode is the field's worst (lam-12, n = 0; two cases, the scan is the cost)
        true_delay = case["design"] == "lam12-delay05" and case["mode"] == 0
        m = toolkit.mode_margins(d, case["field"], case["mode"], dhat=case["dhat"], sample_time=case["sample_time"],
                                 loops=loops[case["design"]], true_delay=true_delay)
        assert sorted(k for k, _ in m.gain_margins) == pytest.approx(case["gain_margins"], rel=1e-7)
        assert m.phase_margin == pytest.approx(case["phase_margin"], rel=1e-7)
        assert m.disk_margin == pytest.approx(case["disk_margin"], rel=1e-6)
        assert m.loop_delay_margin == pytest.approx(case["loop_delay_margin"], rel=1e-7)
        assert not true_delay or m.delay_margin_samples == case["delay_margin_samples"]
