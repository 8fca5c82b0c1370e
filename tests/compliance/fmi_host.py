"""A small FMI 2.0 co-simulation host on fmpy's raw calls, for the compliance tests.

``Slave(path)`` instantiates (debug logging on, log lines collected in ``.log``);
``status(fname, *args)`` calls an FMI function and returns its status instead of
raising, which fmpy's wrappers do above fmi2Warning.
"""
from __future__ import annotations

import ctypes
from ctypes import byref

from fmpy import extract, read_model_description
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2Real,
    fmi2ValueReference,
)

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4

_EXTRACTED: dict[str, tuple] = {}
_LOGS: dict[str, list] = {}
_COUNT = 0
_CALLBACKS = []


def _callbacks():
    """One callback set for all instances: fmpy's logger proxy keeps a single Python
    logger per process, so lines are routed to the instance by its name. Another
    host in the process (the master) may have installed its own logger since, so
    ours is installed again for every new instance."""
    from fmpy.logging import addLoggerProxy

    if not _CALLBACKS:
        def logger(component, instance, status, category, message):
            _LOGS.setdefault(instance.decode(), []).append(
                (status, message.decode("utf-8", "replace")))

        cb = fmi2CallbackFunctions()
        py_logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        _CALLBACKS.append((cb, py_logger))
    cb, py_logger = _CALLBACKS[0]
    # addLoggerProxy stores cb.logger and puts its C proxy in its place: restore
    # the Python logger first, or the proxy would forward to itself.
    cb.logger = py_logger
    addLoggerProxy(byref(cb))
    return cb


def unpack(path):
    """(model description, unzip dir) of an FMU, extracted once per process."""
    key = str(path)
    if key not in _EXTRACTED:
        _EXTRACTED[key] = (read_model_description(key), extract(key))
    return _EXTRACTED[key]


class Slave:
    def __init__(self, path, name="instance", logging=True):
        self.md, folder = unpack(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.log: list[tuple[int, str]] = []
        global _COUNT
        _COUNT += 1
        name = f"{name}#{_COUNT}"  # unique: log lines are dispatched by instance name
        _LOGS[name] = self.log
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=folder,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(callbacks=_callbacks(), loggingOn=logging)
        self.c = self.fmu.component
        self.stepping = False  # initialized and neither terminated nor reset since

    # -- raw calls ------------------------------------------------------------------
    def status(self, fname, *args) -> int:
        """Call an FMI 2.0 function on this instance.

        Parameters
        ----------
        fname : str
            The function's name, e.g. "fmi2DoStep".
        *args
            Its arguments after the component, as ctypes values.

        Returns
        -------
        int
            The fmi2Status (0 OK ... 4 Fatal), never raised.
        """
        st = self.fmu._functions[fname](self.c, *args)
        if fname == "fmi2ExitInitializationMode" and st <= WARNING:
            self.stepping = True
        elif fname in ("fmi2Terminate", "fmi2Reset") and st <= WARNING:
            self.stepping = False
        return st

    def setup(self, start=0.0) -> int:
        return self.status("fmi2SetupExperiment", fmi2Boolean(0), fmi2Real(0.0),
                           fmi2Real(start), fmi2Boolean(0), fmi2Real(0.0))

    def init(self, start=0.0, **values) -> int:
        s = [self.setup(start), self.status("fmi2EnterInitializationMode")]
        if values:
            s.append(self.set(**values))
        s.append(self.status("fmi2ExitInitializationMode"))
        return max(s)

    def step(self, t, h) -> int:
        return self.status("fmi2DoStep", fmi2Real(t), fmi2Real(h), fmi2Boolean(1))

    def set(self, **values) -> int:
        worst = OK
        for name, value in values.items():
            v = self.vars[name]
            vr = (fmi2ValueReference * 1)(v.valueReference)
            if v.type == "Real":
                st = self.status("fmi2SetReal", vr, 1, (fmi2Real * 1)(value))
            elif v.type == "Integer":
                st = self.status("fmi2SetInteger", vr, 1, (fmi2Integer * 1)(value))
            else:
                st = self.status("fmi2SetBoolean", vr, 1, (fmi2Boolean * 1)(bool(value)))
            worst = max(worst, st)
        return worst

    def get(self, *names):
        out = []
        for name in names:
            v = self.vars[name]
            if v.type == "Real":
                out.append(self.fmu.getReal([v.valueReference])[0])
            elif v.type == "Integer":
                out.append(self.fmu.getInteger([v.valueReference])[0])
            else:
                out.append(bool(self.fmu.getBoolean([v.valueReference])[0]))
        return out if len(out) != 1 else out[0]

    def get_state(self):
        state = ctypes.c_void_p()
        assert self.status("fmi2GetFMUstate", byref(state)) == OK
        return state

    def set_state(self, state) -> int:
        return self.status("fmi2SetFMUstate", state)

    def free_state(self, state) -> int:
        return self.status("fmi2FreeFMUstate", byref(state))

    def messages(self, level=DISCARD) -> list[str]:
        return [m for s, m in self.log if s >= level]

    def free(self):
        """fmi2Terminate (where the calling sequence allows it: after initialization, before
        terminate or reset; it must then return fmi2OK), then fmi2FreeInstance."""
        if self.stepping:
            st = self.status("fmi2Terminate")
            assert st == OK, (st, self.messages())
        self.fmu.freeInstance()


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
