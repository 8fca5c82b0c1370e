"""eha-cosim's co-simulation master as a Python API (``cosim.api``).

>>> import cosim
>>> run = cosim.simulate("scenarios/fig8_ftc_step.toml")      # doctest: +SKIP
>>> run.passed, run.result["plant.x_p"][-1], run.save("results/fig8")  # doctest: +SKIP

The names below are imported on first use, so that ``python -m cosim.run`` and the
sweep's workers import only what they need. ``cosim.sweep`` is the function; the
module of the same name is imported as ``from cosim.sweep import ...`` (or found in
``sys.modules``), since importing it does not rebind the package's attribute.
"""
from __future__ import annotations

import importlib
import sys
import types

__all__ = ["simulate", "sweep", "load", "Run", "SweepRun", "Scenario", "ScenarioError", "OutputError"]

#: Where each public name lives.
_HOME = {"simulate": "api", "sweep": "api", "load": "api", "Run": "api", "SweepRun": "api",
         "Scenario": "scenario", "ScenarioError": "scenario", "OutputError": "output"}


def __getattr__(name: str):
    if name in _HOME:
        value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cosim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """The package module: a submodule whose name is a public name (``sweep``) does not
    replace it when imported (the import system sets the submodule as an attribute)."""

    def __setattr__(self, name, value):
        if name in _HOME and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
