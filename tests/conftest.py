"""Suite-wide hooks: under CI (``CI=true``) a test skipped for a missing system package
(``tests.system.missing``) is a failure, since CI installs them all."""
from __future__ import annotations

import os

import pytest

from tests.system import MISSING


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2])
    return str(longrepr)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and os.environ.get("CI", "").lower() == "true" and MISSING in _skip_reason(report):
        report.outcome = "failed"
        report.longrepr = f"CI=true: a system package is missing: {_skip_reason(report)}"
