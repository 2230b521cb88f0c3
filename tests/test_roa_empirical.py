"""`formation roa`: the empirical region of attraction brackets its radius (the run at the radius
regulates, the run at 1.05 times it does not, unless capped), asserted from fresh runs; the
report's keys; the CLI's bad-input path."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from test_adaptation import lam12

from toolkit.cli import main as cli
from toolkit.sim.roa import CAP, GRID, STEP, empirical_roa, roa_delays, run_once


@pytest.fixture(scope="module")
def report():
    """Both laws on lam12-delay05 at 21 x 16 agents, K = 10, the design's delay only."""
    d = lam12()
    return d, empirical_roa(d, delays=1, workers=2, compiled=False).to_dict()


def test_bisection_brackets_its_radius(report):
    d, doc = report
    t_end = doc["settings"]["t_end"]
    for law, entry in doc["empirical"].items():
        (per,) = entry["per_delay"]
        D, r = per["D"], per["radius"]
        assert r > 0, law
        assert run_once(d, law, D, r, t_end, how=("network", False))["regulated"], law
        if per["capped"]:
            assert r == CAP
            continue
        assert r < per["fails_at"] <= STEP * r * (1 + 1e-12)
        assert not run_once(d, law, D, STEP * r, t_end, how=("network", False))["regulated"], law
    # the printed law regulates only small deviations here, the normalised one every r up to the cap
    assert doc["empirical"]["paper"]["radius"] < 1.0 <= doc["empirical"]["normalized"]["radius"]


def test_report_keys_and_the_proofs_region(report):
    d, doc = report
    assert {"design", "certified", "empirical", "delays"} <= set(doc)
    assert {"M1", "norm"} <= set(doc["certified"]) and doc["certified"]["M1"] > 0
    for entry in doc["empirical"].values():
        assert {"radius", "omega0", "runs"} <= set(entry)
        # Omega(0) >= Dtilde^2 (its state part is >= 0) at any r, far above M1: the theorem covers none of these runs
        assert entry["omega0"] >= (entry["delay"] - d.delay.initial_estimate) ** 2 > doc["certified"]["M1"]
        assert len(entry["runs"]) >= len(GRID)
    assert [x["D"] for x in doc["delays"]] == [d.delay.true] and doc["delays"][0]["known_delay_regulates"]


def test_delays_are_the_designs_and_interior_points():
    d = lam12()
    assert roa_delays(d, 1) == [0.5]
    assert roa_delays(d, 3) == pytest.approx([0.4, 0.5, 0.7])


def test_cli_bad_input_is_one_line(tmp_path):
    res = CliRunner().invoke(cli, ["roa", str(tmp_path / "missing.toml")])
    assert res.exit_code == 2 and len([ln for ln in res.output.splitlines() if ln.strip()]) == 1
    design = tmp_path / "d.toml"
    design.write_text(_text())
    blocker = tmp_path / "file"
    blocker.write_text("")
    res = CliRunner().invoke(cli, ["roa", str(design), "--out", str(blocker / "sub")])
    assert res.exit_code == 2 and "--out" in res.output and not (blocker / "sub").exists()
    res = CliRunner().invoke(cli, ["roa", str(design), "--law", "fast"])
    assert res.exit_code == 2


def _text() -> str:
    from support import design_path

    return design_path("lam12-delay05").read_text()


def test_cli_json(tmp_path, report):
    """`formation roa --json --out DIR`: the report on stdout and in DIR/roa.json, the figure."""
    design = tmp_path / "small.toml"
    text = _text().replace("M = 51", "M = 13").replace("N = 50", "N = 10").replace("actuator_nodes = 51", "actuator_nodes = 11")
    design.write_text(text.replace("sample_time = 0.01", "sample_time = 0.05"))
    out = tmp_path / "roa"
    res = CliRunner().invoke(cli, ["roa", str(design), "--json", "--law", "normalized", "--delays", "1",
                                   "--t-end", "6", "--out", str(out), "--workers", "1"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.output)
    assert list(doc["empirical"]) == ["normalized"] and doc == json.loads((out / "roa.json").read_text())
    assert (out / "roa.png").stat().st_size > 10_000
