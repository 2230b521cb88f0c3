"""The paths users meet that the other files do not walk: the simulator's three ways of
diverging (a non-finite agent state, a controller overflow, a failed plant step) and the CLI's
`diverged:` line; the simulate options and their bad values; codegen --force and --function;
gains' exit 2 on a design the proof cannot use."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr
from click.testing import CliRunner
from support import ROOT
from test_simulate import small

from toolkit.cli.codegen import codegen as codegen_cli
from toolkit.cli.gains import gains as gains_cli
from toolkit.cli.simulate import simulate as simulate_cli
from toolkit.exceptions import NumericalOverflow
from toolkit.sim import loop
from toolkit.sim.loop import simulate
from toolkit.sim.options import SimulationOptions
from toolkit.sim.stepper import BoundStep

# ------------------------------------------------------------------------------ divergence


def _fast(**kw):
    return SimulationOptions(compiled=False, **kw)


def _records_are_finite(r):
    for arr in (r.t, r.dhat, r.tau, r.error_max, r.error_total, r.U["u"], r.frames["x"]):
        assert np.all(np.isfinite(arr))


def test_non_finite_agent_state_stops_the_run(monkeypatch):
    """The plant hands back NaN from t = 0.05 s on: the run stops at that sample, says why, and
    keeps a finite record up to the sample before."""
    real = loop.make_backend

    def poisoned(*args, **kwargs):
        plant = real(*args, **kwargs)
        positions, calls = plant.positions, {"n": 0}

        def positions_then_nan(name):
            calls["n"] += 1
            p = positions(name)
            return p * np.nan if calls["n"] > 2 * 5 else p  # two fields per sample: 5 samples

        plant.positions = positions_then_nan
        return plant

    monkeypatch.setattr(loop, "make_backend", poisoned)
    r = simulate(small(t_end=0.3), _fast())
    assert r.diverged and r.message.startswith("non-finite agent state at t = 0.05")
    assert r.diverged_at == pytest.approx(0.05) and len(r.t) == 5 and r.t[-1] == pytest.approx(0.04)
    _records_are_finite(r)


def test_controller_overflow_stops_the_run(monkeypatch):
    """NumericalOverflow from the controller at the 4th sample: the run stops, names it, and
    keeps the samples that have a command (3)."""
    real, calls = BoundStep.__call__, {"n": 0}

    def overflow_at_4th(self, *args):
        calls["n"] += 1
        if calls["n"] == 4:
            raise NumericalOverflow("controller output U is not finite (kernels beyond double precision?)")
        return real(self, *args)

    monkeypatch.setattr(BoundStep, "__call__", overflow_at_4th)
    r = simulate(small(t_end=0.3), _fast())
    assert r.diverged and r.message.startswith("controller overflow at t = 0.03 s: controller output U")
    assert r.diverged_at == pytest.approx(0.03) and len(r.t) == 3
    _records_are_finite(r)


def test_failed_plant_step_stops_the_run(monkeypatch):
    """The plant's integration raises (FloatingPointError) on the step after t = 0.02 s."""
    real = loop._advance

    def fails_after(plant, line, ta, tb, D):
        if ta >= 0.02 - 1e-12:
            raise FloatingPointError("overflow in the matrix exponential")
        real(plant, line, ta, tb, D)

    monkeypatch.setattr(loop, "_advance", fails_after)
    r = simulate(small(t_end=0.3), _fast())
    assert r.diverged and r.message == "plant integration failed after t = 0.02 s: overflow in the matrix exponential"
    assert len(r.t) == 3
    _records_are_finite(r)


# ------------------------------------------------------------------------------ simulate options


@pytest.fixture(scope="module")
def small_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("design") / "small.toml"
    path.write_text(small(t_end=0.3, text=True))
    return path


def _simulate(small_file, out, *args):
    return CliRunner().invoke(simulate_cli, [str(small_file), "--out", str(out), "--quiet", *args])


def test_frozen_estimate_other_kernels_hold_no_figures_and_the_companion(small_file, tmp_path):
    out = tmp_path / "run"
    res = _simulate(small_file, out, "--no-adapt", "--kernels", "continuum", "--hold", "zoh", "--no-figures")
    assert res.exit_code == 0, res.output
    s = json.loads((out / "summary.json").read_text())
    assert (s["adapt"], s["kernels"], s["hold"]) == (False, "continuum", "zoh")
    assert s["dhat_min"] == s["dhat_max"] == s["dhat_final"] == 0.3
    assert not s["files"].get("figures") and not list(out.glob("*.png"))
    comp = xr.open_dataset(out / s["files"]["companion"])
    assert s["files"]["companion"] == "companion.nc" and np.all(comp["Dh"].values == 0.3)
    assert comp["Dh"].sizes["t"] == s["samples"]


def test_separate_estimates_and_no_companion(small_file, tmp_path):
    out = tmp_path / "run"
    res = _simulate(small_file, out, "--estimate", "separate", "--no-compare", "--no-figures")
    assert res.exit_code == 0, res.output
    s = json.loads((out / "summary.json").read_text())
    assert s["estimate"] == "separate" and "companion" not in s["files"] and not (out / "companion.nc").exists()
    dh = xr.open_dataset(out / "trajectory.nc")["Dh"].values
    assert not np.array_equal(dh[:, 0], dh[:, 1])


def test_divergence_factor_and_the_diverged_line(small_file, tmp_path):
    """A bound of 1.01 (|e(0)| + 1) is crossed in the transient: exit 3, the summary and one
    `diverged:` line on stderr with the message."""
    out = tmp_path / "run"
    res = _simulate(small_file, out, "--divergence-factor", "1.01", "--no-compare", "--no-figures")
    assert res.exit_code == 3, res.output
    s = json.loads((out / "summary.json").read_text())
    assert s["diverged"] and s["message"].startswith("tracking error")
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert lines == [f"diverged: {s['message']}"]


@pytest.mark.parametrize(
    "args,key",
    [
        (["--kernels", "exactish"], "kernels"),
        (["--hold", "soh"], "hold"),
        (["--estimate", "both"], "estimate"),
        (["--divergence-factor", "0.5"], "divergence_factor"),
        (["--t-end", "-1"], "t_end"),
        (["--output-interval", "0"], "output_interval"),
    ],
)
def test_bad_option_values_exit_2_naming_the_option(small_file, tmp_path, args, key):
    out = tmp_path / "run"
    res = _simulate(small_file, out, *args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and f": {key}:" in lines[0], lines
    assert not out.exists()


# ------------------------------------------------------------------------------ codegen, gains


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory):
    head, rest = (ROOT / "designs" / "complex-spiral.toml").read_text().split("[grid]", 1)
    text = head + "[grid]\nM = 9\nN = 8\ntolerance = 1e-12\nactuator_nodes = 9\n" + rest[rest.index("\n[") :]
    path = tmp_path_factory.mktemp("design") / "tiny.toml"
    path.write_text(text)
    return path


def test_codegen_force_regenerates_and_function_selects_the_variant(tiny_file, tmp_path):
    out = tmp_path / "c"
    run = lambda *a: CliRunner().invoke(codegen_cli, [str(tiny_file), "--out", str(out), "--no-build", *a])
    first = run("--function", "law")
    assert first.exit_code == 0, first.output
    src = out / "control_law.c"
    assert src.exists() and not (out / "controller_step.c").exists()
    assert "control_law(" in src.read_text() and "dhat_next" not in (out / "control_law.h").read_text()
    mtime = src.stat().st_mtime_ns
    again = run("--function", "law")
    assert again.exit_code == 0 and "reused" in again.stdout and src.stat().st_mtime_ns == mtime
    forced = run("--function", "law", "--force")
    assert forced.exit_code == 0 and "reused" not in forced.stdout and src.stat().st_mtime_ns > mtime
    bad = run("--function", "everything")
    assert bad.exit_code == 2 and "--function" in bad.output


def test_gains_exit_2_when_the_proof_cannot_use_the_design(tmp_path):
    """conditions.L1 = 0.5 loads (positive) but the chain needs L1 >= 1: one line, exit 2."""
    path = tmp_path / "low-L1.toml"
    path.write_text((ROOT / "designs" / "paper.toml").read_text() + "\n[conditions]\nL1 = 0.5\n")
    res = CliRunner().invoke(gains_cli, [str(path), "--json"])
    assert res.exit_code == 2 and res.stdout == ""
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "conditions.L1" in lines[0] and "at least 1" in lines[0]
