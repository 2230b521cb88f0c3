"""The closed loop: delay line, known-delay exactness (h = 0), the Lyapunov identity with frozen Dh,
the projection, network-exact versus continuum kernels, backend agreement, outputs and the CLI."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from support import ROOT

from toolkit.control.operators import mass_matrix as _mass_matrix
from toolkit.control.update import projection
from toolkit.exceptions import DelayError, DesignError, SimulationError
from toolkit.model.design import GridSpec
from toolkit.model.loader import load_design, parse_design
from toolkit.sim.delay import DelayLine
from toolkit.sim.loop import mass_matrices, simulate
from toolkit.sim.options import SimulationOptions, prepare_design

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


SMALL = """
name = "small"
[delay]
true = {D}
lower = 0.1
upper = 0.4
initial_estimate = 0.3
[adaptation]
rho = {rho}
estimate = "{estimate}"
law = "paper"
[u]
lam = {lam}
beta = 0.5
f = {{ "1" = 1 }}
g = {{ "1" = 1 }}
[u.initial]
lam = 10
beta = 0
f = {{ "1" = -1, "-2" = 1 }}
g = {{ "1" = 1, "-2" = -1 }}
[z]
lam = 12
beta = 0.5
f = {{}}
g = {{ "0" = 1.3 }}
[z.initial]
lam = 10
beta = 0
f = {{ "0" = -1.9 }}
g = {{ "0" = 1.9 }}
[grid]
M = 11
N = 8
tolerance = 1e-12
actuator_nodes = {nodes}
[simulation]
t_end = {t_end}
sample_time = {Ts}
[control]
implementation = "{implementation}"
"""


def small(D=0.2, Ts=0.01, t_end=0.6, rho=0.05, estimate="shared", lam=14, nodes=None, text=False,
          implementation="paper"):
    """An 11 x 8 network (lam' = 13.94 for u); by default the actuator grid is aligned, D/K = Ts,
    and the law is the paper's (these tests check its theory: h, P1, the Lyapunov identity; the
    safe implementation is checked in tests/test_loopmodel.py, test_certificate.py, test_safe.py)."""
    nodes = nodes if nodes is not None else round(D / Ts) + 1
    src = SMALL.format(D=D, Ts=Ts, t_end=t_end, rho=rho, estimate=estimate, lam=lam, nodes=nodes,
                       implementation=implementation)
    return src if text else parse_design(tomllib.loads(src))


def _fast(**kw):
    return SimulationOptions(compiled=False, **kw)


# ------------------------------------------------------------------------------------ delay line


def test_delay_line_holds_and_is_causal():
    line = DelayLine({"a": 2}, 0.1, 10, "foh")
    line.push({"a": [1.0, 2.0]})
    line.push({"a": [3.0, 6.0]})
    assert np.allclose(line.value("a", -0.25), 0)
    assert np.allclose(line.value("a", -0.05), [0.5, 1.0])  # the ramp from the pre-switch 0 to S_0
    assert np.allclose(line.value("a", 0.05), [2.0, 4.0])
    assert np.allclose(line.value("a", 0.1), [3.0, 6.0])
    with pytest.raises(DelayError):
        line.value("a", 0.15)  # needs S_2
    zoh = DelayLine({"a": 1}, 0.1, 10, "zoh")
    zoh.push({"a": [1.0]})
    assert np.allclose(zoh.value("a", [-0.01, 0.0, 0.09]), [[0], [1], [1]])
    w0, w1 = zoh.segment("a", 0.02, 0.08)
    assert np.allclose(w0, w1)


def test_breakpoints_split_at_the_kinks_of_the_delayed_hold():
    line = DelayLine({"a": 1}, 0.01, 10)
    assert line.breakpoints(0.5, 0.51, 0.2) == [0.5, 0.51]  # D/Ts integer: kinks at the ends
    cuts = line.breakpoints(0.5, 0.51, 0.2053)
    assert len(cuts) == 3 and abs(cuts[1] - 0.5053) < 1e-12


def test_actuator_state_reads_the_samples_on_an_aligned_grid():
    line = DelayLine({"a": 1}, 0.01, 100)
    for k in range(30):
        line.push({"a": [float(k)]})
    vt = line.actuator_state("a", 0.29, 0.2, 20)  # nodes at t - D + j Ts = samples 9 + j
    assert np.allclose(vt[:, 0], 9 + np.arange(20))


def test_mass_matrices_are_the_controllers_and_exact():
    M0, M1 = mass_matrices(7)
    assert np.allclose(M1, _mass_matrix(7), atol=1e-15)
    s = np.linspace(0, 1, 8)
    f, g = 1 + s, 2 - s  # linear: exact integrals
    assert abs(f @ M0 @ g - (2 + 1 / 2 - 1 / 3)) < 1e-14  # int (1+s)(2-s) ds
    assert abs(f @ M1 @ g - (2 + 3 / 2 - 0 - 1 / 4)) < 1e-14  # int (1+s)^2 (2-s) ds


# ------------------------------------------------------------------------------------ options


def test_bad_options_name_the_field():
    d = small()
    with pytest.raises(SimulationError, match="^dhat"):
        prepare_design(d, SimulationOptions(dhat=5.0))
    with pytest.raises(SimulationError, match="^backend"):
        prepare_design(d, SimulationOptions(backend="rk4"))
    with pytest.raises(DesignError, match="simulation.sample_time"):
        prepare_design(d, SimulationOptions(sample_time=0.2))
    with pytest.raises(DesignError, match="grid.actuator_nodes"):
        small(nodes=41)  # D/K = 0.005 < Ts: the loader's rule
    with pytest.raises(SimulationError, match="grid.actuator_nodes"):
        prepare_design(small(), SimulationOptions(sample_time=0.02))  # D/K = 0.01 < the overriding Ts
    with pytest.raises(SimulationError, match="^implementation"):
        prepare_design(d, SimulationOptions(implementation="fast"))


# ------------------------------------------------------------------------------------ known delay


@pytest.mark.parametrize("backend", ["exact", "casadi"])
def test_steady_state_is_conserved_in_closed_loop(backend):
    """Start at the target formation with zero actuator state and Dh = D: nothing moves (both
    backends step the angular modes of the error about the formation, so the controller's reading
    of the formation is what is tested here; CVODES on the positions: tests/test_plant.py)."""
    d = small(t_end=0.5)
    d = d.replace(u=type(d.u)(d.u.name, True, d.u.target, d.u.target),
                  z=type(d.z)(d.z.name, False, d.z.target, d.z.target))
    r = simulate(d, _fast(dhat=d.delay.true, backend=backend))
    assert not r.diverged
    assert np.max(r.error_max) <= 1e-12
    assert np.max(np.abs(r.U["u"])) <= 1e-12 and np.max(np.abs(r.U["z"])) <= 1e-12


def test_known_delay_makes_h_vanish_after_one_delay():
    """Dh = D, FOH, D/K = Ts: the loop is its target system at the nodes, so h = 0 for t >= D."""
    d = small(t_end=1.0)
    r = simulate(d, _fast(dhat=d.delay.true, diagnostics=True))
    h = np.sqrt(r.diagnostics["h_norm2"])  # (t, field)
    before = np.nanmax(h[r.t < d.delay.true - 1e-9], axis=0)
    after = np.nanmax(h[r.t >= d.delay.true - 1e-9], axis=0)
    assert np.all(before > 1.0)
    assert np.all(after <= 1e-6 * before)
    assert np.nanmax(r.diagnostics["p1_forms"]) <= 1e-9  # P1 in plant and in target form agree
    assert r.error_total[-1] < 1e-2 * r.error_total[0]


def test_known_delay_with_zoh_is_not_exact():
    """The same loop with a zero-order hold: the controller's piecewise-linear reading of vartheta
    is no longer exact, h stays visibly non-zero (why FOH is the default)."""
    d = small(t_end=0.4)
    r = simulate(d, _fast(dhat=d.delay.true, hold="zoh", diagnostics=True))
    h = np.sqrt(r.diagnostics["h_norm2"])
    before = np.nanmax(h[r.t < d.delay.true - 1e-9], axis=0)
    after = np.nanmax(h[r.t >= d.delay.true - 1e-9], axis=0)
    assert np.all(after > 1e-4 * before)


# ------------------------------------------------------------------------------------ Lyapunov


def _identity_residual(Ts):
    """Trapezoid residual of d/dt[D int (1+s)|h|^2] = -||h(0)||^2 - ||h||^2 + (D - Dh) tau per
    sample interval, relative to max|RHS| Ts; also the residual without the tau term."""
    D, Dh = 0.2, 0.25
    d = small(D=D, Ts=Ts, t_end=0.8)
    r = simulate(d, _fast(dhat=Dh, diagnostics=True))
    g = r.diagnostics
    ok = ~np.isnan(g["h_norm2"][:, 0])
    V = D * g["h_weighted_norm2"][ok]
    drain = -g["h0_norm2"][ok] - g["h_norm2"][ok]
    rhs = drain + (D - Dh) * g["tau"][ok]
    t = r.t[ok]
    tm = 0.5 * (t[1:] + t[:-1])
    scale = Ts * np.max(np.abs(rhs), axis=0)
    res = np.abs((V[1:] - V[:-1]) - Ts * (rhs[1:] + rhs[:-1]) / 2) / scale
    wrong = np.abs((V[1:] - V[:-1]) - Ts * (drain[1:] + drain[:-1]) / 2) / scale
    # where the delayed input switches on (t = D - Ts), the network's boundary-layer modes
    # (rates ~ 4/h^2 = 400/s > 1/Ts) are not resolved by the samples; their trace leaves at 2D
    smooth = ~(((tm > D - 2 * Ts) & (tm < D + 10 * Ts)) | (np.abs(tm - 2 * D) < 3 * Ts))
    return res[smooth], wrong[smooth], D


def test_lyapunov_identity_with_frozen_dhat():
    """The identity holds to O(Ts^2): tolerance (Ts/D)^2, the order of both the trapezoid rule in time
    and the piecewise-linear quadrature on the aligned actuator grid (Delta s = Ts/D)."""
    worst = {}
    for Ts in (0.01, 0.005):
        res, wrong, D = _identity_residual(Ts)
        worst[Ts] = res.max()
        assert worst[Ts] <= (Ts / D) ** 2
        assert np.max(wrong) > 100 * (Ts / D) ** 2  # the (D - Dh) tau term matters
    assert worst[0.005] < worst[0.01]


# ------------------------------------------------------------------------------------ projection


def test_projection_switches_at_both_bounds():
    lo, hi = 0.1, 0.4
    assert float(projection(hi, 2.0, lo, hi)) == 0.0
    assert float(projection(hi, -2.0, lo, hi)) == -2.0
    assert float(projection(lo, -2.0, lo, hi)) == 0.0
    assert float(projection(lo, 2.0, lo, hi)) == 2.0
    assert float(projection(0.2, 2.0, lo, hi)) == 2.0


# The step of the update law against tau, at the bounds and inside, in the controller and in the
# simulated record: tests/test_update_step.py.


# ------------------------------------------------------------------------------------ adaptation


@pytest.mark.slow
def test_adaptive_loop_regulates_and_the_estimate_settles_inside():
    """lam10-delay2 (D = 2, Dh(0) = 4, rho = 0.05; its 51 rings, K = 50, Ts = 0.04) on N = 16
    agents around, 40 s, adaptive: the tracking error falls by >= 1e5, the update law's
    bang-bang phase (Dh at its bounds) ends within the first half, after which Dh stays strictly
    inside [D_lo, D_hi] and settles (it need not settle at D: regulation, not convergence).  The
    law as printed, implemented as printed (this is its theory's test; the normalised law and the
    safe implementation on this design: docs/verification.md)."""
    d = load_design(ROOT / "designs" / "lam10-delay2.toml")
    d = d.replace(grid=GridSpec(d.grid.M, 16, d.grid.tolerance, d.grid.actuator_nodes))
    r = simulate(d, _fast(law="paper", implementation="paper"))
    dl = d.delay
    assert not r.diverged and r.error_total[-1] <= 1e-5 * r.error_total[0], (r.error_total[0], r.error_total[-1])
    dh = r.dhat[:, 0]
    at_bound = np.flatnonzero((dh <= dl.lower) | (dh >= dl.upper))
    last = r.t[at_bound[-1]]
    assert 0 < last <= r.t[-1] / 2
    after = dh[r.t > last]
    assert np.all((after > dl.lower) & (after < dl.upper))
    late = dh[r.t >= 0.75 * r.t[-1]]
    assert np.ptp(late) <= 1e-3 * np.mean(late)


# ------------------------------------------------------------------------------------ kernels


def test_network_kernels_stabilise_where_continuum_kernels_do_not():
    """M = 51 rings, lam' = 14, D = 2 known, aligned grid (Ts = D/K = 0.04): the continuum kernels'
    eigenvalue error, amplified by the predictor, makes the loop diverge; network-exact kernels
    regulate."""
    import dataclasses

    d = load_design(ROOT / "designs" / "lam10-delay2.toml")
    lam14 = lambda f: dataclasses.replace(f, target=dataclasses.replace(f.target, lam=14 + 0j))
    d = d.replace(grid=GridSpec(51, 8, 1e-12, 51), u=lam14(d.u), z=lam14(d.z))
    runs = {k: simulate(d, _fast(kernels=k, dhat=2.0, t_end=12.0, sample_time=0.04)) for k in ("network", "continuum")}
    net, cont = runs["network"], runs["continuum"]
    assert not net.diverged and net.error_total[-1] < 1e-6 * net.error_total[0]
    grow = cont.diverged or cont.error_total[-1] > 10 * cont.error_total[0]
    assert grow, cont.to_dict()


# ------------------------------------------------------------------------------------ backends


def test_backends_agree_on_the_full_grid():
    """exact vs casadi (CVODES, rtol 1e-10), 51 x 50, both fields, 2 s with the delayed input acting
    for the last second (lam14-delay1, Dh = D): relative 1e-6 in every position and command."""
    d = load_design(ROOT / "designs" / "lam14-delay1.toml")
    opts = SimulationOptions(dhat=d.delay.true, t_end=2.0, output_interval=0.05)
    a = simulate(d, opts)
    c = simulate(d, opts.replace(backend="casadi"))
    for k in "xyz":
        assert np.max(np.abs(a.frames[k] - c.frames[k])) <= 1e-6 * np.max(np.abs(a.frames[k]))
    for f in ("u", "z"):
        assert np.max(np.abs(a.U[f] - c.U[f])) <= 1e-6 * np.max(np.abs(a.U[f]))


@pytest.mark.parametrize("hold", ["foh", "zoh"])
def test_kinks_inside_a_sample_are_split_exactly(hold):
    """D/Ts not an integer: the delayed hold kinks (FOH) or jumps (ZOH) inside every sample
    interval; the exact backend splits there and agrees with CVODES."""
    d = small(D=0.2053, t_end=0.5, nodes=11)
    opts = _fast(dhat=0.2, hold=hold, output_interval=0.01)
    a = simulate(d, opts)
    c = simulate(d, opts.replace(backend="casadi"))
    for k in "xyz":
        assert np.max(np.abs(a.frames[k] - c.frames[k])) <= 1e-7 * np.max(np.abs(a.frames[k]))


# ------------------------------------------------------------------------------------ divergence, outputs, CLI


def test_divergence_stops_the_run_without_nan():
    d = small(t_end=1.0)
    r = simulate(d, _fast(dhat=0.4, divergence_factor=3.0))  # bound 3 (|e(0)| + 1), reached open loop
    assert r.diverged and r.diverged_at is not None and r.t[-1] == pytest.approx(r.diverged_at)
    for arr in (r.error_max, r.error_total, r.dhat, r.frames["x"], r.U["u"]):
        assert np.all(np.isfinite(arr))
    s = r.to_dict()
    assert s["diverged"] and s["diverged_at"] == pytest.approx(r.diverged_at)


def _cli():
    from toolkit.cli.simulate import simulate as command

    return command


def test_cli_writes_outputs_and_summary(tmp_path):
    import xarray as xr

    design = tmp_path / "small.toml"
    design.write_text(small(t_end=0.3, text=True))
    out = tmp_path / "run"
    res = CliRunner().invoke(_cli(), [str(design), "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    keys = {"diverged", "diverged_at", "t_end", "dhat_final", "dhat_min", "dhat_max", "error_initial",
            "error_final", "error_ratio", "peak_state", "wall_time_s", "backend", "kernels"}
    assert keys <= set(summary) and summary["companion"]["dhat_fixed"] == 0.3
    ds = xr.open_dataset(out / "trajectory.nc")
    assert {"t", "t_frame", "s", "theta"} <= set(ds.dims)
    assert ds["x"].dims == ("t_frame", "s", "theta") and ds["Dh"].sizes["t"] == summary["samples"]
    for png in summary["files"]["figures"]:
        assert (out / png).stat().st_size > 10_000
    assert not [p for p in out.iterdir() if p.name.startswith(".partial")]


def test_cli_bad_input_is_one_line_and_writes_nothing(tmp_path):
    design = tmp_path / "small.toml"
    design.write_text(small(t_end=0.3, text=True))
    out = tmp_path / "run"
    for args, field in ((["--dhat", "9"], "dhat"), (["--backend", "rk4"], "backend"),
                        (["--sample-time", "0.5"], "simulation.sample_time")):
        res = CliRunner().invoke(_cli(), [str(design), "--out", str(out), "--quiet", *args])
        assert res.exit_code == 2
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and field in lines[0]
        assert not out.exists()
    bad = tmp_path / "bad.toml"
    bad.write_text(small(text=True).replace("rho = 0.05", "rho = 2"))
    res = CliRunner().invoke(_cli(), [str(bad), "--out", str(out), "--quiet"])
    assert res.exit_code == 2 and "adaptation.rho" in res.output and not out.exists()


def test_cli_divergence_exits_3_with_a_summary(tmp_path):
    design = tmp_path / "unstable.toml"
    design.write_text(small(t_end=3.0, lam=40, text=True))  # lam' = 39.9: beyond what the loop survives
    out = tmp_path / "run"
    res = CliRunner().invoke(_cli(), [str(design), "--out", str(out), "--quiet", "--no-compare"])
    assert res.exit_code == 3, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["diverged"] is True and summary["diverged_at"] is not None
    assert (out / "formation.png").exists()
