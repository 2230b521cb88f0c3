"""Design files: the shipped designs load; a catalogue of malformed designs is rejected with a
one-line message naming the key, and the CLI exits with code 2 without a traceback."""

from __future__ import annotations

import copy
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib
from support import DESIGNS, ROOT

from toolkit.exceptions import DesignError
from toolkit.model.loader import load_design, parse_design

PAPER = tomllib.loads((ROOT / "designs" / "paper.toml").read_text())


def test_shipped_designs_load():
    assert len(DESIGNS) >= 3
    names = {load_design(p).name for p in DESIGNS}
    assert len(names) == len(DESIGNS)


def test_paper_design_is_section_6():
    d = load_design(ROOT / "designs" / "paper.toml")
    assert (d.delay.true, d.delay.lower, d.delay.upper, d.delay.initial_estimate) == (2.0, 0.1, 4.0, 4.0)
    assert d.adaptation.rho == 0.05 and (d.grid.M, d.grid.N) == (51, 50)
    assert d.u.target.lam == 30 and d.z.target.lam == 20 and d.u.target.beta == 1 and d.z.target.beta == 1
    assert dict(d.u.initial.f) == {1: -1, -2: 1} and dict(d.u.initial.g) == {1: 1, -2: -1}
    assert dict(d.u.target.f) == {1: 1} and dict(d.z.target.g) == {0: 1.3} and dict(d.z.target.f) == {}
    assert dict(d.z.initial.f) == {0: -1.9} and dict(d.z.initial.g) == {0: 1.9}


def test_digest_changes_with_design():
    d = load_design(ROOT / "designs" / "paper.toml")
    doc = copy.deepcopy(PAPER)
    doc["adaptation"]["rho"] = 0.06
    assert parse_design(doc).digest() != d.digest()
    assert parse_design(copy.deepcopy(PAPER)).digest() == d.digest()


def _set(path, value):
    def edit(doc):
        node = doc
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[k]
        if value is _DELETE:
            del node[keys[-1]]
        else:
            node[keys[-1]] = value

    return edit


_DELETE = object()


def _both(*edits):
    def edit(doc):
        for e in edits:
            e(doc)

    return edit


_NET_RESONANT = (2.0 - 2.0 * math.cos(math.pi / 50)) * 50**2  # sigma_1 = 0 on the 51-ring chain

# (id, edit of the paper design, key the error must name)
CATALOGUE = [
    ("missing-delay-table", _set("delay", _DELETE), "delay"),
    ("missing-lower", _set("delay.lower", _DELETE), "delay.lower"),
    ("unknown-top-key", _set("controller", {"x": 1}), "controller"),
    ("unknown-grid-key", _set("grid.P", 3), "grid.P"),
    ("M-as-string", _set("grid.M", "51"), "grid.M"),
    ("M-as-float", _set("grid.M", 51.5), "grid.M"),
    ("upper-infinite", _set("delay.upper", math.inf), "delay.upper"),
    ("rho-nan", _set("adaptation.rho", math.nan), "adaptation.rho"),
    ("lower-above-upper", _set("delay.lower", 5.0), "delay.lower"),
    ("true-outside", _set("delay.true", 4.5), "delay.true"),
    ("estimate-outside", _set("delay.initial_estimate", 0.05), "delay.initial_estimate"),
    ("rho-one", _set("adaptation.rho", 1.0), "adaptation.rho"),
    ("rho-zero", _set("adaptation.rho", 0.0), "adaptation.rho"),
    ("M-too-small", _set("grid.M", 3), "grid.M"),
    ("N-too-small", _set("grid.N", 2), "grid.N"),
    ("resonant-u", _set("u.lam", 1.25 + math.pi**2), "u.lam"),  # lam' - 1 = pi^2 with beta = 1
    ("resonant-initial-z", _set("z.initial.lam", math.pi**2), "z.initial.lam"),
    ("resonant-network", _both(_set("z.lam", _NET_RESONANT), _set("z.beta", 0.0)), "grid.M"),
    ("z-complex-lam", _set("z.lam", "1+2j"), "z.lam"),
    ("z-not-real-profile", _set("z.f", {"1": 1.0}), "z.f.1"),
    ("fourier-key-not-int", _set("u.f", {"a": 1}), "u.f.a"),
    ("mode-beyond-nyquist", _set("u.g", {"30": 1}), "u.g.30"),
    ("estimate-mode", _set("adaptation.estimate", "both"), "adaptation.estimate"),
    ("sample-time-above-delay", _set("simulation.sample_time", 0.2), "simulation.sample_time"),
    ("node-inside-the-sample", _set("grid.actuator_nodes", 52), "grid.actuator_nodes"),  # D/K < Ts
    ("unknown-implementation", _set("control", {"implementation": "fast"}), "control.implementation"),
    ("implementation-not-a-string", _set("control", {"implementation": 1}), "control.implementation"),
    ("kappa-zero", _set("control", {"kappa": 0}), "control.kappa"),
    ("kappa-string", _set("control", {"kappa": "auto"}), "control.kappa"),
    ("unknown-control-key", _set("control", {"filter": "lowpass"}), "control.filter"),
    ("negative-lower", _set("delay.lower", -0.1), "delay.lower"),
    ("bad-complex-string", _set("u.beta", "1+-j"), "u.beta"),
    ("loose-tolerance", _set("grid.tolerance", 0.1), "grid.tolerance"),
    ("missing-initial", _set("u.initial", _DELETE), "u.initial"),
    ("beta-too-large-for-M", _set("u.beta", 200.0), "grid.M"),
    ("negative-override", _set("conditions", {"L1": -1.0}), "conditions.L1"),
    ("name-empty", _set("name", ""), "name"),
    ("bool-as-number", _set("delay.true", True), "delay.true"),
    # found by the fuzzer (tests/test_fuzz.py): keys that are empty or dotted were named as '' or
    # ambiguously; they are quoted as TOML writes them
    ("empty-top-key", _set("", 1), '""'),
    ("dotted-grid-key", lambda doc: doc["grid"].update({"M.N": 3}), 'grid."M.N"'),
    ("empty-fourier-key", _set("u.f", {"": 1}), 'u.f.""'),
    # |lam' - n^2| so large that |sin w / w| <= 1/|w| is below the resonance tolerance whatever w
    ("lam-beyond-resonance-test", _set("u.lam", 1e19), "u.lam"),
    ("two-actuator-nodes", _set("grid.actuator_nodes", 2), "grid.actuator_nodes"),
    ("t-end-zero", _set("simulation.t_end", 0.0), "simulation.t_end"),
    ("sample-time-above-t-end", _both(_set("simulation.t_end", 0.02), _set("simulation.sample_time", 0.04)),
     "simulation.sample_time"),
    ("tolerance-zero", _set("grid.tolerance", 0.0), "grid.tolerance"),
    ("sample-time-negative", _set("simulation.sample_time", -0.01), "simulation.sample_time"),
]


@pytest.mark.parametrize("edit,key", [(e, k) for _, e, k in CATALOGUE], ids=[i for i, _, _ in CATALOGUE])
def test_catalogue_rejected_with_key(edit, key):
    doc = copy.deepcopy(PAPER)
    edit(doc)
    with pytest.raises(DesignError) as info:
        parse_design(doc)
    assert info.value.key == key, str(info.value)
    assert "\n" not in str(info.value)


def test_a_very_negative_lam_prime_loads():
    """lam' - n^2 = -5e6 (a very stable field): the resonance test works in log |sin w / w| (the
    fuzzer found sin_w_over_w overflowing below -5e5, an overflow warning and NaN)."""
    doc = copy.deepcopy(PAPER)
    doc["u"]["lam"] = -5e6
    d = parse_design(doc)
    assert d.fields[0].lam_prime.real < -4.9e6


def _keys_raised_in(module) -> set[str]:
    """The literal keys of every DesignError the module raises (also through `_positive`)."""
    text = Path(module.__file__).read_text(encoding="utf-8")
    return set(re.findall(r'DesignError\(\s*"([\w.]+)"', text)) | set(re.findall(r'_positive\([^,]+, "([\w.]+)"\)', text))


def test_catalogue_reaches_every_key_the_validation_names():
    """Each key that design.validate and the loader name literally has a malformed design in
    the catalogue that is rejected naming it (a new check without a case fails here)."""
    from toolkit.model import design, loader

    named = _keys_raised_in(design) | _keys_raised_in(loader)
    assert {"grid.actuator_nodes", "simulation.t_end", "grid.tolerance"} <= named  # the regexes see them
    missing = named - {k for _, _, k in CATALOGUE} - {"(top level)", "(file)", "(toml)"}
    assert not missing, missing


def test_a_resonant_mode_without_leader_data_is_accepted():
    """Resonance matters only for the modes the formation uses: lam' - 1 = pi^2 for mode n = 1
    of z, whose f and g carry mode 0 only, loads."""
    doc = copy.deepcopy(PAPER)
    doc["z"]["lam"] = 1.25 + math.pi**2  # beta = 1: lam' = lam - 1/4, and lam' - 1^2 = pi^2
    assert set(doc["z"]["f"]) | set(doc["z"]["g"]) == {"0"}
    d = parse_design(doc)
    assert d.z.lam_prime - 1 == pytest.approx(math.pi**2)
    with pytest.raises(DesignError, match="z.lam"):  # and with data on that mode it is rejected
        doc["z"]["g"] = {"0": 1.3, "1": 0.5, "-1": 0.5}
        parse_design(doc)


def _write(tmp_path, text) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text,key",
    [("name = [unclosed", "(toml)"),
     ((ROOT / "designs" / "paper.toml").read_text().replace("rho = 0.05", "rho = 1.5"), "adaptation.rho")],
    ids=["malformed-toml", "rho-out-of-range"],
)
def test_cli_bad_design_exit_2_one_line(tmp_path, text, key):
    path = _write(tmp_path, text)
    r = subprocess.run([sys.executable, "-m", "toolkit.cli", "check", str(path)], capture_output=True, text=True, check=False)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in r.stderr
    assert f"{path}: {key}: " in lines[0], lines[0]


def test_cli_missing_file_exit_2(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "toolkit.cli", "check", str(tmp_path / "nope.toml")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 2 and "no such file" in r.stderr and len(r.stderr.strip().splitlines()) == 1
