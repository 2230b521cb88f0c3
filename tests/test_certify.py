"""`formation certify`: sweeps, the batch (rows, index, resume, a dying worker, Ctrl-C), the
engines (a process pool and a Dask LocalCluster give the same certificates), the report pages in
a real browser (headless Chromium), and the exit codes."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import tomllib
from click.testing import CliRunner
from support import IN_CI, toml_doc

from toolkit.certify import CertifySettings, Engine, expand_inputs, load_sweep, run_batch
from toolkit.certify.task import certify_task
from toolkit.cli import main

TINY = {"grid": {"M": 11, "N": 8, "tolerance": 1e-12, "actuator_nodes": 11}, "simulation": {"t_end": 1.0, "sample_time": 0.05}}


def _toml(doc: dict) -> str:
    """A design document as TOML: top-level scalars, tables, sub-tables ([u.initial]), and the
    Fourier tables f, g inline."""

    def value(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{json.dumps(k)} = {value(x)}" for k, x in v.items()) + " }"
        return repr(v)

    out = [f"{k} = {value(v)}" for k, v in doc.items() if not isinstance(v, dict)]

    def table(name: str, t: dict) -> None:
        out.append(f"\n[{name}]")
        out.extend(f"{k} = {value(v)}" for k, v in t.items() if not isinstance(v, dict) or k in ("f", "g"))
        for k, v in t.items():
            if isinstance(v, dict) and k not in ("f", "g"):
                table(f"{name}.{k}", v)

    for k, v in doc.items():
        if isinstance(v, dict):
            table(k, v)
    return "\n".join(out) + "\n"


def tiny_design(tmp_path: Path, name: str, base: str = "lam10-delay2", **tables) -> Path:
    """A fast variant of a shipped design (11 x 8 agents, 1 s) written as a TOML file."""
    doc = toml_doc(base)
    doc["name"] = name
    for k, v in {**TINY, **tables}.items():
        doc[k] = {**doc.get(k, {}), **v}
    path = tmp_path / f"{name}.toml"
    path.write_text(_toml(doc), encoding="utf-8")
    tomllib.loads(path.read_text())  # valid TOML
    return path


def test_sweep_expands_the_product_and_names_bad_members(tmp_path):
    tiny_design(tmp_path, "base")
    sweep = tmp_path / "s.toml"
    sweep.write_text(
        'name = "sw"\nbase = "base.toml"\n[axes]\n"u.lam" = [8, 10]\n'
        '"delay.true" = { start = 1.0, stop = 5.0, num = 3 }\n'
    )
    s = load_sweep(sweep)
    assert s.shape == (2, 3) and len(s.members) == 6
    assert [m.coords["delay.true"] for m in s.members[:3]] == [1.0, 3.0, 5.0]
    bad = [m for m in s.members if m.error]
    assert len(bad) == 2 and all("delay.true" in m.error for m in bad)  # 5 > delay.upper = 4
    assert all(m.design.u.target.lam == m.coords["u.lam"] for m in s.members if m.design)


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ('base = "base.toml"\n', "axes"),
        ('[axes]\n"u.lam" = [1]\n', "base"),
        ('base = "base.toml"\nextra = 1\n[axes]\n"u.lam" = [1]\n', "extra"),
        ('base = "base.toml"\n[axes]\n"u.lam" = { start = 1, num = 2 }\n', "axes.u.lam"),
        ('base = "base.toml"\n[axes]\n"nosuch.key" = [1]\n', "axes.nosuch.key"),
    ],
)
def test_bad_sweep_files_name_their_key(tmp_path, text, key):
    tiny_design(tmp_path, "base")
    (tmp_path / "s.toml").write_text(text)
    try:
        s = load_sweep(tmp_path / "s.toml")
    except Exception as exc:  # noqa: BLE001
        assert str(exc).startswith(f"{key}:"), exc
    else:
        assert all(m.error and m.error.startswith(f"{key}:") for m in s.members), s.members


def _crash_on(member, out_dir, settings, stage=None):
    """A stand-in task: the design named 'crash' kills its worker (as the out-of-memory killer
    would); the others certify."""
    if member.name == "crash":
        os.kill(os.getpid(), signal.SIGKILL)
    return certify_task(member, out_dir, settings, stage)


def test_batch_rows_index_resume_and_a_dying_worker(tmp_path):
    good = tiny_design(tmp_path, "good")
    crash = tiny_design(tmp_path, "crash")
    bad = tmp_path / "broken.toml"
    bad.write_text(good.read_text().replace("rho = 0.05", "rho = 1.5"))
    members = expand_inputs([good, crash, bad])
    out = tmp_path / "out"
    res = run_batch(members, out, CertifySettings(quick=True), Engine("process-pool", workers=2), task=_crash_on)
    rows = {r["name"]: r for r in res.rows}
    assert [r["name"] for r in res.rows] == ["good", "crash", "broken"]
    assert rows["broken"]["verdict"] == "error" and rows["broken"]["reasons"][0].startswith("adaptation.rho:")
    assert rows["crash"]["verdict"] == "error" and "died (signal SIGKILL)" in rows["crash"]["reasons"][0]
    assert rows["good"]["verdict"] in ("certified", "not-certified")
    assert res.exit_code == 1
    index = json.loads((out / "index.json").read_text())
    assert set(index) == {"designs", "engine", "started", "finished"} and index["finished"]
    assert index["engine"] == {"kind": "process-pool", "workers": 2}
    cert = json.loads((out / rows["good"]["certificate"]).read_text())
    for key in ("schema_version", "digest", "conditioning", "gains", "sampled_loop", "simulations", "roa", "verdict",
                "reasons", "wall_time_s", "toolkit_version", "casadi_version"):
        assert key in cert, key
    assert (out / rows["good"]["report"]).is_file()
    assert not list(out.glob(".*"))  # no temporary directory left behind
    stamp = (out / rows["good"]["certificate"]).stat().st_mtime_ns
    again = run_batch(members, out, CertifySettings(quick=True), Engine("process-pool", workers=2), task=_crash_on)
    assert {r["name"]: r["resumed"] for r in again.rows} == {"good": True, "crash": False, "broken": False}
    assert (out / rows["good"]["certificate"]).stat().st_mtime_ns == stamp


def _dense_radius(design, D: float) -> float:
    """max |eig| of the implemented loop with the delay known, from dense matrices of every class
    (independent of the analysis' argument-principle radius)."""
    from toolkit.analysis.lagloop import LagLoop
    from toolkit.analysis.loopmodel import CommandFilterModel, DesignLoops
    from toolkit.analysis.timing import LoopTiming

    loops, Ts = DesignLoops(design), design.simulation.sample_time
    filt = CommandFilterModel.of(design, D, Ts, design.control.implementation)
    r = 0.0
    for fs in design.fields:
        fl = loops.field(fs.name, D)
        for j in fl.classes:
            loop = LagLoop.build(fl, j, LoopTiming(D, Ts, loops.K, "foh"), filt)
            r = max(r, float(np.max(np.abs(np.linalg.eigvals(loop.dense_closed())))))
    return r


def test_sections_agree_with_independent_computations(tmp_path):
    """The sampled_loop rows against dense eigenvalues; the gap D/K < Ts named with a fix that
    removes it; the roa verdict against a run of its own at r = 1; the verdict from the sections."""
    from toolkit.certify import certify_design
    from toolkit.model.loader import load_design
    from toolkit.sim.loop import simulate
    from toolkit.sim.options import SimulationOptions

    d = load_design(tiny_design(tmp_path, "gap"))
    cert = certify_design(d, tmp_path, CertifySettings(quick=True))
    loop = cert.section("sampled_loop")
    gaps = [row for row in loop.data["known_delay"] if not row["admissible"]]
    K, Ts = d.grid.actuator_nodes - 1, d.simulation.sample_time
    assert gaps and all(row["delay"] < K * Ts for row in gaps)
    assert all(row["delay"] >= K * Ts * (1 - 1e-9) for row in loop.data["known_delay"] if row["admissible"])
    fix = int(d.delay.lower / Ts) + 1
    assert loop.passed is False and any(f"grid.actuator_nodes <= {fix}" in r for r in loop.reasons)
    for row in loop.data["known_delay"]:
        if row["admissible"]:
            assert abs(row["spectral_radius"] - _dense_radius(d, row["delay"])) <= 1e-6 * row["spectral_radius"], row
    assert cert.verdict == "not-certified" and any(r in cert.reasons for r in loop.reasons)
    # the fix the reason names: every delay of [D_lo, D_hi] admissible
    fixed = load_design(tiny_design(tmp_path, "fixed", grid={"actuator_nodes": fix}))
    cert2 = certify_design(fixed, tmp_path, CertifySettings(quick=True))
    rows = cert2.section("sampled_loop").data["known_delay"]
    assert all(row["admissible"] for row in rows)
    assert cert2.section("sampled_loop").passed == all(row["spectral_radius"] < 1 for row in rows)
    # roa: r = 1 of the design's own law, run here with the search's settings
    roa = cert2.section("roa")
    own = simulate(fixed, SimulationOptions(initial_line="hold", t_end=2 * fixed.simulation.t_end, stop_ratio=1e-6,
                                            output_interval=2 * fixed.simulation.t_end))
    regulated = not own.diverged and own.error_total[-1] <= 1e-6 * own.error_total[0]
    assert roa.passed == regulated and ((roa.data["radius"] or 0.0) >= 1.0) == regulated, (roa.data, own.error_total[-1])
    required = [cert2.section(n) for n in ("conditioning", "sampled_loop", "simulations", "roa")]
    assert (cert2.verdict == "certified") == all(s.passed for s in required)


def test_cli_exit_codes_and_bad_invocations(tmp_path):
    runner = CliRunner()
    for args, text in (
        ([], "give design files"),
        (["nosuch.toml"], "no such file"),
        (["--workers", "0", str(tiny_design(tmp_path, "a"))], "--workers"),
        (["--workers", "2", "--scheduler", "tcp://x:1", str(tmp_path / "a.toml")], "exclude"),
    ):
        r = runner.invoke(main, ["certify", *args, "--out", str(tmp_path / "o"), "--quiet"])
        assert r.exit_code == 2, (args, r.output)
        assert text in r.output and r.output.count("\n") == 1 and "Traceback" not in r.output


def _certificate_numbers(path: Path) -> dict:
    cert = json.loads(path.read_text())
    drop = {"wall_time_s", "seconds", "stages", "wall_time", "compile_seconds"}

    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in drop and not k.endswith("wall_time_s")}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x

    return strip(cert)


def test_dask_local_cluster_gives_the_process_pools_certificates(tmp_path):
    distributed = pytest.importorskip("distributed") if not IN_CI else __import__("distributed")
    design = tiny_design(tmp_path, "d")
    members = expand_inputs([design])
    pool = run_batch(members, tmp_path / "pool", CertifySettings(quick=True), Engine("process-pool", workers=1))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = run_batch(members, tmp_path / "dask", CertifySettings(quick=True), Engine("dask", address=cluster.scheduler_address))
    assert [r["verdict"] for r in pool.rows] == [r["verdict"] for r in dask.rows]
    a = _certificate_numbers(tmp_path / "pool" / pool.rows[0]["certificate"])
    b = _certificate_numbers(tmp_path / "dask" / dask.rows[0]["certificate"])
    assert a == b
    assert json.loads((tmp_path / "dask" / "index.json").read_text())["engine"]["kind"] == "dask"


def test_sweep_writes_results_nc_and_a_verdict_map(tmp_path):
    import xarray as xr

    tiny_design(tmp_path, "base")
    (tmp_path / "s.toml").write_text('name = "sw"\nbase = "base.toml"\n[axes]\n"u.lam" = [9, 10]\n"delay.true" = [2.0, 9.0]\n')
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["certify", "--sweep", str(tmp_path / "s.toml"), "--out", str(out), "--quick", "--quiet"])
    assert r.exit_code == 1, r.output
    ds = xr.open_dataset(out / "results.nc")
    assert ds["verdict"].dims == ("u_lam", "delay_true") and ds["verdict"].shape == (2, 2)
    assert (ds["verdict"].sel(delay_true=9.0).values == -1).all()  # beyond delay.upper: error rows
    assert ds["conditioning__feasibility"].notnull().sum() == 2
    assert (out / "verdict_map.png").stat().st_size > 1000


def test_interrupt_leaves_only_whole_certificates(tmp_path):
    files = [tiny_design(tmp_path, f"d{i}") for i in range(3)]
    out = tmp_path / "out"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    p = subprocess.Popen([sys.executable, "-m", "toolkit.cli", "certify", *map(str, files), "--out", str(out),
                          "--workers", "1", "--quiet"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline and not list(out.glob("d*/certificate.json")):
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    for d in out.iterdir():
        if d.is_dir():
            assert not d.name.startswith("."), d  # no temporary directory left
            json.loads((d / "certificate.json").read_text())  # whole
            assert (d / "report.html").is_file()
    index = json.loads((out / "index.json").read_text())
    assert index["finished"] is None and len(index["designs"]) == 3


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
HARNESS = """<script>
window.__errors = [];
window.addEventListener("error", function (e) { window.__errors.push(String(e.message || e.type)); }, true);
(function () { var err = console.error; console.error = function () { window.__errors.push(Array.prototype.join.call(arguments, " ")); err.apply(console, arguments); }; })();
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  document.title = "CHECK " + JSON.stringify({rows: document.querySelectorAll("#designs tbody tr").length,
    images: imgs.length, broken: imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); }).length,
    errors: window.__errors});
});
</script>"""


def _in_browser(page: Path, tmp_path: Path) -> dict:
    """Open a page (with the checking harness injected first) in headless Chromium; the checks."""
    if CHROMIUM is None:
        pytest.fail("headless Chromium is needed (.ci/run installs the Debian package chromium)")
    probe = page.with_name(f"probe-{page.name}")
    probe.write_text(page.read_text().replace("<head>", "<head>" + HARNESS, 1))
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={tmp_path / 'chromium'}", "--allow-file-access-from-files", "--virtual-time-budget=5000",
           "--dump-dom", probe.as_uri()]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    probe.unlink()
    title = r.stdout.split("<title>", 1)[1].split("</title>", 1)[0]
    assert title.startswith("CHECK "), (title, r.stderr[-2000:])
    return json.loads(title[6:].replace("&quot;", '"'))


def test_reports_render_in_a_real_browser(tmp_path):
    files = [tiny_design(tmp_path, "a"), tiny_design(tmp_path, "b", base="complex-spiral")]
    bad = tmp_path / "bad.toml"
    bad.write_text("this is not toml")
    out = tmp_path / "out"
    r = CliRunner().invoke(main, ["certify", *map(str, files), str(bad), "--out", str(out), "--quick", "--quiet"])
    assert r.exit_code == 1, r.output
    index = _in_browser(out / "index.html", tmp_path)
    assert index["rows"] == 3 and index["broken"] == 0 and index["errors"] == [], index
    assert index["images"] >= 2
    report = _in_browser(out / "a" / "report.html", tmp_path)
    assert report["broken"] == 0 and report["errors"] == [] and report["images"] >= 2, report
