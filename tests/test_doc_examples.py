"""The ``Examples`` sections of the public entry points run as doctests (from the
repository root, so the shipped scenarios resolve). Each entry point must have one; those
whose examples build or run FMUs are in the ``fmu`` tier."""
from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FMU = pytest.mark.fmu

#: The entry points, by module and qualified name.
ENTRY_POINTS = [
    pytest.param("cosim.master", "simulate", marks=FMU),
    pytest.param("cosim.run", "run_file", marks=FMU),
    pytest.param("cosim.sweep.cli", "run_sweep", marks=FMU),
    pytest.param("fmu_build.builtin", "fmu_path", marks=FMU),
    pytest.param("fmu_build.native", "build", marks=FMU),
    pytest.param("controllers.verify", "run"),
    pytest.param("model.plant", "EHAPlant"),
]


@pytest.mark.parametrize(("module", "name"), ENTRY_POINTS)
def test_entry_point_examples_run(module, name, monkeypatch):
    monkeypatch.chdir(ROOT)
    obj = getattr(importlib.import_module(module), name)
    assert "\n    Examples\n    --------\n" in (obj.__doc__ or ""), f"{module}.{name} has no Examples section"
    tests = [t for t in doctest.DocTestFinder(recurse=False).find(obj, f"{module}.{name}") if t.examples]
    assert tests, f"{module}.{name}: its Examples section has no example"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for test in tests:
        runner.run(test)
    results = runner.summarize(verbose=False)
    assert results.failed == 0, f"{module}.{name}: {results.failed} of {results.attempted} examples failed"
