"""Resource budgets: oversized designs are refused before anything is allocated, with one line
naming the key, the estimate and the limit; --max-memory moves the limit; the stored frames are
thinned instead of a run refused where that serves; and the estimates are held against measured
peaks (tracemalloc: numpy's allocations) and against the generated C."""

from __future__ import annotations

import json
import re
import tempfile
import tracemalloc

import pytest
import xarray as xr
from click.testing import CliRunner
from support import design_path, on_grid, toml_doc
from test_simulate import small

from toolkit.budget import COMMANDS, check_budget, command_budget
from toolkit.cli import main
from toolkit.codegen.budget import c_bytes_estimate, work_doubles_estimate
from toolkit.codegen.writer import generate
from toolkit.exceptions import BudgetError, DesignError
from toolkit.model.budget import BASELINE, format_bytes, memory_limit, parse_size
from toolkit.model.loader import load_design, parse_design
from toolkit.proof.conditioning import check_design
from toolkit.sim.loop import simulate
from toolkit.sim.options import SimulationOptions


def _edited(tmp_path, name: str, key: str, value) -> str:
    """designs/<name>.toml with the line `key = ...` (a unique key) set to value (and, for grid.M,
    the actuator grid kept at 51 nodes: it defaults to M, and the loader needs D/K >= Ts)."""
    text, n = re.subn(rf"^{key} = .*$", f"{key} = {value!r}", design_path(name).read_text(), flags=re.MULTILINE)
    assert n == 1
    if key == "M" and "actuator_nodes" not in text:
        text = text.replace("[grid]\n", "[grid]\nactuator_nodes = 51\n")
    p = tmp_path / f"{name}-{key}.toml"
    p.write_text(text)
    return str(p)


def _one_line(res, code=2) -> str:
    assert res.exit_code == code, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in res.output, res.output
    return lines[0]


def test_a_hundred_thousand_rings_are_refused_by_every_command_that_needs_them(tmp_path):
    path = _edited(tmp_path, "lam10-delay2", "M", 100000)
    out = tmp_path / "o"
    for cmd in (["check", path], ["codegen", path, "--out", str(out)],
                ["simulate", path, "--out", str(out), "--quiet"], ["robustness", path, "--out", str(out)],
                ["roa", path, "--out", str(out), "--quiet"], ["export", path, "--out", str(out)]):
        line = _one_line(CliRunner().invoke(main, cmd))
        assert "grid.M: 100000 rings" in line or "grid.M: 100000 x 50 agents" in line, line
        assert "GiB" in line and f"limit {format_bytes(memory_limit())}" in line, line
        assert not out.exists()
    # what it is held against is computed, not typed in: m^2 complex matrices of m = M - 2
    b = command_budget(load_design(path), "check")
    assert b.driver.key == "grid.M" and b.driver.nbytes == pytest.approx(4 * 16 * 99998**2)


def test_a_nanosecond_sample_time_passes_check_and_is_refused_by_simulate(tmp_path):
    """check answers (its sampling verdict left out: a delay line of 2e9 taps), and reports that
    simulate, robustness and roa would be refused; they refuse, naming simulation.sample_time."""
    path = _edited(tmp_path, "lam10-delay2", "sample_time", 1e-9)
    res = CliRunner().invoke(main, ["check", path, "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    sim = doc["budget"]["simulate"]
    assert sim["fits"] is False and sim["driver"]["key"] == "simulation.sample_time"
    assert sim["samples"] == pytest.approx(2 * (40 / 1e-9 + 1), rel=1e-9)
    assert doc["sampling"]["verdict"] == "not computed" and "simulation.sample_time: 2e+09 taps" in doc["sampling"]["reason"]
    assert doc["budget"]["check"]["adjustments"] == {"sampling": False} and doc["budget"]["check"]["fits"]
    for cmd in ("robustness", "roa"):
        assert not doc["budget"][cmd]["fits"] and doc["budget"][cmd]["driver"]["key"] == "simulation.sample_time"
    assert doc["budget"]["export"]["fits"]  # the exported model does not grow with the samples
    text = CliRunner().invoke(main, ["check", path])  # the table: a row per command, and the refusal
    assert text.exit_code == 0 and text.stdout.rstrip().endswith("verdict: ok"), text.output
    rows = [ln.split("│")[1].strip() for ln in text.stdout.splitlines() if ln.count("│") == 7]
    assert [r for r in rows if r in COMMANDS] == list(COMMANDS), text.stdout
    assert "simulate would be refused: simulation.sample_time: 4e+10 samples" in " ".join(text.stdout.split())
    out = tmp_path / "run"
    line = _one_line(CliRunner().invoke(main, ["simulate", path, "--out", str(out), "--quiet"]))
    assert "simulation.sample_time: 4e+10 samples need about" in line and "TiB" in line, line
    line = _one_line(CliRunner().invoke(main, ["robustness", path]))
    assert "simulation.sample_time: 4e+09 taps of the delay line (2 D/Ts: the delay margin's scan) need" in line, line
    line = _one_line(CliRunner().invoke(main, ["robustness", path, "--out", str(out)]))  # and the map's delays
    assert "simulation.sample_time: 53 delays of up to 4e+09 taps" in line, line
    line = _one_line(CliRunner().invoke(main, ["roa", path, "--out", str(out), "--quiet"]))
    assert "simulation.sample_time:" in line and "samples" in line, line
    assert not out.exists() and not list(tmp_path.glob(".run*"))


def test_the_loader_refuses_an_absurd_grid_by_arithmetic():
    doc = toml_doc("lam10-delay2")
    doc["grid"].update(M=10**9, N=10**9)
    tracemalloc.start()
    with pytest.raises(BudgetError) as info:
        parse_design(doc)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert info.value.key == "grid.M" and isinstance(info.value, DesignError) and peak < 1e6
    assert "1000000000 x 1000000000 agents" in str(info.value)
    doc["grid"].update(M=2000, N=2000, actuator_nodes=51)
    with pytest.raises(BudgetError):
        parse_design(doc, max_memory="100M")
    assert parse_design(doc, max_memory="1P").grid.M == 2000


def test_max_memory_moves_the_limit_and_must_be_a_size(tmp_path):
    path = str(design_path("complex-spiral"))
    line = _one_line(CliRunner().invoke(main, ["check", path, "--max-memory", "50M"]))
    assert "limit 50 MiB" in line
    line = _one_line(CliRunner().invoke(main, ["gains", path, "--max-memory", "lots"]))
    assert "--max-memory: cannot read 'lots'" in line
    assert parse_size("8G") == 8 * 2**30 == parse_size("8GiB") and parse_size("8GB") == 8e9
    assert parse_size("500M") == 500 * 2**20 and parse_size(1e9) == 1e9
    for bad in ("0", "-1G", "8Q", "nan", ""):
        with pytest.raises(BudgetError):
            parse_size(bad)


def test_frames_are_thinned_rather_than_the_run_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "no-such-compiler")
    design = tmp_path / "small.toml"
    design.write_text(small(t_end=0.6, text=True))
    d = load_design(design)
    opts = SimulationOptions(compiled=False)
    full = command_budget(d, "simulate", options=opts, compare=False, figures=False)
    frames = sum(it.nbytes for it in full.items if "frames" in it.what and it.phase == "run")
    limit = full.peak - 0.5 * frames  # room for about half of the frames
    thin = check_budget(d, "simulate", limit, options=opts, compare=False, figures=False)
    assert thin.fits and thin.adjustments["output_interval"] > d.simulation.sample_time
    with pytest.raises(BudgetError):
        check_budget(d, "simulate", limit, options=opts.replace(output_interval=0.01), compare=False, figures=False)
    out = tmp_path / "run"
    res = CliRunner().invoke(main, ["simulate", str(design), "--out", str(out), "--quiet", "--no-compare",
                                    "--no-figures", "--max-memory", str(limit)])
    assert res.exit_code == 0, res.output
    assert "note: output_interval set to" in res.stderr
    with xr.open_dataset(out / "trajectory.nc") as ds:
        stored = ds.sizes["t_frame"]
    default = len(set(range(61)) | {6})  # every sample of the 60 (and the snapshot times among them)
    assert stored < default and stored <= 0.6 * default, stored


def _traced_peak(fn) -> float:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_check_estimate_against_its_measured_peak():
    d = on_grid(parse_design(toml_doc("lam10-delay2")), 301, 8, 51)
    measured = _traced_peak(lambda: check_design(d))
    estimate = command_budget(d, "check").phases["run"]
    assert 1.0 <= estimate / measured <= 1.6, (estimate, measured)


@pytest.mark.parametrize("case", ["301x8", "paper-L2000"])
def test_certificate_estimate_against_its_measured_peak(case):
    """check's sampling verdict (one certificate of the implemented loop) against numpy's traced
    peak: on 301 rings (the laws' matrices) and on a delay line of 2000 taps (the winding count's
    circle of 16384 points); the estimate bounds it (its fixed part, the blocks of the products,
    is a third to a half of it on grids this small)."""
    from toolkit.analysis import lagloop
    from toolkit.cli.check import sampling_verdict

    if case == "301x8":
        d = on_grid(parse_design(toml_doc("lam10-delay2")), 301, 8, 51)
    else:
        doc = toml_doc("paper")
        doc["simulation"]["sample_time"] = 1e-3
        d = parse_design(doc)
    lagloop._plant_part.cache_clear()  # its plant parts are allocated again, as in a fresh process
    measured = _traced_peak(lambda: sampling_verdict(d))
    estimate = command_budget(d, "check").phases["sampling"]
    assert 1.0 <= estimate / measured <= 3.0, (estimate, measured)


def test_simulation_estimate_against_its_measured_peak():
    """The run's arrays (chains, delay line, records, frames) against numpy's traced peak of a
    run on a grid where they dominate; the uncompiled controller's CasADi memory is not traced."""
    d = on_grid(small(t_end=0.05), 61, 16, 21)
    opts = SimulationOptions(compiled=False)
    measured = _traced_peak(lambda: simulate(d, opts))
    b = command_budget(d, "simulate", options=opts, compare=False, figures=False)
    arrays = sum(it.nbytes for it in b.items if it.phase == "run" and it.what != "the controller step")
    assert 1.0 <= arrays / measured <= 2.0, (arrays, measured)


@pytest.mark.parametrize("grid", [(31, 20, 21), (21, 40, 11)], ids=["31x20", "21x40"])
def test_generated_c_size_against_its_estimate(grid):
    d = on_grid(small(), *grid)
    with tempfile.TemporaryDirectory() as out:
        g = generate(d, out)
    assert 1.0 <= c_bytes_estimate(d) / g.c_bytes <= 2.0, (c_bytes_estimate(d), g.c_bytes)
    assert 1.0 <= work_doubles_estimate(d) / g.work["sz_w"] <= 1.5, (work_doubles_estimate(d), g.work)


@pytest.mark.parametrize("grid, coordinates", [((21, 16), "agents"), ((41, 32), "eigen")], ids=["21x16", "41x32"])
def test_exported_bytes_against_their_estimate(tmp_path, grid, coordinates):
    """The export's files (grids not among the five of the fit) against `export_bytes`."""
    from toolkit.sim.budget import export_bytes
    from toolkit.sim.export import export_model

    d = on_grid(small(), *grid)
    res = export_model(d, tmp_path / "m", coordinates=coordinates)
    assert 1.0 <= export_bytes(d, coordinates) / sum(res.files.values()) <= 1.3, res.files


def test_roa_uses_fewer_workers_rather_than_refusing(monkeypatch):
    """A machine of four cores and room for two workers' runs: two are used (a note says so); four
    asked for explicitly are refused naming --workers; one run that does not fit names its key."""
    from toolkit.sim import budget as sim_budget

    monkeypatch.setattr(sim_budget.os, "cpu_count", lambda: 4)
    d = load_design(design_path("lam12-delay05"))
    one, four = (command_budget(d, "roa", workers=w, compiled=False) for w in (1, 4))
    assert four.phases["runs"] == pytest.approx(4 * one.phases["runs"])  # the workers run at once
    limit = BASELINE + 2.5 * one.phases["runs"]
    assert one.phases["weights"] < 2.5 * one.phases["runs"]
    b = check_budget(d, "roa", limit, compiled=False)
    assert b.adjustments == {"workers": 2} and b.notes == ("2 workers instead of 4 to fit the memory limit",)
    with pytest.raises(BudgetError) as info:
        check_budget(d, "roa", limit, workers=4, compiled=False)
    assert info.value.key == "--workers"
    with pytest.raises(BudgetError) as info:
        check_budget(d, "roa", BASELINE + 0.5 * one.phases["runs"], workers=4, compiled=False)
    assert info.value.key == one.driver.key != "--workers"


def test_check_reports_every_command():
    res = CliRunner().invoke(main, ["check", str(design_path("lam14-delay1")), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    budget = doc["budget"]
    assert tuple(budget) == COMMANDS == ("check", "gains", "simulate", "codegen", "robustness", "roa", "export")
    for b in budget.values():
        assert b["fits"] and b["peak_bytes"] > BASELINE and b["seconds"] > 0 and b["limit_bytes"] == memory_limit()
    assert budget["simulate"]["samples"] == 2 * 1001 and budget["simulate"]["modes"] == 2 * 50 * 49
    # the check's own budget holds its sampling verdict, which it computed
    assert budget["check"]["phases"]["sampling"] > 0 and doc["sampling"]["verdict"] in ("stable", "unstable")
