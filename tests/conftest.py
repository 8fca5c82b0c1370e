"""Suite-wide hooks.

Test tiers. Every test is in exactly one of three tiers, by its markers:

- ``unit``: builds no FMU and uses no C compiler (``pytest -m unit``, under a minute);
- ``fmu``: builds or loads a built-in or test FMU, or compiles C (``pytest -m "fmu and not slow"``);
- ``slow``: long-running checks (``pytest -m slow``).

``slow`` and ``fmu`` are written on tests (``@pytest.mark.fmu``, a module's ``pytestmark``);
a test is also ``fmu`` when it lives in ``FMU_FOLDERS`` or uses one of ``FMU_FIXTURES``,
directly or through another fixture. Every other test gets ``unit`` here. A ``unit`` test
runs with ``fmu_build.guard`` refusing every FMU build, built-in FMU (cached or not) and
C compiler, in this process and in its child processes; it fails when it asked for one,
even when the code under test caught the refusal, and when it uses a fixture that was
seen building an FMU for another test.

Under CI (``CI=true``) a test skipped for a missing system package
(``tests.system.missing``) is a failure, since CI installs them all.
"""
from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

import pytest

from fmu_build import guard
from tests.system import MISSING

#: Folders (under tests/) whose tests all build FMUs: the compliance and native suites.
FMU_FOLDERS = ("compliance", "native")

#: Fixtures that build FMUs or compile C; a test using one is in the ``fmu`` tier.
FMU_FIXTURES = frozenset({
    # tests/compliance/conftest.py, tests/native/conftest.py
    "fmus", "python_fmus", "native_fmus", "sanitized_fmus", "unpacked",
})

#: Tiers of test files ("test_x.py") and of tests ("test_x.py::test_name", every
#: parametrization) that carry no marker of their own: files whose tests run built-in or
#: test FMUs, and checks too long for the unit tier (over about 2 s of CPU each) that
#: build no FMU. A test's entry wins over its file's.
TIERS = {
    "test_api.py": "fmu",
    "test_cosim_article.py": "fmu",
    "test_cosim_run.py": "fmu",
    "test_cosim_standard.py": "fmu",
    "test_examples.py": "fmu",
    "test_fmi3_master.py": "fmu",
    "test_fmu_build.py": "fmu",
    "test_fmu_equivalence.py": "fmu",
    "test_report_browser.py": "fmu",
    "test_results_stream.py": "fmu",
    "test_run_reliability.py": "fmu",
    "test_ssp.py": "fmu",
    "test_ssp_native.py": "fmu",
    "test_sweep_ledger.py": "fmu",
    "test_cosim_scenario.py::test_article_scenario_presets_units_and_interval": "fmu",
    "test_cosim_scenario.py::test_article_scenario_refuses_values_the_fmus_refuse": "fmu",
    "test_sweep_fig11.py::test_bad_target_fails_before_any_run": "fmu",
    "test_sweep_fig11.py::test_native_runs_on_a_shared_worker_give_the_results_of_fresh_ones": "fmu",
    "test_sweep_fig11.py::test_the_pool_server_prepares_the_base_scenario_named_in_its_environment": "fmu",
    "test_sweep_exec.py::test_a_run_that_cannot_write_its_results_records_the_one_line_output_error": "fmu",
    # sweeps on worker processes, QFT verification and reports: seconds each
    "test_sweep_exec.py": "slow",
    "test_sweep_reliability.py": "slow",
    "test_qft_verify.py": "slow",
    "test_qft_specs_plots.py::test_run_writes_report_and_figures_for_LS": "slow",
    "test_qft_specs_plots.py::test_cli_quiet_off_terminal_and_bad_design": "slow",
    "test_qft_specs_plots.py::test_a_new_spec_reaches_bounds_verification_and_report": "slow",
    "test_qft_bounds_loopshape.py::test_G_FTC_loop_near_its_bounds": "slow",
}

_HERE = Path(__file__).resolve().parent
_state = {"log": None, "building": set(), "requests": 0}


def _check_tiers() -> None:
    """Every entry of ``TIERS`` names an existing file and test function and a tier."""
    for key, tier in TIERS.items():
        file, _, name = key.partition("::")
        path = _HERE / file
        if tier not in ("fmu", "slow") or not path.is_file():
            raise pytest.UsageError(f"tests/conftest.py TIERS: {key!r}: no such test file, or tier {tier!r}")
        if name and not re.search(rf"^def {re.escape(name)}\(", path.read_text(encoding="utf-8"), re.M):
            raise pytest.UsageError(f"tests/conftest.py TIERS: {key!r}: no such test in {file}")


def _listed_tier(item) -> str | None:
    path = Path(str(item.path)).resolve()
    if not path.is_relative_to(_HERE):
        return None
    rel = path.relative_to(_HERE)
    if rel.parts[0] in FMU_FOLDERS:
        return "fmu"
    name = getattr(item, "originalname", item.name)
    return TIERS.get(f"{rel.as_posix()}::{name}", TIERS.get(rel.as_posix()))


def pytest_collection_modifyitems(config, items):
    _check_tiers()
    for item in items:
        if item.get_closest_marker("slow") or item.get_closest_marker("unit"):
            continue
        tier = _listed_tier(item)
        if tier is None and (item.get_closest_marker("fmu")
                             or FMU_FIXTURES.intersection(getattr(item, "fixturenames", ()))):
            tier = "fmu"
        if tier != "fmu" or not item.get_closest_marker("fmu"):
            item.add_marker(getattr(pytest.mark, tier or "unit"))


def _counting(check):
    def counted(what: str) -> None:
        _state["requests"] += 1
        check(what)
    return counted


#: The tier markers and what each means.
MARKERS = {
    "unit": "builds no FMU and uses no C compiler; given to every test neither fmu nor slow",
    "fmu": "builds or loads a built-in or test FMU, or compiles C",
    "slow": "long-running checks (full scenarios, sweeps, external importers, QFT verification); CI runs them",
}


def pytest_configure(config):
    for name, doc in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {doc}")
    fd, log = tempfile.mkstemp(prefix="eha_refused_", suffix=".log")
    os.close(fd)
    _state["log"] = log
    guard.check = _counting(guard.check)


def pytest_unconfigure(config):
    if _state["log"]:
        Path(_state["log"]).unlink(missing_ok=True)


@pytest.hookimpl(hookwrapper=True)
def pytest_fixture_setup(fixturedef, request):
    before = _state["requests"]
    yield
    if _state["requests"] != before:
        _state["building"].add(fixturedef.argname)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not item.get_closest_marker("unit"):
        yield
        return
    Path(_state["log"]).write_text("")
    saved = os.environ.get(guard.ENV)
    os.environ[guard.ENV] = _state["log"]
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(guard.ENV, None)
        else:
            os.environ[guard.ENV] = saved


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2])
    return str(longrepr)


def _unit_violation(item) -> str | None:
    """Why the ``unit`` test ``item`` is not one, or None."""
    refused = Path(_state["log"]).read_text().strip()
    if refused:
        Path(_state["log"]).write_text("")
        return f"a unit-tier test asked for an FMU or a C compiler: {refused.splitlines()[0]}; mark it 'fmu'"
    building = sorted(_state["building"].intersection(getattr(item, "fixturenames", ())))
    if building:
        return (f"a unit-tier test uses the fixture(s) {', '.join(building)}, which built an FMU; "
                f"add them to tests/conftest.py FMU_FIXTURES")
    return None


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and os.environ.get("CI", "").lower() == "true" and MISSING in _skip_reason(report):
        report.outcome = "failed"
        report.longrepr = f"CI=true: a system package is missing: {_skip_reason(report)}"
    if item.get_closest_marker("unit") and call.when in ("setup", "call") and not report.failed:
        why = _unit_violation(item)
        if why:
            report.outcome = "failed"
            report.longrepr = why
