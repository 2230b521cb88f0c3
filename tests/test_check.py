"""`formation check`: the conditioning report against independent computations, and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from support import DESIGNS, ROOT

from toolkit.model.loader import load_design
from toolkit.model.network import Chain, angular_eigenvalues, angular_modes
from toolkit.proof.conditioning import FEASIBILITY_LIMIT, check_design


@pytest.mark.parametrize("path", DESIGNS, ids=lambda p: p.stem)
def test_growth_rates_independent(path):
    d = load_design(path)
    rep = check_design(d).to_dict()
    eps = np.finfo(float).eps
    for fs in d.fields:
        cont = rep["fields"][fs.name]
        c = complex(fs.lam_prime)
        expected = sorted(n for n in range(d.grid.N // 2 + 1) if c.real - np.pi**2 - n * n > 0)
        assert cont["unstable_modes"] == expected
        for m in cont["modes"]:
            a = c.real - np.pi**2 - m["n"] ** 2
            assert m["growth_rate"] == pytest.approx(a, rel=1e-12, abs=1e-12)
            assert m["feasibility"] == pytest.approx(eps * np.exp(a * d.delay.upper), rel=1e-12)
        # network: the largest eigenvalue of the dense follower chain, by numpy
        net = rep["network"][fs.name]
        chain = Chain(fs.target.lam, fs.target.beta, d.grid.M)
        modes, mu = angular_modes(d.grid.N), angular_eigenvalues(d.grid.N)
        for m in net["modes"]:
            k = int(np.flatnonzero(modes == m["n"])[0])
            top = np.max(np.linalg.eigvals(chain.mode_matrix(mu[k])).real)
            assert m["growth_rate"] == pytest.approx(top, rel=1e-9, abs=1e-9)
    worst = max(rep["fields"][f]["feasibility"] for f in ("u", "z"))
    assert rep["verdict"] == ("ill-conditioned" if worst > FEASIBILITY_LIMIT else "ok")


def test_paper_design_is_ill_conditioned_and_sound_ones_are_not():
    verdicts = {p.stem: check_design(load_design(p)).verdict for p in DESIGNS}
    assert verdicts["paper"] == "ill-conditioned"
    assert all(v == "ok" for k, v in verdicts.items() if k != "paper")


def test_kernel_peak_grows_like_exp_a_dhat():
    """max |gamma_0(1, .)| at D_hi / at D_lo ~ exp(a (D_hi - D_lo)) for the dominant mode."""
    d = load_design(ROOT / "designs" / "paper.toml")
    m = check_design(d).fields["u"].modes[0]
    ratio = np.log(m.kernel_peak_upper / m.kernel_peak_lower)
    assert ratio == pytest.approx(m.growth_rate * (d.delay.upper - d.delay.lower), rel=0.05)


def test_cli_json_keys():
    r = subprocess.run(
        [sys.executable, "-m", "toolkit.cli", "check", str(ROOT / "designs" / "paper.toml"), "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert set(doc) >= {"design", "verdict", "fields", "messages"}
    for f in ("u", "z"):
        assert set(doc["fields"][f]) >= {"lam_prime", "unstable_modes", "growth_over_delay", "kernel_peak", "feasibility"}
        assert set(doc["fields"][f]["kernel_peak"]) == {"lower", "upper"}
    assert doc["verdict"] == "ill-conditioned" and any("n = 0" in m for m in doc["messages"])


def test_growth_beyond_double_precision_is_reported_as_inf(tmp_path):
    """exp(a D_hi) beyond double precision (the fuzzer found an overflow warning and a NaN in the
    report at D_hi = 171 on an 11 x 8 grid): the report says inf, the verdict ill-conditioned,
    exit 0, strict JSON."""
    from test_simulate import small

    text = small(text=True).replace("upper = 0.4", "upper = 400.0")
    path = tmp_path / "far.toml"
    path.write_text(text)
    r = subprocess.run([sys.executable, "-m", "toolkit.cli", "check", str(path), "--json"],
                       capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    a = doc["fields"]["u"]["growth_rate"]
    assert a * 400.0 > np.log(np.finfo(float).max) and doc["fields"]["u"]["feasibility"] == "inf"
    assert doc["verdict"] == "ill-conditioned"


@pytest.mark.parametrize("field", ["u", "z"])
def test_kernels_beyond_double_precision_name_the_field(tmp_path, field):
    """|lam'| = 6e5: sinh(sqrt(|lam'|)) leaves double precision (the fuzzer found overflow warnings
    in the continuum kernel gains and the norms); check and gains answer one line naming
    <field>.lam, exit 2."""
    from click.testing import CliRunner
    from test_simulate import small

    from toolkit.cli import main

    text = small(text=True).replace(f"[{field}]\nlam = ", f"[{field}]\nlam = 6e5 # ")
    path = tmp_path / "stiff.toml"
    path.write_text(text)
    for command in ("check", "gains"):
        res = CliRunner().invoke(main, [command, str(path)])
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert res.exit_code == 2 and len(lines) == 1, res.output
        assert lines[0].startswith(f"error: {path}: {field}.lam: "), lines[0]
        assert "double precision" in lines[0], lines[0]
