"""The guarantees of tests/test_reliability.py for the commands of the analysis and the exported
model (robustness, roa, export):

* `formation roa` gives the same JSON (without its timing fields and the worker count) on one
  and on two worker processes;
* a `formation roa` subprocess sent SIGTERM (to it alone) or SIGINT (to its process group, as a
  terminal's Ctrl-C) mid-search exits 143 or 130 with one line, leaves --out as it was and
  nothing beside it, and no worker process outlives it;
* robustness, roa and export write --out through a staging directory and a lock: a directory of
  other files is refused untouched, a held lock is refused naming its pid, a previous output is
  replaced whole (no staging or lock left);
* their last line of defence: a numerical failure is one line and exit 2, a bug one line and
  exit 70.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from support import IN_CI, design_path
from test_reliability import _alive, _children, _cli, _leftovers, _tree, _wait_for

from toolkit.cli import main
from toolkit.io import exclusive_lock

_ENV = {**os.environ, "CC": "no-such-compiler", "PYTHONWARNINGS": "ignore::UserWarning", "MPLBACKEND": "Agg"}
_PROC_CHILDREN = Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").exists()


def _small(tmp_path, M=13, N=10, sample_time=0.05, implementation="paper") -> Path:
    """lam12-delay05 on M x N agents, K = 10 (D/K = 0.05 s >= Ts), the law as printed."""
    text = design_path("lam12-delay05").read_text()
    text = text.replace("M = 51", f"M = {M}").replace("N = 50", f"N = {N}").replace("actuator_nodes = 51",
                                                                                      "actuator_nodes = 11")
    text = text.replace("sample_time = 0.01", f"sample_time = {sample_time}")
    p = tmp_path / f"small-{M}x{N}-{sample_time:g}.toml"
    p.write_text(text + f'\n[control]\nimplementation = "{implementation}"\n')
    return p


def _untimed(doc):
    """The roa report without what differs by design between runs: wall and CPU times, workers."""
    if isinstance(doc, dict):
        return {k: _untimed(v) for k, v in doc.items() if k not in ("wall_time_s", "wall_s", "cpu_s", "workers")}
    if isinstance(doc, list):
        return [_untimed(v) for v in doc]
    return doc


def test_roa_is_the_same_on_one_and_two_workers(tmp_path, monkeypatch):
    """Both laws at the design's delay on 13 x 10 agents (the printed law's radius found by
    bisection), t_end 6 s; the uncompiled step."""
    monkeypatch.setenv("CC", "no-such-compiler")
    design = _small(tmp_path)
    docs = []
    for workers in ("1", "2"):
        res = CliRunner().invoke(main, ["roa", str(design), "--json", "--quiet", "--delays", "1", "--t-end", "6",
                                        "--workers", workers])
        assert res.exit_code == 0, res.output
        docs.append(json.loads(res.stdout))
    assert [d["settings"]["workers"] for d in docs] == [1, 2]
    assert _untimed(docs[0]) == _untimed(docs[1])
    runs = [r for e in docs[0]["empirical"].values() for r in e["runs"]]
    assert len(runs) > 2 * 5 and any(not r["regulated"] for r in runs)  # more than the scans: a bisection
    assert json.dumps(_untimed(docs[0]), sort_keys=True) == json.dumps(_untimed(docs[1]), sort_keys=True)


@pytest.mark.skipif(not _PROC_CHILDREN and not IN_CI, reason="needs Linux /proc/PID/task/TID/children")
@pytest.mark.parametrize("sig, group", [(signal.SIGTERM, False), (signal.SIGINT, True)], ids=["TERM", "INT-group"])
def test_an_interrupted_roa_stops_its_workers_and_keeps_the_output(tmp_path, sig, group):
    """21 x 16 agents at Ts = 2 ms (runs of seconds) on two workers: the signal arrives while both
    run; the command ends within seconds, not after the queued runs; the previous output (a report
    of an earlier search) stays byte for byte."""
    out = tmp_path / "roa"
    out.mkdir()
    (out / "roa.json").write_text('{"previous": true}\n')
    before = _tree(out)
    args = _cli("roa", _small(tmp_path, 21, 16, 0.002), "--quiet", "--json", "--law", "paper", "--delays", "1",
                "--t-end", "20", "--workers", "2", "--out", out)
    proc = subprocess.Popen(args, env=_ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=group)
    try:
        _wait_for(lambda: len(_children(proc.pid)) >= 2 or proc.poll() is not None, what="the pool's workers")
        time.sleep(1.0)  # the workers are in their runs
        workers = _children(proc.pid)
        assert proc.poll() is None and len(workers) >= 2, proc.communicate()
        sent = time.monotonic()
        if group:
            os.killpg(proc.pid, sig)  # every process of the group, as Ctrl-C in a terminal
        else:
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
        took = time.monotonic() - sent
    finally:
        proc.kill()
    assert proc.returncode == 128 + sig, err
    # at once: the queued runs (seconds each, the search 13 s on two idle cores) are not waited for
    assert took < 6.0, took
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("interrupted (") and "Traceback" not in err, err
    assert _tree(out) == before and _leftovers(out) == []
    _wait_for(lambda: not any(map(_alive, workers)), timeout=5, what=f"the workers {workers} to end")


_COMMANDS = {  # command -> (extra arguments, the file every output of it holds)
    "robustness": (["--json"], "robustness.json"),
    "roa": (["--quiet", "--json", "--law", "paper", "--delays", "1", "--t-end", "1", "--workers", "1"], "roa.json"),
    "export": ([], "layout.json"),
}


@pytest.mark.parametrize("command", sorted(_COMMANDS))
def test_out_is_written_whole_refused_when_foreign_or_locked(tmp_path, monkeypatch, command):
    monkeypatch.setenv("CC", "no-such-compiler")
    extra, marker = _COMMANDS[command]
    design = _small(tmp_path)
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("keep me")
    res = CliRunner().invoke(main, [command, str(design), "--out", str(foreign), *extra])
    assert res.exit_code == 2 and "not a previous output" in res.stderr and res.stderr.count("\n") == 1, res.output
    assert [p.name for p in foreign.iterdir()] == ["thesis.tex"]
    out = tmp_path / "out"
    with exclusive_lock(out):
        res = CliRunner().invoke(main, [command, str(design), "--out", str(out), *extra])
    assert res.exit_code == 2 and f"another run (pid {os.getpid()})" in res.stderr, res.output
    assert not out.exists()
    out.mkdir()
    (out / marker).write_text("an earlier output")
    (out / "stale.txt").write_text("of the earlier output")
    res = CliRunner().invoke(main, [command, str(design), "--out", str(out), *extra])
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in out.iterdir())
    assert marker in names and "stale.txt" not in names and (out / marker).read_text() != "an earlier output"
    assert _leftovers(out) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["mine", "out", design.name]


_FAILING = {  # command -> (module attribute the command calls first on the way to its result)
    "robustness": ("toolkit.cli.robustness", "DesignLoops"),
    "roa": ("toolkit.cli.roa", "empirical_roa"),
    "export": ("toolkit.cli.export", "export_model"),
}


@pytest.mark.parametrize("command", sorted(_FAILING))
def test_numerical_failures_and_bugs_are_one_line(tmp_path, monkeypatch, command):
    monkeypatch.delenv("FORMATION_DEBUG", raising=False)
    module, name = _FAILING[command]
    extra, _ = _COMMANDS[command]
    design = _small(tmp_path)
    out = tmp_path / "out"
    for exc, code, text in ((FloatingPointError("overflow in exp"), 2, "numerical failure (FloatingPointError"),
                            (KeyError("a bug"), 70, "internal error (KeyError")):
        def fails(*a, exc=exc, **k):
            raise exc

        monkeypatch.setattr(sys.modules[module], name, fails)
        res = CliRunner().invoke(main, [command, str(design), "--out", str(out), *extra])
        assert res.exit_code == code and res.stderr.count("\n") == 1 and text in res.stderr, res.output
        assert not out.exists() and _leftovers(out) == []
