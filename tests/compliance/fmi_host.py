"""The FMI 2.0 co-simulation host of the compliance tests: ``cosim.fmi.Instance`` with
raw statuses and the instance's own log.

``Slave(path)`` instantiates (debug logging on, log lines collected in ``.log``, a
``cosim.fmi.ListLog`` of (status, category, message)); ``status(fname, *args)`` calls an FMI function and returns its
status instead of raising, which fmpy's wrappers do above fmi2Warning.
"""
from __future__ import annotations

import ctypes
from ctypes import byref
from pathlib import Path

from fmpy import read_model_description

from cosim.fmi import FMUError, Instance, ListLog, unzip

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4

_DESCRIPTIONS: dict[str, object] = {}


def unpack(path):
    """(model description, unzip dir) of an FMU, extracted once per process (``cosim.fmi.unzip``)."""
    folder = unzip(Path(path))
    if folder not in _DESCRIPTIONS:
        _DESCRIPTIONS[folder] = read_model_description(folder)
    return _DESCRIPTIONS[folder], folder


class Slave(Instance):
    """One instance of an FMU (either backend), instantiated for co-simulation."""

    def __init__(self, path, name="instance", logging=True):
        md, folder = unpack(path)
        self.vars = {v.name: v for v in md.modelVariables}
        super().__init__(name, Path(folder), md, ListLog(), 0.0, logging=logging)
        self.c = self.component
        self.stepping = False  # initialized and neither terminated nor reset since

    # -- raw calls ------------------------------------------------------------------
    def status(self, fname, *args) -> int:
        """Call an FMI 2.0 function on this instance.

        Parameters
        ----------
        fname : str
            The function's name, e.g. "fmi2DoStep".
        *args
            Its arguments after the component, as ctypes values (or int).

        Returns
        -------
        int
            The fmi2Status (0 OK ... 4 Fatal), never raised.
        """
        st = self.call(fname, *args)
        if fname == "fmi2ExitInitializationMode" and st <= WARNING:
            self.stepping = True
        elif fname in ("fmi2Terminate", "fmi2Reset") and st <= WARNING:
            self.stepping = False
        return st

    def setup(self, start=0.0) -> int:
        return self.setup_experiment(start, None)

    def init(self, start=0.0, **values) -> int:
        s = [self.setup(start), self.status("fmi2EnterInitializationMode")]
        if values:
            s.append(self.set(**values))
        s.append(self.status("fmi2ExitInitializationMode"))
        return max(s)

    def step(self, t, h) -> int:
        return self.call("fmi2DoStep", ctypes.c_double(t), ctypes.c_double(h), ctypes.c_int(1))

    def set(self, **values) -> int:
        worst = OK
        for name, value in values.items():
            v = self.vars[name]
            worst = max(worst, self.set_values(v.type, [v.valueReference], [value]))
        return worst

    def get(self, *names):
        """The values of variables by name; an error above fmi2Warning is raised."""
        out = []
        for name in names:
            v = self.vars[name]
            st, (value,) = self.get_values(v.type, [v.valueReference])
            if st > WARNING:
                raise FMUError(self.name, self.fn("Get" + v.type), st, 0.0, "; ".join(self.messages(WARNING)[-1:]))
            out.append(value)
        return out if len(out) != 1 else out[0]

    def get_state(self):
        state = ctypes.c_void_p()
        assert self.status("fmi2GetFMUstate", byref(state)) == OK
        return state

    def set_state(self, state) -> int:
        return self.status("fmi2SetFMUstate", state)

    def messages(self, level=DISCARD) -> list[str]:
        return [m for s, _, m in self.log if s >= level]

    def free(self):
        """fmi2Terminate (where the calling sequence allows it: after initialization, before
        terminate or reset; it must then return fmi2OK), then fmi2FreeInstance."""
        if self.stepping:
            st = self.status("fmi2Terminate")
            assert st == OK, (st, self.messages())
        super().free()


def run(slave: Slave, steps, outputs, inputs=None):
    """Step ``steps`` = [(t, h), ...]; return rows of ``outputs`` after each step."""
    rows = []
    for t, h in steps:
        if inputs:
            slave.set(**inputs(t))
        st = slave.step(t, h)
        assert st == OK, (st, slave.messages())
        rows.append(tuple(slave.get(*outputs)) if len(outputs) > 1 else (slave.get(*outputs),))
    return rows


def uniform(t_end, h, t0=0.0):
    n = round((t_end - t0) / h)
    t = t0
    out = []
    for _ in range(n):
        out.append((t, h))
        t += h
    return out
