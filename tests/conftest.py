"""Shared fixtures (helpers and constants are in tests/support.py), and the two session hooks:
under CI a skipped test is a failure (tests/no_skips.py), and under mutmut the toolkit's
function caches start empty."""

from __future__ import annotations

import os
import sys
import tempfile

import pytest
import support

from toolkit.model.design import Design

# Hypothesis keeps caches (constants, unicode data) in its storage directory: outside the repository.
# The fuzz tests keep no example database at all (database=None, tests/test_fuzz.py).
if not os.environ.get("HYPOTHESIS_STORAGE_DIRECTORY"):
    os.environ["HYPOTHESIS_STORAGE_DIRECTORY"] = os.path.join(tempfile.gettempdir(), "formation-hypothesis")

pytest_plugins = ["no_skips", "pytester"]


@pytest.fixture(scope="session", autouse=True)
def _fresh_caches_under_mutmut():
    """mutmut 3 forks every mutant's test run from a process that has already run the suite:
    a value cached there (`functools.lru_cache` in toolkit.proof.norms, ...) would hide the
    mutant.  When MUTANT_UNDER_TEST names a mutant, every functools cache of the toolkit is
    emptied before the first test."""
    if os.environ.get("MUTANT_UNDER_TEST"):
        for name, module in list(sys.modules.items()):
            if name.startswith("toolkit") and module is not None:
                for value in list(vars(module).values()):
                    clear = getattr(value, "cache_clear", None)
                    if callable(clear):
                        clear()
    yield


@pytest.fixture(scope="session")
def cc() -> list[str]:
    """The C compiler command; a test that needs it fails (not skips) without one."""
    return support.require_cc()


@pytest.fixture(scope="session")
def root():
    """The repository root."""
    return support.ROOT


@pytest.fixture(scope="session", params=[p.stem for p in support.DESIGNS])
def shipped(request) -> Design:
    """Each shipped design in turn."""
    return support.load(request.param)


@pytest.fixture(scope="session")
def paper() -> Design:
    """The paper's design (Section 6)."""
    return support.load("paper")
