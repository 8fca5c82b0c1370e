"""The sweep pool's forkserver, prepared for the sweep's base scenario.

The last module of ``cosim.sweep.pool.PRELOAD``: the forkserver imports it once, when
it starts, and every worker forked from it inherits what ``prepare`` did. The sweep
names its base scenario and constant overrides in the environment variable
``cosim.sweep.pool.PREPARE_ENV`` (JSON ``[base, overrides]``) of the server it starts
(``cosim.sweep.pool.start_server``); without it, importing this module does nothing.

Preparing saves a worker that starts for one run (a pythonfmu run) about 0.1 s: the
base scenario parsed and its model descriptions read, its FMUs extracted (with the
Python modules of pythonfmu FMUs imported, the shared libraries of the others loaded,
none instantiated), the envelope bounds discretized over the run's grid. A failure
here changes nothing but that saving: the runs load and report everything themselves.
What the server holds then is frozen (``gc.freeze``): the collections of the workers
leave it alone.
"""
from __future__ import annotations

import gc
import importlib
import json
import os
import sys
from pathlib import Path

from .pool import PREPARE_ENV

__all__ = ["prepare"]


def _import_fmu_modules(folder: str) -> bool:
    """Import the Python modules of an extracted pythonfmu FMU (its slave script and
    what that imports), as the FMU's binary will at instantiation: from its
    ``resources`` folder on ``sys.path``. Nothing happens for other FMUs: False for them."""
    resources = Path(folder) / "resources"
    try:
        module = (resources / "slavemodule.txt").read_text(encoding="utf-8").strip()
    except OSError:
        return False
    if str(resources) not in sys.path:
        sys.path.append(str(resources))
    try:
        importlib.import_module(module)
    except Exception:  # noqa: BLE001 - the run's own instantiation reports it
        pass
    return True


def prepare(base: str, overrides: dict) -> None:
    """Load the base scenario with ``overrides`` and make its FMUs ready to instantiate
    in the processes forked from this one.

    Parameters
    ----------
    base : str
        The base scenario file.
    overrides : dict
        Overrides every run applies (the sweep's constants and backend).
    """
    import numpy as np

    from .. import run
    from ..fmi import library, unzip

    # through cosim.run's own loading, so that the runs find the base file parsed
    sc = run.prepare(Path(base), dict(overrides))
    # the envelope bounds' Markov parameters over the run's grid (cached per process)
    n = sc.experiment.n_steps + 1
    for chk in sc.checks:
        if chk.kind == "envelope":
            for bound in (chk.lower, chk.upper):
                bound.response(np.zeros(n), sc.experiment.step_size)
    for f in sc.fmus.values():
        if not _import_fmu_modules(unzip(Path(f.path))):
            library(Path(f.path), f.model_description)


def _prepare_from_environment() -> None:
    """``prepare`` what ``PREPARE_ENV`` names, when it is set, and freeze what this process then
    holds (``gc.freeze``); errors are the runs' to report."""
    spec = os.environ.get(PREPARE_ENV)
    if not spec:
        return
    try:
        base, overrides = json.loads(spec)
        prepare(base, overrides)
    except Exception:  # noqa: BLE001 - the runs load and report everything themselves
        pass
    # what the server holds now is what every worker inherits: out of the collector's
    # sight, a worker's full collections skip it (some 75 ms each, 23 ms frozen, in a
    # native worker that ran 80 Fig 11 runs) and leave its pages shared with the server
    gc.freeze()


_prepare_from_environment()
