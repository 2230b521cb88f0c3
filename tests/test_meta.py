"""Meta-tests (after python-control): every module and public object is documented, the public
callables carry numpydoc Parameters / Returns sections, no module outgrows one sitting, the layer
contract holds (import-linter), and the README's Quickstart is what CI runs."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
import shlex
import shutil
import subprocess
import sys

import pytest
from support import ROOT

import toolkit

PKG = ROOT / "toolkit"
MAX_LINES = 400


def _modules():
    for info in pkgutil.walk_packages(toolkit.__path__, "toolkit."):
        if info.name.endswith("__main__"):
            continue
        yield info.name, importlib.import_module(info.name)


def test_every_module_has_a_docstring():
    missing = [name for name, mod in _modules() if not (mod.__doc__ or "").strip()]
    assert not missing, missing


def test_public_objects_are_documented():
    missing = []
    for name, mod in _modules():
        for obj_name in getattr(mod, "__all__", []):
            obj = getattr(mod, obj_name)
            if (inspect.isfunction(obj) or inspect.isclass(obj)) and not (obj.__doc__ or "").strip():
                missing.append(f"{name}.{obj_name}")
    assert not missing, missing


def test_every_name_in_all_exists():
    missing = [f"{name}.{n}" for name, mod in _modules() for n in getattr(mod, "__all__", []) if not hasattr(mod, n)]
    assert not missing, missing


def test_no_module_over_400_lines():
    long = {str(p.relative_to(ROOT)): n for p in PKG.rglob("*.py") if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"split along the concepts: {long}"


def _public_callables():
    """The functions of `toolkit.__all__` and the public methods of its classes."""
    for name in toolkit.__all__:
        obj = getattr(toolkit, name)
        if inspect.isfunction(obj):
            yield name, obj
        elif inspect.isclass(obj) and not issubclass(obj, BaseException | Warning):
            for meth_name, meth in inspect.getmembers(obj, inspect.isfunction):
                if not meth_name.startswith("_") and meth.__module__.startswith("toolkit"):
                    yield f"{name}.{meth_name}", meth


def _arguments(fn) -> list[str]:
    return [p for p in inspect.signature(fn).parameters if p not in ("self", "cls")]


def test_public_callables_have_numpydoc_sections():
    """python-control's habit: an argument the docstring does not name is a bug, and so is a
    return value without a Returns section."""
    bad = []
    for name, fn in _public_callables():
        doc = inspect.getdoc(fn) or ""
        args = [a for a in _arguments(fn) if not a.startswith("_")]
        if args and not re.search(r"^Parameters\n-+$", doc, re.MULTILINE):
            bad.append(f"{name}: no Parameters section")
            continue
        for a in args:
            if not re.search(rf"^\s*(\w+, )*(\*\*)?{a}(, \w+)*( :|$)", doc, re.MULTILINE):
                bad.append(f"{name}: argument {a} undocumented")
        returns = inspect.signature(fn).return_annotation
        if returns not in (None, "None", inspect.Signature.empty) and not re.search(r"^(Returns|Yields)\n-+$", doc, re.MULTILINE):
            bad.append(f"{name}: no Returns section")
    assert not bad, "\n".join(bad)


def test_layer_contract_holds():
    """import-linter's contracts (pyproject.toml: the layers, no cycles): what CI runs."""
    exe = shutil.which("lint-imports", path=str(ROOT / ".venv" / "bin")) or shutil.which("lint-imports")
    if exe is None:
        pytest.fail("lint-imports not found: install the test extra (pip install -e '.[test]')")
    r = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]


def _quickstart() -> list[str]:
    """The commands of the README's Quickstart code blocks, in order."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = re.search(r"^## Quickstart\n(.*?)(?=^## )", text, re.MULTILINE | re.DOTALL)
    assert section, "README.md has no Quickstart section"
    blocks = re.findall(r"^```bash\n(.*?)^```", section.group(1), re.MULTILINE | re.DOTALL)
    return [b.strip() for b in blocks]


def test_readme_quickstart_has_two_commands_and_ci_runs_the_test_command():
    """The README is the contract with users: two set-up commands (the main job; the tests), and
    .ci/run runs the second one's test command, the same string."""
    blocks = _quickstart()
    assert len(blocks) == 2, blocks
    for b in blocks:
        assert "\n" not in b, f"one command per block: {b!r}"
    test_cmd = blocks[1].split("&&")[-1].strip()
    assert shlex.split(test_cmd)[0] == "pytest", test_cmd
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    assert any(line.strip() in (test_cmd, f"exec {test_cmd}") for line in ci), (
        f".ci/run must run the README's test command {test_cmd!r} itself"
    )
    install = blocks[1].split("&&")[:-1]
    assert any("pip install" in part and ".[test]" in part for part in install), blocks[1]


def test_readme_main_command_is_a_formation_command():
    main = _quickstart()[0].split("&&")[-1].strip()
    words = shlex.split(main)
    assert words[0] == "formation", main
    from toolkit.cli import main as group

    assert words[1] in group.commands, f"{words[1]} is not a formation command"
    assert words[1] == "certify" and "designs/" in words, f"the main job is formation certify designs/: {main}"


def test_ci_installs_the_browser_of_the_report_tests():
    """.ci/run installs Debian's chromium when it is missing (tests/test_certify.py opens the
    reports in it and fails, never skips, without it)."""
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert re.search(r"command -v chromium", ci)
    assert "apt-get install -y --no-install-recommends chromium" in ci


def test_python_m_toolkit_cli_runs():
    r = subprocess.run([sys.executable, "-m", "toolkit.cli", "--help"], capture_output=True, text=True, check=False)
    assert r.returncode == 0 and "check" in r.stdout, r.stderr


# ---------------------------------------------------------------------------- no silent skips


def test_conftest_registers_the_no_skips_plugin(request):
    assert request.config.pluginmanager.has_plugin("no_skips")


def test_under_ci_a_skip_is_a_failure(pytester, monkeypatch):
    """tests/no_skips.py on a tiny suite: a skip in the body, a skipif mark and a skip in a
    fixture fail the run under CI=true (a skip in the body as a failure, one at setup as an
    error), and stay skips otherwise."""
    pytester.makeconftest('pytest_plugins = ["no_skips"]\n')
    pytester.makepyfile(
        """
        import pytest

        @pytest.fixture
        def tool():
            pytest.skip("no tool")

        def test_body():
            pytest.skip("not here")

        @pytest.mark.skipif(True, reason="marked")
        def test_marked():
            pass

        def test_fixture(tool):
            pass

        def test_fine():
            pass
        """
    )
    monkeypatch.setenv("CI", "true")
    r = pytester.runpytest_inprocess("-p", "no:cacheprovider")
    r.assert_outcomes(passed=1, failed=1, errors=2)
    assert r.ret != 0
    assert "skipped under CI=true" in r.stdout.str()
    monkeypatch.setenv("CI", "")
    pytester.runpytest_inprocess("-p", "no:cacheprovider").assert_outcomes(passed=1, skipped=3)


def test_ci_installs_and_checks_the_c_toolchain():
    """.ci/run installs gcc, make and binutils from Debian's packages when one is missing, and
    stops with a message when gcc is still not there (the C tests fail without it)."""
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert re.search(r"command -v (gcc|\"\$tool\")", ci)
    assert "apt-get install -y --no-install-recommends gcc make binutils" in ci
    assert re.search(r"command -v gcc .*\|\|", ci) and "exit 1" in ci
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert re.search(r"C (compiler|build).*gcc", readme), "README: what a C build needs"
