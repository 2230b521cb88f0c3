"""Outputs that are never half-written, one line for every failure, runs that repeat exactly.

* a real `formation simulate` subprocess sent SIGTERM or SIGINT mid-run leaves --out as it was
  (the previous run byte for byte, or nothing) and no staging directory or lock beside it; so does
  a `formation codegen` sent SIGINT mid-compile, and no compiler pass outlives it;
* a run killed outright (SIGKILL) leaves --out as it was; the next run takes the dead run's lock
  and removes its staging;
* two runs into one --out at once: one wins whole, the other refuses at once with one line;
* the swap defers a signal that arrives during it, and completes;
* the last-resort handler: an internal error is one line and exit 70, a MemoryError one line and
  exit 2, FORMATION_DEBUG=1 shows the traceback;
* the same design and options give the same `run_fingerprint` (summary without timing fields,
  every netCDF value), the same summary.json bytes but for its timing lines and identical netCDF
  datasets (read by xarray, apart from the fingerprint), twice in one process and in two further
  processes on one and on two BLAS threads (the commands have no worker pool of their own).
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import xarray as xr
from click.testing import CliRunner
from support import CC, IN_CI, design_path
from test_simulate import small

from toolkit.cli import main
from toolkit.exceptions import Interrupted, OutputError
from toolkit.io import atomic as atomic_mod
from toolkit.io import exclusive_lock, interruptible, output_directory, replace_directory, run_group
from toolkit.sim.outputs import (
    COMPANION,
    SUMMARY,
    TIMING_KEYS,
    TRAJECTORY,
    comparable_summary,
    run_fingerprint,
)

#: The subprocess runs use the uncompiled controller (no C compiled for these designs).
_ENV = {**os.environ, "CC": "no-such-compiler", "PYTHONWARNINGS": "ignore::UserWarning", "MPLBACKEND": "Agg"}


def _tree(d: Path) -> dict:
    """Every file below d with its SHA-256."""
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.rglob("*")) if p.is_file()}


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "toolkit.cli", *map(str, args)]


def _design(tmp_path, t_end: float) -> Path:
    p = tmp_path / f"run-{t_end:g}.toml"
    p.write_text(small(t_end=t_end, text=True))
    return p


def _wait_for(pred, timeout: float = 60.0, what: str = "the run to start") -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


@pytest.mark.parametrize("sig, previous", [(signal.SIGTERM, True), (signal.SIGINT, False)], ids=["TERM", "INT"])
def test_signal_mid_run_leaves_the_previous_output(tmp_path, sig, previous):
    out = tmp_path / "run"
    if previous:
        first = subprocess.run(_cli("simulate", _design(tmp_path, 0.05), "--out", out, "--quiet", "--no-figures",
                                    "--no-compare"),
                               env=_ENV, capture_output=True, text=True, check=False)
        assert first.returncode == 0, first.stderr
    before = _tree(out) if previous else None
    proc = subprocess.Popen(_cli("simulate", _design(tmp_path, 60.0), "--out", out, "--quiet", "--no-figures"),
                            env=_ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: any(p.name.startswith(".run.partial-") for p in tmp_path.iterdir()) or proc.poll() is not None)
        time.sleep(1.0)  # inside the time loop
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 128 + sig, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("interrupted (") and "Traceback" not in err, err
    assert (_tree(out) == before) if previous else not out.exists()
    assert _leftovers(out) == []


def test_two_runs_into_the_same_out_one_wins_whole_the_other_refuses(tmp_path):
    """Both start at once and race for the lock: one runs (4 s simulated, well over a second),
    the other arrives within the start-up jitter and refuses at once, naming the winner's pid."""
    out = tmp_path / "run"
    design = _design(tmp_path, 4.0)
    args = _cli("simulate", design, "--out", out, "--quiet", "--no-figures", "--no-compare")
    procs = [subprocess.Popen(args, env=_ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    try:
        results = [(p, *p.communicate(timeout=300)) for p in procs]
    finally:
        for p in procs:
            p.kill()
    codes = sorted(p.returncode for p, _, _ in results)
    assert codes == [0, 2], [(p.returncode, err) for p, _, err in results]
    winner = next(p for p, _, _ in results if p.returncode == 0)
    loser_err = next(err for p, _, err in results if p.returncode == 2)
    lines = [ln for ln in loser_err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--out" in lines[0] and "another run" in lines[0], loser_err
    assert f"pid {winner.pid}" in lines[0]
    summary = json.loads((out / SUMMARY).read_text())
    assert summary["samples"] == 401 and sorted(p.name for p in out.iterdir()) == [SUMMARY, "trajectory.nc"]
    assert _leftovers(out) == []


def _children(pid: int) -> list[int]:
    """The child processes of pid's main thread (Linux /proc; [] once pid is gone)."""
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    """pid runs (a zombie, dead but not yet reaped by its new parent, does not count)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


_PROC_CHILDREN = Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").exists()


@pytest.mark.skipif(not _PROC_CHILDREN and not IN_CI, reason="needs Linux /proc/PID/task/TID/children")
def test_an_interrupted_build_leaves_the_previous_output_and_no_compiler(tmp_path):
    """A previous output (sources of a small design), then the 51 x 50 design (its -O3 compile
    takes seconds) interrupted while gcc's cc1 runs: exit 130, one line, DIR byte for byte as it
    was, nothing beside it, and neither the gcc driver nor its passes still running."""
    if CC is None:
        pytest.fail("no C compiler found: this test interrupts a compile (set $CC or install gcc)")
    out = tmp_path / "gen"
    res = CliRunner().invoke(main, ["codegen", str(_design(tmp_path, 0.05)), "--out", str(out), "--no-build"])
    assert res.exit_code == 0, res.output
    before = _tree(out)
    proc = subprocess.Popen(_cli("codegen", design_path("lam10-delay2"), "--out", out),
                            env={**os.environ, "MPLBACKEND": "Agg"}, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        def passes() -> list[int]:
            return [g for c in _children(proc.pid) for g in _children(c)]

        _wait_for(lambda: passes() or proc.poll() is not None)
        assert proc.poll() is None, proc.communicate()
        compilers = _children(proc.pid) + passes()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("interrupted (SIGINT)") and "Traceback" not in err, err
    assert _tree(out) == before and _leftovers(out) == []
    # the compile had seconds to go: a pass left running (orphaned) would still be alive
    _wait_for(lambda: not any(map(_alive, compilers)), timeout=3, what=f"the compiler's processes {compilers} to end")


_STARTS_AND_SLEEPS = """
import sys, time
from toolkit.io import output_directory
with output_directory(sys.argv[1], marker="m") as staged:
    (staged.path / "m").write_text("new")
    print("ready", flush=True)
    time.sleep(120)
"""


def test_a_killed_run_leaves_the_output_and_the_next_run_clears_its_staging(tmp_path):
    dest = tmp_path / "out"
    with output_directory(dest, marker="m") as staged:
        (staged.path / "m").write_text("old")
    proc = subprocess.Popen([sys.executable, "-c", _STARTS_AND_SLEEPS, str(dest)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
    finally:
        proc.kill()
        proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    assert (dest / "m").read_text() == "old"
    left = _leftovers(dest)  # what SIGKILL leaves: the staging and the lock file (its flock is gone)
    assert ".out.lock" in left and any(n.startswith(".out.partial-") for n in left), left
    with output_directory(dest, marker="m") as staged:
        (staged.path / "m").write_text("next")
    assert (dest / "m").read_text() == "next" and _leftovers(dest) == []


def test_an_interrupted_caller_stops_its_child_process_group(tmp_path):
    """run_group's child starts a grandchild; SIGTERM to this process (Interrupted) stops both."""
    pid_file = tmp_path / "grandchild"
    script = f"sleep 60 & echo $! > {pid_file}; wait"

    def signal_when_started():
        _wait_for(pid_file.exists, timeout=10)
        os.kill(os.getpid(), signal.SIGTERM)

    sender = threading.Thread(target=signal_when_started, daemon=True)
    with pytest.raises(Interrupted), interruptible():
        sender.start()
        run_group(["sh", "-c", script], grace=2.0)
    sender.join()
    grandchild = int(pid_file.read_text())
    _wait_for(lambda: not _alive(grandchild), timeout=5, what="the grandchild to end")
    done = run_group(["sh", "-c", "echo out; echo err >&2; exit 3"])
    assert (done.returncode, done.stdout, done.stderr) == (3, "out\n", "err\n")


def test_a_signal_during_the_swap_is_delivered_after_it(tmp_path, monkeypatch):
    dest, new = tmp_path / "out", tmp_path / "new"
    dest.mkdir()
    (dest / "old.txt").write_text("old")
    new.mkdir()
    (new / "new.txt").write_text("new")
    real = atomic_mod._exchange

    def exchange_with_a_signal(a, b):
        os.kill(os.getpid(), signal.SIGTERM)  # arrives in the middle of the swap
        return real(a, b)

    monkeypatch.setattr(atomic_mod, "_exchange", exchange_with_a_signal)
    with pytest.raises(Interrupted) as info, interruptible():
        replace_directory(new, dest)
    assert info.value.signum == signal.SIGTERM
    assert sorted(p.name for p in dest.iterdir()) == ["new.txt"] and not new.exists()


def test_the_two_rename_swap_gives_the_same_result(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic_mod, "_exchange", lambda a, b: False)  # a kernel without RENAME_EXCHANGE
    dest = tmp_path / "out"
    for content in ("first", "second"):
        with output_directory(dest, marker="m") as staged:
            (staged.path / "m").write_text(content)
        assert (dest / "m").read_text() == content and _leftovers(dest) == []


def test_output_directory_refuses_a_foreign_directory_and_a_held_lock(tmp_path):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("keep me")
    with pytest.raises(OutputError, match="not a previous output"), output_directory(foreign, marker=SUMMARY):
        pass
    assert (foreign / "thesis.tex").read_text() == "keep me"
    out = tmp_path / "o"
    with exclusive_lock(out):
        assert (tmp_path / ".o.lock").read_text().strip() == str(os.getpid())
        with pytest.raises(OutputError, match="another run"), exclusive_lock(out):
            pass
    assert not (tmp_path / ".o.lock").exists()  # removed on release
    with pytest.raises(RuntimeError), output_directory(out, marker=SUMMARY) as staged:
        (staged.path / SUMMARY).write_text("{}")
        raise RuntimeError("failed mid-write")
    assert not out.exists() and list(tmp_path.iterdir()) == [foreign]


def test_internal_errors_are_one_line_with_their_own_exit_code(monkeypatch, tmp_path):
    design = _design(tmp_path, 0.05)
    monkeypatch.delenv("FORMATION_DEBUG", raising=False)

    def boom(*a, **k):
        raise KeyError("a bug")

    command = sys.modules["toolkit.cli.check"]  # the module (toolkit.cli.check is also the command)
    monkeypatch.setattr(command, "check_design", boom)
    res = CliRunner().invoke(main, ["check", str(design)])
    assert res.exit_code == 70 and res.stderr.count("\n") == 1 and "internal error (KeyError" in res.stderr

    def no_memory(*a, **k):
        raise MemoryError

    monkeypatch.setattr(command, "check_design", no_memory)
    res = CliRunner().invoke(main, ["check", str(design)])
    assert res.exit_code == 2 and res.stderr.count("\n") == 1 and "out of memory" in res.stderr
    monkeypatch.setattr(command, "check_design", boom)
    monkeypatch.setenv("FORMATION_DEBUG", "1")
    res = CliRunner().invoke(main, ["check", str(design)])
    assert isinstance(res.exception, KeyError)  # re-raised: the traceback is shown


def _simulate_in_process(design: Path, out: Path, *extra: str):
    res = CliRunner().invoke(main, ["simulate", str(design), "--out", str(out), "--quiet", "--no-figures", *extra])
    assert res.exit_code == 0, res.output
    return run_fingerprint(out)


def _untimed_lines(summary: Path) -> list[bytes]:
    """summary.json's bytes, line by line (one key a line), without the timing fields' lines."""
    lines = summary.read_bytes().splitlines()
    kept = [ln for ln in lines if not any(f'"{k}":'.encode() in ln for k in TIMING_KEYS)]
    assert len(lines) - len(kept) >= len(TIMING_KEYS)  # the run's own, and the companion's
    return kept


def _dataset(path: Path) -> xr.Dataset:
    with xr.open_dataset(path, engine="netcdf4") as ds:
        ds = ds.load()
    ds.attrs = {k: v for k, v in ds.attrs.items() if k not in TIMING_KEYS}
    return ds


def test_same_design_same_outputs_twice_and_on_one_or_two_threads(tmp_path, monkeypatch):
    """a, b: twice in this process; c, d: two more processes at once, on 1 and 2 BLAS threads."""
    monkeypatch.setenv("CC", "no-such-compiler")
    design = _design(tmp_path, 0.3)
    a = _simulate_in_process(design, tmp_path / "a")
    b = _simulate_in_process(design, tmp_path / "b")
    procs = []
    for name, threads in (("c", "1"), ("d", "2")):
        env = {**_ENV, "OPENBLAS_NUM_THREADS": threads, "OMP_NUM_THREADS": threads, "MKL_NUM_THREADS": threads}
        procs.append(subprocess.Popen(_cli("simulate", design, "--out", tmp_path / name, "--quiet", "--no-figures"),
                                      env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    assert a == b == run_fingerprint(tmp_path / "c") == run_fingerprint(tmp_path / "d")
    runs = [tmp_path / k for k in "abcd"]
    # apart from the fingerprint: the bytes of summary.json, and every netCDF variable through xarray
    assert all(_untimed_lines(r / SUMMARY) == _untimed_lines(runs[0] / SUMMARY) for r in runs[1:])
    texts = {r.name: json.dumps(comparable_summary(json.loads((r / SUMMARY).read_text()))) for r in runs}
    assert len(set(texts.values())) == 1
    for name in (TRAJECTORY, COMPANION):
        first = _dataset(runs[0] / name)
        for r in runs[1:]:
            xr.testing.assert_identical(_dataset(r / name), first)
    # the fingerprint does see the run: another design differs
    assert _simulate_in_process(_design(tmp_path, 0.2), tmp_path / "e", "--no-compare") != a
