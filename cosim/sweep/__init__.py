"""Robustness sweeps: many runs of one scenario over grids and samples of its inputs.

The package's modules: ``spec`` (the sweep file format and the expanded runs),
``execute`` (running one run, the marker it leaves), ``pool`` (the local process
pool), ``dask_exec`` (runs on dask.distributed), ``dispatch`` (the driver of the runs on
either), ``ledger`` (the run ledger, ``runs.sqlite``), ``dataset`` (the trace dataset,
``traces/``), ``report`` (the table, summary and figures), ``show`` (one run read back), ``signals`` (SIGINT and
SIGTERM of a sweep, whatever arrives when) and ``cli`` (``run_sweep`` and the command
line ``eha-sweep`` / ``python -m cosim.sweep``).

The names ``run_sweep``, ``main``, ``cli``, ``backend_overrides``, ``SweepError`` and
``load_sweep`` are read from their modules when first asked for, so that importing one
module of the package (a sweep worker imports ``execute``) does not import the others.
"""
from __future__ import annotations

import importlib

_HOME = {"run_sweep": "cli", "main": "cli", "cli": "cli", "backend_overrides": "cli", "REPORT": "cli",
         "SweepError": "spec", "load_sweep": "spec"}

__all__ = sorted(_HOME)


def __getattr__(name: str):
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)
