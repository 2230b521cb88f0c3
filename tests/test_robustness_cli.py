"""`formation robustness` and the sampling verdict of `formation check`: the JSON keys of the
issue, the figures, bad input as one line naming the option with exit 2 (nothing written), and
the report's numbers equal to the API's (toolkit.sampled_loop_certificate, toolkit.mode_margins,
toolkit.robustness_map)."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from support import DESIGNS, design_path

import toolkit
from toolkit.cli import main
from toolkit.model.loader import load_design


@pytest.fixture(scope="module")
def small_design(tmp_path_factory):
    """lam12-delay05 on a 21 x 8 network (its K = 50 kept): a quick design file."""
    text = design_path("lam12-delay05").read_text().replace("M = 51\nN = 50", "M = 21\nN = 8")
    path = tmp_path_factory.mktemp("design") / "small.toml"
    path.write_text(text)
    return path


def _run(args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def test_json_has_the_issues_keys_and_the_apis_numbers(small_design, tmp_path):
    r = _run(["robustness", small_design, "--json", "--dhat", "0.45", "--map", "--points", "3", "--out", tmp_path / "fig"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert set(doc) >= {"design", "sample_time", "actuator_nodes", "implementation", "point", "margins", "map",
                        "stable_delays"}
    p = doc["point"]
    assert set(p) == {"delay", "dhat", "stable", "spectral_radius", "decay_rate", "worst"}
    assert set(p["worst"]) == {"field", "mode"}
    for name in ("u", "z"):
        assert set(doc["margins"][name]) == {"mode", "gain", "phase", "disk", "delay"}
    assert set(doc["map"]) == {"delays", "estimates", "spectral_radius"}
    assert len(doc["map"]["spectral_radius"]) == len(doc["map"]["estimates"]) == 3
    d = load_design(small_design)
    cert = toolkit.sampled_loop_certificate(d, dhat=0.45)
    assert p["spectral_radius"] == pytest.approx(cert.spectral_radius, rel=1e-6) and p["dhat"] == 0.45
    assert p["stable"] == cert.stable and doc["implementation"] == "safe" and doc["actuator_nodes"] == 51
    m = toolkit.mode_margins(d, "u", doc["margins"]["u"]["mode"], dhat=0.45)
    assert doc["margins"]["u"]["phase"] == pytest.approx(m.phase_margin, rel=1e-9)
    assert doc["margins"]["u"]["delay"] == pytest.approx(m.delay_margin)
    assert sorted(p.name for p in (tmp_path / "fig").iterdir()) == ["bode.png", "nyquist.png", "robustness.json",
                                                                   "robustness_map.png"]
    assert json.loads((tmp_path / "fig" / "robustness.json").read_text()) == doc  # the report, written whole
    assert [p.name for p in tmp_path.iterdir()] == ["fig"]  # no staging directory or lock left beside it
    for lo, hi in doc["stable_delays"]:  # the ends of each interval are stable
        for D in (lo, hi):
            assert toolkit.sampled_loop_certificate(d, delay=D, dhat=0.45).stable


def test_implementation_option_and_the_paper_law(small_design):
    r = _run(["robustness", small_design, "--json", "--implementation", "paper"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert doc["implementation"] == "paper"
    # at alignment (Ts = D/K, Dh = D) both implementations are the paper's law
    safe = json.loads(_run(["robustness", small_design, "--json"]).output)
    assert safe["point"]["spectral_radius"] == doc["point"]["spectral_radius"]


@pytest.mark.parametrize(
    "args,option",
    [
        (["--delay", "0.2"], "--delay"),  # D/K < Ts
        (["--delay", "-1"], "--delay"),
        (["--dhat", "5"], "--dhat"),
        (["--implementation", "fast"], "--implementation"),
        (["--points", "5"], "--points"),  # without --map
        (["--map", "--points", "1"], "--points"),
    ],
)
def test_bad_input_is_one_line_naming_the_option(small_design, tmp_path, args, option):
    out = tmp_path / "never"
    r = CliRunner().invoke(main, ["robustness", str(small_design), "--out", str(out), *args])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: {option}:"), r.output
    assert not out.exists() or not any(out.iterdir())


def test_check_adds_the_sampling_verdict_and_keeps_its_keys(small_design):
    r = _run(["check", small_design, "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert set(doc) >= {"design", "verdict", "fields", "network", "messages", "sampling"}
    s = doc["sampling"]
    cert = toolkit.sampled_loop_certificate(load_design(small_design))
    assert s["spectral_radius"] == pytest.approx(cert.spectral_radius, rel=1e-9)
    assert s["verdict"] == "stable" and s["implementation"] == "safe" and s["sample_time"] == 0.01
    text = _run(["check", small_design]).output
    assert "sampling" in text and "stable" in text


def test_simulate_and_codegen_take_the_implementation_option(small_design, tmp_path):
    r = CliRunner().invoke(main, ["simulate", str(small_design), "--out", str(tmp_path / "s"), "--implementation",
                                  "fast", "--quiet"])
    assert r.exit_code == 2 and "implementation" in r.output and len(r.output.strip().splitlines()) == 1
    r = CliRunner().invoke(main, ["codegen", str(small_design), "--out", str(tmp_path / "c"), "--implementation",
                                  "fast", "--no-build"])
    assert r.exit_code == 2 and r.output.startswith("error: --implementation:")
    r = _run(["codegen", small_design, "--out", tmp_path / "c", "--implementation", "paper", "--no-build"])
    assert r.exit_code == 0, r.output
    stamp = json.loads((tmp_path / "c" / "codegen.json").read_text())
    assert "q_u_re" not in stamp["name_in"]
    r = _run(["codegen", small_design, "--out", tmp_path / "c2", "--no-build"])
    stamp = json.loads((tmp_path / "c2" / "codegen.json").read_text())
    assert stamp["name_in"][-4:] == ["q_u_re", "q_u_im", "q_z_re", "q_z_im"]
    assert "q_u_re_next" in (tmp_path / "c2" / "README.md").read_text()


def test_docs_table_is_the_certificates(root):
    """docs/robustness.md's table of the shipped designs (written by scripts/robustness_tables.py)
    holds the certificate's rates at each design's own sample time, both implementations."""
    text = (root / "docs" / "robustness.md").read_text()
    block = text.split("<!-- table:designs -->")[1].split("<!-- /table:designs -->")[0]
    rows = [ln.split("|")[1:-1] for ln in block.strip().splitlines()[2:]]
    assert {r[0].strip() for r in rows} == {p.stem for p in DESIGNS}
    for r in rows[:3]:
        d = load_design(design_path(r[0].strip()))
        for col, impl in ((3, "paper"), (4, "safe")):
            rate = toolkit.sampled_loop_certificate(d, implementation=impl).decay_rate
            assert float(r[col]) == pytest.approx(rate, abs=6e-4), (r[0], impl)
