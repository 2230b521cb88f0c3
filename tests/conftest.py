"""Shared fixtures (helpers and constants are in tests/support.py)."""

from __future__ import annotations

import os
import tempfile

import pytest
import support

from toolkit.model.design import Design

# Hypothesis keeps caches (constants, unicode data) in its storage directory: outside the repository.
# The fuzz tests keep no example database at all (database=None, tests/test_fuzz.py).
if not os.environ.get("HYPOTHESIS_STORAGE_DIRECTORY"):
    os.environ["HYPOTHESIS_STORAGE_DIRECTORY"] = os.path.join(tempfile.gettempdir(), "formation-hypothesis")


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
