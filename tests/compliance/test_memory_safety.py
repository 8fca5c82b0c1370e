"""Memory safety of the native FMUs, with zero reports allowed:

- the calling-sequence, bad-call and FMU-state tests of this suite (FMI 3.0 and Model
  Exchange included), run in a child pytest
  against the AddressSanitizer+UBSan build of the native FMUs, with the sanitizer runtime
  preloaded into the interpreter (leak detection off: the interpreter itself keeps memory
  to the end);
- the C host's whole life cycle (--state: get/set/serialize/deserialize state, a second
  instance, reset, free) under the sanitizers with leak detection on, the host built with
  -fsanitize as well;
- the same under valgrind's memcheck on the plain native build, leaks included;
- the C host of the plant's other forms (me_fmi3_host.c: FMI 2.0 Model Exchange with its
  own RK4 and event iteration, FMI 3.0 co-simulation with its state serialized into a
  second instance) under the sanitizers and under valgrind in the same way.

The sanitizer builds use gcc (its libasan runtime); without gcc or valgrind the tests that
need them skip naming the package (tests/system.py; a failure under CI=true).

Every sanitizer report aborts its process (halt_on_error, exit codes 86/87), so a report
fails the run even where a test would not look at the output. The child pytest runs
without output capture (``-s``), so a report that kills it reaches this test, which
also searches the output for reports.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from fmu_build.builtin import NAMES
from tests.system import missing, require

from .hosts import case, compile_host, compile_me_host, extract, parse_output, reference
from .subproc import ROOT

SANITIZER_FLAGS = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g")
ASAN_OPTIONS = "halt_on_error=1:exitcode=86:detect_stack_use_after_return=1:strict_string_checks=1"
UBSAN_OPTIONS = "halt_on_error=1:print_stacktrace=1:exitcode=87"
REPORT = re.compile(r"ERROR: (AddressSanitizer|LeakSanitizer)|runtime error:|SUMMARY: \w+Sanitizer")
SUITE = ("test_calling_sequence.py", "test_bad_calls.py", "test_fmu_state.py", "test_fmi3_and_me.py")


def _libasan() -> str:
    """The ASan runtime to preload (the one the native sanitize build links against)."""
    from fmu_build.native import NativeBuildError, sanitizer_runtime

    _gcc()
    try:
        return str(sanitizer_runtime())
    except NativeBuildError as exc:
        pytest.fail(str(exc))


def _gcc() -> list[str]:
    """gcc, the compiler of the sanitizer builds; the test skips without it."""
    from fmu_build.native.toolchain import NativeBuildError, sanitizer_compiler

    try:
        return sanitizer_compiler()
    except NativeBuildError:
        missing("gcc (the AddressSanitizer builds and their libasan runtime)", "gcc")


def _reports(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if REPORT.search(ln)]


def _excerpt(text: str, lines=40) -> str:
    """The first sanitizer report in ``text`` and the lines after it."""
    all_lines = text.splitlines()
    first = next((i for i, ln in enumerate(all_lines) if REPORT.search(ln)), 0)
    return "\n".join(all_lines[first:first + lines])


def _sanitizer_env(detect_leaks: bool) -> dict:
    return {"ASAN_OPTIONS": f"{ASAN_OPTIONS}:detect_leaks={int(detect_leaks)}",
            "UBSAN_OPTIONS": UBSAN_OPTIONS}


def _pytest(backend, *args, env_extra=None, timeout=1200):
    """Run the SUITE files in a child pytest over ``backend`` alone."""
    env = dict(os.environ, EHA_COMPLIANCE_BACKENDS=backend, **(env_extra or {}))
    env.pop("PYTEST_ADDOPTS", None)
    here = Path(__file__).resolve().parent
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-k", backend, *args,
           *(str(here / f) for f in SUITE)]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    return proc.returncode, proc.stdout + proc.stderr


@pytest.mark.slow
def test_suite_under_sanitizers(tmp_path):
    """The calling-sequence, bad-call and state tests on the sanitized native FMUs: each
    test the plain native FMUs get runs and passes, with no sanitizer report."""
    libasan = _libasan()
    rc, listing = _pytest("native", "--collect-only")
    assert rc == 0, listing[-2000:]
    expected = sum(1 for ln in listing.splitlines() if "::" in ln)
    assert expected >= 40, listing[-2000:]
    rc, out = _pytest("sanitized", "-s", "--basetemp", str(tmp_path / "inner"),
                      env_extra={"LD_PRELOAD": libasan, **_sanitizer_env(detect_leaks=False)})
    reports = _reports(out)
    assert not reports, _excerpt(out)
    assert rc == 0, out[-4000:]
    summary = out.strip().splitlines()[-1]
    assert re.search(rf"\b{expected} passed", summary), (expected, summary)
    assert not re.search(r"failed|error|skipped", summary), summary


@pytest.fixture(scope="module")
def sanitized_host(tmp_path_factory) -> Path:
    return compile_host(tmp_path_factory.mktemp("asan_host"), compiler=_gcc(), flags=SANITIZER_FLAGS)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_c_host_life_cycle_under_sanitizers(sanitized_host, sanitized_fmus, native_fmus, tmp_path, name):
    c = case(name, native_fmus[name])
    folder = extract(sanitized_fmus[name], tmp_path / name)
    args = c.host_args(folder / "binaries" / "linux64" / f"{name}.so", (folder / "resources").as_uri())
    proc = subprocess.run([str(sanitized_host), *args, "--state"], cwd=tmp_path,
                          env=_sanitizer_env(detect_leaks=True), capture_output=True, text=True,
                          timeout=300)
    assert not _reports(proc.stderr), _excerpt(proc.stderr)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert parse_output(proc.stdout) == pytest.approx(reference(c, native_fmus[name]), rel=1e-12, abs=1e-15)


@pytest.fixture(scope="module")
def plain_host(tmp_path_factory) -> Path:
    return compile_host(tmp_path_factory.mktemp("vg_host"), flags=("-g",))


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_c_host_life_cycle_under_valgrind(native_fmus, plain_host, tmp_path, name):
    valgrind = require("valgrind", "valgrind", "memcheck of the C host's life cycle")
    c = case(name, native_fmus[name])
    folder = extract(native_fmus[name], tmp_path / name)
    args = c.host_args(folder / "binaries" / "linux64" / f"{name}.so", (folder / "resources").as_uri())
    cmd = [valgrind, "--tool=memcheck", "--error-exitcode=99", "--leak-check=full",
           "--show-leak-kinds=definite,indirect,possible", "--errors-for-leak-kinds=definite,indirect,possible",
           "--track-origins=yes", str(plain_host), *args, "--state"]
    proc = subprocess.run(cmd, cwd=tmp_path, env={}, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "ERROR SUMMARY: 0 errors" in proc.stderr, proc.stderr[-4000:]
    assert parse_output(proc.stdout) == reference(c, native_fmus[name])


#: The runs of me_fmi3_host: its mode, the FMU's FMI version and binaries folder, u [V].
#: At 3 V the V2 side switches within the 0.3 s, so the event iteration runs too.
ME_RUNS = {"me": (2, "linux64", 3.0), "fmi3": (3, "x86_64-linux", 1.0)}
ME_STEPS = 300


@pytest.fixture(scope="module")
def me_fmus(tmp_path_factory) -> dict:
    """{FMI version: EHA.fmu}: the plain plant of each version (linux64)."""
    from fmu_build.native import build_builtin

    root = tmp_path_factory.mktemp("me_fmus")
    return {v: build_builtin("EHA", root / f"fmi{v}", platforms="linux64", fmi_version=v) for v in (2, 3)}


@pytest.fixture(scope="module")
def sanitized_me_fmus(tmp_path_factory) -> dict:
    """{FMI version: EHA.fmu}: the ASan+UBSan plant of each version (gcc; skips without)."""
    from fmu_build.native import build_builtin

    _gcc()
    root = tmp_path_factory.mktemp("asan_me_fmus")
    return {v: build_builtin("EHA", root / f"fmi{v}", sanitize=True, fmi_version=v) for v in (2, 3)}


def _me_args(fmu: Path, mode: str, dest: Path) -> list[str]:
    """me_fmi3_host's arguments for ``mode`` on ``fmu`` (extracted into ``dest``)."""
    from fmpy import read_model_description

    version, folder_name, u = ME_RUNS[mode]
    folder = extract(fmu, dest)
    md = read_model_description(str(folder))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    binary = folder / "binaries" / folder_name / "EHA.so"
    return [mode, str(binary), md.guid, str(vr["u"]), repr(u), str(vr["x_p"]), "1e-3", str(ME_STEPS)]


def _me_plain_run(me_fmus, mode, tmp_path, host) -> str:
    """The plain host on the plain FMU: the output the checked runs must print."""
    proc = subprocess.run([str(host), *_me_args(me_fmus[ME_RUNS[mode][0]], mode, tmp_path / "plain")],
                          env={}, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc.stdout


@pytest.fixture(scope="module")
def sanitized_me_host(tmp_path_factory) -> Path:
    return compile_me_host(tmp_path_factory.mktemp("asan_me_host"), compiler=_gcc(), flags=SANITIZER_FLAGS)


@pytest.fixture(scope="module")
def plain_me_host(tmp_path_factory) -> Path:
    return compile_me_host(tmp_path_factory.mktemp("vg_me_host"), flags=("-g",))


@pytest.mark.slow
@pytest.mark.parametrize("mode", list(ME_RUNS))
def test_me_host_under_sanitizers(sanitized_me_host, sanitized_me_fmus, plain_me_host, me_fmus, tmp_path, mode):
    """me_fmi3_host (built with -fsanitize) on the sanitized plant, leak detection on: no
    report, and the run prints what the plain host prints on the plain plant."""
    want = _me_plain_run(me_fmus, mode, tmp_path, plain_me_host)
    args = _me_args(sanitized_me_fmus[ME_RUNS[mode][0]], mode, tmp_path / "asan")
    proc = subprocess.run([str(sanitized_me_host), *args], cwd=tmp_path, env=_sanitizer_env(detect_leaks=True),
                          capture_output=True, text=True, timeout=600)
    assert not _reports(proc.stderr), _excerpt(proc.stderr)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert parse_output(proc.stdout) == pytest.approx(parse_output(want), rel=1e-12, abs=1e-15)
    assert proc.stdout.split("x_p=")[0] == want.split("x_p=")[0]  # the same event count


@pytest.mark.slow
@pytest.mark.parametrize("mode", list(ME_RUNS))
def test_me_host_under_valgrind(plain_me_host, me_fmus, tmp_path, mode):
    """me_fmi3_host on the plain plant under memcheck, leaks included: 0 errors, and the
    output of the run without valgrind."""
    valgrind = require("valgrind", "valgrind", "memcheck of the Model Exchange and FMI 3.0 C host")
    want = _me_plain_run(me_fmus, mode, tmp_path, plain_me_host)
    args = _me_args(me_fmus[ME_RUNS[mode][0]], mode, tmp_path / "vg")
    cmd = [valgrind, "--tool=memcheck", "--error-exitcode=99", "--leak-check=full",
           "--show-leak-kinds=definite,indirect,possible", "--errors-for-leak-kinds=definite,indirect,possible",
           "--track-origins=yes", str(plain_me_host), *args]
    proc = subprocess.run(cmd, cwd=tmp_path, env={}, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "ERROR SUMMARY: 0 errors" in proc.stderr, proc.stderr[-4000:]
    assert proc.stdout == want
