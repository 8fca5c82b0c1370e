"""The CI rule of tests/conftest.py: a skip for a missing system package is a skip on a
developer's machine and a failure under CI=true; any other skip stays a skip."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import pytest
from tests.system import missing

def test_missing_tool():
    missing("probe-tool (nothing)", "probe-package")

def test_other_skip():
    pytest.skip("not a system package")
"""


def _run(tmp_path, ci: str | None):
    probe = tmp_path / "test_probe.py"
    probe.write_text(PROBE)
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "PYTEST_ADDOPTS")}
    if ci is not None:
        env["CI"] = ci
    env["PYTHONPATH"] = str(ROOT)
    cmd = [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", "-p", "tests.conftest",
           "--rootdir", str(tmp_path), str(probe)]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)


def test_missing_system_package_skips_here_and_fails_in_ci(tmp_path):
    here = _run(tmp_path, None)
    assert here.returncode == 0 and "2 skipped" in here.stdout, here.stdout
    assert "apt-get install probe-package" in here.stdout
    ci = _run(tmp_path, "true")
    assert ci.returncode == 1, ci.stdout
    assert "1 failed, 1 skipped" in ci.stdout and "CI=true: a system package is missing" in ci.stdout, ci.stdout
