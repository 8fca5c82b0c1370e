"""The FMI 3.0 host of the compliance tests: ``tests.native.host.Host`` (a
``cosim.fmi.Instance`` with raw statuses and the instance's own log) for FMI 3.0.

The counterpart of ``tests.native.host.Native`` (FMI 2.0): the same method names, so
one test body drives either. fmpy's ``FMU3Slave`` raises above Warning; these tests
need the status itself and the FMU's log line, which the project's one ctypes host gives.
"""
from __future__ import annotations

import ctypes as C
from pathlib import Path

from tests.native.host import Host

__all__ = ["Native3"]


class Native3(Host):
    """One instance of an unpacked native FMI 3.0 FMU: co-simulation, or Model Exchange
    with ``model_exchange=True``; ``c`` is its handle (None when the instantiation
    returned NULL), ``log`` a ``cosim.fmi.ListLog`` of its own: (status, category,
    message) of every message."""

    def __init__(self, folder: Path, name: str = "inst", token: str | None = None, model_exchange: bool = False):
        super().__init__(folder, name, token, "modelExchange" if model_exchange else "coSimulation")
        self.c = self.instantiate()

    def step(self, t, h):
        flags = [C.c_bool() for _ in range(3)]
        last = C.c_double()
        return self("DoStep", C.c_double(t), C.c_double(h), C.c_bool(True), *map(C.byref, flags), C.byref(last))

