"""`formation check`: the conditioning report against independent computations, and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from support import DESIGNS, ROOT

from toolkit.model.loader import load_design
from toolkit.proof.conditioning import FEASIBILITY_LIMIT, check_design


def _cheb(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev points on [0, 1] and the differentiation matrix (Trefethen, Spectral Methods in
    MATLAB, cheb.m)."""
    x = np.cos(np.pi * np.arange(n + 1) / n)
    c = np.hstack([2, np.ones(n - 1), 2]) * (-1.0) ** np.arange(n + 1)
    dx = x[:, None] - x[None, :]
    D = np.outer(c, 1 / c) / (dx + np.eye(n + 1))
    D -= np.diag(D.sum(axis=1))
    return (x + 1) / 2, 2 * D  # d/ds on [0, 1]


def _continuum_top(lam: complex, beta: complex, n: int) -> float:
    """max Re of the spectrum of d_ss + beta d_s + lam - n^2 on [0, 1], Dirichlet: dense
    eigenvalues of its Chebyshev collocation (40 points)."""
    _, D = _cheb(40)
    op = D @ D + beta * D + (lam - n * n) * np.eye(41)
    return float(np.max(np.linalg.eigvals(op[1:-1, 1:-1]).real))


def _network_top(lam: complex, beta: complex, M: int, mu: float) -> float:
    """max Re of the spectrum of the follower chain (equ-disu) for angular eigenvalue mu, the
    three-point stencil written out here: u_i' = (u_{i+1} - 2 u_i + u_{i-1})/h^2
    + beta (u_{i+1} - u_{i-1})/(2h) + (lam - mu) u_i."""
    h, m = 1.0 / (M - 1), M - 2
    A = np.diag(np.full(m, lam - mu - 2 / h**2, dtype=complex))
    A += np.diag(np.full(m - 1, 1 / h**2 + beta / (2 * h), dtype=complex), 1)
    A += np.diag(np.full(m - 1, 1 / h**2 - beta / (2 * h), dtype=complex), -1)
    return float(np.max(np.linalg.eigvals(A).real))


@pytest.mark.parametrize("path", DESIGNS, ids=lambda p: p.stem)
def test_growth_rates_independent(path):
    """Every angular mode |n| <= N/2 of both fields: its growth rate from the eigenvalues of its
    own chain (continuum by Chebyshev collocation, network by the written-out stencil); the
    unstable ones, counted from those, are the report's, and the report lists exactly them (and
    n = 0); the growth over the true delay and the feasibility as numbers."""
    d = load_design(path)
    rep = check_design(d).to_dict()
    eps = np.finfo(float).eps
    h_theta = 2 * np.pi / d.grid.N
    for fs in d.fields:
        lam, beta = complex(fs.target.lam), complex(fs.target.beta)
        for family, top in (
            ("fields", lambda n: _continuum_top(lam, beta, n)),
            ("network", lambda n: _network_top(lam, beta, d.grid.M, (2 - 2 * np.cos(n * h_theta)) / h_theta**2)),
        ):
            cont = rep[family][fs.name]
            rates = {n: top(n) for n in range(d.grid.N // 2 + 1)}
            unstable = sorted(n for n, a in rates.items() if a > 0)
            assert cont["unstable_modes"] == unstable, (family, fs.name)
            assert sorted(m["n"] for m in cont["modes"]) == sorted(set(unstable) | {0})
            for m in cont["modes"]:
                a = rates[m["n"]]
                assert m["growth_rate"] == pytest.approx(a, rel=1e-8, abs=1e-8)
                assert m["growth_over_delay"] == pytest.approx(np.exp(a * d.delay.true), rel=1e-7)
                assert m["feasibility"] == pytest.approx(eps * np.exp(a * d.delay.upper), rel=1e-7)
            worst = max(rates.values())
            assert cont["growth_over_delay"] == pytest.approx(np.exp(worst * d.delay.true), rel=1e-7)
    worst = max(rep["fields"][f]["feasibility"] for f in ("u", "z"))
    assert rep["verdict"] == ("ill-conditioned" if worst > FEASIBILITY_LIMIT else "ok")


def test_paper_design_numbers_of_the_readme():
    """README: nine u-modes (|n| <= 4) and seven z-modes unstable; exp(39.8) = 1.9e17 over D = 2."""
    rep = check_design(load_design(ROOT / "designs" / "paper.toml")).to_dict()
    assert rep["fields"]["u"]["unstable_modes"] == [0, 1, 2, 3, 4]
    assert len(rep["fields"]["z"]["unstable_modes"]) == 4  # 0 and +-1..3: seven modes
    assert f"{rep['fields']['u']['growth_over_delay']:.2g}" == "1.9e+17"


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
