"""Hostile input: random design files (tests/fuzzing.py) against the loader and every command.

The loader either returns a Design or raises DesignError naming a key, on one line; nothing else
escapes it.  Every command (check, gains, simulate, codegen, robustness, roa, export) answers such
a file with exit 0 or 2 (3 for a diverged simulation), never a traceback and never exit 70 (an
internal error); those that write --out write it whole or not at all.  The examples are derandomised and no
example database is kept (the profile below); FORMATION_FUZZ_SCALE multiplies their numbers
(docs/reliability.md lists the counts CI runs), FORMATION_FUZZ_RANDOM=1 draws new ones."""

from __future__ import annotations

import os
import warnings
import zlib
from pathlib import Path

import pytest
from click.testing import CliRunner
from fuzzing import cheap, command_documents, texts, toml_text
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import storage_directory

from toolkit.cli import main
from toolkit.exceptions import CompilerWarning, DesignError
from toolkit.model.design import Design
from toolkit.model.loader import load_design

SCALE = float(os.environ.get("FORMATION_FUZZ_SCALE", "1"))
#: FORMATION_FUZZ_RANDOM=1: new examples each run (with pytest --hypothesis-seed=N to repeat one)
RANDOM = os.environ.get("FORMATION_FUZZ_RANDOM", "") == "1"
settings.register_profile(
    "fuzz", database=None, derandomize=not RANDOM, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture],
)

#: Examples per test in CI (times FORMATION_FUZZ_SCALE).
EXAMPLES = {"loader": 3000, "check": 150, "gains": 60, "simulate": 30, "codegen": 15, "robustness": 8, "roa": 5,
            "export": 8}


def _examples(name: str) -> int:
    return max(1, int(EXAMPLES[name] * SCALE))


def _fuzz(name: str):
    return settings(settings.get_profile("fuzz"), max_examples=_examples(name))


def test_hypothesis_keeps_nothing_in_the_repository(root):
    """No example database for the fuzz tests; Hypothesis' own storage (its caches, the other
    property tests' databases) outside the repository (tests/conftest.py)."""
    assert settings.get_profile("fuzz").database is None
    home = storage_directory()
    home = Path(getattr(home, "path", home)).resolve()
    assert not home.is_relative_to(root.resolve()), home


@_fuzz("loader")
@given(text=texts)
def test_loader_returns_a_design_or_names_a_key(tmp_path_factory, text):
    path = tmp_path_factory.getbasetemp() / "fuzz-loader.toml"
    path.write_text(text, encoding="utf-8")
    try:
        d = load_design(path)
    except DesignError as exc:
        assert isinstance(exc.key, str) and exc.key, repr(exc)
        assert "\n" not in str(exc) and str(exc).startswith(f"{exc.key}: ")
        return
    assert isinstance(d, Design)
    assert len(d.digest()) == 64 and d.to_dict()["grid"]["M"] == d.grid.M


def _invoke(args: list[str]):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CompilerWarning)
        return CliRunner().invoke(main, args)


def _assert_clean(res, allowed=(0, 2)):
    out = res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert "Traceback" not in out and "internal error" not in out, out
    # stricter than the command: an overflow the code does not handle itself is a finding to fix
    assert "numerical failure" not in out and "out of memory" not in out, out
    assert res.exit_code in allowed, f"exit {res.exit_code}: {out}"
    if res.exit_code == 2:
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr


def _write(tmp_path_factory, name: str, doc: dict):
    path = tmp_path_factory.getbasetemp() / f"fuzz-{name}.toml"
    path.write_text(toml_text(doc), encoding="utf-8")
    return path


@_fuzz("check")
@given(doc=command_documents, as_json=st.booleans())
def test_check_exits_0_or_2(tmp_path_factory, doc, as_json):
    path = _write(tmp_path_factory, "check", doc)
    _assert_clean(_invoke(["check", str(path), *(["--json"] if as_json else [])]))


@_fuzz("gains")
@given(doc=command_documents)
def test_gains_exits_0_or_2(tmp_path_factory, doc):
    """gains costs seconds for every valid design whatever its size: most examples run it against
    a memory limit below the interpreter's own (refused after loading and budgeting)."""
    path = _write(tmp_path_factory, "gains", doc)
    full = zlib.crc32(toml_text(doc).encode()) % 4 == 0
    _assert_clean(_invoke(["gains", str(path), *([] if full else ["--max-memory", "1M"])]))


@pytest.fixture
def no_compiler(monkeypatch):
    """The uncompiled controller: no C is compiled for the fuzzed designs."""
    monkeypatch.setenv("CC", "no-such-compiler-for-the-fuzzer")


def _writes_out_whole(tmp_path_factory, command: str, doc: dict, extra: list[str], stamp: str, allowed=(0, 2)):
    """A command that writes --out: a clean answer, its stamp file exactly when it did not refuse
    (exit 2), and nothing beside --out (no staging, no lock).  Documents too large to run cheaply
    run against a 1 MB limit (refused after loading and budgeting)."""
    path = _write(tmp_path_factory, command, doc)
    out = tmp_path_factory.mktemp(command)
    limit = [] if cheap(doc) else ["--max-memory", "1M"]
    res = _invoke([command, str(path), "--out", str(out / "o"), *extra, *limit])
    _assert_clean(res, allowed)
    assert (out / "o" / stamp).exists() == (res.exit_code != 2)
    assert [p.name for p in out.iterdir()] in ([], ["o"])


@_fuzz("simulate")
@given(doc=command_documents)
def test_simulate_exits_0_2_or_3(tmp_path_factory, no_compiler, doc):
    _writes_out_whole(tmp_path_factory, "simulate", doc, ["--quiet", "--no-compare", "--no-figures"], "summary.json",
                      (0, 2, 3))


@_fuzz("codegen")
@given(doc=command_documents)
def test_codegen_exits_0_or_2(tmp_path_factory, no_compiler, doc):
    _writes_out_whole(tmp_path_factory, "codegen", doc, ["--no-build"], "codegen.json", (0, 2))


@_fuzz("robustness")
@given(doc=command_documents)
def test_robustness_exits_0_or_2(tmp_path_factory, doc):
    """The point and its margins (the map and the figures cost seconds more for every valid
    document: --out is held by tests/test_reliability_commands.py)."""
    path = _write(tmp_path_factory, "robustness", doc)
    _assert_clean(_invoke(["robustness", str(path), "--json", *([] if cheap(doc) else ["--max-memory", "1M"])]))


@_fuzz("roa")
@given(doc=command_documents)
def test_roa_exits_0_or_2(tmp_path_factory, no_compiler, doc):
    """One law at the design's own delay, a short t_end, one worker process."""
    _writes_out_whole(tmp_path_factory, "roa", doc, ["--quiet", "--json", "--law", "paper", "--delays", "1",
                                                     "--t-end", "0.2", "--workers", "1"], "roa.json")


@_fuzz("export")
@given(doc=command_documents, coordinates=st.sampled_from(["modes", "agents", "eigen"]))
def test_export_exits_0_or_2(tmp_path_factory, doc, coordinates):
    _writes_out_whole(tmp_path_factory, "export", doc, ["--coordinates", coordinates], "layout.json")
