"""A pytest plugin (registered by tests/conftest.py): when CI is true, a skipped test is reported
as failed, so that no check vanishes in CI for want of a tool (a C compiler, make, nm, ...).
Outside CI a skip stays a skip.  tests/test_meta.py runs it on a test that skips.

PYTEST_DONT_REWRITE (tests/support.py imports it before pytest registers it; it asserts nothing)."""

from __future__ import annotations

import os

import pytest


def in_ci() -> bool:
    """CI=true (1, yes): what .ci/run exports."""
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Turn a skip (in setup or in the call) into a failure under CI, naming the reason."""
    outcome = yield
    report = outcome.get_result()
    if report.skipped and in_ci() and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"skipped under CI=true (nothing may be skipped in CI): {reason}"
