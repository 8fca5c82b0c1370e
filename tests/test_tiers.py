"""The test tiers of tests/conftest.py: a test in the ``unit`` tier that asks for an FMU or a
C compiler fails, even when it catches the refusal or asks in a child process, and so does
one that uses a fixture seen building an FMU; ``fmu`` tests build freely."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = '''
import subprocess
import sys

import pytest

from fmu_build import guard
from fmu_build.builtin import fmu_path
from fmu_build.native import find_compiler


@pytest.fixture(scope="module")
def built():
    guard.check("a probe build")
    return "built"


def test_unit_asks_for_a_built_in_fmu():
    fmu_path("EHA")


def test_unit_catches_the_refusal_of_a_compiler():
    try:
        find_compiler()
    except Exception:
        pass


def test_unit_asks_in_a_child_process():
    subprocess.run([sys.executable, "-c", "from fmu_build.builtin import fmu_path; fmu_path('QFT_N')"],
                   capture_output=True)


@pytest.mark.fmu
def test_fmu_builds(built):
    guard.check("a probe build in an fmu test")


def test_unit_reuses_a_fixture_that_built(built):
    pass


def test_unit_plain():
    assert guard.ENV in __import__("os").environ
'''


def test_a_unit_test_that_asks_for_an_fmu_or_a_compiler_fails(tmp_path):
    probe = tmp_path / "test_probe.py"
    probe.write_text(PROBE)
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "PYTEST_ADDOPTS", "EHA_NO_FMU_BUILD")}
    env["PYTHONPATH"] = str(ROOT)
    cmd = [sys.executable, "-m", "pytest", "-q", "-rfE", "-p", "no:cacheprovider", "-p", "tests.conftest",
           "--rootdir", str(tmp_path), str(probe)]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120).stdout
    assert "3 failed, 2 passed, 1 error" in out, out
    failed = sorted(line.split("::")[1].split(" ")[0] for line in out.splitlines()
                    if line.startswith(("FAILED", "ERROR")))
    assert failed == ["test_unit_asks_for_a_built_in_fmu", "test_unit_asks_in_a_child_process",
                      "test_unit_catches_the_refusal_of_a_compiler", "test_unit_reuses_a_fixture_that_built"], out
    assert "the built-in FMU 'EHA', backend 'python' (fmu_path) refused" in out, out
    assert "the built-in FMU 'QFT_N'" in out and "the C compiler (find_compiler)" in out, out
    assert "uses the fixture(s) built, which built an FMU" in out, out
